//! Batter control: which plan runs, the reference it gives, the PD +
//! feedforward torque, and the watchdog. Pure: time and readings are
//! arguments, so the same code runs the simulator, the real rig and tests.
//!
//! Decisions (the paper's 4.4 says only "cubic, PD, feedforward"):
//! - A new plan's cubic starts from the reference the batter is following
//!   now, not the encoder, so plans arriving at 60 Hz do not inject encoder
//!   noise into the reference; when the batter is more than
//!   `resync_error` off that reference it starts from the encoder.
//! - A cubic the motor cannot follow (torque, speed or angle beyond the
//!   usable fraction of the limits) is refused, and the batter keeps its
//!   current reference.
//! - The cubic ends `dwell` (20 ms) before the planned impact, at the
//!   bat's velocity, and the batter keeps that velocity until `dwell`
//!   after it. The disk never meets the batter at exactly the planned time
//!   (the estimate is off by a millimetre or so); with the plain cubic the
//!   batter is still accelerating at impact, and a 2 ms timing error came
//!   out as 0.03 rad/s of batter velocity error (measured on the offline
//!   loop), which the impact turns into cm/s. At constant velocity through
//!   the window, an early or late contact meets the planned velocity.
//! - After the last planned bat the batter brakes to rest (RECOVER) and
//!   waits for the next plan, which the planner sends once it sees the bat.
//! - The watchdog: no plan message for `plan_timeout` while a goal wants
//!   plans raises a fault (planner silent). The plan in hand was checked
//!   against the motor when accepted and is valid to its next bat (the
//!   planner's `valid_until`: later bats depend on impacts not yet seen), so
//!   a batter tracking it still makes that bat if it is at most
//!   `finish_within` ahead, then brakes to rest and holds (RECOVER, then a
//!   controlled HOLD); otherwise it holds at once. The next acceptable plan
//!   resumes tracking. An outage shorter than the flight to the next bat
//!   (a stall, a router restart) then costs the juggle nothing; holding at
//!   once dropped the disk onto a still batter, which can bat it off the
//!   table (seen with a 0.5 s router restart: the disk left at x = 120 cm).
//!   This is DESIGN.md's "runs the last valid plan and holds safely when
//!   plans go stale". The silence
//!   is counted from the first estimate the bridge published that no plan
//!   message has followed ([`Controller::estimate_published`]), or from the
//!   moment plans are wanted, not from the last plan message, and it is
//!   counted in loop time: each tick adds the time since the previous one,
//!   but a gap between ticks adds at most [`MAX_SILENT_GAP`]. A bridge that
//!   was itself descheduled (its loop, or its whole process, stopped) could
//!   neither publish nor hear anything meanwhile; tripping on its own stall
//!   would hold a batter whose planner is healthy (seen in CI on a loaded
//!   2-core machine: loop stalls of 61 and 160 ms against the 60 ms
//!   timeout, with the planner in the same process). A planner that dies
//!   while the loop runs is still seen within `plan_timeout` plus one
//!   estimate period.
//! - A loop whose clock can run ahead of the wall (a simulated rig that
//!   fell behind runs its ticks back to back to catch up, so 80 ms of rig
//!   time pass in a few ms of wall time, in which no planner could answer)
//!   tells the controller the wall time each tick took
//!   ([`Controller::wall_elapsed`]); a tick then adds the smaller of the
//!   two. Seen in CI: an 83 ms stall of the simulated rig's loop, caught up
//!   in a burst, held a batter whose planner answered every estimate.

use flatland_proto::rig::{BatTarget, ValidRigPlan};
use serde::{Deserialize, Serialize};

use crate::rig::Joint;
use crate::traj::{Brake, Cubic, Reference, Segment};

