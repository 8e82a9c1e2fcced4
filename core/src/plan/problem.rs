//! One planning problem: the model, the goal and the limits behind a
//! control vector of fixed size M = 2N + 1, and the driver that runs a
//! method on it.

use nalgebra::{SMatrix, SVector};

use std::sync::Arc;

use super::search::{
    After, Candidate, Fallback, StartFn, Task, clamp, dual_controls, multi_start,
    multi_start_pooled, warm_then_cold,
};
use super::seeds::Window;
use super::{
    Infeasibility, Method, Plan, PlanError, PlanRequest, Termination, WarmOutcome, bfgs, lm, seeds,
};
use crate::dual::Dual;
use crate::limits::{Limits, flight_times};
use crate::model::{Controls, Forward, Impact, ModelError, bat, flight, forward, simulate};
use crate::objective::{EXACT, Weights, objective, residual_scales, scaled_residuals};
use crate::params::Params;
use crate::real::Real;
use crate::state::DiskState;

/// Margin kept inside the strict batter-velocity bounds, rad/s.
const RATE_MARGIN: f64 = 1e-6;

/// Rows of the residual vector the optimiser sees for N bats, R = 7N + 7:
/// the 6 objective residuals, then per bat a margin residual each for the
/// batter angle, the reach and the approach speed, then one per control for
/// its box limit, then two per flight after a bat for the table (its x
/// extent, its y extent). Sized to the plan (14 rows for a one-bat, not the
/// 35 of four bats): rows no bat has are zero and cost only their clearing.
pub(super) const fn rows_for(n: usize) -> usize {
    6 + 3 * n + (2 * n + 1) + 2 * n
}

/// Margin residuals keep plans off the edges of the feasible region when an
/// interior solution exists: an exact plan on a limit's edge cannot absorb a
/// perturbation, so the next replan would fail. Each is zero inside its
/// band and grows linearly to `MARGIN_WEIGHT` across it.
const MARGIN_WEIGHT: f64 = 2.0;
/// Band inside the batter-angle limit, rad.
const THETA_BAND: f64 = 0.05;
/// Band inside the reach limit, cm.
const REACH_BAND: f64 = 3.0;
/// Band of approach speed: the disk should meet the batter at least this
/// fast along the normal, cm/s (a grazing contact is barely an impact).
const APPROACH_BAND: f64 = 5.0;
/// Band above the minimum flight, s.
const FLIGHT_BAND: f64 = 0.03;
/// Band inside the batter-velocity limits, rad/s.
const RATE_BAND: f64 = 0.05;
/// Band inside the table's edges less their margin, cm.
const TABLE_BAND: f64 = 5.0;

pub(super) struct Problem<'a, const N: usize, const M: usize, const R: usize> {
    pub params: &'a Params,
    pub limits: &'a Limits,
    pub z0: DiskState,
    pub goal: DiskState,
    pub weights: Weights,
    /// Weights that rank seeds: the objective's, without the orientation
    /// term. A seed's orientation error mod 2 pi is close to random (spin
    /// times flight time), and the optimiser trims it with small changes of
    /// the flight times, so ranking by it would only add noise.
    pub seed_weights: Weights,
    /// Model evaluations so far (plain and dual alike).
    pub evaluations: u64,
    /// The evaluation budget.
    pub budget: u64,
    /// What stopped refused candidates, for the error when nothing works.
    pub refused: Infeasibility,
    /// Box bounds on the controls: flights >= min_flight, rates inside
    /// (theta_dot_min, theta_dot_max).
    pub lower: SVector<f64, M>,
    pub upper: SVector<f64, M>,
    /// Whether the margin residuals are on (the optimiser's first phase).
    pub margins: bool,
    /// The final orientation the search aims at on one turn, rad, when set:
    /// the orientation residual is then phi_f - turn, not wrapped (see
    /// `turn_target`). `None`: phi_f - phi_g mod 2 pi, the objective's own.
    pub turn: Option<f64>,
    /// The objective residuals' factors (`objective::residual_scales` of
    /// `weights`), and the orientation row's on one turn (see `turn`).
    scales: [f64; 6],
    turn_scale: f64,
    /// cos of the batter-angle limit, and of the limit less its band.
    cos_limit: f64,
    cos_inner: f64,
}

/// Largest change of a flight time in one LM iteration, s.
const MAX_DT: f64 = 0.1;
/// Largest change of a batter velocity in one LM iteration, rad/s.
const MAX_DW: f64 = 0.25;

/// The trust step of the disk's control `i`: a flight time (even) or a
/// batter velocity (odd).
pub(super) fn trust_step(i: usize) -> f64 {
    if i % 2 == 0 { MAX_DT } else { MAX_DW }
}

impl<'a, const N: usize, const M: usize, const R: usize> Problem<'a, N, M, R> {
    pub fn new(req: &'a PlanRequest) -> Self {
        Self::from_parts(
            &req.params,
            &req.limits,
            req.state,
            req.goal,
            req.effective_weights(),
            req.max_evaluations.unwrap_or(u64::MAX),
        )
    }

    pub fn from_parts(
        params: &'a Params,
        limits: &'a Limits,
        z0: DiskState,
        goal: DiskState,
        weights: Weights,
        budget: u64,
    ) -> Self {
        const { assert!(M == 2 * N + 1 && R == rows_for(N)) };
        let s = limits.spec();
        let mut lower = SVector::<f64, M>::zeros();
        let mut upper = SVector::<f64, M>::zeros();
        for i in 0..M {
            if i % 2 == 0 {
                lower[i] = s.min_flight;
                upper[i] = f64::INFINITY;
            } else {
                lower[i] = s.theta_dot_min + RATE_MARGIN;
                upper[i] = s.theta_dot_max - RATE_MARGIN;
            }
        }
        Self {
            params,
            limits,
            z0,
            goal,
            weights,
            seed_weights: {
                let mut c = weights.get();
                c[2] = 0.0;
                Weights::new(c).unwrap_or(Weights::ONE_BAT)
            },
            evaluations: 0,
            budget,
            refused: Infeasibility::default(),
            lower,
            upper,
            margins: false,
            turn: None,
            scales: residual_scales(&weights, params.gyration_sq()),
            turn_scale: (weights.get()[2] * params.gyration_sq()).sqrt(),
            cos_limit: s.max_abs_theta.min(core::f64::consts::PI).cos(),
            cos_inner: (s.max_abs_theta - THETA_BAND).max(0.0).cos(),
        }
    }

