//! The simulated Flatland rig: the disk in continuous time with the
//! project's impact model, the batter as a torque-driven motor with inertia,
//! viscous friction, torque and speed limits and a quantised encoder, and a
//! 60 Hz camera with noise, latency and drop-outs. Seeded: the same seed and
//! the same commands give the same run, bit for bit.
//!
//! Contact is found from geometry, not assumed at a planned time: each step
//! the simulator tracks the gap between the disk's edge and the moving
//! batter's surface and, when it closes, finds the moment of contact by
//! bisection on the step's exact motion (ballistic disk, constant-torque
//! batter), then applies [`flatland_core::bat`] with the batter's angle and
//! velocity at that moment. The disk's reaction on the batter is applied as
//! an angular impulse on the motor (the planning model takes the batter's
//! velocity as unchanged by the impact; the controller absorbs the kick).
//!
//! Two batters can share the table (DESIGN.md, "Two batters on one
//! table"): each at its pose, each with its own motor, the disk meeting
//! either (the first contact in a step wins; a disk batted by the batter
//! that did not want it is recorded as it happened). The camera sees the
//! table: its frames are in the table's frame, the same frames for both
//! batters, each delivered to both (a bridge maps them into its batter's
//! frame by its pose; for one batter at the origin the frames coincide).
//! [`SimRig`] is a table with one batter, owned by one bridge;
//! [`SimTable`] hands out a [`Rig`] per batter, for bridges on threads of
//! their own (real time only: the table runs on the wall clock, in step
//! with the slower of its bridges' loops, and each bridge's commands hold
//! until its next).
//!
//! Left out, on purpose: the batter's own weight on the tilted table (the
//! arm is taken as balanced about its pivot) and air-table drag on the disk.

use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use flatland_core::TableBounds;
use flatland_core::rng::Rng;
use flatland_core::table::TablePose;
use flatland_core::{ContactMode, DiskState, Params, ParamsSpec, bat, flight};
use serde::{Deserialize, Serialize};

use flatland_bridge::{Frame, Joint, Rig, RigFault};
use flatland_core::contact::{on_batter, relative};

/// The motor and the batter arm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotorModel {
    /// Arm + rotor inertia about the pivot, kg m^2.
    pub inertia: f64,
    /// Viscous friction, N m s/rad.
    pub damping: f64,
    /// The amplifier's torque limit, N m: commands beyond it are clipped.
    pub torque_max: f64,
    /// The motor's top speed, rad/s: it cannot turn faster.
    pub speed_max: f64,
    /// Hard stops at +-this angle, rad.
    pub theta_max: f64,
    /// Encoder counts per turn.
    pub encoder_counts: u32,
    /// Noise of the driver's velocity estimate, rad/s (1 sigma).
    pub velocity_noise: f64,
    /// Batter length from the pivot, cm: contact beyond it misses.
    pub length: f64,
}

impl Default for MotorModel {
    fn default() -> Self {
        Self {
            inertia: 0.05,
            damping: 0.02,
            torque_max: 12.0,
            speed_max: 8.0,
            theta_max: 1.2,
            encoder_counts: 1 << 17,
            velocity_noise: 0.002,
            length: 75.0,
        }
    }
}

/// The camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraModel {
    /// Frames per second.
    pub rate_hz: f64,
    /// Exposure to delivery, s.
    pub latency: f64,
    /// Position noise, cm (1 sigma, each axis).
    pub position_noise: f64,
    /// Orientation noise, rad (1 sigma).
    pub angle_noise: f64,
    /// Probability that a frame is lost.
    pub dropout: f64,
    /// Windows [start, end) of rig time, s, in which every frame is lost.
    pub blackouts: Vec<[f64; 2]>,
}

impl Default for CameraModel {
    fn default() -> Self {
        Self {
            rate_hz: 60.0,
            latency: 0.02,
            position_noise: 0.1,
            angle_noise: 0.02,
            dropout: 0.02,
            blackouts: Vec::new(),
        }
    }
}

/// Everything that defines a simulated run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Seed of every random draw (camera noise, drop-outs, encoder noise).
    pub seed: u64,
    /// The disk's state at t = 0.
    pub initial: [f64; 6],
    /// The batter's angle at t = 0, rad.
    pub theta0: f64,
    /// The batter's pose on the table (the camera's frame is the table's).
    pub pose: TablePose,
    /// A second batter on the table, if any (its motor is the first's).
    pub partner: Option<PartnerBatter>,
    /// The physics (the same model the planner uses, or a different one to
    /// test robustness to model error).
    pub params: ParamsSpec,
    /// The disk's mass, kg: sets the kick the impact gives the batter.
    pub disk_mass: f64,
    /// Motor and arm.
    pub motor: MotorModel,
    /// Camera.
    pub camera: CameraModel,
    /// The table, in the table's frame: the disk is lost once its centre
    /// leaves it. A bridge on this table says so in its config
    /// ([`flatland_bridge::BridgeConfig::table`]), so that plans keep to it.
    pub table: TableBounds,
    /// Physics step, s (the bridge's tick is a whole number of steps).
    pub step: f64,
    /// Run against the wall clock (1.0: real time; 0: as fast as possible).
    pub speed: f64,
    /// Record the true state every this many seconds (0: never).
    pub record_every: f64,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            initial: [15.0, 60.0, 0.0, 0.0, 0.0, 0.0],
            theta0: 0.0,
            pose: TablePose::ORIGIN,
            partner: None,
            params: ParamsSpec::default(),
            disk_mass: 0.05,
            motor: MotorModel::default(),
            camera: CameraModel::default(),
            table: TableBounds::SIMULATED,
            step: 0.000_5,
            speed: 1.0,
            record_every: 0.01,
        }
    }
}

