//! What the view knows of the rigs and hoppers it hears: the latest
//! message of each kind, decoded and checked, in the table's frame, and
//! what it dropped. [`Scene::snapshot`] turns it into the JSON frame the
//! page draws.
//!
//! Everything here is synchronous and short: the zenoh callbacks call
//! [`Scene::ingest`] under one mutex, and the frame task takes a snapshot
//! under the same mutex at the page's rate.

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::time::{Duration, Instant};

use flatland_core::DiskState;
use flatland_core::table::TablePose;
use flatland_proto as proto;
use flatland_proto as pb;
use serde::Serialize;

/// Most rigs, and most hoppers, the view keeps: names beyond these are
/// dropped (and counted), so a flood of made-up names cannot grow it.
pub const MAX_NODES: usize = 64;

/// Apexes kept per rig for the page's plot.
pub const APEXES_KEPT: usize = 40;

/// A rig or hopper unheard this long, with no liveliness token, leaves
/// the scene.
pub const FORGET_AFTER: Duration = Duration::from_secs(30);

/// Heard within this long: shown as present even without a token.
pub const PRESENT_WITHIN: Duration = Duration::from_secs(2);

/// A goal not echoed in the rig's status within this long is reported as
/// not taken (access control, or no bridge).
pub const GOAL_ACK_WITHIN: Duration = Duration::from_secs(2);

/// Gravity along y when no plan has said, cm/s^2 (the paper's).
const DEFAULT_GRAVITY: f64 = -85.5;

/// Points per flight of a planned path.
const PATH_POINTS: usize = 16;

/// Round to 0.01 for the page: the frame is JSON, and 17 digits of a
/// centimetre are noise on the wire.
fn r2(v: f64) -> f64 {
    (v * 100.0).round() / 100.0
}

/// Round to 0.001 (angles, rad).
fn r3(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

/// What a message on a key is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Kind {
    /// `rig/<rig>/estimate`.
    RigEstimate,
    /// `rig/<rig>/status`.
    RigStatus,
    /// `rig/<rig>/plan`.
    RigPlan,
    /// `hopper/<id>/estimate`.
    HopperEstimate,
    /// `hopper/<id>/status`.
    HopperStatus,
    /// `sim/<rig>/truth`: a simulation's ground truth.
    SimTruth,
}

impl Kind {
    /// How the page names it.
    pub fn name(self) -> &'static str {
        match self {
            Kind::RigEstimate => "rig estimate",
            Kind::RigStatus => "rig status",
            Kind::RigPlan => "rig plan",
            Kind::HopperEstimate => "hopper estimate",
            Kind::HopperStatus => "hopper status",
            Kind::SimTruth => "sim truth",
        }
    }

    /// The kind and node name of a key under `prefix`, or `None` for a key
    /// the view does not draw.
    pub fn of_key<'k>(prefix: &str, key: &'k str) -> Option<(Kind, &'k str)> {
        let rest = key.strip_prefix(prefix)?.strip_prefix('/')?;
        let mut parts = rest.split('/');
        let (class, name, what) = (parts.next()?, parts.next()?, parts.next()?);
        if parts.next().is_some() {
            return None;
        }
        let kind = match (class, what) {
            ("rig", "estimate") => Kind::RigEstimate,
            ("rig", "status") => Kind::RigStatus,
            ("rig", "plan") => Kind::RigPlan,
            ("hopper", "estimate") => Kind::HopperEstimate,
            ("hopper", "status") => Kind::HopperStatus,
            ("sim", "truth") => Kind::SimTruth,
            _ => return None,
        };
        Some((kind, name))
    }
}

/// A node name the view accepts: one plain key chunk, at most 64 bytes.
pub fn valid_name(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 64
        && !name.contains(['/', '*', '$', '?', '#', '"', '<', '>', '&', '\\'])
        && name.chars().all(|c| !c.is_control())
}

/// What the view dropped, by cause: shown on the page, in `/stats`, and
/// logged.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Dropped {
    /// Messages that did not decode or failed their checks, by kind.
    pub malformed: BTreeMap<&'static str, u64>,
    /// The last malformed message's cause: "<kind> from <node>: <why>".
    pub last_malformed: Option<String>,
    /// Messages for a node beyond [`MAX_NODES`], or with a name that is
    /// not one plain key chunk.
    pub names_refused: u64,
    /// Page messages that were not a command (bad JSON, unknown type,
    /// missing fields, binary frames).
    pub socket_garbage: u64,
    /// Page messages over the size limit (the socket is closed).
    pub socket_oversize: u64,
    /// Page commands refused: read-only view, unknown rig, bad goal, too
    /// many per second.
    pub commands_refused: u64,
    /// The last refused or garbage page message's cause.
    pub last_socket: Option<String>,
    /// Connections refused because [`crate::ViewConfig::max_clients`] were
    /// open.
    pub connections_refused: u64,
    /// Pages closed for not reading their frames in time.
    pub slow_clients_closed: u64,
    /// Frames a page never got because a newer one was ready first (a
    /// slow page skips, it is never queued for).
    pub frames_skipped: u64,
}

/// One apex after a bat, from the estimates.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Apex {
    /// The bridge's bat count when it came.
    pub bat: u64,
    /// Table frame, cm.
    pub x: f64,
    /// Table frame, cm.
    pub y: f64,
    /// Distance from the goal's (x, y), cm; `None` with no goal place.
    pub error: Option<f64>,
}

/// A goal the page sent, until the rig's status echoes it.
#[derive(Debug, Clone)]
struct Pending {
    sequence: u64,
    mode: String,
    sent: Instant,
    taken: Option<bool>,
}

