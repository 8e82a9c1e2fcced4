//! What every system shares: the interface a system's planning problem
//! gives the optimiser ([`Task`]), a candidate plan, the warm start and the
//! multi-start driver. The projected Levenberg–Marquardt of `lm` is written
//! against [`Task`] alone, so a new system (the hopper, polygons later)
//! brings its model, limits and seeds and reuses all of this.
//!
//! `M` is the number of controls, `R` the number of residual rows (the
//! objective's six, then margin rows that keep a plan off its limits).

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};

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
    /// [`Self::eval_feasible`] of an optimiser's trial step from a feasible
    /// iterate. A refused step need not be counted: its search has a
    /// feasible candidate already, so its refusals can never reach an
    /// error (not counting them saves 2.3 % of a one-bat's instructions,
    /// callgrind over `flatland bench`'s 40 one-bat plans).
    fn eval_step(&mut self, u: &SVector<f64, M>) -> Option<(f64, f64)> {
        self.eval_feasible(u)
    }
    /// The residual rows and their exact Jacobian with respect to u.
    fn residuals_jacobian(
        &mut self,
        u: &SVector<f64, M>,
    ) -> Option<(SVector<f64, R>, SMatrix<f64, R, M>)>;
    /// [`Self::residuals_jacobian`] written into `r` and `j`; false (and
    /// `r`, `j` unspecified) when it is `None`. The optimiser's one call:
    /// a task that fills them in place saves copying them (a three-bat's
    /// are 1.8 kB, copied twice an iteration through the `Option`).
    fn residuals_jacobian_into(
        &mut self,
        u: &SVector<f64, M>,
        r: &mut SVector<f64, R>,
        j: &mut SMatrix<f64, R, M>,
    ) -> bool {
        match self.residuals_jacobian(u) {
            Some((rv, jv)) => {
                *r = rv;
                *j = jv;
                true
            }
            None => false,
        }
    }
    /// Clamp `u` into the controls' box.
    fn project(&self, u: &SVector<f64, M>) -> SVector<f64, M>;
    /// The evaluation budget is spent.
    fn exhausted(&self) -> bool;
    /// Largest change of control `i` in one iteration (a trust region: the
    /// maps through impacts are strongly nonlinear).
    fn max_step(&self, i: usize) -> f64;
    /// An iteration that lowers the merit by at most this fraction of it
    /// ends a start as converged (unless it is exact).
    fn stall(&self) -> f64 {
        1e-12
    }
    /// A start on a plateau ends: from iteration `lm::PLATEAU_FROM` of a
    /// phase on, an iteration whose merit is still above this fraction of
    /// the merit `lm::PLATEAU_SPAN` iterations before ends the start as
    /// converged. `None` (the default): no such test, and a start ends by
    /// [`Self::stall`], `lm::STUCK` or its iteration bound.
    fn plateau(&self) -> Option<f64> {
        None
    }
    /// A first phase that ends inexact at rest (not pressed against a
    /// limit) with its objective above this is not polished by the second
    /// (see `lm::run_cut`). Infinite (every such end polished) unless a
    /// task's goals are meant to be reached exactly.
    fn polish_below(&self) -> f64 {
        f64::INFINITY
    }
    /// Whether a pooled multi-start offers the helpers its first start's
    /// followers while that start runs (true), or runs the first start on
    /// the caller's problem alone and offers the rest only if it does not
    /// decide (false: for a task whose first start usually decides and
    /// whose per-thread start is dear to make; see `multi_start_pooled`).
    fn share_first_start(&self) -> bool {
        true
    }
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
        .chain(&w.final_phi)
        .all(|v| v.is_finite())
        || !w
            .state
            .is_none_or(|z| z.to_array().iter().all(|v| v.is_finite()))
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
    /// Set aside part way by a multi-start's first pass (see [`DEFER`]):
    /// the iterate there, to be resumed if no start is decided without it.
    pub deferred: bool,
    /// Iterations run (over every stage of a start set aside).
    pub iterations: u64,
    /// The optimiser's damping at the end (what a start set aside resumes
    /// with).
    pub lambda: f64,
    /// A limit refused a trial step in the last iteration that moved (see
    /// `lm::STUCK`): the start ended pressed against a limit.
    pub pressed: bool,
    pub termination: Termination,
}