/// The second batter of a shared table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PartnerBatter {
    /// Its pose on the table.
    pub pose: TablePose,
    /// Its angle at t = 0, rad (in its own frame).
    #[serde(default)]
    pub theta0: f64,
}

/// Most batters on one table.
pub const MAX_BATTERS: usize = 2;

/// One impact as it really happened in the simulator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SimImpact {
    /// Rig time, s.
    pub time: f64,
    /// Which batter (0: the config's own, 1: its partner).
    pub batter: usize,
    /// Batter angle, rad (in its own frame, as are the angle's rate and
    /// `along`; the disk's states are in the table's frame).
    pub theta: f64,
    /// Batter velocity, rad/s.
    pub theta_dot: f64,
    /// Contact distance from the pivot, cm.
    pub along: f64,
    /// Disk before (table frame).
    pub pre: DiskState,
    /// Disk after (table frame).
    pub post: DiskState,
    /// Slip mode.
    pub mode: &'static str,
}

/// A sample of the true state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SimSample {
    /// Rig time, s.
    pub time: f64,
    /// Disk (None once lost).
    pub disk: Option<DiskState>,
    /// Batter angle, rad.
    pub theta: f64,
    /// Batter velocity, rad/s.
    pub theta_dot: f64,
    /// The partner batter's (angle, velocity), on a shared table.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub partner: Option<[f64; 2]>,
}

/// What happened, for tests, the demo and plots.
#[derive(Debug, Clone, Default, Serialize)]
pub struct SimLog {
    /// Every impact.
    pub impacts: Vec<SimImpact>,
    /// The apex (yd crossing zero downward) after each impact, with time.
    pub apexes: Vec<(f64, DiskState)>,
    /// When the disk left the table, s.
    pub lost_at: Option<f64>,
    /// Why it was lost.
    pub lost_why: Option<String>,
    /// Largest |commanded torque| after the amplifier's clip, N m.
    pub max_torque: f64,
    /// Largest |commanded torque| before the clip, N m (above torque_max
    /// means the controller asked for more than the motor has).
    pub max_torque_asked: f64,
    /// Largest |theta_dot|, rad/s.
    pub max_speed: f64,
    /// Largest |theta|, rad.
    pub max_theta: f64,
    /// Times the motor hit its speed limit or a hard stop.
    pub limit_hits: u64,
    /// Camera frames captured and lost.
    pub frames: u64,
    /// Frames lost to drop-outs and blackouts.
    pub frames_lost: u64,
    /// Times a shared table went on without a held batter whose bridge had
    /// not reached the table's time within [`STRAGGLER_LIMIT`] (a hung or
    /// stopping bridge; 0 in a healthy run).
    pub left_behind: u64,
    /// True state samples.
    pub samples: Vec<SimSample>,
    /// The disk's true state now.
    pub disk: Option<DiskState>,
    /// The (first) batter's true angle now, rad, its own frame.
    pub theta: f64,
    /// Rig time now, s.
    pub time: f64,
}

impl SimLog {
    /// Distance of each apex from (x, y), cm.
    pub fn apex_errors(&self, x: f64, y: f64) -> Vec<f64> {
        self.apexes
            .iter()
            .map(|(_, z)| (z.x - x).hypot(z.y - y))
            .collect()
    }

    /// How close the true path came to the full state `goal` after rig
    /// time `after`: (position cm, velocity cm/s, |phi| mod 2 pi rad,
    /// |phid| rad/s) at the recorded sample where the largest of the four,
    /// each over its tolerance in `tol`, is smallest.
    pub fn closest_to(&self, goal: &DiskState, after: f64, tol: [f64; 4]) -> Option<[f64; 4]> {
        // Samples are in time order: skip to `after` rather than scan.
        let from = self.samples.partition_point(|s| s.time < after);
        self.samples[from..]
            .iter()
            .filter_map(|s| s.disk)
            .map(|z| {
                [
                    (z.x - goal.x).hypot(z.y - goal.y),
                    (z.xd - goal.xd).hypot(z.yd - goal.yd),
                    flatland_core::wrap_angle(z.phi - goal.phi).abs(),
                    (z.phid - goal.phid).abs(),
                ]
            })
            .min_by(|a, b| {
                let score = |e: &[f64; 4]| (0..4).map(|i| e[i] / tol[i]).fold(0.0, f64::max);
                score(a).total_cmp(&score(b))
            })
    }
}

/// One batter of the table: its pose, its motor's state and its camera
/// queue.
#[derive(Debug, Clone)]
struct Batter {
    pose: TablePose,
    theta: f64,
    omega: f64,
    torque: f64,
    /// Frames captured, not yet delivered to this batter's bridge.
    in_flight: VecDeque<(f64, Frame)>,
    /// Whether a bridge holds this batter's rig: frames are queued only
    /// for a rig in hand (see [`TableRig`]'s `Drop`).
    held: bool,
    /// The table time this batter's bridge has reached (the latest its
    /// `wait_until` asked for); a shared table does not run past it
    /// ([`SimTable`]).
    at: f64,
}

/// The table's physics, camera and log, for one or two batters. Its log
/// is shared, so a test or the demo can watch the truth while bridges run
/// it.
///
/// The table runs inside the bridges' 1 kHz loops, so it never waits for a
/// reader of the log (a reader copying a long log under the lock, and
/// preempted while it holds it, would hold the loop up as long): it writes
/// its own copy and, after each advance and command, appends what is new
/// to the shared one if the lock is free at once (`try_lock`), or on a
/// later call if a reader holds it. Nothing is dropped: what was not shown
/// yet is shown at the next free call, and all of it when the table is
/// dropped. Used from one thread, the shared log is always current after
/// each call.
struct World {
    cfg: SimConfig,
    params: Params,
    rng: Rng,
    t: f64,
    disk: Option<DiskState>,
    batters: Vec<Batter>,
    captures: u64,
    frame_sequence: u64,
    next_record: f64,
    wall_start: Instant,
    /// The table's own log, complete.
    own: SimLog,
    /// The shared log and how many impacts, apexes and samples it holds.
    log: Arc<Mutex<SimLog>>,
    shown: [usize; 3],
}

