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

/// The Cholesky factor L of a symmetric positive-definite `m`, written over
/// its lower triangle (the upper is neither read nor written); false when
/// `m` is not positive definite (a zero, negative or NaN pivot).
///
/// nalgebra's `Cholesky::new` on a fixed-size matrix, step for step: the
/// same left-looking column updates `m[i][j] += (-m[j][k]) * m[i][k]`
/// (nalgebra's axpy computes `a x + y`: the same sum, as a floating-point
/// addition commutes exactly), the same square roots and divisions, so the same factor bit
/// for bit; in place, with the loops' bounds known, where nalgebra's takes
/// and returns the matrix by value through views of dynamic size (7 % of a
/// cold plan's instructions, callgrind over plan_digest's 40 set, before).
#[inline]
fn cholesky_in_place<const M: usize>(m: &mut nalgebra::SMatrix<f64, M, M>) -> bool {
    for j in 0..M {
        for k in 0..j {
            let factor = -m[(j, k)];
            for i in j..M {
                m[(i, j)] += factor * m[(i, k)];
            }
        }
        let diag = m[(j, j)];
        // nalgebra refuses a zero pivot, and `try_sqrt` a negative or NaN.
        if diag == 0.0 || !(diag >= 0.0) {
            return false;
        }
        let denom = diag.sqrt();
        m[(j, j)] = denom;
        for i in j + 1..M {
            m[(i, j)] /= denom;
        }
    }
    true
}

/// Solve L L^T x = b for the factor of [`cholesky_in_place`]: nalgebra's
/// `Cholesky::solve` step for step (forward substitution by columns, then
/// back substitution by nalgebra's dot products), so the same x bit for
/// bit.
#[inline]
fn cholesky_solve<const M: usize>(
    l: &nalgebra::SMatrix<f64, M, M>,
    b: &SVector<f64, M>,
) -> SVector<f64, M> {
    let mut x = *b;
    for i in 0..M {
        let coeff = x[i] / l[(i, i)];
        x[i] = coeff;
        for r in i + 1..M {
            x[r] += (-coeff) * l[(r, i)];
        }
    }
    for i in (0..M).rev() {
        // nalgebra's dot product: eight running sums while eight or more
        // terms are left (a nine-control four-bat has eight below its
        // first pivot), folded in pairs, then the rest in order.
        let n = M - (i + 1);
        let mut acc = [0.0; 8];
        let mut k = 0;
        while n - k >= 8 {
            for (t, a) in acc.iter_mut().enumerate() {
                let r = i + 1 + k + t;
                *a += l[(r, i)] * x[r];
            }
            k += 8;
        }
        let mut dot = 0.0;
        dot += acc[0] + acc[4];
        dot += acc[1] + acc[5];
        dot += acc[2] + acc[6];
        dot += acc[3] + acc[7];
        for r in i + 1 + k..M {
            dot += l[(r, i)] * x[r];
        }
        x[i] = (x[i] - dot) / l[(i, i)];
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
            if !cholesky_in_place(&mut m) {
                lambda *= 10.0;
                continue;
            }
            let mut step = -cholesky_solve(&m, &g);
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

    use crate::plan::benchset::Rng;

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

    fn same_as_nalgebra<const M: usize>(seed: u64) {
        let mut state = Rng::new(seed);
        for case in 0..500 {
            let m = damped::<M>(&mut state, 1 + case % (2 * M), 4.0);
            let b = SVector::<f64, M>::from_fn(|_, _| uniform(&mut state) * 100.0);
            let theirs = m.cholesky().unwrap();
            let mut ours = m;
            assert!(cholesky_in_place(&mut ours));
            let (l_theirs, l_ours) = (theirs.l(), ours.lower_triangle());
            for (x, y) in l_theirs.iter().zip(l_ours.iter()) {
                assert_eq!(x.to_bits(), y.to_bits(), "factor, {M} by {M}, case {case}");
            }
            let (x_theirs, x_ours) = (theirs.solve(&b), cholesky_solve(&ours, &b));
            for (x, y) in x_theirs.iter().zip(x_ours.iter()) {
                assert_eq!(
                    x.to_bits(),
                    y.to_bits(),
                    "solution, {M} by {M}, case {case}: {x_theirs} against {x_ours}"
                );
            }
        }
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
    fn the_cholesky_factor_and_solution_are_nalgebras_bit_for_bit() {
        same_as_nalgebra::<3>(1);
        same_as_nalgebra::<5>(2);
        same_as_nalgebra::<7>(3);
        same_as_nalgebra::<9>(4);
        same_as_nalgebra::<12>(5);
        same_as_nalgebra::<20>(6);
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
            assert!(!cholesky_in_place(&mut ours), "{m}");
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