/// The motor's limits as the controller respects them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// Motor inertia as the controller believes it, kg m^2.
    pub inertia: f64,
    /// Viscous friction as the controller believes it, N m s/rad.
    pub damping: f64,
    /// Torque limit, N m: never commanded beyond.
    pub torque_max: f64,
    /// Speed limit, rad/s.
    pub speed_max: f64,
    /// Angle limit (inside the hard stops), rad.
    pub theta_max: f64,
    /// Fraction of the torque and speed limits a planned cubic may use;
    /// the rest is for the feedback.
    pub usable: f64,
    /// Braking deceleration, rad/s^2.
    pub brake_decel: f64,
    /// Proportional gain, 1/s^2.
    pub kp: f64,
    /// Derivative gain, 1/s.
    pub kd: f64,
    /// Start a new cubic from the encoder when this far off the reference, rad.
    pub resync_error: f64,
    /// No plan for this long after an estimate asked for one: the
    /// planner is silent (a fault), s.
    pub plan_timeout: f64,
    /// With the planner silent, the batter still makes the next bat of the
    /// plan it runs if that bat is at most this far ahead, then brakes
    /// and holds; 0: hold at once, s (see the module docs).
    pub finish_within: f64,
    /// A plan whose first bat is sooner than this is refused as past, s.
    pub min_lead: f64,
    /// The batter moves at the bat's velocity for this long before and
    /// after the planned impact, s (see the module docs).
    pub dwell: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        // Natural frequency 50 rad/s, damping ratio 1.
        Self {
            inertia: 0.05,
            damping: 0.02,
            torque_max: 12.0,
            speed_max: 8.0,
            theta_max: 1.1,
            usable: 0.7,
            brake_decel: 60.0,
            kp: 2500.0,
            kd: 100.0,
            resync_error: 0.05,
            plan_timeout: 0.06,
            finish_within: 2.0,
            min_lead: 0.005,
            dwell: 0.02,
        }
    }
}

impl ControllerConfig {
    /// Check the values.
    pub fn validate(&self) -> Result<(), String> {
        let pos = [
            self.inertia,
            self.torque_max,
            self.speed_max,
            self.theta_max,
            self.brake_decel,
            self.kp,
            self.kd,
            self.resync_error,
            self.plan_timeout,
        ];
        let ok = pos.iter().all(|v| v.is_finite() && *v > 0.0)
            && self.damping >= 0.0
            && self.min_lead >= 0.0
            && self.finish_within.is_finite()
            && self.finish_within >= 0.0
            && self.dwell >= 0.0
            && self.usable > 0.0
            && self.usable <= 1.0;
        if !ok {
            return Err(
                "controller: gains, limits and timeouts must be positive; usable in (0, 1]".into(),
            );
        }
        if self.brake_decel * self.inertia > self.torque_max * self.usable {
            return Err("controller: brake_decel needs more torque than usable".into());
        }
        Ok(())
    }
}

/// What the batter is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Phase {
    /// Controlled hold: no plan to follow.
    Hold,
    /// Following a cubic to the next bat.
    Tracking,
    /// Just batted: braking, waiting for the next plan.
    Recover,
}

/// Why a plan was not applied.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Refusal {
    /// From the same or an older estimate than the plan running.
    #[error("plan for estimate {got} is not newer than {have}")]
    NotNewer {
        /// Estimate of the plan running.
        have: u64,
        /// Estimate of the plan offered.
        got: u64,
    },
    /// Its first bat is already past (or too close to reach).
    #[error("first bat at {bat:.3} s is past (now {now:.3} s)")]
    Past {
        /// The bat's time.
        bat: f64,
        /// Now.
        now: f64,
    },
    /// The batter cannot get there within the motor's limits.
    #[error("beyond the motor: {0}")]
    Motor(String),
    /// On its way to the bat the batter would meet the disk early.
    #[error("the batter would meet the disk {0:.3} s early")]
    EarlyContact(f64),
    /// The goal says hold.
    #[error("the rig is stopped")]
    Stopped,
    /// Answers an estimate of another bridge run (a restart).
    #[error("plan for bridge epoch {0}, not this run's")]
    OtherEpoch(u64),
}

impl Refusal {
    /// The kind, for counting: "not newer", "past", "motor", "early
    /// contact", "stopped", "other epoch".
    pub fn kind(&self) -> &'static str {
        match self {
            Refusal::NotNewer { .. } => "not newer",
            Refusal::Past { .. } => "past",
            Refusal::Motor(_) => "motor",
            Refusal::EarlyContact(_) => "early contact",
            Refusal::Stopped => "stopped",
            Refusal::OtherEpoch(_) => "other epoch",
        }
    }
}

