//! Wang and Mason's planar impact of a rigid body on a line, with Poisson's
//! restitution and Coulomb friction (paper section 2.1, reference [18]).
//!
//! Everything here is in the contact frame F_c: x_c along the batter, y_c
//! its normal pointing into the body, the batter's surface at rest (the
//! caller has already subtracted the batter's own motion). The body has unit
//! mass and radius of gyration rho; `r` is the vector *from the contact
//! point to the centre of mass*, as in the paper. A disk has r = (0, R); a
//! polygon vertex would have any r with r_y > 0, and nothing here changes.
//!
//! The impact is integrated in impulse space, with the normal impulse P_y as
//! the independent variable. The contact-point velocity is affine in the
//! impulse, c = c0 + K P, with K the inverse inertia at the contact point.
//! While sliding, dP_x = -s mu dP_y (s the slip direction); while sticking,
//! dP_x = -(k12 / k11) dP_y keeps the slip at zero. Compression ends when the
//! normal velocity reaches zero at P_y = P_c; Poisson's hypothesis ends the
//! impact at P_y = (1 + e) P_c. Each segment is linear, so the whole impact
//! is a handful of closed-form steps: no time stepping, no iteration.

use serde::{Deserialize, Serialize};

use crate::real::Real;

/// How the contact point moved along the batter during the impact.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ContactMode {
    /// Slid the whole impact, in one direction: the impulse lies on the
    /// friction cone's edge throughout.
    #[default]
    Slide,
    /// Slip stopped and the contact stuck for the rest of the impact (or it
    /// began at zero slip and stuck).
    Stick,
    /// Slip stopped, sticking could not hold (the body's contact inertia is
    /// too coupled for the friction), and the contact slid back the other way.
    ReverseSlide,
}

impl ContactMode {
    /// Lower-case name, as on the wire and in JSON.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Slide => "slide",
            Self::Stick => "stick",
            Self::ReverseSlide => "reverse_slide",
        }
    }
}

/// Why an impact could not be computed.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ImpactError {
    /// The contact point is not moving into the line (normal velocity >= 0):
    /// there is no impact to compute.
    #[error("the body is not approaching the batter (normal velocity {normal_velocity} cm/s >= 0)")]
    NotApproaching {
        /// Normal velocity of the contact point in F_c, cm/s.
        normal_velocity: f64,
    },
    /// Sliding friction pushes the contact further into the line faster
    /// than the normal impulse pushes it out, so compression never ends
    /// (frictional jam). Impossible for a disk.
    #[error("frictional jam: compression cannot end while sliding")]
    Jam,
}

/// A planar rigid body of unit mass touching a line at one point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactGeometry {
    /// Contact point to centre of mass, in F_c, cm.
    r: [f64; 2],
    /// 1 / rho^2: angular impulse to angular velocity.
    inv_rho2: f64,
    /// K = I + (1/rho^2) [[r_y^2, -r_x r_y], [-r_x r_y, r_x^2]]: contact-point
    /// velocity change per unit impulse.
    k11: f64,
    k12: f64,
    k22: f64,
    /// Slope dP_x/dP_y that keeps zero slip; sticking holds iff |it| <= mu.
    stick_slope: f64,
    /// k12 == 0 (r along the normal, as for a disk): tangent and normal
    /// decouple and the impact has a two-line closed form.
    decoupled: bool,
}

/// The outcome of one impact, in F_c.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ImpactOutcome<T> {
    /// Centre-of-mass velocity after the impact, (x_c, y_c), cm/s.
    pub velocity: [T; 2],
    /// Angular velocity after the impact, rad/s.
    pub angular_velocity: T,
    /// The total impulse (P_x, P_y), unit mass so cm/s.
    pub impulse: [T; 2],
    /// Slip mode at separation.
    pub mode: ContactMode,
}

#[derive(Clone, Copy, PartialEq)]
enum Phase {
    Slide(f64),
    Stick,
}

impl ContactGeometry {
    /// A body with contact-to-centre vector `r` (r_y > 0) and radius of
    /// gyration squared `rho2` (> 0). Callers pass validated values.
    pub fn new(r: [f64; 2], rho2: f64) -> Self {
        let inv_rho2 = 1.0 / rho2;
        let (rx, ry) = (r[0], r[1]);
        let k11 = 1.0 + ry * ry * inv_rho2;
        let k22 = 1.0 + rx * rx * inv_rho2;
        let k12 = -rx * ry * inv_rho2;
        Self {
            r,
            inv_rho2,
            k11,
            k12,
            k22,
            stick_slope: -k12 / k11,
            decoupled: k12 == 0.0,
        }
    }

    /// A disk of radius `radius`: r = (0, R), so tangent and normal decouple.
    pub fn disk(radius: f64, rho2: f64) -> Self {
        Self::new([0.0, radius], rho2)
    }

