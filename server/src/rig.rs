//! The per-rig planning loop (paper section 4.5, across the network).
//!
//! The server subscribes to `<prefix>/rig/*/estimate`. Each rig gets a
//! thread of its own and a one-deep "latest estimate" slot: when planning
//! lags, older estimates are overwritten, never queued, so the loop always
//! plans from the newest state, and a flood of plan queries (which run on
//! the query workers) cannot delay it. Each estimate carries the rig's goal,
//! so a restarted or second planner plans from the estimate alone.
//!
//! [`RigPlanner::step`] is the loop's pure logic:
//! - JUGGLE: a one-bat to the apex (goal.x, goal.y), warm from the plan for
//!   the same flight (section 4.5).
//! - REACH: a three-bat to the full goal, replanned warm on every estimate;
//!   after each bat, the bats left (two, then one) to the same goal, warm
//!   from the three-bat's remaining controls; when the best plan's
//!   objective grows past `reach_replan` a fresh three-bat is planned from
//!   the current state. After the third bat the next three-bat starts, so
//!   the disk keeps coming back through the goal until the goal changes;
//!   while no three-bat is found the rig juggles at (goal.x, goal.y).
//!
//!   This departs from section 4.5, which tracks the three-bat's
//!   intermediate states with one-bat subgoals. We tried that first: a
//!   one-bat has three controls and cannot hold an intermediate state's
//!   orientation (weight 400), so with camera noise its objective swings
//!   past any replanning threshold and the loop hops between unrelated
//!   three-bats. Replanning the remaining bats to the goal itself (a
//!   shrinking horizon) keeps the same plan, warm, and optimises what the
//!   user asked for.
//! - Commitment (decided here; the paper is silent): within the minimum
//!   flight time before a planned bat the batter is committed (the planner
//!   could not honour the minimum flight of a new plan anyway), so the loop
//!   re-sends the committed plan, answering the new estimate, instead of
//!   replanning. It replans once the estimate shows the bat, or
//!   `miss_window` after the bat's time if it never came.
//! - RALLY (two batters on one table; the paper names the goal, not the
//!   method): the rig owns the disk while the apex of the disk's current
//!   flight is nearer its pivot than the partner's
//!   (`flatland_core::table::owner`, from the estimate alone, so the two
//!   rigs and their bridges agree without talking). Owning it, the loop
//!   receives: one-bats to the rig's reception point (goal.x, goal.y, its
//!   own frame) until the disk's current flight peaks there (within
//!   `rally_settle_cm` and `rally_settle_speed`); then, if the partner is
//!   ready (its estimates arrive, less than `partner_timeout` old, with a
//!   RALLY goal), it passes: a one-bat whose next apex is the goal's
//!   pass_to, mapped into the rig's frame, with the horizontal speed there
//!   free (`Weights::PASS`). A pass straight from a fast arrival needs
//!   batter angles past the limits (measured in `plan::rally`), hence the
//!   two touches. Without a ready partner the rig keeps juggling at its
//!   reception point, and passes once the partner is back. Not owning the
//!   disk, the loop plans nothing (its bridge parks the batter). A pass
//!   that falls short (its flight peaks nearer the passer's pivot) is still
//!   the passer's by the same rule, so the passer receives it again and
//!   passes once it has settled: no rescue of its own is needed.
//!
//! One planner per rig ([`serves`]): every planner with the loop enabled
//! hears every estimate, but plans only for the rigs it holds. The bridge
//! names in each estimate the planner whose plan it applied last (the
//! incumbent) and whether it has held for want of its plans since. While
//! the incumbent works (not silent, and its liveliness token not seen to
//! go), it alone plans; otherwise the rig goes to the first live planner
//! in the rig's rendezvous order ([`proto::route`]), the old incumbent
//! excluded. So a second planner never takes a rig from a working one,
//! and takes it from a dead one at the next estimate (kill -9: its token
//! goes with its link, within milliseconds on a LAN) or from a silent one
//! once the bridge's watchdog says so, even with no link to it. Two planners answer the same
//! estimate only before the bridge's first plan, when they see different
//! live sets; the bridge applies the first and refuses the other (not
//! newer), and from then on the estimates name the one.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use flatland_core::plan::{Method, Plan as CorePlan, PlanRequest, Pool, WarmStart, plan_with};
use flatland_core::table::owner;
use flatland_core::{DiskState, Limits, LimitsSpec, Params, Weights, flight};
use flatland_proto::rig::{ValidEstimate, decode_estimate};
use flatland_proto::{self as proto, PlanContext, RigMode, RigPlan};
use prost::Message;
use zenoh::qos::CongestionControl;
use zenoh::{Session, Wait};

/// Tuning of the per-rig loop (TOML table `[server.rig]`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RigLoopConfig {
    /// Serve rigs at all.
    pub enabled: bool,
    /// Planning time per estimate, ms (the camera's period is 16.7).
    pub budget_ms: u64,
    /// Time for a three-bat search, ms.
    pub three_bat_budget_ms: u64,
    /// Accept a three-bat for REACH when its objective is at most this.
    pub reach_accept: f64,
    /// Replan the three-bat when a tracking one-bat's objective exceeds this.
    pub reach_replan: f64,
    /// After a bat, the estimate settles this long before a poor plan
    /// counts against the three-bat, s.
    pub reach_settle: f64,
    /// Commit to a bat this long (plus the minimum flight) before it, s.
    pub commit_margin: f64,
    /// A committed bat not seen this long after its time counts as missed, s.
    pub miss_window: f64,
    /// RALLY: pass once the disk's flight peaks this near the reception
    /// point, cm...
    pub rally_settle_cm: f64,
    /// ...and this slow there, cm/s.
    pub rally_settle_speed: f64,
    /// RALLY: the partner is ready while its last estimate is younger than
    /// this, s.
    pub partner_timeout: f64,
    /// Every planned flight stays this far inside the table that the rig's
    /// estimates name (`Estimate.table`, seen through `Estimate.pose`), cm.
    pub table_margin: f64,
}

