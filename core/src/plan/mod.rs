//! Planners (paper sections 3 and 4): find controls u that take the disk
//! from z0 to a goal z_g through N bats, within the feasible region.
//!
//! Two methods share one request and one result:
//!
//! - [`Method::Fast`], the default: physics-informed seeds (flight times
//!   drawn from the window in which the falling disk is inside the batter's
//!   reach, final flight chosen to match the goal's height or vertical
//!   velocity), then projected Levenberg–Marquardt on the weighted residuals
//!   with exact Jacobians from dual numbers, from several of the best seeds,
//!   stopping as soon as one is exact. Every iterate is feasible: box limits
//!   (flight times, batter velocity) are enforced by projection, and a step
//!   that breaks a state limit (batter angle, reach, approach) is refused
//!   like a step that raises the cost. A returned plan is therefore feasible
//!   by construction whenever a feasible seed exists.
//! - [`Method::Paper`], faithful to the paper: a grid of seeds (section
//!   5.2's one-bat ranges; a 7-D grid for the three-bat, section 4.3, plus
//!   the one-bat-to-three-bat seed heuristic), the best one, then
//!   unconstrained BFGS with a backtracking line search and central
//!   differences, and the result checked against the limits afterwards
//!   (reported not feasible when it breaks one, as the paper filters).
//!
//! The planner is pure: no clocks. Budgets are in evaluations; a caller
//! with a wall-clock deadline passes a `stop` closure that is polled
//! between iterations ([`plan_until`]).

pub mod benchset;
mod bfgs;
pub mod hop;
mod juggle;
mod lm;
pub mod pool;
mod problem;
mod rally;
mod search;
mod seeds;
pub mod system;

use serde::{Deserialize, Serialize};

use crate::limits::{Limits, Violation};
use crate::model::{Impact, ModelError};
use crate::objective::Weights;
use crate::params::Params;
use crate::state::DiskState;

pub use juggle::{ApexRecord, DoaPoint, JuggleOptions, JuggleReport, JuggleStop, doa, juggle};
pub use pool::{Pool, Watching, recv_watching};
pub use rally::{
    DEFAULT_POSES, DEFAULT_RECEPTION, PassRecord, RallyOptions, RallyReport, RallyStop, rally,
};
pub use system::{SystemPlan, SystemRequest};

/// The most bats one plan may have.
pub const MAX_BATS: usize = 4;

/// Which optimiser.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Physics seeds + projected Levenberg–Marquardt with exact derivatives.
    #[default]
    Fast,
    /// The paper's grid + BFGS with central differences, filtered afterwards.
    Paper,
}

impl Method {
    /// Lower-case name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Fast => "fast",
            Self::Paper => "paper",
        }
    }
}

