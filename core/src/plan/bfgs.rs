//! The paper's method (sections 3.2 and 4): a grid of seeds evaluated once
//! each, the best one, then unconstrained BFGS with a backtracking line
//! search and central-difference gradients. Limits are checked afterwards:
//! a minimiser that breaks one is reported as not feasible, as the paper's
//! planner filters it out.

use nalgebra::{SMatrix, SVector};

use super::problem::Problem;
use super::search::{Candidate, better};
use super::seeds::Seeds;
use super::{PlannerOptions, Termination};
use crate::state::DiskState;

/// The objective, +inf where the model refuses (no impact possible).
fn phi<const N: usize, const M: usize, const R: usize>(
    prob: &mut Problem<'_, N, M, R>,
    u: &SVector<f64, M>,
) -> f64 {
    match prob.eval(u) {
        Ok((c, _)) if c.is_finite() => c,
        _ => f64::INFINITY,
    }
}

/// Central differences, h = 1e-6 max(1, |u_i|); one-sided where one side
/// is refused by the model, zero where both are.
fn gradient<const N: usize, const M: usize, const R: usize>(
    prob: &mut Problem<'_, N, M, R>,
    u: &SVector<f64, M>,
    f0: f64,
) -> SVector<f64, M> {
    let mut g = SVector::<f64, M>::zeros();
    for i in 0..M {
        let h = 1e-6 * u[i].abs().max(1.0);
        let mut up = *u;
        up[i] += h;
        let mut dn = *u;
        dn[i] -= h;
        let (fp, fm) = (phi(prob, &up), phi(prob, &dn));
        g[i] = match (fp.is_finite(), fm.is_finite()) {
            (true, true) => (fp - fm) / (2.0 * h),
            (true, false) => (fp - f0) / h,
            (false, true) => (f0 - fm) / h,
            (false, false) => 0.0,
        };
    }
    g
}

/// BFGS from `u0`. `None` when the objective is not defined at `u0`.
pub(super) fn run<const N: usize, const M: usize, const R: usize>(
    prob: &mut Problem<'_, N, M, R>,
    u0: SVector<f64, M>,
    max_iterations: usize,
    stop: &mut dyn FnMut() -> bool,
) -> Option<Candidate<M>> {
    let mut u = u0;
    let mut f = phi(prob, &u);
    if !f.is_finite() {
        return None;
    }
    let mut g = gradient(prob, &u, f);
    let mut h = SMatrix::<f64, M, M>::identity();
    let mut iterations = 0;
    let mut termination = Termination::MaxIterations;
    let mut reset = false;
    while iterations < max_iterations as u64 {
        if f <= super::lm::TARGET {
            termination = Termination::Exact;
            break;
        }
        if prob.exhausted() {
            termination = Termination::Budget;
            break;
        }
        if stop() {
            termination = Termination::Stopped;
            break;
        }
        iterations += 1;
        let mut p = -(h * g);
        let mut slope = p.dot(&g);
        if !(slope < 0.0) {
            h = SMatrix::identity();
            p = -g;
            slope = -g.norm_squared();
        }
        // Backtracking line search with Armijo's condition.
        let mut alpha = 1.0;
        let mut next = None;
        while alpha > 1e-12 {
            let trial = u + p * alpha;
            let ft = phi(prob, &trial);
            if ft <= f + 1e-4 * alpha * slope {
                next = Some((trial, ft));
                break;
            }
            alpha *= 0.5;
        }
        let Some((u_new, f_new)) = next else {
            if reset {
                termination = Termination::Converged;
                break;
            }
            // The curvature estimate may have gone bad: restart from the
            // gradient before giving up.
            h = SMatrix::identity();
            reset = true;
            continue;
        };
        reset = false;
        let g_new = gradient(prob, &u_new, f_new);
        let s = u_new - u;
        let y = g_new - g;
        let sy = s.dot(&y);
        if sy > 1e-16 {
            let rho = 1.0 / sy;
            let i = SMatrix::<f64, M, M>::identity();
            h = (i - s * y.transpose() * rho) * h * (i - y * s.transpose() * rho)
                + s * s.transpose() * rho;
        }
        let change = (f - f_new).abs();
        u = u_new;
        f = f_new;
        g = g_new;
        // The paper stops when |g(u_k+1) - g(u_k)| is small.
        if change <= 1e-18 + 1e-14 * f {
            termination = Termination::Converged;
            break;
        }
    }
    let feasible = match prob.eval(&u) {
        Ok((_, fwd)) => prob.feasible(&u, &fwd),
        Err(_) => false,
    };
    Some(Candidate {
        u,
        cost: f,
        feasible,
        deferred: false,
        iterations,
        lambda: 0.0,
        pressed: false,
        termination,
    })
}

/// Evenly spaced values lo..=hi.
fn linspace(lo: f64, hi: f64, n: usize, i: usize) -> f64 {
    if n <= 1 {
        lo
    } else {
        lo + (hi - lo) * i as f64 / (n - 1) as f64
    }
}