    /// The residuals the optimiser minimises: the objective's, and (when
    /// `margins` is on) the margin residuals. Generic so that the same code
    /// gives values and exact derivatives.
    #[inline]
    pub fn rows<T: Real>(&self, u: &[T; M], fwd: &Forward<T, N>) -> [T; R] {
        let mut out = [T::cst(0.0); R];
        let mut set = |k: usize, v: T| out[k] = v;
        for (k, r) in self
            .objective_rows(&fwd.final_state)
            .into_iter()
            .enumerate()
        {
            set(k, r);
        }
        if self.margins {
            for (k, imp) in fwd.impacts.iter().enumerate() {
                self.impact_rows(k, imp, &mut set);
                self.table_rows(k, &imp.post, u[2 * (k + 1)], &mut set);
            }
            self.control_rows(u, &mut set);
        }
        out
    }

    /// Rows 0 to 5: the objective's residuals at z_f.
    #[inline]
    fn objective_rows<T: Real>(&self, zf: &DiskState<T>) -> [T; 6] {
        let mut r = scaled_residuals(&self.scales, zf, &self.goal);
        if let Some(t) = self.turn {
            r[2] = (zf.phi - t) * self.turn_scale;
        }
        r
    }

    /// The margin rows of bat `k` (its angle, reach and approach speed),
    /// given to `set` by row; a row left unset is zero.
    #[inline]
    fn impact_rows<T: Real>(
        &self,
        k: usize,
        imp: &crate::model::Impact<T>,
        set: &mut impl FnMut(usize, T),
    ) {
        let s = self.limits.spec();
        let row = 6 + 3 * k;
        let c = imp.pose.cos;
        if c.re() < self.cos_inner {
            set(
                row,
                (T::cst(self.cos_inner) - c)
                    * (MARGIN_WEIGHT / (self.cos_inner - self.cos_limit).max(1e-9)),
            );
        }
        let inner_reach = s.max_reach - REACH_BAND;
        if imp.pose.reach.re() > inner_reach {
            set(
                row + 1,
                (imp.pose.reach - inner_reach) * (MARGIN_WEIGHT / REACH_BAND),
            );
        }
        // Normal velocity of the disk relative to the batter (negative
        // when approaching), as the model computes it.
        let w = imp.theta_dot;
        let rel_x = imp.pre.xd + w * imp.pre.y;
        let rel_y = imp.pre.yd - w * imp.pre.x;
        let vn = imp.pose.cos * rel_y - imp.pose.sin * rel_x;
        if vn.re() > -APPROACH_BAND {
            set(
                row + 2,
                (vn + APPROACH_BAND) * (MARGIN_WEIGHT / APPROACH_BAND),
            );
        }
    }

    /// The margin rows of the flight after bat `k`, from its outgoing state
    /// `post` for `next` s (the table's x and y extent), given to `set` by
    /// row. Apart from [`Self::impact_rows`] because it alone depends on
    /// the next flight's time.
    #[inline]
    fn table_rows<T: Real>(
        &self,
        k: usize,
        post: &DiskState<T>,
        next: T,
        set: &mut impl FnMut(usize, T),
    ) {
        // The table: flight k + 2 starts at bat k + 1's outgoing state and
        // lasts u[2 (k + 1)] (see `Limits::for_each_violation`).
        let inner = self.limits.table_edges().shrunk(TABLE_BAND);
        let scale = MARGIN_WEIGHT / TABLE_BAND;
        let [x_lo, x_hi, y_lo, y_hi] = crate::limits::flight_box(post, next, self.params.gravity());
        let row = 6 + 3 * N + M + 2 * k;
        let mut side = T::cst(0.0);
        if x_lo.re() < inner.x_min {
            side += (T::cst(inner.x_min) - x_lo) * scale;
        }
        if x_hi.re() > inner.x_max {
            side += (x_hi - inner.x_max) * scale;
        }
        set(row, side);
        let mut height = T::cst(0.0);
        if y_lo.re() < inner.y_min {
            height += (T::cst(inner.y_min) - y_lo) * scale;
        }
        if y_hi.re() > inner.y_max {
            height += (y_hi - inner.y_max) * scale;
        }
        set(row + 1, height);
    }

    /// The margin rows of the controls' box limits, given to `set` by row.
    #[inline]
    fn control_rows<T: Real>(&self, u: &[T; M], set: &mut impl FnMut(usize, T)) {
        let s = self.limits.spec();
        for (i, &ui) in u.iter().enumerate() {
            let row = 6 + 3 * N + i;
            if i % 2 == 0 {
                let inner = s.min_flight + FLIGHT_BAND;
                if ui.re() < inner {
                    set(row, (T::cst(inner) - ui) * (MARGIN_WEIGHT / FLIGHT_BAND));
                }
            } else {
                let (lo, hi) = (s.theta_dot_min + RATE_BAND, s.theta_dot_max - RATE_BAND);
                if ui.re() < lo {
                    set(row, (T::cst(lo) - ui) * (MARGIN_WEIGHT / RATE_BAND));
                } else if ui.re() > hi {
                    set(row, (ui - hi) * (MARGIN_WEIGHT / RATE_BAND));
                }
            }
        }
    }

    pub fn exhausted(&self) -> bool {
        self.evaluations >= self.budget
    }

    fn controls<T: Real>(u: &[T; M]) -> Controls<T, N> {
        let mut bats = [(T::cst(0.0), T::cst(0.0)); N];
        for (i, b) in bats.iter_mut().enumerate() {
            *b = (u[2 * i], u[2 * i + 1]);
        }
        Controls {
            bats,
            final_flight: u[2 * N],
        }
    }

    /// Cost and impacts, or the model's refusal.
    pub fn eval(&mut self, u: &SVector<f64, M>) -> Result<(f64, Forward<f64, N>), ModelError> {
        self.evaluations += 1;
        let fwd = forward(self.params, &self.z0, &Self::controls(&(*u).into()))?;
        let cost = match self.turn {
            None => objective(
                &self.weights,
                self.params.gyration_sq(),
                &fwd.final_state,
                &self.goal,
            ),
            Some(_) => self
                .objective_rows(&fwd.final_state)
                .iter()
                .map(|r| r * r)
                .sum(),
        };
        Ok((cost, fwd))
    }

    /// True when the impacts and flights of `u` satisfy every limit.
    pub fn feasible(&self, u: &SVector<f64, M>, fwd: &Forward<f64, N>) -> bool {
        self.limits
            .is_feasible(flight_times(u.as_slice()), &fwd.impacts, self.params)
    }

    /// Cost of a feasible `u` and the merit the optimiser minimises (the
    /// cost plus margin terms when they are on); `None` (and the reason
    /// counted) otherwise.
    pub fn eval_feasible(&mut self, u: &SVector<f64, M>) -> Option<(f64, f64)> {
        self.eval_counted(u, true)
    }