#[derive(Debug, Default)]
struct RigView {
    token: Option<bool>,
    heard: Option<Instant>,
    estimate: Option<(proto::rig::ValidEstimate, Instant)>,
    status: Option<(pb::RigStatus, Instant)>,
    plan: Option<(PlanView, Instant)>,
    truth: Option<(pb::SimTruth, Instant)>,
    apexes: VecDeque<Apex>,
    /// The apex the current rising flight is heading for (batter frame),
    /// and the bat count it follows.
    rising: Option<(u64, f64, f64)>,
    gravity: Option<f64>,
    pending: Option<Pending>,
}

#[derive(Debug, Default)]
struct HopperView {
    token: Option<bool>,
    heard: Option<Instant>,
    estimate: Option<(pb::HopperEstimate, Instant)>,
    status: Option<(pb::HopperStatus, Instant)>,
}

/// A plan as the page draws it.
#[derive(Debug, Clone, Serialize)]
pub struct PlanView {
    /// The planner's counter.
    pub sequence: u64,
    /// The estimate it answers.
    pub estimate_sequence: u64,
    /// Its state stamp, the bridge's clock, s.
    pub state_stamp: f64,
    /// JUGGLE, REACH, RALLY.
    pub mode: String,
    /// REACH: bats still to make.
    pub reach_bats_left: u32,
    /// The planner that made it.
    pub planner_id: String,
    /// Exact (objective 0).
    pub exact: bool,
    /// Compute time, us.
    pub solve_us: f64,
    /// The disk's planned path, table frame, cm: one polyline per flight,
    /// from the estimate to the first bat, between bats, and after the
    /// last to its apex.
    pub path: Vec<Vec<[f64; 2]>>,
    /// Each bat: where the disk is hit (table frame) and the batter's
    /// angle, rad, in the rig's frame.
    pub bats: Vec<BatView>,
}

/// One planned bat.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct BatView {
    /// s after the plan's state stamp.
    pub time: f64,
    /// The disk's centre at the bat, table frame, cm.
    pub x: f64,
    /// Table frame, cm.
    pub y: f64,
    /// Batter angle, rad (rig frame).
    pub theta: f64,
}

/// The drawing state of every rig and hopper heard.
#[derive(Debug)]
pub struct Scene {
    prefix: String,
    rigs: BTreeMap<String, RigView>,
    hoppers: BTreeMap<String, HopperView>,
    planners: BTreeSet<String>,
    dropped: Dropped,
    /// Messages taken, all kinds.
    taken: u64,
    last_warn: Option<Instant>,
}

impl Scene {
    /// An empty scene for keys under `prefix`.
    pub fn new(prefix: &str) -> Self {
        Self {
            prefix: prefix.to_string(),
            rigs: BTreeMap::new(),
            hoppers: BTreeMap::new(),
            planners: BTreeSet::new(),
            dropped: Dropped::default(),
            taken: 0,
            last_warn: None,
        }
    }

    /// What was dropped so far.
    pub fn dropped(&self) -> &Dropped {
        &self.dropped
    }

    /// A mutable view of the counters (the socket side counts here too).
    pub fn dropped_mut(&mut self) -> &mut Dropped {
        &mut self.dropped
    }

    /// Messages taken so far.
    pub fn taken(&self) -> u64 {
        self.taken
    }

    /// The rigs in the scene.
    pub fn rig_names(&self) -> Vec<String> {
        self.rigs.keys().cloned().collect()
    }

    /// A rig's pose, from its last estimate (the origin before one).
    pub fn pose_of(&self, rig: &str) -> Option<TablePose> {
        let r = self.rigs.get(rig)?;
        Some(
            r.estimate
                .as_ref()
                .map_or(TablePose::ORIGIN, |(e, _)| e.pose),
        )
    }

    fn warn(&mut self, now: Instant, what: &str) {
        // At most one log line a second: a flood of garbage must not
        // become a flood of logging.
        if self
            .last_warn
            .is_none_or(|t| now.duration_since(t) >= Duration::from_secs(1))
        {
            self.last_warn = Some(now);
            tracing::warn!("view dropped: {what}");
        }
    }

    /// Count a malformed message.
    fn malformed(&mut self, kind: Kind, name: &str, why: &str, now: Instant) {
        *self.dropped.malformed.entry(kind.name()).or_default() += 1;
        let what = format!("{} from {name:?}: {why}", kind.name());
        self.warn(now, &what);
        self.dropped.last_malformed = Some(what);
    }

    /// A page message was dropped: count it under `counter` and keep why.
    pub fn socket_dropped(&mut self, why: String, oversize: bool, now: Instant) {
        if oversize {
            self.dropped.socket_oversize += 1;
        } else {
            self.dropped.socket_garbage += 1;
        }
        self.warn(now, &why);
        self.dropped.last_socket = Some(why);
    }

    /// A page command was refused.
    pub fn command_refused(&mut self, why: String, now: Instant) {
        self.dropped.commands_refused += 1;
        self.warn(now, &why);
        self.dropped.last_socket = Some(why);
    }

    /// Room for one more node of a map, or the name is refused.
    fn admit<V: Default>(
        map: &mut BTreeMap<String, V>,
        dropped: &mut Dropped,
        name: &str,
    ) -> Option<()> {
        if !valid_name(name) || (!map.contains_key(name) && map.len() >= MAX_NODES) {
            dropped.names_refused += 1;
            return None;
        }
        map.entry(name.to_string()).or_default();
        Some(())
    }

