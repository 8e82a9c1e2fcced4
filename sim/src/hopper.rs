//! A simulated bow-leg hopper: the robot a hopper controller drives when
//! there is no real one (DESIGN.md "The hopper"; the planner's model, but
//! flown the way a robot would fly it).
//!
//! What it has that the planning model does not:
//! - continuous time with a fixed step; the leg is a servo that swings at
//!   a limited rate toward its commanded angle, so it may still be moving
//!   after the apex where the model sets it;
//! - the bow's cocking is quantised (`e_quantum`);
//! - the touchdown is found from the geometry at each step, with the leg's
//!   actual angle, against every stone's top *and sides*: a foot that
//!   strikes a stone's side or digs into a top while swinging, a body that
//!   touches a stone, a foot that slips (|tan alpha| > mu) or a leg that is
//!   not compressing at touchdown, and a body that falls past every stone
//!   are falls, which end the run (the model sees none of them);
//! - a state estimate with noise and latency at its own rate, and a foot
//!   switch that reports each touchdown at once.
//!
//! The stance is the model's impulse ([`flatland_core::hopper::stance`]),
//! at the actual angle and the quantised e. Seeded: one seed, one run
//! (with `speed` 0 nothing depends on the wall clock).

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use flatland_core::hopper::{
    BodyState, HopperParams, HopperParamsSpec, Stone, Terrain, body_flight, stance,
};
use flatland_core::rng::Rng;
use flatland_hopper::{BodyEstimate, HopperRobot};
use serde::{Deserialize, Serialize};

/// The body state estimate's sensor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HopperSensor {
    /// Estimates per second.
    pub rate_hz: f64,
    /// From measurement to delivery, s.
    pub latency: f64,
    /// Standard deviations: position (cm), velocity (cm/s), angle (rad),
    /// spin (rad/s).
    pub position_noise: f64,
    /// cm/s.
    pub velocity_noise: f64,
    /// rad.
    pub angle_noise: f64,
    /// rad/s.
    pub spin_noise: f64,
}

impl Default for HopperSensor {
    fn default() -> Self {
        Self {
            rate_hz: 200.0,
            latency: 0.005,
            position_noise: 0.0,
            velocity_noise: 0.0,
            angle_noise: 0.0,
            spin_noise: 0.0,
        }
    }
}

impl HopperSensor {
    /// Camera-like noise: 0.5 mm, 3 mm/s-class velocity (differenced
    /// positions), 5 mrad, 0.05 rad/s.
    pub fn noisy() -> Self {
        Self {
            position_noise: 0.05,
            velocity_noise: 0.3,
            angle_noise: 0.005,
            spin_noise: 0.05,
            ..Self::default()
        }
    }
}

/// The simulated hopper's configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HopperSimConfig {
    /// Noise seed.
    pub seed: u64,
    /// The body and leg (the planner's parameters, by default the same).
    pub params: HopperParamsSpec,
    /// The ground; empty: flat at 0.
    pub stones: Vec<Stone>,
    /// Initial body state (x, y, phi, xd, yd, phid).
    pub initial: [f64; 6],
    /// Initial leg angle, rad.
    pub alpha0: f64,
    /// Integration step, s.
    pub step: f64,
    /// The leg servo's top swing rate, rad/s.
    pub servo_rate: f64,
    /// The cocking's resolution (e is applied rounded to a multiple).
    pub e_quantum: f64,
    /// The body's radius: a stone closer to the centre of mass is a fall, cm.
    pub body_radius: f64,
    /// The estimate.
    pub sensor: HopperSensor,
    /// Wall-clock speed: 1 real time, 0 as fast as possible.
    pub speed: f64,
    /// Record the true state this often, s (0: never).
    pub record_every: f64,
}