    /// Contact point to centre of mass, F_c.
    pub fn r(&self) -> [f64; 2] {
        self.r
    }

    /// Velocity of the contact point for a body velocity (v, w), F_c.
    #[inline(always)]
    pub fn contact_velocity<T: Real>(&self, v: [T; 2], w: T) -> [T; 2] {
        // c = v + w k x p with p = -r the centre-to-contact vector.
        [v[0] + w * self.r[1], v[1] - w * self.r[0]]
    }

    /// Kinetic energy of a unit-mass body with velocity (v, w): used by tests
    /// and diagnostics.
    pub fn kinetic_energy(&self, v: [f64; 2], w: f64) -> f64 {
        0.5 * (v[0] * v[0] + v[1] * v[1]) + 0.5 * w * w / self.inv_rho2
    }

    /// Resolve the impact of a body moving with centre velocity `v` and
    /// angular velocity `w` (F_c, relative to the line), with restitution
    /// `e` and friction `mu`.
    ///
    /// ```
    /// use flatland_core::{ContactGeometry, ContactMode};
    /// let disk = ContactGeometry::disk(3.0, 4.5);
    /// // Straight down, no spin, no friction: Newton's law, v_y -> -e v_y.
    /// let out = disk.impact([0.0, -10.0], 0.0, 0.7, 0.0).unwrap();
    /// assert!((out.velocity[1] - 7.0).abs() < 1e-12);
    /// assert_eq!(out.mode, ContactMode::Stick); // no slip to begin with
    /// ```
    #[inline]
    pub fn impact<T: Real>(
        &self,
        v: [T; 2],
        w: T,
        e: f64,
        mu: f64,
    ) -> Result<ImpactOutcome<T>, ImpactError> {
        let [mut cx, mut cy] = self.contact_velocity(v, w);
        if cy.re() >= 0.0 || !cy.re().is_finite() {
            return Err(ImpactError::NotApproaching {
                normal_velocity: cy.re(),
            });
        }
        if self.decoupled {
            return Ok(self.decoupled_impact(v, w, cx, cy, e, mu));
        }
        let stick_holds = self.stick_slope.abs() <= mu;
        let cx0 = cx.re();
        let mut phase = if cx0 > 0.0 {
            Phase::Slide(1.0)
        } else if cx0 < 0.0 {
            Phase::Slide(-1.0)
        } else if stick_holds {
            Phase::Stick
        } else {
            // Zero slip that sticking cannot hold: slip starts the way the
            // coupling pushes it.
            Phase::Slide(if self.k12 > 0.0 { 1.0 } else { -1.0 })
        };
        let mut reversed = false;
        let mut px = T::cst(0.0);
        let mut py = T::cst(0.0);
        // Normal impulse at which the impact ends; known once compression ends.
        let mut py_end: Option<T> = None;
        // At most: slide -> (stick | reverse) -> compression end -> finish,
        // each a segment; a generous bound guards against float ties.
        for _ in 0..8 {
            let a = match phase {
                Phase::Slide(s) => T::cst(-s * mu),
                Phase::Stick => T::cst(self.stick_slope),
            };
            let dcx = a * self.k11 + self.k12;
            let dcy = a * self.k12 + self.k22;
            // Candidate segment lengths in P_y.
            let to_compression = match py_end {
                None => {
                    if dcy.re() <= 0.0 {
                        return Err(ImpactError::Jam);
                    }
                    Some(-cy / dcy)
                }
                Some(_) => None,
            };
            let to_finish = py_end.map(|end| end - py);
            let to_stop = match phase {
                Phase::Slide(s) if s * dcx.re() < 0.0 => Some(-cx / dcx),
                _ => None,
            };
            let bound = match (to_compression, to_finish) {
                (Some(c), _) => c,
                (None, Some(f)) => f,
                (None, None) => unreachable!("either compressing or restituting"),
            };
            let (dp, stops) = match to_stop {
                Some(s) if s.re() <= bound.re() => (s, true),
                _ => (bound, false),
            };
            px += a * dp;
            py += dp;
            cx += dcx * dp;
            cy += dcy * dp;
            if stops {
                cx = T::cst(0.0);
                if stick_holds {
                    phase = Phase::Stick;
                } else if let Phase::Slide(s) = phase {
                    phase = Phase::Slide(-s);
                    reversed = true;
                }
                continue;
            }
            match py_end {
                None => {
                    cy = T::cst(0.0);
                    py_end = Some(py * (1.0 + e));
                }
                Some(_) => break,
            }
        }
        let mode = match (phase, reversed) {
            (_, true) => ContactMode::ReverseSlide,
            (Phase::Stick, false) => ContactMode::Stick,
            (Phase::Slide(_), false) => ContactMode::Slide,
        };
        Ok(self.apply(v, w, px, py, mode))
    }