/// Faults the controller raises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct Faults {
    /// No plan for longer than the timeout.
    pub planner_silent: bool,
    /// The encoder gave no reading.
    pub encoder: bool,
}

/// The torque and what it came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// N m, within the limit.
    pub torque: f64,
    /// The reference followed.
    pub reference: Reference,
}

/// The most one gap between ticks counts toward the planner's silence, s
/// (see the module docs): ten ticks at 1 kHz.
pub const MAX_SILENT_GAP: f64 = 0.01;

/// The controller.
#[derive(Debug, Clone)]
pub struct Controller {
    cfg: ControllerConfig,
    phase: Phase,
    segment: Segment,
    /// Bats still ahead in the plan running, time order.
    ahead: Vec<BatTarget>,
    plan_estimate: Option<u64>,
    /// The planner's silence so far, loop time, s: counting since the first
    /// estimate published after the last plan message, or the moment plans
    /// were wanted; `None` while nothing is owed.
    silence: Option<f64>,
    /// The longest silence seen while plans were wanted, loop time, s.
    longest_silence: f64,
    /// The wall time the coming tick took, when the loop gives it
    /// ([`Controller::wall_elapsed`]).
    wall_gap: Option<f64>,
    /// The planner whose plan was applied last ("" before the first).
    incumbent: String,
    /// The previous tick's time.
    last_tick: Option<f64>,
    wants_plans: bool,
    faults: Faults,
    applied: u64,
    refused: u64,
    last_impact_error: Option<f64>,
    last_reference: Reference,
}

impl Controller {
    /// A controller holding the batter where it is at `now`.
    pub fn new(cfg: ControllerConfig, now: f64, joint: Joint) -> Self {
        let start = Reference {
            theta: joint.theta,
            theta_dot: joint.theta_dot,
            theta_ddot: 0.0,
        };
        let brake = Brake::new(now, start, cfg.brake_decel);
        Self {
            cfg,
            phase: Phase::Hold,
            segment: Segment::Brake(brake),
            ahead: Vec::new(),
            plan_estimate: None,
            silence: None,
            longest_silence: 0.0,
            wall_gap: None,
            incumbent: String::new(),
            last_tick: None,
            wants_plans: false,
            faults: Faults::default(),
            applied: 0,
            refused: 0,
            last_impact_error: None,
            last_reference: start,
        }
    }

    /// The phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Active faults.
    pub fn faults(&self) -> Faults {
        self.faults
    }

    /// The configuration.
    pub fn config(&self) -> &ControllerConfig {
        &self.cfg
    }

    /// Estimate sequence of the plan running (or last run).
    pub fn plan_estimate(&self) -> Option<u64> {
        self.plan_estimate
    }

    /// Plans applied and refused.
    pub fn counts(&self) -> (u64, u64) {
        (self.applied, self.refused)
    }

    /// The planner whose plan was applied last ("" before the first): the
    /// rig's incumbent, which estimates name so that one planner keeps the
    /// rig.
    pub fn incumbent(&self) -> &str {
        &self.incumbent
    }

    /// The longest the planner has been silent while plans were wanted, as
    /// the watchdog counts it (loop time, s): how close a run came to a
    /// hold for want of a plan.
    pub fn longest_silence(&self) -> f64 {
        self.longest_silence
    }

    /// |theta - planned theta| at the last bat, rad.
    pub fn last_impact_error(&self) -> Option<f64> {
        self.last_impact_error
    }

    /// The next bat ahead.
    pub fn next_bat(&self) -> Option<BatTarget> {
        self.ahead.first().copied()
    }

    /// Whether the goal wants plans (JUGGLE, REACH). When it does not, the
    /// batter holds without a fault and plans are refused.
    pub fn set_wants_plans(&mut self, wants: bool, now: f64) {
        if wants && !self.wants_plans {
            // The watchdog counts from the moment plans are wanted.
            self.silence = Some(0.0);
        }
        if !wants && self.phase != Phase::Hold {
            self.hold(now);
        }
        self.wants_plans = wants;
        if !wants {
            self.faults.planner_silent = false;
        }
    }

    /// The bridge published an estimate: the planner owes a plan from here
    /// on, and the watchdog counts its silence from the first such estimate
    /// that no plan message has followed.
    pub fn estimate_published(&mut self) {
        if self.silence.is_none() {
            self.silence = Some(0.0);
        }
    }