/// Sizes and tolerances of the search, with defaults that meet the targets
/// in docs/planning.md.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerOptions {
    /// Fast: flight-time candidates per flight (one-bat).
    pub fast_times_one: usize,
    /// Fast: batter-velocity candidates per bat (one-bat).
    pub fast_rates_one: usize,
    /// Fast: flight-time candidates per flight (N >= 2).
    pub fast_times_multi: usize,
    /// Fast: batter-velocity candidates per bat (N >= 2).
    pub fast_rates_multi: usize,
    /// Fast: how many of the best seeds Levenberg–Marquardt starts from
    /// (N >= 2).
    pub fast_starts: usize,
    /// Fast: the same for the one-bat.
    pub fast_starts_one: usize,
    /// Most Levenberg–Marquardt iterations per start (per phase, and per
    /// stage of a start set aside and resumed; the paper's BFGS has
    /// `paper_max_iterations`). Default 400.
    ///
    /// It was 200, chosen before the disk's plateau test (`Task::plateau`)
    /// ended the starts that crawl. Since then the bound ends only starts
    /// still falling by more than 5 % in 20 iterations, and some of those
    /// are on their way to exact: traced on `flatland bench --cases 200
    /// --seed 11`, case144 had two starts cut while still falling, its
    /// third, whose polish (the second phase) went from an objective of 0.21
    /// to 4.2e-4 in its 200 iterations, and its sixth, whose first phase was
    /// at 4.9e-6 at iteration 200, falling 3 to 5 % an iteration. So that
    /// goal ended inexact after every start had run (21,944 evaluations);
    /// with 400 the third start's polish is exact at its iteration 385, in
    /// 5,951 evaluations. Measured on 200 three-bat goals of each of
    /// seeds 11, 23, 31, 41, 53 and 67 (one thread, release):
    ///
    /// | bound | exact of 1,200 | evaluations | largest of each set |
    /// |---|---|---|---|
    /// | 200 | 1,192 | 5,591,671 | 21,944 18,019 20,751 19,554 20,298 18,789 |
    /// | 300 | 1,195 | 5,535,192 | 15,445 18,304 20,732 18,567 20,298 18,791 |
    /// | 400 | 1,196 | 5,507,995 | 15,445 12,208 21,307 13,936 20,298 18,791 |
    /// | 600 | 1,196 | 5,499,736 | 15,445 12,208 21,467 12,764 20,298 18,791 |
    ///
    /// On the check seeds 71, 83, 97 and 101, 794 of 800 exact with 200 and
    /// with 400, in 3,837,214 and 3,825,513 evaluations. The one-bat plans
    /// the same (its starts run to their end; 0.2 to 0.6 % more
    /// evaluations over 200 drops of seeds 11 and 23), and so does the
    /// hopper on flat ground; on stepping stones the same goals are exact
    /// in 0.03 to 0.1 % more. 400 rather than more: the bound is also the
    /// longest a start can run, and 600 gains little.
    pub max_iterations: usize,
    /// Paper: points per time dimension of the N >= 2 grid (paper: 10-20).
    pub paper_grid_times: usize,
    /// Paper: points per velocity dimension of the N >= 2 grid (paper: 5-10).
    pub paper_grid_rates: usize,
    /// Paper: most BFGS iterations per start (the paper's Figure 9 took 75).
    pub paper_max_iterations: usize,
    /// Paper: BFGS starts for the one-bat, trying the next-best grid seed
    /// while the minimiser breaks a limit (1: the paper's method as is).
    pub paper_starts_one: usize,
    /// Paper: the same for N >= 2.
    pub paper_starts_multi: usize,
    /// Paper: random stationary subgoals tried by the 4.3 seed heuristic.
    pub paper_heuristic_subgoals: usize,
    /// Seed of the paper heuristic's random subgoals (the planner has no
    /// hidden randomness: the same request gives the same plan).
    pub rng_seed: u64,
}

impl Default for PlannerOptions {
    fn default() -> Self {
        Self {
            fast_times_one: 10,
            fast_rates_one: 9,
            fast_times_multi: 5,
            fast_rates_multi: 5,
            fast_starts: 32,
            fast_starts_one: 4,
            max_iterations: 400,
            paper_grid_times: 10,
            paper_grid_rates: 5,
            paper_max_iterations: 300,
            paper_starts_one: 1,
            paper_starts_multi: 8,
            paper_heuristic_subgoals: 16,
            rng_seed: 0x5eed,
        }
    }
}

/// A previous solution to start from (section 4.5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WarmStart {
    /// The previous plan's controls, (t1, w1, ..., tN+1).
    pub controls: Vec<f64>,
    /// Time since the state that plan was computed from, s: the first flight
    /// is shortened by this much.
    pub elapsed: f64,
    /// The previous plan's objective, to judge whether the warm result is as
    /// good as a cold search would be.
    pub objective: f64,
    /// The previous plan's event times (the hopper's touchdowns), s since
    /// its state: a system whose controls are not times (the hopper) drops
    /// the events that `elapsed` has passed. Empty for the disk, whose
    /// first flight is shortened instead.
    #[serde(default)]
    pub events: Vec<f64>,
    /// The previous plan's predicted final orientation phi_f, rad, as its
    /// [`Plan::final_state`] gives it (not wrapped). With it the disk's warm
    /// search keeps that plan's number of turns, the continuation of the
    /// same plan; without it, the orientation is compared mod 2 pi as in the
    /// objective. Ignored by the hopper.
    #[serde(default)]
    pub final_phi: Option<f64>,
    /// The state the previous plan was made from, when the caller knows it
    /// (the service's streams and the rig loops do). With it, and an exact
    /// previous plan, a two-or-more-bat warm search that ends elsewhere
    /// continues the plan along the way from that state, flown on for
    /// `elapsed`, to the new one (see `problem::continue_state`). Ignored
    /// by the hopper. It must be the state of the plan whose `controls`
    /// these are: a warm start cut after a bat has no such state (`None`).
    /// In JSON, `[x, y, phi, xd, yd, phid]`, as a request's `state`.
    #[serde(default, with = "state_as_array")]
    pub state: Option<DiskState>,
}

