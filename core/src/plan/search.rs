//! What every system shares: the interface a system's planning problem
//! gives the optimiser ([`Task`]), a candidate plan, the warm start and the
//! multi-start driver. The projected Levenberg–Marquardt of `lm` is written
//! against [`Task`] alone, so a new system (the hopper, polygons later)
//! brings its model, limits and seeds and reuses all of this.
//!
//! `M` is the number of controls, `R` the number of residual rows (the
//! objective's six, then margin rows that keep a plan off its limits).

use nalgebra::{SMatrix, SVector};

use super::{Termination, WarmOutcome, lm};

/// One system's planning problem as the optimiser sees it.
pub(crate) trait Task<const M: usize, const R: usize> {
    /// Turn the margin residuals on (the optimiser's first phase) or off.
    fn set_margins(&mut self, on: bool);
    /// Cost and merit (cost plus the margin terms when on) of a feasible
    /// `u`; `None` when the model refuses `u` or it breaks a limit (the
    /// reason is counted for the error when nothing works).
    fn eval_feasible(&mut self, u: &SVector<f64, M>) -> Option<(f64, f64)>;
    /// The residual rows and their exact Jacobian with respect to u.
    fn residuals_jacobian(
        &mut self,
        u: &SVector<f64, M>,
    ) -> Option<(SVector<f64, R>, SMatrix<f64, R, M>)>;
    /// Clamp `u` into the controls' box.
    fn project(&self, u: &SVector<f64, M>) -> SVector<f64, M>;
    /// The evaluation budget is spent.
    fn exhausted(&self) -> bool;
    /// Largest change of control `i` in one iteration (a trust region: the
    /// maps through impacts are strongly nonlinear).
    fn max_step(&self, i: usize) -> f64;
}

/// Residual rows computed on dual numbers, split into values and the
/// Jacobian; `None` when any entry is not finite. Every task's
/// `residuals_jacobian` ends here.
pub(crate) fn split_dual<const M: usize, const R: usize>(
    rows: &[crate::dual::Dual<M>; R],
) -> Option<(SVector<f64, R>, SMatrix<f64, R, M>)> {
    // One pass, written once, and the finiteness of every entry folded
    // without an early exit (the check is the same; a short-circuiting
    // chain of iterators over the 280 entries of a three-bat's rows cost
    // 18% of a cold plan's instructions, callgrind on examples/plan_digest).
    let mut finite = true;
    let rv = SVector::<f64, R>::from_fn(|k, _| {
        let v = rows[k].re;
        finite &= v.is_finite();
        v
    });
    let j = SMatrix::<f64, R, M>::from_fn(|k, i| {
        let v = rows[k].eps[i];
        finite &= v.is_finite();
        v
    });
    finite.then_some((rv, j))
}

/// The controls as dual variables: control i carries d/du_i = 1.
pub(crate) fn dual_controls<const M: usize>(u: &SVector<f64, M>) -> [crate::dual::Dual<M>; M] {
    core::array::from_fn(|i| crate::dual::Dual::var(u[i], i))
}

/// Clamp `u` into the box [lower, upper].
pub(crate) fn clamp<const M: usize>(
    u: &SVector<f64, M>,
    lower: &SVector<f64, M>,
    upper: &SVector<f64, M>,
) -> SVector<f64, M> {
    u.zip_zip_map(lower, upper, |v, lo, hi| v.max(lo).min(hi))
}

/// Check a warm start's shape (`needed` controls for a `what`) and numbers.
pub(crate) fn check_warm(
    w: &super::WarmStart,
    needed: usize,
    what: &str,
) -> Result<(), super::PlanError> {
    if w.controls.len() != needed {
        return Err(super::PlanError::InvalidWarmStart(format!(
            "{} controls for a {what} (needs {needed})",
            w.controls.len()
        )));
    }
    if !w
        .controls
        .iter()
        .chain([&w.elapsed, &w.objective])
        .chain(&w.events)
        .all(|v| v.is_finite())
        || w.elapsed < 0.0
    {
        return Err(super::PlanError::InvalidWarmStart(
            "non-finite numbers or negative elapsed time".into(),
        ));
    }
    Ok(())
}

/// A candidate solution.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Candidate<const M: usize> {
    pub u: SVector<f64, M>,
    pub cost: f64,
    pub feasible: bool,
    /// No margin band is entered: the plan keeps clear of every limit.
    pub interior: bool,
    pub iterations: u64,
    pub termination: Termination,
}

/// Keep the better of two candidates: feasible first, then lower cost.
pub(crate) fn better<const M: usize>(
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

/// Further starts tried for an interior plan once an exact plan on a
/// limit's edge is found.
const EDGE_PATIENCE: usize = 6;

/// Levenberg–Marquardt from each seed in turn, best first; stop at the first
/// exact plan clear of the limits (an exact one on a limit's edge is kept
/// while a few more seeds are tried).
pub(crate) fn multi_start<const M: usize, const R: usize, P: Task<M, R>>(
    prob: &mut P,
    seeds: impl Iterator<Item = SVector<f64, M>>,
    max_iterations: usize,
    stop: &mut dyn FnMut() -> bool,
) -> Option<Candidate<M>> {
    let mut best: Option<Candidate<M>> = None;
    let mut patience = EDGE_PATIENCE;
    for seed in seeds {
        if prob.exhausted() || stop() {
            break;
        }
        if let Some(c) = lm::run(prob, seed, max_iterations, stop) {
            best = better(best, c);
            if c.cost <= lm::TARGET && c.interior {
                break;
            }
        }
        if best.is_some_and(|b| b.cost <= lm::TARGET) {
            if patience == 0 {
                break;
            }
            patience -= 1;
        }
    }
    best
}

/// The warm start of section 4.5, for any system: a local search from the
/// previous solution (already shifted by the system to the new state's
/// time; `None` when no longer usable), accepted when feasible and at least
/// as good as the plan it continues (exact stays exact; an inexact plan may
/// grow by half, plus 1e-6, which covers the change of state since).
/// Otherwise the cold search runs and the better of the two is returned:
/// a warm result never silently replaces a better cold one.
pub(crate) fn warm_then_cold<const M: usize, P>(
    prob: &mut P,
    warm: Option<(Option<SVector<f64, M>>, f64)>,
    mut local: impl FnMut(&mut P, SVector<f64, M>) -> Option<Candidate<M>>,
    cold: impl FnOnce(&mut P) -> Option<Candidate<M>>,
) -> (Option<Candidate<M>>, WarmOutcome) {
    let mut best = None;
    let mut outcome = WarmOutcome::Cold;
    if let Some((seed, previous)) = warm {
        if let Some(c) = seed.and_then(|u| local(prob, u)) {
            let good = c.feasible && (c.cost <= crate::EXACT || c.cost <= 1.5 * previous + 1e-6);
            if good {
                return (Some(c), WarmOutcome::Hit);
            }
            best = better(best, c);
        }
        outcome = WarmOutcome::MissFellBackCold;
    }
    if let Some(c) = cold(prob) {
        best = better(best, c);
    }
    (best, outcome)
}