/// Why a simulation could not be set up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid simulation: {0}")]
pub struct SimError(pub String);

impl World {
    fn new(cfg: SimConfig) -> Result<Self, SimError> {
        let params = cfg.params.validate().map_err(|e| SimError(e.to_string()))?;
        let m = &cfg.motor;
        let positive = [
            m.inertia,
            m.torque_max,
            m.speed_max,
            m.theta_max,
            m.length,
            cfg.camera.rate_hz,
            cfg.step,
            cfg.disk_mass,
        ];
        let ok = positive.iter().all(|v| v.is_finite() && *v > 0.0)
            && m.damping >= 0.0
            && m.velocity_noise >= 0.0
            && m.encoder_counts > 0
            && cfg.camera.latency >= 0.0
            && cfg.camera.position_noise >= 0.0
            && cfg.camera.angle_noise >= 0.0
            && (0.0..1.0).contains(&cfg.camera.dropout)
            && cfg.speed >= 0.0
            && cfg.record_every >= 0.0;
        if !ok {
            return Err(SimError(
                "motor, camera, step and mass must be positive and finite; noise, latency, speed >= 0; dropout in [0, 1)".into(),
            ));
        }
        let disk = DiskState::from_array(cfg.initial);
        let mut batters = Vec::with_capacity(MAX_BATTERS);
        for (pose, theta0) in
            std::iter::once((cfg.pose, cfg.theta0)).chain(cfg.partner.map(|p| (p.pose, p.theta0)))
        {
            let pose = pose.validate().map_err(|e| SimError(e.to_string()))?;
            if !disk.is_finite() || relative(&params, theta0, &pose.to_batter(&disk)).gap <= 0.0 {
                return Err(SimError(
                    "the initial disk state must be finite and clear of every batter".into(),
                ));
            }
            if theta0.abs() >= m.theta_max {
                return Err(SimError("theta0 is beyond the hard stops".into()));
            }
            batters.push(Batter {
                pose,
                theta: theta0,
                omega: 0.0,
                torque: 0.0,
                in_flight: VecDeque::new(),
                held: true,
                at: 0.0,
            });
        }
        let log = SimLog {
            disk: Some(disk),
            ..SimLog::default()
        };
        Ok(Self {
            rng: Rng::new(cfg.seed),
            params,
            t: 0.0,
            disk: Some(disk),
            batters,
            captures: 0,
            frame_sequence: 0,
            next_record: 0.0,
            wall_start: Instant::now(),
            own: log.clone(),
            log: Arc::new(Mutex::new(log)),
            shown: [0; 3],
            cfg,
        })
    }

    /// Append what the shared log lacks; with `wait` false, only if its
    /// lock is free now (see [`World`]).
    fn share(&mut self, wait: bool) {
        let mut shared = if wait {
            self.log
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
        } else {
            match self.log.try_lock() {
                Ok(l) => l,
                Err(std::sync::TryLockError::Poisoned(p)) => p.into_inner(),
                Err(std::sync::TryLockError::WouldBlock) => return,
            }
        };
        let o = &self.own;
        let [i, a, s] = self.shown;
        shared.impacts.extend_from_slice(&o.impacts[i..]);
        shared.apexes.extend_from_slice(&o.apexes[a..]);
        shared.samples.extend_from_slice(&o.samples[s..]);
        self.shown = [o.impacts.len(), o.apexes.len(), o.samples.len()];
        shared.lost_at = o.lost_at;
        shared.lost_why.clone_from(&o.lost_why);
        shared.max_torque = o.max_torque;
        shared.max_torque_asked = o.max_torque_asked;
        shared.max_speed = o.max_speed;
        shared.max_theta = o.max_theta;
        shared.limit_hits = o.limit_hits;
        shared.frames = o.frames;
        shared.frames_lost = o.frames_lost;
        shared.left_behind = o.left_behind;
        shared.disk = o.disk;
        shared.theta = o.theta;
        shared.time = o.time;
    }