/// [`WarmStart::state`] in JSON as the six numbers of a request's state.
mod state_as_array {
    use super::DiskState;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(z: &Option<DiskState>, s: S) -> Result<S::Ok, S::Error> {
        z.map(|z| z.to_array()).serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<DiskState>, D::Error> {
        Ok(Option::<[f64; 6]>::deserialize(d)?.map(DiskState::from_array))
    }
}

impl WarmStart {
    /// The warm start that continues `plan`, `elapsed` s after the state it
    /// was made from.
    pub fn from_plan(plan: &Plan, elapsed: f64) -> Self {
        Self {
            controls: plan.controls.clone(),
            elapsed,
            objective: plan.objective,
            events: Vec::new(),
            final_phi: Some(plan.final_state.phi),
            state: None,
        }
    }

    /// This warm start, made from `state` (see [`Self::state`]).
    #[must_use]
    pub fn made_from(self, state: DiskState) -> Self {
        Self {
            state: Some(state),
            ..self
        }
    }

    /// The warm start that continues the hopper's `plan`, `elapsed` s after
    /// the state it was made from (its touchdowns as the events).
    pub fn from_hop_plan(plan: &hop::HopPlan, elapsed: f64) -> Self {
        Self {
            controls: plan.controls.clone(),
            elapsed,
            objective: plan.objective,
            events: plan.hops.iter().map(|h| h.time).collect(),
            final_phi: None,
            state: None,
        }
    }
}

/// Everything a plan needs. Build with [`PlanRequest::new`] and adjust.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanRequest {
    /// The disk's state now.
    pub state: DiskState,
    /// Where it should be after the last flight.
    pub goal: DiskState,
    /// Objective weights; `None` means the default for the number of bats
    /// (one-bat: (4, 4, 0, 0.5, 0.5, 0); more: (4, 4, 400, 0.5, 0.5, 0.5)).
    pub weights: Option<Weights>,
    /// Number of bats, 1..=MAX_BATS.
    pub bats: usize,
    /// The optimiser.
    pub method: Method,
    /// Model parameters.
    pub params: Params,
    /// Feasible region.
    pub limits: Limits,
    /// Previous solution, if any.
    pub warm: Option<WarmStart>,
    /// Most model evaluations (plain or with derivatives); `None`: unlimited.
    /// Kept to within about one optimiser iteration's evaluations: the seed
    /// trees share out what is left of it, evenly over their branches, before
    /// they grow (so a budget near what the search needs gives other seeds
    /// than none would).
    pub max_evaluations: Option<u64>,
    /// Search sizes.
    pub options: PlannerOptions,
}

impl PlanRequest {
    /// A request with the paper's parameters, default limits and weights.
    pub fn new(state: DiskState, goal: DiskState, bats: usize) -> Self {
        Self {
            state,
            goal,
            weights: None,
            bats,
            method: Method::Fast,
            params: Params::paper(),
            limits: Limits::default(),
            warm: None,
            max_evaluations: None,
            options: PlannerOptions::default(),
        }
    }

    /// The weights in force.
    pub fn effective_weights(&self) -> Weights {
        self.weights.unwrap_or(if self.bats == 1 {
            Weights::ONE_BAT
        } else {
            Weights::THREE_BAT
        })
    }
}