    /// The wall-clock time since the previous tick, s, given before a
    /// tick by a loop whose clock can run ahead of the wall (a simulation
    /// catching up after a stall): that tick adds the smaller of its loop
    /// time and this to the planner's silence (see the module docs). A
    /// non-finite or negative value is ignored.
    pub fn wall_elapsed(&mut self, dt: f64) {
        self.wall_gap = (dt.is_finite() && dt >= 0.0).then_some(dt);
    }

    /// Park the batter at rest at `theta`, out of the way of a disk another
    /// batter owns: a cubic from the reference now to `theta` at rest, as
    /// quick as the usable torque and speed allow (0.2 s, doubled until it
    /// fits), then held there. With plans not wanted (call
    /// [`Controller::set_wants_plans`] first) it stays parked until plans
    /// are wanted and one is accepted. An angle past the limit is clamped
    /// inside it.
    pub fn park(&mut self, now: f64, theta: f64) {
        let theta = theta.clamp(-0.95 * self.cfg.theta_max, 0.95 * self.cfg.theta_max);
        let start = self.segment.at(now);
        let mut span = 0.2;
        for _ in 0..6 {
            if let Some(c) = Cubic::new(now, start, now + span, theta, 0.0) {
                if self.motor_ok(&c).is_ok() {
                    self.segment = Segment::Cubic(c);
                    self.ahead.clear();
                    self.phase = Phase::Hold;
                    return;
                }
            }
            span *= 2.0;
        }
        self.hold(now);
    }

    fn hold(&mut self, now: f64) {
        self.segment = Segment::Brake(Brake::new(now, self.last_reference, self.cfg.brake_decel));
        self.ahead.clear();
        self.phase = Phase::Hold;
    }

    /// Offer a plan received at `now`, the batter at `joint`.
    pub fn offer(&mut self, plan: &ValidRigPlan, now: f64, joint: Joint) -> Result<(), Refusal> {
        self.offer_checked(plan, now, joint, |_, _| None)
    }

    /// [`Controller::offer`], with `early(cubic, bat_time)` saying when (if
    /// ever) the batter, following the new reference, would meet the disk
    /// before the bat; such a plan is refused.
    pub fn offer_checked(
        &mut self,
        plan: &ValidRigPlan,
        now: f64,
        joint: Joint,
        early: impl FnOnce(&Segment, f64) -> Option<f64>,
    ) -> Result<(), Refusal> {
        let r = self.try_offer(plan, now, joint, early);
        match &r {
            Ok(()) => {
                self.applied += 1;
                if self.incumbent != plan.planner_id {
                    tracing::info!(planner = %plan.planner_id, "plans from a new planner");
                    self.incumbent.clone_from(&plan.planner_id);
                }
            }
            Err(_) => self.refused += 1,
        }
        r
    }

    fn try_offer(
        &mut self,
        plan: &ValidRigPlan,
        now: f64,
        joint: Joint,
        early: impl FnOnce(&Segment, f64) -> Option<f64>,
    ) -> Result<(), Refusal> {
        if !self.wants_plans {
            return Err(Refusal::Stopped);
        }
        if let Some(have) = self.plan_estimate {
            if plan.estimate_sequence <= have {
                return Err(Refusal::NotNewer {
                    have,
                    got: plan.estimate_sequence,
                });
            }
        }
        // A newer plan message means the planner is alive, whatever we do
        // with it.
        self.silence = None;
        let first = plan
            .bats
            .first()
            .copied()
            .ok_or(Refusal::Motor("no bats".into()))?;
        if first.time <= now + self.cfg.min_lead {
            return Err(Refusal::Past {
                bat: first.time,
                now,
            });
        }
        let same_target = self.phase == Phase::Tracking
            && self.ahead.first().is_some_and(|b| {
                (b.time - first.time).abs() < 1e-9
                    && (b.theta - first.theta).abs() < 1e-9
                    && (b.theta_dot - first.theta_dot).abs() < 1e-9
            });
        if !same_target {
            let seg = Segment::Cubic(self.cubic_to(now, joint, first)?);
            if let Some(t) = early(&seg, first.time) {
                return Err(Refusal::EarlyContact(first.time - t));
            }
            self.segment = seg;
        }
        self.ahead = plan.bats.clone();
        self.plan_estimate = Some(plan.estimate_sequence);
        self.phase = Phase::Tracking;
        self.faults.planner_silent = false;
        Ok(())
    }

