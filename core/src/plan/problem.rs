//! One planning problem: the model, the goal and the limits behind a
//! control vector of fixed size M = 2N + 1, and the driver that runs a
//! method on it.

use nalgebra::{SMatrix, SVector};

use super::{
    Infeasibility, Method, Plan, PlanError, PlanRequest, Termination, WarmOutcome, bfgs, lm, seeds,
};
use crate::dual::Dual;
use crate::limits::{Limits, flight_times};
use crate::model::{Controls, Forward, ModelError, forward, simulate};
use crate::objective::{EXACT, Weights, objective, residuals};
use crate::params::Params;
use crate::real::Real;
use crate::state::DiskState;

/// Margin kept inside the strict batter-velocity bounds, rad/s.
const RATE_MARGIN: f64 = 1e-6;

pub(super) struct Problem<'a, const N: usize, const M: usize> {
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
}

/// A candidate solution.
#[derive(Debug, Clone, Copy)]
pub(super) struct Candidate<const M: usize> {
    pub u: SVector<f64, M>,
    pub cost: f64,
    pub feasible: bool,
    pub iterations: u64,
    pub termination: Termination,
}

impl<'a, const N: usize, const M: usize> Problem<'a, N, M> {
    pub fn new(req: &'a PlanRequest) -> Self {
        debug_assert_eq!(M, 2 * N + 1);
        let s = req.limits.spec();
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
            params: &req.params,
            limits: &req.limits,
            z0: req.state,
            goal: req.goal,
            weights: req.effective_weights(),
            seed_weights: {
                let mut c = req.effective_weights().get();
                c[2] = 0.0;
                Weights::new(c).unwrap_or(Weights::ONE_BAT)
            },
            evaluations: 0,
            budget: req.max_evaluations.unwrap_or(u64::MAX),
            refused: Infeasibility::default(),
            lower,
            upper,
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
        let cost = objective(
            &self.weights,
            self.params.gyration_sq(),
            &fwd.final_state,
            &self.goal,
        );
        Ok((cost, fwd))
    }

    /// True when the impacts and flights of `u` satisfy every limit.
    pub fn feasible(&self, u: &SVector<f64, M>, fwd: &Forward<f64, N>) -> bool {
        self.limits
            .is_feasible(flight_times(u.as_slice()), &fwd.impacts)
    }

    /// Cost of a feasible `u`; `None` (and the reason counted) otherwise.
    pub fn eval_feasible(&mut self, u: &SVector<f64, M>) -> Option<f64> {
        match self.eval(u) {
            Ok((cost, fwd)) => {
                if self.feasible(u, &fwd) && cost.is_finite() {
                    Some(cost)
                } else {
                    let refused = &mut self.refused;
                    self.limits
                        .for_each_violation(flight_times(u.as_slice()), &fwd.impacts, |v| {
                            refused.count_violation(&v)
                        });
                    None
                }
            }
            Err(e) => {
                self.refused.count_error(&e);
                None
            }
        }
    }

    /// Weighted residuals and their exact Jacobian with respect to u.
    pub fn residuals_jacobian(
        &mut self,
        u: &SVector<f64, M>,
    ) -> Option<(SVector<f64, 6>, SMatrix<f64, 6, M>)> {
        self.evaluations += 1;
        let mut ud = [Dual::<M>::default(); M];
        for (i, d) in ud.iter_mut().enumerate() {
            *d = Dual::var(u[i], i);
        }
        let z0 = DiskState::<Dual<M>>::lift(&self.z0);
        let fwd = forward(self.params, &z0, &Self::controls(&ud)).ok()?;
        let r = residuals(
            &self.weights,
            self.params.gyration_sq(),
            &fwd.final_state,
            &self.goal,
        );
        let mut rv = SVector::<f64, 6>::zeros();
        let mut j = SMatrix::<f64, 6, M>::zeros();
        for (k, rk) in r.iter().enumerate() {
            rv[k] = rk.re;
            for i in 0..M {
                j[(k, i)] = rk.eps[i];
            }
        }
        rv.iter()
            .chain(j.iter())
            .all(|v| v.is_finite())
            .then_some((rv, j))
    }

