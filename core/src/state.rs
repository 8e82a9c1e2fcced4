//! The disk's state in the world frame F_w.

use serde::{Deserialize, Serialize};

use crate::real::Real;

/// z = (x, y, phi, xd, yd, phid) in F_w: cm, cm, rad, cm/s, cm/s, rad/s.
/// The origin is the batter's pivot, y points up (against gravity).
///
/// ```
/// use flatland_core::DiskState;
/// let z = DiskState::from_array([40.0, 40.0, 0.0, 5.0, 20.0, 10.0]);
/// assert_eq!(z.to_array()[3], 5.0);
/// assert!(z.is_finite());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct DiskState<T = f64> {
    /// Centre x, cm.
    pub x: T,
    /// Centre y, cm.
    pub y: T,
    /// Orientation phi, rad (not wrapped: it counts turns).
    pub phi: T,
    /// Centre velocity along x, cm/s.
    pub xd: T,
    /// Centre velocity along y, cm/s.
    pub yd: T,
    /// Angular velocity, rad/s.
    pub phid: T,
}

impl<T: Real> DiskState<T> {
    /// Ballistic flight for `t` s under `gravity` (cm/s^2 along y): the
    /// centre on a parabola, the orientation advancing at phid. The disk's
    /// and the hopper body's flight alike.
    #[inline(always)]
    pub fn ballistic(&self, gravity: f64, t: T) -> Self {
        Self {
            x: self.x + self.xd * t,
            y: self.y + self.yd * t + t * t * (0.5 * gravity),
            phi: self.phi + self.phid * t,
            xd: self.xd,
            yd: self.yd + t * gravity,
            phid: self.phid,
        }
    }
    /// From (x, y, phi, xd, yd, phid).
    #[inline]
    pub fn from_array(a: [T; 6]) -> Self {
        Self {
            x: a[0],
            y: a[1],
            phi: a[2],
            xd: a[3],
            yd: a[4],
            phid: a[5],
        }
    }
    /// As (x, y, phi, xd, yd, phid).
    #[inline]
    pub fn to_array(&self) -> [T; 6] {
        [self.x, self.y, self.phi, self.xd, self.yd, self.phid]
    }
    /// The value part (drops derivatives).
    #[inline]
    pub fn re(&self) -> DiskState<f64> {
        DiskState::from_array(self.to_array().map(Real::re))
    }
    /// Lift an `f64` state to constants of `T`.
    #[inline]
    pub fn lift(z: &DiskState<f64>) -> Self {
        Self::from_array(z.to_array().map(T::cst))
    }
    /// True when every component is finite.
    pub fn is_finite(&self) -> bool {
        self.to_array().iter().all(|v| v.is_finite())
    }
}

impl DiskState<f64> {
    /// As a nalgebra vector, for linear algebra on states.
    pub fn to_vector(&self) -> nalgebra::Vector6<f64> {
        nalgebra::Vector6::from(self.to_array())
    }
    /// From a nalgebra vector.
    pub fn from_vector(v: &nalgebra::Vector6<f64>) -> Self {
        Self::from_array((*v).into())
    }
}
