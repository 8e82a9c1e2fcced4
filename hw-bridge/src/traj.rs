//! Batter references: the cubic of paper section 4.4 from the batter's
//! state to the next planned impact, and a braking profile to a hold.

/// The batter's desired motion at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reference {
    /// Angle, rad.
    pub theta: f64,
    /// Velocity, rad/s.
    pub theta_dot: f64,
    /// Acceleration (the feedforward term), rad/s^2.
    pub theta_ddot: f64,
}

/// theta(t) = a3 s^3 + a2 s^2 + a1 s + a0, s = t - t0, for t in [t0, t1]
/// (section 4.4): from (theta0, theta_dot0) at t0 to (theta1, theta_dot1)
/// at t1. Past t1 it continues at the end velocity (constant velocity, no
/// acceleration), so a late tick never sees the cubic's extrapolation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cubic {
    t0: f64,
    t1: f64,
    a: [f64; 4],
}

/// The largest magnitudes along a cubic.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peaks {
    /// max |theta|, rad.
    pub theta: f64,
    /// max |theta_dot|, rad/s.
    pub theta_dot: f64,
    /// max |theta_ddot|, rad/s^2.
    pub theta_ddot: f64,
}

impl Cubic {
    /// The cubic from `start` at `t0` to (`theta1`, `theta_dot1`) at `t1`;
    /// `None` unless t1 > t0 and every number is finite.
    pub fn new(t0: f64, start: Reference, t1: f64, theta1: f64, theta_dot1: f64) -> Option<Self> {
        let t = t1 - t0;
        let (th0, w0) = (start.theta, start.theta_dot);
        if !(t > 0.0)
            || ![t0, t1, th0, w0, theta1, theta_dot1]
                .iter()
                .all(|v| v.is_finite())
        {
            return None;
        }
        let a2 = (-2.0 * w0 * t - theta_dot1 * t - 3.0 * th0 + 3.0 * theta1) / (t * t);
        let a3 = (w0 * t + theta_dot1 * t + 2.0 * th0 - 2.0 * theta1) / (t * t * t);
        Some(Self {
            t0,
            t1,
            a: [th0, w0, a2, a3],
        })
    }

    /// Start time, s.
    pub fn start(&self) -> f64 {
        self.t0
    }

    /// End time (the impact), s.
    pub fn end(&self) -> f64 {
        self.t1
    }

    /// The reference at `t`.
    pub fn at(&self, t: f64) -> Reference {
        let [a0, a1, a2, a3] = self.a;
        let s = (t - self.t0).clamp(0.0, self.t1 - self.t0);
        let r = Reference {
            theta: ((a3 * s + a2) * s + a1) * s + a0,
            theta_dot: (3.0 * a3 * s + 2.0 * a2) * s + a1,
            theta_ddot: 6.0 * a3 * s + 2.0 * a2,
        };
        if t > self.t1 {
            Reference {
                theta: r.theta + r.theta_dot * (t - self.t1),
                theta_ddot: 0.0,
                ..r
            }
        } else {
            r
        }
    }

    /// Peak angle, velocity and acceleration over [t0, t1]. The
    /// acceleration is linear, so its peak is at an end; the velocity's is
    /// at an end or at its vertex; the angle's at an end or where the
    /// velocity is zero.
    pub fn peaks(&self) -> Peaks {
        let [_, a1, a2, a3] = self.a;
        let span = self.t1 - self.t0;
        let mut ts = vec![0.0, span];
        if a3 != 0.0 {
            ts.push(-a2 / (3.0 * a3));
            // theta_dot = 3 a3 s^2 + 2 a2 s + a1 = 0
            let disc = 4.0 * a2 * a2 - 12.0 * a3 * a1;
            if disc >= 0.0 {
                let r = disc.sqrt();
                ts.push((-2.0 * a2 + r) / (6.0 * a3));
                ts.push((-2.0 * a2 - r) / (6.0 * a3));
            }
        } else if a2 != 0.0 {
            ts.push(-a1 / (2.0 * a2));
        }
        let mut p = Peaks {
            theta: 0.0,
            theta_dot: 0.0,
            theta_ddot: 0.0,
        };
        for s in ts.into_iter().filter(|s| (0.0..=span).contains(s)) {
            let r = self.at(self.t0 + s);
            p.theta = p.theta.max(r.theta.abs());
            p.theta_dot = p.theta_dot.max(r.theta_dot.abs());
            p.theta_ddot = p.theta_ddot.max(r.theta_ddot.abs());
        }
        p
    }
}

/// Constant deceleration from (theta0, theta_dot0) at t0 to rest, then
/// hold the angle where it stopped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Brake {
    t0: f64,
    theta0: f64,
    theta_dot0: f64,
    decel: f64,
}