impl Default for HopperSimConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            params: HopperParamsSpec::default(),
            stones: Vec::new(),
            initial: [0.0, 30.0, 0.0, 0.0, 0.0, 0.0],
            alpha0: 0.0,
            step: 0.0005,
            servo_rate: 8.0,
            e_quantum: 0.02,
            body_radius: 3.0,
            sensor: HopperSensor::default(),
            speed: 1.0,
            record_every: 0.01,
        }
    }
}

/// One touchdown as flown.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SimTouchdown {
    /// s.
    pub time: f64,
    /// Foot at touchdown, cm.
    pub foot_x: f64,
    /// The stone landed on.
    pub stone: usize,
    /// The leg's actual angle and the applied e.
    pub alpha: f64,
    /// Applied (quantised) restitution.
    pub restitution: f64,
    /// Foot to the stone's nearer edge, cm.
    pub edge_distance: f64,
    /// Body before and after.
    pub pre: BodyState,
    /// After liftoff.
    pub post: BodyState,
}

/// A true-state sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct HopperSample {
    /// s.
    pub time: f64,
    /// The body.
    pub body: BodyState,
    /// The leg's angle, rad.
    pub alpha: f64,
}

/// What happened.
#[derive(Debug, Clone, Default, Serialize)]
pub struct HopperLog {
    /// Every touchdown.
    pub touchdowns: Vec<SimTouchdown>,
    /// Every apex (time, state).
    pub apexes: Vec<(f64, BodyState)>,
    /// The fall that ended the run: (time, why).
    pub fall: Option<(f64, String)>,
    /// True-state samples.
    pub samples: Vec<HopperSample>,
    /// The body now (None after a fall).
    pub body: Option<BodyState>,
    /// Time now, s.
    pub time: f64,
}

/// Why a simulation could not be set up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid hopper simulation: {0}")]
pub struct HopperSimError(pub String);

/// The simulated hopper. Its log is shared ([`HopperSim::log`]); it is
/// copied there at most every 20 ms of hopper time and only when no reader
/// holds it (the loop never waits), and in full when the hopper is dropped.
pub struct HopperSim {
    cfg: HopperSimConfig,
    params: HopperParams,
    terrain: Terrain,
    rng: Rng,
    t: f64,
    body: Option<BodyState>,
    alpha: f64,
    alpha_cmd: f64,
    e_cmd: f64,
    captures: u64,
    in_flight: VecDeque<(f64, BodyEstimate)>,
    contacts: VecDeque<f64>,
    next_record: f64,
    next_share: f64,
    wall_start: Instant,
    own: HopperLog,
    log: Arc<Mutex<HopperLog>>,
}

impl HopperSim {
    /// A hopper from its config, checked.
    pub fn new(cfg: HopperSimConfig) -> Result<Self, HopperSimError> {
        let err = |m: String| HopperSimError(m);
        let params = cfg.params.validate().map_err(|e| err(e.to_string()))?;
        let terrain = if cfg.stones.is_empty() {
            Terrain::flat()
        } else {
            Terrain::new(cfg.stones.clone()).map_err(|e| err(e.to_string()))?
        };
        let s = &cfg.sensor;
        let positive = [cfg.step, cfg.servo_rate, cfg.body_radius, s.rate_hz];
        let ok = positive.iter().all(|v| v.is_finite() && *v > 0.0)
            && [
                cfg.e_quantum,
                cfg.speed,
                cfg.record_every,
                s.latency,
                s.position_noise,
                s.velocity_noise,
                s.angle_noise,
                s.spin_noise,
            ]
            .iter()
            .all(|v| v.is_finite() && *v >= 0.0)
            && cfg.alpha0.is_finite();
        if !ok {
            return Err(err(
                "step, servo rate, body radius and sensor rate must be positive; quantum, speed, latency and noise >= 0; all finite".into(),
            ));
        }
        let body = BodyState::from_array(cfg.initial);
        if !body.is_finite() {
            return Err(err("the initial state must be finite".into()));
        }
        let mut sim = Self {
            rng: Rng::new(cfg.seed),
            params,
            terrain,
            t: 0.0,
            body: Some(body),
            alpha: cfg.alpha0,
            alpha_cmd: cfg.alpha0,
            e_cmd: 1.0,
            captures: 0,
            in_flight: VecDeque::new(),
            contacts: VecDeque::new(),
            next_record: 0.0,
            next_share: 0.0,
            wall_start: Instant::now(),
            own: HopperLog {
                body: Some(body),
                ..HopperLog::default()
            },
            log: Arc::default(),
            cfg,
        };
        if let Some(why) = sim.collision(&body, sim.alpha) {
            return Err(err(format!("the initial state is not clear: {why}")));
        }
        sim.share(true);
        Ok(sim)
    }

