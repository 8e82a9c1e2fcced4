//! The feasible region of DESIGN.md: what the rig can actually do.

use serde::{Deserialize, Serialize};

use crate::model::{BatterPose, Impact};

/// Why a set of limits was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum LimitsError {
    /// A limit is NaN, or a bound that must be positive is not.
    #[error("limit {name} must be finite and > 0, got {value}")]
    NotPositive {
        /// The field.
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// The batter velocity range is empty or not finite.
    #[error("batter velocity range ({min}, {max}) rad/s is empty or not finite")]
    EmptyRange {
        /// Lower bound.
        min: f64,
        /// Upper bound.
        max: f64,
    },
}

/// Limits as a user writes them, with DESIGN.md's defaults. Turn them into
/// [`Limits`] with [`LimitsSpec::validate`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LimitsSpec {
    /// Every flight time must be at least this, s (the paper's 0.2).
    pub min_flight: f64,
    /// Batter velocity at impact must exceed this, rad/s (strict).
    pub theta_dot_min: f64,
    /// Batter velocity at impact must be below this, rad/s (strict).
    pub theta_dot_max: f64,
    /// |theta| at impact at most this, rad.
    pub max_abs_theta: f64,
    /// Contact point at most this far from the pivot along the batter, cm.
    pub max_reach: f64,
}

impl Default for LimitsSpec {
    fn default() -> Self {
        Self {
            min_flight: 0.2,
            theta_dot_min: -0.5,
            theta_dot_max: 3.0,
            max_abs_theta: 0.6,
            max_reach: 70.0,
        }
    }
}

impl LimitsSpec {
    /// Check the limits and precompute the trig-free angle bound.
    ///
    /// ```
    /// use flatland_core::LimitsSpec;
    /// assert!(LimitsSpec::default().validate().is_ok());
    /// assert!(LimitsSpec { theta_dot_min: 4.0, ..Default::default() }.validate().is_err());
    /// ```
    pub fn validate(&self) -> Result<Limits, LimitsError> {
        let s = *self;
        for (name, value) in [
            ("min_flight", s.min_flight),
            ("max_abs_theta", s.max_abs_theta),
            ("max_reach", s.max_reach),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(LimitsError::NotPositive { name, value });
            }
        }
        if !(s.theta_dot_min.is_finite() && s.theta_dot_max.is_finite())
            || s.theta_dot_min >= s.theta_dot_max
        {
            return Err(LimitsError::EmptyRange {
                min: s.theta_dot_min,
                max: s.theta_dot_max,
            });
        }
        let cos_max_theta = if s.max_abs_theta >= core::f64::consts::PI {
            -2.0
        } else {
            s.max_abs_theta.cos()
        };
        Ok(Limits {
            spec: s,
            cos_max_theta,
        })
    }
}

/// A validated feasible region.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// The limits as given.
    spec: LimitsSpec,
    /// cos(max_abs_theta): |theta| <= max iff cos theta >= this, so the check
    /// needs no atan2 (theta lies in (-pi, pi]).
    cos_max_theta: f64,
}

impl Default for Limits {
    fn default() -> Self {
        match LimitsSpec::default().validate() {
            Ok(l) => l,
            Err(_) => unreachable!("default limits are valid"),
        }
    }
}

/// One limit that one flight or bat breaks. Bats and flights count from 1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "limit", rename_all = "snake_case")]
#[non_exhaustive]
pub enum Violation {
    /// A flight shorter than the minimum.
    MinFlight {
        /// Which flight (flight k ends at bat k; flight N+1 is the final one).
        flight: usize,
        /// Its duration, s.
        value: f64,
        /// The minimum, s.
        bound: f64,
    },
    /// Batter velocity outside (theta_dot_min, theta_dot_max).
    ThetaDot {
        /// Which bat.
        bat: usize,
        /// The velocity, rad/s.
        value: f64,
        /// The range, rad/s.
        bound: [f64; 2],
    },
    /// Batter angle beyond +-max_abs_theta.
    Theta {
        /// Which bat.
        bat: usize,
        /// The angle, rad.
        value: f64,
        /// The bound on |theta|, rad.
        bound: f64,
    },
    /// Contact point beyond the batter's reach.
    Reach {
        /// Which bat.
        bat: usize,
        /// Distance from the pivot along the batter, cm.
        value: f64,
        /// The maximum, cm.
        bound: f64,
    },
}

