//! Physics-informed seeds for the fast method.
//!
//! Each flight before a bat is drawn from the window of times in which the
//! falling disk is where the batter can meet it (|theta| and reach within
//! limits); each batter velocity from a spread over its range; the final
//! flight is solved for, matching the goal's vertical velocity or height.
//! When no seed of that first round ends exact (two bats and more), a
//! second round draws times from the rising disk too ([`Window`]): traced
//! on `plan_digest 200 11`, four of the six goals that no start reached
//! had been made by a bat on a rising disk or at its apex.
//! Seeds are enumerated as a tree, bat by bat, so a prefix is computed once,
//! and only the best few (by objective) are kept. Allocation-free.

use nalgebra::SVector;

use super::PlannerOptions;
use super::problem::{Problem, trust_step};
use crate::model::{bat, batter_pose, flight};
use crate::objective::objective;
use crate::state::DiskState;

/// Most seeds kept.
pub(super) const MAX_SEEDS: usize = 32;
/// Time step of the impact-window scan, s.
const SCAN_DT: f64 = 0.025;
/// Longest flight the scan looks at, s.
const SCAN_MAX: f64 = 4.0;
const SCAN_LEN: usize = (SCAN_MAX / SCAN_DT) as usize + 1;
/// Most time or rate candidates per level.
const MAX_CANDIDATES: usize = 16;
/// Seeds this near a better one (in every control, counted in the
/// optimiser's trust steps: 0.1 s of flight, 0.25 rad/s of batter
/// velocity) are not kept. Neighbours on the seed grid mostly fall into
/// the same basin: traced, 11 of Figure 9's 27 starts ended at the same
/// local minimum, and 88 % of a cold three-bat's iterations went to starts
/// that never got exact. Kept apart, the 32 slots reach more basins. Chosen
/// over three seeded sets of 200 goals never used to tune anything else
/// (`examples/plan_digest 200 {11,23,31}`): at 5, 197, 194 and 198 of 201
/// exact against 195, 192 and 192 with none kept apart, and 9 to 13 % fewer
/// evaluations (`flatland bench`'s set: 41 of 41 against 40, 18 % fewer;
/// Figure 9: 5,084 evaluations against 14,349). At 12 and more, too few
/// seeds are near the basins that are exact, and exact plans are lost.
const SEED_APART: f64 = 5.0;

/// The best seeds, sorted by cost.
pub(super) struct Seeds<const M: usize> {
    items: [(f64, [f64; M]); MAX_SEEDS],
    len: usize,
    cap: usize,
    /// Keep seeds apart (the disk's fast method, [`SEED_APART`]).
    apart: bool,
}

impl<const M: usize> Seeds<M> {
    pub fn new(cap: usize) -> Self {
        Self {
            items: [(f64::INFINITY, [0.0; M]); MAX_SEEDS],
            len: 0,
            cap: cap.clamp(1, MAX_SEEDS),
            apart: false,
        }
    }
    /// Seeds kept [`SEED_APART`] in the disk's trust steps.
    fn apart(cap: usize) -> Self {
        Self {
            apart: true,
            ..Self::new(cap)
        }
    }
    pub fn insert(&mut self, cost: f64, u: &[f64; M]) {
        if !cost.is_finite() || (self.len == self.cap && cost >= self.items[self.len - 1].0) {
            return;
        }
        // A better seed near this one: this one adds no basin. Worse ones
        // near it give way to it (see SEED_APART).
        // Last control first: seeds of one branch share their first bats,
        // so their last flights tell them apart soonest.
        let near = |a: &[f64; M]| {
            (0..M)
                .rev()
                .all(|i| (a[i] - u[i]).abs() <= SEED_APART * trust_step(i))
        };
        let mut k = 0;
        while self.apart && k < self.len {
            if near(&self.items[k].1) {
                if self.items[k].0 <= cost {
                    return;
                }
                self.items.copy_within(k + 1..self.len, k);
                self.len -= 1;
            } else {
                k += 1;
            }
        }
        let mut i = self.len.min(self.cap - 1);
        while i > 0 && self.items[i - 1].0 > cost {
            self.items[i] = self.items[i - 1];
            i -= 1;
        }
        self.items[i] = (cost, *u);
        self.len = (self.len + 1).min(self.cap);
    }
    pub fn iter(&self) -> impl Iterator<Item = SVector<f64, M>> + '_ {
        self.items[..self.len]
            .iter()
            .map(|(_, u)| SVector::from(*u))
    }
}

