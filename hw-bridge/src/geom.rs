//! Where the disk is relative to the batter's surface: shared by the
//! simulator's contact detection and the estimator's impact prediction.

use flatland_core::{DiskState, Params};

/// The disk relative to a batter at angle `theta`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Relative {
    /// Distance from the disk's edge to the batter's contact surface, cm
    /// (> 0: clear of it, <= 0: touching or through).
    pub gap: f64,
    /// Where along the batter (from the pivot) the disk centre projects, cm.
    pub along: f64,
}

/// The disk at `z` against a batter at `theta`: the surface is the line at
/// offset h from the batter's centre line, normal n = (-sin, cos) toward the
/// disk, so gap = n . p - (R + h).
pub fn relative(params: &Params, theta: f64, z: &DiskState) -> Relative {
    let (s, c) = theta.sin_cos();
    Relative {
        gap: -s * z.x + c * z.y - params.standoff(),
        along: c * z.x + s * z.y,
    }
}

/// Is a contact at `along` on the batter, whose surface runs from the
/// pivot to `length`?
pub fn on_batter(along: f64, length: f64) -> bool {
    (0.0..=length).contains(&along)
}

/// A standard normal sample from two uniforms (Box–Muller).
pub fn gaussian(rng: &mut flatland_core::plan::benchset::Rng) -> f64 {
    let u1 = rng.unit().max(1e-300);
    let u2 = rng.unit();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}