/// Grid ranges per control: (lo, hi, count).
fn grid_axes<const M: usize>(opts: &PlannerOptions) -> [(f64, f64, usize); M] {
    let mut axes = [(0.0, 0.0, 0); M];
    if M == 3 {
        // Section 5.2: t1 = 0.5:0.05:1.5, thetad = 0:0.1:1.2, t2 = 0.5:0.05:1.5.
        axes[0] = (0.5, 1.5, 21);
        axes[1] = (0.0, 1.2, 13);
        axes[2] = (0.5, 1.5, 21);
        return axes;
    }
    // Section 4.3: 10-20 points per time, 5-10 per velocity. Time ranges
    // cover the paper's Figure 9 plan (flights of 1.19, 2.52, 1.28, 0.87 s).
    for (i, a) in axes.iter_mut().enumerate() {
        *a = if i % 2 == 1 {
            (-0.4, 1.2, opts.paper_grid_rates)
        } else if i == 0 || i == M - 1 {
            (0.3, 1.5, opts.paper_grid_times)
        } else {
            (0.5, 2.7, opts.paper_grid_times)
        };
    }
    axes
}

/// The best `seeds.cap` feasible points of the grid by objective: section 4
/// has the planner filter out infeasible controls, and section 4.1 places
/// the seed grid inside the feasible region.
fn grid_seeds<const N: usize, const M: usize, const R: usize>(
    prob: &mut Problem<'_, N, M, R>,
    opts: &PlannerOptions,
    seeds: &mut Seeds<M>,
    stop: &mut dyn FnMut() -> bool,
) {
    let axes = grid_axes::<M>(opts);
    let mut idx = [0usize; M];
    let mut count: u64 = 0;
    loop {
        let mut u = [0.0; M];
        for i in 0..M {
            u[i] = linspace(axes[i].0, axes[i].1, axes[i].2, idx[i]);
        }
        if let Some((f, _)) = prob.eval_feasible(&SVector::from(u)) {
            seeds.insert(f, &u);
        }
        count += 1;
        if count % 4096 == 0 && (prob.exhausted() || stop()) {
            return;
        }
        // Odometer over the grid.
        let mut k = 0;
        loop {
            if k == M {
                return;
            }
            idx[k] += 1;
            if idx[k] < axes[k].2 {
                break;
            }
            idx[k] = 0;
            k += 1;
        }
    }
}

/// Section 4.3: one-bat plans to random stationary subgoals near the goal,
/// extrapolated to N-bat seeds u = (t1, w1, 2 t1, w1, 2 t2, w1, ..., t2).
fn heuristic_seeds<const N: usize, const M: usize, const R: usize>(
    prob: &mut Problem<'_, N, M, R>,
    opts: &PlannerOptions,
    seeds: &mut Seeds<M>,
    stop: &mut dyn FnMut() -> bool,
) {
    // The subgoals come from the request's seed, so a plan is reproducible.
    let mut rng = crate::rng::Rng::new(opts.rng_seed);
    for _ in 0..opts.paper_heuristic_subgoals {
        let sub = DiskState {
            x: prob.goal.x + 10.0 * (rng.unit() - 0.5),
            y: prob.goal.y + 10.0 * (rng.unit() - 0.5),
            ..DiskState::default()
        };
        let mut one = Problem::<1, 3, 14>::from_parts(
            prob.params,
            prob.limits,
            prob.z0,
            sub,
            crate::objective::Weights::ONE_BAT,
            prob.budget.saturating_sub(prob.evaluations),
        );
        let mut grid = Seeds::<3>::new(1);
        grid_seeds(&mut one, opts, &mut grid, stop);
        let found = grid
            .iter()
            .next()
            .and_then(|u| run(&mut one, u, opts.paper_max_iterations, stop));
        prob.evaluations += one.evaluations;
        let Some(c) = found else { continue };
        let (t1, w1, t2) = (c.u[0], c.u[1], c.u[2]);
        let mut u = SVector::<f64, M>::zeros();
        for k in 0..N {
            u[2 * k] = match k {
                0 => t1,
                1 => 2.0 * t1,
                _ => 2.0 * t2,
            };
            u[2 * k + 1] = w1;
        }
        u[2 * N] = t2;
        // Not filtered: the extrapolation is rough by design, and BFGS
        // (unconstrained) is what the heuristic seeds; its result is filtered.
        let f = phi(prob, &u);
        seeds.insert(f, &u.into());
    }
}

/// The paper's cold search: the grid (and for N >= 2 the heuristic's
/// seeds), then BFGS from the best seed. When its minimiser breaks a limit
/// the next-best seed is tried, up to `paper_starts_*` starts: Figure 8's
/// caption names this "second best but feasible" alternative. The default
/// for the one-bat is a single start, the paper's method as Figure 8 ran it.
pub(super) fn paper_cold<const N: usize, const M: usize, const R: usize>(
    prob: &mut Problem<'_, N, M, R>,
    opts: &PlannerOptions,
    stop: &mut dyn FnMut() -> bool,
) -> Option<Candidate<M>> {
    let starts = if N == 1 {
        opts.paper_starts_one
    } else {
        opts.paper_starts_multi
    };
    let mut grid = Seeds::<M>::new(starts);
    grid_seeds(prob, opts, &mut grid, stop);
    // The 4.3 heuristic's seeds are tried in their own right: ranked
    // against the grid by an objective that the orientation term dominates,
    // they would rarely be chosen, yet they are the paper's real-time answer.
    let mut heuristic = Seeds::<M>::new(opts.paper_heuristic_subgoals);
    if N > 1 {
        heuristic_seeds(prob, opts, &mut heuristic, stop);
    }
    let mut best = None;
    for u0 in heuristic.iter().chain(grid.iter()) {
        if prob.exhausted() || stop() {
            break;
        }
        let Some(c) = run(prob, u0, opts.paper_max_iterations, stop) else {
            continue;
        };
        best = better(best, c);
        if c.feasible && c.cost <= super::lm::TARGET {
            break;
        }
    }
    best
}