impl Default for RigLoopConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            budget_ms: 8,
            three_bat_budget_ms: 40,
            reach_accept: 1e-4,
            reach_replan: 20.0,
            reach_settle: 0.3,
            commit_margin: 0.03,
            miss_window: 0.1,
            rally_settle_cm: 2.0,
            rally_settle_speed: 5.0,
            partner_timeout: 0.25,
            table_margin: LimitsSpec::default().table_margin,
        }
    }
}

/// A plan the rig is committed to.
#[derive(Debug, Clone)]
struct Committed {
    plan: proto::Plan,
    first_bat: f64,
    bats_at: u64,
    reach_bats_left: u32,
}

/// The last one-bat, to warm the next.
#[derive(Debug, Clone)]
struct Warm {
    /// The plan's warm start (its controls, objective and final
    /// orientation), its `elapsed` set when it is used.
    start: WarmStart,
    stamp: f64,
    bats_at: u64,
    subgoal: [u64; 6],
}

/// A three-bat being tracked.
#[derive(Debug, Clone)]
struct Reach {
    /// Bats registered when the three-bat started.
    start_bats: u64,
}

/// What one estimate led to.
#[derive(Debug, Clone, PartialEq)]
pub enum Step {
    /// Nothing to plan (STOP, no goal).
    Idle,
    /// A new plan.
    Planned(RigPlan),
    /// The committed plan, re-sent for this estimate.
    Committed(RigPlan),
    /// No feasible plan from this estimate.
    Failed(String),
}

/// One rig's planning state.
#[derive(Debug)]
pub struct RigPlanner {
    cfg: RigLoopConfig,
    rig: String,
    planner_id: String,
    params: Params,
    limits: Limits,
    goal_key: Option<(u64, i32, [u64; 6])>,
    committed: Option<Committed>,
    warm: Option<Warm>,
    reach: Option<Reach>,
    reach_done: bool,
    /// When the last bat was due (the committed plan's first bat), s.
    last_bat: Option<f64>,
    /// The bridge run the state belongs to.
    epoch: Option<u64>,
    sequence: u64,
    /// RALLY: the partner is ready to receive (set by the loop).
    partner_ready: bool,
    /// RALLY: the bat count of the flight a pass was decided on.
    passing: Option<u64>,
    /// Helper threads for cold plans (none unless [`Self::with_helpers`]).
    pool: Pool,
}

fn bits(z: &DiskState) -> [u64; 6] {
    z.to_array().map(f64::to_bits)
}

impl RigPlanner {
    /// A planner for `rig` with the paper's model and default limits.
    pub fn new(cfg: RigLoopConfig, rig: &str, planner_id: &str) -> Self {
        Self {
            cfg,
            rig: rig.into(),
            planner_id: planner_id.into(),
            params: Params::paper(),
            limits: Limits::default(),
            goal_key: None,
            committed: None,
            warm: None,
            reach: None,
            reach_done: false,
            last_bat: None,
            epoch: None,
            sequence: 0,
            partner_ready: false,
            passing: None,
            pool: Pool::sequential(),
        }
    }

    /// Run cold plans' starts on `helpers` threads besides the caller's,
    /// made now by the calling thread (so at its priority). The plans are
    /// the same, sooner; where the threads cannot be made, it plans alone.
    pub fn with_helpers(mut self, helpers: usize) -> Self {
        self.pool = Pool::new(helpers).unwrap_or_else(|e| {
            tracing::warn!(rig = %self.rig, "cannot start helper threads ({e}); planning alone");
            Pool::sequential()
        });
        self
    }

    /// RALLY: whether the partner is ready to receive (its estimates
    /// arrive, with a RALLY goal).
    pub fn set_partner_ready(&mut self, ready: bool) {
        self.partner_ready = ready;
    }

    /// Forget everything of the rig's past (goal, committed plan, warm
    /// starts): the rig comes back after another planner held it.
    pub fn forget(&mut self) {
        self.reset();
        self.goal_key = None;
        self.epoch = None;
    }

    fn reset(&mut self) {
        self.committed = None;
        self.warm = None;
        self.reach = None;
        self.reach_done = false;
        self.passing = None;
    }