    /// [`Self::eval_feasible`], counting why `u` was refused only when
    /// `count` (see `Task::eval_step`).
    fn eval_counted(&mut self, u: &SVector<f64, M>, count: bool) -> Option<(f64, f64)> {
        // Borrowed, not moved out of the result: moving the impacts out
        // copied them (a memcpy of 0.6 kB a trial for a three-bat).
        match &self.eval(u) {
            &Ok((cost, ref fwd)) => {
                if self.feasible(u, fwd) && cost.is_finite() {
                    let merit = if self.margins {
                        self.rows(&(*u).into(), fwd).iter().map(|r| r * r).sum()
                    } else {
                        cost
                    };
                    Some((cost, merit))
                } else if count {
                    let refused = &mut self.refused;
                    self.limits.for_each_violation(
                        flight_times(u.as_slice()),
                        &fwd.impacts,
                        self.params,
                        |v| refused.count_violation(&v),
                    );
                    None
                } else {
                    None
                }
            }
            Err(e) => {
                if count {
                    self.refused.count_error(e);
                }
                None
            }
        }
    }

    /// The optimiser's residuals and their exact Jacobian with respect to u.
    pub fn residuals_jacobian(
        &mut self,
        u: &SVector<f64, M>,
    ) -> Option<(SVector<f64, R>, SMatrix<f64, R, M>)> {
        let mut r = SVector::<f64, R>::zeros();
        let mut j = SMatrix::<f64, R, M>::zeros();
        self.residuals_jacobian_into(u, &mut r, &mut j)
            .then_some((r, j))
    }

    /// [`Self::residuals_jacobian`] into `r` and `j` (see
    /// `Task::residuals_jacobian_into`).
    ///
    /// Staged: bat k's flight and impact depend on the first 2k + 2
    /// controls alone, so they are carried on `Dual<2k + 2>` (2, 4, 6, 8),
    /// widened with zeros from one bat to the next, rather than on
    /// `Dual<M>` from the start; the table rows of the flight after bat k,
    /// which need that flight's time too, on `Dual<2k + 3>` (see
    /// `dual_bat`). Each derivative is computed slot by slot, so the ones
    /// carried are the same to the bit, and the ones not carried are the
    /// zeros they were (a sum of signed zeros in J^T J adds to the same
    /// value): the same plans bit for bit, for a three-bat's bats on 3, 5
    /// and 7 numbers a dual rather than 8.
    pub fn residuals_jacobian_into(
        &mut self,
        u: &SVector<f64, M>,
        r_out: &mut SVector<f64, R>,
        j_out: &mut SMatrix<f64, R, M>,
    ) -> bool {
        self.evaluations += 1;
        // The model's own refusals of the state and the controls
        // (`forward_each`'s checks), decided on the values.
        if !self.z0.is_finite() || (0..M).any(|i| !u[i].is_finite() || (i % 2 == 0 && u[i] <= 0.0))
        {
            return false;
        }
        // Rows go straight into the values and the Jacobian as the model
        // makes them (the same rows as `rows`, without its array of dual
        // rows or one of dual impacts; false when any entry is not finite,
        // as `split_dual`), in the caller's buffers: a row no bat sets is
        // zero, and on a refusal they are left unspecified, as the trait
        // allows (built apart and copied in, they cost 1.5 % more
        // instructions: callgrind over `plan_digest`, 158.0 M against
        // 155.6 M, and 992.9 M against 976.3 M on 200 of seed 11).
        *r_out = SVector::zeros();
        *j_out = SMatrix::zeros();
        let mut rows = Rows {
            r: r_out,
            j: j_out,
            finite: true,
        };
        let start = (DiskState::<Dual<2>>::lift(&self.z0), Dual::<2>::cst(0.0));
        let Some(z) = self.dual_bats(u, start, &mut rows) else {
            return false;
        };
        let ud = dual_controls(u);
        let zf = flight(self.params, &z, ud[2 * N]);
        for (k, v) in self.objective_rows(&zf).into_iter().enumerate() {
            rows.put(k, v);
        }
        if self.margins {
            self.control_rows(&ud, &mut |k, v| rows.put(k, v));
        }
        rows.finite
    }

    /// The N bats of the derivative pass, bat k on `Dual<2k + 2>` (see
    /// [`Self::residuals_jacobian_into`]), from the start state and time on
    /// `Dual<2>`; the state after the last bat, on `Dual<M>`, or `None`
    /// when the model refuses a bat.
    #[inline(always)]
    fn dual_bats(
        &self,
        u: &SVector<f64, M>,
        (z, now): (DiskState<Dual<2>>, Dual<2>),
        rows: &mut Rows<'_, R, M>,
    ) -> Option<DiskState<Dual<M>>> {
        let (z, now) = self.dual_bat::<2, 3>(0, u, z, now, rows)?;
        if N == 1 {
            return Some(widen_state(&z));
        }
        let (z, now) = self.dual_bat::<4, 5>(1, u, widen_state(&z), widen(now), rows)?;
        if N == 2 {
            return Some(widen_state(&z));
        }
        let (z, now) = self.dual_bat::<6, 7>(2, u, widen_state(&z), widen(now), rows)?;
        if N == 3 {
            return Some(widen_state(&z));
        }
        const { assert!(N <= 4, "MAX_BATS is 4") };
        let (z, _) = self.dual_bat::<8, 9>(3, u, widen_state(&z), widen(now), rows)?;
        Some(widen_state(&z))
    }

    /// Bat k of the derivative pass on `Dual<K>` (K = 2k + 2, the controls
    /// up to its own): the flight to it from `z` at time `now`, the impact,
    /// and (margins on) its rows; the state after it and the time. The
    /// table rows of the flight after it depend on that flight's time too,
    /// so they alone are made on `Dual<K1>` (K1 = K + 1) from the outgoing
    /// state widened.
    ///
    /// Until 2026-12-23 the whole bat was carried on `Dual<K1>`, for those
    /// rows' sake: one derivative more through every operation of the
    /// flight and the impact, and with the baseline's two-wide vector
    /// operations an odd width costs a scalar operation more (3, 5, 7:
    /// two, three, four operations a dual product; 2, 4, 6: one, two,
    /// three). The same numbers bit for bit.
    #[inline(always)]
    fn dual_bat<const K: usize, const K1: usize>(
        &self,
        k: usize,
        u: &SVector<f64, M>,
        z: DiskState<Dual<K>>,
        now: Dual<K>,
        rows: &mut Rows<'_, R, M>,
    ) -> Option<(DiskState<Dual<K>>, Dual<K>)> {
        const { assert!(K1 == K + 1) };
        let var = |i: usize| Dual::<K>::var(u[i], i);
        let (t, w) = (var(2 * k), var(2 * k + 1));
        let pre = flight(self.params, &z, t);
        let out = bat(self.params, &pre, w, k + 1).ok()?;
        let imp = Impact {
            time: now + t,
            theta_dot: w,
            pose: out.pose,
            pre,
            post: out.post,
            impulse: out.impulse,
            mode: out.mode,
        };
        if self.margins {
            self.impact_rows(k, &imp, &mut |row, v| rows.put(row, v));
            let next = 2 * (k + 1);
            self.table_rows(
                k,
                &widen_state::<K, K1>(&imp.post),
                Dual::<K1>::var(u[next], next),
                &mut |row, v| rows.put(row, v),
            );
        }
        Some((imp.post, imp.time))
    }

