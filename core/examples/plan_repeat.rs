//! Plan named three-bat goals of a seeded set many times each, one after
//! another in one process, and print each goal's fastest and median time:
//! what two builds are compared with, run in turn, when a change should
//! make the same plans faster (the machine's slow spells last seconds, so
//! each binary's figures are the best of a short run). Also what a time
//! profile samples: `perf record -e cpu-clock -F 20000` over one goal
//! planned 300 times (docs/speed.md, 2026-12-23).
//!
//! `cargo run --release -p flatland-core --example plan_repeat N SEED
//! HELPERS REPEATS caseI...` (e.g. `200 11 0 20 case73 case182`: seed 11's
//! slowest goals, as `pool_ab 200 11` names them, on one thread).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Instant;

use flatland_core::plan::{Pool, benchset, plan_with};

fn main() {
    let mut args = std::env::args().skip(1);
    let mut next = |what: &str| args.next().expect(what);
    let n: usize = next("N").parse().expect("N");
    let seed: u64 = next("SEED").parse().expect("SEED");
    let helpers: usize = next("HELPERS").parse().expect("HELPERS");
    let repeats: usize = next("REPEATS").parse().expect("REPEATS");
    let names: Vec<String> = args.collect();
    assert!(repeats > 0 && !names.is_empty(), "REPEATS > 0 and a caseI");
    let pool = Pool::new(helpers).expect("helper threads");
    let set = benchset::reachable(n, 3, seed);
    let mut medians = 0.0;
    for name in &names {
        let i: usize = name
            .strip_prefix("case")
            .and_then(|i| i.parse().ok())
            .expect("goals are named caseI");
        let req = &set.get(i).expect("caseI within the set").request;
        let mut times = Vec::with_capacity(repeats);
        let mut evaluations = 0;
        for _ in 0..repeats {
            let start = Instant::now();
            let plan = plan_with(req, &mut || false, &pool).expect("a plan");
            times.push(start.elapsed().as_secs_f64() * 1e6);
            evaluations = plan.evaluations;
        }
        times.sort_by(f64::total_cmp);
        let median = times[repeats / 2];
        medians += median;
        println!(
            "{name}: {evaluations} evaluations, min {:.0} us, median {median:.0} us",
            times[0]
        );
    }
    println!("sum of the medians: {medians:.0} us");
}
