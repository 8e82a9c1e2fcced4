//! The bridge's disk estimator: a Kalman filter on the model's flight
//! (linear between impacts: constant velocity in x and phi, constant
//! acceleration in y), with camera frames that arrive late, and impacts
//! predicted from the batter's encoder with the planning model.
//!
//! Each axis (x, y, phi) is a two-state filter (position, velocity) with
//! white-acceleration process noise. A frame exposed at `stamp`, applied at
//! `now`, is compared with the state predicted back to `stamp` (the
//! measurement row is [1, -(now - stamp)]); the correlation of process
//! noise over that short lag (the camera's latency, 20 ms) is neglected.
//! A frame exposed before the last registered impact is dropped: it shows
//! the disk before a bat the filter has already applied.
//!
//! Impacts: each tick the estimate is flown forward and checked against
//! the batter's surface at the encoder's angle; when the gap closes on the
//! batter the model's impact is applied with the encoder's velocity and the
//! velocity variances are widened by the impact's uncertainty. The filter
//! therefore predicts through camera drop-outs, bats included.

use flatland_core::{DiskState, Params, bat, flight, wrap_angle};
use nalgebra::{Matrix2, RowVector2, Vector2};
use serde::{Deserialize, Serialize};

use crate::rig::{Frame, Joint};
use flatland_core::contact::{on_batter, relative};

/// Noise and timing of the estimator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorConfig {
    /// Camera position noise, cm (1 sigma).
    pub position_noise: f64,
    /// Camera orientation noise, rad (1 sigma).
    pub angle_noise: f64,
    /// White-acceleration spectral density of x and y, cm^2/s^3.
    pub accel_density: f64,
    /// The same for phi, rad^2/s^3.
    pub spin_accel_density: f64,
    /// Velocity uncertainty an impact adds, cm/s (1 sigma).
    pub impact_velocity_sigma: f64,
    /// Spin uncertainty an impact adds, rad/s (1 sigma).
    pub impact_spin_sigma: f64,
    /// Frames before the estimate is published.
    pub frames_to_start: u32,
    /// Innovations beyond this many sigmas are refused as outliers.
    pub gate_sigmas: f64,
    /// After this many refused frames in a row the filter restarts from the
    /// camera.
    pub restart_after: u32,
    /// Batter length, cm (contact beyond it misses).
    pub batter_length: f64,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            position_noise: 0.1,
            angle_noise: 0.02,
            accel_density: 0.1,
            spin_accel_density: 0.02,
            impact_velocity_sigma: 0.5,
            impact_spin_sigma: 0.05,
            frames_to_start: 8,
            gate_sigmas: 6.0,
            restart_after: 3,
            batter_length: 75.0,
        }
    }
}

/// An impact the estimator registered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Registered {
    /// Rig time, s.
    pub time: f64,
    /// Batter angle at it, rad.
    pub theta: f64,
}

/// The estimator.
#[derive(Debug, Clone)]
pub struct Estimator {
    cfg: EstimatorConfig,
    params: Params,
    /// Mean at `t`.
    z: DiskState,
    /// Covariance of (x, xd), (y, yd), (phi, phid).
    p: [Matrix2<f64>; 3],
    t: f64,
    frames: u32,
    last_frame: Option<f64>,
    refused_in_row: u32,
    bats: u64,
    last_impact: Option<f64>,
    last_gap: Option<f64>,
    /// Recent encoder readings (time, reading), newest last.
    joints: [(f64, Joint); JOINT_HISTORY],
}

/// Encoder readings kept, one per tick.
const JOINT_HISTORY: usize = 8;

/// How long before the estimated contact the batter's velocity is read:
/// the estimate's contact time is off by a millisecond or two, and the
/// reading after the real contact carries the impact's kick.
const VELOCITY_LOOKBACK: f64 = 0.003;

const VELOCITY_PRIOR: f64 = 100.0;

impl Estimator {
    /// A fresh estimator that knows nothing yet.
    pub fn new(cfg: EstimatorConfig, params: Params) -> Self {
        Self {
            cfg,
            params,
            z: DiskState::default(),
            p: [Matrix2::zeros(); 3],
            t: 0.0,
            frames: 0,
            last_frame: None,
            refused_in_row: 0,
            bats: 0,
            last_impact: None,
            last_gap: None,
            joints: [(f64::NEG_INFINITY, Joint::default()); JOINT_HISTORY],
        }
    }