    /// Clamp into the box bounds.
    pub fn project(&self, u: &SVector<f64, M>) -> SVector<f64, M> {
        clamp(u, &self.lower, &self.upper)
    }
}

/// The derivative pass's residual rows and Jacobian as they are filled.
struct Rows<'o, const R: usize, const M: usize> {
    r: &'o mut SVector<f64, R>,
    j: &'o mut SMatrix<f64, R, M>,
    /// Every entry so far is finite.
    finite: bool,
}

impl<const R: usize, const M: usize> Rows<'_, R, M> {
    /// Row `k` from a dual number carrying the first K <= M derivatives
    /// (the others are zero).
    #[inline(always)]
    fn put<const K: usize>(&mut self, k: usize, v: Dual<K>) {
        self.finite &= v.re.is_finite();
        self.r[k] = v.re;
        for i in 0..K.min(M) {
            self.finite &= v.eps[i].is_finite();
            self.j[(k, i)] = v.eps[i];
        }
    }
}

/// `d` carrying B derivatives: its first A, then zeros (B >= A where it
/// is used).
#[inline(always)]
fn widen<const A: usize, const B: usize>(d: Dual<A>) -> Dual<B> {
    let mut eps = [0.0; B];
    let n = A.min(B);
    eps[..n].copy_from_slice(&d.eps[..n]);
    Dual { re: d.re, eps }
}

/// [`widen`] of every component.
#[inline(always)]
fn widen_state<const A: usize, const B: usize>(z: &DiskState<Dual<A>>) -> DiskState<Dual<B>> {
    DiskState {
        x: widen(z.x),
        y: widen(z.y),
        phi: widen(z.phi),
        xd: widen(z.xd),
        yd: widen(z.yd),
        phid: widen(z.phid),
    }
}

impl<const N: usize, const M: usize, const R: usize> Task<M, R> for Problem<'_, N, M, R> {
    fn set_margins(&mut self, on: bool) {
        self.margins = on;
    }
    fn eval_feasible(&mut self, u: &SVector<f64, M>) -> Option<(f64, f64)> {
        Problem::eval_feasible(self, u)
    }
    fn eval_step(&mut self, u: &SVector<f64, M>) -> Option<(f64, f64)> {
        self.eval_counted(u, false)
    }
    fn residuals_jacobian(
        &mut self,
        u: &SVector<f64, M>,
    ) -> Option<(SVector<f64, R>, SMatrix<f64, R, M>)> {
        Problem::residuals_jacobian(self, u)
    }
    fn residuals_jacobian_into(
        &mut self,
        u: &SVector<f64, M>,
        r: &mut SVector<f64, R>,
        j: &mut SMatrix<f64, R, M>,
    ) -> bool {
        Problem::residuals_jacobian_into(self, u, r, j)
    }
    fn project(&self, u: &SVector<f64, M>) -> SVector<f64, M> {
        Problem::project(self, u)
    }
    fn exhausted(&self) -> bool {
        Problem::exhausted(self)
    }
    fn max_step(&self, i: usize) -> f64 {
        trust_step(i)
    }
    /// A one-bat's goal is never exact (three controls for five weighted
    /// terms), so each of its starts runs until it stalls, and its last
    /// iterations at 1e-12 bought almost nothing: at 1e-8, `flatland
    /// bench`'s 200 one-bat goals take 17 % fewer evaluations (108,795 to
    /// 90,277) and no objective grows by more than 2.3e-7 of itself. Two
    /// bats and more keep 1e-12: at 1e-10 already, one exact plan of
    /// 1,206 over `plan_digest 200` of six seeds was lost (case 108 of
    /// seed 67).
    fn stall(&self) -> f64 {
        if N == 1 { 1e-8 } else { 1e-12 }
    }
    /// Two bats and more: a first phase that comes to rest with its
    /// objective above 1 is not polished. Traced over every start of
    /// `plan_digest 200` of seeds 11, 23, 31, 41, 53 and 67 (one thread):
    /// of the 1,148 second phases that began above 1, four ended exact, and
    /// all four had begun where a limit refused the first phase's step
    /// (after 9 to 14 iterations, at objectives of 69 to 12,336); the 517
    /// that began at rest above 1 took 171,723 evaluations and none ended
    /// exact. Below 1 a polish pays: from 0.1 to 1, 88 of 302 end exact.
    /// Measured on the six sets (evaluations; "weighted" counts a seed
    /// tree's cheap evaluations as a tenth, the largest of each set's
    /// goals):
    ///
    /// | not polished | exact of 1,200 | evaluations | weighted | weighted max, seeds 11, 23, 31, 41, 53, 67 |
    /// |---|---|---|---|---|
    /// | none (before) | 1,191 | 5,958,928 | 1,476,299 | 24,004 17,917 22,514 26,712 22,804 15,742 |
    /// | above 10 | 1,190 | 5,851,029 | 1,365,901 | 20,464 16,544 18,548 16,515 17,341 15,622 |
    /// | above 1 | 1,190 | 5,748,727 | 1,263,599 | 18,085 14,798 16,735 14,399 14,213 14,880 |
    /// | above 1, at rest (this) | 1,191 | 5,785,277 | 1,302,648 | 18,921 15,350 17,063 17,318 14,682 14,957 |
    /// | above 0.3, at rest | 1,167 | 6,127,539 | 1,557,969 | 16,928 16,425 20,590 17,318 14,682 14,957 |
    ///
    /// A one-bat's goal is not exact, and its best plan is its answer, so
    /// every one-bat start is polished.
    fn polish_below(&self) -> f64 {
        if N == 1 { f64::INFINITY } else { 1.0 }
    }
    /// Two bats and more: a start whose merit fell by less than 5 % in its
    /// last 20 iterations, 40 or more into a phase, ends. Traced over
    /// every start of `plan_digest 200` of seeds 11, 23, 31, 41, 53 and 67:
    /// the starts that crawl to their iteration bound sit on plateaus (a
    /// polish at 0.29 for 180 iterations), while no start that ended exact
    /// in its first phase had a 20-iteration window falling by less than
    /// 1 %. Measured on those six sets ("weighted" evaluations count a seed
    /// tree's as a tenth, as their instructions are: case127 of seed 11,
    /// callgrind, 380 a tree evaluation against 3,540 an optimiser's; p99 is
    /// the 12th largest goal of the 1,200) and on seeds 71, 83, 97 and 101:
    ///
    /// | fraction (from iteration) | exact of 1,200 | weighted | p99 | mean of the largest 12 | max | of 800: exact, p99, max |
    /// |---|---|---|---|---|---|---|
    /// | none (before) | 1,191 | 1,302,648 | 11,382 | 14,477 | 18,921 | 793, 13,643, 26,152 |
    /// | 0.999 (20) | 1,191 | 1,199,275 | 8,754 | 11,905 | 15,563 | |
    /// | 0.99 (40) | 1,191 | 1,169,713 | 8,756 | 11,539 | 14,658 | |
    /// | 0.98 (40) | 1,192 | 1,153,067 | 8,460 | 11,382 | 14,193 | |
    /// | 0.95 (40), this | 1,192 | 1,116,918 | 7,824 | 10,602 | 13,894 | 794, 9,486, 13,170 |
    /// | 0.9 (40) | 1,191 | 1,099,263 | 8,406 | 10,011 | 13,368 | 794, 9,229, 12,739 |
    /// | 0.9 (20) | 1,190 | 1,076,351 | 7,417 | 9,229 | 11,937 | 794, 8,160, 9,748 |
    /// | 0.8 (40) | 1,189 | 1,097,076 | 8,079 | 9,756 | 12,876 | |
    /// | 0.5 (40) | 1,183 | 1,124,499 | 8,688 | 9,381 | 10,638 | |
    ///
    /// A one-bat runs each start until it stalls (its goal is not exact and
    /// its best plan is its answer), so it has no plateau test.
    fn plateau(&self) -> Option<f64> {
        (N > 1).then_some(0.95)
    }
}

