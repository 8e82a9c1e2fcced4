//! One bridge tick, with no I/O: read the rig, run the estimator and the
//! controller, and say what to publish. The zenoh glue ([`crate::node`])
//! and the benches drive this.
//!
//! On a table shared with a second batter, the camera's frames are in the
//! table's frame: the bridge maps each into its batter's frame by its pose
//! (`pose`), so the estimator, the estimates and every plan are in the
//! batter's own frame with the unchanged model. In RALLY the bridge decides
//! at each estimate it publishes, from that estimate alone and by the same
//! rule as the planner (`flatland_core::table::owner`), whether its batter
//! owns the disk; while it does not, it wants no plans and parks its batter
//! at `park_theta`, out of the way of a disk the partner is batting.

use flatland_core::TableBounds;
use flatland_core::table::{TablePose, owner};
use flatland_core::{DiskState, Params, ParamsSpec, flight};
use flatland_proto::rig::{ValidGoal, ValidRigPlan, validate_goal};
use flatland_proto::{self as proto, BatterState, Estimate, RigGoal, RigMode, RigStatus};
use serde::{Deserialize, Serialize};

use crate::control::{Controller, ControllerConfig, Phase, Refusal};
use crate::estimator::{Estimator, EstimatorConfig};
use crate::rig::{Frame, Joint, RigFault};
use crate::traj::Segment;
use flatland_core::contact::{on_batter, relative};

/// The bridge's configuration (TOML table `[bridge]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeConfig {
    /// The rig's name in its keys, `<prefix>/rig/<rig>/...`.
    pub rig: String,
    /// Key-expression prefix.
    pub prefix: String,
    /// Control loop rate, Hz.
    pub tick_hz: f64,
    /// The loop thread's `SCHED_FIFO` priority, 1 to 99; 0 asks for the
    /// normal policy; none (the default) takes the rig's
    /// ([`crate::Rig::default_realtime_priority`]: 50 for the UDP rig, 0
    /// for a simulated one). Refused (not root, no `CAP_SYS_NICE`, no
    /// rtprio limit), the loop runs at the normal policy and warns once
    /// ([`crate::realtime`]); [`crate::LoopReport::scheduling`] says which.
    pub realtime_priority: Option<u8>,
    /// Estimates per second (at most one per camera frame, and predicted
    /// ones when frames are missing).
    pub estimate_hz: f64,
    /// Status messages per second.
    pub status_hz: f64,
    /// No camera frame for this long: the disk is lost, estimates stop, s.
    pub lost_after: f64,
    /// The model the estimator predicts with (the planner's, by default).
    pub params: ParamsSpec,
    /// Estimator noise.
    pub estimator: EstimatorConfig,
    /// Controller gains, limits, watchdog.
    pub controller: ControllerConfig,
    /// The batter's pose on the table; the camera's frames are in the
    /// table's frame (the origin facing +x: the frames are the batter's).
    pub pose: TablePose,
    /// RALLY: where the batter waits while the partner owns the disk, rad
    /// (below the horizontal: clear of a disk in flight above it).
    pub park_theta: f64,
    /// The table the disk flies on, in the table's frame, cm: sent with
    /// every estimate so the planner keeps its plans on it. A side left out
    /// of a config file takes the simulated table's value; `inf` (TOML) is
    /// no edge.
    pub table: TableBounds,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        Self {
            rig: "sim".into(),
            prefix: "flatland".into(),
            tick_hz: 1000.0,
            realtime_priority: None,
            estimate_hz: 60.0,
            status_hz: 50.0,
            lost_after: 0.5,
            params: ParamsSpec::default(),
            estimator: EstimatorConfig::default(),
            controller: ControllerConfig::default(),
            pose: TablePose::ORIGIN,
            park_theta: -0.5,
            table: TableBounds::SIMULATED,
        }
    }
}