    /// The shared log.
    pub fn log(&self) -> Arc<Mutex<HopperLog>> {
        Arc::clone(&self.log)
    }

    /// The hopper's time, s.
    pub fn now(&self) -> f64 {
        self.t
    }

    /// The leg's actual angle, rad (its encoder).
    pub fn leg_angle(&self) -> f64 {
        self.alpha
    }

    /// The terrain.
    pub fn terrain(&self) -> &Terrain {
        &self.terrain
    }

    /// The body's parameters.
    pub fn params(&self) -> &HopperParams {
        &self.params
    }

    /// The simulation's settings.
    pub fn config(&self) -> &HopperSimConfig {
        &self.cfg
    }

    /// Whether it has fallen.
    pub fn fallen(&self) -> bool {
        self.own.fall.is_some()
    }

    /// Command the leg's angle (the servo swings toward it) and the cocking
    /// for the next touchdown. Non-finite commands are ignored.
    pub fn command(&mut self, alpha: f64, e: f64) {
        if alpha.is_finite() {
            self.alpha_cmd = alpha;
        }
        if e.is_finite() && e > 0.0 {
            self.e_cmd = if self.cfg.e_quantum > 0.0 {
                (e / self.cfg.e_quantum).round() * self.cfg.e_quantum
            } else {
                e
            };
        }
    }

    /// The next delivered estimate, if one is due.
    pub fn next_estimate(&mut self) -> Option<BodyEstimate> {
        match self.in_flight.front() {
            Some((at, _)) if *at <= self.t + 1e-12 => self.in_flight.pop_front().map(|(_, e)| e),
            _ => None,
        }
    }

    /// The foot switch: the time of a touchdown since the last call.
    pub fn next_contact(&mut self) -> Option<f64> {
        self.contacts.pop_front()
    }

    /// Run the physics to time `t` (and, with `speed` > 0, wait for the
    /// wall clock to get there).
    pub fn wait_until(&mut self, t: f64) {
        while self.t + 1e-12 < t {
            let dt = (t - self.t).min(self.cfg.step);
            self.step(dt);
            self.sense();
            self.record();
        }
        if self.t >= self.next_share {
            self.next_share = self.t + 0.02;
            self.share(false);
        }
        if self.cfg.speed > 0.0 {
            let wall = Duration::from_secs_f64((t / self.cfg.speed).max(0.0));
            let elapsed = self.wall_start.elapsed();
            if wall > elapsed {
                std::thread::sleep(wall - elapsed);
            }
        }
    }

    fn foot(&self, z: &BodyState, alpha: f64) -> (f64, f64) {
        let d = self.params.hip_offset();
        let l = self.params.leg_length();
        let (sp, cp) = z.phi.sin_cos();
        (
            z.x - d * sp + l * alpha.sin(),
            z.y + d * cp - l * alpha.cos(),
        )
    }