impl<const M: usize> Candidate<M> {
    /// Where a start set aside goes on from.
    pub fn resume(&self) -> lm::Start<M> {
        lm::Start {
            u: self.u,
            iterations: self.iterations,
            lambda: self.lambda,
        }
    }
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

/// When a multi-start stops: at the first exact plan, in the order the
/// starts are taken. The one rule, kept apart so that one thread and a
/// pool's threads (which replay it over the starts in index order) decide
/// alike.
///
/// An exact plan in a margin band (see `problem::MARGIN_WEIGHT`) is kept
/// as it is. Before 2026-12-19, six further starts were tried for an
/// interior one after an exact plan whose first phase ended in a band;
/// but a plan polished by the second phase was marked interior wherever
/// it ended, so those six ran only behind first-phase plans, against the
/// rule's doc then. Measured on `plan_digest` and `warm_hits` (200 of seeds 11, 23, 31
/// and 41; warm hits after perturbations of 0.1 cm and 1 cm/s, 0.5 cm and
/// 5 cm/s, 1 cm and 10 cm/s), the three rules reach the same goals, and
/// the further starts do not make plans that absorb a perturbation better:
///
/// | rule | warm hits of 800, at the three sizes | evaluations, 40 set | 200 of 11 | 200 of 23 |
/// |---|---|---|---|---|
/// | six more starts behind first-phase plans (as it was) | 772, 640, 360 | 185,755 | 1,031,242 | 1,039,830 |
/// | six more behind any plan that ends in a band (as the doc said) | 775, 646, 363 | 197,370 | 1,073,720 | 1,066,797 |
/// | none (this rule) | 776, 641, 363 | 180,028 | 1,019,146 | 1,025,761 |
///
/// Every set reaches as many goals under each rule (1,191 of 1,200 over
/// 200 of seeds 11, 23, 31, 41, 53 and 67, 793 of 800 over 71, 83, 97
/// and 101), and the hopper's 120 goals of `plan_digest hop` all end
/// exact (204,482 evaluations as it was, 196,072 now). The first phase's
/// margins are what keep a plan off the edges; once a start is exact,
/// more starts buy time, not robustness: callgrind, `plan_digest`, 40 set
/// 155.6 M -> 134.9 M instructions, 200 of seed 11 976.3 M -> 935.7 M.
#[derive(Debug, Clone, Copy)]
struct StartRule<const M: usize> {
    best: Option<Candidate<M>>,
}

impl<const M: usize> StartRule<M> {
    fn new() -> Self {
        Self { best: None }
    }
    /// Take the next start's result; true when no further start is run.
    fn take(&mut self, c: Option<Candidate<M>>) -> bool {
        if let Some(c) = c {
            self.best = better(self.best, c);
        }
        self.best.is_some_and(|b| b.cost <= lm::TARGET)
    }
}

/// A second round's seeds, given the problem and the best candidate so far
/// (see [`After::second`]).
pub(crate) type SecondRound<'a, const M: usize, P> =
    &'a mut dyn FnMut(&mut P, Option<Candidate<M>>) -> Vec<SVector<f64, M>>;

/// What a multi-start does besides its first pass over the seeds.
pub(crate) struct After<'a, const M: usize, P> {
    /// Where a start is set aside, stage by stage (see [`DEFER`]): a first
    /// pass cuts at `defer[0]`, the resumption of what it set aside at
    /// `defer[1]`, and so on; the stage after the last runs every start to
    /// its end. Empty: every start runs to its end at once.
    pub defer: &'static [&'static [lm::Cut]],
    /// The seeds of a second round, asked for (with the best candidate so
    /// far) when the first pass ends without a decision; empty when there
    /// is none. Their first pass runs before any start set aside is
    /// resumed, so a goal that only the second round's seeds reach does not
    /// wait for the first round's slow starts (see `seeds::Window`).
    pub second: Option<SecondRound<'a, M, P>>,
}

impl<const M: usize, P> After<'_, M, P> {
    /// Every start runs to its end, and there is no second round.
    pub fn none() -> Self {
        Self {
            defer: &[],
            second: None,
        }
    }
}

/// Levenberg–Marquardt from each seed in turn, best first; stop at the first
/// exact plan clear of the limits (an exact one on a limit's edge is kept
/// while a few more seeds are tried).
///
/// With `after.defer`, a start whose merit is still high part way (see
/// [`DEFER`]) is set aside at its iterate. When every seed has been tried
/// without a decision, the second round's seeds (`after.second`) are
/// tried the same way, and then the starts set aside are resumed in their
/// order, stage by stage.
pub(crate) fn multi_start<const M: usize, const R: usize, P: Task<M, R>>(
    prob: &mut P,
    seeds: impl Iterator<Item = SVector<f64, M>>,
    max_iterations: usize,
    after: After<'_, M, P>,
    stop: &mut dyn FnMut() -> bool,
) -> Option<Candidate<M>> {
    let After { defer, second } = after;
    let mut rule = StartRule::new();
    let mut aside = Vec::new();
    // One pass over `starts`, each cut at `cut` and set aside onto `aside`
    // there; true when the search ends in it.
    let mut pass = |prob: &mut P,
                    starts: &mut dyn Iterator<Item = lm::Start<M>>,
                    cut: &[lm::Cut],
                    rule: &mut StartRule<M>,
                    aside: &mut Vec<lm::Start<M>>| {
        for start in starts {
            if prob.exhausted() || stop() {
                return true;
            }
            let c = lm::run_cut(prob, start, max_iterations, cut, stop);
            if let Some(c) = c.filter(|c| c.deferred) {
                aside.push(c.resume());
            }
            if rule.take(c) {
                return true;
            }
        }
        false
    };
    let first_cut = defer.first().copied().unwrap_or(&[]);
    let mut seeds = seeds.map(lm::Start::seed);
    if pass(prob, &mut seeds, first_cut, &mut rule, &mut aside) {
        return rule.best;
    }
    if let Some(second) = second {
        let more = second(prob, rule.best);
        if pass(
            prob,
            &mut more.into_iter().map(lm::Start::seed),
            first_cut,
            &mut rule,
            &mut aside,
        ) {
            return rule.best;
        }
    }
    for stage in 1.. {
        if aside.is_empty() {
            break;
        }
        let cut = defer.get(stage).copied().unwrap_or(&[]);
        let resumed = core::mem::take(&mut aside);
        if pass(prob, &mut resumed.into_iter(), cut, &mut rule, &mut aside) {
            break;
        }
    }
    rule.best
}