/// Which part of a flight a bat's times are drawn from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Window {
    /// While the disk falls: the first round's seeds.
    Falling,
    /// While it rises (or is at its apex): the second round's, with the
    /// falling times as well (see [`fast_seeds`]).
    Rising,
}

/// The times the impact-window scan looks at: `min_flight`, then a
/// `SCAN_DT` after another, summed a step at a time (as the scan always
/// summed them, so the times are the same to the bit), up to `SCAN_MAX`.
/// Made once for a seed tree. `min_flight` > 0 (`LimitsSpec::validate`),
/// so there are at most `SCAN_LEN` of them.
#[derive(Debug, Clone, Copy)]
pub(super) struct Grid {
    t: [f64; SCAN_LEN],
    len: usize,
}

impl Grid {
    pub fn new(min_flight: f64) -> Self {
        let mut g = Self {
            t: [0.0; SCAN_LEN],
            len: 0,
        };
        let mut t = min_flight;
        while t <= SCAN_MAX && g.len < SCAN_LEN {
            g.t[g.len] = t;
            g.len += 1;
            t += SCAN_DT;
        }
        g
    }

    /// A run of the grid's indices `[a, b]` at each of which the disk,
    /// flying from `z`, is higher than `level` (as `flight` computes its
    /// height), or `None`.
    ///
    /// Proposed from the roots of the height's parabola at `level` plus a
    /// margin, and proved at its two ends: with gravity along -y the height
    /// is concave in t, so above `level` plus the margin at both ends it is
    /// above that between them, and the margin (1e-6 cm, and 1e-9 of the
    /// terms' size) is far more than the rounding of a computed height.
    fn above(&self, z: &DiskState, gravity: f64, level: f64) -> Option<(usize, usize)> {
        if !(gravity < 0.0) || self.len == 0 {
            return None;
        }
        let size = 1.0 + z.y.abs() + SCAN_MAX * z.yd.abs() + SCAN_MAX * SCAN_MAX * gravity.abs();
        let margin = 1e-6 + 1e-9 * size;
        let height = |t: f64| flight_height(z, gravity, t);
        // 0.5 g t^2 + yd t + (y - level - 2 margin) = 0; g < 0, so the
        // smaller root is (-yd + sqrt(disc)) / g.
        let c = z.y - (level + 2.0 * margin);
        let disc = z.yd * z.yd - 2.0 * gravity * c;
        if !(disc > 0.0) {
            return None;
        }
        let sq = disc.sqrt();
        let (ta, tb) = ((-z.yd + sq) / gravity, (-z.yd - sq) / gravity);
        let (t0, last) = (self.t[0], self.len - 1);
        let index = |t: f64| (t - t0) / SCAN_DT;
        let a = index(ta).ceil().max(0.0) + 1.0;
        let b = index(tb).floor().min(last as f64) - 1.0;
        if !(a <= b) {
            return None;
        }
        let (a, b) = (a as usize, b as usize);
        (height(self.t[a]) > level + margin && height(self.t[b]) > level + margin).then_some((a, b))
    }
}

