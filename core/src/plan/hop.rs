//! The hopper as a system of the planner: its planning problem (model,
//! goal, limits behind a control vector of fixed size M = 2N), its seeds,
//! and its request and plan. The optimiser, the warm start and the
//! multi-start driver are the disk's (`search`, `lm`).
//!
//! Residuals (R = 6 + 5 MAX_HOPS + 2 MAX_HOPS):
//!
//! - 6: the weighted apex error, sqrt(c_i) (apex_i - goal_i), with the
//!   hopper's rho on the angular terms and phi mod 2 pi;
//! - 5 per hop, zero unless a limit is near: the flight above its minimum,
//!   the foot inside its stone's edges, the leg clear of slipping, the leg
//!   compressing at touchdown, the body rising after it;
//! - 2 per hop: alpha and e inside their box.
//!
//! Seeds: a beam search hop by hop. At each hop the candidates are a spread
//! of leg angles (for a foothold, only angles that put the foot on the
//! named stone, found from the touchdown geometry) times a spread of e,
//! plus a Raibert-style inverse hop: the (alpha, e) whose impulse turns the
//! touchdown velocity into the velocity that reaches the next target apex
//! (exact for d = 0, where the impulse is lambda n through the centre of
//! mass: n is along the velocity change, lambda its length). Partial
//! sequences are ranked by how close their apex is to a target apex
//! interpolated toward the goal and, with footholds, how central a leg
//! angle the next stone needs; the best few full sequences seed
//! Levenberg–Marquardt.

use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

use std::sync::Arc;

use super::search::{
    After, Candidate, Fallback, StartFn, Task, check_warm, clamp, dual_controls, multi_start,
    multi_start_pooled, split_dual, warm_then_cold,
};
use super::seeds::Seeds;
use super::{Infeasibility, PlanError, PlannerOptions, Termination, WarmOutcome, WarmStart, lm};
use crate::dual::Dual;
use crate::hopper::{
    BodyState, Hop, HopError, HopForward, HopLimits, HopViolation, HopperParams, MAX_HOPS, Terrain,
    apex_after, hop_forward, hop_step, simulate_hops, swing_gap,
};
use crate::objective::{EXACT, Weights, objective, residual_scales, scaled_residuals};
use crate::real::Real;

/// Residual rows of the hopper problem.
pub(super) const HOP_ROWS: usize = 6 + 5 * MAX_HOPS + 2 * MAX_HOPS + MAX_HOPS;

/// Margin residuals: zero inside the band, growing to MARGIN_WEIGHT across.
const MARGIN_WEIGHT: f64 = 2.0;
/// Band above the minimum flight, s.
const FLIGHT_BAND: f64 = 0.02;
/// Band inside the stone's edges beyond the margin, cm.
const EDGE_BAND: f64 = 0.5;
/// Band of leg angle inside the slip angle atan(mu), rad.
const SLIP_BAND: f64 = 0.02;
/// The hip should meet the ground along the leg at least this fast, cm/s.
const COMPRESS_BAND: f64 = 5.0;
/// The body should leave at least this fast upward, cm/s.
const RISE_BAND: f64 = 5.0;
/// Band inside alpha's and e's box.
const BOX_BAND: f64 = 0.02;
/// Band of the leg's sweep above the swing clearance, cm.
const SWING_BAND: f64 = 0.3;
/// Largest change of alpha and of e in one iteration.
const MAX_DALPHA: f64 = 0.1;
const MAX_DE: f64 = 0.15;

/// Default weights: N hops, apex x, height and forward speed.
pub const HOP_WEIGHTS: Weights = Weights::HOPS;
/// Default weights: one hop, height and forward speed.
pub const ONE_HOP_WEIGHTS: Weights = Weights::ONE_HOP;

/// A request for a hopper plan: from `state` through `hops` hops to the
/// apex `goal`.
#[derive(Debug, Clone, PartialEq)]
pub struct HopRequest {
    /// The body's state now.
    pub state: BodyState,
    /// The apex wanted after the last hop.
    pub goal: BodyState,
    /// Weights; `None`: (4, 4, 0, 1, 0, 0) for N hops, (0, 4, 0, 1, 0, 0)
    /// for one.
    pub weights: Option<Weights>,
    /// Number of hops, 1..=MAX_HOPS.
    pub hops: usize,
    /// Model parameters.
    pub params: HopperParams,
    /// Feasible region.
    pub limits: HopLimits,
    /// The ground.
    pub terrain: Terrain,
    /// Optionally, the stone each hop must land on (at least `hops` long).
    pub footholds: Option<Vec<usize>>,
    /// Previous solution, if any.
    pub warm: Option<WarmStart>,
    /// Most model evaluations; `None`: unlimited.
    pub max_evaluations: Option<u64>,
    /// Search sizes (fast_starts, max_iterations are used).
    pub options: PlannerOptions,
}

impl HopRequest {
    /// A request with default parameters and limits on flat ground.
    pub fn new(state: BodyState, goal: BodyState, hops: usize) -> Self {
        Self {
            state,
            goal,
            weights: None,
            hops,
            params: HopperParams::default(),
            limits: HopLimits::default(),
            terrain: Terrain::flat(),
            footholds: None,
            warm: None,
            max_evaluations: None,
            options: PlannerOptions::default(),
        }
    }

    /// The weights in force.
    pub fn effective_weights(&self) -> Weights {
        self.weights.unwrap_or(if self.hops == 1 {
            Weights::ONE_HOP
        } else {
            Weights::HOPS
        })
    }

    /// The footholds of the plan's hops, if any.
    pub fn footholds(&self) -> Option<&[usize]> {
        self.footholds
            .as_deref()
            .map(|f| &f[..self.hops.min(f.len())])
    }
}

