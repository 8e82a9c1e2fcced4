//! Batters on one table (DESIGN.md, "Two batters on one table"): a
//! batter's pose on the table, the map between the table's frame and the
//! batter's own, and who owns the disk when two batters share it.
//!
//! Every plan is made in a batter's own frame with the unchanged model; a
//! state or a place named in the table's frame is mapped in first, and
//! back out for viewers.
//!
//! The map (DESIGN.md): x_b = s (x - X), y_b = y - Y, phi_b = s phi,
//! xd_b = s xd, yd_b = yd, phid_b = s phid. Gravity is along -y in both
//! frames and nothing in the model depends on x's sign, so a flight mapped
//! in is the mapped flight (tested). For s = -1 the reflection makes the
//! batter's frame left-handed: the true direction of the disk's marker in
//! it is at pi - phi, not -phi. DESIGN.md's phi_b = s phi labels the
//! opposite direction of the marker (a constant pi off); its rate is the
//! same, the disk is round (the impact does not depend on phi), and a goal
//! orientation is mapped the same way, so plans are unaffected. We keep
//! DESIGN.md's convention.

use crate::limits::TableBounds;
use crate::params::Params;
use crate::state::DiskState;

/// Why a pose was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PoseError {
    /// The pivot is not finite.
    #[error("the batter's pivot ({x}, {y}) is not finite")]
    NonFinite {
        /// cm.
        x: f64,
        /// cm.
        y: f64,
    },
    /// The facing is not +1 or -1.
    #[error("the batter's facing is {0}: it must be +1 or -1")]
    Facing(f64),
}

/// A batter's pose on the table: its pivot and facing.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TablePose {
    /// Pivot x on the table, cm.
    pub x: f64,
    /// Pivot y on the table, cm.
    pub y: f64,
    /// +1: reaching toward +x (the paper's batter); -1: mirrored.
    pub facing: f64,
}

impl Default for TablePose {
    fn default() -> Self {
        Self::ORIGIN
    }
}

impl TablePose {
    /// The paper's batter: at the table's origin, facing +x.
    pub const ORIGIN: Self = Self {
        x: 0.0,
        y: 0.0,
        facing: 1.0,
    };

    /// A checked pose.
    ///
    /// ```
    /// use flatland_core::table::TablePose;
    /// assert!(TablePose::new(150.0, 0.0, -1.0).is_ok());
    /// assert!(TablePose::new(150.0, 0.0, 0.5).is_err());
    /// assert!(TablePose::new(f64::NAN, 0.0, 1.0).is_err());
    /// ```
    pub fn new(x: f64, y: f64, facing: f64) -> Result<Self, PoseError> {
        Self { x, y, facing }.validate()
    }

    /// Check a pose read from a file or the wire.
    pub fn validate(self) -> Result<Self, PoseError> {
        if !(self.x.is_finite() && self.y.is_finite()) {
            return Err(PoseError::NonFinite {
                x: self.x,
                y: self.y,
            });
        }
        if self.facing != 1.0 && self.facing != -1.0 {
            return Err(PoseError::Facing(self.facing));
        }
        Ok(self)
    }

    /// A table state in this batter's frame.
    pub fn to_batter(&self, z: &DiskState) -> DiskState {
        let s = self.facing;
        DiskState {
            x: s * (z.x - self.x),
            y: z.y - self.y,
            phi: s * z.phi,
            xd: s * z.xd,
            yd: z.yd,
            phid: s * z.phid,
        }
    }

    /// A state in this batter's frame on the table (the inverse).
    pub fn to_table(&self, z: &DiskState) -> DiskState {
        let s = self.facing;
        DiskState {
            x: self.x + s * z.x,
            y: z.y + self.y,
            phi: s * z.phi,
            xd: s * z.xd,
            yd: z.yd,
            phid: s * z.phid,
        }
    }

    /// The table's bounds (in the table's frame) as this batter sees them:
    /// x_b = s (x - X) flips the x range for a mirrored batter.
    ///
    /// ```
    /// use flatland_core::{TableBounds, table::TablePose};
    /// let t = TableBounds { x_min: -30.0, x_max: 180.0, y_min: -40.0, y_max: 120.0 };
    /// let b = TablePose::new(150.0, 0.0, -1.0).unwrap().bounds_to_batter(&t);
    /// assert_eq!(b.to_array(), [-30.0, 180.0, -40.0, 120.0]);
    /// let b = TablePose::new(10.0, 5.0, 1.0).unwrap().bounds_to_batter(&t);
    /// assert_eq!(b.to_array(), [-40.0, 170.0, -45.0, 115.0]);
    /// ```
    pub fn bounds_to_batter(&self, t: &TableBounds) -> TableBounds {
        let (a, b) = (
            self.facing * (t.x_min - self.x),
            self.facing * (t.x_max - self.x),
        );
        TableBounds {
            x_min: a.min(b),
            x_max: a.max(b),
            y_min: t.y_min - self.y,
            y_max: t.y_max - self.y,
        }
    }

    /// A table place (x, y) in this batter's frame.
    pub fn point_to_batter(&self, (x, y): (f64, f64)) -> (f64, f64) {
        (self.facing * (x - self.x), y - self.y)
    }

    /// A place in this batter's frame on the table.
    pub fn point_to_table(&self, (x, y): (f64, f64)) -> (f64, f64) {
        (self.x + self.facing * x, y + self.y)
    }
}