/// Why a plan could not be made at all.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PlanError {
    /// The state is not finite, or the disk is inside the batter.
    #[error("invalid state: {0}")]
    InvalidState(String),
    /// The goal is not finite.
    #[error("invalid goal: component {0} is not a finite number")]
    InvalidGoal(usize),
    /// Bats outside 1..=MAX_BATS.
    #[error("bats must be 1..={MAX_BATS}, got {0}")]
    InvalidBats(usize),
    /// Hops outside 1..=MAX_HOPS.
    #[error("hops must be 1..=6, got {0}")]
    InvalidHops(usize),
    /// Footholds that name no stone, or fewer footholds than hops.
    #[error("invalid footholds: {0}")]
    InvalidFootholds(String),
    /// A zero evaluation budget, or an options field of zero.
    #[error("empty budget: {0}")]
    EmptyBudget(&'static str),
    /// The warm start has the wrong shape or non-finite numbers.
    #[error("invalid warm start: {0}")]
    InvalidWarmStart(String),
    /// No feasible plan exists from this state: every candidate broke a limit.
    #[error("no feasible plan: {0}")]
    Infeasible(Infeasibility),
}

/// What stops every candidate plan, counted over the candidates tried.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Infeasibility {
    /// Candidates whose bat broke the batter-angle limit.
    pub theta: u64,
    /// ... the reach limit.
    pub reach: u64,
    /// ... the batter-velocity limit.
    pub theta_dot: u64,
    /// ... the minimum flight.
    pub min_flight: u64,
    /// Candidates where the disk was not approaching the batter.
    pub not_approaching: u64,
    /// Candidates where the disk was within R + h of the pivot.
    pub inside_batter: u64,
    /// Candidates whose path left the table less its margin.
    #[serde(default)]
    pub table: u64,
    /// The hopper's reasons (zero for the disk).
    #[serde(default)]
    pub hopper: hop::HopInfeasibility,
}

impl Infeasibility {
    /// Add another tally (a helper thread's starts) to this one.
    pub(crate) fn add(&mut self, o: &Self) {
        self.theta += o.theta;
        self.reach += o.reach;
        self.theta_dot += o.theta_dot;
        self.min_flight += o.min_flight;
        self.not_approaching += o.not_approaching;
        self.inside_batter += o.inside_batter;
        self.table += o.table;
        self.hopper.add(&o.hopper);
    }
    /// The limit that stopped the most candidates.
    pub fn dominant(&self) -> &'static str {
        let all = [
            (self.theta, "batter angle |theta| beyond its limit"),
            (self.reach, "contact beyond the batter's reach"),
            (self.not_approaching, "disk not approaching the batter"),
            (self.inside_batter, "disk within R + h of the pivot"),
            (self.theta_dot, "batter velocity out of range"),
            (self.min_flight, "flight shorter than the minimum"),
            (self.table, "the disk's path leaves the table"),
        ];
        all.iter()
            .max_by_key(|(n, _)| *n)
            .map_or("nothing tried", |(_, s)| s)
    }
    pub(crate) fn count_violation(&mut self, v: &Violation) {
        match v {
            Violation::Theta { .. } => self.theta += 1,
            Violation::Reach { .. } => self.reach += 1,
            Violation::ThetaDot { .. } => self.theta_dot += 1,
            Violation::MinFlight { .. } => self.min_flight += 1,
            Violation::Table { .. } => self.table += 1,
        }
    }
    pub(crate) fn count_error(&mut self, e: &ModelError) {
        match e {
            ModelError::NotApproaching { .. } => self.not_approaching += 1,
            ModelError::InsideBatter { .. } => self.inside_batter += 1,
            _ => {}
        }
    }
}

impl core::fmt::Display for Infeasibility {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let h = &self.hopper;
        if *h != hop::HopInfeasibility::default() {
            return write!(
                f,
                "{} (hopper candidates refused: foothold {}, no stone {}, edge {}, leg blocked {}, not compressing {}, no apex {}, min flight {}, slip {}, swing {})",
                h.dominant(),
                h.foothold,
                h.no_stone,
                h.edge,
                h.leg_blocked,
                h.not_compressing,
                h.no_apex,
                h.min_flight,
                h.slip,
                h.swing
            );
        }
        write!(
            f,
            "{} (candidates refused: theta {}, reach {}, not approaching {}, inside batter {}, theta_dot {}, min flight {}, table {})",
            self.dominant(),
            self.theta,
            self.reach,
            self.not_approaching,
            self.inside_batter,
            self.theta_dot,
            self.min_flight,
            self.table
        )
    }
}