    /// A fall in this configuration: the body touching a stone, or the
    /// foot inside one (below its top, between its sides).
    fn collision(&self, z: &BodyState, alpha: f64) -> Option<String> {
        let r = self.cfg.body_radius;
        let (fx, fy) = self.foot(z, alpha);
        for (i, s) in self.terrain.stones().iter().enumerate() {
            // Distance from the centre of mass to the stone's region.
            let dx = (s.x_left - z.x).max(z.x - s.x_right).max(0.0);
            let dy = (z.y - s.top).max(0.0);
            if dx.hypot(dy) < r {
                return Some(format!("the body hit stone {i}"));
            }
            if s.x_left < fx && fx < s.x_right && fy < s.top - 1e-9 {
                return Some(format!("the foot is inside stone {i}"));
            }
        }
        let lowest = self
            .terrain
            .stones()
            .iter()
            .map(|s| s.top)
            .fold(f64::INFINITY, f64::min);
        (z.y < lowest - 50.0).then(|| "fell between the stones".into())
    }

    fn fall(&mut self, why: String) {
        tracing::info!(t = self.t, "simulated hopper fell: {why}");
        if self.own.fall.is_none() {
            self.own.fall = Some((self.t, why));
        }
        self.body = None;
        self.own.body = None;
    }

    fn step(&mut self, dt: f64) {
        let Some(z0) = self.body else {
            self.t += dt;
            self.own.time = self.t;
            return;
        };
        let g = self.params.gravity();
        let a0 = self.alpha;
        let max = self.cfg.servo_rate * dt;
        let a1 = a0 + (self.alpha_cmd - a0).clamp(-max, max);
        let z1 = body_flight(g, &z0, dt);
        let (f0, f1) = (self.foot(&z0, a0), self.foot(&z1, a1));
        // Touchdown: the foot comes down through a stone's top while over
        // it. The earliest such crossing within the step, by bisection.
        let mut hit: Option<(f64, usize)> = None;
        for (i, s) in self.terrain.stones().iter().enumerate() {
            if !(f0.1 >= s.top && f1.1 < s.top) {
                continue;
            }
            let gap = |u: f64| {
                let z = body_flight(g, &z0, u * dt);
                let f = self.foot(&z, a0 + (a1 - a0) * u);
                (f.1 - s.top, f.0)
            };
            let (mut lo, mut hi) = (0.0, 1.0);
            for _ in 0..50 {
                let m = 0.5 * (lo + hi);
                if gap(m).0 >= 0.0 {
                    lo = m;
                } else {
                    hi = m;
                }
            }
            let fx = gap(hi).1;
            if s.x_left <= fx && fx <= s.x_right && hit.is_none_or(|(u, _)| hi < u) {
                hit = Some((hi, i));
            }
        }
        if let Some((u, i)) = hit {
            let tau = u * dt;
            let pre = body_flight(g, &z0, tau);
            let alpha = a0 + (a1 - a0) * u;
            let (sa, ca) = alpha.sin_cos();
            let st = stance(&self.params, &pre, sa, ca, self.e_cmd);
            let (fx, _) = self.foot(&pre, alpha);
            self.t += tau;
            self.alpha = alpha;
            if !(st.compression < 0.0) {
                self.fall(format!(
                    "the foot struck stone {i} with the leg not compressing"
                ));
                return;
            }
            if alpha.tan().abs() > self.params.friction() {
                self.fall(format!("the foot slipped on stone {i}"));
                return;
            }
            let stone = self.terrain.stones()[i];
            self.own.touchdowns.push(SimTouchdown {
                time: self.t,
                foot_x: fx,
                stone: i,
                alpha,
                restitution: self.e_cmd,
                edge_distance: stone.edge_distance(fx),
                pre,
                post: st.post,
            });
            self.contacts.push_back(self.t);
            self.body = Some(st.post);
            self.own.body = self.body;
            self.own.time = self.t;
            // The rest of the step from liftoff.
            let rest = dt - tau;
            if rest > 1e-12 {
                self.step(rest);
            }
            return;
        }
        if let Some(why) = self.collision(&z1, a1) {
            self.t += dt;
            self.fall(why);
            return;
        }
        if z0.yd > 0.0 && z1.yd <= 0.0 {
            let ta = z0.yd / -g;
            self.own.apexes.push((self.t + ta, body_flight(g, &z0, ta)));
        }
        self.body = Some(z1);
        self.alpha = a1;
        self.t += dt;
        self.own.body = self.body;
        self.own.time = self.t;
    }