/// The disk's deferral (`multi_start`'s `defer`), by stage. A first pass
/// sets aside a start whose merit is above 10 after 20 iterations, or above
/// 3 after 40; resumed, one still above 0.1 after 20 more is set aside
/// again; the third stage runs the rest to their ends.
///
/// The first cut was traced on `plan_digest 200 11` (755 starts): the
/// starts that end inexact take 86 % of the iterations; 391 of their 517
/// still running at iteration 20 are above 10 there, against 32 of the 150
/// that end exact. Set aside rather than dropped, so a goal that only such
/// a start reaches is still reached, after the others.
///
/// The others were chosen on traces of every start of 200 goals of seeds
/// 11, 23 and 31, each start run to its end, replayed under each schedule;
/// seeds 41, 53 and 67 were the check. Against the first cut alone, the
/// replay kept the same exact plans, moved the 198th-largest plan's
/// evaluations from 19,366, 30,907 and 23,595 to 21,058, 20,050 and
/// 23,595 (check: 10,525, 34,546, 22,381 to 9,679, 30,401, 15,572), and
/// Figure 9's from 5,084 to 4,254: its first start, which ends inexact,
/// was at merit 4.0 at iteration 40 and ran 265.
pub(crate) const DEFER: &[&[lm::Cut]] = &[
    &[
        lm::Cut {
            at: 20,
            above: 10.0,
        },
        lm::Cut { at: 40, above: 3.0 },
    ],
    &[lm::Cut { at: 20, above: 0.1 }],
];

/// One start as a pool's threads run it: Levenberg–Marquardt from a seed on
/// a problem of the thread's own, set aside at the cut it is given (see
/// `lm::run_cut`), polling the stop it is given; returns the result and the
/// start's tally (its evaluations and refusals).
pub(crate) type StartFn<const M: usize, X> = dyn Fn(lm::Start<M>, &[lm::Cut], &mut dyn FnMut() -> bool) -> (Option<Candidate<M>>, X)
    + Send
    + Sync;

/// What the threads of one pooled multi-start share.
struct Board<const M: usize, X> {
    /// Each start's result and tally once it is done, by seed index.
    slots: Vec<Option<(Option<Candidate<M>>, X)>>,
    /// The next seed to take.
    next: usize,
    /// Starts taken and not yet done.
    in_flight: usize,
    /// The start after which the one-thread rule stops, once known.
    decided: Option<usize>,
    /// The rule stopped at `decided` (rather than the seeds running out).
    ruled: bool,
    /// No further start is taken, and running ones stop (decided, or the
    /// caller's stop fired).
    cancel: bool,
    /// The rule after the first start, which the caller ran alone.
    first: StartRule<M>,
}

impl<const M: usize, X> Board<M, X> {
    /// Replay the rule over the slots done in index order.
    fn decide(&mut self) {
        let mut rule = self.first;
        for (i, slot) in self.slots.iter().enumerate() {
            let Some((c, _)) = slot else { return };
            let ruled = rule.take(*c);
            if ruled || i + 1 == self.slots.len() {
                self.decided = Some(i);
                self.ruled = ruled;
                self.cancel = true;
                return;
            }
        }
    }
}

struct Shared<const M: usize, X> {
    seeds: Vec<lm::Start<M>>,
    run: Arc<StartFn<M, X>>,
    /// Where this round's starts are set aside (a stage of `multi_start`'s
    /// `defer`).
    cut: &'static [lm::Cut],
    board: Mutex<Board<M, X>>,
    changed: Condvar,
    /// Moved (under the lock) each time a start is done: what the caller
    /// watches (`pool::watch_wait`).
    version: AtomicU64,
    /// `Board::cancel`, readable without the lock by running starts.
    cancel: AtomicBool,
}