/// A hopper plan.
#[derive(Debug, Clone, PartialEq)]
pub struct HopPlan {
    /// (alpha_1, e_1, ..., alpha_N, e_N).
    pub controls: Vec<f64>,
    /// g(apex, goal).
    pub objective: f64,
    /// g <= 1e-9.
    pub exact: bool,
    /// Every limit holds.
    pub feasible: bool,
    /// The limits broken.
    pub violations: Vec<HopViolation>,
    /// Each planned hop.
    pub hops: Vec<Hop>,
    /// The apex after the last hop.
    pub apex: BodyState,
    /// When it is reached, s after the request's state.
    pub apex_time: f64,
    /// Model evaluations spent.
    pub evaluations: u64,
    /// Optimiser iterations.
    pub iterations: u64,
    /// Why the search stopped.
    pub termination: Termination,
    /// How the warm start went.
    pub warm: WarmOutcome,
    /// The weights used.
    pub weights: Weights,
}

/// What stops every hopper candidate, counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct HopInfeasibility {
    /// The foot landed on no stone.
    pub no_stone: u32,
    /// The leg could not be set (foot at or below a stone's top).
    pub leg_blocked: u32,
    /// The leg was not compressing at touchdown.
    pub not_compressing: u32,
    /// The body did not rise after a hop.
    pub no_apex: u32,
    /// A flight shorter than the minimum.
    pub min_flight: u32,
    /// The foot too near its stone's edge.
    pub edge: u32,
    /// The foot slipped.
    pub slip: u32,
    /// The foot on another stone than its foothold.
    pub foothold: u32,
    /// The leg could not swing between two hops clear of the stones.
    #[serde(default)]
    pub swing: u32,
}

impl HopInfeasibility {
    /// Add another tally (a helper thread's starts) to this one.
    pub(crate) fn add(&mut self, o: &Self) {
        self.no_stone += o.no_stone;
        self.leg_blocked += o.leg_blocked;
        self.not_compressing += o.not_compressing;
        self.no_apex += o.no_apex;
        self.min_flight += o.min_flight;
        self.edge += o.edge;
        self.slip += o.slip;
        self.foothold += o.foothold;
        self.swing += o.swing;
    }
}

impl HopInfeasibility {
    fn count_error(&mut self, e: &HopError) {
        match e {
            HopError::NoStone { .. } => self.no_stone += 1,
            HopError::LegBlocked { .. } => self.leg_blocked += 1,
            HopError::NotCompressing { .. } => self.not_compressing += 1,
            HopError::NoApex { .. } => self.no_apex += 1,
            _ => {}
        }
    }
    fn count_violation(&mut self, v: &HopViolation) {
        match v {
            HopViolation::MinFlight { .. } => self.min_flight += 1,
            HopViolation::Edge { .. } => self.edge += 1,
            HopViolation::Slip { .. } => self.slip += 1,
            HopViolation::Foothold { .. } => self.foothold += 1,
            HopViolation::Swing { .. } => self.swing += 1,
            HopViolation::Alpha { .. } | HopViolation::Restitution { .. } => {}
        }
    }
    /// The reason that stopped the most candidates.
    pub fn dominant(&self) -> &'static str {
        [
            (
                self.foothold,
                "the foot lands on another stone than its foothold",
            ),
            (self.no_stone, "the foot lands on no stone"),
            (self.edge, "the foot lands too near its stone's edge"),
            (
                self.leg_blocked,
                "the leg cannot be set above the stone under it",
            ),
            (
                self.not_compressing,
                "the leg is not compressing at touchdown",
            ),
            (self.no_apex, "the body does not rise after a hop"),
            (self.min_flight, "a flight shorter than the minimum"),
            (self.slip, "the foot slips"),
            (
                self.swing,
                "the leg cannot swing between hops clear of the stones",
            ),
        ]
        .iter()
        .max_by_key(|(n, _)| *n)
        .map_or("nothing tried", |(_, s)| s)
    }
}

pub(super) struct HopProblem<'a, const N: usize, const M: usize> {
    params: &'a HopperParams,
    limits: &'a HopLimits,
    terrain: &'a Terrain,
    footholds: Option<&'a [usize]>,
    z0: BodyState,
    goal: BodyState,
    weights: Weights,
    /// Seeds are ranked without the orientation term (as for the disk).
    seed_weights: Weights,
    /// The objective residuals' factors (`objective::residual_scales` of
    /// `weights`), made once, as the disk's problem makes them.
    scales: [f64; 6],
    evaluations: u64,
    budget: u64,
    refused: HopInfeasibility,
    lower: SVector<f64, M>,
    upper: SVector<f64, M>,
    margins: bool,
    /// The leg angle beyond which the foot slips, atan(mu).
    slip_alpha: f64,
}

impl<'a, const N: usize, const M: usize> HopProblem<'a, N, M> {
    fn new(req: &'a HopRequest) -> Self {
        debug_assert_eq!(M, 2 * N);
        let s = req.limits.spec();
        let mut lower = SVector::<f64, M>::zeros();
        let mut upper = SVector::<f64, M>::zeros();
        for k in 0..N {
            lower[2 * k] = -s.max_abs_alpha;
            upper[2 * k] = s.max_abs_alpha;
            lower[2 * k + 1] = s.min_restitution;
            upper[2 * k + 1] = s.max_restitution;
        }
        let weights = req.effective_weights();
        let mut c = weights.get();
        c[2] = 0.0;
        Self {
            params: &req.params,
            limits: &req.limits,
            terrain: &req.terrain,
            footholds: req.footholds(),
            z0: req.state,
            goal: req.goal,
            weights,
            seed_weights: Weights::new(c).unwrap_or(weights),
            scales: residual_scales(&weights, req.params.gyration_sq()),
            evaluations: 0,
            budget: req.max_evaluations.unwrap_or(u64::MAX),
            refused: HopInfeasibility::default(),
            lower,
            upper,
            margins: false,
            slip_alpha: req.params.friction().atan(),
        }
    }

