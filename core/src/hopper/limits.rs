//! The hopper's feasible region (DESIGN.md): the leg's range, the bow's
//! range, a minimum flight, the foot inside its stone, the foot holding,
//! and footholds when a course names them.

use serde::{Deserialize, Serialize};

use super::model::Hop;
use super::params::HopperParams;

/// Hopper limits refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum HopLimitsError {
    /// A limit is NaN or outside its range.
    #[error("hopper limit {name} = {value} is out of range: {range}")]
    OutOfRange {
        /// The field.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        range: &'static str,
    },
}

/// Hopper limits as a user writes them, with DESIGN.md's defaults.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HopLimitsSpec {
    /// |alpha| at most this, rad: the leg's range.
    pub max_abs_alpha: f64,
    /// e at least this: the bow's least cocking.
    pub min_restitution: f64,
    /// e at most this (e > 1: the bow's stored energy).
    pub max_restitution: f64,
    /// Every flight, from the given state or the last liftoff to the
    /// touchdown, at least this, s: the leg needs the time to swing.
    pub min_flight: f64,
    /// The foot at least this far inside its stone's edges, cm.
    pub edge_margin: f64,
    /// Between two hops the leg swings from the angle it landed at to the
    /// next one; at the apex where the model sets it, the lowest point of
    /// that sweep must be at least this far above the stones within a
    /// leg's length of the hip, cm (see [`HopViolation::Swing`]).
    pub swing_clearance: f64,
}

impl Default for HopLimitsSpec {
    fn default() -> Self {
        Self {
            max_abs_alpha: 0.6,
            min_restitution: 0.5,
            max_restitution: 1.3,
            min_flight: 0.1,
            edge_margin: 0.5,
            swing_clearance: 1.0,
        }
    }
}

impl HopLimitsSpec {
    /// Check the limits.
    ///
    /// ```
    /// use flatland_core::hopper::HopLimitsSpec;
    /// assert!(HopLimitsSpec::default().validate().is_ok());
    /// assert!(HopLimitsSpec { min_restitution: 1.5, ..Default::default() }.validate().is_err());
    /// ```
    pub fn validate(&self) -> Result<HopLimits, HopLimitsError> {
        let s = *self;
        let check = |name, value: f64, ok: bool, range| {
            if value.is_finite() && ok {
                Ok(())
            } else {
                Err(HopLimitsError::OutOfRange { name, value, range })
            }
        };
        check(
            "max_abs_alpha",
            s.max_abs_alpha,
            s.max_abs_alpha > 0.0 && s.max_abs_alpha < 1.5,
            "in (0, 1.5) rad",
        )?;
        check(
            "min_restitution",
            s.min_restitution,
            s.min_restitution >= 0.0,
            ">= 0",
        )?;
        check(
            "max_restitution",
            s.max_restitution,
            s.max_restitution > s.min_restitution,
            "> min_restitution",
        )?;
        check("min_flight", s.min_flight, s.min_flight > 0.0, "> 0")?;
        check("edge_margin", s.edge_margin, s.edge_margin >= 0.0, ">= 0")?;
        check(
            "swing_clearance",
            s.swing_clearance,
            s.swing_clearance >= 0.0,
            ">= 0",
        )?;
        Ok(HopLimits(s))
    }
}

/// Validated hopper limits.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HopLimits(HopLimitsSpec);

/// One broken hopper limit. Hops are numbered from 1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "limit", rename_all = "snake_case")]
pub enum HopViolation {
    /// |alpha| beyond its range.
    Alpha {
        /// Which hop.
        hop: usize,
        /// alpha, rad.
        value: f64,
        /// The bound.
        bound: f64,
    },
    /// e outside its range.
    Restitution {
        /// Which hop.
        hop: usize,
        /// e.
        value: f64,
        /// The bound crossed.
        bound: f64,
    },
    /// A flight shorter than the minimum.
    MinFlight {
        /// The flight ending at this hop's touchdown.
        hop: usize,
        /// Its length, s.
        value: f64,
        /// The bound.
        bound: f64,
    },
    /// The foot closer to its stone's edge than the margin.
    Edge {
        /// Which hop.
        hop: usize,
        /// The distance to the nearer edge, cm.
        value: f64,
        /// The margin.
        bound: f64,
    },
    /// The foot slips: |tan alpha| > mu.
    Slip {
        /// Which hop.
        hop: usize,
        /// |tan alpha|.
        value: f64,
        /// mu.
        bound: f64,
    },
    /// The leg cannot swing from the angle of the hop before to this
    /// hop's without its foot passing within the clearance of a stone:
    /// the model sets the leg at the apex in no time, a real leg sweeps
    /// there (through the vertical, its lowest, when the two angles have
    /// opposite signs). Checked from the second hop of a plan: the first
    /// one's sweep starts from the leg as it is, which the request does
    /// not carry; a controller checks that one itself.
    Swing {
        /// Which hop (its apex before).
        hop: usize,
        /// The sweep's lowest foot above those stones, cm.
        value: f64,
        /// The clearance.
        bound: f64,
    },
    /// The foot landed on another stone than the foothold named.
    Foothold {
        /// Which hop.
        hop: usize,
        /// The stone landed on.
        value: usize,
        /// The stone named.
        bound: usize,
    },
}

