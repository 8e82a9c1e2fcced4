//! Forward-mode dual numbers: a value and its gradient with respect to `M`
//! inputs, carried through the model to give exact Jacobians.
//!
//! The model is written once over [`Real`]; evaluated on `Dual<M>` it yields
//! the derivative of every output with respect to the `M` controls, at about
//! M + 1 times the cost of a plain evaluation and without the step-size
//! error of finite differences.

use core::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

use crate::real::Real;

/// A value `re` with partial derivatives `eps` with respect to M inputs.
///
/// ```
/// use flatland_core::{Dual, Real};
/// let x = Dual::<2>::var(3.0, 0);
/// let y = Dual::<2>::var(2.0, 1);
/// let f = x * x * y + y.sqrt();
/// assert_eq!(f.re(), 18.0 + 2.0_f64.sqrt());
/// assert_eq!(f.eps[0], 12.0);
/// assert!((f.eps[1] - (9.0 + 0.5 / 2.0_f64.sqrt())).abs() < 1e-12);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dual<const M: usize> {
    /// The value.
    pub re: f64,
    /// d(value)/d(input i).
    pub eps: [f64; M],
}

impl<const M: usize> Default for Dual<M> {
    fn default() -> Self {
        Self {
            re: 0.0,
            eps: [0.0; M],
        }
    }
}

impl<const M: usize> Dual<M> {
    /// Input number `i` with value `re`: derivative 1 along i, 0 elsewhere.
    #[inline(always)]
    pub fn var(re: f64, i: usize) -> Self {
        let mut eps = [0.0; M];
        eps[i] = 1.0;
        Self { re, eps }
    }
    #[inline(always)]
    fn scale(self, k: f64) -> [f64; M] {
        let mut e = self.eps;
        for v in &mut e {
            *v *= k;
        }
        e
    }
}

impl<const M: usize> Add for Dual<M> {
    type Output = Self;
    #[inline(always)]
    fn add(mut self, o: Self) -> Self {
        self.re += o.re;
        for i in 0..M {
            self.eps[i] += o.eps[i];
        }
        self
    }
}

impl<const M: usize> Sub for Dual<M> {
    type Output = Self;
    #[inline(always)]
    fn sub(mut self, o: Self) -> Self {
        self.re -= o.re;
        for i in 0..M {
            self.eps[i] -= o.eps[i];
        }
        self
    }
}

impl<const M: usize> Mul for Dual<M> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        let mut eps = [0.0; M];
        for (i, e) in eps.iter_mut().enumerate() {
            *e = self.eps[i] * o.re + o.eps[i] * self.re;
        }
        Self {
            re: self.re * o.re,
            eps,
        }
    }
}

impl<const M: usize> Div for Dual<M> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        // (a / b)' = (a' b - a b') / b^2
        let inv = 1.0 / o.re;
        let q = self.re * inv;
        let mut eps = [0.0; M];
        for (i, e) in eps.iter_mut().enumerate() {
            *e = (self.eps[i] - q * o.eps[i]) * inv;
        }
        Self { re: q, eps }
    }
}

impl<const M: usize> Neg for Dual<M> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        Self {
            re: -self.re,
            eps: self.scale(-1.0),
        }
    }
}

impl<const M: usize> Add<f64> for Dual<M> {
    type Output = Self;
    #[inline(always)]
    fn add(mut self, k: f64) -> Self {
        self.re += k;
        self
    }
}

impl<const M: usize> Sub<f64> for Dual<M> {
    type Output = Self;
    #[inline(always)]
    fn sub(mut self, k: f64) -> Self {
        self.re -= k;
        self
    }
}

impl<const M: usize> Mul<f64> for Dual<M> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, k: f64) -> Self {
        Self {
            re: self.re * k,
            eps: self.scale(k),
        }
    }
}

impl<const M: usize> AddAssign for Dual<M> {
    #[inline(always)]
    fn add_assign(&mut self, o: Self) {
        *self = *self + o;
    }
}

impl<const M: usize> SubAssign for Dual<M> {
    #[inline(always)]
    fn sub_assign(&mut self, o: Self) {
        *self = *self - o;
    }
}

impl<const M: usize> MulAssign<f64> for Dual<M> {
    #[inline(always)]
    fn mul_assign(&mut self, k: f64) {
        *self = *self * k;
    }
}

impl<const M: usize> Real for Dual<M> {
    #[inline(always)]
    fn cst(value: f64) -> Self {
        Self {
            re: value,
            eps: [0.0; M],
        }
    }
    #[inline(always)]
    fn re(self) -> f64 {
        self.re
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        let s = self.re.sqrt();
        Self {
            re: s,
            eps: self.scale(0.5 / s),
        }
    }
    #[inline(always)]
    fn recip(self) -> Self {
        let r = 1.0 / self.re;
        Self {
            re: r,
            eps: self.scale(-r * r),
        }
    }
    fn is_finite(self) -> bool {
        self.re.is_finite() && self.eps.iter().all(|e| e.is_finite())
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        let (s, c) = self.re.sin_cos();
        (
            Self {
                re: s,
                eps: self.scale(c),
            },
            Self {
                re: c,
                eps: self.scale(-s),
            },
        )
    }
}