impl Grid {
    /// The first of the grid's indices from which on the disk, flying from
    /// `z`, is farther than `reach` to the side it moves to (as `flight`
    /// computes x), or the grid's length: found by bisection, x being
    /// monotone in t.
    fn beyond(&self, z: &DiskState, reach: f64) -> usize {
        let out = |i: usize| {
            let x = z.ballistic(0.0, self.t[i]).x;
            if z.xd > 0.0 { x > reach } else { x < -reach }
        };
        if z.xd == 0.0 || !z.xd.is_finite() || self.len == 0 || !out(self.len - 1) {
            return self.len;
        }
        // out(hi) holds; out(lo - 1) does not (or lo = 0).
        let (mut lo, mut hi) = (0, self.len - 1);
        while lo < hi {
            let mid = lo + (hi - lo) / 2;
            if out(mid) {
                hi = mid;
            } else {
                lo = mid + 1;
            }
        }
        lo
    }
}

/// The height `flight` gives after `t` s from `z`: the same expression, so
/// the same number.
#[inline(always)]
fn flight_height(z: &DiskState, gravity: f64, t: f64) -> f64 {
    z.ballistic(gravity, t).y
}

/// Up to `count` flight times >= min_flight at which the disk, flying from
/// `z`, is where the batter can reach it, in `window`, spread evenly over
/// that window.
fn impact_times<const N: usize, const M: usize, const R: usize>(
    prob: &Problem<'_, N, M, R>,
    grid: &Grid,
    z: &DiskState,
    count: usize,
    window: Window,
    out: &mut [f64; MAX_CANDIDATES],
) -> usize {
    let s = prob.limits.spec();
    let falling = window == Window::Falling;
    // Centres farther than this from the pivot (squared, less the standoff's
    // square) are out of reach by more than rounding: the pose's square
    // root and division are skipped for them, and the exact test decides
    // the rest, so the times are the same. With the window tested first,
    // and a rising window's scan ended at the apex: 28.0 M to 26.6 M
    // instructions in this function, callgrind over `plan_digest`.
    let far = s.max_reach * s.max_reach * (1.0 + 1e-9);
    let standoff_sq = prob.params.standoff_sq();
    // The times at which the disk is above every point the batter reaches
    // are passed over without computing the flight: none of them is kept,
    // none ends the scan (the disk is above -max_reach, and a rising
    // window's scan that would end at a falling one among them ends at the
    // next time after them, which falls too), so the times kept are the
    // same. Most of a scan is such times: the disk high above the batter.
    let reach = (far + standoff_sq).sqrt();
    let skip = grid.above(z, prob.params.gravity(), reach);
    // And the scan ends where the disk has moved sideways out of reach for
    // good: x is linear in t (and so is its computed value, rounding being
    // monotone), so past the first time it is beyond `reach` on the side it
    // moves to, every centre is farther than `reach` from the pivot and
    // none is kept.
    let end = grid.beyond(z, reach);
    let mut ok = [0.0; SCAN_LEN];
    let mut n = 0;
    let mut i = 0;
    while i < end {
        if let Some((a, b)) = skip {
            if i == a {
                i = b + 1;
                continue;
            }
        }
        let t = grid.t[i];
        i += 1;
        let p = flight(prob.params, z, t);
        if p.y < -s.max_reach {
            break;
        }
        // Only while falling: a rising disk meets the batter only from
        // below, which the approach check refuses for most velocities.
        if (p.yd < 0.0) != falling {
            if falling {
                continue;
            }
            // Past the apex: a flight does not rise again.
            break;
        }
        if p.x * p.x + p.y * p.y - standoff_sq <= far {
            if let Some(pose) = batter_pose(prob.params, p.x, p.y) {
                if prob.limits.pose_ok(&pose) {
                    ok[n] = t;
                    n += 1;
                }
            }
        }
    }
    spread(&ok[..n], count, out)
}

