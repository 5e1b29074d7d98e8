//! Eq. 1, the amplitude term, scored every step.
//!
//! - [`amplitude_reward`]: `exp(-|generated - reference| / scale)` for the two levels of one step.
//! - [`paper_level`], [`paper_reference_level`]: the paper code's step level, `100 mean|x|`
//!   (the reference's samples first scaled by `reward.paper_reference_gain`; the code divided
//!   them by 20). Soundtap's level is the window's RMS in dBFS, computed by `shared::features`.

use super::decay;

/// The paper code multiplies a window's mean absolute sample by this to get its level.
pub const PAPER_LEVEL_GAIN: f64 = 100.0;

/// The paper code divided the reference's samples by 20 before measuring them.
pub const PAPER_CODE_REFERENCE_GAIN: f64 = 1.0 / 20.0;

/// The paper code's eq. 1 scale (in units of [`paper_level`]).
pub const PAPER_AMP_SCALE: f64 = 1.0;

/// Eq. 1 for one step: `exp(-|generated_level - reference_level| / scale)`, in (0, 1].
///
/// Both levels and `scale` share one unit (dB in soundtap mode). A non-finite level scores 0, the
/// worst value.
pub fn amplitude_reward(generated_level: f64, reference_level: f64, scale: f64) -> f64 {
    decay((generated_level - reference_level).abs(), scale)
}

/// The paper code's level of a generated window: `100 mean|x|` (0 for an empty window; a NaN
/// mean counts as 0, as the paper code did).
pub fn paper_level(window: &[f32]) -> f64 {
    if window.is_empty() {
        return 0.0;
    }
    let sum_abs: f64 = window.iter().map(|&x| f64::from(x).abs()).sum();
    let level = PAPER_LEVEL_GAIN * sum_abs / window.len() as f64;
    if level.is_nan() { 0.0 } else { level }
}

/// The paper code's level of a reference window: [`paper_level`] of the samples times `gain`
/// (the code's [`PAPER_CODE_REFERENCE_GAIN`], or `reward.paper_reference_gain`).
pub fn paper_reference_level(window: &[f32], gain: f64) -> f64 {
    gain * paper_level(window)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equal_levels_earn_the_full_reward() {
        assert_eq!(amplitude_reward(-23.0, -23.0, 6.0), 1.0);
    }

    #[test]
    fn one_scale_of_difference_earns_one_over_e() {
        let sut = amplitude_reward(-30.0, -24.0, 6.0);
        assert!((sut - 0.367_879_441_171_442_33).abs() < 1e-15, "{sut}");
    }

    #[test]
    fn difference_counts_the_same_in_both_directions() {
        assert_eq!(
            amplitude_reward(-30.0, -24.0, 6.0),
            amplitude_reward(-24.0, -30.0, 6.0)
        );
    }

    #[test]
    fn non_finite_levels_score_zero() {
        for (generated, reference) in [
            (f64::NAN, -20.0),
            (-20.0, f64::NAN),
            (f64::NEG_INFINITY, -20.0),
            (f64::INFINITY, f64::INFINITY),
        ] {
            assert_eq!(amplitude_reward(generated, reference, 6.0), 0.0);
        }
    }

    #[test]
    fn paper_level_is_one_hundred_times_the_mean_absolute_sample() {
        assert_eq!(paper_level(&[0.5, -0.5, 0.25, -0.25]), 37.5);
    }

    #[test]
    fn paper_reference_level_scales_the_samples_by_the_gain() {
        assert_eq!(
            paper_reference_level(&[0.5, -0.5, 0.25, -0.25], PAPER_CODE_REFERENCE_GAIN),
            1.875
        );
        assert_eq!(paper_reference_level(&[0.5, -0.5, 0.25, -0.25], 1.0), 37.5);
    }

    #[test]
    fn paper_level_of_an_empty_or_nan_window_is_zero() {
        assert_eq!(paper_level(&[]), 0.0);
        assert_eq!(paper_level(&[f32::NAN, 0.5]), 0.0);
    }

    #[test]
    fn paper_step_reward_matches_the_paper_formula() {
        let sut = amplitude_reward(37.5, 1.875, PAPER_AMP_SCALE);
        assert!((sut - 3.374_885_804_015_305e-16).abs() < 1e-28, "{sut}");
    }
}