    /// A liveliness token appeared (`alive`) or went, for `key`
    /// (`<prefix>/rig/<rig>/alive`, `<prefix>/hopper/<id>/alive`,
    /// `<prefix>/planner/alive/<id>`).
    pub fn liveliness(&mut self, key: &str, alive: bool) {
        let Some(rest) = key
            .strip_prefix(self.prefix.as_str())
            .and_then(|r| r.strip_prefix('/'))
        else {
            return;
        };
        let parts: Vec<&str> = rest.split('/').collect();
        match parts[..] {
            ["rig", name, "alive"]
                if Self::admit(&mut self.rigs, &mut self.dropped, name).is_some() =>
            {
                if let Some(r) = self.rigs.get_mut(name) {
                    r.token = Some(alive);
                }
            }
            ["hopper", name, "alive"]
                if Self::admit(&mut self.hoppers, &mut self.dropped, name).is_some() =>
            {
                if let Some(h) = self.hoppers.get_mut(name) {
                    h.token = Some(alive);
                }
            }
            ["planner", "alive", id] if valid_name(id) => {
                if alive {
                    if self.planners.len() < MAX_NODES {
                        self.planners.insert(id.to_string());
                    }
                } else {
                    self.planners.remove(id);
                }
            }
            _ => {}
        }
    }

    /// Take one message. A message that does not decode or fails its
    /// checks changes nothing but the counters.
    pub fn ingest(&mut self, key: &str, payload: &[u8], now: Instant) {
        let Some((kind, name)) = Kind::of_key(&self.prefix, key) else {
            return;
        };
        let admitted = match kind {
            Kind::HopperEstimate | Kind::HopperStatus => {
                Self::admit(&mut self.hoppers, &mut self.dropped, name)
            }
            _ => Self::admit(&mut self.rigs, &mut self.dropped, name),
        };
        if admitted.is_none() {
            self.warn(now, &format!("{} for a refused name", kind.name()));
            return;
        }
        let outcome = match kind {
            Kind::RigEstimate => self.rig_estimate(name, payload, now),
            Kind::RigStatus => self.rig_status(name, payload, now),
            Kind::RigPlan => self.rig_plan(name, payload, now),
            Kind::SimTruth => self.sim_truth(name, payload, now),
            Kind::HopperEstimate => self.hopper_estimate(name, payload, now),
            Kind::HopperStatus => self.hopper_status(name, payload, now),
        };
        match outcome {
            Ok(()) => self.taken += 1,
            Err(why) => self.malformed(kind, name, &why, now),
        }
    }

    fn rig(&mut self, name: &str) -> Result<&mut RigView, String> {
        self.rigs
            .get_mut(name)
            .ok_or_else(|| "not admitted".to_string())
    }

    fn rig_estimate(&mut self, name: &str, payload: &[u8], now: Instant) -> Result<(), String> {
        let e = proto::rig::decode_estimate(payload).map_err(|e| e.message)?;
        let r = self.rig(name)?;
        let g = r.gravity.unwrap_or(DEFAULT_GRAVITY);
        let z = e.state;
        // The apex of each flight after a bat, from the estimates: while
        // the disk rises, where this flight peaks; the first estimate that
        // falls closes it. (A real rig has no truth: this is what its
        // operator can know.)
        if z.yd > 0.0 && e.bats > 0 {
            let t = -z.yd / g;
            r.rising = Some((e.bats, z.x + z.xd * t, z.y + 0.5 * z.yd * t));
        } else if let Some((bat, x, y)) = r.rising.take() {
            let goal = &e.goal;
            let error = matches!(
                goal.mode,
                pb::RigMode::Juggle | pb::RigMode::Reach | pb::RigMode::Rally
            )
            .then(|| r2((x - goal.goal.x).hypot(y - goal.goal.y)));
            let (tx, ty) = e.pose.point_to_table((x, y));
            if r.apexes.len() >= APEXES_KEPT {
                r.apexes.pop_front();
            }
            r.apexes.push_back(Apex {
                bat,
                x: r2(tx),
                y: r2(ty),
                error,
            });
        }
        r.heard = Some(now);
        r.estimate = Some((e, now));
        Ok(())
    }

    fn rig_status(&mut self, name: &str, payload: &[u8], now: Instant) -> Result<(), String> {
        let s = proto::decode::<pb::RigStatus>(payload).map_err(|e| e.message)?;
        let finite = [
            s.stamp,
            s.theta,
            s.theta_dot,
            s.theta_desired,
            s.tracking_error,
            s.torque,
            s.last_impact_error,
        ]
        .iter()
        .all(|v| v.is_finite());
        if !finite {
            return Err("a non-finite stamp, angle, velocity or torque".into());
        }
        if s.faults.len() > 16 || s.faults.iter().any(|f| f.len() > 200) {
            return Err("more than 16 faults, or one over 200 bytes".into());
        }
        if let Some(p) = &s.pose {
            proto::rig::pose_from_wire(Some(p)).map_err(|e| e.message)?;
        }
        let r = self.rig(name)?;
        if let Some(p) = r.pending.as_mut() {
            if p.taken.is_none() && s.goal_sequence == p.sequence {
                p.taken = Some(true);
            }
        }
        r.heard = Some(now);
        r.status = Some((s, now));
        Ok(())
    }