    fn cubic_to(&self, now: f64, joint: Joint, bat: BatTarget) -> Result<Cubic, Refusal> {
        let mut start = self.segment.at(now);
        if (start.theta - joint.theta).abs() > self.cfg.resync_error {
            start = Reference {
                theta: joint.theta,
                theta_dot: joint.theta_dot,
                theta_ddot: 0.0,
            };
        }
        let c = self
            .approach(now, start, bat)
            .ok_or_else(|| Refusal::Motor("no cubic to that bat".into()))?;
        self.motor_ok(&c)?;
        Ok(c)
    }

    /// The cubic from `start` at `t0` to the start of `bat`'s constant-
    /// velocity window (to the bat itself when the window has begun).
    fn approach(&self, t0: f64, start: Reference, bat: BatTarget) -> Option<Cubic> {
        let d = self.cfg.dwell;
        if bat.time - d > t0 + self.cfg.min_lead {
            Cubic::new(
                t0,
                start,
                bat.time - d,
                bat.theta - bat.theta_dot * d,
                bat.theta_dot,
            )
        } else {
            Cubic::new(t0, start, bat.time, bat.theta, bat.theta_dot)
        }
    }

    fn motor_ok(&self, c: &Cubic) -> Result<(), Refusal> {
        let p = c.peaks();
        let u = self.cfg.usable;
        let torque = self.cfg.inertia * p.theta_ddot + self.cfg.damping * p.theta_dot;
        if torque > u * self.cfg.torque_max {
            return Err(Refusal::Motor(format!(
                "needs {torque:.2} N m, {:.2} usable",
                u * self.cfg.torque_max
            )));
        }
        if p.theta_dot > u * self.cfg.speed_max {
            return Err(Refusal::Motor(format!("needs {:.2} rad/s", p.theta_dot)));
        }
        if p.theta > self.cfg.theta_max {
            return Err(Refusal::Motor(format!("swings to {:.3} rad", p.theta)));
        }
        Ok(())
    }