    fn controls<T: Real>(u: &[T; M]) -> [(T, T); N] {
        core::array::from_fn(|k| (u[2 * k], u[2 * k + 1]))
    }

    fn eval(&mut self, u: &SVector<f64, M>) -> Result<HopForward<f64, N>, HopError> {
        self.evaluations += 1;
        let a: [f64; M] = (*u).into();
        hop_forward(self.params, self.terrain, &self.z0, &Self::controls(&a))
    }

    fn cost(&self, apex: &BodyState, w: &Weights) -> f64 {
        objective(w, self.params.gyration_sq(), apex, &self.goal)
    }

    fn feasible(&self, hops: &[Hop]) -> bool {
        self.limits.is_feasible(hops, self.params, self.footholds)
    }

    fn rows<T: Real>(&self, u: &[T; M], fwd: &HopForward<T, N>) -> [T; HOP_ROWS] {
        let mut out = [T::cst(0.0); HOP_ROWS];
        let r = scaled_residuals(&self.scales, &fwd.apex, &self.goal);
        out[..6].copy_from_slice(&r);
        if !self.margins {
            return out;
        }
        let s = self.limits.spec();
        let band = |value: T, inner: f64, width: f64, below: bool| -> T {
            // Zero inside; linear to MARGIN_WEIGHT across the band.
            let v = value.re();
            if below && v < inner {
                (T::cst(inner) - value) * (MARGIN_WEIGHT / width)
            } else if !below && v > inner {
                (value - inner) * (MARGIN_WEIGHT / width)
            } else {
                T::cst(0.0)
            }
        };
        for (k, h) in fwd.hops.iter().enumerate() {
            let row = 6 + 5 * k;
            out[row] = band(h.flight, s.min_flight + FLIGHT_BAND, FLIGHT_BAND, true);
            let stone = self.terrain.stones()[h.stone];
            let inner = s.edge_margin + EDGE_BAND;
            if h.edge_distance < inner {
                out[row + 1] = if h.foot_x.re() - stone.x_left <= stone.x_right - h.foot_x.re() {
                    band(h.foot_x - stone.x_left, inner, EDGE_BAND, true)
                } else {
                    band(-h.foot_x + stone.x_right, inner, EDGE_BAND, true)
                };
            }
            let a = if h.alpha.re() < 0.0 {
                -h.alpha
            } else {
                h.alpha
            };
            out[row + 2] = band(a, self.slip_alpha - SLIP_BAND, SLIP_BAND, false);
            out[row + 3] = band(h.compression, -COMPRESS_BAND, COMPRESS_BAND, false);
            out[row + 4] = band(h.post.yd, RISE_BAND, RISE_BAND, true);
        }
        // The leg's sweep at the apex before hops 2.. (HopViolation::Swing):
        // the apex in T from the liftoff before, the stones below it fixed
        // (floor = hip height - swing_room, exact in f64).
        let (g, l, d) = (
            self.params.gravity(),
            self.params.leg_length(),
            self.params.hip_offset(),
        );
        for k in 1..N {
            let (before, h) = (&fwd.hops[k - 1], &fwd.hops[k]);
            if !h.swing_room.is_finite() {
                continue;
            }
            let (apex, _) = apex_after(g, &before.post, before.time);
            let hip_y = apex.y + apex.phi.sin_cos().1 * d;
            let floor = hip_y.re() - h.swing_room;
            let lowest = if before.alpha.re() * h.alpha.re() <= 0.0 {
                T::cst(l)
            } else if before.alpha.re().abs() < h.alpha.re().abs() {
                before.alpha.sin_cos().1 * l
            } else {
                h.alpha.sin_cos().1 * l
            };
            out[6 + 7 * MAX_HOPS + k] = band(
                hip_y - lowest - floor,
                s.swing_clearance + SWING_BAND,
                SWING_BAND,
                true,
            );
        }
        for (i, &ui) in u.iter().enumerate() {
            let row = 6 + 5 * MAX_HOPS + i;
            let (lo, hi) = (self.lower[i] + BOX_BAND, self.upper[i] - BOX_BAND);
            out[row] = if ui.re() < lo {
                band(ui, lo, BOX_BAND, true)
            } else {
                band(ui, hi, BOX_BAND, false)
            };
        }
        out
    }
}