    /// Plan for one estimate.
    pub fn step(&mut self, est: &ValidEstimate) -> Step {
        let g = &est.goal;
        if !matches!(g.mode, RigMode::Juggle | RigMode::Reach | RigMode::Rally) {
            self.reset();
            self.goal_key = None;
            return Step::Idle;
        }
        let key = (g.sequence, g.mode as i32, bits(&g.goal));
        if self.epoch != Some(est.bridge_epoch) {
            // A restarted bridge: its clock and counters began again.
            self.epoch = Some(est.bridge_epoch);
            self.goal_key = None;
        }
        if self.goal_key != Some(key) {
            self.reset();
            self.goal_key = Some(key);
        }
        // The rig's table, in its batter's frame, bounds every plan.
        let mut spec = self.limits.spec();
        spec.table = est.pose.bounds_to_batter(&est.table);
        spec.table_margin = self.cfg.table_margin;
        if spec != self.limits.spec() {
            match spec.validate() {
                Ok(l) => self.limits = l,
                Err(e) => return Step::Failed(format!("the rig's table: {e}")),
            }
        }
        if let Some(c) = &self.committed {
            let lead = self.limits.spec().min_flight + self.cfg.commit_margin;
            if est.bats == c.bats_at {
                if est.stamp >= c.first_bat + self.cfg.miss_window {
                    tracing::debug!(rig = %self.rig, "committed bat not seen: replanning");
                    self.committed = None;
                    self.warm = None;
                } else if est.stamp > c.first_bat - lead {
                    let (plan, left) = (c.plan.clone(), c.reach_bats_left);
                    return Step::Committed(self.wrap(plan, est, left));
                }
            } else {
                self.last_bat = Some(c.first_bat);
                self.committed = None;
            }
        }
        let mode = g.mode;
        if mode == RigMode::Rally {
            return self.rally(est);
        }
        let weights_for = |default: Weights| g.weights.unwrap_or(default);
        if mode == RigMode::Reach && !self.reach_done {
            if self.reach.is_none() {
                if let Some(step) = self.plan_reach(est) {
                    return step;
                }
            }
            if let Some(r) = self.reach.clone() {
                let k = est.bats.saturating_sub(r.start_bats) as usize;
                if k >= 3 {
                    // The disk has passed the goal; the next three-bat
                    // brings it back, so REACH keeps holding the goal.
                    tracing::info!(rig = %self.rig, "three-bat done: planning the next");
                    self.reach = None;
                    if let Some(step) = self.plan_reach(est) {
                        return step;
                    }
                } else {
                    match self.reach_stage(est, &r, 3 - k) {
                        Ok(step) => return step,
                        Err(why) => {
                            tracing::info!(rig = %self.rig, "off the three-bat ({why}): replanning it");
                            self.reach = None;
                        }
                    }
                }
            }
        }
        let apex = DiskState {
            x: g.goal.x,
            y: g.goal.y,
            ..DiskState::default()
        };
        match self.one_bat(est, apex, weights_for(Weights::ONE_BAT), 0) {
            Ok((step, _)) => step,
            Err(e) => Step::Failed(e),
        }
    }

    /// RALLY (see the module's docs): nothing while the partner owns the
    /// disk; else a receive or a pass.
    fn rally(&mut self, est: &ValidEstimate) -> Step {
        let g = &est.goal;
        let Some(r) = &g.rally else {
            return Step::Failed("rally goal without a partner".into());
        };
        let on_table = est.pose.to_table(&est.state);
        if owner(&self.params, &on_table, &est.pose, &r.partner_pose) != 0 {
            self.committed = None;
            self.warm = None;
            self.passing = None;
            return Step::Idle;
        }
        // The apex of the flight the disk is on (the coming one when it
        // rises, the one it passed when it falls).
        let z = &est.state;
        let apex = flight(&self.params, z, z.yd / -self.params.gravity());
        let settled = (apex.x - g.goal.x).hypot(apex.y - g.goal.y) <= self.cfg.rally_settle_cm
            && apex.xd.abs() <= self.cfg.rally_settle_speed;
        if self.passing.is_some_and(|b| b != est.bats) {
            self.passing = None;
        }
        if settled && self.partner_ready && self.passing.is_none() {
            self.passing = Some(est.bats);
        }
        if !self.partner_ready {
            self.passing = None;
        }
        let (x, y, weights) = if self.passing.is_some() {
            let (x, y) = est.pose.point_to_batter(r.pass_to);
            (x, y, Weights::PASS)
        } else {
            (g.goal.x, g.goal.y, g.weights.unwrap_or(Weights::ONE_BAT))
        };
        let apex_goal = DiskState {
            x,
            y,
            ..DiskState::default()
        };
        match self.one_bat(est, apex_goal, weights, 0) {
            Ok((step, _)) => step,
            Err(e) => Step::Failed(e),
        }
    }

    /// Try a three-bat to the goal; on success track it and send it.
    fn plan_reach(&mut self, est: &ValidEstimate) -> Option<Step> {
        let mut req = PlanRequest::new(est.state, est.goal.goal, 3);
        req.weights = Some(est.goal.weights.unwrap_or(Weights::THREE_BAT));
        req.params = self.params;
        req.limits = self.limits;
        req.method = Method::Fast;
        let (plan, solve_us, late) = timed(&req, self.cfg.three_bat_budget_ms, &self.pool);
        let plan = plan
            .ok()
            .filter(|p| p.feasible && p.objective <= self.cfg.reach_accept)?;
        tracing::info!(rig = %self.rig, objective = plan.objective, solve_us, state = ?est.state.to_array(), controls = ?plan.controls, "three-bat planned");
        self.reach = Some(Reach {
            start_bats: est.bats,
        });
        self.warm = Some(Warm {
            start: WarmStart::from_plan(&plan, 0.0).made_from(est.state),
            stamp: est.stamp,
            bats_at: est.bats,
            subgoal: bits(&est.goal.goal),
        });
        Some(self.publishable(&plan, &req, est, solve_us, late, 3))
    }