impl core::fmt::Display for Violation {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            Self::MinFlight {
                flight,
                value,
                bound,
            } => {
                write!(f, "flight {flight} lasts {value:.4} s < {bound} s")
            }
            Self::ThetaDot { bat, value, bound } => {
                write!(
                    f,
                    "bat {bat}: batter velocity {value:.5} rad/s outside ({}, {})",
                    bound[0], bound[1]
                )
            }
            Self::Theta { bat, value, bound } => {
                write!(f, "bat {bat}: batter angle {value:.5} rad beyond +-{bound}")
            }
            Self::Reach { bat, value, bound } => {
                write!(
                    f,
                    "bat {bat}: contact {value:.3} cm along the batter > {bound} cm"
                )
            }
        }
    }
}

impl Limits {
    /// The limits as given.
    pub fn spec(&self) -> LimitsSpec {
        self.spec
    }

    /// True when a batter pose is within the angle and reach limits
    /// (trig-free).
    #[inline]
    pub fn pose_ok(&self, pose: &BatterPose<f64>) -> bool {
        pose.cos >= self.cos_max_theta && pose.reach <= self.spec.max_reach
    }

    /// Call `report` for every limit the plan breaks; `flights` are the N + 1
    /// flight times and `impacts` the N impacts the model computed for them.
    /// Allocation-free and trig-free unless something is violated.
    pub fn for_each_violation(
        &self,
        flights: impl IntoIterator<Item = f64>,
        impacts: &[Impact<f64>],
        mut report: impl FnMut(Violation),
    ) {
        let s = &self.spec;
        for (i, t) in flights.into_iter().enumerate() {
            if !(t >= s.min_flight) {
                report(Violation::MinFlight {
                    flight: i + 1,
                    value: t,
                    bound: s.min_flight,
                });
            }
        }
        for (i, imp) in impacts.iter().enumerate() {
            let bat = i + 1;
            let w = imp.theta_dot;
            if !(w > s.theta_dot_min && w < s.theta_dot_max) {
                report(Violation::ThetaDot {
                    bat,
                    value: w,
                    bound: [s.theta_dot_min, s.theta_dot_max],
                });
            }
            if !(imp.pose.cos >= self.cos_max_theta) {
                report(Violation::Theta {
                    bat,
                    value: imp.theta(),
                    bound: s.max_abs_theta,
                });
            }
            if !(imp.pose.reach <= s.max_reach) {
                report(Violation::Reach {
                    bat,
                    value: imp.pose.reach,
                    bound: s.max_reach,
                });
            }
        }
    }

    /// Every violation, collected.
    pub fn violations(
        &self,
        flights: impl IntoIterator<Item = f64>,
        impacts: &[Impact<f64>],
    ) -> Vec<Violation> {
        let mut out = Vec::new();
        self.for_each_violation(flights, impacts, |v| out.push(v));
        out
    }

    /// True when nothing is violated.
    pub fn is_feasible(
        &self,
        flights: impl IntoIterator<Item = f64>,
        impacts: &[Impact<f64>],
    ) -> bool {
        let mut ok = true;
        self.for_each_violation(flights, impacts, |_| ok = false);
        ok
    }
}

/// The flight times (t1, ..., tN+1) of a flat control vector.
pub fn flight_times(u: &[f64]) -> impl Iterator<Item = f64> + '_ {
    u.iter().step_by(2).copied()
}
