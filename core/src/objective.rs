//! The paper's weighted distance g(z_f, z_g) (section 3.1).

use serde::{Deserialize, Serialize};

use crate::real::Real;
use crate::state::DiskState;

/// Weights refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum WeightsError {
    /// A weight is negative, NaN or infinite.
    #[error("weight c{index} must be finite and >= 0, got {value}")]
    Invalid {
        /// Which weight, 1..=6.
        index: usize,
        /// Its value.
        value: f64,
    },
}

/// The objective weights c1..c6 on (x, y, phi, xd, yd, phid), validated.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "[f64; 6]", into = "[f64; 6]")]
pub struct Weights([f64; 6]);

impl TryFrom<[f64; 6]> for Weights {
    type Error = WeightsError;
    fn try_from(c: [f64; 6]) -> Result<Self, WeightsError> {
        Self::new(c)
    }
}

impl From<Weights> for [f64; 6] {
    fn from(w: Weights) -> Self {
        w.0
    }
}

impl Weights {
    /// One-bat juggling to an apex (section 5.2): angles ignored.
    pub const ONE_BAT: Weights = Weights([4.0, 4.0, 0.0, 0.5, 0.5, 0.0]);
    /// A pass to another batter (DESIGN.md, two batters): the next apex at
    /// a place (position, and yd = 0 so that the place is the apex, not a
    /// point the flight passes through). Its horizontal speed is not held
    /// to zero as a juggle's is: a pass that travels needs it, and the
    /// receiver plans its own bat from the flight it gets.
    pub const PASS: Weights = Weights([4.0, 4.0, 0.0, 0.0, 0.5, 0.0]);
    /// Three-bat to a full state (section 5.3).
    pub const THREE_BAT: Weights = Weights([4.0, 4.0, 400.0, 0.5, 0.5, 0.5]);
    /// The hopper, N hops: apex x, height and forward speed (DESIGN.md).
    pub const HOPS: Weights = Weights([4.0, 4.0, 0.0, 1.0, 0.0, 0.0]);
    /// The hopper, one hop: apex height and forward speed, the two things
    /// Raibert's hoppers regulate (two controls, two targets).
    pub const ONE_HOP: Weights = Weights([0.0, 4.0, 0.0, 1.0, 0.0, 0.0]);

    /// Validate c1..c6 (each finite and >= 0).
    ///
    /// ```
    /// use flatland_core::Weights;
    /// assert!(Weights::new([4.0, 4.0, 0.0, 0.5, 0.5, 0.0]).is_ok());
    /// assert!(Weights::new([4.0, -1.0, 0.0, 0.5, 0.5, 0.0]).is_err());
    /// ```
    pub fn new(c: [f64; 6]) -> Result<Self, WeightsError> {
        for (i, &v) in c.iter().enumerate() {
            if !(v.is_finite() && v >= 0.0) {
                return Err(WeightsError::Invalid {
                    index: i + 1,
                    value: v,
                });
            }
        }
        Ok(Self(c))
    }
    /// c1..c6.
    pub fn get(&self) -> [f64; 6] {
        self.0
    }
}

/// `a` wrapped into [-pi, pi]: the angular difference mod 2 pi. The shift is
/// a constant, so derivatives pass through unchanged.
#[inline(always)]
pub fn wrap_angle<T: Real>(a: T) -> T {
    let turns = round_half_away(a.re() * (0.5 / core::f64::consts::PI));
    a - turns * (2.0 * core::f64::consts::PI)
}

/// `x.round()` (halves away from zero), the same bits for every `x`, done
/// inline for the values an angle's turns take: on x86-64's baseline
/// `f64::round` is a call into libm (no SSE4.1 `roundsd`), 1.2 % of a tail
/// plan's sampled time (seed 11's case73, 2026-12-23), as every trial and
/// derivative pass wraps the final orientation. Below 2^52 in magnitude the
/// conversion to an integer truncates exactly and `x` less its integer
/// part is exact, so the halves are decided as `round` decides them;
/// larger, infinite and NaN values go to `round` itself.
#[inline(always)]
fn round_half_away(x: f64) -> f64 {
    if !(x.abs() < 4_503_599_627_370_496.0) {
        return x.round();
    }
    // In range: `as` truncates toward zero, and i64 holds every value.
    let whole = x as i64 as f64;
    let rest = x - whole;
    if rest >= 0.5 {
        whole + 1.0
    } else if rest <= -0.5 {
        whole - 1.0
    } else {
        // The sign of a zero kept: -0.3 rounds to -0.
        whole.copysign(x)
    }
}