    /// The torque for `now`; `joint` is `None` when the encoder failed.
    pub fn tick(&mut self, now: f64, joint: Option<Joint>) -> Command {
        let wall = self.wall_gap.take().unwrap_or(f64::INFINITY);
        let gap = self
            .last_tick
            .map_or(0.0, |t| (now - t).min(wall).clamp(0.0, MAX_SILENT_GAP));
        self.last_tick = Some(now);
        if let Some(s) = &mut self.silence {
            *s += gap;
            if self.wants_plans {
                self.longest_silence = self.longest_silence.max(*s);
            }
        }
        let Some(joint) = joint else {
            // Without an encoder there is no feedback: no torque, and hold
            // once it returns.
            self.faults.encoder = true;
            if self.phase != Phase::Hold {
                self.hold(now);
            }
            return Command {
                torque: 0.0,
                reference: self.last_reference,
            };
        };
        if self.faults.encoder {
            self.faults.encoder = false;
            self.last_reference = Reference {
                theta: joint.theta,
                theta_dot: joint.theta_dot,
                theta_ddot: 0.0,
            };
            self.hold(now);
        }
        // Bats passed this tick.
        let dwell = self.cfg.dwell;
        while self.phase == Phase::Tracking
            && self.ahead.first().is_some_and(|b| now >= b.time + dwell)
        {
            let done = self.ahead.remove(0);
            // Where the batter was at the bat's moment, from this tick's
            // reading.
            let theta_at = joint.theta - joint.theta_dot * (now - done.time);
            self.last_impact_error = Some((theta_at - done.theta).abs());
            // The end of the bat's constant-velocity window.
            let after = done.time + dwell;
            let at_bat = Reference {
                theta: done.theta + done.theta_dot * dwell,
                theta_dot: done.theta_dot,
                theta_ddot: 0.0,
            };
            match self.ahead.first().copied() {
                Some(next) => match self.approach(after, at_bat, next) {
                    Some(c) if self.motor_ok(&c).is_ok() => self.segment = Segment::Cubic(c),
                    _ => {
                        self.segment =
                            Segment::Brake(Brake::new(after, at_bat, self.cfg.brake_decel));
                        self.ahead.clear();
                        self.phase = Phase::Recover;
                    }
                },
                None => {
                    self.segment = Segment::Brake(Brake::new(after, at_bat, self.cfg.brake_decel));
                    self.phase = Phase::Recover;
                }
            }
        }
        // Watchdog: the plan in hand is valid to its next bat (the
        // planner's valid_until), so that bat is made if it is near
        // enough; later ones are dropped, and then the batter holds.
        if self.wants_plans && self.silence.is_some_and(|s| s > self.cfg.plan_timeout) {
            let finishing = self.phase == Phase::Tracking
                && self
                    .ahead
                    .first()
                    .is_some_and(|b| b.time - now <= self.cfg.finish_within);
            if !self.faults.planner_silent {
                tracing::warn!(
                    now,
                    "no plan for {:.0} ms: {}",
                    self.cfg.plan_timeout * 1e3,
                    if finishing {
                        "making the bat in hand, then hold"
                    } else {
                        "hold"
                    }
                );
            }
            self.faults.planner_silent = true;
            if finishing {
                self.ahead.truncate(1);
            } else if self.phase != Phase::Hold {
                self.last_reference = self.segment.at(now);
                self.hold(now);
            }
        }
        let r = self.segment.at(now);
        self.last_reference = r;
        let c = &self.cfg;
        let mut torque = c.inertia
            * (r.theta_ddot
                + c.kp * (r.theta - joint.theta)
                + c.kd * (r.theta_dot - joint.theta_dot))
            + c.damping * joint.theta_dot;
        // Guards: never push further past the speed or angle limits.
        let outward = torque * joint.theta_dot > 0.0;
        if outward && joint.theta_dot.abs() >= 0.95 * c.speed_max {
            torque = 0.0;
        }
        if joint.theta.abs() >= c.theta_max && torque * joint.theta > 0.0 {
            torque = -joint.theta.signum() * c.brake_decel * c.inertia;
        }
        Command {
            torque: if torque.is_finite() {
                torque.clamp(-c.torque_max, c.torque_max)
            } else {
                0.0
            },
            reference: r,
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn plan(seq: u64, bats: &[(f64, f64, f64)]) -> ValidRigPlan {
        ValidRigPlan {
            sequence: seq,
            estimate_sequence: seq,
            goal_sequence: 1,
            state_stamp: 0.0,
            bats: bats
                .iter()
                .map(|&(time, theta, theta_dot)| BatTarget {
                    time,
                    theta,
                    theta_dot,
                })
                .collect(),
            reach_bats_left: 0,
            planner_id: "t".into(),
            bridge_epoch: 0,
            pass: false,
        }
    }

    /// Drive an ideal motor (the controller's own model) with the controller.
    fn drive(ctl: &mut Controller, joint: &mut Joint, from: f64, to: f64) -> f64 {
        let mut t = from;
        let mut worst: f64 = 0.0;
        while t < to - 1e-12 {
            let cmd = ctl.tick(t, Some(*joint));
            worst = worst.max(cmd.torque.abs());
            let a = (cmd.torque - 0.02 * joint.theta_dot) / 0.05;
            joint.theta += joint.theta_dot * 0.001 + 0.5 * a * 1e-6;
            joint.theta_dot += a * 0.001;
            t += 0.001;
        }
        worst
    }

    #[test]
    fn tracks_the_cubic_to_the_bat_then_recovers() {
        let mut ctl = Controller::new(ControllerConfig::default(), 0.0, Joint::default());
        ctl.set_wants_plans(true, 0.0);
        let mut j = Joint::default();
        ctl.offer(&plan(1, &[(0.5, -0.2, 1.5)]), 0.0, j).unwrap();
        assert_eq!(ctl.phase(), Phase::Tracking);
        // Keep the watchdog fed as the planner would.
        for k in 0..28 {
            let t = k as f64 * 0.02;
            let torque = drive(&mut ctl, &mut j, t, t + 0.02);
            assert!(torque <= 12.0);
            let _ = ctl.offer(&plan(2 + k, &[(0.5, -0.2, 1.5)]), t + 0.02, j);
        }
        assert_eq!(ctl.phase(), Phase::Recover);
        assert!(
            ctl.last_impact_error().unwrap() < 2e-3,
            "{:?}",
            ctl.last_impact_error()
        );
        assert!(!ctl.faults().planner_silent);
    }

    #[test]
    fn refuses_older_past_and_impossible_plans() {
        let mut ctl = Controller::new(ControllerConfig::default(), 0.0, Joint::default());
        let j = Joint::default();
        assert_eq!(
            ctl.offer(&plan(1, &[(0.5, 0.0, 0.0)]), 0.0, j),
            Err(Refusal::Stopped)
        );
        ctl.set_wants_plans(true, 0.0);
        ctl.offer(&plan(5, &[(0.5, 0.0, 0.0)]), 0.0, j).unwrap();
        assert!(matches!(
            ctl.offer(&plan(5, &[(0.6, 0.0, 0.0)]), 0.01, j),
            Err(Refusal::NotNewer { .. })
        ));
        assert!(matches!(
            ctl.offer(&plan(4, &[(0.6, 0.0, 0.0)]), 0.01, j),
            Err(Refusal::NotNewer { .. })
        ));
        assert!(matches!(
            ctl.offer(&plan(6, &[(0.011, 0.0, 0.0)]), 0.01, j),
            Err(Refusal::Past { .. })
        ));
        // 0.5 rad in 50 ms ending at 2.9 rad/s: far beyond 12 N m on 0.05 kg m^2.
        assert!(matches!(
            ctl.offer(&plan(7, &[(0.06, 0.5, 2.9)]), 0.01, j),
            Err(Refusal::Motor(_))
        ));
        assert_eq!(ctl.counts(), (1, 5));
        // The plan in force is still the first.
        assert_eq!(ctl.plan_estimate(), Some(5));
    }

    /// The planner goes silent with two bats planned, the next 0.8 s
    /// ahead: the fault is raised after the timeout, the batter still makes
    /// the next bat (valid to there), drops the later one, brakes and holds
    /// still; a new plan resumes tracking. With `finish_within` 0 it holds
    /// at once.
    #[test]
    fn a_silent_planners_bat_in_hand_is_made_then_the_batter_holds() {
        let silent_from = |finish_within: f64| {
            let cfg = ControllerConfig {
                finish_within,
                ..ControllerConfig::default()
            };
            let timeout = cfg.plan_timeout;
            let mut ctl = Controller::new(cfg, 0.0, Joint::default());
            ctl.set_wants_plans(true, 0.0);
            let mut j = Joint::default();
            ctl.offer(&plan(1, &[(0.8, 0.3, 2.0), (1.6, 0.2, 2.0)]), 0.0, j)
                .unwrap();
            // An estimate goes out at 5 ms and nothing answers it.
            drive(&mut ctl, &mut j, 0.0, 0.005);
            ctl.estimate_published();
            drive(&mut ctl, &mut j, 0.005, 0.005 + timeout - 0.002);
            assert!(!ctl.faults().planner_silent, "not silent yet");
            drive(
                &mut ctl,
                &mut j,
                0.005 + timeout - 0.002,
                0.005 + timeout + 0.002,
            );
            assert!(ctl.faults().planner_silent);
            (ctl, j, 0.005 + timeout + 0.002)
        };
        let (mut ctl, mut j, t) = silent_from(2.0);
        assert_eq!(ctl.phase(), Phase::Tracking, "the bat in hand is made");
        let worst = drive(&mut ctl, &mut j, t, 0.8);
        assert!(worst <= 12.0);
        assert!(
            (j.theta - 0.3).abs() < 0.02 && (j.theta_dot - 2.0).abs() < 0.2,
            "at the bat: {j:?}"
        );
        let worst = drive(&mut ctl, &mut j, 0.8, 1.4);
        assert_eq!(ctl.phase(), Phase::Hold, "held after the bat, not the next");
        assert!(
            worst <= 12.0 && j.theta_dot.abs() < 1e-3,
            "held still: {j:?}"
        );
        ctl.offer(&plan(2, &[(2.0, 0.3, 2.0)]), 1.4, j).unwrap();
        assert_eq!(ctl.phase(), Phase::Tracking);
        assert!(!ctl.faults().planner_silent);
        // Holding at once.
        let (mut ctl, mut j, t) = silent_from(0.0);
        assert_eq!(ctl.phase(), Phase::Hold);
        let worst = drive(&mut ctl, &mut j, t, 0.4);
        assert!(
            worst <= 12.0 && j.theta_dot.abs() < 1e-3,
            "held still: {j:?}"
        );
    }

    /// The bridge's own loop stalls for longer than the timeout (no tick,
    /// so no estimate to answer): the planner owed nothing, the batter keeps
    /// tracking. An estimate left unanswered past the timeout then holds.
    #[test]
    fn a_stall_of_the_bridge_itself_is_not_a_silent_planner() {
        let cfg = ControllerConfig::default();
        let timeout = cfg.plan_timeout;
        let mut ctl = Controller::new(cfg, 0.0, Joint::default());
        ctl.set_wants_plans(true, 0.0);
        let mut j = Joint::default();
        ctl.estimate_published();
        ctl.offer(&plan(1, &[(0.8, 0.3, 2.0)]), 0.001, j).unwrap();
        drive(&mut ctl, &mut j, 0.001, 0.01);
        // No tick from 10 ms to 10 ms + 1.5 timeouts, with nothing owed.
        let woke = 0.01 + 1.5 * timeout;
        ctl.tick(woke, Some(j));
        assert_eq!(ctl.phase(), Phase::Tracking);
        assert!(!ctl.faults().planner_silent);
        // An estimate goes out, then the whole process stalls (the planner
        // with it): on waking its answer is in the queue.
        ctl.estimate_published();
        let woke2 = woke + 1.5 * timeout;
        ctl.tick(woke2, Some(j));
        assert_eq!(ctl.phase(), Phase::Tracking, "the stall is not silence");
        ctl.offer(&plan(2, &[(0.9, 0.3, 2.0)]), woke2, j).unwrap();
        // A planner that stops answering while the loop runs: silent.
        ctl.estimate_published();
        let woke = woke2;
        drive(&mut ctl, &mut j, woke, woke + timeout + 0.002);
        // (It still makes the bat in hand, 0.9 s ahead.)
        assert_eq!(ctl.phase(), Phase::Tracking);
        assert!(ctl.faults().planner_silent);
    }

    /// A simulated rig that fell behind catches up: 90 ticks of loop time
    /// (more than the timeout) run in 2 ms of wall time with an estimate
    /// owed. The planner had no time to answer: no hold. The same ticks at
    /// wall speed with nobody answering: held.
    #[test]
    fn a_simulation_catching_up_is_not_a_silent_planner() {
        let cfg = ControllerConfig::default();
        let timeout = cfg.plan_timeout;
        let run = |wall_per_tick: f64| {
            let mut ctl = Controller::new(cfg.clone(), 0.0, Joint::default());
            ctl.set_wants_plans(true, 0.0);
            let j = Joint::default();
            ctl.offer(&plan(1, &[(0.8, 0.3, 2.0)]), 0.0, j).unwrap();
            ctl.tick(0.001, Some(j));
            ctl.estimate_published();
            let ticks = (1.5 * timeout / 0.001).round() as usize;
            for k in 2..=ticks + 1 {
                ctl.wall_elapsed(wall_per_tick);
                ctl.tick(k as f64 * 0.001, Some(j));
            }
            ctl
        };
        let burst = run(2e-3 / 90.0);
        assert_eq!(
            burst.phase(),
            Phase::Tracking,
            "the catch-up is not silence"
        );
        assert!(!burst.faults().planner_silent);
        let live = run(0.001);
        assert_eq!(live.phase(), Phase::Tracking, "making the bat in hand");
        assert!(live.faults().planner_silent);
        assert!(live.longest_silence() > timeout);
    }

    #[test]
    fn no_encoder_no_torque() {
        let mut ctl = Controller::new(ControllerConfig::default(), 0.0, Joint::default());
        let c = ctl.tick(0.0, None);
        assert_eq!(c.torque, 0.0);
        assert!(ctl.faults().encoder);
        ctl.tick(0.001, Some(Joint::default()));
        assert!(!ctl.faults().encoder);
    }
}