    /// Clamp into the box bounds.
    pub fn project(&self, u: &SVector<f64, M>) -> SVector<f64, M> {
        u.zip_zip_map(&self.lower, &self.upper, |v, lo, hi| v.max(lo).min(hi))
    }
}

/// Keep the better of two candidates: feasible first, then lower cost.
pub(super) fn better<const M: usize>(
    a: Option<Candidate<M>>,
    b: Candidate<M>,
) -> Option<Candidate<M>> {
    match a {
        None => Some(b),
        Some(a) => {
            let b_wins =
                (b.feasible && !a.feasible) || (b.feasible == a.feasible && b.cost < a.cost);
            Some(if b_wins { b } else { a })
        }
    }
}

pub(super) fn solve<const N: usize, const M: usize>(
    req: &PlanRequest,
    stop: &mut dyn FnMut() -> bool,
) -> Result<super::Plan, PlanError> {
    let mut prob = Problem::<N, M>::new(req);
    let opts = &req.options;
    let mut best: Option<Candidate<M>> = None;
    let mut warm = WarmOutcome::Cold;
    if let Some(w) = &req.warm {
        let mut u = SVector::<f64, M>::from_column_slice(&w.controls);
        u[0] -= w.elapsed;
        if u[0] >= req.limits.spec().min_flight {
            let cand = match req.method {
                Method::Fast => {
                    let u = prob.project(&u);
                    lm::run(&mut prob, u, opts.max_iterations, stop)
                }
                Method::Paper => bfgs::run(&mut prob, u, opts.paper_max_iterations, stop),
            };
            if let Some(c) = cand {
                // A warm result is accepted when it is feasible and at least
                // as good as the plan it continues (exact stays exact; an
                // inexact juggle plan may grow by half, plus 1e-6, which
                // covers the change of state since): otherwise a cold search
                // runs and the better of the two is returned.
                let good = c.feasible && (c.cost <= EXACT || c.cost <= 1.5 * w.objective + 1e-6);
                if good {
                    return Ok(finish(req, &prob, c, WarmOutcome::Hit));
                }
                best = better(best, c);
            }
        }
        warm = WarmOutcome::MissFellBackCold;
    }
    let cold = match req.method {
        Method::Fast => fast_cold(&mut prob, opts, stop),
        Method::Paper => bfgs::paper_cold(&mut prob, opts, stop),
    };
    if let Some(c) = cold {
        best = better(best, c);
    }
    match best {
        Some(c) => Ok(finish(req, &prob, c, warm)),
        None => Err(PlanError::Infeasible(prob.refused.clone())),
    }
}

fn fast_cold<const N: usize, const M: usize>(
    prob: &mut Problem<'_, N, M>,
    opts: &super::PlannerOptions,
    stop: &mut dyn FnMut() -> bool,
) -> Option<Candidate<M>> {
    let seeds = seeds::fast_seeds(prob, opts);
    let mut best: Option<Candidate<M>> = None;
    for seed in seeds.iter() {
        if prob.exhausted() || stop() {
            break;
        }
        if let Some(c) = lm::run(prob, seed, opts.max_iterations, stop) {
            best = better(best, c);
            if c.cost <= lm::TARGET {
                break;
            }
        }
    }
    best
}

fn finish<const N: usize, const M: usize>(
    req: &PlanRequest,
    prob: &Problem<'_, N, M>,
    c: Candidate<M>,
    warm: WarmOutcome,
) -> Plan {
    let controls: Vec<f64> = c.u.iter().copied().collect();
    // Re-run the model on the final controls for the full record; the
    // controls came out of successful evaluations, so this succeeds.
    let (impacts, final_state) = match simulate(&req.params, &req.state, &controls) {
        Ok(t) => (t.impacts, t.final_state),
        Err(_) => (Vec::new(), req.state),
    };
    let violations = req.limits.violations(flight_times(&controls), &impacts);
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