/// Weighted residuals r with g = sum r_i^2: sqrt(c_i) times the error, with
/// rho on the angular terms and phi compared mod 2 pi.
#[inline(always)]
pub fn residuals<T: Real>(
    weights: &Weights,
    rho2: f64,
    zf: &DiskState<T>,
    zg: &DiskState<f64>,
) -> [T; 6] {
    scaled_residuals(&residual_scales(weights, rho2), zf, zg)
}

/// The factors of [`residuals`]: sqrt(c_i), times rho on the angular
/// terms. Made once by a planner, which evaluates the residuals thousands
/// of times for one set of weights (seven square roots a call otherwise).
#[inline]
pub fn residual_scales(weights: &Weights, rho2: f64) -> [f64; 6] {
    let c = weights.0;
    let rho = rho2.sqrt();
    [
        c[0].sqrt(),
        c[1].sqrt(),
        c[2].sqrt() * rho,
        c[3].sqrt(),
        c[4].sqrt(),
        c[5].sqrt() * rho,
    ]
}

/// [`residuals`] with its factors made ([`residual_scales`]): the same
/// numbers bit for bit.
#[inline(always)]
pub fn scaled_residuals<T: Real>(
    scales: &[f64; 6],
    zf: &DiskState<T>,
    zg: &DiskState<f64>,
) -> [T; 6] {
    let k = scales;
    [
        (zf.x - zg.x) * k[0],
        (zf.y - zg.y) * k[1],
        wrap_angle(zf.phi - zg.phi) * k[2],
        (zf.xd - zg.xd) * k[3],
        (zf.yd - zg.yd) * k[4],
        (zf.phid - zg.phid) * k[5],
    ]
}

/// g(z_f, z_g) = c1 dx^2 + c2 dy^2 + c3 rho^2 dphi^2 + c4 dxd^2 + c5 dyd^2
/// + c6 rho^2 dphid^2, with dphi taken mod 2 pi.
///
/// ```
/// use flatland_core::{objective, DiskState, Weights};
/// let zg = DiskState::from_array([35.0, 35.0, 0.0, 0.0, 0.0, 2.0]);
/// let zf = DiskState::from_array([36.0, 35.0, 2.0 * std::f64::consts::PI, 0.0, 0.0, 2.0]);
/// let g = objective(&Weights::THREE_BAT, 4.5, &zf, &zg);
/// assert!((g - 4.0).abs() < 1e-9);
/// ```
#[inline(always)]
pub fn objective<T: Real>(
    weights: &Weights,
    rho2: f64,
    zf: &DiskState<T>,
    zg: &DiskState<f64>,
) -> T {
    let c = weights.0;
    let dx = zf.x - zg.x;
    let dy = zf.y - zg.y;
    let dphi = wrap_angle(zf.phi - zg.phi);
    let dxd = zf.xd - zg.xd;
    let dyd = zf.yd - zg.yd;
    let dphid = zf.phid - zg.phid;
    dx * dx * c[0]
        + dy * dy * c[1]
        + dphi * dphi * (c[2] * rho2)
        + dxd * dxd * c[3]
        + dyd * dyd * c[4]
        + dphid * dphid * (c[5] * rho2)
}

/// The paper's footnote 5: a plan is exact when g <= 1e-9.
pub const EXACT: f64 = 1e-9;

#[cfg(test)]
mod tests {
    use super::round_half_away;

    /// The inline rounding gives `f64::round`'s bits: at and around every
    /// half and whole up to far past any angle's turns, at the edge of the
    /// exact range, for signed zeros, infinities and NaN, and at random.
    #[test]
    fn the_inline_rounding_is_rounds() {
        let mut xs = vec![
            0.0,
            -0.0,
            0.5,
            -0.5,
            0.499_999_999_999_999_94,
            -0.499_999_999_999_999_94,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            f64::MAX,
            f64::MIN_POSITIVE,
            4_503_599_627_370_496.0,
            4_503_599_627_370_495.5,
            -4_503_599_627_370_495.5,
            9.3e18,
            -9.3e18,
        ];
        for k in -2000..=2000 {
            for base in [f64::from(k), f64::from(k) + 0.5] {
                xs.extend([base, base.next_up(), base.next_down()]);
            }
        }
        let mut rng = crate::rng::Rng::new(5);
        xs.extend((0..20_000).map(|_| rng.range(-1e6, 1e6)));
        xs.extend((0..20_000).map(|_| rng.range(-3.0, 3.0)));
        for x in xs {
            assert_eq!(round_half_away(x).to_bits(), x.round().to_bits(), "{x:e}");
        }
    }
}