    fn rig_plan(&mut self, name: &str, payload: &[u8], now: Instant) -> Result<(), String> {
        let v = proto::rig::decode_rig_plan(payload).map_err(|e| e.message)?;
        let raw = proto::decode::<pb::RigPlan>(payload).map_err(|e| e.message)?;
        let plan = raw.plan.unwrap_or_default();
        let g = plan
            .params
            .as_ref()
            .and_then(|p| p.gravity)
            .filter(|g| g.is_finite() && *g < 0.0)
            .unwrap_or(DEFAULT_GRAVITY);
        let r = self.rig(name)?;
        let pose = r
            .estimate
            .as_ref()
            .map_or(TablePose::ORIGIN, |(e, _)| e.pose);
        let state = |s: &Option<pb::DiskState>| -> Result<DiskState, String> {
            s.as_ref()
                .map(proto::state_from_wire)
                .filter(DiskState::is_finite)
                .ok_or_else(|| "a bat without a finite pre- or post-impact state".to_string())
        };
        // The flights: back from the first bat's pre-impact state to the
        // plan's stamp, then from each post-impact state to the next bat,
        // and from the last to its apex (the plan's last flight time).
        let mut path = Vec::with_capacity(plan.impacts.len() + 1);
        let mut bats = Vec::with_capacity(plan.impacts.len());
        let mut t_prev = 0.0;
        let mut post_prev: Option<DiskState> = None;
        for b in &plan.impacts {
            let pre = state(&b.pre)?;
            let post = state(&b.post)?;
            let dt = b.time - t_prev;
            path.push(match post_prev {
                None => flight_points(&pose, g, &pre, -dt, true),
                Some(p) => flight_points(&pose, g, &p, dt, false),
            });
            let (x, y) = pose.point_to_table((pre.x, pre.y));
            bats.push(BatView {
                time: r3(b.time),
                x: r2(x),
                y: r2(y),
                theta: r3(b.theta),
            });
            t_prev = b.time;
            post_prev = Some(post);
        }
        if let (Some(p), Some(last)) = (post_prev, plan.controls.last()) {
            if last.is_finite() && *last > 0.0 && *last < 10.0 {
                path.push(flight_points(&pose, g, &p, *last, false));
            }
        }
        r.gravity = Some(g);
        r.heard = Some(now);
        r.plan = Some((
            PlanView {
                sequence: v.sequence,
                estimate_sequence: v.estimate_sequence,
                state_stamp: v.state_stamp,
                mode: mode_name(raw.mode),
                reach_bats_left: v.reach_bats_left,
                planner_id: v.planner_id,
                exact: plan.exact,
                solve_us: r2(plan.solve_us),
                path,
                bats,
            },
            now,
        ));
        Ok(())
    }

    fn sim_truth(&mut self, name: &str, payload: &[u8], now: Instant) -> Result<(), String> {
        let t = proto::decode::<pb::SimTruth>(payload).map_err(|e| e.message)?;
        if !(t.t.is_finite() && t.theta.is_finite())
            || t.disk
                .as_ref()
                .is_some_and(|d| !proto::state_from_wire(d).is_finite())
        {
            return Err("a non-finite time, angle or state".into());
        }
        let r = self.rig(name)?;
        r.truth = Some((t, now));
        Ok(())
    }

    fn hopper(&mut self, name: &str) -> Result<&mut HopperView, String> {
        self.hoppers
            .get_mut(name)
            .ok_or_else(|| "not admitted".to_string())
    }

    fn hopper_estimate(&mut self, name: &str, payload: &[u8], now: Instant) -> Result<(), String> {
        let e = proto::decode::<pb::HopperEstimate>(payload).map_err(|e| e.message)?;
        let ok = e.stamp.is_finite()
            && e.leg_angle.is_finite()
            && e.state
                .as_ref()
                .is_some_and(|s| proto::state_from_wire(s).is_finite());
        if !ok {
            return Err("a non-finite stamp, leg angle or state (or none)".into());
        }
        let h = self.hopper(name)?;
        h.heard = Some(now);
        h.estimate = Some((e, now));
        Ok(())
    }

    fn hopper_status(&mut self, name: &str, payload: &[u8], now: Instant) -> Result<(), String> {
        let s = proto::decode::<pb::HopperStatus>(payload).map_err(|e| e.message)?;
        if !(s.stamp.is_finite() && s.alpha.is_finite() && s.restitution.is_finite()) {
            return Err("a non-finite stamp, leg angle or restitution".into());
        }
        if s.faults.len() > 16 || s.faults.iter().any(|f| f.len() > 200) {
            return Err("more than 16 faults, or one over 200 bytes".into());
        }
        let stones_ok = s.terrain.len() <= 64
            && s.terrain.iter().all(|t| {
                t.top.is_finite()
                    && !t.x_left.is_some_and(f64::is_nan)
                    && !t.x_right.is_some_and(f64::is_nan)
            });
        if !stones_ok {
            return Err("more than 64 stones, or a stone with NaN".into());
        }
        let h = self.hopper(name)?;
        h.heard = Some(now);
        h.status = Some((s, now));
        Ok(())
    }

    /// The page sent a goal to `rig`: watch its status for the echo.
    pub fn goal_sent(&mut self, rig: &str, sequence: u64, mode: &str, now: Instant) {
        if let Some(r) = self.rigs.get_mut(rig) {
            r.pending = Some(Pending {
                sequence,
                mode: mode.to_string(),
                sent: now,
                taken: None,
            });
        }
    }

