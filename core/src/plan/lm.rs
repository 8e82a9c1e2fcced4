//! Projected Levenberg–Marquardt on the weighted residuals, with exact
//! Jacobians, keeping every iterate feasible.
//!
//! Two phases. The first minimises the objective's residuals together with
//! margin residuals that keep the plan off the edges of the feasible region
//! (see `problem::rows`): with 2N + 1 controls for 6 residuals there is
//! usually room to be exact *and* interior, and an interior plan survives
//! the perturbations a replan must absorb. If the first phase does not end
//! exact, the second polishes the objective alone from where it stopped,
//! so a goal reachable only at a limit's edge is still reached.

use nalgebra::SVector;

use super::Termination;
use super::search::{Candidate, Task};

/// Stop when the objective is this small: three orders of magnitude below
/// the paper's exactness threshold, so exact plans are exact with margin.
pub(super) const TARGET: f64 = 1e-12;

/// Where a start is set aside: at iteration `at` of the first phase (of this
/// run of it), when its merit is still above `above` (see `search::DEFER`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Cut {
    pub at: u64,
    pub above: f64,
}

/// An iteration whose full step a limit refused, and whose shortened step
/// lowered the merit by at most this fraction of it, ends its start as
/// converged (unless it is exact): the start is pressed against a limit
/// that its descent points through, and what is left of its run is steps of
/// micrometres along the edge, each refused first (traced on `plan_digest
/// 200 11`: case 73's start resumed at iteration 40 ran to the bound, 440,
/// at merit 1,610, its merit falling by a median 5e-8 of itself each
/// iteration after the first such one). Without this, only `Task::stall`
/// (1e-12 of the merit) or the damping's ceiling ended such a start.
///
/// Chosen over `plan_digest 200` of seeds 11, 23, 31, 41, 53 and 67 (one
/// thread; instructions by callgrind, over the six, on a build that read
/// the threshold at run time), and checked on seeds 71, 83, 97 and 101:
///
/// | at | exact of 1,206 | plans unchanged | instructions | check: exact of 804 |
/// |---|---|---|---|---|
/// | off | 1,197 | 1,206 | 100 % | 797 |
/// | 1e-4 | 1,197 | 1,200 | 96.6 % | - |
/// | 1e-3 | 1,197 | 1,197 | 96.2 % | 797 (802 unchanged) |
/// | 1e-2 | 1,198 | 1,193 | 95.2 % | 796 |
///
/// As built, 7,715 M instructions over the six before, 7,430 M after.
/// `flatland bench`'s 40 goals plan the same (digest `c3466da502874db6`) in
/// 185,755 evaluations rather than 187,974, Figure 9 the same in 4,136
/// rather than 4,254, and a goal no start reaches (`core/tests/pool.rs`)
/// in 10,336 rather than 18,030.
const STUCK: f64 = 1e-3;

/// The plateau test's window (see `Task::plateau`): a phase's merit is
/// compared with its merit this many iterations before, from iteration
/// [`PLATEAU_FROM`] of the phase on (of each stage of a start set aside
/// and resumed: a resumed start's window begins again).
pub(crate) const PLATEAU_SPAN: usize = 20;
/// See [`PLATEAU_SPAN`].
pub(crate) const PLATEAU_FROM: u64 = 40;
const _: () = assert!(PLATEAU_FROM >= PLATEAU_SPAN as u64);

/// The damping a start begins with.
const LAMBDA0: f64 = 1e-3;

/// Where a start begins: a seed, or a start set aside (see `search::DEFER`)
/// and now resumed, with the iterations it has run and its damping where it
/// stopped. A resumed start keeps its damping (before, each stage began
/// again at 1e-3), and a plan's `iterations` counts every stage of its start
/// (before, only the last). Each stage may still run `max_iterations`: the
/// cut stages stop at 20 and 40, so the bound matters in the last one.
///
/// Measured on `plan_digest 200` of seeds 11, 23, 31, 41, 53 and 67: 1,197
/// exact plans of 1,206 and 6,199,854 evaluations, against 1,196 and
/// 6,226,294 with the damping reset at each stage. With one bound of
/// `max_iterations` over every stage as well: 1,196 and 6,207,298.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Start<const M: usize> {
    /// The iterate.
    pub u: SVector<f64, M>,
    /// First-phase iterations run so far.
    pub iterations: u64,
    /// The damping there.
    pub lambda: f64,
}