/// Pick `count` values spread evenly over `from` (all of them if fewer).
fn spread(from: &[f64], count: usize, out: &mut [f64; MAX_CANDIDATES]) -> usize {
    let count = count.min(MAX_CANDIDATES);
    if from.len() <= count {
        out[..from.len()].copy_from_slice(from);
        return from.len();
    }
    for (i, o) in out.iter_mut().take(count).enumerate() {
        // Interior points: (i + 0.5) / count of the way along.
        let k = ((i as f64 + 0.5) / count as f64 * from.len() as f64) as usize;
        *o = from[k.min(from.len() - 1)];
    }
    count
}

/// Up to 3 final flights: matching the goal's vertical velocity, or its
/// height on the way up or down; at least the minimum flight.
fn final_flights(
    g: f64,
    min_flight: f64,
    z: &DiskState,
    goal: &DiskState,
    out: &mut [f64; 3],
) -> usize {
    let mut n = 0;
    let mut push = |t: f64| {
        if t.is_finite() && t >= min_flight && n < 3 {
            out[n] = t;
            n += 1;
        }
    };
    push((goal.yd - z.yd) / g);
    // y + yd t + g t^2 / 2 = y_g.
    let disc = z.yd * z.yd - 2.0 * g * (z.y - goal.y);
    if disc >= 0.0 {
        let s = disc.sqrt();
        push((-z.yd + s) / g);
        push((-z.yd - s) / g);
    }
    if n == 0 {
        out[0] = min_flight;
        n = 1;
    }
    n
}