    /// Forget nodes unheard for [`FORGET_AFTER`] whose token is not up,
    /// and settle goals past their wait.
    pub fn expire(&mut self, now: Instant) {
        let stale = |token: Option<bool>, heard: Option<Instant>| {
            token != Some(true) && heard.is_none_or(|h| now.duration_since(h) > FORGET_AFTER)
        };
        self.rigs.retain(|_, r| !stale(r.token, r.heard));
        self.hoppers.retain(|_, h| !stale(h.token, h.heard));
        for r in self.rigs.values_mut() {
            if let Some(p) = r.pending.as_mut() {
                if p.taken.is_none() && now.duration_since(p.sent) > GOAL_ACK_WITHIN {
                    p.taken = Some(false);
                }
            }
        }
    }

    /// The frame the page draws, as of `now`.
    pub fn snapshot(&mut self, now: Instant, info: &FrameInfo) -> Frame {
        self.expire(now);
        let ms = |t: Instant| r2(now.duration_since(t).as_secs_f64() * 1e3);
        let present = |token: Option<bool>, heard: Option<Instant>| {
            token == Some(true) || heard.is_some_and(|h| now.duration_since(h) < PRESENT_WITHIN)
        };
        let rigs = self
            .rigs
            .iter()
            .map(|(name, r)| {
                let est = r
                    .estimate
                    .as_ref()
                    .map(|(e, at)| estimate_frame(e, ms(*at)));
                let pose = r
                    .estimate
                    .as_ref()
                    .map_or(TablePose::ORIGIN, |(e, _)| e.pose);
                let status = r.status.as_ref().map(|(s, at)| status_frame(s, ms(*at)));
                let plan = r.plan.as_ref().map(|(p, at)| {
                    // How old the plan is on the bridge's clock: its
                    // estimate's stamp against the latest status's.
                    let behind = r
                        .status
                        .as_ref()
                        .map(|(s, _)| r2((s.stamp - p.state_stamp) * 1e3));
                    PlanFrame {
                        age_ms: ms(*at),
                        behind_ms: behind,
                        plan: p.clone(),
                    }
                });
                let truth = r.truth.as_ref().map(|(t, at)| TruthFrame {
                    age_ms: ms(*at),
                    t: r3(t.t),
                    disk: t.disk.as_ref().map(|d| {
                        let z = proto::state_from_wire(d);
                        [r2(z.x), r2(z.y), r3(z.phi)]
                    }),
                    theta: r3(t.theta),
                });
                let goal = r.pending.as_ref().map(|p| GoalFrame {
                    sequence: p.sequence,
                    mode: p.mode.clone(),
                    taken: p.taken,
                    sent_ms_ago: ms(p.sent),
                });
                RigFrame {
                    name: name.clone(),
                    present: present(r.token, r.heard),
                    token: r.token,
                    pose: [pose.x, pose.y, pose.facing],
                    estimate: est,
                    status,
                    plan,
                    truth,
                    apexes: r.apexes.iter().copied().collect(),
                    goal_sent: goal,
                }
            })
            .collect();
        let hoppers = self
            .hoppers
            .iter()
            .map(|(name, h)| HopperFrame {
                name: name.clone(),
                present: present(h.token, h.heard),
                token: h.token,
                estimate: h.estimate.as_ref().map(|(e, at)| {
                    let z = e
                        .state
                        .as_ref()
                        .map(proto::state_from_wire)
                        .unwrap_or_default();
                    HopperEstimateFrame {
                        age_ms: ms(*at),
                        stamp: r3(e.stamp),
                        body: [r2(z.x), r2(z.y), r3(z.phi)],
                        velocity: [r2(z.xd), r2(z.yd), r3(z.phid)],
                        leg_angle: r3(e.leg_angle),
                        touchdowns: e.touchdowns,
                    }
                }),
                status: h.status.as_ref().map(|(s, at)| HopperStatusFrame {
                    age_ms: ms(*at),
                    touchdowns: s.touchdowns,
                    stone: s.stone,
                    next_stone: s.next_stone,
                    source: pb::HopSource::try_from(s.source)
                        .map_or("?".into(), |m| short(m.as_str_name(), "HOP_SOURCE_")),
                    alpha: r3(s.alpha),
                    restitution: r3(s.restitution),
                    plans: s.plans,
                    fallbacks: s.fallbacks,
                    finished: s.finished,
                    fallen: s.fallen,
                    faults: s.faults.clone(),
                    terrain: s
                        .terrain
                        .iter()
                        .map(|t| {
                            [
                                t.x_left.filter(|v| v.is_finite()),
                                t.x_right.filter(|v| v.is_finite()),
                                Some(t.top),
                            ]
                        })
                        .collect(),
                    leg_length: s.leg_length.filter(|l| l.is_finite() && *l > 0.0),
                    hip_offset: s.hip_offset.filter(|d| d.is_finite()),
                }),
            })
            .collect();
        Frame {
            rigs,
            hoppers,
            planners: self.planners.iter().cloned().collect(),
            dropped: self.dropped.clone(),
            taken: self.taken,
            clients: info.clients,
            control: info.control,
            planner_switch: info.planner_switch,
        }
    }
}

/// Samples of one flight from `z`, `dt` seconds on (negative: back in
/// time, the points then run forward to `z`), in the table frame.
fn flight_points(pose: &TablePose, g: f64, z: &DiskState, dt: f64, back: bool) -> Vec<[f64; 2]> {
    (0..=PATH_POINTS)
        .map(|i| {
            let f = i as f64 / PATH_POINTS as f64;
            // Back: from z at -|dt| to z at 0, so the points run forward.
            let t = if back { dt * (1.0 - f) } else { dt * f };
            let (x, y) = (z.x + z.xd * t, z.y + z.yd * t + 0.5 * g * t * t);
            let (x, y) = pose.point_to_table((x, y));
            [r2(x), r2(y)]
        })
        .collect()
}