impl<const N: usize, const M: usize> Task<M, HOP_ROWS> for HopProblem<'_, N, M> {
    fn set_margins(&mut self, on: bool) {
        self.margins = on;
    }

    fn eval_feasible(&mut self, u: &SVector<f64, M>) -> Option<(f64, f64)> {
        match self.eval(u) {
            Ok(fwd) => {
                if !self.feasible(&fwd.hops) {
                    let (params, footholds) = (self.params, self.footholds);
                    let refused = &mut self.refused;
                    self.limits
                        .for_each_violation(&fwd.hops, params, footholds, |v| {
                            refused.count_violation(&v)
                        });
                    return None;
                }
                let cost = self.cost(&fwd.apex, &self.weights);
                if !cost.is_finite() {
                    return None;
                }
                let merit = if self.margins {
                    let a: [f64; M] = (*u).into();
                    self.rows(&a, &fwd).iter().map(|r| r * r).sum()
                } else {
                    cost
                };
                Some((cost, merit))
            }
            Err(e) => {
                self.refused.count_error(&e);
                None
            }
        }
    }

    fn residuals_jacobian(
        &mut self,
        u: &SVector<f64, M>,
    ) -> Option<(SVector<f64, HOP_ROWS>, SMatrix<f64, HOP_ROWS, M>)> {
        self.evaluations += 1;
        let ud = dual_controls(u);
        let z0 = BodyState::<Dual<M>>::lift(&self.z0);
        let fwd = hop_forward(self.params, self.terrain, &z0, &Self::controls(&ud)).ok()?;
        split_dual(&self.rows(&ud, &fwd))
    }

    fn project(&self, u: &SVector<f64, M>) -> SVector<f64, M> {
        clamp(u, &self.lower, &self.upper)
    }

    fn exhausted(&self) -> bool {
        self.evaluations >= self.budget
    }

    fn max_step(&self, i: usize) -> f64 {
        if i % 2 == 0 { MAX_DALPHA } else { MAX_DE }
    }

    /// The hopper's first start runs alone on the caller: it usually
    /// decides, and a start on a helper's thread builds its problem from a
    /// copy of the request. Sharing it was 1 to 5 % slower (200 of seeds 11
    /// and 23, best of 9, one helper: 3 hops on flat ground median 84.9 and
    /// 88.9 us alone against 87.3 and 91.0 shared; 4 hops on stones 493.0
    /// and 789.6 against 502.9 and 829.5), where the disk's was 5 to 18 %
    /// faster (see `search::multi_start_pooled`).
    fn share_first_start(&self) -> bool {
        false
    }
}

// ---- seeds ----

/// Partial sequences kept per hop: on open ground, and with footholds
/// (where many partial sequences cannot reach the next stone).
const BEAM_OPEN: usize = 6;
const BEAM: usize = 12;
/// A partial sequence's score below this still reaches its next stone
/// (the reach penalty's outside term under a tenth of a leg).
const REACHES: f64 = 100.0;
/// Leg angles tried per hop.
const ALPHAS: usize = 7;
/// Values of e tried per hop.
const RESTS: usize = 5;
/// Candidates per beam entry: the grid, the inverse hop, and with
/// footholds an aimed e per leg angle.
const PER_ENTRY: usize = ALPHAS * RESTS + 1 + ALPHAS;

#[derive(Clone, Copy)]
struct Partial<const M: usize> {
    z: BodyState,
    t: f64,
    u: [f64; M],
}

/// The (alpha, e) that turn the touchdown velocity after setting the leg
/// at `alpha` into `v_want`: n along the change of velocity, lambda its
/// length, e = lambda / -c_n - 1 (exact for d = 0). Iterated: the
/// touchdown velocity depends on alpha through the foot's height.
fn inverse_hop<const N: usize, const M: usize>(
    prob: &mut HopProblem<'_, N, M>,
    z: &BodyState,
    want_height: f64,
    want_xd: f64,
    hop: usize,
) -> Option<(f64, f64)> {
    let g = prob.params.gravity();
    let (lo_a, hi_a) = (prob.lower[0], prob.upper[0]);
    let (lo_e, hi_e) = (prob.lower[1], prob.upper[1]);
    let mut alpha = 0.0;
    let mut e = 1.0;
    for _ in 0..3 {
        prob.evaluations += 1;
        let h = hop_step(prob.params, prob.terrain, z, 0.0, alpha, e, hop).ok()?;
        let rise = want_height - h.pre.y;
        let vy = if rise > 0.0 {
            (-2.0 * g * rise).sqrt()
        } else {
            1.0
        };
        let (dvx, dvy) = (want_xd - h.pre.xd, vy - h.pre.yd);
        let len = dvx.hypot(dvy);
        if !(len > 0.0) {
            return None;
        }
        alpha = (-dvx).atan2(dvy).clamp(lo_a, hi_a);
        let (s, c) = alpha.sin_cos();
        let c_n = -s * h.pre.xd + c * h.pre.yd;
        if !(c_n < 0.0) {
            return None;
        }
        // lambda is the velocity change's component along n.
        let lambda = -s * dvx + c * dvy;
        e = (lambda / -c_n - 1.0).clamp(lo_e, hi_e);
    }
    Some((alpha, e))
}

/// Leg angles that put the foot on `stone` (inside its margin) for a hop
/// from `z`: `count` spread over the interval found by scanning.
fn foothold_alphas<const N: usize, const M: usize>(
    prob: &mut HopProblem<'_, N, M>,
    z: &BodyState,
    stone: usize,
    hop: usize,
    out: &mut [f64; ALPHAS],
) -> usize {
    const SCAN: usize = 25;
    let (lo, hi) = (prob.lower[0], prob.upper[0]);
    let margin = prob.limits.spec().edge_margin;
    let mut first = None;
    let mut last = None;
    for i in 0..SCAN {
        let a = lo + (hi - lo) * i as f64 / (SCAN - 1) as f64;
        prob.evaluations += 1;
        if let Ok(h) = hop_step(prob.params, prob.terrain, z, 0.0, a, prob.upper[1], hop) {
            if h.stone == stone && h.edge_distance >= margin {
                first.get_or_insert(a);
                last = Some(a);
            }
        }
    }
    let (Some(a0), Some(a1)) = (first, last) else {
        return 0;
    };
    // Widen by half a scan step each side, still within the box.
    let step = (hi - lo) / (SCAN - 1) as f64;
    let (a0, a1) = ((a0 - 0.4 * step).max(lo), (a1 + 0.4 * step).min(hi));
    for (i, o) in out.iter_mut().enumerate() {
        *o = a0 + (a1 - a0) * (i as f64 + 0.5) / ALPHAS as f64;
    }
    ALPHAS
}

