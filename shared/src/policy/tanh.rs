//! `tanh` for the forward pass: a rational function that the compiler vectorises.
//!
//! `f32::tanh` calls libm once per value, about 5 ns each here, which for two hidden layers of
//! 128 is over a microsecond of the step's inference. [`tanh`] evaluates an odd polynomial of
//! degree 13 over an even one of degree 6 on the input clamped to ±7.905 (beyond which
//! `tanh` rounds to ±1 in `f32`); it has no branch and no call, so a layer's activations run as
//! vector instructions. Its largest error against `f64::tanh` is about 4.2e-7, a few `f32`
//! units in the last place; the learner's burn actor and this forward pass still agree to
//! 1e-5 (the export parity tests).

/// Largest magnitude worth evaluating: `tanh` is ±1 in `f32` beyond it.
const SATURATION: f32 = 7.905_311;
/// Numerator coefficients of x¹, x³, …, x¹³.
const NUMERATOR: [f32; 7] = [
    4.893_524_6e-3,
    6.372_619_3e-4,
    1.485_722_4e-5,
    5.122_297e-8,
    -8.604_672e-11,
    2.000_188e-13,
    -2.760_768_5e-16,
];
/// Denominator coefficients of x⁰, x², x⁴, x⁶.
const DENOMINATOR: [f32; 4] = [4.893_525e-3, 2.268_434_6e-3, 1.185_347_1e-4, 1.198_258_4e-6];

/// Hyperbolic tangent of `x` to within 5e-7; NaN stays NaN and ±∞ gives ±1.
#[inline]
pub fn tanh(x: f32) -> f32 {
    let x = x.clamp(-SATURATION, SATURATION);
    let x2 = x * x;
    let odd = NUMERATOR.iter().rev().fold(0.0, |acc, c| acc * x2 + c) * x;
    let even = DENOMINATOR.iter().rev().fold(0.0, |acc, c| acc * x2 + c);
    odd / even
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn it_matches_f64_tanh_within_5e7_over_the_whole_range() {
        let mut worst = 0.0f64;
        for i in -1_000_000i32..=1_000_000 {
            let x = i as f32 * 1e-5;
            worst = worst.max((f64::from(tanh(x)) - f64::from(x).tanh()).abs());
        }
        assert!(worst < 5e-7, "max abs error {worst:e}");
    }

    #[test]
    fn it_is_odd_and_exact_at_zero() {
        assert_eq!(tanh(0.0), 0.0);
        for x in [1e-6f32, 0.01, 0.7, 2.5, 6.0] {
            assert_eq!(tanh(-x), -tanh(x), "{x}");
        }
    }

    #[test]
    fn it_saturates_and_keeps_nan() {
        for x in [8.0f32, 100.0, f32::MAX, f32::INFINITY] {
            assert!((tanh(x) - 1.0).abs() < 1e-6, "{x}: {}", tanh(x));
            assert!((tanh(-x) + 1.0).abs() < 1e-6, "{x}: {}", tanh(-x));
        }
        assert!(tanh(f32::NAN).is_nan());
    }

    #[test]
    fn it_never_leaves_minus_one_to_one() {
        for i in -100_000i32..=100_000 {
            let value = tanh(i as f32 * 1e-4);
            assert!(value.abs() <= 1.0, "{value} at {}", i as f32 * 1e-4);
        }
    }
}