fn short(name: &str, prefix: &str) -> String {
    name.strip_prefix(prefix).unwrap_or(name).to_string()
}

fn mode_name(mode: i32) -> String {
    pb::RigMode::try_from(mode).map_or("?".into(), |m| short(m.as_str_name(), "RIG_MODE_"))
}

fn estimate_frame(e: &proto::rig::ValidEstimate, age_ms: f64) -> EstimateFrame {
    let p = e.pose;
    let z = p.to_table(&e.state);
    let g = &e.goal;
    let goal = matches!(
        g.mode,
        pb::RigMode::Juggle | pb::RigMode::Reach | pb::RigMode::Rally
    )
    .then(|| {
        let t = p.to_table(&g.goal);
        [r2(t.x), r2(t.y), r3(t.phi), r2(t.xd), r2(t.yd), r3(t.phid)]
    });
    let t = &e.table;
    EstimateFrame {
        age_ms,
        sequence: e.sequence,
        stamp: r3(e.stamp),
        disk: [r2(z.x), r2(z.y), r3(z.phi)],
        velocity: [r2(z.xd), r2(z.yd), r3(z.phid)],
        measurement_age_ms: r2(e.measurement_age * 1e3),
        bats: e.bats,
        goal_mode: short(g.mode.as_str_name(), "RIG_MODE_"),
        goal_sequence: g.sequence,
        goal,
        table: [t.x_min, t.x_max, t.y_min, t.y_max],
        planner_id: e.planner_id.clone(),
        planner_silent: e.planner_silent,
    }
}

fn status_frame(s: &pb::RigStatus, age_ms: f64) -> StatusFrame {
    StatusFrame {
        age_ms,
        stamp: r3(s.stamp),
        batter: pb::BatterState::try_from(s.batter)
            .map_or("?".into(), |b| short(b.as_str_name(), "BATTER_STATE_")),
        theta: r3(s.theta),
        theta_desired: r3(s.theta_desired),
        theta_dot: r3(s.theta_dot),
        tracking_error_mrad: r2(s.tracking_error * 1e3),
        torque: r3(s.torque),
        bats: s.bats,
        faults: s.faults.clone(),
        mode: mode_name(s.mode),
        goal_sequence: s.goal_sequence,
        plans_applied: s.plans_applied,
        plans_refused: s.plans_refused,
        last_impact_error_mrad: r2(s.last_impact_error * 1e3),
        parked: s.parked,
    }
}

/// What the frame says of the view itself.
#[derive(Debug, Clone, Copy, Default)]
pub struct FrameInfo {
    /// Pages connected now.
    pub clients: usize,
    /// This view may set goals.
    pub control: bool,
    /// The demo's planner switch: `Some(on)` in `--demo`.
    pub planner_switch: Option<bool>,
}

/// The JSON frame the page draws. Times are ms; places cm, table frame;
/// angles rad.
#[derive(Debug, Clone, Serialize)]
pub struct Frame {
    /// Every rig heard, by name.
    pub rigs: Vec<RigFrame>,
    /// Every hopper heard, by name.
    pub hoppers: Vec<HopperFrame>,
    /// Planners with a liveliness token up.
    pub planners: Vec<String>,
    /// What the view dropped.
    pub dropped: Dropped,
    /// Messages taken.
    pub taken: u64,
    /// Pages connected.
    pub clients: usize,
    /// The page may show goal buttons.
    pub control: bool,
    /// The demo's planner switch (`None`: not a demo).
    pub planner_switch: Option<bool>,
}

/// A rig in a frame.
#[derive(Debug, Clone, Serialize)]
pub struct RigFrame {
    /// Its name.
    pub name: String,
    /// Its token is up, or it was heard within [`PRESENT_WITHIN`].
    pub present: bool,
    /// Its liveliness token: up, gone, or never seen.
    pub token: Option<bool>,
    /// Its batter's pivot and facing on the table.
    pub pose: [f64; 3],
    /// The last estimate.
    pub estimate: Option<EstimateFrame>,
    /// The last status.
    pub status: Option<StatusFrame>,
    /// The last plan.
    pub plan: Option<PlanFrame>,
    /// A simulation's truth.
    pub truth: Option<TruthFrame>,
    /// The apexes after the last bats.
    pub apexes: Vec<Apex>,
    /// The last goal this view sent it.
    pub goal_sent: Option<GoalFrame>,
}

/// An estimate in a frame.
#[derive(Debug, Clone, Serialize)]
pub struct EstimateFrame {
    /// Since it arrived, ms.
    pub age_ms: f64,
    /// The bridge's counter.
    pub sequence: u64,
    /// Bridge clock, s.
    pub stamp: f64,
    /// x, y, phi.
    pub disk: [f64; 3],
    /// xd, yd, phid.
    pub velocity: [f64; 3],
    /// Since the last camera frame, ms.
    pub measurement_age_ms: f64,
    /// Bats so far.
    pub bats: u64,
    /// The goal's mode.
    pub goal_mode: String,
    /// The goal's sequence.
    pub goal_sequence: u64,
    /// The goal state, table frame (none for STOP).
    pub goal: Option<[f64; 6]>,
    /// x_min, x_max, y_min, y_max.
    pub table: [f64; 4],
    /// The incumbent planner.
    pub planner_id: String,
    /// The bridge held for want of its plans.
    pub planner_silent: bool,
}