/// The x of the apex of the flight the disk is on (in the frame `z` is
/// in): the coming apex when it rises, the one it passed when it falls.
/// Batting changes the flight, so this is where the disk goes next once it
/// leaves a batter and where it came from before it meets one.
pub fn flight_apex_x(params: &Params, z: &DiskState) -> f64 {
    // yd(t) = yd + g t = 0 (g < 0): t = -yd / g, negative when falling.
    z.x + z.xd * (-z.yd / params.gravity())
}

/// Which of two batters owns the disk: the one whose pivot is nearer, along
/// the table's x, to the apex of the disk's current flight (`z` in the
/// table's frame). A pass changes the flight, so the receiver owns the disk
/// from the moment it leaves the passer's batter, with the whole flight to
/// plan its bat; a disk the passer has not batted yet stays the passer's.
///
/// A pure function of one estimate, so two rigs that see the same camera
/// agree without talking, except for an apex within the two estimates'
/// difference (mm) of the midline; there neither batter can do better than
/// the other, and a rig acts only on its own estimate. Ties go to the
/// first.
///
/// ```
/// use flatland_core::table::{TablePose, owner};
/// use flatland_core::{DiskState, Params};
/// let (a, b) = (TablePose::ORIGIN, TablePose::new(150.0, 0.0, -1.0).unwrap());
/// // Just batted by A toward B: rising, its apex past the midline.
/// let z = DiskState::from_array([40.0, 10.0, 0.0, 80.0, 60.0, 0.0]);
/// assert_eq!(owner(&Params::paper(), &z, &a, &b), 1);
/// ```
pub fn owner(params: &Params, z: &DiskState, a: &TablePose, b: &TablePose) -> usize {
    let x = flight_apex_x(params, z);
    usize::from((x - b.x).abs() < (x - a.x).abs())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flight;

    fn states() -> impl Iterator<Item = DiskState> {
        (0..50).map(|k| {
            let f = f64::from(k);
            DiskState::from_array([
                (f * 7.3) % 90.0 - 20.0,
                (f * 3.1) % 60.0,
                f * 0.37,
                (f * 11.0) % 80.0 - 40.0,
                (f * 13.0) % 90.0 - 45.0,
                (f * 0.7) % 6.0 - 3.0,
            ])
        })
    }

    #[test]
    fn the_maps_are_inverse_and_the_flight_commutes_with_them() {
        let p = Params::paper();
        for pose in [
            TablePose::ORIGIN,
            TablePose::new(150.0, 0.0, -1.0).unwrap(),
            TablePose::new(-12.0, 4.5, 1.0).unwrap(),
        ] {
            for z in states() {
                let back = pose.to_table(&pose.to_batter(&z));
                for (a, b) in back.to_array().iter().zip(z.to_array()) {
                    assert!((a - b).abs() < 1e-12);
                }
                let (px, py) = pose.point_to_table(pose.point_to_batter((z.x, z.y)));
                assert!((px - z.x).abs() < 1e-12 && (py - z.y).abs() < 1e-12);
                for t in [0.1, 0.7, 1.9] {
                    let a = flight(&p, &pose.to_batter(&z), t);
                    let b = pose.to_batter(&flight(&p, &z, t));
                    for (u, v) in a.to_array().iter().zip(b.to_array()) {
                        assert!((u - v).abs() < 1e-9, "{a:?} vs {b:?}");
                    }
                }
                // The apex is where the flight says, in either frame.
                let xa = flight_apex_x(&p, &z);
                let xb = flight_apex_x(&p, &pose.to_batter(&z));
                assert!((pose.point_to_batter((xa, 0.0)).0 - xb).abs() < 1e-9);
            }
        }
        // The mirrored batter's frame: its pivot at its origin, the table's
        // origin 150 cm ahead of it.
        let b = TablePose::new(150.0, 0.0, -1.0).unwrap();
        assert_eq!(b.point_to_batter((150.0, 0.0)), (0.0, 0.0));
        assert_eq!(b.point_to_batter((0.0, 0.0)), (150.0, 0.0));
        assert_eq!(b.point_to_batter((115.0, 35.0)), (35.0, 35.0));
    }

    #[test]
    fn the_owner_is_decided_by_the_flights_apex() {
        let p = Params::paper();
        let (a, b) = (TablePose::ORIGIN, TablePose::new(150.0, 0.0, -1.0).unwrap());
        // Falling onto A from its own juggle: A's.
        let z = DiskState::from_array([35.0, 20.0, 0.0, 0.0, -40.0, 0.0]);
        assert_eq!(owner(&p, &z, &a, &b), 0);
        // Falling onto A after B's pass (came from B's side, apex passed
        // at A's reception point): A's.
        let t = 40.0 / -p.gravity();
        let from_b = flight(
            &p,
            &DiskState::from_array([35.0, 35.0, 0.0, -30.0, 0.0, 0.0]),
            t,
        );
        assert!(from_b.yd < 0.0);
        assert_eq!(owner(&p, &from_b, &a, &b), 0);
        // Rising from A's bat toward B's reception point: B's, the same
        // state seen from either side.
        let pass = DiskState::from_array([35.0, 10.0, 0.0, 80.0, 60.0, 0.0]);
        assert_eq!(owner(&p, &pass, &a, &b), 1);
        assert_eq!(owner(&p, &pass, &b, &a), 0);
        assert!(TablePose::new(0.0, 0.0, 0.0).is_err());
        assert!(
            TablePose {
                facing: -1.0,
                ..TablePose::ORIGIN
            }
            .validate()
            .is_ok()
        );
    }
}