    /// The estimate, once enough frames have come in.
    pub fn state(&self) -> Option<DiskState> {
        (self.frames >= self.cfg.frames_to_start).then_some(self.z)
    }

    /// Time of the estimate, s.
    pub fn time(&self) -> f64 {
        self.t
    }

    /// Exposure time of the last frame used.
    pub fn last_frame(&self) -> Option<f64> {
        self.last_frame
    }

    /// Impacts registered.
    pub fn bats(&self) -> u64 {
        self.bats
    }

    /// One-sigma position uncertainty, cm.
    pub fn position_sigma(&self) -> f64 {
        (self.p[0][(0, 0)] + self.p[1][(0, 0)]).sqrt()
    }

    /// Forget the disk (it was lost).
    pub fn reset(&mut self) {
        self.frames = 0;
        self.last_gap = None;
    }

    /// Fly the estimate to `now` against the batter at `joint`; returns the
    /// impact when one happened in this interval.
    pub fn predict(&mut self, now: f64, joint: Joint) -> Option<Registered> {
        let dt = now - self.t;
        if self.frames == 0 || !(dt > 0.0) {
            self.t = self.t.max(now);
            return None;
        }
        let g = self.params.gravity();
        let z1 = flight(&self.params, &self.z, dt);
        let rel = relative(&self.params, joint.theta, &z1);
        let mut hit = None;
        match self.last_gap {
            Some(before)
                if before > 0.0
                    && rel.gap <= 0.0
                    && on_batter(rel.along, self.cfg.batter_length) =>
            {
                // Back the disk up to where the gap closed (linear in the gap
                // over one tick) and bat it with the encoder's velocity from
                // a little before.
                let f = before / (before - rel.gap);
                let tc = dt * f;
                let pre = flight(&self.params, &self.z, tc);
                let w = self.velocity_before(self.t + tc - VELOCITY_LOOKBACK, joint);
                match bat(&self.params, &pre, w, 1) {
                    Ok(out) => {
                        self.z = flight(&self.params, &out.post, dt - tc);
                        self.bats += 1;
                        let time = self.t + tc;
                        self.last_impact = Some(time);
                        hit = Some(Registered {
                            time,
                            theta: joint.theta,
                        });
                    }
                    Err(_) => self.z = z1,
                }
            }
            _ => self.z = z1,
        }
        let _ = g;
        let q = [
            self.cfg.accel_density,
            self.cfg.accel_density,
            self.cfg.spin_accel_density,
        ];
        let f = Matrix2::new(1.0, dt, 0.0, 1.0);
        for (p, q) in self.p.iter_mut().zip(q) {
            let qm = Matrix2::new(dt.powi(3) / 3.0, dt * dt / 2.0, dt * dt / 2.0, dt) * q;
            *p = f * *p * f.transpose() + qm;
        }
        if hit.is_some() {
            let v = self.cfg.impact_velocity_sigma.powi(2);
            self.p[0][(1, 1)] += v;
            self.p[1][(1, 1)] += v;
            self.p[2][(1, 1)] += self.cfg.impact_spin_sigma.powi(2);
        }
        self.t = now;
        self.last_gap = Some(relative(&self.params, joint.theta, &self.z).gap);
        self.joints.rotate_left(1);
        self.joints[JOINT_HISTORY - 1] = (now, joint);
        hit
    }

    /// The newest reading at or before `t` (the oldest kept if none).
    fn velocity_before(&self, t: f64, now: Joint) -> f64 {
        self.joints
            .iter()
            .rev()
            .find(|(at, _)| *at <= t)
            .or_else(|| self.joints.iter().find(|(at, _)| at.is_finite()))
            .map_or(now.theta_dot, |(_, j)| j.theta_dot)
    }