/// The seeds: a beam search over hops (see the module's docs).
fn hop_seeds<const N: usize, const M: usize>(
    prob: &mut HopProblem<'_, N, M>,
    starts: usize,
) -> Seeds<M> {
    let g = prob.params.gravity();
    let mut seeds = Seeds::new(starts);
    let mut beam = [Partial::<M> {
        z: prob.z0,
        t: 0.0,
        u: [0.0; M],
    }; BEAM];
    let mut beam_len = 1;
    let (lo_e, hi_e) = (prob.lower[1], prob.upper[1]);
    let mut rests = [0.0; RESTS];
    for (i, r) in rests.iter_mut().enumerate() {
        *r = lo_e + (hi_e - lo_e) * (i as f64 + 0.5) / RESTS as f64;
    }
    let goal = prob.goal;
    let w = prob.weights.get();
    for k in 0..N {
        let mut next = [(
            f64::INFINITY,
            Partial::<M> {
                z: prob.z0,
                t: 0.0,
                u: [0.0; M],
            },
        ); BEAM * PER_ENTRY];
        let mut n_next = 0;
        let remaining = (N - k) as f64;
        for &p in beam.iter().take(beam_len) {
            // The apex this hop should aim for: the goal's height, and a
            // forward speed that covers the remaining distance (when x is
            // weighted) or the goal's speed.
            let (apex_now, _) = if p.z.yd > 0.0 {
                apex_after(g, &p.z, 0.0)
            } else {
                (p.z, 0.0)
            };
            let hop_time = 2.0 * (2.0 * (goal.y - prob.params.leg_length()).max(1.0) / -g).sqrt();
            // The height: the energy still to shed or gain, spread evenly
            // over the hops left (a target of the goal's height at once
            // leaves a low goal's later hops no room to swing the leg).
            let want_y = apex_now.y + (goal.y - apex_now.y) / remaining;
            let want_xd = if w[0] > 0.0 && k + 1 < N {
                let spread = (goal.x - apex_now.x) / (remaining * hop_time);
                0.5 * (spread + goal.xd)
            } else {
                goal.xd
            };
            let mut alphas = [0.0; ALPHAS];
            let n_alpha = match prob.footholds.and_then(|f| f.get(k)) {
                Some(&stone) => {
                    let n = foothold_alphas(prob, &p.z, stone, k + 1, &mut alphas);
                    if n == 0 {
                        prob.refused.foothold += 1;
                    }
                    n
                }
                None => {
                    let (lo, hi) = (prob.lower[0], prob.upper[0]);
                    for (i, a) in alphas.iter_mut().enumerate() {
                        *a = lo + (hi - lo) * (i as f64 + 0.5) / ALPHAS as f64;
                    }
                    ALPHAS
                }
            };
            let inverse = inverse_hop(prob, &p.z, want_y, want_xd, k + 1);
            let mut aimed = [None; ALPHAS];
            if let Some(&next) = prob.footholds.and_then(|f| f.get(k + 1)) {
                for (a, &alpha) in aimed.iter_mut().zip(&alphas[..n_alpha]) {
                    *a = aimed_restitution(prob, &p.z, alpha, k + 1, next).map(|e| (alpha, e));
                }
            }
            let grid = (0..n_alpha).flat_map(|i| rests.iter().map(move |&e| (i, e)));
            let aimed = aimed.into_iter().flatten();
            for (alpha, e) in grid
                .map(|(i, e)| (alphas[i], e))
                .chain(inverse)
                .chain(aimed)
            {
                prob.evaluations += 1;
                let h = match hop_step(prob.params, prob.terrain, &p.z, p.t, alpha, e, k + 1) {
                    Ok(h) => h,
                    Err(err) => {
                        prob.refused.count_error(&err);
                        continue;
                    }
                };
                let before = k.checked_sub(1).map(|j| p.u[2 * j]);
                if !hop_ok(prob, &h, k, before) {
                    continue;
                }
                let mut u = p.u;
                u[2 * k] = alpha;
                u[2 * k + 1] = e;
                let (apex, _) = apex_after(g, &h.post, h.time);
                let score = if k + 1 == N {
                    prob.cost(&apex, &prob.seed_weights)
                } else {
                    // Distance to the target apex, and the next foothold's
                    // demand on the leg.
                    let mut s = w[1].max(1.0) * (apex.y - want_y).powi(2)
                        + w[3].max(0.5) * (apex.xd - want_xd).powi(2);
                    if let Some(&stone) = prob.footholds.and_then(|f| f.get(k + 1)) {
                        // With footholds, reaching the next stone comes
                        // first: the span of foot positions the leg's range
                        // gives from this apex (d = 0 geometry) must hold
                        // the stone's centre.
                        // The leg must also swing to it clear of the
                        // stones.
                        let reach = swing_range(prob, &apex, alpha)
                            .map_or(1e4, |r| reach_penalty(prob, &apex, stone, r));
                        s = 1e-3 * s + 100.0 * reach;
                    }
                    s
                };
                if score.is_finite() {
                    next[n_next] = (
                        score,
                        Partial {
                            z: h.post,
                            t: h.time,
                            u,
                        },
                    );
                    n_next += 1;
                }
            }
        }
        if n_next == 0 {
            return seeds;
        }
        if k + 1 == N {
            for (score, p) in &next[..n_next] {
                let mut u = [0.0; M];
                u.copy_from_slice(&p.u);
                seeds.insert(*score, &u);
            }
            return seeds;
        }
        let slice = &mut next[..n_next];
        slice.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        let cap = if prob.footholds.is_some() {
            BEAM
        } else {
            BEAM_OPEN
        };
        beam_len = n_next.min(cap);
        if n_next > cap {
            // Half the beam by score, half by energy among the rest (with
            // footholds, those that still reach the next stone first): a
            // long jump or a fast goal later needs energy that the hops
            // before must build up, which a one-hop lookahead does not
            // see.
            let energy = |z: &BodyState| -g * z.y + 0.5 * (z.xd * z.xd + z.yd * z.yd);
            let rest = &mut slice[cap / 2..];
            rest.sort_unstable_by(|a, b| {
                let (ra, rb) = (a.0 < REACHES, b.0 < REACHES);
                rb.cmp(&ra)
                    .then_with(|| energy(&b.1.z).total_cmp(&energy(&a.1.z)))
            });
        }
        for (b, (_, p)) in beam.iter_mut().zip(slice.iter()).take(beam_len) {
            *b = *p;
        }
    }
    seeds
}

