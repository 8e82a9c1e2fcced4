//! Time a fresh process's first plans: Figure 9 ten times on a pool of one
//! helper (a service's query worker on two cores), after `plan::warm_up` or
//! not. The first plan of a thread pays for the first touch of the
//! planner's code and memory, by it and its helper, which `warm_up` takes
//! on instead (docs/service.md's "How the server works" says why `flatland
//! serve` does not call it).
//!
//! `cargo run --release -p flatland-core --example first_plan [warm]`,
//! one process per measurement: prints the ten solve times, µs.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Instant;

use flatland_core::plan::{Pool, benchset, plan_with, warm_up};

fn main() {
    let warm = std::env::args().nth(1).is_some_and(|a| a == "warm");
    let pool = Pool::new(1).expect("a helper thread");
    if warm {
        warm_up(&pool);
    }
    let req = benchset::figure9();
    let times: Vec<String> = (0..10)
        .map(|_| {
            let start = Instant::now();
            let p = plan_with(&req, &mut || false, &pool).unwrap();
            assert!(p.exact);
            format!("{:.0}", start.elapsed().as_secs_f64() * 1e6)
        })
        .collect();
    println!(
        "{} {}",
        if warm { "warm-up" } else { "cold   " },
        times.join(" ")
    );
}
