//! The hopper's physical parameters (DESIGN.md, "The hopper").

use serde::{Deserialize, Serialize};

/// Parameters refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum HopperParamError {
    /// A parameter is NaN or infinite, or outside its range.
    #[error("hopper parameter {name} = {value} is out of range: {range}")]
    OutOfRange {
        /// The field.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        range: &'static str,
    },
}

/// Hopper parameters as a user writes them; DESIGN.md's defaults. Turn them
/// into [`HopperParams`] with [`HopperParamsSpec::validate`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HopperParamsSpec {
    /// Gravity along y, cm/s^2, < 0 (the tilted table's, as for the disk).
    pub gravity: f64,
    /// Radius of gyration squared about the centre of mass, cm^2 (unit mass).
    pub gyration_sq: f64,
    /// Leg length L, hip to foot, cm.
    pub leg_length: f64,
    /// d: the hip's offset above the centre of mass along the body axis, cm.
    pub hip_offset: f64,
    /// Coulomb friction between foot and stone.
    pub friction: f64,
}

impl Default for HopperParamsSpec {
    fn default() -> Self {
        Self {
            gravity: -85.5,
            gyration_sq: 25.0,
            leg_length: 10.0,
            hip_offset: 0.0,
            friction: 0.8,
        }
    }
}

impl HopperParamsSpec {
    /// Check every field.
    ///
    /// ```
    /// use flatland_core::hopper::HopperParamsSpec;
    /// assert!(HopperParamsSpec::default().validate().is_ok());
    /// assert!(HopperParamsSpec { leg_length: -1.0, ..Default::default() }.validate().is_err());
    /// ```
    pub fn validate(&self) -> Result<HopperParams, HopperParamError> {
        let s = *self;
        let check = |name, value: f64, ok: bool, range| {
            if value.is_finite() && ok {
                Ok(())
            } else {
                Err(HopperParamError::OutOfRange { name, value, range })
            }
        };
        check("gravity", s.gravity, s.gravity < 0.0, "< 0")?;
        check("gyration_sq", s.gyration_sq, s.gyration_sq > 0.0, "> 0")?;
        check("leg_length", s.leg_length, s.leg_length > 0.0, "> 0")?;
        check(
            "hip_offset",
            s.hip_offset,
            s.hip_offset.abs() < s.leg_length,
            "|d| < leg_length",
        )?;
        check("friction", s.friction, s.friction >= 0.0, ">= 0")?;
        Ok(HopperParams(s))
    }
}

/// Validated hopper parameters.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct HopperParams(HopperParamsSpec);

impl HopperParams {
    /// The fields.
    pub fn spec(&self) -> HopperParamsSpec {
        self.0
    }
    /// Gravity along y, cm/s^2 (< 0).
    pub fn gravity(&self) -> f64 {
        self.0.gravity
    }
    /// rho^2, cm^2.
    pub fn gyration_sq(&self) -> f64 {
        self.0.gyration_sq
    }
    /// L, cm.
    pub fn leg_length(&self) -> f64 {
        self.0.leg_length
    }
    /// d, cm.
    pub fn hip_offset(&self) -> f64 {
        self.0.hip_offset
    }
    /// mu.
    pub fn friction(&self) -> f64 {
        self.0.friction
    }
}