/// The leg angles the next hop may use after a hop at `alpha` with its
/// apex at `apex`: all of the box when the leg can swing through the
/// vertical clear of the stones below the apex; otherwise only angles of
/// the same sign at least as far from the vertical as the lowest sweep
/// allows (see `swing_gap`); `None` when none can. The d = 0 geometry.
fn swing_range<const N: usize, const M: usize>(
    prob: &HopProblem<'_, N, M>,
    apex: &BodyState,
    alpha: f64,
) -> Option<(f64, f64)> {
    let l = prob.params.leg_length();
    let amax = prob.upper[0];
    let room = apex.y - prob.terrain.highest_within(apex.x, l);
    let clear = (room - prob.limits.spec().swing_clearance) / l;
    if clear >= 1.0 {
        return Some((-amax, amax));
    }
    let amin = clear.clamp(-1.0, 1.0).acos();
    if alpha.abs() < amin || amin > amax {
        return None;
    }
    Some(if alpha > 0.0 {
        (amin, amax)
    } else {
        (-amax, -amin)
    })
}

/// How far the centre of `stone` is outside the foot positions the leg's
/// angles in `range` reach from `apex` (0 inside), in leg lengths,
/// squared, plus a small term for how far from the range's middle it is:
/// the d = 0 geometry, a heuristic for ranking seeds.
fn reach_penalty<const N: usize, const M: usize>(
    prob: &HopProblem<'_, N, M>,
    apex: &BodyState,
    stone: usize,
    range: (f64, f64),
) -> f64 {
    let Some((lo, mid, hi, target)) = foot_reach(prob, apex, stone, range) else {
        return 1e3;
    };
    let l = prob.params.leg_length();
    let outside = (lo - target).max(target - hi).max(0.0) / l;
    100.0 * outside * outside + 0.1 * ((target - mid) / l).powi(2)
}

/// From `apex`, where the foot lands on `stone`'s height with the leg at
/// either end of `range` and at its middle (lowest and highest first, then
/// the middle), and the point of the stone to aim at (its centre): (lo,
/// mid, hi, target). The d = 0 geometry; `None` when the stone's top is
/// above the foot.
fn foot_reach<const N: usize, const M: usize>(
    prob: &HopProblem<'_, N, M>,
    apex: &BodyState,
    stone: usize,
    range: (f64, f64),
) -> Option<(f64, f64, f64, f64)> {
    let st = prob.terrain.stones()[stone];
    let g = prob.params.gravity();
    let l = prob.params.leg_length();
    let foot = |a: f64| {
        let (s, c) = a.sin_cos();
        let drop = apex.y - l * c - st.top;
        (drop > 0.0).then(|| apex.x + apex.xd * (2.0 * drop / -g).sqrt() + l * s)
    };
    let (lo, mid, hi) = (
        foot(range.0)?,
        foot(0.5 * (range.0 + range.1))?,
        foot(range.1)?,
    );
    let target = if st.x_left.is_finite() && st.x_right.is_finite() {
        0.5 * (st.x_left + st.x_right)
    } else if st.x_left.is_finite() {
        st.x_left + 2.0
    } else if st.x_right.is_finite() {
        st.x_right - 2.0
    } else {
        mid
    };
    Some((lo.min(hi), mid, lo.max(hi), target))
}

/// With footholds: the e for this hop (at leg angle `alpha`) after which
/// the middle of the leg angles the next hop may swing to (`swing_range`;
/// the vertical when the apex is high) puts the foot on the centre of the
/// next stone, found
/// by a scan over e's range and bisection. Long jumps between stones leave
/// a narrow band of e, which a grid of e misses.
fn aimed_restitution<const N: usize, const M: usize>(
    prob: &mut HopProblem<'_, N, M>,
    z: &BodyState,
    alpha: f64,
    hop: usize,
    next_stone: usize,
) -> Option<f64> {
    const SCAN: usize = 9;
    let g = prob.params.gravity();
    let (lo_e, hi_e) = (prob.lower[1], prob.upper[1]);
    let miss = |prob: &mut HopProblem<'_, N, M>, e: f64| {
        prob.evaluations += 1;
        let h = hop_step(prob.params, prob.terrain, z, 0.0, alpha, e, hop).ok()?;
        let (apex, _) = apex_after(g, &h.post, 0.0);
        let range = swing_range(prob, &apex, alpha)?;
        let (_, mid, _, target) = foot_reach(prob, &apex, next_stone, range)?;
        Some(mid - target)
    };
    let mut prev: Option<(f64, f64)> = None;
    for i in 0..SCAN {
        let e = lo_e + (hi_e - lo_e) * i as f64 / (SCAN - 1) as f64;
        let Some(m) = miss(prob, e) else {
            prev = None;
            continue;
        };
        if let Some((e0, m0)) = prev {
            if m0.signum() != m.signum() {
                let (mut a, mut fa, mut b) = (e0, m0, e);
                for _ in 0..12 {
                    let c = 0.5 * (a + b);
                    let Some(fc) = miss(prob, c) else { break };
                    if fc.signum() == fa.signum() {
                        a = c;
                        fa = fc;
                    } else {
                        b = c;
                    }
                }
                return Some(0.5 * (a + b));
            }
        }
        prev = Some((e, m));
    }
    None
}