impl<const M: usize> Start<M> {
    /// A fresh start from the seed `u`.
    pub fn seed(u: SVector<f64, M>) -> Self {
        Self {
            u,
            iterations: 0,
            lambda: LAMBDA0,
        }
    }
}

/// Run from a feasible `u0`; `None` when `u0` cannot be evaluated or breaks a
/// limit.
pub(super) fn run<const M: usize, const R: usize, P: Task<M, R>>(
    prob: &mut P,
    u0: SVector<f64, M>,
    max_iterations: usize,
    stop: &mut dyn FnMut() -> bool,
) -> Option<Candidate<M>> {
    run_cut(prob, Start::seed(u0), max_iterations, &[], stop)
}

/// The second phase alone (the objective, no margin residuals) from a
/// feasible `u0`: each stage of a warm seed's goal continuation
/// (`problem::continue_goal`).
pub(super) fn polish<const M: usize, const R: usize, P: Task<M, R>>(
    prob: &mut P,
    u0: SVector<f64, M>,
    max_iterations: usize,
    stop: &mut dyn FnMut() -> bool,
) -> Option<Candidate<M>> {
    prob.set_margins(false);
    phase(prob, Start::seed(u0), max_iterations, &[], stop)
}

/// [`run`] from `start`, set aside at the first of `cuts` it meets: the
/// result is then the iterate there, marked `deferred` (resumed with
/// [`Candidate::resume`]), and the second phase is not run.
pub(super) fn run_cut<const M: usize, const R: usize, P: Task<M, R>>(
    prob: &mut P,
    start: Start<M>,
    max_iterations: usize,
    cuts: &[Cut],
    stop: &mut dyn FnMut() -> bool,
) -> Option<Candidate<M>> {
    prob.set_margins(true);
    let first = phase(prob, start, max_iterations, cuts, stop);
    if first.as_ref().is_some_and(|c| c.deferred) {
        prob.set_margins(false);
        return first;
    }
    // Whether a margin term is active where phase one stopped: if none is,
    // its minimum is the objective's own and there is nothing to polish.
    let margin_active = first
        .as_ref()
        .and_then(|c| prob.eval_feasible(&c.u))
        .is_some_and(|(cost, merit)| merit > cost * (1.0 + 1e-12));
    prob.set_margins(false);
    let first = first?;
    // A first phase at rest far from exact is in a basin of its own, not
    // held off the goal by a margin: a polish from there seldom ends exact
    // (see the disk's `Task::polish_below`). One pressed against a limit
    // is polished whatever its objective: the margins may be what held it.
    if first.cost <= TARGET
        || !margin_active
        || (first.cost > prob.polish_below() && !first.pressed)
        || matches!(
            first.termination,
            Termination::Budget | Termination::Stopped
        )
    {
        return Some(first);
    }
    let second = phase(prob, Start::seed(first.u), max_iterations, &[], stop)?;
    let iterations = first.iterations + second.iterations;
    Some(Candidate {
        iterations,
        ..if second.cost <= first.cost {
            second
        } else {
            first
        }
    })
}

/// J^T J and J^T r over the rows in use: margin rows are zero unless a
/// limit is near, so most iterations see only the six objective rows.
///
/// Each entry is the same sum of the same products, in the same order, as
/// the outer products `row^T row` this replaced (plans bit for bit the
/// same), accumulated in place rather than through a temporary matrix a
/// row. Summing only the lower triangle and mirroring it ran as many
/// instructions in the release build (fat LTO): not kept.
#[inline]
fn normal_equations<const M: usize, const R: usize>(
    r: &SVector<f64, R>,
    j: &nalgebra::SMatrix<f64, R, M>,
) -> (nalgebra::SMatrix<f64, M, M>, SVector<f64, M>) {
    let mut a = nalgebra::SMatrix::<f64, M, M>::zeros();
    let mut g = SVector::<f64, M>::zeros();
    // A row is in use unless its residual and every derivative are zero
    // (NaN counts as in use), found column by column: J is stored by
    // columns, so this runs down contiguous memory (testing each row's
    // entries in turn was 23 % of this function's instructions).
    let mut used = [false; R];
    for (k, u) in used.iter_mut().enumerate() {
        *u = r[k] != 0.0;
    }
    for i in 0..M {
        for (k, u) in used.iter_mut().enumerate() {
            *u |= j[(k, i)] != 0.0;
        }
    }
    for k in (0..R).filter(|&k| used[k]) {
        let row: [f64; M] = core::array::from_fn(|i| j[(k, i)]);
        for q in 0..M {
            for p in 0..M {
                a[(p, q)] += row[p] * row[q];
            }
            g[q] += row[q] * r[k];
        }
    }
    (a, g)
}