    /// The first contact within the next `dt` (<= one step) under the held
    /// torques: (batter, time into the step) or why the disk is lost.
    fn contact(&self, z0: &DiskState, dt: f64) -> Result<Option<(usize, f64)>, String> {
        let m = &self.cfg.motor;
        let mut first: Option<(usize, f64)> = None;
        for (i, b) in self.batters.iter().enumerate() {
            let accel = (b.torque - m.damping * b.omega) / m.inertia;
            let theta_at = |s: f64| b.theta + b.omega * s + 0.5 * accel * s * s;
            let gap_at = |s: f64| {
                relative(
                    &self.params,
                    theta_at(s),
                    &b.pose.to_batter(&flight(&self.params, z0, s)),
                )
            };
            let before = gap_at(0.0);
            let after = gap_at(dt);
            if before.gap > 0.0 && after.gap <= 0.0 && on_batter(after.along, m.length) {
                // Bisect for the moment the gap closes.
                let (mut lo, mut hi) = (0.0, dt);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    if gap_at(mid).gap > 0.0 {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                if first.is_none_or(|(_, t)| hi < t) {
                    first = Some((i, hi));
                }
            } else if before.gap <= 0.0 && on_batter(before.along, m.length) {
                return Err(format!("the disk is through batter {i}"));
            }
        }
        Ok(first)
    }

    /// Advance the physics by `dt` (<= one step) under the held torques.
    fn step(&mut self, dt: f64) {
        let m = self.cfg.motor.clone();
        let mut lost = None;
        // (batter, time into the step, its angle and velocity then).
        let mut impact = None;
        if let Some(z0) = self.disk {
            match self.contact(&z0, dt) {
                Ok(Some((i, tc))) => {
                    let b = &self.batters[i];
                    let accel = (b.torque - m.damping * b.omega) / m.inertia;
                    let (th, w) = (
                        b.theta + b.omega * tc + 0.5 * accel * tc * tc,
                        b.omega + accel * tc,
                    );
                    let pre = flight(&self.params, &z0, tc);
                    match bat(&self.params, &b.pose.to_batter(&pre), w, 1) {
                        Ok(out) => impact = Some((i, tc, th, w, pre, out.post, out.mode)),
                        Err(e) => lost = Some(format!("contact without an impact: {e}")),
                    }
                }
                Ok(None) => {}
                Err(why) => lost = Some(why),
            }
        }
        // Motors over the step, with the impact's kick where it fell.
        let mut hit = false;
        for (i, b) in self.batters.iter_mut().enumerate() {
            let accel = (b.torque - m.damping * b.omega) / m.inertia;
            let (th0, w0) = (b.theta, b.omega);
            let mut w_end = w0 + accel * dt;
            let mut th_end = th0 + w0 * dt + 0.5 * accel * dt * dt;
            if let Some((j, tc, th, w, pre, post_b, _)) = impact {
                if j == i {
                    // Angular impulse on the batter: minus the disk's change
                    // of angular momentum about the pivot, in the batter's
                    // frame (kg cm^2/s -> kg m^2/s).
                    let pre_b = b.pose.to_batter(&pre);
                    let dl = self.cfg.disk_mass
                        * ((pre_b.x * post_b.yd - pre_b.y * post_b.xd)
                            - (pre_b.x * pre_b.yd - pre_b.y * pre_b.xd))
                        * 1e-4;
                    let w_after = w - dl / m.inertia;
                    let rest = dt - tc;
                    w_end = w_after + accel * rest;
                    th_end = th + w_after * rest + 0.5 * accel * rest * rest;
                }
            }
            if w_end.abs() > m.speed_max {
                w_end = w_end.signum() * m.speed_max;
                hit = true;
            }
            if th_end.abs() > m.theta_max {
                th_end = th_end.signum() * m.theta_max;
                w_end = 0.0;
                hit = true;
            }
            b.theta = th_end;
            b.omega = w_end;
        }
        if let Some((i, tc, th, w, pre, post_b, mode)) = impact {
            let pose = self.batters[i].pose;
            let post = pose.to_table(&post_b);
            self.disk = Some(flight(&self.params, &post, dt - tc));
            let rel = relative(&self.params, th, &pose.to_batter(&pre));
            let rec = SimImpact {
                time: self.t + tc,
                batter: i,
                theta: th,
                theta_dot: w,
                along: rel.along,
                pre,
                post,
                mode: mode_name(mode),
            };
            tracing::debug!(
                t = rec.time,
                batter = i,
                theta = th,
                theta_dot = w,
                "sim impact"
            );
            self.own.impacts.push(rec);
        } else if let Some(z0) = self.disk {
            let z1 = flight(&self.params, &z0, dt);
            // Apex: yd crosses zero from above within the step.
            if z0.yd > 0.0 && z1.yd <= 0.0 {
                let ta = z0.yd / -self.params.gravity();
                let apex = flight(&self.params, &z0, ta);
                let t = self.t + ta;
                self.own.apexes.push((t, apex));
            }
            self.disk = Some(z1);
        }
        self.t += dt;
        if let Some(z) = self.disk {
            if !self.cfg.table.contains(z.x, z.y) {
                lost = Some(format!("left the table at ({:.1}, {:.1}) cm", z.x, z.y));
            }
        }
        let t = self.t;
        let (speed, theta) = self.batters.iter().fold((0.0f64, 0.0f64), |(s, a), b| {
            (s.max(b.omega.abs()), a.max(b.theta.abs()))
        });
        let disk = if lost.is_some() { None } else { self.disk };
        self.disk = disk;
        let l = &mut self.own;
        l.max_speed = l.max_speed.max(speed);
        l.max_theta = l.max_theta.max(theta);
        l.limit_hits += u64::from(hit);
        if let Some(why) = lost {
            if l.lost_at.is_none() {
                l.lost_at = Some(t);
                l.lost_why = Some(why);
            }
        }
        l.disk = disk;
        l.theta = self.batters[0].theta;
        l.time = t;
    }

    fn capture(&mut self) {
        let cam = &self.cfg.camera;
        loop {
            let t = self.captures as f64 / cam.rate_hz;
            if self.t + 1e-12 < t {
                break;
            }
            self.captures += 1;
            let Some(z) = self.disk else { continue };
            // Draw every random number whether or not the frame is lost, so
            // a blackout does not shift the noise of later frames.
            let nx = self.rng.gaussian() * cam.position_noise;
            let ny = self.rng.gaussian() * cam.position_noise;
            let np = self.rng.gaussian() * cam.angle_noise;
            let drop = self.rng.unit() < cam.dropout
                || cam.blackouts.iter().any(|[a, b]| (*a..*b).contains(&t));
            self.frame_sequence += 1;
            {
                let l = &mut self.own;
                l.frames += 1;
                l.frames_lost += u64::from(drop);
            }
            if drop {
                continue;
            }
            // The pose at exposure; the step is small, so back-date the
            // disk by the fraction of a step since the capture time.
            let zc = flight(&self.params, &z, t - self.t);
            let frame = Frame {
                stamp: t,
                x: zc.x + nx,
                y: zc.y + ny,
                phi: zc.phi + np,
            };
            for b in self.batters.iter_mut().filter(|b| b.held) {
                b.in_flight.push_back((t + cam.latency, frame));
            }
        }
    }

    fn record(&mut self) {
        if self.cfg.record_every <= 0.0 || self.t + 1e-12 < self.next_record {
            return;
        }
        self.next_record += self.cfg.record_every;
        let (b0, partner) = (&self.batters[0], self.batters.get(1));
        let s = SimSample {
            time: self.t,
            disk: self.disk,
            theta: b0.theta,
            theta_dot: b0.omega,
            partner: partner.map(|b| [b.theta, b.omega]),
        };
        self.own.samples.push(s);
    }

    /// Run the physics to `t` (no sleeping).
    fn advance_to(&mut self, t: f64) {
        while self.t + 1e-12 < t {
            let dt = (t - self.t).min(self.cfg.step);
            self.step(dt);
            self.capture();
            self.record();
        }
        self.share(false);
    }

    /// How far a shared table may run: the earliest time a held batter's
    /// bridge has reached, leaving out a batter already left behind (its
    /// `at` before the table's time) until it catches up.
    fn in_step_until(&self) -> f64 {
        self.batters
            .iter()
            .filter(|b| b.held && b.at + 1e-12 >= self.t)
            .map(|b| b.at)
            .fold(f64::INFINITY, f64::min)
    }

    /// How long to sleep so that rig time `t` falls at its wall time.
    fn pace(&self, t: f64) -> Option<Duration> {
        if self.cfg.speed <= 0.0 {
            return None;
        }
        let wall = Duration::from_secs_f64((t / self.cfg.speed).max(0.0));
        wall.checked_sub(self.wall_start.elapsed())
            .filter(|d| !d.is_zero())
    }

    fn joint(&mut self, i: usize) -> Joint {
        let m = &self.cfg.motor;
        let count = std::f64::consts::TAU / f64::from(m.encoder_counts);
        let b = &self.batters[i];
        let (theta, omega) = (b.theta, b.omega);
        Joint {
            theta: (theta / count).round() * count,
            theta_dot: omega + self.rng.gaussian() * m.velocity_noise,
        }
    }

    fn next_frame(&mut self, i: usize) -> Option<Frame> {
        let q = &mut self.batters[i].in_flight;
        match q.front() {
            Some((arrives, _)) if *arrives <= self.t + 1e-12 => q.pop_front().map(|(_, f)| f),
            _ => None,
        }
    }

    fn command(&mut self, i: usize, torque: f64) {
        let m = &self.cfg.motor;
        let asked = if torque.is_finite() { torque } else { 0.0 };
        let held = asked.clamp(-m.torque_max, m.torque_max);
        self.batters[i].torque = held;
        let l = &mut self.own;
        l.max_torque_asked = l.max_torque_asked.max(asked.abs());
        l.max_torque = l.max_torque.max(held.abs());
        self.share(false);
    }
}

impl Drop for World {
    fn drop(&mut self) {
        self.share(true);
    }
}

/// The simulated rig: a table with one batter (the config's, at its pose),
/// driven by one bridge. Seeded and, with `speed` 0, as fast as the bridge
/// calls: the same seed and commands give the same run, bit for bit.
pub struct SimRig {
    world: World,
}

impl SimRig {
    /// A rig from its config, checked; a partner batter is refused (use
    /// [`SimTable`]).
    pub fn new(cfg: SimConfig) -> Result<Self, SimError> {
        if cfg.partner.is_some() {
            return Err(SimError(
                "a rig with a partner batter is a SimTable: one bridge per batter".into(),
            ));
        }
        Ok(Self {
            world: World::new(cfg)?,
        })
    }