    fn sense(&mut self) {
        let s = self.cfg.sensor;
        loop {
            let at = self.captures as f64 / s.rate_hz;
            if self.t + 1e-12 < at {
                break;
            }
            self.captures += 1;
            let Some(z) = self.body else { continue };
            let z = body_flight(self.params.gravity(), &z, at - self.t);
            let mut n = |sd: f64| self.rng.gaussian() * sd;
            let state = BodyState {
                x: z.x + n(s.position_noise),
                y: z.y + n(s.position_noise),
                phi: z.phi + n(s.angle_noise),
                xd: z.xd + n(s.velocity_noise),
                yd: z.yd + n(s.velocity_noise),
                phid: z.phid + n(s.spin_noise),
            };
            self.in_flight
                .push_back((at + s.latency, BodyEstimate { stamp: at, state }));
        }
    }

    fn record(&mut self) {
        if self.cfg.record_every <= 0.0 || self.t + 1e-12 < self.next_record {
            return;
        }
        self.next_record += self.cfg.record_every;
        if let Some(body) = self.body {
            self.own.samples.push(HopperSample {
                time: self.t,
                body,
                alpha: self.alpha,
            });
        }
    }

    fn share(&mut self, wait: bool) {
        let shared = if wait {
            Some(
                self.log
                    .lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner),
            )
        } else {
            match self.log.try_lock() {
                Ok(l) => Some(l),
                Err(std::sync::TryLockError::Poisoned(p)) => Some(p.into_inner()),
                Err(std::sync::TryLockError::WouldBlock) => None,
            }
        };
        if let Some(mut l) = shared {
            l.clone_from(&self.own);
        }
    }
}

impl Drop for HopperSim {
    fn drop(&mut self) {
        self.share(true);
    }
}