/// Why the search stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Termination {
    /// g <= 1e-9.
    Exact,
    /// A local minimum (or a limit's boundary) where no step improves.
    Converged,
    /// The iteration cap was reached.
    MaxIterations,
    /// The evaluation budget ran out.
    Budget,
    /// The caller's stop closure said stop.
    Stopped,
}

/// How the warm start went.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WarmOutcome {
    /// No warm start was given.
    #[default]
    Cold,
    /// The warm start gave the plan.
    Hit,
    /// The warm start missed (worse than the previous plan, infeasible, or
    /// unusable because its first bat has passed): a cold search ran, and the
    /// better of the two was returned.
    MissFellBackCold,
}

/// A plan.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// (t1, w1, ..., tN, wN, tN+1): flight times s, batter velocities rad/s.
    pub controls: Vec<f64>,
    /// g(z_f, z_g).
    pub objective: f64,
    /// g <= 1e-9.
    pub exact: bool,
    /// Every limit holds.
    pub feasible: bool,
    /// The limits broken (empty when feasible).
    pub violations: Vec<Violation>,
    /// Each planned impact.
    pub impacts: Vec<Impact>,
    /// Predicted z_f.
    pub final_state: DiskState,
    /// Model evaluations spent (with derivatives counted as one each).
    pub evaluations: u64,
    /// Optimiser iterations of the start that gave the plan (over every
    /// stage, when it was set aside and resumed).
    pub iterations: u64,
    /// Why the search stopped.
    pub termination: Termination,
    /// How the warm start went.
    pub warm: WarmOutcome,
    /// The method used.
    pub method: Method,
    /// The weights used.
    pub weights: Weights,
}

/// Plan with no deadline. See [`plan_until`].
///
/// ```
/// use flatland_core::{plan::{plan, PlanRequest}, DiskState};
/// let z0 = DiskState::from_array([15.0, 60.0, 0.0, 0.0, 0.0, 0.0]);
/// let goal = DiskState::from_array([35.0, 35.0, 0.0, 0.0, 0.0, 0.0]);
/// let p = plan(&PlanRequest::new(z0, goal, 1)).unwrap();
/// assert!(p.feasible);
/// assert_eq!(p.controls.len(), 3);
/// ```
pub fn plan(req: &PlanRequest) -> Result<Plan, PlanError> {
    plan_until(req, &mut || false)
}

/// Plan, polling `stop` between iterations; when it returns true the best
/// plan so far is returned with [`Termination::Stopped`].
pub fn plan_until(req: &PlanRequest, stop: &mut dyn FnMut() -> bool) -> Result<Plan, PlanError> {
    plan_with(req, stop, &Pool::sequential())
}

/// [`plan_until`] with the cold search's starts run on `pool`'s helper
/// threads as well as the caller's. The plan is the same as with one
/// thread, bit for bit, with the same evaluations, whatever the threads'
/// timing; only `stop` (a deadline) makes it depend on time, as it does on
/// one thread. A request with `max_evaluations` runs on the caller's thread
/// alone, because a shared budget would be spent in an order that depends
/// on timing.
pub fn plan_with(
    req: &PlanRequest,
    stop: &mut dyn FnMut() -> bool,
    pool: &Pool,
) -> Result<Plan, PlanError> {
    plan_falling_back(req, stop, pool, search::Fallback::Cold)
}

/// The warm search of [`plan_with`] alone: `Ok(Some(plan))` when the
/// request's warm start hits, and then the plan is the one [`plan_with`]
/// returns for the request, bit for bit (a hit returns before any cold
/// search, so nothing else could change it); `Ok(None)` when the request
/// has no warm start or it misses, and no cold search runs. Its cost is
/// bounded by one local search of `max_iterations` (the repair of an
/// infeasible seed included) and, for two bats and more when that search
/// misses, the state's and the goal's continuations, 100 iterations each
/// (see `problem::continue_state`), whatever the goal: a service may answer warm
/// hits on a thread that must not block for long, and hand the misses to
/// its workers. An invalid request is the same error as [`plan_with`]'s.
pub fn plan_warm_hit(
    req: &PlanRequest,
    stop: &mut dyn FnMut() -> bool,
) -> Result<Option<Plan>, PlanError> {
    search::warm_hit(
        req.warm.is_some(),
        || plan_falling_back(req, stop, &Pool::sequential(), search::Fallback::Nothing),
        |p| p.warm,
    )
}

