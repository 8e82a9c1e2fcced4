//! Seeded sets of plan requests for benchmarks: goals reachable by
//! construction (the forward simulation of random feasible controls from
//! random states), so that "exact" is always possible.

use super::{PlanRequest, WarmStart};
use crate::limits::{Limits, flight_times};
use crate::model::simulate;
use crate::objective::Weights;
use crate::params::Params;
use crate::state::DiskState;

/// A small deterministic generator (SplitMix64), so sets repeat exactly.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// From a seed.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
}

/// One benchmark case: a request, and the controls that made its goal.
#[derive(Debug, Clone)]
pub struct Case {
    /// The request (fast method, default options).
    pub request: PlanRequest,
    /// The controls whose simulation is the goal.
    pub truth: Vec<f64>,
}

/// `n` reachable N-bat requests from seed `seed`: random states in the
/// batter's workspace, random feasible controls, the goal their result.
/// Three-bat cases use the full weights of section 5.3.
pub fn reachable(n: usize, bats: usize, seed: u64) -> Vec<Case> {
    let params = Params::paper();
    let limits = Limits::default();
    let mut rng = Rng::new(seed);
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let z0 = DiskState::from_array([
            rng.range(20.0, 50.0),
            rng.range(25.0, 55.0),
            rng.range(-3.0, 3.0),
            rng.range(-10.0, 10.0),
            rng.range(-10.0, 20.0),
            rng.range(-10.0, 10.0),
        ]);
        let mut u = Vec::with_capacity(2 * bats + 1);
        for _ in 0..bats {
            u.push(rng.range(0.5, 1.6));
            u.push(rng.range(-0.3, 1.5));
        }
        u.push(rng.range(0.3, 1.2));
        let Ok(t) = simulate(&params, &z0, &u) else {
            continue;
        };
        if !limits.is_feasible(flight_times(&u), &t.impacts) {
            continue;
        }
        let mut request = PlanRequest::new(z0, t.final_state, bats);
        request.weights = Some(if bats == 1 {
            Weights::ONE_BAT
        } else {
            Weights::THREE_BAT
        });
        out.push(Case { request, truth: u });
    }
    out
}

/// The request `dt` seconds later along the disk's flight, with the
/// estimate off by `dx` cm in x and `dv` cm/s in yd, warm-started from
/// `previous` (controls and objective of the plan being continued).
pub fn perturbed(
    req: &PlanRequest,
    previous: &[f64],
    objective: f64,
    dt: f64,
    dx: f64,
    dv: f64,
) -> PlanRequest {
    let mut r = req.clone();
    r.state = crate::model::flight(&req.params, &req.state, dt);
    r.state.x += dx;
    r.state.yd += dv;
    r.warm = Some(WarmStart {
        events: Vec::new(),
        controls: previous.to_vec(),
        elapsed: dt,
        objective,
    });
    r
}