impl HopperRobot for HopperSim {
    fn now(&self) -> f64 {
        HopperSim::now(self)
    }
    fn wait_until(&mut self, t: f64) {
        HopperSim::wait_until(self, t);
    }
    fn leg_angle(&self) -> f64 {
        HopperSim::leg_angle(self)
    }
    fn command(&mut self, alpha: f64, restitution: f64) {
        HopperSim::command(self, alpha, restitution);
    }
    fn next_estimate(&mut self) -> Option<BodyEstimate> {
        HopperSim::next_estimate(self)
    }
    fn next_contact(&mut self) -> Option<f64> {
        HopperSim::next_contact(self)
    }
    fn default_realtime_priority(&self) -> u8 {
        0
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use flatland_core::hopper::simulate_hops;

    fn quiet() -> HopperSimConfig {
        HopperSimConfig {
            speed: 0.0,
            ..HopperSimConfig::default()
        }
    }

    #[test]
    fn a_leg_set_before_the_apex_flies_the_models_hop() {
        // The leg already at its angle: the sim's touchdown and liftoff are
        // the model's, to the step's bisection.
        let mut cfg = quiet();
        cfg.initial = [0.0, 30.0, 0.0, 10.0, 0.0, 0.0];
        cfg.alpha0 = 0.1;
        let mut sim = HopperSim::new(cfg.clone()).unwrap();
        sim.command(0.1, 1.0);
        sim.wait_until(1.0);
        let model = simulate_hops(
            sim.params(),
            &Terrain::flat(),
            &BodyState::from_array(cfg.initial),
            &[0.1, 1.0],
        )
        .unwrap();
        let log = sim.log();
        drop(sim);
        let l = log.lock().unwrap();
        let td = l.touchdowns[0];
        assert!((td.time - model.hops[0].time).abs() < 1e-9, "{td:?}");
        assert!((td.foot_x - model.hops[0].foot_x).abs() < 1e-6);
        for (a, b) in td.post.to_array().iter().zip(model.hops[0].post.to_array()) {
            assert!((a - b).abs() < 1e-6, "{td:?} vs {:?}", model.hops[0]);
        }
        assert!(l.fall.is_none());
    }

    #[test]
    fn the_servo_is_rate_limited_and_e_is_quantised() {
        let mut sim = HopperSim::new(quiet()).unwrap();
        sim.command(0.4, 1.013);
        sim.wait_until(0.025);
        assert!((sim.leg_angle() - 0.2).abs() < 1e-9, "{}", sim.leg_angle());
        sim.wait_until(0.1);
        assert!((sim.leg_angle() - 0.4).abs() < 1e-12);
        assert!((sim.e_cmd - 1.02).abs() < 1e-12);
    }

    #[test]
    fn a_foot_into_a_stones_side_or_a_slip_is_a_fall() {
        // Beside a tall stone, the leg swung into its side.
        let mut cfg = quiet();
        cfg.stones = vec![
            Stone {
                x_left: -20.0,
                x_right: 5.0,
                top: 0.0,
            },
            Stone {
                x_left: 5.2,
                x_right: 20.0,
                top: 15.0,
            },
        ];
        cfg.initial = [0.0, 22.0, 0.0, 0.0, 0.0, 0.0];
        let mut sim = HopperSim::new(cfg.clone()).unwrap();
        sim.command(0.6, 1.0);
        sim.wait_until(1.0);
        let why = sim.log().lock().unwrap().fall.clone().unwrap().1;
        assert!(why.contains("stone 1"), "{why}");
        // A leg beyond the friction cone slips.
        let mut cfg = quiet();
        cfg.params.friction = 0.2;
        cfg.initial = [0.0, 30.0, 0.0, 0.0, 0.0, 0.0];
        cfg.alpha0 = 0.3;
        let mut sim = HopperSim::new(cfg).unwrap();
        sim.wait_until(1.0);
        let why = sim.log().lock().unwrap().fall.clone().unwrap().1;
        assert!(why.contains("slipped"), "{why}");
        // Falling between stones.
        let mut cfg = quiet();
        cfg.stones = vec![Stone {
            x_left: 10.0,
            x_right: 20.0,
            top: 0.0,
        }];
        let mut sim = HopperSim::new(cfg).unwrap();
        sim.wait_until(3.0);
        assert!(sim.fallen());
    }

    #[test]
    fn estimates_arrive_late_at_their_rate_and_repeat_with_the_seed() {
        let run = |seed| {
            let mut cfg = quiet();
            cfg.seed = seed;
            cfg.sensor = HopperSensor::noisy();
            let mut sim = HopperSim::new(cfg).unwrap();
            sim.wait_until(0.1);
            let mut v = Vec::new();
            while let Some(e) = sim.next_estimate() {
                v.push((e.stamp, e.state.x, e.state.yd));
            }
            v
        };
        let a = run(3);
        // 200 Hz, 5 ms late: stamps 0 .. 0.095.
        assert_eq!(a.len(), 20);
        assert!((a[1].0 - 0.005).abs() < 1e-12);
        assert_eq!(a, run(3));
        assert_ne!(a, run(4));
    }

    #[test]
    fn bad_configs_are_refused() {
        for f in [
            |c: &mut HopperSimConfig| c.step = 0.0,
            |c: &mut HopperSimConfig| c.servo_rate = f64::NAN,
            |c: &mut HopperSimConfig| c.initial[0] = f64::INFINITY,
            |c: &mut HopperSimConfig| c.sensor.latency = -1.0,
            |c: &mut HopperSimConfig| c.initial[1] = 5.0, // foot in the ground
        ] {
            let mut c = quiet();
            f(&mut c);
            assert!(HopperSim::new(c).is_err());
        }
    }
}
