//! The `[reward]` section: how eq. 1-5 are read, their weights and scales.
//!
//! - [`RewardSettings`]: the section; [`RewardSettings::weights`] gives eq. 5's weights.
//! - [`RewardMode`]: soundtap's reading of the reward or the paper code's.
//!
//! Which keys each mode reads (`shared::reward` has the formulas):
//!
//! | key | soundtap | paper |
//! | --- | --- | --- |
//! | `w_amp`, `w_onset`, `w_timing`, `w_hit` | eq. 5 | eq. 5 (the paper code used 1, 100, 100, 100) |
//! | `amp_scale_db` | eq. 1 scale (dB) | not read: the paper code's scale is fixed |
//! | `timing_scale_s` | eq. 3 scale of the matched error | eq. 3 scale of the onset-time distance (1 s) |
//! | `onset_miss_penalty_s` | eq. 3 and the onset-error metric | only the onset-error metric |
//! | `hit_threshold_dbfs` | eq. 4's epsilon | "did not touch" gate of all end terms (0.0155 peak) |
//! | `hit_level_scale_db` | eq. 4's loudness grading (0: binary) | not read |
//! | `end_terms_at` | where eq. 3 and 4 are paid: the last step or the beats' steps | the same |
//! | `paper_reference_gain` | not read | factor on the reference before its step levels (the code's 1/20; 1 here, see the field) |

use serde::{Deserialize, Serialize};

use super::{ConfigError, check_range};
use crate::reward::RewardWeights;

/// The paper code's "did not touch" peak threshold, 0.0155 full scale, in dBFS
/// (`20 log10(0.0155)`, written out so the preset file can hold the same number).
pub const PAPER_HIT_THRESHOLD_DBFS: f64 = -36.19336603659417;

/// Which reading of the paper's reward to compute.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardMode {
    /// soundtap's reading: step levels in dBFS RMS, onset times matched in order with a penalty
    /// per missing or extra onset, hit worth 1. The default.
    #[default]
    Soundtap,
    /// What the paper's public code computed: step levels as 100 mean|x|, the end terms zeroed
    /// when the generated peak stays below the threshold, timing from the distance between the
    /// onset-time vectors (0 when the counts differ, where the code crashed), hit worth the beat
    /// count.
    Paper,
}

/// Where the episode-end terms of eq. 3 and 4 are paid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EndTermsAt {
    /// At the episode's last step, as the paper has them.
    LastStep,
    /// Shared out over the steps whose windows hold the reference's attacks, one share per
    /// beat: the return is the same, but the reward for a stroke arrives a few steps after it,
    /// not forty, so the advantage of the stroke's actions carries it (eq. 2 stays at the end).
    /// The default.
    #[default]
    Beats,
}

/// `[reward]`: eq. 5's weights, the scales of eq. 1 and 3, and eq. 4's threshold.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardSettings {
    /// Which reading of the reward to compute.
    pub mode: RewardMode,
    /// Weight of the amplitude term, eq. 1 (w_a of eq. 5; unitless).
    pub w_amp: f64,
    /// Weight of the onset-strength term, eq. 2 (w_os of eq. 5; unitless).
    pub w_onset: f64,
    /// Weight of the onset-timing term, eq. 3 (w_ot of eq. 5; unitless).
    pub w_timing: f64,
    /// Weight of the hit term, eq. 4 (w_h of eq. 5; unitless).
    pub w_hit: f64,
    /// Level difference that shrinks the amplitude term by a factor e (dB):
    /// `exp(-|generated_db - reference_db| / amp_scale_db)`. Soundtap mode only.
    pub amp_scale_db: f64,
    /// Onset-timing error that shrinks the timing term by a factor e (s): `exp(-error / scale)`.
    pub timing_scale_s: f64,
    /// Error charged for each missing or extra onset (s); two onsets further apart than twice this
    /// are better left unmatched.
    pub onset_miss_penalty_s: f64,
    /// Peak level the generated clip must reach to count as a hit (dBFS): eq. 4's epsilon.
    pub hit_threshold_dbfs: f64,
    /// Soundtap mode: peak level error that shrinks the hit by a factor e (dB), so the hit also
    /// says how close the loudness is; 0 keeps the hit binary.
    pub hit_level_scale_db: f64,
    /// Where eq. 3 and 4 are paid.
    pub end_terms_at: EndTermsAt,
    /// Paper mode: the factor on the reference's samples before its step levels are measured.
    /// The paper's code used 1/20, which compensated its own recording gain; where the reference
    /// is already at the rig's level (`sim.reference_through_rig`, `sim.reference_gain_db`) the
    /// faithful reading is 1, which makes eq. 1 highest at the reference's own level.
    pub paper_reference_gain: f64,
}

