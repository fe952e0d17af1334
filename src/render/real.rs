//! The float type the CPU kernels are generic over: f32 for speed, f64 for the
//! finite-difference tests that check the gradients.

use std::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

/// A real number type (f32 or f64) with the few operations the renderer needs.
pub trait Real:
    Copy
    + Send
    + Sync
    + PartialOrd
    + std::fmt::Debug
    + Default
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + 'static
{
    /// Converts from f64 (constants).
    fn c(v: f64) -> Self;
    /// Converts from f32.
    fn from_f32(v: f32) -> Self;
    /// Converts to f32.
    fn to_f32(self) -> f32;
    /// Converts to f64.
    fn to_f64(self) -> f64;
    /// e^self.
    fn exp(self) -> Self;
    /// Natural logarithm.
    fn ln(self) -> Self;
    /// Square root.
    fn sqrt(self) -> Self;
    /// Smaller of two (NaN-free inputs).
    fn min(self, o: Self) -> Self;
    /// Larger of two (NaN-free inputs).
    fn max(self, o: Self) -> Self;
    /// Absolute value.
    fn abs(self) -> Self;
    /// True when neither NaN nor infinite.
    fn is_finite(self) -> bool;
    /// e^self in the blend loops: for f32 a branch-free polynomial (about 1 ulp) that
    /// the compiler vectorises; for f64 the exact one (the gradient checks use f64).
    fn blend_exp(self) -> Self;
}

macro_rules! impl_real {
    ($t:ty, $blend_exp:path) => {
        impl Real for $t {
            #[inline(always)]
            fn c(v: f64) -> Self {
                v as $t
            }
            #[inline(always)]
            fn from_f32(v: f32) -> Self {
                v as $t
            }
            #[inline(always)]
            fn to_f32(self) -> f32 {
                self as f32
            }
            #[inline(always)]
            fn to_f64(self) -> f64 {
                self as f64
            }
            #[inline(always)]
            fn exp(self) -> Self {
                <$t>::exp(self)
            }
            #[inline(always)]
            fn ln(self) -> Self {
                <$t>::ln(self)
            }
            #[inline(always)]
            fn sqrt(self) -> Self {
                <$t>::sqrt(self)
            }
            #[inline(always)]
            fn min(self, o: Self) -> Self {
                <$t>::min(self, o)
            }
            #[inline(always)]
            fn max(self, o: Self) -> Self {
                <$t>::max(self, o)
            }
            #[inline(always)]
            fn abs(self) -> Self {
                <$t>::abs(self)
            }
            #[inline(always)]
            fn is_finite(self) -> bool {
                <$t>::is_finite(self)
            }
            #[inline(always)]
            fn blend_exp(self) -> Self {
                $blend_exp(self)
            }
        }
    };
}

impl_real!(f32, exp_f32);
impl_real!(f64, f64::exp);

/// e^x for f32 without branches or calls: Cody-Waite range reduction to |r| <= ln2/2,
/// a degree-6 Taylor polynomial (relative error about 1e-7), and 2^n built from bits.
/// Inputs are clamped to [-87, 88] (results stay normal and finite).
#[inline(always)]
pub fn exp_f32(x: f32) -> f32 {
    let x = if x < -87.0 { -87.0 } else { x };
    let x = if x > 88.0 { 88.0 } else { x };
    // Adding and removing 1.5 * 2^23 rounds to the nearest integer.
    let n = (x * std::f32::consts::LOG2_E + 12_582_912.0) - 12_582_912.0;
    let r = x - n * 0.693_145_75 - n * 1.428_606_8e-6;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    // n + 127 + 2^23 holds n + 127 in its low mantissa bits; shifting them into the
    // exponent field gives 2^n.
    let scale = f32::from_bits((n + (127.0 + 8_388_608.0)).to_bits() << 23);
    p * scale
}

#[cfg(test)]
mod tests {
    #[test]
    fn fast_exp_is_accurate() {
        let mut worst = 0.0f64;
        for i in 0..=20000 {
            let x = -87.0 + 175.0 * i as f64 / 20000.0;
            let want = x.exp();
            let got = super::exp_f32(x as f32) as f64;
            let want32 = (x as f32 as f64).exp();
            worst = worst.max(((got - want32) / want32).abs());
            assert!(want.is_finite());
        }
        assert!(worst < 3e-7, "relative error {worst}");
        assert_eq!(super::exp_f32(-1e30), super::exp_f32(-87.0));
    }
}