/// This hop's own limits (flight, edge, slip, foothold k), and the swing
/// from the leg angle `before` (the hop before's, if any).
fn hop_ok<const N: usize, const M: usize>(
    prob: &mut HopProblem<'_, N, M>,
    h: &Hop,
    k: usize,
    before: Option<f64>,
) -> bool {
    if let Some(a) = before {
        let l = prob.params.leg_length();
        if swing_gap(l, a, h.alpha, h.swing_room) < prob.limits.spec().swing_clearance {
            prob.refused.swing += 1;
            return false;
        }
    }
    let want = prob.footholds.and_then(|f| f.get(k)).copied();
    let mut ok = true;
    let refused = &mut prob.refused;
    prob.limits.for_each_violation(
        core::slice::from_ref(h),
        prob.params,
        want.as_ref().map(core::slice::from_ref),
        |v| {
            refused.count_violation(&v);
            ok = false;
        },
    );
    ok
}

// ---- the driver ----

/// The hopper's warm shift: hops whose touchdown has passed (by the
/// previous plan's touchdown times, `events`) are dropped and the last
/// (alpha, e) repeated; a state on the same flight keeps the controls as
/// they are (times are not controls). `None` when every hop has passed.
pub(super) fn shift_warm<const M: usize>(w: &WarmStart) -> Option<SVector<f64, M>> {
    let passed = w.events.iter().filter(|&&t| t <= w.elapsed).count();
    let hops = M / 2;
    if passed >= hops || w.controls.len() != M {
        return None;
    }
    let mut u = SVector::<f64, M>::zeros();
    for k in 0..hops {
        let src = (k + passed).min(hops - 1);
        u[2 * k] = w.controls[2 * src];
        u[2 * k + 1] = w.controls[2 * src + 1];
    }
    Some(u)
}

/// One cold start as a pool's thread runs it, on a problem of its own built
/// from a copy of the request (see `problem::start_fn`, the disk's).
fn start_fn<const N: usize, const M: usize>(
    req: &HopRequest,
    max_iterations: usize,
) -> Arc<StartFn<M, (u64, HopInfeasibility)>> {
    let mut req = req.clone();
    req.max_evaluations = None;
    Arc::new(move |u, cut, stop| {
        let mut q = HopProblem::<N, M>::new(&req);
        let c = lm::run_cut(&mut q, u, max_iterations, cut, stop);
        (c, (q.evaluations, q.refused))
    })
}

pub(super) fn solve<const N: usize, const M: usize>(
    req: &HopRequest,
    stop: &mut dyn FnMut() -> bool,
    pool: &super::Pool,
    fallback: Fallback,
) -> Result<HopPlan, PlanError> {
    let mut prob = HopProblem::<N, M>::new(req);
    let opts = &req.options;
    let warm = req.warm.as_ref().map(|w| (shift_warm::<M>(w), w.objective));
    let stop = core::cell::RefCell::new(stop);
    let poll = || (stop.borrow_mut())();
    let (best, warm) = warm_then_cold(
        &mut prob,
        warm,
        fallback,
        |p, u| {
            let u = p.project(&u);
            lm::run(p, u, opts.max_iterations, &mut { poll })
        },
        |p| {
            let seeds = hop_seeds(p, opts.fast_starts.min(if N == 1 { 4 } else { 12 }));
            if pool.helpers() == 0 || req.max_evaluations.is_some() {
                return multi_start(p, seeds.iter(), opts.max_iterations, After::none(), &mut {
                    poll
                });
            }
            multi_start_pooled(
                p,
                seeds.iter(),
                opts.max_iterations,
                After::none(),
                &mut { poll },
                (pool, || start_fn::<N, M>(req, opts.max_iterations)),
                |p, (e, r)| {
                    p.evaluations += e;
                    p.refused.add(&r);
                },
            )
        },
    );
    match best {
        Some(c) => Ok(finish(req, &prob, c, warm)),
        None => Err(PlanError::Infeasible(Infeasibility {
            hopper: prob.refused,
            ..Default::default()
        })),
    }
}

fn finish<const N: usize, const M: usize>(
    req: &HopRequest,
    prob: &HopProblem<'_, N, M>,
    c: Candidate<M>,
    warm: WarmOutcome,
) -> HopPlan {
    let controls: Vec<f64> = c.u.iter().copied().collect();
    let (hops, apex, apex_time) =
        match simulate_hops(&req.params, &req.terrain, &req.state, &controls) {
            Ok(t) => (t.hops, t.apex, t.apex_time),
            Err(_) => (Vec::new(), req.state, 0.0),
        };
    let violations = req.limits.violations(&hops, &req.params, req.footholds());
    let objective = objective(&prob.weights, req.params.gyration_sq(), &apex, &req.goal);
    let exact = objective <= EXACT;
    HopPlan {
        feasible: violations.is_empty() && hops.len() == N,
        controls,
        objective,
        exact,
        violations,
        hops,
        apex,
        apex_time,
        evaluations: prob.evaluations,
        iterations: c.iterations,
        termination: if exact {
            Termination::Exact
        } else {
            c.termination
        },
        warm,
        weights: prob.weights,
    }
}

