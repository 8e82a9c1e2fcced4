//! Cold solve times on one thread and with one helper, the two timed in
//! turn on each goal (best of 3 each), so that the shared machine's slow
//! spells fall on both alike: what the pool buys, side by side. The plans
//! are the same either way (`plan_digest`, tests/pool.rs).
//!
//! `cargo run --release -p flatland-core --example pool_ab [N] [SEED]`
//! (default: 40 goals of seed 7, `flatland bench`'s sets). Last, the
//! three-bat set's slowest goals, which make its p99 and max.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Instant;

use flatland_core::plan::{Pool, SystemRequest, benchset};

fn best_of_3(req: &SystemRequest, pool: &Pool) -> f64 {
    (0..3)
        .map(|_| {
            let s = Instant::now();
            let _ = req.plan_with(&mut || false, pool);
            s.elapsed().as_secs_f64() * 1e6
        })
        .fold(f64::INFINITY, f64::min)
}

fn main() {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().map_or(40, |a| a.parse().expect("N"));
    let seed: u64 = args.next().map_or(7, |a| a.parse().expect("SEED"));
    let pools = [Pool::new(0).unwrap(), Pool::new(1).unwrap()];
    // The one-bat set of `flatland bench`: drops juggled to (35, 35).
    let one: Vec<SystemRequest> = benchset::drops(n, seed)
        .into_iter()
        .map(SystemRequest::Disk)
        .collect();
    let fig9 = benchset::figure9();
    let sets: [(&str, Vec<SystemRequest>); 5] = [
        ("figure 9 (N times)", vec![SystemRequest::Disk(fig9); n]),
        ("one-bat", one),
        (
            "three-bat",
            benchset::reachable(n, 3, seed)
                .into_iter()
                .map(|c| SystemRequest::Disk(c.request))
                .collect(),
        ),
        (
            "hopper 3 hops, flat",
            benchset::hop_flat(n, 3, seed)
                .into_iter()
                .map(|c| SystemRequest::Hopper(c.request))
                .collect(),
        ),
        (
            "hopper 4 hops, stones",
            benchset::hop_stones(n, 4, seed)
                .into_iter()
                .map(|c| SystemRequest::Hopper(c.request))
                .collect(),
        ),
    ];
    println!("set, threads: median / p90 / p99 / max us (cold, best of 3)");
    let mut slowest = Vec::new();
    for (name, reqs) in &sets {
        let mut t = [Vec::new(), Vec::new()];
        for r in reqs {
            for (k, pool) in pools.iter().enumerate() {
                t[k].push(best_of_3(r, pool));
            }
        }
        if *name == "three-bat" {
            // The tail's goals by name (`plan_digest N SEED 0 caseI` plans
            // one alone), slowest with the helper first.
            let mut by: Vec<usize> = (0..reqs.len()).collect();
            by.sort_by(|&i, &j| t[1][j].total_cmp(&t[1][i]));
            slowest = by
                .into_iter()
                .take(8)
                .map(|i| (i, t[0][i], t[1][i]))
                .collect();
        }
        for (k, v) in t.iter_mut().enumerate() {
            v.sort_by(f64::total_cmp);
            let q = |p: f64| flatland_core::stats::percentile(v, p).unwrap_or(f64::NAN);
            println!(
                "{name}, {}: {:.1} / {:.1} / {:.1} / {:.1}",
                k + 1,
                q(0.5),
                q(0.9),
                q(0.99),
                v[v.len() - 1]
            );
        }
    }
    println!("three-bat, the slowest goals: us on 1 thread, on 2");
    for (i, one, two) in slowest {
        println!("case{i}: {one:.1}, {two:.1}");
    }
}