/// The best `opts.fast_starts` feasible seeds.
///
/// For two bats and more, the tree is grown under each first bat (a first
/// flight and batter velocity) on its own, each branch keeping its best
/// seeds apart, and the branches' seeds are merged in the order of their
/// first bats. The branches run on the pool's helpers as well as the
/// caller's thread, as threads come free; the merge's fixed order makes
/// the seeds, and so the plan, the same with any number of threads. (One
/// seed set filled in tree order, as before, picked 589 exact plans of 603
/// over `plan_digest 200 {11,23,31}`, and the branches merged pick 588: the
/// same but for one goal, with seeding in about half the time on two
/// cores.) The one-bat's tree is small and grown in one set as before.
///
/// `round` [`Window::Rising`] gives the second round's seeds (two bats and
/// more): each bat's times drawn from the rising part of its flight as
/// well as the falling part, and only the seeds with one bat on a rising
/// disk kept, since the first round had all the others. Seeds with two
/// rising bats or more are not grown: without them, `plan_digest 200` of
/// seeds 11, 23, 31, 41, 53 and 67 kept the same exact plans in each set,
/// with 0.1 to 2.6 % fewer evaluations (the 198th-largest plan of seed 67:
/// 27,063 to 15,385).
pub(super) fn fast_seeds<const N: usize, const M: usize, const R: usize>(
    prob: &mut Problem<'_, N, M, R>,
    opts: &PlannerOptions,
    pool: &super::Pool,
    round: Window,
) -> Seeds<M> {
    let (n_t, n_w, starts) = if N == 1 {
        (
            opts.fast_times_one,
            opts.fast_rates_one,
            opts.fast_starts_one,
        )
    } else {
        (
            opts.fast_times_multi,
            opts.fast_rates_multi,
            match round {
                Window::Falling => opts.fast_starts,
                Window::Rising => opts.fast_starts.min(RISING_STARTS),
            },
        )
    };
    let s = prob.limits.spec();
    let lo = (s.theta_dot_min + 1e-3).max(-0.4);
    let hi = (s.theta_dot_max - 1e-3).min(2.4);
    let (lo, hi) = if lo < hi {
        (lo, hi)
    } else {
        (prob.lower[1], prob.upper[1])
    };
    let mut rates = [0.0; MAX_CANDIDATES];
    let n_w = n_w.min(MAX_CANDIDATES);
    for (i, r) in rates.iter_mut().take(n_w).enumerate() {
        *r = if n_w == 1 {
            0.5 * (lo + hi)
        } else {
            lo + (hi - lo) * i as f64 / (n_w - 1) as f64
        };
    }
    let mut seeds = Seeds::apart(starts);
    let z0 = prob.z0;
    let grid = Grid::new(s.min_flight);
    if N == 1 {
        let mut u = [0.0; M];
        let tree = Tree {
            n_t,
            grid: &grid,
            rates: &rates[..n_w],
            round: Window::Falling,
        };
        tree.descend(prob, 0, &z0, &mut u, false, &mut seeds);
        return seeds;
    }
    // The first bat's times, and whether each is on a rising disk.
    let mut times = [(0.0, false); 2 * MAX_CANDIDATES];
    let mut n = 0;
    for window in tree_windows(round) {
        let mut t = [0.0; MAX_CANDIDATES];
        let k = impact_times(
            prob,
            &grid,
            &z0,
            window_count(n_t, *window),
            *window,
            &mut t,
        );
        for &ti in &t[..k] {
            times[n] = (ti, *window == Window::Rising);
            n += 1;
        }
    }
    if n == 0 {
        // Nowhere on the first flight can the batter reach the disk.
        prob.refused.theta += 1;
        return seeds;
    }
    let (params, limits, goal, weights) = (*prob.params, *prob.limits, prob.goal, prob.weights);
    // A request's evaluation budget, shared out evenly over the branches
    // before any runs (so the seeds do not depend on which thread runs
    // which); a branch whose share is spent grows no further. Unbounded
    // (u64::MAX) for a request without one.
    let share = match prob.budget {
        u64::MAX => u64::MAX,
        b => b.saturating_sub(prob.evaluations) / (n * n_w) as u64,
    };
    let branches = pool.map(n * n_w, move |b| {
        let mut q = Problem::<N, M, R>::from_parts(&params, &limits, z0, goal, weights, share);
        let mut seeds = Seeds::apart(starts);
        let ((t, rose), w) = (times[b / n_w], rates[b % n_w]);
        let pre = flight(q.params, &z0, t);
        q.evaluations += 1;
        match bat(q.params, &pre, w, 1) {
            Ok(out) => {
                let mut u = [0.0; M];
                u[0] = t;
                u[1] = w;
                let tree = Tree {
                    n_t,
                    grid: &grid,
                    rates: &rates[..n_w],
                    round,
                };
                tree.descend(&mut q, 1, &out.post, &mut u, rose, &mut seeds);
            }
            Err(e) => q.refused.count_error(&e),
        }
        (seeds, q.evaluations, q.refused)
    });
    for (theirs, evaluations, refused) in &branches {
        prob.evaluations += evaluations;
        prob.refused.add(refused);
        for (cost, u) in &theirs.items[..theirs.len] {
            seeds.insert(*cost, u);
        }
    }
    seeds
}

/// The windows a round draws each bat's times from.
fn tree_windows(round: Window) -> &'static [Window] {
    match round {
        Window::Falling => &[Window::Falling],
        Window::Rising => &[Window::Falling, Window::Rising],
    }
}

/// What every level of one seed tree shares.
struct Tree<'r> {
    n_t: usize,
    grid: &'r Grid,
    rates: &'r [f64],
    round: Window,
}

