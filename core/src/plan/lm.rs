//! Projected Levenberg–Marquardt on the weighted residuals, with exact
//! Jacobians, keeping every iterate feasible.

use nalgebra::SVector;

use super::Termination;
use super::problem::{Candidate, Problem};

/// Stop when the objective is this small: three orders of magnitude below
/// the paper's exactness threshold, so exact plans are exact with margin.
pub(super) const TARGET: f64 = 1e-12;

/// Run from a feasible `u0`; `None` when `u0` cannot be evaluated or breaks a
/// limit.
pub(super) fn run<const N: usize, const M: usize>(
    prob: &mut Problem<'_, N, M>,
    u0: SVector<f64, M>,
    max_iterations: usize,
    stop: &mut dyn FnMut() -> bool,
) -> Option<Candidate<M>> {
    prob.eval_feasible(&u0)?;
    let (mut r, mut j) = prob.residuals_jacobian(&u0)?;
    let mut u = u0;
    let mut cost = r.norm_squared();
    let mut lambda = 1e-3;
    let mut iterations = 0;
    let done = |u, cost, iterations, termination| {
        Some(Candidate {
            u,
            cost,
            feasible: true,
            iterations,
            termination,
        })
    };
    while iterations < max_iterations as u64 {
        if cost <= TARGET {
            return done(u, cost, iterations, Termination::Exact);
        }
        if prob.exhausted() {
            return done(u, cost, iterations, Termination::Budget);
        }
        if stop() {
            return done(u, cost, iterations, Termination::Stopped);
        }
        iterations += 1;
        let jt = j.transpose();
        let a = jt * j;
        let g = jt * r;
        let mut accepted = None;
        while lambda < 1e12 {
            let mut m = a;
            for i in 0..M {
                // Marquardt's scaling, floored so that controls the residuals
                // do not see (M > 6 for the three-bat) still get damped.
                m[(i, i)] += lambda * (a[(i, i)] + 1e-3);
            }
            let Some(chol) = m.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let u_try = prob.project(&(u - chol.solve(&g)));
            if (u_try - u).norm() <= 1e-13 * (1.0 + u.norm()) {
                return done(u, cost, iterations, Termination::Converged);
            }
            match prob.eval_feasible(&u_try) {
                Some(c) if c < cost => {
                    accepted = Some((u_try, c));
                    lambda = (lambda * 0.3).max(1e-12);
                    break;
                }
                _ => lambda *= 4.0,
            }
            if prob.exhausted() {
                break;
            }
        }
        let Some((u_new, c_new)) = accepted else {
            return done(u, cost, iterations, Termination::Converged);
        };
        let Some((r_new, j_new)) = prob.residuals_jacobian(&u_new) else {
            return done(u, cost, iterations, Termination::Converged);
        };
        let decrease = cost - c_new;
        u = u_new;
        r = r_new;
        j = j_new;
        cost = r.norm_squared();
        if decrease <= 1e-14 * cost && cost > TARGET {
            return done(u, cost, iterations, Termination::Converged);
        }
    }
    let term = if cost <= TARGET {
        Termination::Exact
    } else {
        Termination::MaxIterations
    };
    done(u, cost, iterations, term)
}