    /// Use a camera frame (call after [`Estimator::predict`] to the current
    /// time). Returns false when the frame was dropped (older than the last
    /// frame or impact, or an outlier).
    pub fn measure(&mut self, frame: &Frame) -> bool {
        if ![frame.stamp, frame.x, frame.y, frame.phi]
            .iter()
            .all(|v| v.is_finite())
        {
            return false;
        }
        if self.last_frame.is_some_and(|t| frame.stamp <= t)
            || self.last_impact.is_some_and(|t| frame.stamp <= t)
        {
            return false;
        }
        if self.frames == 0 {
            self.start(frame);
            return true;
        }
        let lag = (self.t - frame.stamp).max(0.0);
        let g = self.params.gravity();
        let h = RowVector2::new(1.0, -lag);
        let r = [
            self.cfg.position_noise.powi(2),
            self.cfg.position_noise.powi(2),
            self.cfg.angle_noise.powi(2),
        ];
        let state = [
            (self.z.x, self.z.xd, 0.0, frame.x),
            (self.z.y, self.z.yd, g, frame.y),
            (self.z.phi, self.z.phid, 0.0, frame.phi),
        ];
        // Gate on the position innovation of all three axes together.
        let mut innov = [0.0; 3];
        let mut s = [0.0; 3];
        let mut worst: f64 = 0.0;
        for i in 0..3 {
            let (pos, vel, acc, meas) = state[i];
            let predicted = pos - vel * lag + 0.5 * acc * lag * lag;
            innov[i] = if i == 2 {
                wrap_angle(meas - predicted)
            } else {
                meas - predicted
            };
            s[i] = (h * self.p[i] * h.transpose())[(0, 0)] + r[i];
            worst = worst.max(innov[i].abs() / s[i].sqrt());
        }
        if worst > self.cfg.gate_sigmas {
            self.refused_in_row += 1;
            if self.refused_in_row >= self.cfg.restart_after {
                tracing::debug!(worst, "estimator restarts from the camera");
                self.start(frame);
                return true;
            }
            return false;
        }
        self.refused_in_row = 0;
        let mut xs = [
            Vector2::new(self.z.x, self.z.xd),
            Vector2::new(self.z.y, self.z.yd),
            Vector2::new(self.z.phi, self.z.phid),
        ];
        for i in 0..3 {
            let k = self.p[i] * h.transpose() / s[i];
            xs[i] += k * innov[i];
            self.p[i] = (Matrix2::identity() - k * h) * self.p[i];
        }
        self.z = DiskState {
            x: xs[0][0],
            xd: xs[0][1],
            y: xs[1][0],
            yd: xs[1][1],
            phi: xs[2][0],
            phid: xs[2][1],
        };
        self.frames += 1;
        self.last_frame = Some(frame.stamp);
        true
    }

    fn start(&mut self, frame: &Frame) {
        // Fly the exposure's pose to now at rest; velocity unknown.
        let lag = (self.t - frame.stamp).max(0.0);
        self.z = DiskState {
            x: frame.x,
            y: frame.y,
            phi: frame.phi,
            ..DiskState::default()
        };
        self.z = flight(&self.params, &self.z, lag);
        let pos = self.cfg.position_noise.powi(2);
        let ang = self.cfg.angle_noise.powi(2);
        let v = VELOCITY_PRIOR * VELOCITY_PRIOR;
        // Uncertain at exposure, then flown (unknown velocity) to now.
        let f = Matrix2::new(1.0, lag, 0.0, 1.0);
        self.p = [pos, pos, ang].map(|r| f * Matrix2::new(r, 0.0, 0.0, v) * f.transpose());
        self.frames = 1;
        self.refused_in_row = 0;
        self.last_frame = Some(frame.stamp);
        self.last_gap = None;
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn refuses_stale_and_wild_frames() {
        let mut est = Estimator::new(EstimatorConfig::default(), Params::paper());
        let f = |stamp, x| Frame {
            stamp,
            x,
            y: 50.0,
            phi: 0.0,
        };
        assert!(est.measure(&f(0.0, 20.0)));
        est.predict(0.02, Joint::default());
        assert!(est.measure(&f(0.016, 20.0)));
        assert!(!est.measure(&f(0.016, 20.0)), "a repeat");
        assert!(!est.measure(&f(0.010, 20.0)), "an older frame");
        est.predict(0.04, Joint::default());
        assert!(!est.measure(&f(0.033, 90.0)), "an outlier");
        assert!(!est.measure(&Frame {
            stamp: 0.05,
            x: f64::NAN,
            y: 1.0,
            phi: 0.0
        }));
    }
}
