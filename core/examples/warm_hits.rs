//! Warm hits on a seeded set of reachable three-bats, replanned 1 ms later
//! with 1 mm of error in x and 1 cm/s in yd (as `flatland bench`'s warm
//! rows), with the previous plan's final orientation and state, without
//! the orientation (orientations compared mod 2 pi), and without the state
//! (no state continuation), and why each miss of the first missed.
//!
//! `cargo run --release -p flatland-core --example warm_hits [N SEED DX DV]`
//! (defaults: 200 of seed 11, DX = 0.1 cm, DV = 1 cm/s): larger DX and DV
//! ask how far a plan can be pushed before its warm start misses.

use flatland_core::limits::flight_times;
use flatland_core::model::simulate;
use flatland_core::plan::{WarmOutcome, benchset, plan};

/// Argument `i` parsed, or `default` when it is absent or unreadable.
fn arg<T: std::str::FromStr>(args: &[String], i: usize, default: T) -> T {
    args.get(i).and_then(|s| s.parse().ok()).unwrap_or(default)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (n, seed) = (arg(&args, 1, 200usize), arg(&args, 2, 11u64));
    let (dx, dv) = (arg(&args, 3, 0.1), arg(&args, 4, 1.0));
    let (mut with, mut without, mut lost, mut total) = (0, 0, 0, 0);
    let mut stateless = 0;
    for (i, c) in benchset::reachable(n, 3, seed).iter().enumerate() {
        let Ok(cold) = plan(&c.request) else {
            println!("case {i}: no cold plan");
            continue;
        };
        let next = benchset::perturbed(&c.request, &cold, 0.001, dx, dv);
        let mut wrapped = next.clone();
        if let Some(w) = wrapped.warm.as_mut() {
            w.final_phi = None;
        }
        let (Ok(a), Ok(b)) = (plan(&next), plan(&wrapped)) else {
            println!("case {i}: no warm plan");
            continue;
        };
        let mut no_state = next.clone();
        if let Some(w) = no_state.warm.as_mut() {
            w.state = None;
        }
        stateless += usize::from(plan(&no_state).is_ok_and(|p| p.warm == WarmOutcome::Hit));
        total += 1;
        with += usize::from(a.warm == WarmOutcome::Hit);
        without += usize::from(b.warm == WarmOutcome::Hit);
        lost += usize::from(b.warm == WarmOutcome::Hit && a.warm != WarmOutcome::Hit);
        if a.warm != WarmOutcome::Hit {
            // The shifted previous controls on the new state, as the warm
            // search first sees them.
            let mut u = cold.controls.clone();
            u[0] -= 0.001;
            let seed = match simulate(&next.params, &next.state, &u) {
                Ok(t) => {
                    let v = next
                        .limits
                        .violations(flight_times(&u), &t.impacts, &next.params);
                    if v.is_empty() {
                        "feasible".to_string()
                    } else {
                        format!("{} limits broken", v.len())
                    }
                }
                Err(e) => format!("refused: {e}"),
            };
            let moved = cold
                .controls
                .iter()
                .zip(&a.controls)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max);
            println!(
                "case {i}: miss; previous objective {:.1e}, seed {seed}, plan objective {:.1e} \
                 {:.3} from the previous controls",
                cold.objective, a.objective, moved
            );
        }
    }
    println!(
        "warm hits: {with}/{total} on the previous plan's turn, {without}/{total} mod 2 pi \
         ({lost} hit only mod 2 pi), {stateless}/{total} on the turn without the state"
    );
}
