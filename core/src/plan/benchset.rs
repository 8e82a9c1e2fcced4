//! Seeded sets of plan requests for benchmarks: goals reachable by
//! construction (the forward simulation of random feasible controls from
//! random states), so that "exact" is always possible.

use super::{Plan, PlanRequest, WarmStart};
use crate::limits::{Limits, flight_times};
use crate::model::simulate;
use crate::objective::Weights;
use crate::params::Params;
use crate::state::DiskState;

use crate::rng::Rng;

/// `n` one-bat requests of `flatland bench`: drops from rest at random
/// places (x in 15..60, y in 20..60 cm) juggled to the apex (35, 35).
pub fn drops(n: usize, seed: u64) -> Vec<PlanRequest> {
    let mut rng = Rng::new(seed);
    let apex = DiskState::from_array([35.0, 35.0, 0.0, 0.0, 0.0, 0.0]);
    (0..n)
        .map(|_| {
            let z0 = DiskState::from_array([
                rng.range(15.0, 60.0),
                rng.range(20.0, 60.0),
                0.0,
                0.0,
                0.0,
                0.0,
            ]);
            PlanRequest::new(z0, apex, 1)
        })
        .collect()
}

/// The paper's Figure 9 request: from (40, 40, 0, 5, 20, 10) to
/// (35, 35, 0, 0, 0, 2) through three bats, with its weights.
pub fn figure9() -> PlanRequest {
    let mut r = PlanRequest::new(
        DiskState::from_array([40.0, 40.0, 0.0, 5.0, 20.0, 10.0]),
        DiskState::from_array([35.0, 35.0, 0.0, 0.0, 0.0, 2.0]),
        3,
    );
    r.weights = Some(Weights::THREE_BAT);
    r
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
        if !limits.is_feasible(flight_times(&u), &t.impacts, &params) {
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
/// `previous`, the plan being continued ([`WarmStart::from_plan`]).
pub fn perturbed(req: &PlanRequest, previous: &Plan, dt: f64, dx: f64, dv: f64) -> PlanRequest {
    let mut r = req.clone();
    r.state = crate::model::flight(&req.params, &req.state, dt);
    r.state.x += dx;
    r.state.yd += dv;
    r.warm = Some(WarmStart::from_plan(previous, dt).made_from(req.state));
    r
}

/// One hopper benchmark case: a request, and the controls that made its
/// goal.
#[derive(Debug, Clone)]
pub struct HopCase {
    /// The request.
    pub request: super::hop::HopRequest,
    /// The controls whose simulation is the goal.
    pub truth: Vec<f64>,
}

fn random_apex(rng: &mut Rng, xd: (f64, f64)) -> crate::hopper::BodyState {
    crate::hopper::BodyState::from_array([
        rng.range(-20.0, 20.0),
        rng.range(22.0, 40.0),
        0.0,
        rng.range(xd.0, xd.1),
        0.0,
        0.0,
    ])
}

/// `n` reachable hopper requests on flat ground with `hops` hops: random
/// apex states, random feasible controls, the goal their apex. One hop uses
/// the one-hop weights (height and speed), more the N-hop weights.
pub fn hop_flat(n: usize, hops: usize, seed: u64) -> Vec<HopCase> {
    use crate::hopper::{HopLimits, HopperParams, Terrain, simulate_hops};
    let params = HopperParams::default();
    let limits = HopLimits::default();
    let terrain = Terrain::flat();
    let mut rng = Rng::new(seed);
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let z0 = random_apex(&mut rng, (-15.0, 15.0));
        let mut u = Vec::with_capacity(2 * hops);
        for _ in 0..hops {
            u.push(rng.range(-0.4, 0.4));
            u.push(rng.range(0.6, 1.2));
        }
        let Ok(t) = simulate_hops(&params, &terrain, &z0, &u) else {
            continue;
        };
        if !limits.is_feasible(&t.hops, &params, None) || t.apex.y > 80.0 {
            continue;
        }
        let request = super::hop::HopRequest::new(z0, t.apex, hops);
        out.push(HopCase { request, truth: u });
    }
    out
}

/// `n` reachable stepping-stone courses of `hops` hops, each hop on a named
/// stone: stones 3 to 8 cm wide, tops from -4 to 4 cm, gaps of 2 to 12 cm
/// between them, built hop by hop around where random feasible controls put
/// the foot; the goal is the apex after the last hop.
pub fn hop_stones(n: usize, hops: usize, seed: u64) -> Vec<HopCase> {
    use crate::hopper::{HopLimits, HopperParams, Stone, Terrain, hop_step, simulate_hops};
    let params = HopperParams::default();
    let limits = HopLimits::default();
    let margin = limits.spec().edge_margin;
    let mut rng = Rng::new(seed);
    let mut out = Vec::with_capacity(n);
    'case: while out.len() < n {
        let z0 = random_apex(&mut rng, (6.0, 16.0));
        let mut stones: Vec<Stone> = Vec::new();
        let mut u = Vec::with_capacity(2 * hops);
        let mut z = z0;
        let mut t = 0.0;
        for k in 0..hops {
            let mut placed = false;
            for _try in 0..20 {
                let alpha = rng.range(-0.2, 0.3);
                let e = rng.range(0.8, 1.2);
                let top = rng.range(-4.0, 4.0);
                let gap = rng.range(2.0, 12.0);
                let from = stones.last().map_or(f64::NEG_INFINITY, |s| s.x_right + gap);
                let mut trial = stones.clone();
                trial.push(Stone {
                    x_left: from,
                    x_right: f64::INFINITY,
                    top,
                });
                let Ok(terrain) = Terrain::new(trial) else {
                    continue;
                };
                let Ok(h) = hop_step(&params, &terrain, &z, t, alpha, e, k + 1) else {
                    continue;
                };
                if h.stone != k {
                    continue;
                }
                let width = rng.range(3.0, 8.0);
                let inside = rng.range(margin + 0.3, width - margin - 0.3);
                let x_left = h.foot_x - inside;
                if x_left < from {
                    continue;
                }
                stones.push(Stone {
                    x_left,
                    x_right: x_left + width,
                    top,
                });
                u.push(alpha);
                u.push(e);
                z = h.post;
                t = h.time;
                placed = true;
                break;
            }
            if !placed {
                continue 'case;
            }
        }
        let Ok(terrain) = Terrain::new(stones) else {
            continue;
        };
        let footholds: Vec<usize> = (0..hops).collect();
        let Ok(tr) = simulate_hops(&params, &terrain, &z0, &u) else {
            continue;
        };
        if !limits.is_feasible(&tr.hops, &params, Some(&footholds)) {
            continue;
        }
        let mut request = super::hop::HopRequest::new(z0, tr.apex, hops);
        request.terrain = terrain;
        request.footholds = Some(footholds);
        out.push(HopCase { request, truth: u });
    }
    out
}

/// The hopper request `dt` s later on the same flight, off by `dx` cm in x
/// and `dv` cm/s in yd, warm-started from `previous` (the plan's controls,
/// objective and touchdown times).
pub fn hop_perturbed(
    req: &super::hop::HopRequest,
    previous: &super::hop::HopPlan,
    dt: f64,
    dx: f64,
    dv: f64,
) -> super::hop::HopRequest {
    let mut r = req.clone();
    r.state = crate::hopper::body_flight(req.params.gravity(), &req.state, dt);
    r.state.x += dx;
    r.state.yd += dv;
    r.warm = Some(WarmStart::from_hop_plan(previous, dt));
    r
}
