//! The `[success]` section: when an episode counts as matching its reference.
//!
//! Every figure that says "success" (the episode line, `tap`'s success rate, the warm start's
//! probes, the refresh window, the report and the learning benchmark) judges by these bounds
//! ([`SuccessSettings::criterion`], `shared::msg::EpisodeSummary::judge`).

use serde::{Deserialize, Serialize};

use super::{ConfigError, check_range};
use crate::msg::SuccessCriterion;

/// `[success]`: the bounds an episode must keep, besides the right beat count.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SuccessSettings {
    /// Largest mean absolute librosa onset error (ms). librosa's onsets come in 11.6 ms
    /// frames, so anything under 11.6 means "in the reference's frame".
    pub onset_error_ms_max: f64,
    /// Largest peak level error, either way (dB).
    pub peak_error_db_max: f64,
    /// Largest mean absolute attack error, each attack timed to the sample against the
    /// reference's own (ms); 0: attacks are reported but not judged (the paper's measure).
    pub attack_error_ms_max: f64,
}

impl Default for SuccessSettings {
    fn default() -> Self {
        Self::from_criterion(&SuccessCriterion::SOUNDTAP)
    }
}

impl SuccessSettings {
    /// The paper's own measure: beat count, librosa onset error and peak.
    pub fn paper() -> Self {
        Self::from_criterion(&SuccessCriterion::PAPER)
    }

    fn from_criterion(criterion: &SuccessCriterion) -> Self {
        Self {
            onset_error_ms_max: f64::from(criterion.onset_error_ms_max),
            peak_error_db_max: f64::from(criterion.peak_error_db_max),
            attack_error_ms_max: criterion.attack_error_ms_max.map_or(0.0, f64::from),
        }
    }

    /// The bounds as the judge takes them.
    pub fn criterion(&self) -> SuccessCriterion {
        SuccessCriterion {
            onset_error_ms_max: self.onset_error_ms_max as f32,
            peak_error_db_max: self.peak_error_db_max as f32,
            attack_error_ms_max: (self.attack_error_ms_max > 0.0)
                .then_some(self.attack_error_ms_max as f32),
        }
    }

    /// Checks every field's range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_range(
            "success.onset_error_ms_max",
            self.onset_error_ms_max,
            0.0,
            1000.0,
        )?;
        check_range(
            "success.peak_error_db_max",
            self.peak_error_db_max,
            0.0,
            100.0,
        )?;
        check_range(
            "success.attack_error_ms_max",
            self.attack_error_ms_max,
            0.0,
            1000.0,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_presets_give_the_criteria_and_zero_turns_the_attack_bound_off() {
        assert_eq!(
            SuccessSettings::default().criterion(),
            SuccessCriterion::SOUNDTAP
        );
        assert_eq!(
            SuccessSettings::paper().criterion(),
            SuccessCriterion::PAPER
        );
    }

    #[test]
    fn a_negative_bound_is_refused_naming_its_key() {
        let sut = SuccessSettings {
            attack_error_ms_max: -1.0,
            ..SuccessSettings::default()
        };
        assert!(
            sut.validate()
                .unwrap_err()
                .to_string()
                .contains("success.attack_error_ms_max")
        );
    }
}