    /// The shared log.
    pub fn log(&self) -> Arc<Mutex<SimLog>> {
        Arc::clone(&self.world.log)
    }

    /// The model parameters of the physics.
    pub fn params(&self) -> &Params {
        &self.world.params
    }
}

impl Rig for SimRig {
    fn now(&self) -> f64 {
        self.world.t
    }

    fn wait_until(&mut self, t: f64) {
        self.world.advance_to(t);
        if let Some(d) = self.world.pace(t) {
            std::thread::sleep(d);
        }
    }

    fn joint(&mut self) -> Result<Joint, RigFault> {
        Ok(self.world.joint(0))
    }

    fn next_frame(&mut self) -> Option<Frame> {
        self.world.next_frame(0)
    }

    fn command(&mut self, torque: f64) {
        self.world.command(0, torque);
    }

    fn default_realtime_priority(&self) -> u8 {
        0
    }
}

/// How long (wall time) a shared table waits for a bridge that has not
/// reached the time the other asks for before it goes on without it
/// ([`SimLog::left_behind`]). Far above a host's stalls (a loop's tick came
/// up to 63 ms late under a CPU hog on the 2-core test machine), so only a
/// hung or stopping bridge is left behind.
pub const STRAGGLER_LIMIT: Duration = Duration::from_millis(500);

/// A shared table's world and the turn its bridges wait on.
struct Shared {
    world: Mutex<World>,
    turn: Condvar,
}

/// A table shared by two batters, each driven by its own bridge on its own
/// thread through [`SimTable::rig`]. It runs on the wall clock (`speed`
/// must be > 0), under each batter's last command (a motor amplifier holds
/// its torque until the next), and every frame goes to both bridges.
///
/// The physics runs in step with the slower of the two loops: a bridge's
/// `wait_until(t)` advances the table to the earliest time any held
/// batter's bridge has reached, and waits until the table is at `t`.
/// Decided here, because with both loops on one host, the table running
/// to the latest time either asked for let one thread's stall (a host's
/// scheduling, not the rig) hold that batter's torque for the stall: a
/// 40 ms stall of one loop every 1.7 s put one pass of twenty 10.3 cm off
/// its mark, where the others were within 0.4 cm. In step, a stall pauses
/// the table for both, as it pauses a one-batter [`SimRig`]; the planner
/// and the network still run on the wall clock. A bridge that has not
/// caught up within [`STRAGGLER_LIMIT`] is left behind until it does, so
/// a hung bridge cannot stop the other's table, and a dropped rig is not
/// waited for.
#[derive(Clone)]
pub struct SimTable {
    world: Arc<Shared>,
    log: Arc<Mutex<SimLog>>,
    params: Params,
    batters: usize,
}

impl SimTable {
    /// A table from its config (a partner batter makes two), checked.
    pub fn new(cfg: SimConfig) -> Result<Self, SimError> {
        if cfg.speed <= 0.0 {
            return Err(SimError(
                "a shared table runs in real time (speed > 0): its bridges pace it".into(),
            ));
        }
        let world = World::new(cfg)?;
        Ok(Self {
            log: Arc::clone(&world.log),
            params: world.params,
            batters: world.batters.len(),
            world: Arc::new(Shared {
                world: Mutex::new(world),
                turn: Condvar::new(),
            }),
        })
    }