    /// The `n` bats left of the three-bat, warm: from this stage's last
    /// plan, or at a new stage from the previous stage's plan less the bat
    /// just made, timed from that bat.
    fn reach_stage(&mut self, est: &ValidEstimate, _r: &Reach, n: usize) -> Result<Step, String> {
        let g = &est.goal;
        let mut req = PlanRequest::new(est.state, g.goal, n);
        req.weights = Some(g.weights.unwrap_or(Weights::THREE_BAT));
        req.params = self.params;
        req.limits = self.limits;
        let sg = bits(&g.goal);
        req.warm = self
            .warm
            .as_ref()
            .and_then(|w| {
                if w.subgoal != sg {
                    return None;
                }
                let len = w.start.controls.len();
                if w.bats_at == est.bats && len == 2 * n + 1 {
                    Some(WarmStart {
                        elapsed: est.stamp - w.stamp,
                        ..w.start.clone()
                    })
                } else if len == 2 * n + 3 {
                    // The rest of the plan after its first bat: the same
                    // final state, so the same final orientation.
                    let at = self.last_bat?;
                    Some(WarmStart {
                        controls: w.start.controls[2..].to_vec(),
                        elapsed: est.stamp - at,
                        objective: w.start.objective.max(1e-6),
                        // Not the state these controls were made from.
                        state: None,
                        ..w.start.clone()
                    })
                } else {
                    None
                }
            })
            .filter(|w| w.elapsed >= 0.0);
        // The full three-bat can be exact: give its warm miss the time of a
        // cold search, and hold it to the acceptance of a new three-bat.
        let (budget, bar) = if n == 3 {
            (self.cfg.three_bat_budget_ms, self.cfg.reach_accept)
        } else {
            (self.cfg.budget_ms, self.cfg.reach_replan)
        };
        let (plan, solve_us, late) = timed(&req, budget, &self.pool);
        let plan = plan.map_err(|e| e.to_string())?;
        // Right after a bat the estimate is still settling (the impact's
        // uncertainty): judge the plan only once it has.
        let settling = self
            .last_bat
            .is_some_and(|t| est.stamp - t < self.cfg.reach_settle);
        if !plan.feasible || (plan.objective > bar && !settling) {
            return Err(format!("best {n}-bat objective {:.3e}", plan.objective));
        }
        self.warm = Some(Warm {
            start: WarmStart::from_plan(&plan, 0.0).made_from(est.state),
            stamp: est.stamp,
            bats_at: est.bats,
            subgoal: sg,
        });
        Ok(self.publishable(&plan, &req, est, solve_us, late, n as u32))
    }

    fn one_bat(
        &mut self,
        est: &ValidEstimate,
        subgoal: DiskState,
        weights: Weights,
        reach_left: u32,
    ) -> Result<(Step, f64), String> {
        let mut req = PlanRequest::new(est.state, subgoal, 1);
        req.weights = Some(weights);
        req.params = self.params;
        req.limits = self.limits;
        let sg = bits(&subgoal);
        if let Some(w) = &self.warm {
            let elapsed = est.stamp - w.stamp;
            if w.bats_at == est.bats && w.subgoal == sg && elapsed >= 0.0 {
                req.warm = Some(WarmStart {
                    elapsed,
                    ..w.start.clone()
                });
            }
        }
        let (plan, solve_us, late) = timed(&req, self.cfg.budget_ms, &self.pool);
        let plan = plan.map_err(|e| e.to_string())?;
        if !plan.feasible {
            return Err("no feasible one-bat".into());
        }
        self.warm = Some(Warm {
            start: WarmStart::from_plan(&plan, 0.0).made_from(est.state),
            stamp: est.stamp,
            bats_at: est.bats,
            subgoal: sg,
        });
        let objective = plan.objective;
        Ok((
            self.publishable(&plan, &req, est, solve_us, late, reach_left),
            objective,
        ))
    }

    fn publishable(
        &mut self,
        plan: &CorePlan,
        req: &PlanRequest,
        est: &ValidEstimate,
        solve_us: f64,
        late: bool,
        reach_left: u32,
    ) -> Step {
        let ctx = PlanContext {
            request_id: est.sequence,
            stream_id: self.rig.clone(),
            state_stamp: est.stamp,
            solve_us,
            planner_id: self.planner_id.clone(),
            hit_deadline: late,
        };
        let wire = proto::plan_to_wire(plan, req, &ctx);
        self.committed = Some(Committed {
            plan: wire.clone(),
            first_bat: est.stamp + plan.impacts[0].time,
            bats_at: est.bats,
            reach_bats_left: reach_left,
        });
        Step::Planned(self.wrap(wire, est, reach_left))
    }

    fn wrap(&mut self, plan: proto::Plan, est: &ValidEstimate, reach_left: u32) -> RigPlan {
        self.sequence += 1;
        let mode = if est.goal.mode == RigMode::Reach && !self.reach_done && reach_left > 0 {
            RigMode::Reach
        } else if est.goal.mode == RigMode::Rally {
            RigMode::Rally
        } else {
            RigMode::Juggle
        };
        RigPlan {
            sequence: self.sequence,
            plan: Some(plan),
            estimate_sequence: est.sequence,
            goal_sequence: est.goal.sequence,
            mode: mode as i32,
            reach_bats_left: if mode == RigMode::Reach {
                reach_left
            } else {
                0
            },
            bridge_epoch: est.bridge_epoch,
            pass: mode == RigMode::Rally && self.passing.is_some(),
        }
    }
}