impl Brake {
    /// Brake from `start` at `t0` with deceleration `decel` (> 0) rad/s^2.
    pub fn new(t0: f64, start: Reference, decel: f64) -> Self {
        Self {
            t0,
            theta0: start.theta,
            theta_dot0: start.theta_dot,
            decel: decel.abs().max(1e-9),
        }
    }

    /// Where the batter comes to rest, rad.
    pub fn stop_angle(&self) -> f64 {
        self.theta0 + self.theta_dot0 * self.theta_dot0.abs() / (2.0 * self.decel)
    }

    /// The reference at `t`.
    pub fn at(&self, t: f64) -> Reference {
        let stop_after = self.theta_dot0.abs() / self.decel;
        let s = (t - self.t0).max(0.0);
        if s >= stop_after {
            return Reference {
                theta: self.stop_angle(),
                theta_dot: 0.0,
                theta_ddot: 0.0,
            };
        }
        let a = -self.decel * self.theta_dot0.signum();
        Reference {
            theta: self.theta0 + self.theta_dot0 * s + 0.5 * a * s * s,
            theta_dot: self.theta_dot0 + a * s,
            theta_ddot: a,
        }
    }
}

/// What the batter follows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Segment {
    /// To the next impact.
    Cubic(Cubic),
    /// To rest and a hold.
    Brake(Brake),
}

impl Segment {
    /// The reference at `t`.
    pub fn at(&self, t: f64) -> Reference {
        match self {
            Segment::Cubic(c) => c.at(t),
            Segment::Brake(b) => b.at(t),
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn cubic_meets_its_four_boundary_conditions() {
        let start = Reference {
            theta: 0.1,
            theta_dot: -0.4,
            theta_ddot: 0.0,
        };
        let c = Cubic::new(2.0, start, 2.6, -0.3, 1.2).unwrap();
        let a = c.at(2.0);
        let b = c.at(2.6);
        assert!((a.theta - 0.1).abs() < 1e-12 && (a.theta_dot + 0.4).abs() < 1e-12);
        assert!((b.theta + 0.3).abs() < 1e-12 && (b.theta_dot - 1.2).abs() < 1e-12);
        // Velocity is the derivative of the angle (central difference).
        let h = 1e-6;
        let d = (c.at(2.3 + h).theta - c.at(2.3 - h).theta) / (2.0 * h);
        assert!((d - c.at(2.3).theta_dot).abs() < 1e-6);
        let dd = (c.at(2.3 + h).theta_dot - c.at(2.3 - h).theta_dot) / (2.0 * h);
        assert!((dd - c.at(2.3).theta_ddot).abs() < 1e-5);
        // Past the end: constant velocity.
        let late = c.at(2.7);
        assert!((late.theta - (-0.3 + 0.12)).abs() < 1e-12 && late.theta_ddot == 0.0);
    }

    #[test]
    fn peaks_bound_a_dense_sampling() {
        let start = Reference {
            theta: 0.5,
            theta_dot: 2.0,
            theta_ddot: 0.0,
        };
        let c = Cubic::new(0.0, start, 0.4, -0.2, 0.5).unwrap();
        let p = c.peaks();
        let mut m = Peaks {
            theta: 0.0,
            theta_dot: 0.0,
            theta_ddot: 0.0,
        };
        for i in 0..=4000 {
            let r = c.at(0.4 * i as f64 / 4000.0);
            m.theta = m.theta.max(r.theta.abs());
            m.theta_dot = m.theta_dot.max(r.theta_dot.abs());
            m.theta_ddot = m.theta_ddot.max(r.theta_ddot.abs());
        }
        assert!(p.theta >= m.theta - 1e-12 && p.theta <= m.theta + 1e-6);
        assert!(p.theta_dot >= m.theta_dot - 1e-12 && p.theta_dot <= m.theta_dot + 1e-6);
        assert!((p.theta_ddot - m.theta_ddot).abs() < 1e-9);
    }

    #[test]
    fn no_cubic_without_time_or_with_nan() {
        let s = Reference::default();
        assert!(Cubic::new(1.0, s, 1.0, 0.0, 0.0).is_none());
        assert!(Cubic::new(1.0, s, 2.0, f64::NAN, 0.0).is_none());
    }

    #[test]
    fn brake_stops_and_holds() {
        let b = Brake::new(
            1.0,
            Reference {
                theta: 0.2,
                theta_dot: -2.0,
                theta_ddot: 0.0,
            },
            40.0,
        );
        assert!((b.stop_angle() - (0.2 - 4.0 / 80.0)).abs() < 1e-12);
        let r = b.at(1.0 + 0.05);
        assert!(r.theta_dot.abs() < 1e-12 && (r.theta - b.stop_angle()).abs() < 1e-12);
        let mid = b.at(1.025);
        assert!((mid.theta_dot + 1.0).abs() < 1e-12 && (mid.theta_ddot - 40.0).abs() < 1e-12);
        assert_eq!(b.at(5.0).theta, b.stop_angle());
    }
}