/// Steps tried, in trust steps, to bring an infeasible warm seed back
/// inside the limits.
const REPAIR_STEPS: [f64; 4] = [-0.2, 0.2, -0.5, 0.5];

/// The warm seed, or the best feasible control next to it. A replanned
/// plan often sits on a limit's edge (an exact plan there is kept), and the
/// new state pushes its shifted controls just over (traced on `flatland
/// bench`'s perturbed three-bats: of the 22 % that missed, most had a seed
/// over the reach, angle, approach or table limit, and the whole cold search
/// ran). One control at a time is moved by a fifth or a half of its trust
/// step, and the best feasible of those seeds the local search: 4 M
/// evaluations, against a cold search's thousands. Unchanged when the seed
/// is feasible, or when no neighbour is (the cold search then runs).
fn repair_warm<const N: usize, const M: usize, const R: usize>(
    p: &mut Problem<'_, N, M, R>,
    u: SVector<f64, M>,
) -> SVector<f64, M> {
    if p.eval_feasible(&u).is_some() {
        return u;
    }
    let mut best: Option<(f64, SVector<f64, M>)> = None;
    for i in 0..M {
        for f in REPAIR_STEPS {
            let mut v = u;
            v[i] += f * Task::max_step(p, i);
            let v = p.project(&v);
            if let Some((cost, _)) = p.eval_feasible(&v) {
                if best.is_none_or(|(b, _)| cost < b) {
                    best = Some((cost, v));
                }
            }
        }
    }
    best.map_or(u, |(_, v)| v)
}

/// A warm seed's continuation (`continue_goal`, `continue_state`): the
/// first stage's share of the way, and the largest and smallest stage
/// tried.
const CONTINUATION_FIRST: f64 = 0.25;
const CONTINUATION_MAX: f64 = 0.5;
const CONTINUATION_MIN: f64 = 1.0 / 64.0;
/// Iterations of one stage's polish, and of a continuation's stages together.
const STAGE_ITERATIONS: usize = 60;
const CONTINUATION_ITERATIONS: u64 = 100;
/// A stage is reached when its objective is this small.
const STAGE_EXACT: f64 = 1e-10;