    /// The decoupled case (k12 = 0), in closed form. The normal impulse
    /// grows the normal velocity alone, so compression ends at
    /// P_c = -c_y / k22 and the impact at P_y = (1 + e) P_c, whatever
    /// friction does. Sticking always holds (|k12 / k11| = 0 <= mu), so the
    /// slip either dies before the end, |c_x| <= mu k11 P_y, and then
    /// P_x = -c_x / k11 (stick), or it never does and P_x = -sign(c_x) mu P_y
    /// (slide). This is the general walk's result without its loop.
    #[inline(always)]
    fn decoupled_impact<T: Real>(
        &self,
        v: [T; 2],
        w: T,
        cx: T,
        cy: T,
        e: f64,
        mu: f64,
    ) -> ImpactOutcome<T> {
        let py = -cy * ((1.0 + e) / self.k22);
        let max_friction = py * mu;
        let (px, mode) = if cx.re().abs() * (1.0 / self.k11) <= max_friction.re() {
            (-cx * (1.0 / self.k11), ContactMode::Stick)
        } else if cx.re() > 0.0 {
            (-max_friction, ContactMode::Slide)
        } else {
            (max_friction, ContactMode::Slide)
        };
        self.apply(v, w, px, py, mode)
    }

    #[inline(always)]
    fn apply<T: Real>(&self, v: [T; 2], w: T, px: T, py: T, mode: ContactMode) -> ImpactOutcome<T> {
        // Angular impulse about the centre: (P_x r_y - P_y r_x) / rho^2.
        let dw = (px * self.r[1] - py * self.r[0]) * self.inv_rho2;
        ImpactOutcome {
            velocity: [v[0] + px, v[1] + py],
            angular_velocity: w + dw,
            impulse: [px, py],
            mode,
        }
    }

    /// The general impulse-space walk, even for a decoupled body: lets tests
    /// check the closed form against it.
    #[doc(hidden)]
    pub fn impact_general<T: Real>(
        &self,
        v: [T; 2],
        w: T,
        e: f64,
        mu: f64,
    ) -> Result<ImpactOutcome<T>, ImpactError> {
        let g = Self {
            decoupled: false,
            ..*self
        };
        g.impact(v, w, e, mu)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DISK: f64 = 3.0;

    fn disk() -> ContactGeometry {
        ContactGeometry::disk(DISK, 0.5 * DISK * DISK)
    }

    #[test]
    fn disk_contact_inertia_is_decoupled() {
        let g = disk();
        assert_eq!(g.k12, 0.0);
        assert!((g.k11 - 3.0).abs() < 1e-15);
        assert_eq!(g.k22, 1.0);
    }

    #[test]
    fn receding_body_is_refused() {
        let err = disk().impact([1.0, 0.5], 0.0, 0.7, 0.25).unwrap_err();
        assert!(matches!(err, ImpactError::NotApproaching { .. }));
        let err = disk().impact([1.0, 0.0], 0.0, 0.7, 0.25).unwrap_err();
        assert!(matches!(err, ImpactError::NotApproaching { .. }));
    }

    #[test]
    fn small_slip_sticks_in_compression() {
        // |c_x| = 1 < 3 mu P_c = 3 * 0.25 * 10: the slip dies early.
        let g = disk();
        let out = g.impact([1.0, -10.0], 0.0, 0.7, 0.25).unwrap();
        assert_eq!(out.mode, ContactMode::Stick);
        let c = g.contact_velocity(out.velocity, out.angular_velocity);
        assert!(c[0].abs() < 1e-12, "slip after sticking {c:?}");
        assert!((out.velocity[1] - 7.0).abs() < 1e-12);
    }

    #[test]
    fn large_slip_slides_on_the_cone() {
        let g = disk();
        let out = g.impact([30.0, -10.0], 0.0, 0.7, 0.25).unwrap();
        assert_eq!(out.mode, ContactMode::Slide);
        assert!((out.impulse[0] + 0.25 * out.impulse[1]).abs() < 1e-12);
        assert!((out.impulse[1] - 17.0).abs() < 1e-12);
    }

    #[test]
    fn coupled_body_with_low_friction_reverses() {
        // A long lever: r = (4, 1), rho^2 = 1 gives |k12/k11| = 4/2 = 2 > mu.
        let g = ContactGeometry::new([4.0, 1.0], 1.0);
        let out = g.impact([0.2, -5.0], 0.0, 0.5, 0.3).unwrap();
        assert_eq!(out.mode, ContactMode::ReverseSlide);
        // It left slipping the other way, with friction opposing that slip.
        let c = g.contact_velocity(out.velocity, out.angular_velocity);
        assert!(c[0] < 0.0, "slip after reversal {c:?}");
    }
}
