//! Eq. 4, the hit term, scored once after the last step.
//!
//! - [`hit_reward`]: 1 when the generated clip has the reference's beat count and its peak
//!   reaches the threshold, else 0.
//! - [`paper_hit_reward`]: the paper code's version, worth the beat count.

/// Eq. 4: 1 if `generated_beats == reference_beats` and `generated_peak_dbfs >= threshold_dbfs`,
/// else 0. A NaN peak scores 0.
pub fn hit_reward(
    generated_beats: usize,
    reference_beats: usize,
    generated_peak_dbfs: f64,
    threshold_dbfs: f64,
) -> f64 {
    if generated_beats == reference_beats && generated_peak_dbfs >= threshold_dbfs {
        1.0
    } else {
        0.0
    }
}

/// The paper code's eq. 4: the beat count when the counts agree, else 0. Its peak threshold is
/// applied to all end terms at once (see `RewardFunction::score_episode`).
pub fn paper_hit_reward(generated_beats: usize, reference_beats: usize) -> f64 {
    if generated_beats == reference_beats {
        generated_beats as f64
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matching_count_at_a_loud_enough_peak_is_a_hit() {
        assert_eq!(hit_reward(2, 2, -6.0, -30.0), 1.0);
    }

    #[test]
    fn peak_exactly_at_the_threshold_is_a_hit() {
        assert_eq!(hit_reward(1, 1, -30.0, -30.0), 1.0);
    }

    #[test]
    fn quiet_peak_is_no_hit() {
        assert_eq!(hit_reward(1, 1, -30.5, -30.0), 0.0);
    }

    #[test]
    fn wrong_beat_count_is_no_hit() {
        assert_eq!(hit_reward(1, 2, -6.0, -30.0), 0.0);
        assert_eq!(hit_reward(3, 2, -6.0, -30.0), 0.0);
    }

    #[test]
    fn nan_peak_is_no_hit() {
        assert_eq!(hit_reward(1, 1, f64::NAN, -30.0), 0.0);
    }

    #[test]
    fn paper_hit_is_worth_the_beat_count() {
        assert_eq!(paper_hit_reward(2, 2), 2.0);
        assert_eq!(paper_hit_reward(1, 2), 0.0);
    }
}