impl Tree<'_> {
    /// Grow the tree below bat `depth` (the disk at `z`, the controls so
    /// far in `u`, `rose` when a bat so far met a rising disk).
    fn descend<const N: usize, const M: usize, const R: usize>(
        &self,
        prob: &mut Problem<'_, N, M, R>,
        depth: usize,
        z: &DiskState,
        u: &mut [f64; M],
        rose: bool,
        seeds: &mut Seeds<M>,
    ) {
        let s = prob.limits.spec();
        if prob.exhausted() {
            return;
        }
        if depth == N {
            if self.round == Window::Rising && !rose {
                return;
            }
            let mut tf = [0.0; 3];
            let n = final_flights(prob.params.gravity(), s.min_flight, z, &prob.goal, &mut tf);
            for &t in &tf[..n] {
                prob.evaluations += 1;
                if !prob.limits.flight_on_table(z, t, prob.params.gravity()) {
                    prob.refused.table += 1;
                    continue;
                }
                let zf = flight(prob.params, z, t);
                u[2 * N] = t;
                seeds.insert(
                    objective(
                        &prob.seed_weights,
                        prob.params.gyration_sq(),
                        &zf,
                        &prob.goal,
                    ),
                    u,
                );
            }
            return;
        }
        let mut any = false;
        for window in tree_windows(self.round) {
            // One rising bat a seed (see `fast_seeds`).
            if rose && *window == Window::Rising {
                continue;
            }
            let mut times = [0.0; MAX_CANDIDATES];
            let n = impact_times(
                prob,
                self.grid,
                z,
                window_count(self.n_t, *window),
                *window,
                &mut times,
            );
            any |= n > 0;
            let rises = rose || *window == Window::Rising;
            for &t in &times[..n] {
                // Flights after a bat are the plan's: keep them on the table.
                if depth > 0 && !prob.limits.flight_on_table(z, t, prob.params.gravity()) {
                    prob.refused.table += 1;
                    continue;
                }
                let pre = flight(prob.params, z, t);
                for &w in self.rates {
                    prob.evaluations += 1;
                    match bat(prob.params, &pre, w, depth + 1) {
                        Ok(out) => {
                            u[2 * depth] = t;
                            u[2 * depth + 1] = w;
                            self.descend(prob, depth + 1, &out.post, u, rises, seeds);
                        }
                        Err(e) => prob.refused.count_error(&e),
                    }
                }
            }
        }
        if !any {
            // Nowhere on this flight can the batter reach the disk.
            prob.refused.theta += 1;
        }
    }
}

/// Times drawn from each bat's rising window in the second round. A disk
/// meets the batter on its way up over a short stretch of its flight, so
/// few times cover it. Chosen on `plan_digest 200 {11,23,31}`: exact plans
/// 597, 598 and 597 of 603 at 2, 3 and 5 (the falling window's count), and
/// at 3 2 % fewer evaluations than at 5. On {41,53,67}: 599, 598, 598.
const RISING_TIMES: usize = 3;

/// Most seeds of the second round. Its seeds that end exact came within
/// the first 16 on all six sets of `plan_digest 200` (the same plans as
/// with 32, 0.6 % fewer evaluations on seed 11; the goals no seed reaches
/// spend half as long); at 8, three exact plans were lost.
const RISING_STARTS: usize = 16;