impl Default for RewardSettings {
    fn default() -> Self {
        Self {
            mode: RewardMode::Soundtap,
            w_amp: 1.0,
            w_onset: 1.0,
            w_timing: 10.0,
            w_hit: 10.0,
            amp_scale_db: 6.0,
            timing_scale_s: 0.005,
            onset_miss_penalty_s: 0.1,
            hit_threshold_dbfs: -30.0,
            hit_level_scale_db: 2.0,
            end_terms_at: EndTermsAt::Beats,
            paper_reference_gain: 1.0,
        }
    }
}

impl RewardSettings {
    /// The paper code's reward: weights 1/100/100/100, timing scale 1 s, threshold 0.0155 peak.
    pub fn paper() -> Self {
        Self {
            mode: RewardMode::Paper,
            w_amp: 1.0,
            w_onset: 100.0,
            w_timing: 100.0,
            w_hit: 100.0,
            amp_scale_db: 1.0,
            timing_scale_s: 1.0,
            hit_threshold_dbfs: PAPER_HIT_THRESHOLD_DBFS,
            hit_level_scale_db: 0.0,
            end_terms_at: EndTermsAt::LastStep,
            ..Self::default()
        }
    }

    /// Eq. 5's weights.
    pub fn weights(&self) -> RewardWeights {
        RewardWeights {
            amp: self.w_amp,
            onset: self.w_onset,
            timing: self.w_timing,
            hit: self.w_hit,
        }
    }

    /// Checks every field's range, and that some term carries weight.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_range("reward.w_amp", self.w_amp, 0.0, 1000.0)?;
        check_range("reward.w_onset", self.w_onset, 0.0, 1000.0)?;
        check_range("reward.w_timing", self.w_timing, 0.0, 1000.0)?;
        check_range("reward.w_hit", self.w_hit, 0.0, 1000.0)?;
        check_range("reward.amp_scale_db", self.amp_scale_db, 0.01, 100.0)?;
        check_range("reward.timing_scale_s", self.timing_scale_s, 0.0001, 10.0)?;
        check_range(
            "reward.onset_miss_penalty_s",
            self.onset_miss_penalty_s,
            0.001,
            10.0,
        )?;
        check_range(
            "reward.hit_threshold_dbfs",
            self.hit_threshold_dbfs,
            -120.0,
            0.0,
        )?;
        check_range(
            "reward.hit_level_scale_db",
            self.hit_level_scale_db,
            0.0,
            100.0,
        )?;
        check_range(
            "reward.paper_reference_gain",
            self.paper_reference_gain,
            1e-6,
            1e6,
        )?;
        if self.w_amp + self.w_onset + self.w_timing + self.w_hit == 0.0 {
            return Err(ConfigError::Inconsistent(
                "`reward.w_amp`, `reward.w_onset`, `reward.w_timing` and `reward.w_hit` are all 0, \
                 so every action earns the same reward"
                    .to_owned(),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_threshold_is_the_paper_codes_peak_in_dbfs() {
        assert!((PAPER_HIT_THRESHOLD_DBFS - 20.0 * 0.0155f64.log10()).abs() < 1e-12);
    }

    #[test]
    fn weights_follow_the_w_keys() {
        let sut = RewardSettings::paper().weights();
        assert_eq!(
            sut,
            RewardWeights {
                amp: 1.0,
                onset: 100.0,
                timing: 100.0,
                hit: 100.0
            }
        );
    }

    #[test]
    fn zero_miss_penalty_is_out_of_range() {
        let sut = RewardSettings {
            onset_miss_penalty_s: 0.0,
            ..RewardSettings::default()
        };
        assert_eq!(
            sut.validate().unwrap_err().to_string(),
            "`reward.onset_miss_penalty_s` = 0 is out of range: allowed [0.001, 10]"
        );
    }

    #[test]
    fn all_zero_weights_are_inconsistent() {
        let sut = RewardSettings {
            w_amp: 0.0,
            w_onset: 0.0,
            w_timing: 0.0,
            w_hit: 0.0,
            ..RewardSettings::default()
        };
        assert!(matches!(sut.validate(), Err(ConfigError::Inconsistent(_))));
    }

    #[test]
    fn positive_hit_threshold_is_out_of_range() {
        let sut = RewardSettings {
            hit_threshold_dbfs: 3.0,
            ..RewardSettings::default()
        };
        assert!(matches!(
            sut.validate(),
            Err(ConfigError::OutOfRange { key, .. }) if key == "reward.hit_threshold_dbfs"
        ));
    }
}