impl BridgeConfig {
    /// Check the values.
    pub fn validate(&self) -> Result<Params, String> {
        if self.rig.is_empty() || self.rig.contains(['/', '*', '$', '?', '#']) {
            return Err(format!(
                "rig name {:?} must be one plain key chunk",
                self.rig
            ));
        }
        if self.prefix.is_empty()
            || self.prefix.contains(['*', '$', '?', '#'])
            || self.prefix.ends_with('/')
        {
            return Err(format!(
                "prefix {:?} is not a plain key expression",
                self.prefix
            ));
        }
        if ![
            self.tick_hz,
            self.estimate_hz,
            self.status_hz,
            self.lost_after,
        ]
        .iter()
        .all(|v| v.is_finite() && *v > 0.0)
        {
            return Err("tick_hz, estimate_hz, status_hz and lost_after must be > 0".into());
        }
        crate::realtime::check_priority(self.realtime_priority)?;
        self.controller.validate()?;
        self.pose.validate().map_err(|e| e.to_string())?;
        self.table.validate().map_err(|e| format!("table: {e}"))?;
        if !(self.park_theta.abs() < self.controller.theta_max) {
            return Err(format!(
                "park_theta {} must be inside the controller's theta_max {}",
                self.park_theta, self.controller.theta_max
            ));
        }
        self.params.validate().map_err(|e| e.to_string())
    }

    /// `<prefix>/rig/<rig>/<what>`.
    pub fn key(&self, what: &str) -> String {
        format!("{}/rig/{}/{what}", self.prefix, self.rig)
    }
}

/// What one tick produced.
#[derive(Debug, Clone, Default)]
pub struct TickOutput {
    /// Torque to apply, N m.
    pub torque: f64,
    /// An estimate to publish.
    pub estimate: Option<Estimate>,
    /// A status to publish.
    pub status: Option<RigStatus>,
    /// The estimator registered a bat this tick.
    pub batted: bool,
}

/// The bridge's state between ticks.
#[derive(Debug)]
pub struct BridgeCore {
    cfg: BridgeConfig,
    params: Params,
    estimator: Estimator,
    controller: Controller,
    goal: ValidGoal,
    estimate_sequence: u64,
    status_sequence: u64,
    last_estimate: f64,
    last_status: f64,
    disk_lost: bool,
    last_joint: Option<Joint>,
    last_refusal: Option<(f64, String)>,
    last_torque: f64,
    tracking_error: f64,
    theta_desired: f64,
    /// (sequence, stamp) of recent estimates, to time plans against the
    /// estimate they answer.
    sent: [(u64, f64); SENT_KEPT],
    /// Phase, faults, disk-lost and parked of the last status, to send a status
    /// as soon as any changes.
    last_shown: Option<(Phase, crate::control::Faults, bool, bool)>,
    /// Random per run, echoed by plans.
    epoch: u64,
    /// Plans refused before the controller saw them (another epoch).
    refused_other: u64,
    /// RALLY: the partner owns the disk (by the last estimate published);
    /// the batter is parked.
    parked: bool,
    /// Plans refused, by kind ([`Refusal::kind`]).
    refusals: std::collections::BTreeMap<&'static str, u64>,
}

/// Estimates remembered for timing plans (two seconds at 60 Hz).
const SENT_KEPT: usize = 128;