/// Check a hopper request (the planner's own checks; the wire's are in
/// flatland-proto).
pub(super) fn validate(req: &HopRequest) -> Result<(), PlanError> {
    if !(1..=MAX_HOPS).contains(&req.hops) {
        return Err(PlanError::InvalidHops(req.hops));
    }
    const NAMES: [&str; 6] = ["x", "y", "phi", "xd", "yd", "phid"];
    if let Some(i) = req.state.to_array().iter().position(|v| !v.is_finite()) {
        return Err(PlanError::InvalidState(format!(
            "{} is not a finite number",
            NAMES[i]
        )));
    }
    if let Some(i) = req.goal.to_array().iter().position(|v| !v.is_finite()) {
        return Err(PlanError::InvalidGoal(i));
    }
    if let Some(f) = &req.footholds {
        if f.len() < req.hops {
            return Err(PlanError::InvalidFootholds(format!(
                "{} footholds for {} hops",
                f.len(),
                req.hops
            )));
        }
        let n = req.terrain.stones().len();
        if let Some(&bad) = f.iter().find(|&&s| s >= n) {
            return Err(PlanError::InvalidFootholds(format!(
                "foothold {bad} names no stone (the terrain has {n})"
            )));
        }
    }
    if req.max_evaluations == Some(0) {
        return Err(PlanError::EmptyBudget("max_evaluations is 0"));
    }
    if req.options.fast_starts == 0 || req.options.max_iterations == 0 {
        return Err(PlanError::EmptyBudget(
            "fast_starts and max_iterations must be >= 1",
        ));
    }
    // The first leg set: if the foot is at or below the stone under it for
    // every leg angle in range, no hop can start.
    let s = req.limits.spec();
    let mut blocked = None;
    let mut any_ok = false;
    for i in 0..=12 {
        if any_ok {
            break;
        }
        let a = -s.max_abs_alpha + 2.0 * s.max_abs_alpha * i as f64 / 12.0;
        match hop_step(
            &req.params,
            &req.terrain,
            &req.state,
            0.0,
            a,
            0.5 * (s.min_restitution + s.max_restitution),
            1,
        ) {
            Err(e @ HopError::LegBlocked { .. }) => blocked = Some(e),
            _ => any_ok = true,
        }
    }
    if let (false, Some(e)) = (any_ok, blocked) {
        return Err(PlanError::InvalidState(e.to_string()));
    }
    if let Some(w) = &req.warm {
        check_warm(w, 2 * req.hops, &format!("{}-hop plan", req.hops))?;
    }
    Ok(())
}

/// Plan hops, polling `stop` between iterations.
pub fn plan_hops_until(
    req: &HopRequest,
    stop: &mut dyn FnMut() -> bool,
) -> Result<HopPlan, PlanError> {
    plan_hops_with(req, stop, &super::Pool::sequential())
}

/// [`plan_hops_until`] with the cold starts also on `pool`'s helpers: the
/// same plan, bit for bit (see [`super::plan_with`]).
pub fn plan_hops_with(
    req: &HopRequest,
    stop: &mut dyn FnMut() -> bool,
    pool: &super::Pool,
) -> Result<HopPlan, PlanError> {
    plan_hops_falling_back(req, stop, pool, Fallback::Cold)
}

/// The warm search of [`plan_hops_with`] alone: `Ok(Some(plan))` when the
/// request's warm start hits, the plan that [`plan_hops_with`] returns for
/// it, bit for bit; `Ok(None)` when there is no warm start or it misses
/// (no cold search runs). Its cost is bounded by one local search
/// (`max_iterations`), whatever the request. See [`super::plan_warm_hit`].
pub fn plan_hops_warm_hit(
    req: &HopRequest,
    stop: &mut dyn FnMut() -> bool,
) -> Result<Option<HopPlan>, PlanError> {
    super::search::warm_hit(
        req.warm.is_some(),
        || plan_hops_falling_back(req, stop, &super::Pool::sequential(), Fallback::Nothing),
        |p| p.warm,
    )
}

fn plan_hops_falling_back(
    req: &HopRequest,
    stop: &mut dyn FnMut() -> bool,
    pool: &super::Pool,
    fallback: Fallback,
) -> Result<HopPlan, PlanError> {
    validate(req)?;
    match req.hops {
        1 => solve::<1, 2>(req, stop, pool, fallback),
        2 => solve::<2, 4>(req, stop, pool, fallback),
        3 => solve::<3, 6>(req, stop, pool, fallback),
        4 => solve::<4, 8>(req, stop, pool, fallback),
        5 => solve::<5, 10>(req, stop, pool, fallback),
        6 => solve::<6, 12>(req, stop, pool, fallback),
        n => Err(PlanError::InvalidHops(n)),
    }
}

/// Plan hops with no deadline.
///
/// ```
/// use flatland_core::hopper::BodyState;
/// use flatland_core::plan::hop::{plan_hops, HopRequest};
/// let z0 = BodyState::from_array([0.0, 30.0, 0.0, 10.0, 0.0, 0.0]);
/// let goal = BodyState::from_array([0.0, 28.0, 0.0, 0.0, 0.0, 0.0]);
/// let p = plan_hops(&HopRequest::new(z0, goal, 1)).unwrap();
/// assert!(p.exact && p.feasible);
/// ```
pub fn plan_hops(req: &HopRequest) -> Result<HopPlan, PlanError> {
    plan_hops_until(req, &mut || false)
}