fn timed(
    req: &PlanRequest,
    budget_ms: u64,
    pool: &Pool,
) -> (Result<CorePlan, flatland_core::plan::PlanError>, f64, bool) {
    let start = Instant::now();
    let stop_at = start + Duration::from_millis(budget_ms);
    let mut late = false;
    let mut stop = || {
        let l = Instant::now() >= stop_at;
        late |= l;
        l
    };
    let r = plan_with(req, &mut stop, pool);
    (r, start.elapsed().as_secs_f64() * 1e6, late)
}

/// The newest estimate of one rig, overwritten when planning lags.
#[derive(Default)]
struct Slot {
    latest: Mutex<Option<ValidEstimate>>,
    ready: Condvar,
    /// The rig came back to this planner after another held it: plan from
    /// scratch (no committed plan or warm start from before).
    fresh: AtomicBool,
}

/// The planners this one sees: live ones (their liveliness tokens) and
/// those whose tokens it saw go.
#[derive(Debug, Default, Clone)]
pub struct PlannerView {
    /// Tokens visible now.
    pub live: std::collections::BTreeSet<String>,
    /// Tokens seen to go (and not back since).
    pub departed: std::collections::BTreeSet<String>,
}

/// Whether planner `me` plans for the rig of `est`, seeing `view` (see the
/// module docs). The incumbent keeps the rig unless the bridge says it is
/// silent or its token was seen to go: a planner that never saw the
/// incumbent's token (no link to it) does not take a working rig.
pub fn serves(me: &str, rig: &str, est: &ValidEstimate, view: &PlannerView) -> bool {
    let inc = est.planner_id.as_str();
    let gone = inc.is_empty() || est.planner_silent || (inc != me && view.departed.contains(inc));
    if !gone {
        return inc == me;
    }
    let key = format!("rig/{rig}");
    let others = view.live.iter().map(String::as_str).filter(|p| *p != me);
    let mut order = proto::route::rank(&key, others.chain(std::iter::once(me)));
    if !inc.is_empty() && order.len() > 1 {
        order.retain(|p| *p != inc);
    }
    order.first() == Some(&me)
}

/// Rigs held, with when each was last planned for.
type Served = Arc<Mutex<HashMap<String, Instant>>>;

/// A rig not planned for in this long is not listed as held.
const HELD_FOR: Duration = Duration::from_millis(500);

/// When each rig's last estimate arrived, and the mode of its goal: what
/// a RALLY loop knows of its partner.
type Seen = Arc<Mutex<HashMap<String, (Instant, RigMode)>>>;

/// The running per-rig loops.
pub(crate) struct RigLoops {
    subscriber: zenoh::pubsub::Subscriber<()>,
    planners: zenoh::pubsub::Subscriber<()>,
    stop: Arc<AtomicBool>,
    threads: Arc<Mutex<Vec<std::thread::JoinHandle<()>>>>,
    served: Served,
}

impl RigLoops {
    /// Subscribe to every rig's estimates under `prefix`.
    pub(crate) async fn start(
        session: &Session,
        prefix: &str,
        planner_id: &str,
        cfg: RigLoopConfig,
        helpers: usize,
    ) -> Result<Self, zenoh::Error> {
        let stop = Arc::new(AtomicBool::new(false));
        let threads = Arc::new(Mutex::new(Vec::new()));
        let slots: Arc<Mutex<HashMap<String, Arc<Slot>>>> = Arc::default();
        let seen: Seen = Arc::default();
        let served: Served = Arc::default();
        let live: Arc<Mutex<PlannerView>> = Arc::default();
        let live_w = Arc::clone(&live);
        let planners = session
            .liveliness()
            .declare_subscriber(format!("{prefix}/planner/alive/*"))
            .history(true)
            .callback(move |s| {
                let id = s.key_expr().as_str().rsplit('/').next().unwrap_or_default();
                if let Ok(mut v) = live_w.lock() {
                    if s.kind() == zenoh::sample::SampleKind::Put {
                        v.live.insert(id.to_string());
                        v.departed.remove(id);
                    } else {
                        tracing::info!(planner = id, "a planner left");
                        v.live.remove(id);
                        v.departed.insert(id.to_string());
                    }
                }
            })
            .await?;
        let served_w = Arc::clone(&served);
        let (s2, stop2, t2, p2, id2) = (
            session.clone(),
            Arc::clone(&stop),
            Arc::clone(&threads),
            prefix.to_string(),
            planner_id.to_string(),
        );
        let subscriber = session
            .declare_subscriber(format!("{prefix}/rig/*/estimate"))
            .callback(move |sample| {
                let key = sample.key_expr().as_str();
                let Some(rig) = key
                    .strip_prefix(&format!("{p2}/rig/"))
                    .and_then(|r| r.strip_suffix("/estimate"))
                else {
                    return;
                };
                let est = match decode_estimate(&sample.payload().to_bytes()) {
                    Ok(e) => e,
                    Err(e) => {
                        tracing::debug!(rig, "bad estimate: {e}");
                        return;
                    }
                };
                if let Ok(mut m) = seen.lock() {
                    m.insert(rig.to_string(), (Instant::now(), est.goal.mode));
                }
                let mine = live.lock().is_ok_and(|l| serves(&id2, rig, &est, &l));
                let Ok(mut held) = served_w.lock() else { return };
                let was = held.get(rig).is_some_and(|t| t.elapsed() < HELD_FOR);
                if !mine {
                    if was {
                        tracing::info!(rig, incumbent = %est.planner_id, "the rig is another planner's: leaving it");
                        held.remove(rig);
                    }
                    return;
                }
                held.insert(rig.to_string(), Instant::now());
                drop(held);
                if !was {
                    tracing::info!(rig, incumbent = %est.planner_id, silent = est.planner_silent, "planning for the rig");
                }
                let Ok(mut map) = slots.lock() else { return };
                let slot = map.entry(rig.to_string()).or_insert_with(|| {
                    let slot = Arc::new(Slot::default());
                    let (s, st, sl, cfg, sn) = (
                        s2.clone(),
                        Arc::clone(&stop2),
                        Arc::clone(&slot),
                        cfg.clone(),
                        Arc::clone(&seen),
                    );
                    let (rig, prefix, id) = (rig.to_string(), p2.clone(), id2.clone());
                    match std::thread::Builder::new()
                        .name(format!("flatland-rig-{rig}"))
                        .spawn(move || {
                            rig_thread(&s, &prefix, &rig, &id, (cfg, helpers), (&sl, &sn), &st);
                        }) {
                        Ok(h) => {
                            if let Ok(mut t) = t2.lock() {
                                t.push(h);
                            }
                        }
                        Err(e) => tracing::error!("cannot start a rig thread: {e}"),
                    }
                    slot
                });
                // Another planner held the rig since: what this one knew
                // of it is stale. (Back after its own silence, a network
                // outage, it keeps its committed plan and warm start.)
                if !was && est.planner_id != id2 {
                    slot.fresh.store(true, Ordering::Relaxed);
                }
                if let Ok(mut l) = slot.latest.lock() {
                    // Newer estimates only (a reordered one is dropped).
                    if l.as_ref()
                        .is_none_or(|o| est.sequence > o.sequence || est.sequence < 2)
                    {
                        *l = Some(est);
                        slot.ready.notify_one();
                    }
                }
            })
            .await?;
        Ok(Self {
            subscriber,
            planners,
            stop,
            threads,
            served,
        })
    }

