//! The scalar the model is written over.
//!
//! The model is generic over [`Real`] so that one source serves both plain
//! `f64` evaluation (the hot path, monomorphised to straight-line float
//! code) and forward-mode automatic differentiation (exact derivatives
//! for the planner's Gauss-Newton steps). Branches in the model (contact
//! mode, compression end) are taken on [`Real::re`], the value part, so a
//! derivative is that of the branch the value lies in.

use core::fmt::Debug;
use core::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

/// A real scalar: `f64`, or a dual number carrying derivatives.
///
/// ```
/// use flatland_core::Real;
/// fn square<T: Real>(x: T) -> T { x * x }
/// assert_eq!(square(3.0_f64), 9.0);
/// assert_eq!(<f64 as Real>::cst(2.5).re(), 2.5);
/// ```
pub trait Real:
    Copy
    + Debug
    + Default
    + PartialEq
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Add<f64, Output = Self>
    + Sub<f64, Output = Self>
    + Mul<f64, Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign<f64>
{
    /// A constant (zero derivative).
    fn cst(value: f64) -> Self;
    /// The value part.
    fn re(self) -> f64;
    /// Square root.
    fn sqrt(self) -> Self;
    /// Reciprocal, `1 / self`.
    fn recip(self) -> Self;
    /// True when the value and every derivative are finite.
    fn is_finite(self) -> bool;
    /// Sine and cosine (the hopper's leg and body angles; the disk model
    /// needs no trig).
    fn sin_cos(self) -> (Self, Self);
}

impl Real for f64 {
    #[inline(always)]
    fn cst(value: f64) -> Self {
        value
    }
    #[inline(always)]
    fn re(self) -> f64 {
        self
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn recip(self) -> Self {
        1.0 / self
    }
    #[inline(always)]
    fn is_finite(self) -> bool {
        f64::is_finite(self)
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        f64::sin_cos(self)
    }
}