/// The factors L D L^T of a symmetric positive-definite `m`, written over
/// it: L's strict lower triangle over `m`'s (its unit diagonal implied) and
/// 1 / D over `m`'s diagonal; the upper triangle is neither read nor
/// written. False when `m` is not positive definite (a pivot that is zero,
/// negative or NaN).
///
/// What an iteration's trials solve with, once per trial (2.3 an
/// iteration on the tail's goals). Until 2026-12-23 this was nalgebra's
/// Cholesky L L^T step for step, bit for bit, and its solve: seven square
/// roots and, in the two triangular solves, fourteen divisions and a dot
/// product summed term by term, one long chain of dependent operations.
/// Sampled (`perf record -e cpu-clock` over repeated plans of seed 11's
/// case73, 2026-12-23), those lines took 12 % of the plan's time while
/// being 5 % of its instructions. Here the only divisions are the seven
/// reciprocals of the pivots, the factor is right-looking (each column's
/// update of the rest is independent work), and both solves go column by
/// column, so each unknown waits for one multiply-subtract rather than a
/// division and a sum. Rounding differs from the L L^T factor's in the last
/// bits, so some plans differ in theirs. Measured on `plan_digest 200`
/// (one thread) over thirty sets (seeds 11, 23, 31, 41, 53, 67, the check
/// seeds 71, 83, 97, 101, and twenty more, 107 to 211): every set reaches
/// the same goals but seed 67, which loses case108 (exact in 4,038
/// evaluations before, 6.8e-2 after 13,472), a goal known to turn on
/// rounding (a stall test of 1e-10 lost it too, see `Task::stall`); the
/// 40 set and Figure 9 stay exact, in 173,642 evaluations against 173,647.
/// Warm hits (`warm_hits`, 200 of seeds 11, 23, 31, 41) are the same, 779
/// of 800, and the hopper's sets (`plan_digest hop 200` of seeds 7, 8, 11)
/// the same 600, 598 and 596 exact. Instructions fall by 0.9 % (callgrind,
/// `plan_digest 200 11`: 684.1 M to 678.1 M); time, which the chains
/// set, falls more: seed 11's slowest goals (case182, case73, case22,
/// case141), planned 20 times each on one thread, binaries alternated,
/// 6 to 10 % faster (case73 median 3,737 and 3,779 us to 3,449 and 3,375).
#[inline]
fn ldl_in_place<const M: usize>(m: &mut nalgebra::SMatrix<f64, M, M>) -> bool {
    for j in 0..M {
        let d = m[(j, j)];
        if !(d > 0.0) {
            return false;
        }
        let inv = 1.0 / d;
        m[(j, j)] = inv;
        // Column j of L D is what column j holds now; the rest of the
        // matrix loses L D L^T's part of it: m[p][q] -= l[p] (l[q] d).
        for q in j + 1..M {
            let c = m[(q, j)];
            let l = c * inv;
            for p in q..M {
                m[(p, q)] -= m[(p, j)] * l;
            }
        }
        for i in j + 1..M {
            m[(i, j)] *= inv;
        }
    }
    true
}

/// Solve L D L^T x = b for the factors of [`ldl_in_place`].
#[inline]
fn ldl_solve<const M: usize>(
    f: &nalgebra::SMatrix<f64, M, M>,
    b: &SVector<f64, M>,
) -> SVector<f64, M> {
    let mut x = *b;
    // L y = b, column by column.
    for k in 0..M {
        let y = x[k];
        for i in k + 1..M {
            x[i] -= f[(i, k)] * y;
        }
    }
    // D z = y.
    for k in 0..M {
        x[k] *= f[(k, k)];
    }
    // L^T x = z, column by column of L^T (row by row of L).
    for i in (1..M).rev() {
        let xi = x[i];
        for k in 0..i {
            x[k] -= f[(i, k)] * xi;
        }
    }
    x
}