impl<const M: usize, X> Shared<M, X> {
    fn lock(&self) -> std::sync::MutexGuard<'_, Board<M, X>> {
        super::pool::relock(&self.board)
    }

    /// Take and run starts until none is left or the board is cancelled.
    /// `stop` is the caller's (the helpers pass one that never fires).
    fn work(&self, stop: &mut dyn FnMut() -> bool) {
        loop {
            let i = {
                let mut b = self.lock();
                if b.cancel || b.next >= self.seeds.len() {
                    return;
                }
                b.next += 1;
                b.in_flight += 1;
                b.next - 1
            };
            // Marks the start done even if the model panics on a thread.
            let mut slot = SlotGuard {
                shared: self,
                index: i,
                result: None,
            };
            let mut poll = || {
                if self.cancel.load(Ordering::Relaxed) {
                    return true;
                }
                let late = stop();
                if late {
                    self.lock().cancel = true;
                    self.cancel.store(true, Ordering::Relaxed);
                }
                late
            };
            slot.result = Some((self.run)(self.seeds[i], self.cut, &mut poll));
        }
    }
}

/// Puts a start's result in its slot when dropped (a start that panicked
/// is recorded as failed), and wakes the caller.
struct SlotGuard<'a, const M: usize, X> {
    shared: &'a Shared<M, X>,
    index: usize,
    result: Option<(Option<Candidate<M>>, X)>,
}

impl<const M: usize, X> Drop for SlotGuard<'_, M, X> {
    fn drop(&mut self) {
        let mut b = self.shared.lock();
        b.in_flight -= 1;
        match self.result.take() {
            Some(r) => b.slots[self.index] = Some(r),
            // Panicked: nothing to record. The rule can no longer be
            // replayed past this start, so the search ends here.
            None => {
                b.cancel = true;
                self.shared.cancel.store(true, Ordering::Relaxed);
            }
        }
        if b.decided.is_none() && !b.cancel {
            b.decide();
            if b.cancel {
                self.shared.cancel.store(true, Ordering::Relaxed);
            }
        }
        self.shared.version.fetch_add(1, Ordering::Release);
        self.shared.changed.notify_all();
    }
}

/// [`multi_start`] on the caller's thread and the pool's helpers at once,
/// with the same answer: starts are taken in index order and the rule is
/// replayed over their results in that order (see `pool`).
///
/// The starts are made by `run` (a start on a problem of the thread's
/// own), each taken by whichever thread comes free, and `absorb` is given
/// the caller's problem and the tallies of the starts the answer counts,
/// in index order: those up to the deciding start, or, when `stop` fired
/// first, every start done. The starts set aside by `defer` are resumed as
/// a second round on the pool, as [`multi_start`] resumes them. Runs on the
/// caller's thread alone when the pool's helpers are busy.
///
/// The first start is shared like the rest unless the task says otherwise
/// (`Task::share_first_start`) or `stop` has fired before the search
/// begins; then it runs on the caller's problem alone, and only if it does
/// not decide is `run` made and are the helpers offered the rest (with
/// `stop` fired, it ends at once at its seed, a plan marked stopped, and
/// no helper runs a start). Alone was the rule for every task until 2026-12-20,
/// on the reasoning that most plans end at the first start and that waking
/// a helper would cost more than it buys. The seed trees, which run on the
/// helpers just before, have woken them by then. Measured with both ways
/// in one binary, each goal planned both ways in alternation (best of 9 to
/// 21, one helper; 200 goals of each set unless named; the median, and for
/// the three-bat the third largest, us):
///
/// | set | alone | shared |
/// |---|---|---|
/// | three-bat, seed 11 (best of 15, twice) | 180.2, 2,475; 158.5, 1,893 | 172.2, 2,397; 149.5, 1,740 |
/// | three-bat, seed 11 (best of 9) | 144.0, 1,730 | 134.4, 1,721 |
/// | three-bat, seed 23 | 238.9, 1,675 | 220.1, 1,653 |
/// | three-bat, the 40 set (best of 21) | 192.4, 426 | 157.8, 340 |
/// | Figure 9, 20 times | 265.5 | 217.8 |
/// | one-bat, seeds 11 and 23 | 23.4, 23.6 | 21.7, 22.1 |
/// | hopper, 3 hops flat, seeds 11 and 23 | 84.9, 88.9 | 87.3, 91.0 |
/// | hopper, 4 hops on stones, seeds 11 and 23 | 493.0, 789.6 | 502.9, 829.5 |
///
/// The plans and their evaluations are the same either way. The hopper's
/// first start usually decides, and its per-thread start copies the
/// request, so it keeps its first start alone.
pub(crate) fn multi_start_pooled<const M: usize, const R: usize, P: Task<M, R>, X>(
    prob: &mut P,
    seeds: impl Iterator<Item = SVector<f64, M>>,
    max_iterations: usize,
    after: After<'_, M, P>,
    stop: &mut dyn FnMut() -> bool,
    (pool, run): (&super::Pool, impl FnOnce() -> Arc<StartFn<M, X>>),
    mut absorb: impl FnMut(&mut P, X),
) -> Option<Candidate<M>>
where
    X: Send + 'static,
{
    let After { defer, second } = after;
    let first_cut = defer.first().copied().unwrap_or(&[]);
    let mut seeds = seeds;
    let mut rule = StartRule::new();
    let mut aside = Vec::new();
    // A stop that has fired already: the first start, on the caller alone,
    // ends at once with its seed (a plan marked stopped), and no helper is
    // offered a start.
    let alone = !prob.share_first_start() || stop();
    if let Some(seed) = alone.then(|| seeds.next()).flatten() {
        let c = lm::run_cut(prob, lm::Start::seed(seed), max_iterations, first_cut, stop);
        aside.extend(c.filter(|c| c.deferred).map(|c| c.resume()));
        if stop() || rule.take(c) {
            return rule.best;
        }
    }
    let run = run();
    let mut round = Round {
        pool,
        run: &run,
        stop,
    };
    let (mut rule, mut open) = round.run(
        prob,
        seeds.map(lm::Start::seed).collect(),
        first_cut,
        rule,
        &mut absorb,
        &mut aside,
    );
    if let Some(second) = second.filter(|_| open) {
        let more = second(prob, rule.best);
        let more = more.into_iter().map(lm::Start::seed).collect();
        (rule, open) = round.run(prob, more, first_cut, rule, &mut absorb, &mut aside);
    }
    for stage in 1.. {
        if !open || aside.is_empty() {
            break;
        }
        let cut = defer.get(stage).copied().unwrap_or(&[]);
        let resumed = core::mem::take(&mut aside);
        (rule, open) = round.run(prob, resumed, cut, rule, &mut absorb, &mut aside);
    }
    rule.best
}