impl BridgeCore {
    /// A bridge at rig time `now`, holding the batter.
    pub fn new(cfg: BridgeConfig, now: f64, joint: Joint) -> Result<Self, String> {
        let params = cfg.validate()?;
        let estimator = Estimator::new(cfg.estimator.clone(), params);
        let controller = Controller::new(cfg.controller.clone(), now, joint);
        let goal = validate_goal(&RigGoal::default()).map_err(|e| e.to_string())?;
        Ok(Self {
            cfg,
            params,
            estimator,
            controller,
            goal,
            estimate_sequence: 0,
            status_sequence: 0,
            last_estimate: f64::NEG_INFINITY,
            last_status: f64::NEG_INFINITY,
            disk_lost: false,
            last_joint: Some(joint),
            last_refusal: None,
            last_torque: 0.0,
            tracking_error: 0.0,
            theta_desired: joint.theta,
            sent: [(0, f64::NAN); SENT_KEPT],
            last_shown: None,
            epoch: fresh_epoch(),
            refused_other: 0,
            parked: false,
            refusals: std::collections::BTreeMap::new(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &BridgeConfig {
        &self.cfg
    }

    /// The controller (phase, faults, counts).
    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    /// The estimator.
    pub fn estimator(&self) -> &Estimator {
        &self.estimator
    }

    /// The goal held.
    pub fn goal(&self) -> &ValidGoal {
        &self.goal
    }

    /// The stamp of recent estimate `sequence`, if it is still remembered.
    pub fn estimate_stamp(&self, sequence: u64) -> Option<f64> {
        let (s, t) = self.sent[(sequence as usize) % SENT_KEPT];
        (s == sequence && sequence > 0).then_some(t)
    }

    /// A new goal from a client.
    pub fn set_goal(&mut self, goal: ValidGoal, now: f64) {
        tracing::info!(rig = %self.cfg.rig, mode = ?goal.mode, sequence = goal.sequence, "goal");
        self.goal = goal;
        // A rally starts parked until an estimate gives this batter the disk.
        self.parked = self.goal.mode == RigMode::Rally;
        self.controller.set_wants_plans(self.wants_plans(), now);
        if self.parked {
            self.controller.park(now, self.cfg.park_theta);
        }
    }

    fn wants_plans(&self) -> bool {
        let batting = match self.goal.mode {
            RigMode::Juggle | RigMode::Reach => true,
            RigMode::Rally => !self.parked,
            RigMode::Unspecified | RigMode::Stop => false,
        };
        batting && !self.disk_lost
    }

    /// RALLY: whether the partner owns the disk, so the batter is parked.
    pub fn parked(&self) -> bool {
        self.parked
    }

    /// RALLY: who owns the disk at `z` (this batter's frame), by the rule
    /// the planner uses; `None` outside a rally.
    fn owns(&self, z: &DiskState) -> Option<bool> {
        let r = self.goal.rally.as_ref()?;
        let zt = self.cfg.pose.to_table(z);
        Some(owner(&self.params, &zt, &self.cfg.pose, &r.partner_pose) == 0)
    }

    /// Plans applied and refused.
    pub fn counts(&self) -> (u64, u64) {
        let (a, r) = self.controller.counts();
        (a, r + self.refused_other)
    }

    /// The longest planner silence while plans were wanted, s (see
    /// [`crate::Controller::longest_silence`]).
    pub fn longest_silence(&self) -> f64 {
        self.controller.longest_silence()
    }

    /// The wall-clock time the coming tick took (see
    /// [`crate::Controller::wall_elapsed`]).
    pub fn wall_elapsed(&mut self, dt: f64) {
        self.controller.wall_elapsed(dt);
    }

    /// Plans refused so far, by kind.
    pub fn refusals(&self) -> &std::collections::BTreeMap<&'static str, u64> {
        &self.refusals
    }

    /// This bridge run's epoch.
    pub fn epoch(&self) -> u64 {
        self.epoch
    }

    /// A plan from the planner. Refused, among other reasons, when the
    /// batter on its way to the plan's first bat would meet the disk (as
    /// the estimator predicts its flight) before it: the planning model
    /// does not see the batter between bats.
    pub fn offer_plan(&mut self, plan: &ValidRigPlan, now: f64) -> Result<(), Refusal> {
        if plan.bridge_epoch != self.epoch {
            let e = Refusal::OtherEpoch(plan.bridge_epoch);
            self.refused_other += 1;
            *self.refusals.entry(e.kind()).or_default() += 1;
            self.last_refusal = Some((now, e.to_string()));
            return Err(e);
        }
        let joint = self.last_joint.unwrap_or_default();
        let disk = self.estimator.state().map(|z| (self.estimator.time(), z));
        let (params, length) = (self.params, self.cfg.estimator.batter_length);
        let dwell = self.cfg.controller.dwell;
        let early = |seg: &Segment, bat: f64| {
            let (t0, z0) = disk?;
            // From a few ticks ahead (a disk just batted is still close) to
            // the start of the bat's window, every 2 ms.
            let end = bat - dwell - 0.005;
            let mut t = now + 0.005;
            while t < end {
                let z = flight(&params, &z0, t - t0);
                let r = relative(&params, seg.at(t).theta, &z);
                if r.gap <= 0.0 && on_batter(r.along, length) {
                    return Some(t);
                }
                t += 0.002;
            }
            None
        };
        let r = self.controller.offer_checked(plan, now, joint, early);
        if let Err(e) = &r {
            *self.refusals.entry(e.kind()).or_default() += 1;
            tracing::debug!(rig = %self.cfg.rig, "plan refused: {e}");
            self.last_refusal = Some((now, e.to_string()));
        }
        r
    }

    /// One control tick at rig time `now`.
    pub fn tick(
        &mut self,
        now: f64,
        joint: Result<Joint, RigFault>,
        frames: impl IntoIterator<Item = Frame>,
    ) -> TickOutput {
        let joint = joint.ok();
        self.last_joint = joint.or(self.last_joint);
        let mut batted = false;
        if let Some(j) = joint {
            batted = self.estimator.predict(now, j).is_some();
        }
        let mut fresh = false;
        let pose = self.cfg.pose;
        for f in frames {
            fresh |= self.estimator.measure(&frame_to_batter(&pose, &f));
        }
        // The disk is lost when the camera has not seen it for too long.
        let age = self
            .estimator
            .last_frame()
            .map_or(f64::INFINITY, |t| now - t);
        let lost = age > self.cfg.lost_after;
        if lost != self.disk_lost {
            if lost && self.estimator.state().is_some() {
                tracing::warn!(rig = %self.cfg.rig, "disk lost: no camera frame for {age:.2} s");
                self.estimator.reset();
            }
            self.disk_lost = lost;
            self.controller.set_wants_plans(self.wants_plans(), now);
        }
        let cmd = self.controller.tick(now, joint);
        self.last_torque = cmd.torque;
        self.theta_desired = cmd.reference.theta;
        if let Some(j) = joint {
            self.tracking_error = (j.theta - cmd.reference.theta).abs();
        }
        let mut out = TickOutput {
            torque: cmd.torque,
            batted,
            ..TickOutput::default()
        };
        // Publish an estimate per frame, and predicted ones while frames
        // are missing; none when the disk is lost or not yet seen enough.
        let period = 1.0 / self.cfg.estimate_hz;
        let due = fresh && now - self.last_estimate >= 0.5 * period
            || now - self.last_estimate >= 1.5 * period
            || batted;
        if due && !lost {
            if let Some(z) = self.estimator.state() {
                if let Some(own) = self.owns(&z) {
                    if own == self.parked {
                        self.parked = !own;
                        tracing::debug!(rig = %self.cfg.rig, own, "rally: ownership");
                        self.controller.set_wants_plans(self.wants_plans(), now);
                        if self.parked {
                            self.controller.park(now, self.cfg.park_theta);
                        }
                    }
                }
                self.estimate_sequence += 1;
                self.last_estimate = now;
                self.controller.estimate_published();
                self.sent[(self.estimate_sequence as usize) % SENT_KEPT] =
                    (self.estimate_sequence, now);
                out.estimate = Some(Estimate {
                    sequence: self.estimate_sequence,
                    stamp: now,
                    state: Some(proto::state_to_wire(&z)),
                    measurement_age: age.max(0.0),
                    bats: self.estimator.bats(),
                    goal: Some(self.goal.wire.clone()),
                    bridge_epoch: self.epoch,
                    pose: Some(proto::rig::pose_to_wire(&self.cfg.pose)),
                    table: Some(proto::table_to_wire(&self.cfg.table)),
                    planner_id: self.controller.incumbent().to_string(),
                    planner_silent: self.controller.faults().planner_silent,
                });
            }
        }
        // A status at each bat, on every change of phase or faults, and at
        // the status rate in between.
        let shown = (
            self.controller.phase(),
            self.controller.faults(),
            self.disk_lost,
            self.parked,
        );
        let changed = self.last_shown != Some(shown);
        if batted || changed || now - self.last_status >= 1.0 / self.cfg.status_hz {
            self.last_shown = Some(shown);
            self.last_status = now;
            out.status = Some(self.status(now, joint));
        }
        out
    }

    /// The status message for `now`.
    pub fn status(&mut self, now: f64, joint: Option<Joint>) -> RigStatus {
        self.status_sequence += 1;
        let j = joint.or(self.last_joint).unwrap_or_default();
        let f = self.controller.faults();
        let mut faults = Vec::new();
        if f.planner_silent {
            let doing = if self.controller.phase() == crate::control::Phase::Hold {
                "holding"
            } else {
                "making the bat in hand, then holding"
            };
            faults.push(format!(
                "no plan for more than {:.0} ms: {doing}",
                self.cfg.controller.plan_timeout * 1e3
            ));
        }
        if f.encoder {
            faults.push("encoder silent: no torque".into());
        }
        if self.disk_lost
            && matches!(
                self.goal.mode,
                RigMode::Juggle | RigMode::Reach | RigMode::Rally
            )
        {
            faults.push(format!(
                "disk lost: no camera frame for over {:.1} s",
                self.cfg.lost_after
            ));
        }
        if let Some((t, why)) = &self.last_refusal {
            if now - t < 0.5 {
                faults.push(format!("plan refused: {why}"));
            }
        }
        let (applied, refused) = self.counts();
        RigStatus {
            sequence: self.status_sequence,
            stamp: now,
            batter: match self.controller.phase() {
                Phase::Hold => BatterState::Hold,
                Phase::Tracking => BatterState::Tracking,
                Phase::Recover => BatterState::Recover,
            } as i32,
            theta: j.theta,
            theta_dot: j.theta_dot,
            tracking_error: self.tracking_error,
            bats: self.estimator.bats(),
            faults,
            plan_sequence: self.controller.plan_estimate().unwrap_or(0),
            theta_desired: self.theta_desired,
            torque: self.last_torque,
            plans_applied: applied,
            plans_refused: refused,
            mode: self.goal.mode as i32,
            goal_sequence: self.goal.sequence,
            last_impact_error: self.controller.last_impact_error().unwrap_or(0.0),
            bridge_epoch: self.epoch,
            pose: Some(proto::rig::pose_to_wire(&self.cfg.pose)),
            parked: self.parked,
        }
    }
}

/// A camera frame in the table's frame, in the batter's at `pose`.
fn frame_to_batter(pose: &TablePose, f: &Frame) -> Frame {
    let z = pose.to_batter(&DiskState {
        x: f.x,
        y: f.y,
        phi: f.phi,
        ..DiskState::default()
    });
    Frame {
        stamp: f.stamp,
        x: z.x,
        y: z.y,
        phi: z.phi,
    }
}

/// A number unlikely to repeat across runs: the wall clock's nanoseconds
/// mixed with the process id and a hasher's random keys.
fn fresh_epoch() -> u64 {
    use std::hash::{BuildHasher, Hasher};
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    h.write_u64(nanos);
    h.write_u32(std::process::id());
    h.finish().max(1)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use flatland_proto::{TablePlace, TablePose as WirePose};

    #[test]
    fn realtime_priority_is_one_to_99_or_0_for_none() {
        assert_eq!(BridgeConfig::default().realtime_priority, None);
        for p in [0, 1, 99] {
            let cfg = BridgeConfig {
                realtime_priority: Some(p),
                ..BridgeConfig::default()
            };
            assert!(cfg.validate().is_ok(), "{p}");
        }
        let parsed: BridgeConfig = serde_json::from_str(r#"{"realtime_priority": 20}"#).unwrap();
        assert_eq!(parsed.realtime_priority, Some(20));
        let cfg = BridgeConfig {
            realtime_priority: Some(100),
            ..BridgeConfig::default()
        };
        let e = cfg.validate().unwrap_err();
        assert!(e.contains("realtime_priority 100"), "{e}");
        assert!(BridgeCore::new(cfg, 0.0, Joint::default()).is_err());
    }

    /// A bridge for the right batter (pivot 150, facing -x) of a rally with
    /// the paper's batter at the origin.
    fn right_rig() -> BridgeCore {
        let cfg = BridgeConfig {
            rig: "right".into(),
            pose: TablePose::new(150.0, 0.0, -1.0).unwrap(),
            ..BridgeConfig::default()
        };
        let mut core = BridgeCore::new(cfg, 0.0, Joint::default()).unwrap();
        let goal = RigGoal {
            sequence: 1,
            mode: RigMode::Rally as i32,
            goal: Some(proto::state_to_wire(&DiskState {
                x: 55.0,
                y: 35.0,
                ..DiskState::default()
            })),
            partner: "left".into(),
            partner_pose: Some(WirePose {
                x: 0.0,
                y: 0.0,
                facing: 1,
            }),
            pass_to: Some(TablePlace { x: 55.0, y: 35.0 }),
            ..RigGoal::default()
        };
        core.set_goal(validate_goal(&goal).unwrap(), 0.0);
        core
    }

    /// Tick `core` for `seconds` at 1 kHz with a 60 Hz camera (20 ms late)
    /// on a disk thrown from `z0` (table frame, no batter in its way);
    /// returns the estimates published.
    fn fly(core: &mut BridgeCore, z0: [f64; 6], seconds: f64) -> Vec<Estimate> {
        let params = Params::paper();
        let z0 = DiskState::from_array(z0);
        let mut out = Vec::new();
        let mut next_frame = 0;
        for k in 1..=(seconds * 1000.0) as usize {
            let now = k as f64 * 1e-3;
            let mut frames = Vec::new();
            while f64::from(next_frame) / 60.0 + 0.02 <= now {
                let t = f64::from(next_frame) / 60.0;
                let z = flight(&params, &z0, t);
                frames.push(Frame {
                    stamp: t,
                    x: z.x,
                    y: z.y,
                    phi: z.phi,
                });
                next_frame += 1;
            }
            let theta = core.theta_desired;
            let tick = core.tick(
                now,
                Ok(Joint {
                    theta,
                    theta_dot: 0.0,
                }),
                frames,
            );
            out.extend(tick.estimate);
        }
        out
    }

    #[test]
    fn a_mirrored_rig_estimates_in_its_own_frame_and_parks_while_the_partner_owns_the_disk() {
        // Over the partner's half, rising toward an apex at x = 40 on the
        // table: the partner's disk.
        let mut core = right_rig();
        assert!(core.parked(), "a rally starts parked");
        let est = fly(&mut core, [30.0, 60.0, 0.3, 10.0, 0.0, 0.0], 0.6);
        let last = est.last().unwrap();
        let z = proto::state_from_wire(last.state.as_ref().unwrap());
        // In the right batter's frame: x_b = -(x - 150), xd_b = -xd.
        let truth = flight(
            &Params::paper(),
            &DiskState::from_array([30.0, 60.0, 0.3, 10.0, 0.0, 0.0]),
            last.stamp,
        );
        assert!((z.x - (150.0 - truth.x)).abs() < 0.05, "{z:?} vs {truth:?}");
        assert!((z.xd + truth.xd).abs() < 0.5 && (z.phi + truth.phi).abs() < 0.05);
        assert_eq!(last.pose.as_ref().unwrap().facing, -1);
        assert!(core.parked());
        assert!((core.theta_desired - core.cfg.park_theta).abs() < 1e-9);
        assert!(!core.controller().faults().planner_silent);
        // Over its own half: its disk, plans wanted, no longer parked.
        let mut core = right_rig();
        fly(&mut core, [100.0, 60.0, 0.0, -5.0, 0.0, 0.0], 0.4);
        assert!(!core.parked());
        assert!(!core.status(0.4, None).parked);
    }
}