    /// The rig of batter `i` (0: the config's own, 1: its partner), for
    /// one bridge; `None` when the table has no such batter. A rig dropped
    /// and taken again (a bridge restarted) finds the table as it is now:
    /// the camera frames taken while no rig was held were never sent to it
    /// (a camera streams to a bridge that is listening; a new bridge opens
    /// a new stream), so its first frames are the next ones.
    pub fn rig(&self, i: usize) -> Option<TableRig> {
        (i < self.batters).then(|| {
            let rig = TableRig {
                world: Arc::clone(&self.world),
                batter: i,
            };
            rig.with(|w| {
                let t = w.t;
                let b = &mut w.batters[i];
                b.held = true;
                b.at = t;
            });
            rig
        })
    }

    /// The shared log.
    pub fn log(&self) -> Arc<Mutex<SimLog>> {
        Arc::clone(&self.log)
    }

    /// The model parameters of the physics.
    pub fn params(&self) -> &Params {
        &self.params
    }
}

/// One batter's view of a [`SimTable`].
pub struct TableRig {
    world: Arc<Shared>,
    batter: usize,
}

impl TableRig {
    fn lock(&self) -> std::sync::MutexGuard<'_, World> {
        self.world
            .world
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    fn with<T>(&self, f: impl FnOnce(&mut World) -> T) -> T {
        f(&mut self.lock())
    }
}

/// A dropped rig (its bridge stopped) stops the batter's camera stream:
/// the frames not yet read are gone, and none are queued until the rig is
/// taken again. Without this a bridge restarted after 4 s got 240 frames of
/// the flights before it in its first tick.
impl Drop for TableRig {
    fn drop(&mut self) {
        let i = self.batter;
        self.with(|w| {
            let b = &mut w.batters[i];
            b.held = false;
            b.in_flight.clear();
        });
        // A partner waiting for this batter goes on without it.
        self.world.turn.notify_all();
    }
}

impl Rig for TableRig {
    fn now(&self) -> f64 {
        self.with(|w| w.t)
    }

    /// In step with the other batter's bridge (see [`SimTable`]).
    fn wait_until(&mut self, t: f64) {
        let i = self.batter;
        let limit = Instant::now() + STRAGGLER_LIMIT;
        let mut w = self.lock();
        w.batters[i].at = w.batters[i].at.max(t);
        loop {
            // Never past this bridge's own time (nor to infinity when no
            // other held batter is in step).
            let to = w.in_step_until().min(t);
            if to > w.t + 1e-12 {
                w.advance_to(to);
                self.world.turn.notify_all();
            }
            if w.t + 1e-12 >= t {
                break;
            }
            let left = limit.saturating_duration_since(Instant::now());
            if left.is_zero() {
                w.own.left_behind += 1;
                tracing::warn!(
                    batter = i,
                    t,
                    "shared table: the other bridge has not reached this time in {STRAGGLER_LIMIT:?}; going on without it"
                );
                w.advance_to(t);
                self.world.turn.notify_all();
                break;
            }
            w = self
                .world
                .turn
                .wait_timeout(w, left)
                .map_or_else(|p| p.into_inner().0, |(g, _)| g);
        }
        let sleep = w.pace(t);
        drop(w);
        if let Some(d) = sleep {
            std::thread::sleep(d);
        }
    }

    fn joint(&mut self) -> Result<Joint, RigFault> {
        let i = self.batter;
        Ok(self.with(|w| w.joint(i)))
    }

    fn next_frame(&mut self) -> Option<Frame> {
        let i = self.batter;
        self.with(|w| w.next_frame(i))
    }

    fn command(&mut self, torque: f64) {
        let i = self.batter;
        self.with(|w| w.command(i, torque));
    }

    fn default_realtime_priority(&self) -> u8 {
        0
    }
}

fn mode_name(m: ContactMode) -> &'static str {
    m.as_str()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn quiet() -> SimConfig {
        SimConfig {
            speed: 0.0,
            camera: CameraModel {
                position_noise: 0.0,
                angle_noise: 0.0,
                dropout: 0.0,
                ..CameraModel::default()
            },
            ..SimConfig::default()
        }
    }

    #[test]
    fn free_flight_is_ballistic_and_the_camera_runs_at_its_rate() {
        let mut cfg = quiet();
        cfg.initial = [40.0, 60.0, 0.3, 2.0, 5.0, 1.0];
        let mut rig = SimRig::new(cfg.clone()).unwrap();
        rig.wait_until(0.5);
        let want = flight(rig.params(), &DiskState::from_array(cfg.initial), 0.5);
        let got = rig.log().lock().unwrap().disk.unwrap();
        for (a, b) in got.to_array().iter().zip(want.to_array()) {
            assert!((a - b).abs() < 1e-9, "{got:?} vs {want:?}");
        }
        let mut frames = Vec::new();
        while let Some(f) = rig.next_frame() {
            frames.push(f);
        }
        // Exposures at 0, 1/60, ..., delivered 20 ms later: those exposed by 0.48 s.
        assert_eq!(frames.len(), 29);
        let f = frames[10];
        let z = flight(rig.params(), &DiskState::from_array(cfg.initial), f.stamp);
        assert!((f.x - z.x).abs() < 1e-9 && (f.y - z.y).abs() < 1e-9);
    }