/// A status in a frame.
#[derive(Debug, Clone, Serialize)]
pub struct StatusFrame {
    /// Since it arrived, ms.
    pub age_ms: f64,
    /// Bridge clock, s.
    pub stamp: f64,
    /// HOLD, TRACKING, RECOVER.
    pub batter: String,
    /// Encoder, rad (rig frame).
    pub theta: f64,
    /// Desired, rad.
    pub theta_desired: f64,
    /// rad/s.
    pub theta_dot: f64,
    /// mrad.
    pub tracking_error_mrad: f64,
    /// N m.
    pub torque: f64,
    /// Bats so far.
    pub bats: u64,
    /// Active faults.
    pub faults: Vec<String>,
    /// The goal's mode the bridge holds.
    pub mode: String,
    /// Its sequence.
    pub goal_sequence: u64,
    /// Plans applied.
    pub plans_applied: u64,
    /// Plans refused.
    pub plans_refused: u64,
    /// At the last bat, mrad.
    pub last_impact_error_mrad: f64,
    /// RALLY: parked.
    pub parked: bool,
}

/// A plan in a frame.
#[derive(Debug, Clone, Serialize)]
pub struct PlanFrame {
    /// Since it arrived here, ms (wall clock).
    pub age_ms: f64,
    /// How far the bridge's clock is past the plan's estimate, ms (the
    /// last status's stamp less the plan's state stamp).
    pub behind_ms: Option<f64>,
    /// The plan.
    #[serde(flatten)]
    pub plan: PlanView,
}

/// A simulation's truth in a frame.
#[derive(Debug, Clone, Serialize)]
pub struct TruthFrame {
    /// Since it arrived, ms.
    pub age_ms: f64,
    /// Simulated time, s.
    pub t: f64,
    /// x, y, phi, table frame (none once lost).
    pub disk: Option<[f64; 3]>,
    /// The batter's true angle, rad.
    pub theta: f64,
}

/// A goal sent from the page.
#[derive(Debug, Clone, Serialize)]
pub struct GoalFrame {
    /// Its sequence.
    pub sequence: u64,
    /// Its mode.
    pub mode: String,
    /// Echoed by the rig's status (`Some(false)`: not within
    /// [`GOAL_ACK_WITHIN`]); `None` while waiting.
    pub taken: Option<bool>,
    /// ms since it was sent.
    pub sent_ms_ago: f64,
}

/// A hopper in a frame.
#[derive(Debug, Clone, Serialize)]
pub struct HopperFrame {
    /// Its name.
    pub name: String,
    /// Token up or heard lately.
    pub present: bool,
    /// Its liveliness token.
    pub token: Option<bool>,
    /// The last estimate.
    pub estimate: Option<HopperEstimateFrame>,
    /// The last status.
    pub status: Option<HopperStatusFrame>,
}

/// A hopper's estimate in a frame.
#[derive(Debug, Clone, Serialize)]
pub struct HopperEstimateFrame {
    /// Since it arrived, ms.
    pub age_ms: f64,
    /// Hopper clock, s.
    pub stamp: f64,
    /// Centre of mass x, y and the body's angle.
    pub body: [f64; 3],
    /// xd, yd, phid.
    pub velocity: [f64; 3],
    /// The leg's world angle, rad.
    pub leg_angle: f64,
    /// Touchdowns so far.
    pub touchdowns: u64,
}

/// A hopper's status in a frame.
#[derive(Debug, Clone, Serialize)]
pub struct HopperStatusFrame {
    /// Since it arrived, ms.
    pub age_ms: f64,
    /// Touchdowns so far.
    pub touchdowns: u64,
    /// Stone last landed on (-1: none).
    pub stone: i64,
    /// Next foothold (-1: none).
    pub next_stone: i64,
    /// PLAN or FALLBACK.
    pub source: String,
    /// Commanded leg angle, rad.
    pub alpha: f64,
    /// Commanded restitution.
    pub restitution: f64,
    /// Flights on a plan.
    pub plans: u64,
    /// Flights on the fallback.
    pub fallbacks: u64,
    /// On the last stone.
    pub finished: bool,
    /// Fallen.
    pub fallen: bool,
    /// Active faults.
    pub faults: Vec<String>,
    /// The stones: left, right (none: unbounded), top.
    pub terrain: Vec<[Option<f64>; 3]>,
    /// The leg's length, cm.
    pub leg_length: Option<f64>,
    /// The hip's offset above the centre of mass, cm.
    pub hip_offset: Option<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost::Message;

    fn estimate(seq: u64, z: [f64; 6], bats: u64) -> Vec<u8> {
        pb::Estimate {
            sequence: seq,
            stamp: seq as f64 / 60.0,
            state: Some(proto::state_to_wire(&DiskState::from_array(z))),
            bats,
            goal: Some(pb::RigGoal {
                sequence: 3,
                mode: pb::RigMode::Juggle as i32,
                goal: Some(proto::state_to_wire(&DiskState::from_array([
                    35.0, 35.0, 0.0, 0.0, 0.0, 0.0,
                ]))),
                ..Default::default()
            }),
            pose: Some(pb::TablePose {
                x: 100.0,
                y: 0.0,
                facing: -1,
            }),
            ..Default::default()
        }
        .encode_to_vec()
    }

    #[test]
    fn keys_name_their_kind_and_node() {
        assert_eq!(
            Kind::of_key("flatland", "flatland/rig/sim/estimate"),
            Some((Kind::RigEstimate, "sim"))
        );
        assert_eq!(
            Kind::of_key("lab/a", "lab/a/hopper/h1/status"),
            Some((Kind::HopperStatus, "h1"))
        );
        assert_eq!(Kind::of_key("flatland", "flatland/rig/sim/goal"), None);
        assert_eq!(Kind::of_key("flatland", "flatland/rig/a/b/status"), None);
        assert_eq!(Kind::of_key("flatland", "other/rig/sim/status"), None);
    }