fn plan_falling_back(
    req: &PlanRequest,
    stop: &mut dyn FnMut() -> bool,
    pool: &Pool,
    fallback: search::Fallback,
) -> Result<Plan, PlanError> {
    validate(req)?;
    match req.bats {
        1 => problem::solve::<1, 3, 14>(req, stop, pool, fallback),
        2 => problem::solve::<2, 5, 21>(req, stop, pool, fallback),
        3 => problem::solve::<3, 7, 28>(req, stop, pool, fallback),
        4 => problem::solve::<4, 9, 35>(req, stop, pool, fallback),
        n => Err(PlanError::InvalidBats(n)),
    }
}

/// Plan a few built-in requests on `pool` and drop the plans: a planning
/// thread may call it once, before its first real request, so that request
/// does not pay for the first touch of the planner's code and memory by the
/// thread and its helpers (`examples/first_plan.rs` measures it; the
/// docs/service.md's "How the server works" says why `flatland serve`'s workers no
/// longer call it). Returns how many of the plans were made (all of them:
/// the requests are valid).
///
/// The requests: Figure 9 (three bats, cold), a one-bat drop cold and then
/// warm 1 ms on (the rig loop's replan), and a three-hop hopper plan.
pub fn warm_up(pool: &Pool) -> usize {
    let mut made = 0;
    made += usize::from(plan_with(&benchset::figure9(), &mut || false, pool).is_ok());
    if let Some(one) = benchset::drops(1, 1).first() {
        if let Ok(p) = plan_with(one, &mut || false, pool) {
            made += 1;
            let mut next = one.clone();
            next.state = crate::model::flight(&next.params, &next.state, 0.001);
            next.warm = Some(WarmStart::from_plan(&p, 0.001));
            made += usize::from(plan_with(&next, &mut || false, pool).is_ok());
        }
    }
    if let Some(hop) = benchset::hop_flat(1, 3, 1).first() {
        made += usize::from(hop::plan_hops_with(&hop.request, &mut || false, pool).is_ok());
    }
    made
}

fn validate(req: &PlanRequest) -> Result<(), PlanError> {
    if !(1..=MAX_BATS).contains(&req.bats) {
        return Err(PlanError::InvalidBats(req.bats));
    }
    const NAMES: [&str; 6] = ["x", "y", "phi", "xd", "yd", "phid"];
    for (i, v) in req.state.to_array().iter().enumerate() {
        if !v.is_finite() {
            return Err(PlanError::InvalidState(format!(
                "{} is not a finite number",
                NAMES[i]
            )));
        }
    }
    let d = req.state.x.hypot(req.state.y);
    if d <= req.params.standoff() {
        return Err(PlanError::InvalidState(format!(
            "the disk centre is {d:.4} cm from the pivot, within R + h = {} cm (inside the batter)",
            req.params.standoff()
        )));
    }
    if let Some(i) = req.goal.to_array().iter().position(|v| !v.is_finite()) {
        return Err(PlanError::InvalidGoal(i));
    }
    if req.max_evaluations == Some(0) {
        return Err(PlanError::EmptyBudget("max_evaluations is 0"));
    }
    let o = &req.options;
    if o.fast_starts == 0
        || o.max_iterations == 0
        || o.paper_max_iterations == 0
        || o.paper_starts_one == 0
        || o.paper_starts_multi == 0
    {
        return Err(PlanError::EmptyBudget(
            "fast_starts and max_iterations must be >= 1",
        ));
    }
    if o.fast_times_one == 0
        || o.fast_rates_one == 0
        || o.fast_times_multi == 0
        || o.fast_rates_multi == 0
    {
        return Err(PlanError::EmptyBudget("fast seed counts must be >= 1"));
    }
    if o.paper_grid_times < 2 || o.paper_grid_rates < 2 {
        return Err(PlanError::EmptyBudget("paper grid sizes must be >= 2"));
    }
    if let Some(w) = &req.warm {
        search::check_warm(w, 2 * req.bats + 1, &format!("{}-bat plan", req.bats))?;
    }
    Ok(())
}