    /// The rigs this planner holds now (planned for in the last 0.5 s).
    pub(crate) fn served(&self) -> impl Fn() -> Vec<String> + Send + 'static {
        let served = Arc::clone(&self.served);
        move || {
            served.lock().map_or_else(
                |_| Vec::new(),
                |m| {
                    let mut v: Vec<String> = m
                        .iter()
                        .filter(|(_, t)| t.elapsed() < HELD_FOR)
                        .map(|(r, _)| r.clone())
                        .collect();
                    v.sort();
                    v
                },
            )
        }
    }

    /// Stop every rig thread.
    pub(crate) async fn stop(self) {
        self.stop.store(true, Ordering::Relaxed);
        let _ = self.subscriber.undeclare().await;
        let _ = self.planners.undeclare().await;
        let threads = std::mem::take(&mut *self.threads.lock().unwrap_or_else(|e| e.into_inner()));
        let _ = tokio::task::spawn_blocking(move || {
            for t in threads {
                let _ = t.join();
            }
        })
        .await;
    }
}

fn rig_thread(
    session: &Session,
    prefix: &str,
    rig: &str,
    planner_id: &str,
    (cfg, helpers): (RigLoopConfig, usize),
    (slot, seen): (&Slot, &Seen),
    stop: &AtomicBool,
) {
    let key = format!("{prefix}/rig/{rig}/plan");
    let partner_timeout = Duration::from_secs_f64(cfg.partner_timeout.max(0.0));
    let publisher = match session
        .declare_publisher(key.clone())
        .congestion_control(CongestionControl::Drop)
        .express(true)
        .wait()
    {
        Ok(p) => p,
        Err(e) => {
            tracing::error!(%key, "cannot publish plans: {e}");
            return;
        }
    };
    tracing::info!(rig, %key, "rig loop started");
    let mut planner = RigPlanner::new(cfg, rig, planner_id).with_helpers(helpers);
    let mut failures = 0u64;
    while !stop.load(Ordering::Relaxed) {
        let est = {
            let Ok(mut l) = slot.latest.lock() else {
                return;
            };
            if l.is_none() {
                l = match slot.ready.wait_timeout(l, Duration::from_millis(100)) {
                    Ok((l, _)) => l,
                    Err(_) => return,
                };
            }
            l.take()
        };
        let Some(est) = est else { continue };
        if slot.fresh.swap(false, Ordering::Relaxed) {
            planner.forget();
        }
        if let Some(r) = &est.goal.rally {
            let ready = seen.lock().is_ok_and(|m| {
                m.get(&r.partner).is_some_and(|(at, mode)| {
                    at.elapsed() < partner_timeout && *mode == RigMode::Rally
                })
            });
            planner.set_partner_ready(ready);
        }
        match planner.step(&est) {
            Step::Planned(p) | Step::Committed(p) => {
                if let Err(e) = publisher.put(p.encode_to_vec()).wait() {
                    tracing::warn!(rig, "cannot publish a plan: {e}");
                }
            }
            Step::Failed(why) => {
                failures += 1;
                tracing::debug!(rig, failures, "no plan: {why}");
            }
            Step::Idle => {}
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use flatland_core::flight;
    use flatland_proto::RigGoal;
    use flatland_proto::rig::validate_goal;

    fn estimate(
        sequence: u64,
        stamp: f64,
        z: DiskState,
        mode: RigMode,
        bats: u64,
    ) -> ValidEstimate {
        let goal = RigGoal {
            sequence: 1,
            mode: mode as i32,
            goal: Some(proto::state_to_wire(&DiskState::from_array([
                35.0, 35.0, 0.0, 0.0, 0.0, 0.0,
            ]))),
            ..RigGoal::default()
        };
        ValidEstimate {
            sequence,
            stamp,
            state: z,
            measurement_age: 0.0,
            bats,
            bridge_epoch: 9,
            goal: validate_goal(&goal).unwrap(),
            pose: flatland_core::table::TablePose::ORIGIN,
            table: flatland_core::TableBounds::SIMULATED,
            planner_id: String::new(),
            planner_silent: false,
        }
    }

    #[test]
    fn juggle_replans_warm_then_commits_before_the_bat() {
        let mut p = RigPlanner::new(RigLoopConfig::default(), "r", "test");
        let params = Params::paper();
        let z0 = DiskState::from_array([15.0, 60.0, 0.0, 0.0, 0.0, 0.0]);
        let Step::Planned(first) = p.step(&estimate(1, 0.0, z0, RigMode::Juggle, 0)) else {
            panic!("no first plan")
        };
        let bat_at = first.plan.as_ref().unwrap().impacts[0].time;
        assert_eq!(first.estimate_sequence, 1);
        // Mid-flight: a new, warm plan for the same bat.
        let z = flight(&params, &z0, 0.3);
        let Step::Planned(second) = p.step(&estimate(2, 0.3, z, RigMode::Juggle, 0)) else {
            panic!("no second plan")
        };
        let w = second.plan.as_ref().unwrap();
        assert_eq!(w.warm, proto::WarmOutcome::Hit as i32);
        assert!((0.3 + w.impacts[0].time - bat_at).abs() < 0.01);
        assert!(second.sequence > first.sequence);
        // Within the minimum flight of the bat: the committed plan again,
        // answering the new estimate.
        let t = bat_at - 0.1;
        let z = flight(&params, &z0, t);
        let Step::Committed(c) = p.step(&estimate(3, t, z, RigMode::Juggle, 0)) else {
            panic!("not committed")
        };
        assert_eq!(c.estimate_sequence, 3);
        assert_eq!(c.bridge_epoch, 9);
        assert_eq!(c.plan, second.plan);
        // STOP plans nothing.
        assert_eq!(p.step(&estimate(4, t, z, RigMode::Stop, 0)), Step::Idle);
    }

    /// The table an estimate names bounds the rig's plans, seen through
    /// its pose; a table the margin leaves no room on is a typed failure.
    #[test]
    fn the_estimates_table_through_its_pose_bounds_the_plans() {
        use flatland_core::table::TablePose;
        use flatland_core::{LimitsSpec, TableBounds, flight_times, simulate};
        let params = Params::paper();
        let pose = TablePose::new(150.0, 0.0, -1.0).unwrap();
        // A low table: its top at 38 cm, so 33 with the margin, under the
        // juggle's apex at 35.
        let table = TableBounds {
            x_min: -30.0,
            x_max: 180.0,
            y_min: -40.0,
            y_max: 38.0,
        };
        let z0 = DiskState::from_array([15.0, 30.0, 0.0, 0.0, 0.0, 0.0]);
        let est = ValidEstimate {
            pose,
            table,
            ..estimate(1, 0.0, z0, RigMode::Juggle, 0)
        };
        let mut p = RigPlanner::new(RigLoopConfig::default(), "r", "test");
        let Step::Planned(plan) = p.step(&est) else {
            panic!("no plan")
        };
        let controls = plan.plan.unwrap().controls;
        let limits = LimitsSpec {
            table: pose.bounds_to_batter(&table),
            ..LimitsSpec::default()
        }
        .validate()
        .unwrap();
        let t = simulate(&params, &z0, &controls).unwrap();
        assert!(
            limits
                .violations(flight_times(&controls), &t.impacts, &params)
                .is_empty()
        );
        let apex = t.final_state.y;
        assert!(apex <= 33.0 + 1e-9 && apex > 30.0, "apex {apex}");
        // 8 cm of table: nothing is left inside a 5 cm margin.
        let est = ValidEstimate {
            table: TableBounds {
                y_min: 30.0,
                ..table
            },
            ..est
        };
        match p.step(&est) {
            Step::Failed(why) => assert!(why.contains("table"), "{why}"),
            other => panic!("expected the table's failure, got {other:?}"),
        }
    }

    /// One planner per rig: the working incumbent keeps it whatever the
    /// others see; with none, or a silent or departed one, every planner
    /// with the same view picks the same one, never the old incumbent.
    #[test]
    fn one_planner_holds_a_rig_and_another_takes_it_from_a_dead_or_silent_one() {
        let z = DiskState::from_array([15.0, 60.0, 0.0, 0.0, 0.0, 0.0]);
        let view = PlannerView {
            live: ["p0", "p1", "p2"]
                .iter()
                .map(|s| (*s).to_string())
                .collect(),
            departed: Default::default(),
        };
        let holders = |est: &ValidEstimate, v: &PlannerView| -> Vec<&str> {
            ["p0", "p1", "p2"]
                .into_iter()
                .filter(|me| serves(me, "sim", est, v))
                .collect()
        };
        let fresh = estimate(1, 0.0, z, RigMode::Juggle, 0);
        let first = holders(&fresh, &view);
        assert_eq!(first.len(), 1, "{first:?}");
        let chosen = first[0];
        // Another planner is the incumbent and works: it keeps the rig, even
        // for planners that never saw its token.
        let other = if chosen == "p0" { "p1" } else { "p0" };
        let working = ValidEstimate {
            planner_id: other.into(),
            ..fresh.clone()
        };
        assert_eq!(holders(&working, &view), vec![other]);
        let blind = PlannerView {
            live: ["p2".to_string()].into_iter().collect(),
            departed: Default::default(),
        };
        assert!(!serves("p2", "sim", &working, &blind) || other == "p2");
        // Silent, or seen gone: one other planner takes it.
        let silent = ValidEstimate {
            planner_silent: true,
            ..working.clone()
        };
        let took = holders(&silent, &view);
        assert_eq!(took.len(), 1, "{took:?}");
        assert_ne!(took[0], other);
        let mut gone = view.clone();
        gone.live.remove(other);
        gone.departed.insert(other.to_string());
        let took2: Vec<&str> = ["p0", "p1", "p2"]
            .into_iter()
            .filter(|me| *me != other && serves(me, "sim", &working, &gone))
            .collect();
        assert_eq!(took2, took);
        // Alone, a silent incumbent keeps trying.
        let alone = PlannerView::default();
        assert!(serves(other, "sim", &silent, &alone));
    }

    fn rally_estimate(sequence: u64, stamp: f64, z: DiskState) -> ValidEstimate {
        let goal = RigGoal {
            sequence: 1,
            mode: RigMode::Rally as i32,
            goal: Some(proto::state_to_wire(&DiskState::from_array([
                55.0, 35.0, 0.0, 0.0, 0.0, 0.0,
            ]))),
            partner: "right".into(),
            partner_pose: Some(proto::TablePose {
                x: 150.0,
                y: 0.0,
                facing: -1,
            }),
            pass_to: Some(proto::TablePlace { x: 95.0, y: 35.0 }),
            ..RigGoal::default()
        };
        ValidEstimate {
            goal: validate_goal(&goal).unwrap(),
            ..estimate(sequence, stamp, z, RigMode::Juggle, 0)
        }
    }

    #[test]
    fn rally_plans_nothing_for_the_partners_disk_receives_then_passes_when_the_partner_is_ready() {
        let params = Params::paper();
        let mut p = RigPlanner::new(RigLoopConfig::default(), "left", "test");
        // Rising toward an apex at x = 105: nearer the partner's pivot.
        let theirs = DiskState::from_array([70.0, 20.0, 0.0, 60.0, 50.0, 0.0]);
        assert_eq!(p.step(&rally_estimate(1, 0.0, theirs)), Step::Idle);
        // Falling from an apex 3 cm off the reception point: not settled,
        // so a receive to (55, 35) even with the partner ready.
        p.set_partner_ready(true);
        let off = flight(
            &params,
            &DiskState::from_array([58.0, 35.0, 0.0, 0.0, 0.0, 0.0]),
            0.2,
        );
        let Step::Planned(r) = p.step(&rally_estimate(2, 0.2, off)) else {
            panic!("no receive")
        };
        assert!(!r.pass && r.mode == RigMode::Rally as i32);
        let f = r.plan.as_ref().unwrap().final_state.as_ref().unwrap();
        // (Toward it: a vertical arrival 3 cm off cannot leave at rest in
        // x at the point, so the juggle's objective trades the two.)
        assert!(
            (f.x - 55.0).abs() < 1.0 && (f.y - 35.0).abs() < 0.1,
            "{f:?}"
        );
        // Falling from the reception point, but the partner is not ready:
        // keep juggling there.
        let mut p = RigPlanner::new(RigLoopConfig::default(), "left", "test");
        let home = flight(
            &params,
            &DiskState::from_array([55.0, 35.0, 0.0, 0.0, 0.0, 0.0]),
            0.2,
        );
        let Step::Planned(j) = p.step(&rally_estimate(1, 0.2, home)) else {
            panic!("no juggle")
        };
        assert!(!j.pass);
        // The partner ready: a pass whose next apex is the partner's
        // reception point, (95, 35) here.
        p.set_partner_ready(true);
        let Step::Planned(pass) = p.step(&rally_estimate(2, 0.21, flight(&params, &home, 0.01)))
        else {
            panic!("no pass")
        };
        assert!(pass.pass);
        let f = pass.plan.as_ref().unwrap().final_state.as_ref().unwrap();
        assert!(
            (f.x - 95.0).abs() < 0.01 && (f.y - 35.0).abs() < 0.01,
            "{f:?}"
        );
        // Once passed (the bat seen), the new flight is the partner's.
        let after = DiskState::from_array([45.0, 8.0, 0.0, 40.0, 80.0, 0.0]);
        let mut e = rally_estimate(3, 0.5, after);
        e.bats = 1;
        assert_eq!(p.step(&e), Step::Idle);
        // A pass that fell short (its flight peaks at x = 57, nearer this
        // pivot) is this rig's again: it receives it.
        let short = DiskState::from_array([45.0, 8.0, 0.0, 15.0, 70.0, 0.0]);
        let mut e = rally_estimate(4, 0.5, short);
        e.bats = 1;
        let step = p.step(&e);
        let Step::Planned(again) = step else {
            panic!("a short pass was not received: {step:?}")
        };
        assert!(!again.pass);
    }
}
