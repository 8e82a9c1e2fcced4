//! Where the disk is relative to the batter's surface: the simulator's
//! contact detection and the estimator's impact prediction use the same
//! geometry.

use crate::{DiskState, Params};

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_disk_resting_on_the_level_batter_touches_it() {
        let p = Params::paper();
        let z = DiskState::from_array([20.0, p.standoff(), 0.0, 0.0, 0.0, 0.0]);
        let r = relative(&p, 0.0, &z);
        assert!(r.gap.abs() < 1e-12);
        assert!((r.along - 20.0).abs() < 1e-12);
        assert!(on_batter(r.along, 70.0) && !on_batter(-1.0, 70.0) && !on_batter(71.0, 70.0));
        assert!(
            relative(&p, 0.1, &z).gap < 0.0,
            "raising the batter meets the disk"
        );
    }
}
