//! Cold three-bat solve times on one thread and with one helper, the two
//! timed in turn on each goal (best of 3 each), so that the shared
//! machine's slow spells fall on both alike: what the pool buys, measured
//! side by side. The plans are the same either way (`plan_digest`).
//!
//! `cargo run --release -p flatland-core --example pool_ab [N] [SEED]`
//! (default: `flatland bench`'s set, 40 goals of seed 7).

#![allow(clippy::unwrap_used, clippy::expect_used)]
use flatland_core::plan::{Pool, benchset, plan_with};
use std::time::Instant;
fn main() {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().map_or(40, |a| a.parse().unwrap());
    let seed: u64 = args.next().map_or(7, |a| a.parse().unwrap());
    let pools = [Pool::new(0).unwrap(), Pool::new(1).unwrap()];
    let mut t = [vec![], vec![]];
    for c in benchset::reachable(n, 3, seed) {
        for (k, pool) in pools.iter().enumerate() {
            let mut best = f64::INFINITY;
            for _ in 0..3 {
                let s = Instant::now();
                let _ = plan_with(&c.request, &mut || false, pool);
                best = best.min(s.elapsed().as_secs_f64() * 1e6);
            }
            t[k].push(best);
        }
    }
    for (k, v) in t.iter_mut().enumerate() {
        v.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let q = |p: f64| v[((v.len() as f64 * p) as usize).min(v.len() - 1)];
        println!(
            "helpers {k}: median {:.0} p90 {:.0} p99 {:.0} max {:.0}",
            q(0.5),
            q(0.9),
            q(0.99),
            v[v.len() - 1]
        );
    }
}
