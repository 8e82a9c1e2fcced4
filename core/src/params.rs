//! Model parameters (paper section 5.1) as a validated type.

use serde::{Deserialize, Serialize};

use crate::impact::ContactGeometry;

/// Why a parameter set was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ParamError {
    /// Gravity must be finite and strictly negative (it pulls along -y).
    #[error("gravity must be finite and < 0 cm/s^2 (along -y), got {0}")]
    Gravity(f64),
    /// The disk radius must be finite and > 0.
    #[error("disk radius must be finite and > 0 cm, got {0}")]
    Radius(f64),
    /// The radius of gyration squared must be finite and > 0.
    #[error("radius of gyration squared must be finite and > 0 cm^2, got {0}")]
    Gyration(f64),
    /// The batter offset must be finite and >= 0.
    #[error("batter offset h must be finite and >= 0 cm, got {0}")]
    Offset(f64),
    /// Poisson's restitution must lie in (0, 1].
    #[error("restitution e must lie in (0, 1], got {0}")]
    Restitution(f64),
    /// Coulomb friction must be finite and >= 0.
    #[error("friction mu must be finite and >= 0, got {0}")]
    Friction(f64),
}

/// Parameters as a user writes them (TOML, JSON, protobuf): plain fields with
/// the paper's defaults. Turn them into [`Params`] with [`ParamsSpec::validate`].
///
/// ```
/// use flatland_core::ParamsSpec;
/// let p = ParamsSpec { restitution: 0.8, ..ParamsSpec::default() }.validate().unwrap();
/// assert_eq!(p.restitution(), 0.8);
/// assert!(ParamsSpec { restitution: 1.5, ..ParamsSpec::default() }.validate().is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ParamsSpec {
    /// Gravity along world y, cm/s^2 (the table's 5 degree tilt gives -85.5).
    pub gravity: f64,
    /// Disk radius R, cm.
    pub radius: f64,
    /// Radius of gyration squared rho^2, cm^2, for unit mass. `None` means a
    /// uniform disk, R^2 / 2.
    pub gyration_sq: Option<f64>,
    /// Batter offset h: centre line of the batter to its contact surface, cm.
    pub batter_offset: f64,
    /// Poisson's coefficient of restitution e, in (0, 1].
    pub restitution: f64,
    /// Coulomb friction coefficient mu, >= 0.
    pub friction: f64,
}

impl Default for ParamsSpec {
    fn default() -> Self {
        Self {
            gravity: -85.5,
            radius: 3.0,
            gyration_sq: None,
            batter_offset: 3.0,
            restitution: 0.7,
            friction: 0.25,
        }
    }
}

impl ParamsSpec {
    /// Check every field and precompute what the model needs.
    pub fn validate(&self) -> Result<Params, ParamError> {
        let s = *self;
        if !(s.gravity.is_finite() && s.gravity < 0.0) {
            return Err(ParamError::Gravity(s.gravity));
        }
        if !(s.radius.is_finite() && s.radius > 0.0) {
            return Err(ParamError::Radius(s.radius));
        }
        let rho2 = s.gyration_sq.unwrap_or(0.5 * s.radius * s.radius);
        if !(rho2.is_finite() && rho2 > 0.0) {
            return Err(ParamError::Gyration(rho2));
        }
        if !(s.batter_offset.is_finite() && s.batter_offset >= 0.0) {
            return Err(ParamError::Offset(s.batter_offset));
        }
        if !(s.restitution.is_finite() && s.restitution > 0.0 && s.restitution <= 1.0) {
            return Err(ParamError::Restitution(s.restitution));
        }
        if !(s.friction.is_finite() && s.friction >= 0.0) {
            return Err(ParamError::Friction(s.friction));
        }
        let standoff = s.radius + s.batter_offset;
        Ok(Params {
            spec: s,
            rho2,
            standoff,
            standoff_sq: standoff * standoff,
            contact: ContactGeometry::disk(s.radius, rho2),
        })
    }
}

/// A validated parameter set. Only [`ParamsSpec::validate`] makes one, so
/// every model function may assume the values are in range.
///
/// ```
/// let p = flatland_core::Params::paper();
/// assert_eq!(p.gravity(), -85.5);
/// assert_eq!(p.gyration_sq(), 4.5);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    /// The fields as given, kept so a plan can record what it used.
    spec: ParamsSpec,
    /// rho^2 resolved from the spec (uniform disk when unset).
    rho2: f64,
    /// R + h: the distance from the batter's centre line to the disk centre
    /// at contact, used by the batter-angle geometry on every bat.
    standoff: f64,
    /// (R + h)^2, precomputed for the same reason.
    standoff_sq: f64,
    /// The disk as a body touching a line, with its contact inertia.
    contact: ContactGeometry,
}

impl Default for Params {
    fn default() -> Self {
        Self::paper()
    }
}

impl Params {
    /// The paper's setup (section 5.1).
    pub fn paper() -> Self {
        match ParamsSpec::default().validate() {
            Ok(p) => p,
            // The defaults are constants checked by a unit test.
            Err(_) => unreachable!("paper defaults are valid"),
        }
    }
    /// The spec this was validated from (with `gyration_sq` as given).
    pub fn spec(&self) -> ParamsSpec {
        self.spec
    }
    /// Gravity along world y, cm/s^2.
    pub fn gravity(&self) -> f64 {
        self.spec.gravity
    }
    /// Disk radius R, cm.
    pub fn radius(&self) -> f64 {
        self.spec.radius
    }
    /// rho^2, cm^2.
    pub fn gyration_sq(&self) -> f64 {
        self.rho2
    }
    /// Batter offset h, cm.
    pub fn batter_offset(&self) -> f64 {
        self.spec.batter_offset
    }
    /// Restitution e.
    pub fn restitution(&self) -> f64 {
        self.spec.restitution
    }
    /// Friction mu.
    pub fn friction(&self) -> f64 {
        self.spec.friction
    }
    /// R + h, cm.
    pub fn standoff(&self) -> f64 {
        self.standoff
    }
    pub(crate) fn standoff_sq(&self) -> f64 {
        self.standoff_sq
    }
    /// The contact geometry of the disk on the batter.
    pub fn contact(&self) -> &ContactGeometry {
        &self.contact
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_defaults_validate() {
        assert!(ParamsSpec::default().validate().is_ok());
    }

    #[test]
    fn each_out_of_range_field_is_named() {
        let d = ParamsSpec::default();
        let cases = [
            (ParamsSpec { gravity: 1.0, ..d }, "gravity"),
            (
                ParamsSpec {
                    gravity: f64::NAN,
                    ..d
                },
                "gravity",
            ),
            (ParamsSpec { radius: 0.0, ..d }, "radius"),
            (ParamsSpec { radius: -1.0, ..d }, "radius"),
            (
                ParamsSpec {
                    gyration_sq: Some(0.0),
                    ..d
                },
                "gyration",
            ),
            (
                ParamsSpec {
                    batter_offset: -0.1,
                    ..d
                },
                "offset",
            ),
            (
                ParamsSpec {
                    restitution: 0.0,
                    ..d
                },
                "restitution",
            ),
            (
                ParamsSpec {
                    restitution: 1.01,
                    ..d
                },
                "restitution",
            ),
            (
                ParamsSpec {
                    friction: -0.1,
                    ..d
                },
                "friction",
            ),
            (
                ParamsSpec {
                    friction: f64::INFINITY,
                    ..d
                },
                "friction",
            ),
        ];
        for (spec, word) in cases {
            let err = spec.validate().expect_err("must be refused");
            assert!(err.to_string().contains(word), "{err} should name {word}");
        }
    }
}