    #[test]
    fn an_estimate_is_drawn_in_the_table_frame() {
        let mut s = Scene::new("flatland");
        let now = Instant::now();
        s.ingest(
            "flatland/rig/r/estimate",
            &estimate(1, [10.0, 20.0, 0.5, 3.0, 0.0, 1.0], 0),
            now,
        );
        let f = s.snapshot(now, &FrameInfo::default());
        let e = f.rigs[0].estimate.as_ref().unwrap();
        // Mirrored batter at x = 100: x_table = 100 - 10, phi flips.
        assert_eq!(e.disk, [90.0, 20.0, -0.5]);
        assert_eq!(e.velocity, [-3.0, 0.0, -1.0]);
        assert_eq!(e.goal.unwrap()[..2], [65.0, 35.0]);
        assert!(f.rigs[0].present);
    }

    #[test]
    fn garbage_changes_nothing_but_the_counters() {
        let mut s = Scene::new("flatland");
        let now = Instant::now();
        s.ingest(
            "flatland/rig/r/estimate",
            &estimate(1, [10.0, 20.0, 0.5, 3.0, 0.0, 1.0], 0),
            now,
        );
        let before = serde_json::to_string(&s.snapshot(now, &FrameInfo::default()).rigs).unwrap();
        s.ingest("flatland/rig/r/estimate", &[0xff, 0x01, 0x02], now);
        s.ingest(
            "flatland/rig/r/estimate",
            &estimate(2, [f64::NAN, 20.0, 0.5, 3.0, 0.0, 1.0], 0),
            now,
        );
        s.ingest("flatland/rig/r/status", &[0x0a, 0xff], now);
        let bad = pb::RigStatus {
            theta: f64::INFINITY,
            ..Default::default()
        };
        s.ingest("flatland/rig/r/status", &bad.encode_to_vec(), now);
        s.ingest("flatland/rig/r/plan", &[1, 2, 3], now);
        s.ingest("flatland/rig/r/plan", &vec![0u8; 1 << 21], now);
        let after = serde_json::to_string(&s.snapshot(now, &FrameInfo::default()).rigs).unwrap();
        assert_eq!(before, after);
        let d = s.dropped();
        assert_eq!(d.malformed["rig estimate"], 2);
        assert_eq!(d.malformed["rig status"], 2);
        assert_eq!(d.malformed["rig plan"], 2);
        assert!(d.last_malformed.as_deref().unwrap().contains("rig plan"));
    }

    #[test]
    fn made_up_names_cannot_grow_the_scene() {
        let mut s = Scene::new("flatland");
        let now = Instant::now();
        let m = pb::RigStatus::default().encode_to_vec();
        for i in 0..(MAX_NODES + 50) {
            s.ingest(&format!("flatland/rig/r{i}/status"), &m, now);
        }
        s.ingest("flatland/rig/a\"b/status", &m, now);
        assert_eq!(s.rig_names().len(), MAX_NODES);
        assert_eq!(s.dropped().names_refused, 51);
    }

    #[test]
    fn the_apex_of_each_flight_is_found_from_the_estimates() {
        let mut s = Scene::new("flatland");
        let now = Instant::now();
        let g = DEFAULT_GRAVITY;
        // A flight after bat 1 from (60, 10) rising at 50 cm/s (mirrored
        // batter at 100: this is x = 40 on the table).
        let (x0, y0, xd, yd) = (60.0, 10.0, -5.0, 50.0);
        for i in 0..80 {
            let t = i as f64 / 60.0;
            let z = [
                x0 + xd * t,
                y0 + yd * t + 0.5 * g * t * t,
                0.0,
                xd,
                yd + g * t,
                0.0,
            ];
            s.ingest("flatland/rig/r/estimate", &estimate(i, z, 1), now);
        }
        let f = s.snapshot(now, &FrameInfo::default());
        let a = f.rigs[0].apexes.as_slice();
        assert_eq!(a.len(), 1, "{a:?}");
        let ta = -yd / g;
        let (ax, ay) = (x0 + xd * ta, y0 + 0.5 * yd * ta);
        assert!(
            (a[0].x - (100.0 - ax)).abs() < 0.01 && (a[0].y - ay).abs() < 0.01,
            "{a:?}"
        );
        assert!((a[0].error.unwrap() - (ax - 35.0).hypot(ay - 35.0)).abs() < 0.01);
        assert_eq!(a[0].bat, 1);
    }

    #[test]
    fn a_goal_is_taken_when_the_status_echoes_it_else_reported_not_taken() {
        let mut s = Scene::new("flatland");
        let t0 = Instant::now();
        s.ingest(
            "flatland/rig/r/status",
            &pb::RigStatus::default().encode_to_vec(),
            t0,
        );
        s.goal_sent("r", 7, "REACH", t0);
        let echo = pb::RigStatus {
            goal_sequence: 7,
            ..Default::default()
        };
        s.ingest("flatland/rig/r/status", &echo.encode_to_vec(), t0);
        let f = s.snapshot(t0, &FrameInfo::default());
        assert_eq!(f.rigs[0].goal_sent.as_ref().unwrap().taken, Some(true));
        s.goal_sent("r", 8, "STOP", t0);
        let f = s.snapshot(
            t0 + GOAL_ACK_WITHIN + Duration::from_millis(1),
            &FrameInfo::default(),
        );
        assert_eq!(f.rigs[0].goal_sent.as_ref().unwrap().taken, Some(false));
    }
}