/// One phase from `start`, for at most `max_iterations` (and `cuts`)
/// counted from it; the candidate counts the iterations `start` had run.
fn phase<const M: usize, const R: usize, P: Task<M, R>>(
    prob: &mut P,
    start: Start<M>,
    max_iterations: usize,
    cuts: &[Cut],
    stop: &mut dyn FnMut() -> bool,
) -> Option<Candidate<M>> {
    let Start {
        u: u0,
        iterations: spent,
        mut lambda,
    } = start;
    let (mut cost, _) = prob.eval_feasible(&u0)?;
    let mut r = SVector::<f64, R>::zeros();
    let mut j = nalgebra::SMatrix::<f64, R, M>::zeros();
    if !prob.residuals_jacobian_into(&u0, &mut r, &mut j) {
        return None;
    }
    let mut u = u0;
    let mut merit = r.norm_squared();
    let mut iterations = 0;
    // A limit refused a trial step of the last iteration that moved.
    let mut pressed = false;
    let plateau = prob.plateau();
    // The merits of the last PLATEAU_SPAN + 1 iterations, by iteration
    // modulo that (the start's at 0).
    let mut recent = [0.0; PLATEAU_SPAN + 1];
    recent[0] = merit;
    let done = |u, cost, iterations, lambda, pressed, termination| {
        Some(Candidate {
            u,
            cost,
            feasible: true,
            deferred: false,
            iterations: spent + iterations,
            lambda,
            pressed,
            termination,
        })
    };
    while iterations < max_iterations as u64 {
        if merit <= TARGET {
            return done(u, cost, iterations, lambda, pressed, Termination::Exact);
        }
        if prob.exhausted() {
            return done(u, cost, iterations, lambda, pressed, Termination::Budget);
        }
        if stop() {
            return done(u, cost, iterations, lambda, pressed, Termination::Stopped);
        }
        if cuts.iter().any(|c| iterations == c.at && merit > c.above) {
            return done(
                u,
                cost,
                iterations,
                lambda,
                pressed,
                Termination::MaxIterations,
            )
            .map(|c| Candidate {
                deferred: true,
                ..c
            });
        }
        iterations += 1;
        // J^T J and J^T r over the rows in use: margin rows are zero unless
        // a limit is near, so most iterations see only the six objective rows.
        let (a, g) = normal_equations(&r, &j);
        let mut accepted = None;
        // A limit refused a trial step of this iteration (see STUCK).
        let mut refused = false;
        while lambda < 1e12 {
            let mut m = a;
            for i in 0..M {
                // Marquardt's scaling, floored so that controls the residuals
                // do not see (M > 6 for the three-bat) still get damped.
                m[(i, i)] += lambda * (a[(i, i)] + 1e-3);
            }
            if !ldl_in_place(&mut m) {
                lambda *= 10.0;
                continue;
            }
            let mut step = -ldl_solve(&m, &g);
            // Trust region: at most the task's step per control per
            // iteration (the disk: 0.1 s on a flight, 0.25 rad/s on a batter
            // velocity). Gauss-Newton steps in these strongly nonlinear maps
            // otherwise jump to distant basins (and into limits), which
            // matters most for warm starts.
            let mut ratio: f64 = 0.0;
            for i in 0..M {
                ratio = ratio.max(step[i].abs() / prob.max_step(i));
            }
            if ratio > 1.0 {
                step /= ratio;
            }
            let u_try = prob.project(&(u + step));
            if (u_try - u).norm() <= 1e-13 * (1.0 + u.norm()) {
                return done(u, cost, iterations, lambda, pressed, Termination::Converged);
            }
            match prob.eval_step(&u_try) {
                Some((c, mt)) if mt < merit => {
                    accepted = Some((u_try, c));
                    lambda = (lambda * 0.3).max(1e-12);
                    break;
                }
                // The merit rose: damp.
                Some(_) => lambda *= 4.0,
                // A limit refused the step: back off along it first, so the
                // iterate may come close to the limit rather than stall.
                None => {
                    refused = true;
                    let mut frac = 0.5;
                    for _ in 0..3 {
                        let u_short = prob.project(&(u + step * frac));
                        if let Some((c, mt)) = prob.eval_step(&u_short) {
                            if mt < merit {
                                accepted = Some((u_short, c));
                                break;
                            }
                        }
                        frac *= 0.5;
                    }
                    if accepted.is_some() {
                        break;
                    }
                    lambda *= 4.0;
                }
            }
            if prob.exhausted() {
                break;
            }
        }
        let Some((u_new, c_new)) = accepted else {
            return done(u, cost, iterations, lambda, pressed, Termination::Converged);
        };
        // In place: a failure returns at once, so the clobbered rows and
        // Jacobian are never read.
        if !prob.residuals_jacobian_into(&u_new, &mut r, &mut j) {
            return done(u, cost, iterations, lambda, pressed, Termination::Converged);
        }
        let merit_new = r.norm_squared();
        let decrease = merit - merit_new;
        let k = iterations as usize;
        let on_plateau = plateau.is_some_and(|f| {
            iterations >= PLATEAU_FROM
                && merit_new > f * recent[(k - PLATEAU_SPAN) % (PLATEAU_SPAN + 1)]
        });
        recent[k % (PLATEAU_SPAN + 1)] = merit_new;
        u = u_new;
        cost = c_new;
        merit = merit_new;
        pressed = refused;
        let stalled = decrease <= prob.stall() * merit
            || (refused && decrease <= STUCK * merit)
            || on_plateau;
        if stalled && merit > TARGET {
            return done(u, cost, iterations, lambda, pressed, Termination::Converged);
        }
    }
    let term = if merit <= TARGET {
        Termination::Exact
    } else {
        Termination::MaxIterations
    };
    done(u, cost, iterations, lambda, pressed, term)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use nalgebra::SMatrix;

    use crate::rng::Rng;

    /// Uniform in [-1, 1).
    fn uniform(rng: &mut Rng) -> f64 {
        rng.range(-1.0, 1.0)
    }

    /// J^T J + damping, as the optimiser makes them, from a random J of
    /// `rows` rows with entries spread over `spread` decades.
    fn damped<const M: usize>(state: &mut Rng, rows: usize, spread: f64) -> SMatrix<f64, M, M> {
        let mut a = SMatrix::<f64, M, M>::zeros();
        for _ in 0..rows {
            let row: [f64; M] =
                core::array::from_fn(|_| uniform(state) * 10f64.powf(spread * uniform(state)));
            for p in 0..M {
                for q in 0..M {
                    a[(p, q)] += row[p] * row[q];
                }
            }
        }
        let lambda = 10f64.powf(6.0 * uniform(state));
        for i in 0..M {
            a[(i, i)] += lambda * (a[(i, i)] + 1e-3);
        }
        a
    }

    /// The L D L^T solve against the matrix itself and against nalgebra's
    /// Cholesky solve: a backward error of a few units in the last place
    /// (the residual m x - b against the sizes of m x and b), and the same
    /// solution where the matrix is well conditioned. The upper triangle
    /// is filled with NaN: it is never read.
    fn solves_as_nalgebra<const M: usize>(seed: u64) {
        let mut state = Rng::new(seed);
        let mut close = 0;
        for case in 0..500 {
            let m = damped::<M>(&mut state, 1 + case % (2 * M), 4.0);
            let b = SVector::<f64, M>::from_fn(|_, _| uniform(&mut state) * 100.0);
            let mut f = m;
            for q in 1..M {
                for p in 0..q {
                    f[(p, q)] = f64::NAN;
                }
            }
            assert!(ldl_in_place(&mut f), "{M} by {M}, case {case}");
            let x = ldl_solve(&f, &b);
            let scale = (m.abs() * x.abs() + b.abs()).max();
            let backward = (m * x - b).amax() / scale;
            assert!(
                backward <= 8.0 * M as f64 * f64::EPSILON,
                "{M} by {M}, case {case}: backward error {backward:e}"
            );
            let theirs = m.cholesky().unwrap().solve(&b);
            let cond = m.norm() * m.try_inverse().unwrap().norm();
            if cond < 1e6 {
                let forward = (x - theirs).amax() / theirs.amax();
                assert!(
                    forward <= 1e-9,
                    "{M} by {M}, case {case}: {x} against {theirs}"
                );
                close += 1;
            }
        }
        assert!(close > 100, "{M} by {M}: {close} well-conditioned cases");
    }

    /// One control, objective residual u - 3 and, with the margins on, a
    /// margin row 10 u: the first phase comes to rest at u = 3/101 with
    /// the objective at 8.8, and the objective alone is exact at 3. With
    /// `limit`, steps past it are refused.
    struct Resting {
        margins: bool,
        limit: Option<f64>,
        polish_below: f64,
        evaluations: u64,
    }

    impl Resting {
        fn new(limit: Option<f64>, polish_below: f64) -> Self {
            Self {
                margins: false,
                limit,
                polish_below,
                evaluations: 0,
            }
        }
    }

    impl Task<1, 2> for Resting {
        fn set_margins(&mut self, on: bool) {
            self.margins = on;
        }
        fn eval_feasible(&mut self, u: &SVector<f64, 1>) -> Option<(f64, f64)> {
            self.evaluations += 1;
            if self.limit.is_some_and(|l| u[0] > l) {
                return None;
            }
            let cost = (u[0] - 3.0).powi(2);
            let margin = if self.margins {
                100.0 * u[0] * u[0]
            } else {
                0.0
            };
            Some((cost, cost + margin))
        }
        fn residuals_jacobian(
            &mut self,
            u: &SVector<f64, 1>,
        ) -> Option<(SVector<f64, 2>, SMatrix<f64, 2, 1>)> {
            self.evaluations += 1;
            let w = if self.margins { 10.0 } else { 0.0 };
            Some((
                SVector::<f64, 2>::new(u[0] - 3.0, w * u[0]),
                SMatrix::<f64, 2, 1>::new(1.0, w),
            ))
        }
        fn project(&self, u: &SVector<f64, 1>) -> SVector<f64, 1> {
            *u
        }
        fn exhausted(&self) -> bool {
            false
        }
        fn max_step(&self, _: usize) -> f64 {
            10.0
        }
        fn polish_below(&self) -> f64 {
            self.polish_below
        }
    }

    #[test]
    fn a_first_phase_at_rest_far_from_exact_is_not_polished_but_one_pressed_against_a_limit_is() {
        let u0 = SVector::<f64, 1>::new(0.0);
        let run_on = |p: &mut Resting| run(p, u0, 200, &mut || false).unwrap();
        // At rest: polished, the objective alone reaches its zero; not
        // polished above 1, the first phase's end is the answer.
        let mut polished = Resting::new(None, f64::INFINITY);
        let c = run_on(&mut polished);
        assert!(c.cost <= TARGET, "{c:?}");
        let mut kept = Resting::new(None, 1.0);
        let c = run_on(&mut kept);
        assert!(!c.pressed, "{c:?}");
        assert!((c.u[0] - 3.0 / 101.0).abs() < 1e-9, "{c:?}");
        assert!(c.cost > 8.0, "{c:?}");
        assert!(kept.evaluations < polished.evaluations);
        // Below the threshold it is polished as before.
        let mut low = Resting::new(None, 10.0);
        assert!(run_on(&mut low).cost <= TARGET);
        assert_eq!(low.evaluations, polished.evaluations);
        // Pressed against a limit at 0.02 (short of the rest at 0.0297):
        // polished whatever the threshold, the same run either way.
        let mut pressed = Resting::new(Some(0.02), 1.0);
        let a = run_on(&mut pressed);
        let mut always = Resting::new(Some(0.02), f64::INFINITY);
        let b = run_on(&mut always);
        assert!(a.pressed, "{a:?}");
        assert!(a.u[0] <= 0.02 && a.cost > 8.0, "{a:?}");
        assert_eq!(a.u, b.u);
        assert_eq!(pressed.evaluations, always.evaluations);
        // ... and the polish did run: the first phase alone is fewer.
        let mut first_only = Resting::new(Some(0.02), 1.0);
        first_only.set_margins(true);
        let _ = phase(&mut first_only, Start::seed(u0), 200, &[], &mut || false);
        assert!(first_only.evaluations + 1 < pressed.evaluations);
    }

    /// Residual u - 3 with its derivative reported `gain` times too
    /// large, so each step goes 1/gain of the way: merit falls by about
    /// 2/gain of itself an iteration.
    struct Creeping {
        gain: f64,
        plateau: Option<f64>,
    }

    impl Task<1, 1> for Creeping {
        fn set_margins(&mut self, _: bool) {}
        fn eval_feasible(&mut self, u: &SVector<f64, 1>) -> Option<(f64, f64)> {
            let cost = (u[0] - 3.0).powi(2);
            Some((cost, cost))
        }
        fn residuals_jacobian(
            &mut self,
            u: &SVector<f64, 1>,
        ) -> Option<(SVector<f64, 1>, SMatrix<f64, 1, 1>)> {
            Some((
                SVector::<f64, 1>::new(u[0] - 3.0),
                SMatrix::<f64, 1, 1>::new(self.gain),
            ))
        }
        fn project(&self, u: &SVector<f64, 1>) -> SVector<f64, 1> {
            *u
        }
        fn exhausted(&self) -> bool {
            false
        }
        fn max_step(&self, _: usize) -> f64 {
            10.0
        }
        fn plateau(&self) -> Option<f64> {
            self.plateau
        }
    }

    #[test]
    fn a_start_on_a_plateau_ends_at_the_first_window_that_falls_too_little() {
        let u0 = SVector::<f64, 1>::new(0.0);
        let run_on =
            |gain, plateau| run(&mut Creeping { gain, plateau }, u0, 200, &mut || false).unwrap();
        // 1e4: merit falls by 0.4 % in 20 iterations, above 0.95 of itself.
        let ended = run_on(1e4, Some(0.95));
        assert_eq!(ended.iterations, PLATEAU_FROM, "{ended:?}");
        assert_eq!(ended.termination, Termination::Converged);
        // With no plateau test it creeps to its bound.
        let crept = run_on(1e4, None);
        assert_eq!(crept.iterations, 200, "{crept:?}");
        assert_eq!(crept.termination, Termination::MaxIterations);
        // 1e2: a third in 20 iterations, so the test does not end it.
        let falling = run_on(1e2, Some(0.95));
        assert_eq!(falling.iterations, 200, "{falling:?}");
        assert_eq!(falling.u, run_on(1e2, None).u);
    }

    #[test]
    fn the_ldl_solve_has_a_small_backward_error_and_agrees_with_nalgebras() {
        solves_as_nalgebra::<3>(1);
        solves_as_nalgebra::<5>(2);
        solves_as_nalgebra::<7>(3);
        solves_as_nalgebra::<9>(4);
        solves_as_nalgebra::<12>(5);
        solves_as_nalgebra::<20>(6);
    }

    #[test]
    fn a_matrix_that_is_not_positive_definite_is_refused_as_nalgebra_refuses_it() {
        let cases = [
            SMatrix::<f64, 3, 3>::new(1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0),
            SMatrix::<f64, 3, 3>::new(1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0),
            SMatrix::<f64, 3, 3>::new(1.0, 0.0, 0.0, 0.0, f64::NAN, 0.0, 0.0, 0.0, 1.0),
            SMatrix::<f64, 3, 3>::new(-1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
        ];
        for m in cases {
            assert!(m.cholesky().is_none());
            let mut ours = m;
            assert!(!ldl_in_place(&mut ours), "{m}");
        }
    }

    #[test]
    fn the_normal_equations_are_the_full_outer_products_bit_for_bit() {
        let mut state = Rng::new(9);
        for case in 0..200 {
            let mut j = SMatrix::<f64, 28, 7>::from_fn(|_, _| uniform(&mut state) * 50.0);
            let mut r = SVector::<f64, 28>::from_fn(|_, _| uniform(&mut state));
            // Rows left zero, as margin rows are away from their limits.
            for k in (6..28).filter(|k| (k + case) % 3 != 0) {
                r[k] = 0.0;
                j.row_mut(k).fill(0.0);
            }
            let (a, g) = normal_equations(&r, &j);
            let (a_full, g_full) = (j.transpose() * j, j.transpose() * r);
            for (x, y) in a
                .iter()
                .zip(a_full.iter())
                .chain(g.iter().zip(g_full.iter()))
            {
                assert_eq!(x.to_bits(), y.to_bits(), "case {case}");
            }
        }
    }
}