/// One round of a pooled multi-start: what every round shares.
struct Round<'a, 'b, const M: usize, X> {
    pool: &'a super::Pool,
    run: &'a Arc<StartFn<M, X>>,
    stop: &'a mut (dyn FnMut() -> bool + 'b),
}

impl<const M: usize, X: Send + 'static> Round<'_, '_, M, X> {
    /// Run `seeds` (cut at `cut`) on the caller and the helpers, the rule
    /// continuing from `rule`; the rule after them, and whether the round
    /// ran out without a decision (then the starts it set aside are pushed
    /// onto `aside`, in index order).
    fn run<const R: usize, P: Task<M, R>>(
        &mut self,
        prob: &mut P,
        seeds: Vec<lm::Start<M>>,
        cut: &'static [lm::Cut],
        rule: StartRule<M>,
        absorb: &mut impl FnMut(&mut P, X),
        aside: &mut Vec<lm::Start<M>>,
    ) -> (StartRule<M>, bool) {
        let n = seeds.len();
        if n == 0 {
            return (rule, true);
        }
        let stop = &mut *self.stop;
        let shared = Arc::new(Shared {
            seeds,
            run: Arc::clone(self.run),
            cut,
            board: Mutex::new(Board {
                slots: (0..n).map(|_| None).collect(),
                next: 0,
                in_flight: 0,
                decided: None,
                ruled: false,
                cancel: false,
                first: rule,
            }),
            changed: Condvar::new(),
            version: AtomicU64::new(0),
            cancel: AtomicBool::new(false),
        });
        let helper = Arc::clone(&shared);
        self.pool.offer(n - 1, move || helper.work(&mut || false));
        shared.work(stop);
        // The caller's stop is still polled while helpers finish.
        let mut b = super::pool::watch_wait(
            (&shared.board, &shared.changed, &shared.version),
            Some(std::time::Duration::from_micros(200)),
            |b| {
                if b.decided.is_some() || b.in_flight == 0 {
                    return true;
                }
                if !b.cancel && stop() {
                    b.cancel = true;
                    shared.cancel.store(true, Ordering::Relaxed);
                }
                false
            },
        );
        let decided = b.decided;
        let counted = decided.map_or(n, |k| k + 1);
        let mut rule = rule;
        for slot in b.slots[..counted].iter_mut() {
            if let Some((c, x)) = slot.take() {
                match decided {
                    Some(_) => {
                        if let Some(c) = c.filter(|c| c.deferred) {
                            aside.push(c.resume());
                        }
                        rule.take(c);
                    }
                    // Stopped: the best of every start done (a stopped start's
                    // partial result included), as one thread keeps it.
                    None => {
                        if let Some(c) = c {
                            rule.best = better(rule.best, c);
                        }
                    }
                }
                absorb(prob, x);
            }
        }
        (rule, decided.is_some() && !b.ruled)
    }
}

/// What a plan does when its warm start misses (or it has none).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Fallback {
    /// The cold search: a plan always comes.
    Cold,
    /// Nothing: only a warm hit is a plan (`plan_warm_hit`).
    Nothing,
}