impl HopLimits {
    /// The fields.
    pub fn spec(&self) -> HopLimitsSpec {
        self.0
    }

    /// Call `f` for each broken limit of a run's hops (`params`: mu and
    /// the leg's length); `footholds`, when given, names the stone of
    /// each hop.
    pub fn for_each_violation(
        &self,
        hops: &[Hop],
        params: &HopperParams,
        footholds: Option<&[usize]>,
        mut f: impl FnMut(HopViolation),
    ) {
        let s = self.0;
        let friction = params.friction();
        for (k, h) in hops.iter().enumerate() {
            let hop = k + 1;
            if let Some(before) = k.checked_sub(1).and_then(|j| hops.get(j)) {
                let gap = swing_gap(params.leg_length(), before.alpha, h.alpha, h.swing_room);
                if gap < s.swing_clearance {
                    f(HopViolation::Swing {
                        hop,
                        value: gap,
                        bound: s.swing_clearance,
                    });
                }
            }
            if !(h.alpha.abs() <= s.max_abs_alpha) {
                f(HopViolation::Alpha {
                    hop,
                    value: h.alpha,
                    bound: s.max_abs_alpha,
                });
            }
            if h.restitution < s.min_restitution {
                f(HopViolation::Restitution {
                    hop,
                    value: h.restitution,
                    bound: s.min_restitution,
                });
            } else if h.restitution > s.max_restitution {
                f(HopViolation::Restitution {
                    hop,
                    value: h.restitution,
                    bound: s.max_restitution,
                });
            }
            if h.flight < s.min_flight {
                f(HopViolation::MinFlight {
                    hop,
                    value: h.flight,
                    bound: s.min_flight,
                });
            }
            if h.edge_distance < s.edge_margin {
                f(HopViolation::Edge {
                    hop,
                    value: h.edge_distance,
                    bound: s.edge_margin,
                });
            }
            let tan = h.alpha.tan().abs();
            if tan > friction {
                f(HopViolation::Slip {
                    hop,
                    value: tan,
                    bound: friction,
                });
            }
            if let Some(&want) = footholds.and_then(|fh| fh.get(k)) {
                if h.stone != want {
                    f(HopViolation::Foothold {
                        hop,
                        value: h.stone,
                        bound: want,
                    });
                }
            }
        }
    }

    /// Every broken limit.
    pub fn violations(
        &self,
        hops: &[Hop],
        params: &HopperParams,
        footholds: Option<&[usize]>,
    ) -> Vec<HopViolation> {
        let mut v = Vec::new();
        self.for_each_violation(hops, params, footholds, |x| v.push(x));
        v
    }

    /// True when no limit is broken.
    pub fn is_feasible(
        &self,
        hops: &[Hop],
        params: &HopperParams,
        footholds: Option<&[usize]>,
    ) -> bool {
        let mut ok = true;
        self.for_each_violation(hops, params, footholds, |_| ok = false);
        ok
    }
}

/// The lowest point of a leg of length `l` swept from world angle `from`
/// to `to` with the hip `room` cm above the stones: through the vertical
/// when the angles have opposite signs, else at the smaller |angle|.
#[inline]
pub fn swing_gap(l: f64, from: f64, to: f64, room: f64) -> f64 {
    let lowest = if from * to <= 0.0 {
        1.0
    } else {
        from.cos().max(to.cos())
    };
    room - l * lowest
}