/// How many times are drawn from `window` when the falling one gets `n_t`.
fn window_count(n_t: usize, window: Window) -> usize {
    match window {
        Window::Falling => n_t,
        Window::Rising => n_t.min(RISING_TIMES),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::rng::Rng;

    /// A flight of any kind: anywhere around the batter, up or down, fast
    /// or slow.
    fn any_flight(rng: &mut Rng) -> DiskState {
        DiskState::from_array([
            rng.range(-80.0, 80.0),
            rng.range(-60.0, 150.0),
            0.0,
            rng.range(-120.0, 120.0),
            rng.range(-150.0, 200.0),
            0.0,
        ])
    }

    /// The grid's times are the scan's own: a step summed at a time.
    #[test]
    fn the_grid_is_the_scans_times() {
        for min_flight in [0.2, 0.013, 1.7, 3.99] {
            let g = Grid::new(min_flight);
            let mut t = min_flight;
            let mut k = 0;
            while t <= SCAN_MAX {
                assert_eq!(g.t[k].to_bits(), t.to_bits());
                k += 1;
                t += SCAN_DT;
            }
            assert_eq!(g.len, k);
        }
    }

    /// What the scan passes over is what it would have kept nothing of:
    /// every time in `above`'s run is higher than the level, and from
    /// `beyond` on every time is past the reach on the side the disk moves
    /// to, while the time before is not. Over flights of every kind,
    /// against the heights and sideways positions `flight` computes.
    #[test]
    fn the_times_passed_over_are_out_of_reach() {
        let params = crate::params::Params::paper();
        let g = params.gravity();
        let grid = Grid::new(0.2);
        let mut rng = Rng::new(5);
        let (mut runs, mut ends) = (0, 0);
        for _ in 0..20_000 {
            let z = any_flight(&mut rng);
            let level = rng.range(5.0, 60.0);
            if let Some((a, b)) = grid.above(&z, g, level) {
                runs += 1;
                assert!(a <= b && b < grid.len);
                for &t in &grid.t[a..=b] {
                    assert!(flight(&params, &z, t).y > level, "{z:?} {level} {t}");
                }
            }
            let end = grid.beyond(&z, level);
            let out = |t: f64| {
                let x = flight(&params, &z, t).x;
                if z.xd > 0.0 { x > level } else { x < -level }
            };
            if end < grid.len {
                ends += 1;
                assert!(grid.t[end..grid.len].iter().all(|&t| out(t)));
            }
            if end > 0 {
                assert!(end == grid.len || !out(grid.t[end - 1]));
            }
        }
        // Both shortcuts are taken often enough to be tested.
        assert!(runs > 2_000 && ends > 2_000, "{runs} runs, {ends} ends");
    }

    /// The scan as it was, every time computed: what `impact_times` must
    /// keep, time for time.
    fn scan_every_time<const N: usize, const M: usize, const R: usize>(
        prob: &Problem<'_, N, M, R>,
        z: &DiskState,
        window: Window,
    ) -> Vec<f64> {
        let s = prob.limits.spec();
        let falling = window == Window::Falling;
        let far = s.max_reach * s.max_reach * (1.0 + 1e-9);
        let mut ok = Vec::new();
        let mut t = s.min_flight;
        while t <= SCAN_MAX && ok.len() < SCAN_LEN {
            let p = flight(prob.params, z, t);
            if p.y < -s.max_reach {
                break;
            }
            if (p.yd < 0.0) != falling {
                if falling {
                    t += SCAN_DT;
                    continue;
                }
                break;
            }
            if p.x * p.x + p.y * p.y - prob.params.standoff_sq() <= far {
                if let Some(pose) = batter_pose(prob.params, p.x, p.y) {
                    if prob.limits.pose_ok(&pose) {
                        ok.push(t);
                    }
                }
            }
            t += SCAN_DT;
        }
        ok
    }

    #[test]
    fn impact_times_keeps_the_times_a_scan_of_every_time_keeps() {
        let params = crate::params::Params::paper();
        let limits = crate::limits::LimitsSpec::default().validate().unwrap();
        let weights = crate::objective::Weights::ONE_BAT;
        let z0 = DiskState::from_array([15.0, 60.0, 0.0, 0.0, 0.0, 0.0]);
        let prob = Problem::<1, 3, { super::super::problem::rows_for(1) }>::from_parts(
            &params,
            &limits,
            z0,
            z0,
            weights,
            u64::MAX,
        );
        let grid = Grid::new(limits.spec().min_flight);
        let mut rng = Rng::new(11);
        let mut kept = 0;
        for _ in 0..20_000 {
            let z = any_flight(&mut rng);
            for window in [Window::Falling, Window::Rising] {
                let want = scan_every_time(&prob, &z, window);
                // All of them (up to MAX_CANDIDATES), in order.
                let mut out = [0.0; MAX_CANDIDATES];
                let n = impact_times(&prob, &grid, &z, SCAN_LEN, window, &mut out);
                let mut spread_want = [0.0; MAX_CANDIDATES];
                let m = spread(&want, SCAN_LEN, &mut spread_want);
                assert_eq!(&out[..n], &spread_want[..m], "{z:?} {window:?}");
                kept += want.len();
            }
        }
        assert!(kept > 10_000, "{kept}");
    }
}