    #[test]
    fn a_falling_disk_bounces_off_the_still_batter_where_it_touches() {
        let mut cfg = quiet();
        cfg.initial = [30.0, 20.0, 0.0, 0.0, 0.0, 0.0];
        let mut rig = SimRig::new(cfg).unwrap();
        // Hold the batter still with no torque (no friction to fight).
        rig.wait_until(1.0);
        let log = rig.log();
        let l = log.lock().unwrap();
        let hit = l.impacts.first().copied().unwrap();
        // Falls from y = 20 until its edge meets the surface at y = R + h = 6.
        let t = ((20.0f64 - 6.0) * 2.0 / 85.5).sqrt();
        assert!((hit.time - t).abs() < 1e-9, "{} vs {t}", hit.time);
        assert!((hit.pre.y - 6.0).abs() < 1e-6);
        // Newton's law with e on a still flat batter, no spin or slip.
        assert!((hit.post.yd + 0.7 * hit.pre.yd).abs() < 1e-6);
        assert!(hit.post.xd.abs() < 1e-9);
    }

    #[test]
    fn runs_repeat_exactly_with_the_seed_and_differ_without() {
        let run = |seed| {
            let mut cfg = SimConfig {
                speed: 0.0,
                seed,
                ..SimConfig::default()
            };
            cfg.camera.dropout = 0.2;
            let mut rig = SimRig::new(cfg).unwrap();
            rig.command(0.3);
            rig.wait_until(0.4);
            let mut v = Vec::new();
            while let Some(f) = rig.next_frame() {
                v.push((f.stamp, f.x, f.y, f.phi));
            }
            (v, rig.joint().unwrap().theta_dot)
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5), run(6));
    }

    #[test]
    fn motor_never_exceeds_its_limits() {
        let mut rig = SimRig::new(quiet()).unwrap();
        rig.command(1e6);
        rig.wait_until(2.0);
        let log = rig.log();
        let l = log.lock().unwrap();
        assert!(l.max_torque <= 12.0 && l.max_torque_asked > 12.0);
        assert!(l.max_speed <= 8.0 + 1e-12 && l.max_theta <= 1.2 + 1e-12);
        assert!(l.limit_hits > 0);
    }

    #[test]
    fn a_reader_holding_the_log_neither_stops_the_rig_nor_loses_anything() {
        let run = |hold: bool| {
            let mut rig = SimRig::new(SimConfig {
                speed: 0.0,
                initial: [30.0, 20.0, 0.0, 0.0, 0.0, 0.0],
                ..quiet()
            })
            .unwrap();
            let log = rig.log();
            let guard = hold.then(|| log.lock().unwrap());
            // Bounces on the still batter, with the log held throughout.
            for k in 1..=1500 {
                rig.command(0.0);
                rig.wait_until(f64::from(k) * 1e-3);
            }
            if let Some(g) = &guard {
                assert!(g.impacts.is_empty() && g.samples.is_empty());
            }
            drop(guard);
            rig.wait_until(1.501);
            log.lock().unwrap().clone()
        };
        let (held, free) = (run(true), run(false));
        assert!(!free.impacts.is_empty() && !free.apexes.is_empty());
        assert_eq!(held.impacts.len(), free.impacts.len());
        assert_eq!(held.apexes.len(), free.apexes.len());
        assert_eq!(held.samples.len(), free.samples.len());
        assert_eq!(held.frames, free.frames);
        assert_eq!(held.time, free.time);
        assert_eq!(
            held.disk.map(|d| d.to_array()),
            free.disk.map(|d| d.to_array())
        );
        // Dropping the rig shows what its last call left.
        let mut rig = SimRig::new(quiet()).unwrap();
        let log = rig.log();
        let guard = log.lock().unwrap();
        rig.command(1e6);
        drop(guard);
        drop(rig);
        assert!(log.lock().unwrap().max_torque_asked >= 1e6);
    }

    #[test]
    fn a_mirrored_partner_bats_the_mirror_image_and_both_bridges_see_every_frame() {
        // A disk falling onto the partner (pivot at x = 150, facing -x) at
        // x = 120 on the table is the mirror of one falling at x = 30 onto
        // the paper's batter: same contact time, mirrored rebound.
        let partner = PartnerBatter {
            pose: TablePose::new(150.0, 0.0, -1.0).unwrap(),
            theta0: 0.0,
        };
        let cfg = SimConfig {
            speed: 1e3,
            initial: [120.0, 20.0, 0.0, 3.0, 0.0, 0.0],
            partner: Some(partner),
            table: TableBounds {
                x_max: 180.0,
                ..TableBounds::SIMULATED
            },
            ..quiet()
        };
        let table = SimTable::new(cfg.clone()).unwrap();
        let (mut a, mut b) = (table.rig(0).unwrap(), table.rig(1).unwrap());
        assert!(table.rig(2).is_none());
        both_until(&mut a, &mut b, 1.0);
        let hit = table.log().lock().unwrap().impacts[0];
        let mut single = quiet();
        single.initial = [30.0, 20.0, 0.0, -3.0, 0.0, 0.0];
        let mut one = SimRig::new(single).unwrap();
        one.wait_until(1.0);
        let want = one.log().lock().unwrap().impacts[0];
        assert_eq!(hit.batter, 1);
        assert!((hit.time - want.time).abs() < 1e-9);
        let (p, q) = (hit.post, want.post);
        assert!((p.x - (150.0 - q.x)).abs() < 1e-6 && (p.xd + q.xd).abs() < 1e-6);
        assert!((p.y - q.y).abs() < 1e-6 && (p.yd - q.yd).abs() < 1e-6);
        // One camera: the same frames, in the table's frame, to both.
        let (mut fa, mut fb) = (Vec::new(), Vec::new());
        while let Some(f) = a.next_frame() {
            fa.push(f);
        }
        while let Some(f) = b.next_frame() {
            fb.push(f);
        }
        assert_eq!(fa, fb);
        assert!(fa.len() >= 58 && (fa[0].x - 120.0).abs() < 1e-9);
        // A bridge restarted: the frames of the time no rig was held never
        // reach the new one; it reads from the next frame on.
        drop(b);
        a.wait_until(2.0);
        assert!(a.next_frame().is_some());
        let mut b = table.rig(1).unwrap();
        assert!(b.next_frame().is_none());
        both_until(&mut a, &mut b, 2.1);
        let fresh: Vec<Frame> = std::iter::from_fn(|| b.next_frame()).collect();
        assert!(
            !fresh.is_empty() && fresh.iter().all(|f| f.stamp > 2.0),
            "{fresh:?}"
        );
        // The batter the disk hit took the kick; the other did not move.
        assert!(a.joint().unwrap().theta.abs() < 1e-4);
        // A one-batter rig refuses a partner; a shared table must run in
        // real time.
        assert!(SimRig::new(cfg.clone()).is_err());
        assert!(SimTable::new(SimConfig { speed: 0.0, ..cfg }).is_err());
        assert_eq!(table.log().lock().unwrap().left_behind, 0);
    }

    /// Both bridges of a shared table to `t`, each on its own thread, in
    /// 1 ms ticks as a bridge's loop makes them.
    fn both_until(a: &mut TableRig, b: &mut TableRig, t: f64) {
        let tick = |r: &mut TableRig| {
            while r.now() + 1e-9 < t {
                let next = (r.now() + 1e-3).min(t);
                r.wait_until(next);
            }
        };
        std::thread::scope(|s| {
            s.spawn(|| tick(a));
            tick(b);
        });
    }

    #[test]
    fn a_shared_table_runs_in_step_with_the_slower_bridge() {
        let cfg = SimConfig {
            speed: 1e3,
            initial: [60.0, 30.0, 0.0, 0.0, 0.0, 0.0],
            partner: Some(PartnerBatter {
                pose: TablePose::new(150.0, 0.0, -1.0).unwrap(),
                theta0: 0.0,
            }),
            table: TableBounds {
                x_max: 180.0,
                ..TableBounds::SIMULATED
            },
            ..quiet()
        };
        let table = SimTable::new(cfg).unwrap();
        let (mut a, mut b) = (table.rig(0).unwrap(), table.rig(1).unwrap());
        // Each loop ticks to 0.3 s; one stalls 40 ms (wall) at 0.1 s, the
        // other at 0.2 s. After every tick, each finds the table at its own
        // tick's time: the other never ran it ahead while it was stalled.
        let run = |r: &mut TableRig, stall_at: u32| {
            let mut ahead = 0.0_f64;
            for k in 1..=300 {
                if k == stall_at {
                    std::thread::sleep(Duration::from_millis(40));
                }
                let t = f64::from(k) * 1e-3;
                r.wait_until(t);
                ahead = ahead.max(r.now() - t);
            }
            ahead
        };
        let (ahead_a, ahead_b) = std::thread::scope(|s| {
            let h = s.spawn(|| run(&mut a, 100));
            let ahead_b = run(&mut b, 200);
            (h.join().unwrap(), ahead_b)
        });
        assert!(
            ahead_a.abs() < 1e-9 && ahead_b.abs() < 1e-9,
            "{ahead_a} {ahead_b}"
        );
        assert_eq!(table.log().lock().unwrap().left_behind, 0);
        // A held rig whose bridge stops ticking (hung) is waited for up to
        // STRAGGLER_LIMIT once, then left behind: the other's table goes on
        // without waiting for it again.
        for k in 301..=340 {
            a.wait_until(f64::from(k) * 1e-3);
        }
        assert_eq!(table.log().lock().unwrap().left_behind, 1);
        assert!((a.now() - 0.34).abs() < 1e-9);
        // Caught up, it is in step again: the table waits for it...
        b.wait_until(0.34);
        assert!((b.now() - 0.34).abs() < 1e-9);
        // ...until its rig is dropped (its bridge stopped): never waited for.
        drop(b);
        for k in 341..=400 {
            a.wait_until(f64::from(k) * 1e-3);
        }
        let l = table.log().lock().unwrap().clone();
        assert_eq!(l.left_behind, 1);
        assert!((l.time - 0.4).abs() < 1e-9);
    }

    #[test]
    fn blackouts_and_bad_configs() {
        let mut cfg = quiet();
        cfg.camera.blackouts = vec![[0.1, 0.3]];
        let mut rig = SimRig::new(cfg).unwrap();
        rig.wait_until(0.5);
        let mut stamps = Vec::new();
        while let Some(f) = rig.next_frame() {
            stamps.push(f.stamp);
        }
        assert!(stamps.iter().all(|t| !(0.1..0.3).contains(t)));
        assert_eq!(rig.log().lock().unwrap().frames_lost, 12);
        let mut bad = quiet();
        bad.motor.inertia = f64::NAN;
        assert!(SimRig::new(bad).is_err());
        let mut inside = quiet();
        inside.initial = [10.0, 1.0, 0.0, 0.0, 0.0, 0.0];
        assert!(SimRig::new(inside).is_err());
    }
}
