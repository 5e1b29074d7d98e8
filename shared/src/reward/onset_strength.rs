//! Eq. 2, the onset-strength term, scored once after the last step.
//!
//! - [`onset_strength_reward`]: `-dtw`, the negated DTW distance between the generated and the
//!   reference onset-strength envelopes (computed by `shared::features`), bounded by
//!   [`ONSET_DTW_MAX`].

/// Largest DTW distance the term charges. Far above any real pair of envelopes in either mode; it
/// bounds the reward when a corrupted clip yields a huge, infinite or NaN distance.
pub const ONSET_DTW_MAX: f64 = 1000.0;

/// Eq. 2: `-dtw_distance`, in `[-ONSET_DTW_MAX, 0]`.
///
/// A NaN or negative distance (which no DTW produces) scores the worst value, `-ONSET_DTW_MAX`.
pub fn onset_strength_reward(dtw_distance: f64) -> f64 {
    if dtw_distance >= 0.0 {
        -dtw_distance.min(ONSET_DTW_MAX)
    } else {
        -ONSET_DTW_MAX
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reward_is_the_negated_distance() {
        assert_eq!(onset_strength_reward(0.75), -0.75);
    }

    #[test]
    fn zero_distance_earns_zero() {
        assert_eq!(onset_strength_reward(0.0), 0.0);
        assert_eq!(onset_strength_reward(-0.0), 0.0);
    }

    #[test]
    fn huge_and_infinite_distances_are_bounded() {
        assert_eq!(onset_strength_reward(5.0e6), -ONSET_DTW_MAX);
        assert_eq!(onset_strength_reward(f64::INFINITY), -ONSET_DTW_MAX);
    }

    #[test]
    fn nan_and_negative_distances_score_the_worst_value() {
        assert_eq!(onset_strength_reward(f64::NAN), -ONSET_DTW_MAX);
        assert_eq!(onset_strength_reward(-1.0), -ONSET_DTW_MAX);
    }
}