/// `u` carried from share 0 to share 1 of a path of problems (`at(p, s)`
/// sets the problem at share `s`; at 0, `u` is exact): each stage polished
/// (the objective alone: the margins' pull toward the interior is what can
/// lead a direct search away) from the last stage's exact plan, a stage
/// that does not end exact retried at half the step, a reached one followed
/// by one twice as long, up to half the way; at most
/// [`CONTINUATION_ITERATIONS`] in all. `Some` only for a feasible plan
/// exact at share 1. The caller restores the problem.
fn continuation<const N: usize, const M: usize, const R: usize>(
    p: &mut Problem<'_, N, M, R>,
    u: SVector<f64, M>,
    mut at: impl FnMut(&mut Problem<'_, N, M, R>, f64),
    stop: &mut dyn FnMut() -> bool,
) -> Option<Candidate<M>> {
    let (mut s, mut ds, mut iterations) = (0.0, CONTINUATION_FIRST, 0);
    let mut last: Option<Candidate<M>> = None;
    while s < 1.0 && ds >= CONTINUATION_MIN && iterations < CONTINUATION_ITERATIONS {
        let s1 = f64::min(s + ds, 1.0);
        at(p, s1);
        let from = last.as_ref().map_or(u, |c| c.u);
        // `None`: the last stage's plan breaks a limit at this one.
        // A failed stage is retried at half its own length (the last one,
        // cut short at share 1, included).
        let Some(c) = lm::polish(p, from, STAGE_ITERATIONS, stop) else {
            ds = 0.5 * (s1 - s);
            continue;
        };
        iterations += c.iterations;
        if matches!(c.termination, Termination::Budget | Termination::Stopped) {
            break;
        }
        if c.feasible && c.cost <= STAGE_EXACT {
            s = s1;
            ds = f64::min(2.0 * ds, CONTINUATION_MAX);
            last = Some(Candidate { iterations, ..c });
        } else {
            ds = 0.5 * (s1 - s);
        }
    }
    last.filter(|c| s >= 1.0 && c.cost <= EXACT)
}

/// `a + s (b - a)` for each component.
fn lerp_state(a: &DiskState, b: &DiskState, s: f64) -> DiskState {
    let (a, b) = (a.to_array(), b.to_array());
    DiskState::from_array(core::array::from_fn(|i| a[i] + (b[i] - a[i]) * s))
}

/// The warm seed `u` carried to the goal by the goal's continuation, when
/// the direct warm search from it ended elsewhere (two bats and more, and
/// no state continuation, `continue_state`, did it): `Some` only for a
/// feasible plan exact on the goal (on the `turn` the warm search aims at,
/// or the seed's own).
///
/// Why. A three-bat's final state is so sensitive to its controls that the
/// 1 mm, 1 cm/s change of state of a replan puts the shifted seed at an
/// objective of 70 to 14,000 (`examples/warm_hits 200 23`), while the exact
/// plan that continues it is 0.02 to 0.2 away in the controls. From there
/// the direct search (margins first, then the polish) can come to rest in
/// another basin at 1e-3 to 1e-1, and the whole cold search ran. The seed
/// is exact for the final state it reaches itself, z_s; the goal's
/// continuation ([`continuation`]) moves the goal from z_s to the real one.
/// Each stage starts from an exact plan of a nearby goal, so Newton's
/// method on it converges in a few iterations (7 to 9 a stage on seed 23's
/// three that this rescues).
///
/// Decided: the orientation row is unwrapped along the way (the seed's
/// phi_f to the target on the turn), as the warm search's `turn`; a
/// continuation runs at most 100 iterations, so a warm search (and the
/// callback's warm-hit-only plan) stays bounded, and one that fails (the
/// previous plan's branch ends: case 78 of seed 23, whose cold plan is 2.4
/// away) costs little before the cold search. Warm hits of 800
/// (`examples/warm_hits`, 200 of seeds 11, 23, 31 and 41, replanned after
/// 0.1 cm and 1 cm/s, 0.5 and 5, 1 and 10) with this continuation alone,
/// by that bound:
///
/// | bound | 0.1, 1 | 0.5, 5 | 1, 10 |
/// |---|---|---|---|
/// | none (before) | 779 | 644 | 363 |
/// | 50 | 783 | 649 | 370 |
/// | 100 (this) | 783 | 650 | 374 |
/// | 200 | 783 | 652 | 377 |
/// | 400 | 783 | 652 | 379 |
///
/// A one-bat's goal is never exact, so its warm search has nothing to
/// continue to.
fn continue_goal<const N: usize, const M: usize, const R: usize>(
    p: &mut Problem<'_, N, M, R>,
    u: SVector<f64, M>,
    turn: Option<f64>,
    stop: &mut dyn FnMut() -> bool,
) -> Option<Candidate<M>> {
    let (_, fwd) = p.eval(&u).ok()?;
    if !p.feasible(&u, &fwd) {
        return None;
    }
    let (zs, goal) = (fwd.final_state, p.goal);
    let tau = 2.0 * core::f64::consts::PI;
    let phi = turn.unwrap_or(goal.phi + ((zs.phi - goal.phi) / tau).round() * tau);
    let c = continuation(
        p,
        u,
        |p, s| {
            p.goal = DiskState {
                phi: goal.phi,
                ..lerp_state(&zs, &goal, s)
            };
            p.turn = Some(zs.phi + (phi - zs.phi) * s);
        },
        stop,
    );
    p.goal = goal;
    p.turn = turn;
    c
}

/// The previous plan's shifted controls `u` carried from `before`, the
/// state where they are that exact plan again (its state flown on for the
/// time elapsed), to the new state, by continuation ([`continuation`]) with
/// the goal fixed: when the direct warm search ended elsewhere (two bats
/// and more, the previous plan exact, its state known: `WarmStart::state`).
/// `Some` only for a feasible plan exact on the goal (on the problem's
/// `turn`).
///
/// Why, beside the goal's continuation: a seed that the new state makes
/// unevaluable (the disk no longer approaching the batter at bat 3, or
/// inside R + h at bat 2: 3 of seed 23's 9 warm misses) has no final state
/// to continue the goal from, while along the state's path each stage's
/// change is small. Measured by `examples/warm_hits` (200 of seeds 11, 23,
/// 31 and 41, warm hits of 800 after 0.1 cm and 1 cm/s, 0.5 and 5, 1 and
/// 10; the warm starts made from their state):
///
/// | continuation | 0.1, 1 | 0.5, 5 | 1, 10 |
/// |---|---|---|---|
/// | none | 779 | 644 | 363 |
/// | the goal's | 783 | 650 | 374 |
/// | the state's | 786 | 677 | 498 |
/// | the state's, then the goal's (this) | 787 | 679 | 505 |
/// | the goal's, then the state's | 787 | 679 | 505 |
///
/// (Measured with a failed stage retried at half the share asked for, so a
/// last stage cut short at share 1 was retried at share 1 again. Retried
/// at half its own length, as now: 787, 680 and 506 with both, and 783,
/// 651 and 375 with the goal's alone.)
fn continue_state<const N: usize, const M: usize, const R: usize>(
    p: &mut Problem<'_, N, M, R>,
    u: SVector<f64, M>,
    before: DiskState,
    stop: &mut dyn FnMut() -> bool,
) -> Option<Candidate<M>> {
    let now = p.z0;
    p.z0 = before;
    let c = if p
        .eval_feasible(&u)
        .is_some_and(|(cost, _)| cost <= STAGE_EXACT)
    {
        continuation(p, u, |p, s| p.z0 = lerp_state(&before, &now, s), stop)
    } else {
        None
    };
    p.z0 = now;
    c
}

/// The final orientation a warm search aims at: the goal's, on the turn the
/// previous plan ended on (`final_phi`, its predicted phi_f, unwrapped).
///
/// The objective compares orientations mod 2 pi, and a three-bat's phi_f is
/// so sensitive that a 1 mm, 1 cm/s change of state moves it by up to two
/// turns while the exact plan moves by 0.01 to 0.05 in the controls (traced
/// on `flatland bench`'s 200-goal set). On the wrapped residual the nearest
/// zero is then another turn's, far from the previous plan or outside the
/// limits, and the local search between them climbs the wrap's ridge (cost
/// c3 rho^2 pi^2); 29 of the 34 warm misses there had a start cost of
/// 400 to 21,000. Unwrapped against the previous plan's turn, phi_f is near
/// linear in the controls along that path. Decided: the warm search keeps
/// the previous plan's turn whenever the warm start carries its phi_f
/// (`None` when it does not; `check_warm` has refused a non-finite one).
pub(super) fn turn_target(final_phi: Option<f64>, goal_phi: f64) -> Option<f64> {
    let phi = final_phi?;
    let turn = 2.0 * core::f64::consts::PI;
    Some(goal_phi + ((phi - goal_phi) / turn).round() * turn)
}

/// One cold start as a pool's thread runs it: on a problem of its own (so
/// its evaluations and refusals are its tally), with no budget (a pooled
/// search has none, see `plan_with`).
fn start_fn<const N: usize, const M: usize, const R: usize>(
    req: &PlanRequest,
    weights: Weights,
    max_iterations: usize,
) -> Arc<StartFn<M, (u64, Infeasibility)>> {
    let (params, limits, z0, goal) = (req.params, req.limits, req.state, req.goal);
    Arc::new(move |u, cut, stop| {
        let mut q = Problem::<N, M, R>::from_parts(&params, &limits, z0, goal, weights, u64::MAX);
        let c = lm::run_cut(&mut q, u, max_iterations, cut, stop);
        (c, (q.evaluations, q.refused))
    })
}

pub(super) fn solve<const N: usize, const M: usize, const R: usize>(
    req: &PlanRequest,
    stop: &mut dyn FnMut() -> bool,
    pool: &super::Pool,
    fallback: Fallback,
) -> Result<super::Plan, PlanError> {
    let mut prob = Problem::<N, M, R>::new(req);
    let opts = &req.options;
    // The disk's warm shift: the first flight is shortened by the time
    // elapsed; unusable once that would cut it below the minimum.
    let warm = req.warm.as_ref().map(|w| {
        let mut u = SVector::<f64, M>::from_column_slice(&w.controls);
        u[0] -= w.elapsed;
        (
            (u[0] >= req.limits.spec().min_flight).then_some(u),
            w.objective,
        )
    });
    // What a warm result must match to continue the previous plan (see
    // `warm_then_cold`).
    let previous = req.warm.as_ref().map_or(0.0, |w| w.objective);
    // Where the previous plan's shifted controls are that plan again: its
    // state flown on for the time elapsed (`continue_state`), when the
    // warm start knows the state and the plan was exact.
    let before = req.warm.as_ref().and_then(|w| {
        let z = w.state?;
        (w.objective <= EXACT).then(|| flight(&req.params, &z, w.elapsed))
    });
    let turn = req
        .warm
        .as_ref()
        .and_then(|w| turn_target(w.final_phi, req.goal.phi))
        .filter(|_| prob.weights.get()[2] > 0.0);
    // The warm and the cold search both poll `stop`, one at a time.
    let stop = core::cell::RefCell::new(stop);
    let poll = || (stop.borrow_mut())();
    let (best, warm) = match req.method {
        Method::Fast => warm_then_cold(
            &mut prob,
            warm,
            fallback,
            |p, u| {
                p.turn = turn;
                let shifted = p.project(&u);
                let u = repair_warm(p, shifted);
                let mut c = lm::run(p, u, opts.max_iterations, &mut { poll });
                let continues = |c: &Option<Candidate<M>>| {
                    c.as_ref().is_some_and(|c| {
                        c.feasible && (c.cost <= EXACT || c.cost <= 1.5 * previous + 1e-6)
                    })
                };
                // Two bats and more: the continuations, the state's first
                // (it needs no evaluable seed at the new state), then the
                // goal's from a seed that evaluates.
                if N > 1 && !continues(&c) {
                    if let Some(k) =
                        before.and_then(|z| continue_state(p, shifted, z, &mut { poll }))
                    {
                        c = Some(k);
                    } else if c.is_some() {
                        if let Some(k) = continue_goal(p, u, turn, &mut { poll }) {
                            c = Some(k);
                        }
                    }
                }
                p.turn = None;
                // The candidate's cost on the objective's own terms (mod
                // 2 pi), so that it compares with a cold search's.
                c.map(|mut c| {
                    if turn.is_some() && c.cost > EXACT {
                        if let Ok((cost, _)) = p.eval(&c.u) {
                            c.cost = cost;
                        }
                    }
                    c
                })
            },
            |p| {
                // A one-bat's goal is seldom exact, so all its few starts run
                // and setting one aside would only restart it.
                let defer = if N > 1 { super::search::DEFER } else { &[] };
                // The second round (see `seeds::Window`): only when the first
                // round's first pass found nothing exact, and while there is
                // time and budget.
                let mut rising = |p: &mut Problem<'_, N, M, R>, best: Option<Candidate<M>>| {
                    if N == 1 || best.is_some_and(|c| c.cost <= EXACT) || p.exhausted() || poll() {
                        return Vec::new();
                    }
                    seeds::fast_seeds(p, opts, pool, Window::Rising)
                        .iter()
                        .collect()
                };
                let after = After {
                    defer,
                    second: Some(&mut rising),
                };
                let seeds = seeds::fast_seeds(p, opts, pool, Window::Falling);
                if pool.helpers() == 0 || req.max_evaluations.is_some() {
                    return multi_start(p, seeds.iter(), opts.max_iterations, after, &mut { poll });
                }
                let weights = p.weights;
                multi_start_pooled(
                    p,
                    seeds.iter(),
                    opts.max_iterations,
                    after,
                    &mut { poll },
                    (pool, || {
                        start_fn::<N, M, R>(req, weights, opts.max_iterations)
                    }),
                    |p, (e, r)| {
                        p.evaluations += e;
                        p.refused.add(&r);
                    },
                )
            },
        ),
        Method::Paper => warm_then_cold(
            &mut prob,
            warm,
            fallback,
            |p, u| bfgs::run(p, u, opts.paper_max_iterations, &mut { poll }),
            |p| bfgs::paper_cold(p, opts, &mut { poll }),
        ),
    };
    match best {
        Some(c) => Ok(finish(req, &prob, c, warm)),
        None => Err(PlanError::Infeasible(prob.refused.clone())),
    }
}