/// A plan of the warm search alone ([`Fallback::Nothing`]) as a warm hit:
/// `Some` only for a hit; a miss, no warm start (`has_warm` false, and
/// `plan` not run) or a warm seed that found nothing feasible is `None`;
/// any other error is the planner's.
pub(crate) fn warm_hit<P>(
    has_warm: bool,
    plan: impl FnOnce() -> Result<P, super::PlanError>,
    outcome: impl Fn(&P) -> WarmOutcome,
) -> Result<Option<P>, super::PlanError> {
    if !has_warm {
        return Ok(None);
    }
    match plan() {
        Ok(p) => Ok((outcome(&p) == WarmOutcome::Hit).then_some(p)),
        // A miss, not a refusal: the cold search might still plan it.
        Err(super::PlanError::Infeasible(_)) => Ok(None),
        Err(e) => Err(e),
    }
}

/// The warm start of section 4.5, for any system: a local search from the
/// previous solution (already shifted by the system to the new state's
/// time; `None` when no longer usable), accepted when feasible and at least
/// as good as the plan it continues (exact stays exact; an inexact plan may
/// grow by half, plus 1e-6, which covers the change of state since).
/// Otherwise the cold search runs and the better of the two is returned:
/// a warm result never silently replaces a better cold one. With
/// [`Fallback::Nothing`] the cold search does not run: a miss returns the
/// warm candidate (if any) as [`WarmOutcome::MissFellBackCold`], which the
/// caller discards.
pub(crate) fn warm_then_cold<const M: usize, P>(
    prob: &mut P,
    warm: Option<(Option<SVector<f64, M>>, f64)>,
    fallback: Fallback,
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
    if fallback == Fallback::Nothing {
        return (best, outcome);
    }
    if let Some(c) = cold(prob) {
        best = better(best, c);
    }
    (best, outcome)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// One control, one residual `slope (u - root)`, feasible below
    /// `limit`, and a trust step of `step`.
    struct Line {
        slope: f64,
        root: f64,
        limit: f64,
        step: f64,
        evaluations: u64,
        /// `Task::share_first_start`.
        share: bool,
    }

    impl Line {
        /// Residual 10 (u - 1), feasible below 3, trust step 0.01: from 0 a
        /// start needs about 100 iterations, and its merit is still 64 at
        /// iteration 20, so `DEFER` sets it aside.
        fn slow() -> Self {
            Self {
                slope: 10.0,
                root: 1.0,
                limit: 3.0,
                step: 0.01,
                evaluations: 0,
                share: true,
            }
        }
        /// Residual u - 2, feasible only below 1: descent points through the
        /// limit, and the best feasible plan is its edge.
        fn edge() -> Self {
            Self {
                slope: 1.0,
                root: 2.0,
                limit: 1.0,
                step: 10.0,
                evaluations: 0,
                share: true,
            }
        }
    }

    impl Task<1, 1> for Line {
        fn set_margins(&mut self, _: bool) {}
        fn eval_feasible(&mut self, u: &SVector<f64, 1>) -> Option<(f64, f64)> {
            self.evaluations += 1;
            let r = self.slope * (u[0] - self.root);
            (u[0] < self.limit).then_some((r * r, r * r))
        }
        fn residuals_jacobian(
            &mut self,
            u: &SVector<f64, 1>,
        ) -> Option<(SVector<f64, 1>, SMatrix<f64, 1, 1>)> {
            self.evaluations += 1;
            Some((
                SVector::<f64, 1>::new(self.slope * (u[0] - self.root)),
                SMatrix::<f64, 1, 1>::new(self.slope),
            ))
        }
        fn project(&self, u: &SVector<f64, 1>) -> SVector<f64, 1> {
            *u
        }
        fn exhausted(&self) -> bool {
            false
        }
        fn max_step(&self, _: usize) -> f64 {
            self.step
        }
        fn share_first_start(&self) -> bool {
            self.share
        }
    }

    #[test]
    fn a_start_pressed_against_a_limit_ends() {
        // Every full step from below 1 crosses the limit; the shortened
        // ones near it lower the merit by ever less (about 2 (1 - u) of it).
        // Ended once that is under lm::STUCK: 6 iterations, 70 evaluations,
        // against 24 and 210 when only the damping's ceiling ends it.
        let mut p = Line::edge();
        let c = lm::run(&mut p, SVector::<f64, 1>::new(0.5), 200, &mut || false).unwrap();
        assert_eq!(c.termination, Termination::Converged, "{c:?}");
        assert!(c.u[0] <= 1.0 && c.u[0] > 0.99, "{c:?}");
        assert!(
            c.iterations <= 10 && p.evaluations <= 100,
            "{c:?} {}",
            p.evaluations
        );
    }

    /// Residual u - 1 and, with the margins on, a margin row of 0.5 that no
    /// control moves: the first phase ends exact in the objective (at 1)
    /// but inside a band, as a plan pressed into a margin band does.
    struct Banded {
        margins: bool,
        evaluations: u64,
    }

    impl Task<1, 2> for Banded {
        fn set_margins(&mut self, on: bool) {
            self.margins = on;
        }
        fn eval_feasible(&mut self, u: &SVector<f64, 1>) -> Option<(f64, f64)> {
            self.evaluations += 1;
            let cost = (u[0] - 1.0).powi(2);
            Some((cost, cost + if self.margins { 0.25 } else { 0.0 }))
        }
        fn residuals_jacobian(
            &mut self,
            u: &SVector<f64, 1>,
        ) -> Option<(SVector<f64, 2>, SMatrix<f64, 2, 1>)> {
            self.evaluations += 1;
            let band = if self.margins { 0.5 } else { 0.0 };
            Some((
                SVector::<f64, 2>::new(u[0] - 1.0, band),
                SMatrix::<f64, 2, 1>::new(1.0, 0.0),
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
    }

    #[test]
    fn an_exact_plan_in_a_margin_band_ends_the_multi_start() {
        fn banded() -> Banded {
            Banded {
                margins: false,
                evaluations: 0,
            }
        }
        let mut one = banded();
        let alone = lm::run(&mut one, SVector::<f64, 1>::new(0.0), 200, &mut || false).unwrap();
        assert!(alone.cost <= lm::TARGET, "{alone:?}");
        // Exact in the objective, its merit still the band's 0.25.
        one.set_margins(true);
        let (_, merit) = one.eval_feasible(&alone.u).unwrap();
        assert!(merit >= 0.25, "{merit}");
        let alone_evaluations = one.evaluations - 1;
        // Eight seeds: the first start's plan is taken and no other runs.
        let mut p = banded();
        let v = [0.0, 0.5, 2.0, 3.0, -1.0, 4.0, 0.25, 1.5];
        let c = multi_start(
            &mut p,
            seeds(&v).into_iter(),
            200,
            After::none(),
            &mut || false,
        )
        .unwrap();
        assert_eq!(c.u, alone.u);
        assert_eq!(p.evaluations, alone_evaluations);
        // A pool replays the rule over the starts in order: the same plan.
        let pool = crate::plan::Pool::new(2).unwrap();
        let run = || -> Arc<StartFn<1, u64>> {
            Arc::new(|u, cut, stop| {
                let mut q = banded();
                (lm::run_cut(&mut q, u, 200, cut, stop), q.evaluations)
            })
        };
        let mut q = banded();
        let cp = multi_start_pooled(
            &mut q,
            seeds(&v).into_iter(),
            200,
            After::none(),
            &mut || false,
            (&pool, run),
            |p, e| p.evaluations += e,
        )
        .unwrap();
        assert_eq!(cp.u, alone.u);
    }

    fn seeds(v: &[f64]) -> Vec<SVector<f64, 1>> {
        v.iter().map(|&x| SVector::<f64, 1>::new(x)).collect()
    }

    /// `multi_start` from the seeds `v` on one thread, with the second
    /// round's seeds `later`: its answer and the evaluations spent.
    fn one_thread(
        v: &[f64],
        later: &[f64],
        defer: &'static [&'static [lm::Cut]],
    ) -> (Candidate<1>, u64) {
        let mut p = Line::slow();
        let mut second = |_: &mut Line, _| seeds(later);
        let after = After {
            defer,
            second: Some(&mut second),
        };
        let c = multi_start(&mut p, seeds(v).into_iter(), 200, after, &mut || false).unwrap();
        (c, p.evaluations)
    }

    /// The same on `pool`, with [`DEFER`].
    fn pooled(v: &[f64], later: &[f64], pool: &crate::plan::Pool) -> (Candidate<1>, u64) {
        let (c, e, _) = pooled_sharing(v, later, pool, true);
        (c, e)
    }

    /// [`pooled`] with the first start shared or not (`share`), and whether
    /// the helpers' starts were made (`run` called).
    fn pooled_sharing(
        v: &[f64],
        later: &[f64],
        pool: &crate::plan::Pool,
        share: bool,
    ) -> (Candidate<1>, u64, bool) {
        let mut p = Line {
            share,
            ..Line::slow()
        };
        let made = core::cell::Cell::new(false);
        let run = || -> Arc<StartFn<1, u64>> {
            made.set(true);
            Arc::new(|u, cut, stop| {
                let mut q = Line::slow();
                (lm::run_cut(&mut q, u, 200, cut, stop), q.evaluations)
            })
        };
        let mut second = |_: &mut Line, _| seeds(later);
        let c = multi_start_pooled(
            &mut p,
            seeds(v).into_iter(),
            200,
            After {
                defer: DEFER,
                second: Some(&mut second),
            },
            &mut || false,
            (pool, run),
            |p, e| p.evaluations += e,
        );
        (c.unwrap(), p.evaluations, made.get())
    }

    #[test]
    fn a_first_start_kept_alone_that_decides_makes_no_start_for_the_helpers() {
        // The first seed converges at once. Kept alone (as the hopper keeps
        // it), it runs on the caller's problem and decides before any start
        // is made for a helper; shared (the disk), it is a start of `run`
        // like the rest. The same answer and evaluations either way, and
        // as on one thread.
        let (c, evaluations) = one_thread(&[0.999, 0.0, 0.5], &[], DEFER);
        assert!(c.cost <= lm::TARGET);
        let pool = crate::plan::Pool::new(1).unwrap();
        let (alone, e_alone, made_alone) = pooled_sharing(&[0.999, 0.0, 0.5], &[], &pool, false);
        assert!(!made_alone);
        let (shared, e_shared, made_shared) = pooled_sharing(&[0.999, 0.0, 0.5], &[], &pool, true);
        assert!(made_shared);
        assert_eq!((alone.u, e_alone), (c.u, evaluations));
        assert_eq!((shared.u, e_shared), (c.u, evaluations));
        // A first start that does not decide: the helpers' starts are made
        // either way, and the answer is still the one thread's.
        let (c, evaluations) = one_thread(&[5.0, 0.999], &[], DEFER);
        for share in [false, true] {
            let (cp, e, made) = pooled_sharing(&[5.0, 0.999], &[], &pool, share);
            assert!(made);
            assert_eq!((cp.u, e), (c.u, evaluations), "share {share}");
        }
    }

    #[test]
    fn a_start_set_aside_is_resumed_when_no_other_decides() {
        // The slow start is set aside at iteration 20; the other seed is
        // outside the limits; the second round resumes the slow one.
        let (c, evaluations) = one_thread(&[0.0, 5.0], &[], DEFER);
        assert!(c.cost <= lm::TARGET && !c.deferred, "{c:?}");
        assert!((c.u[0] - 1.0).abs() < 1e-6);
        // The same on a pool, with the same evaluations.
        let pool = crate::plan::Pool::new(2).unwrap();
        let (cp, e) = pooled(&[0.0, 5.0], &[], &pool);
        assert_eq!(cp.u, c.u);
        assert_eq!(e, evaluations);
    }

    #[test]
    fn a_resumed_start_still_far_is_set_aside_again() {
        // From 0 the start is at 0.2 at the first cut (merit 64) and at 0.4
        // at the second (merit 36 > 0.1): set aside twice, it ends exact
        // from 0.4, its iterations counted over the three stages.
        let mut p = Line::slow();
        let seed = lm::Start::seed(SVector::<f64, 1>::new(0.0));
        let a = lm::run_cut(&mut p, seed, 200, DEFER[0], &mut || false).unwrap();
        assert!(
            a.deferred && a.iterations == 20 && (a.u[0] - 0.2).abs() < 1e-9,
            "{a:?}"
        );
        let b = lm::run_cut(&mut p, a.resume(), 200, DEFER[1], &mut || false).unwrap();
        assert!(
            b.deferred && b.iterations == 40 && (b.u[0] - 0.4).abs() < 1e-9,
            "{b:?}"
        );
        let c = lm::run_cut(&mut p, b.resume(), 200, &[], &mut || false).unwrap();
        assert!(!c.deferred && c.cost <= lm::TARGET, "{c:?}");
        // Set aside and resumed, it goes on as if it had not been: the same
        // iterations to the same end as a start never set aside, in the
        // multi-start too.
        let straight = lm::run(&mut p, SVector::<f64, 1>::new(0.0), 200, &mut || false).unwrap();
        assert_eq!(c.iterations, straight.iterations);
        assert!((c.u[0] - straight.u[0]).abs() < 1e-12);
        let (m, _) = one_thread(&[0.0, 5.0], &[], DEFER);
        assert_eq!((m.iterations, m.u), (c.iterations, c.u));
    }

    #[test]
    fn a_second_rounds_seeds_run_before_the_starts_set_aside() {
        // The first round's only seed is slow and set aside; the second
        // round's converges at once, so the slow one is never resumed.
        let (c, evaluations) = one_thread(&[0.0], &[0.999], DEFER);
        assert!(c.cost <= lm::TARGET && (c.u[0] - 1.0).abs() < 1e-6);
        let (_, resumed) = one_thread(&[0.0], &[], DEFER);
        assert!(evaluations < resumed / 2, "{evaluations} against {resumed}");
        let pool = crate::plan::Pool::new(1).unwrap();
        let (cp, e) = pooled(&[0.0], &[0.999], &pool);
        assert_eq!(cp.u, c.u);
        assert_eq!(e, evaluations);
    }

    #[test]
    fn a_start_set_aside_is_not_resumed_once_another_decides() {
        // The second seed converges at once: the slow start set aside
        // before it is never resumed, which saves its 80 further iterations.
        let (c, deferred) = one_thread(&[0.0, 0.999], &[], DEFER);
        assert!(c.cost <= lm::TARGET);
        let (d, plain) = one_thread(&[0.0, 0.999], &[], &[]);
        assert!(d.cost <= lm::TARGET);
        assert!(deferred < plain / 2, "{deferred} against {plain}");
        let pool = crate::plan::Pool::new(1).unwrap();
        let (cp, e) = pooled(&[0.0, 0.999], &[], &pool);
        assert_eq!(cp.u, c.u);
        assert_eq!(e, deferred);
    }
}
