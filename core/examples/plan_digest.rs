//! Plan a seeded set of three-bat goals (and Figure 9) and print a digest
//! of every plan: its controls' bits, evaluations, objective. Two builds
//! that print the same digests plan the same: what an optimisation that
//! must not change the planner's answers is checked with. Deterministic,
//! so `valgrind --tool=callgrind` on it gives repeatable instruction
//! counts for a profile.
//!
//! `cargo run --release -p flatland-core --example plan_digest [N] [SEED]
//! [HELPERS] [CASE]` (default: `flatland bench`'s set, 40 goals of seed 7,
//! on one thread; HELPERS threads of a `Pool` besides it must print the
//! same). With CASE (`figure9`, `case17`), only that plan: a hard plan's
//! profile on its own.
//!
//! `plan_digest hop [N] [SEED]`: the hopper's three sets of `flatland bench
//! hopper` instead (N of each, default 40 of seed 7): 3 hops and one hop on
//! flat ground, 4 hops on stepping stones.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use flatland_core::plan::hop::plan_hops_with;
use flatland_core::plan::{Pool, benchset, plan_with};

/// FNV-1a over the bits of a plan's controls and objective.
fn digest(controls: &[f64], objective: f64) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for v in controls.iter().chain(std::iter::once(&objective)) {
        for b in v.to_bits().to_le_bytes() {
            h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

/// The hopper's sets, on one thread.
fn hop(mut args: impl Iterator<Item = String>) {
    let n: usize = args.next().map_or(40, |a| a.parse().expect("N"));
    let seed: u64 = args.next().map_or(7, |a| a.parse().expect("SEED"));
    let pool = Pool::new(0).expect("no helper threads");
    let sets = [
        ("flat3", benchset::hop_flat(n, 3, seed)),
        ("flat1", benchset::hop_flat(n, 1, seed)),
        ("stones4", benchset::hop_stones(n, 4, seed)),
    ];
    let mut all: u64 = 0xcbf2_9ce4_8422_2325;
    let mut evaluations = 0;
    for (set, cases) in sets {
        for (i, c) in cases.iter().enumerate() {
            let (h, line) = match plan_hops_with(&c.request, &mut || false, &pool) {
                Ok(p) => {
                    evaluations += p.evaluations;
                    let h = digest(&p.controls, p.objective);
                    let line = format!(
                        "{set}-{i} {h:016x} evaluations {} objective {:.3e} exact {}",
                        p.evaluations, p.objective, p.exact
                    );
                    (h, line)
                }
                Err(e) => (0, format!("{set}-{i} error {e}")),
            };
            all = (all ^ h).wrapping_mul(0x0100_0000_01b3);
            println!("{line}");
        }
    }
    println!("all {all:016x} evaluations {evaluations}");
}

fn main() {
    let mut args = std::env::args().skip(1).peekable();
    if args.peek().is_some_and(|a| a == "hop") {
        args.next();
        return hop(args);
    }
    let n: usize = args.next().map_or(40, |a| a.parse().expect("N"));
    let seed: u64 = args.next().map_or(7, |a| a.parse().expect("SEED"));
    let helpers: usize = args.next().map_or(0, |a| a.parse().expect("HELPERS"));
    let only: Option<String> = args.next();
    let pool = Pool::new(helpers).expect("helper threads");
    let fig9 = benchset::figure9();
    let mut all: u64 = 0xcbf2_9ce4_8422_2325;
    let mut evaluations = 0;
    let cases = std::iter::once(("figure9".to_string(), fig9)).chain(
        benchset::reachable(n, 3, seed)
            .into_iter()
            .enumerate()
            .map(|(i, c)| (format!("case{i}"), c.request)),
    );
    for (name, req) in cases.filter(|(name, _)| only.as_ref().is_none_or(|o| o == name)) {
        let (digest, line) = match plan_with(&req, &mut || false, &pool) {
            Ok(p) => {
                let h = digest(&p.controls, p.objective);
                evaluations += p.evaluations;
                (
                    h,
                    format!(
                        "{name} {h:016x} evaluations {} objective {:.3e} exact {}",
                        p.evaluations, p.objective, p.exact
                    ),
                )
            }
            Err(e) => (0, format!("{name} error {e}")),
        };
        all = (all ^ digest).wrapping_mul(0x0100_0000_01b3);
        println!("{line}");
    }
    println!("all {all:016x} evaluations {evaluations}");
}