fn finish<const N: usize, const M: usize, const R: usize>(
    req: &PlanRequest,
    prob: &Problem<'_, N, M, R>,
    c: Candidate<M>,
    warm: WarmOutcome,
) -> Plan {
    use super::Termination;
    let controls: Vec<f64> = c.u.iter().copied().collect();
    // Re-run the model on the final controls for the full record; the
    // controls came out of successful evaluations, so this succeeds.
    let (impacts, final_state) = match simulate(&req.params, &req.state, &controls) {
        Ok(t) => (t.impacts, t.final_state),
        Err(_) => (Vec::new(), req.state),
    };
    let violations = req
        .limits
        .violations(flight_times(&controls), &impacts, &req.params);
    let objective = objective(
        &prob.weights,
        req.params.gyration_sq(),
        &final_state,
        &req.goal,
    );
    let exact = objective <= EXACT;
    let termination = if exact {
        Termination::Exact
    } else {
        c.termination
    };
    Plan {
        feasible: violations.is_empty() && impacts.len() == N,
        controls,
        objective,
        exact,
        violations,
        impacts,
        final_state,
        evaluations: prob.evaluations,
        iterations: c.iterations,
        termination,
        warm,
        method: req.method,
        weights: prob.weights,
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use crate::plan::benchset::reachable;
    use crate::plan::search::split_dual;
    use crate::rng::Rng;

    /// The staged derivative pass against the whole model on `Dual<M>`
    /// (`rows` over `forward`): the same residuals bit for bit, the same
    /// derivatives (a zero's sign aside), margins on and off, at each
    /// reachable case's controls and at perturbed ones, for 1 to 4 bats,
    /// written over the buffers' old contents.
    fn staged_is_whole<const N: usize, const M: usize, const R: usize>(seed: u64) -> usize {
        let mut rng = Rng::new(seed);
        let mut compared = 0;
        for case in reachable(12, N, seed) {
            let req = &case.request;
            let mut prob = Problem::<N, M, R>::new(req);
            for trial in 0..8 {
                let u = SVector::<f64, M>::from_fn(|i, _| {
                    let spread = if trial == 0 { 0.0 } else { 0.05 };
                    case.truth[i] * (1.0 + spread * (2.0 * rng.unit() - 1.0))
                });
                for margins in [false, true] {
                    prob.set_margins(margins);
                    let ud = dual_controls(&u);
                    let z0 = DiskState::<Dual<M>>::lift(&prob.z0);
                    let whole = forward(prob.params, &z0, &Problem::<N, M, R>::controls(&ud))
                        .ok()
                        .and_then(|fwd| split_dual(&prob.rows(&ud, &fwd)));
                    // Into buffers full of NaN, as the optimiser's are full
                    // of the last iterate's rows: an entry left unwritten
                    // would show.
                    let mut rs = SVector::<f64, R>::repeat(f64::NAN);
                    let mut js = SMatrix::<f64, R, M>::repeat(f64::NAN);
                    let staged = prob
                        .residuals_jacobian_into(&u, &mut rs, &mut js)
                        .then_some((rs, js));
                    match (whole, staged) {
                        (None, None) => {}
                        (Some((rw, jw)), Some((rs, js))) => {
                            for (a, b) in rw.iter().zip(rs.iter()) {
                                assert_eq!(a.to_bits(), b.to_bits(), "N {N}, u {u}");
                            }
                            for (a, b) in jw.iter().zip(js.iter()) {
                                assert!(a == b, "N {N}, u {u}: {a} against {b}");
                            }
                            compared += 1;
                        }
                        (w, s) => panic!("N {N}, u {u}: whole {w:?}, staged {s:?}"),
                    }
                }
            }
        }
        compared
    }

    /// Case `i` of seed 23's 200 three-bats, replanned 1 ms on with 1 mm
    /// and 1 cm/s of error (`benchset::perturbed`, the warm start made from
    /// its state), and the previous plan's controls shifted by the time
    /// elapsed and projected, as the warm search first sees them.
    fn replanned_seed_23(i: usize) -> (PlanRequest, SVector<f64, 7>) {
        let req = &reachable(200, 3, 23)[i].request;
        let cold = crate::plan::plan(req).unwrap();
        let next = crate::plan::benchset::perturbed(req, &cold, 0.001, 0.1, 1.0);
        let w = next.warm.as_ref().unwrap();
        let mut u = SVector::<f64, 7>::from_column_slice(&w.controls);
        u[0] -= w.elapsed;
        let u = Problem::<3, 7, { rows_for(3) }>::new(&next).project(&u);
        (next, u)
    }

    /// `c` is exact and feasible on the objective's own terms, and `plan`
    /// of `next` is an exact, feasible warm hit.
    fn exact_and_a_warm_hit(
        p: &mut Problem<'_, 3, 7, { rows_for(3) }>,
        c: &Candidate<7>,
        next: &PlanRequest,
        i: usize,
    ) {
        p.turn = None;
        let (cost, fwd) = p.eval(&c.u).unwrap();
        assert!(cost <= EXACT && p.feasible(&c.u, &fwd), "case {i}: {cost}");
        let warm = crate::plan::plan(next).unwrap();
        assert_eq!(warm.warm, WarmOutcome::Hit, "case {i}");
        assert!(warm.exact && warm.feasible, "case {i}");
    }

    /// Seed 23's cases 16, 126 and 171, replanned 1 ms on with 1 mm and
    /// 1 cm/s of error (`examples/warm_hits 200 23`): the direct warm
    /// search from the shifted (and repaired) seed ends inexact in another
    /// basin, the goal's continuation from the same seed is exact and
    /// feasible, and the problem's goal and turn are as they were after it.
    /// Through `plan`, each is a warm hit.
    #[test]
    fn the_goals_continuation_carries_a_warm_seed_the_direct_search_loses() {
        for i in [16, 126, 171] {
            let (next, shifted) = replanned_seed_23(i);
            let w = next.warm.as_ref().unwrap();
            let turn = turn_target(w.final_phi, next.goal.phi);
            let mut p = Problem::<3, 7, { rows_for(3) }>::new(&next);
            p.turn = turn;
            let u = repair_warm(&mut p, shifted);
            let direct = lm::run(&mut p, u, next.options.max_iterations, &mut || false).unwrap();
            assert!(direct.cost > 1e-6, "case {i}: the direct search is exact");
            let (goal, evaluations) = (p.goal, p.evaluations);
            let c = continue_goal(&mut p, u, turn, &mut || false).unwrap();
            assert!(c.feasible && c.cost <= EXACT, "case {i}: {c:?}");
            assert!(p.evaluations > evaluations);
            assert_eq!((p.goal, p.turn), (goal, turn), "case {i}");
            exact_and_a_warm_hit(&mut p, &c, &next, i);
        }
    }

    /// Seed 23's cases 21 and 95, replanned as above: the shifted seed
    /// cannot be evaluated at the new state (at bat 2 the disk is inside
    /// R + h; at bat 3 it is not approaching the batter), so neither the
    /// direct search nor the goal's continuation can start, and without
    /// the previous plan's state the plan is a cold search's. With the
    /// state, the state's continuation carries the seed to an exact,
    /// feasible plan on the new state, the problem's state as it was after
    /// it, and through `plan` each is a warm hit.
    #[test]
    fn the_states_continuation_carries_a_seed_the_new_state_refuses() {
        for i in [21, 95] {
            let (next, u) = replanned_seed_23(i);
            let w = next.warm.as_ref().unwrap();
            let mut p = Problem::<3, 7, { rows_for(3) }>::new(&next);
            assert!(
                p.eval_feasible(&u).is_none(),
                "case {i}: the seed evaluates"
            );
            p.turn = turn_target(w.final_phi, next.goal.phi);
            let before = flight(&next.params, &w.state.unwrap(), w.elapsed);
            let c = continue_state(&mut p, u, before, &mut || false).unwrap();
            assert_eq!(p.z0, next.state, "case {i}");
            exact_and_a_warm_hit(&mut p, &c, &next, i);
            let mut stateless = next.clone();
            stateless.warm.as_mut().unwrap().state = None;
            let fell = crate::plan::plan(&stateless).unwrap();
            assert_eq!(fell.warm, WarmOutcome::MissFellBackCold, "case {i}");
        }
    }

    #[test]
    fn the_staged_derivative_pass_is_the_whole_models() {
        assert!(staged_is_whole::<1, 3, { rows_for(1) }>(3) > 100);
        assert!(staged_is_whole::<2, 5, { rows_for(2) }>(4) > 100);
        assert!(staged_is_whole::<3, 7, { rows_for(3) }>(5) > 100);
        assert!(staged_is_whole::<4, 9, { rows_for(4) }>(6) > 100);
    }
}
