//! The `[observation]` section: what the policy sees.
//!
//! - [`ObservationSettings`]: the section.
//! - [`ObservationMode`] (defined in `shared::obs`): the paper's 6 numbers or soundtap's extended observation.

use serde::{Deserialize, Serialize};

use super::{ConfigError, check_range};
use crate::obs::ObservationLayout;
pub use crate::obs::ObservationMode;

/// Most reference steps the extended observation may look ahead: paper part (6) + episode phase
/// (1) + two numbers per lookahead step must fit in `msg::OBS_MAX`.
pub const LOOKAHEAD_STEPS_MAX: u32 = crate::obs::LOOKAHEAD_MAX as u32;

/// `[observation]`: the observation mode and the extended mode's lookahead.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObservationSettings {
    /// Which observation the policy gets.
    pub mode: ObservationMode,
    /// Upcoming reference steps in the extended observation (steps); ignored in paper mode.
    pub lookahead_steps: u32,
}

impl Default for ObservationSettings {
    fn default() -> Self {
        Self {
            mode: ObservationMode::Extended,
            lookahead_steps: 5,
        }
    }
}

impl ObservationSettings {
    /// The paper's 6-number observation.
    pub fn paper() -> Self {
        Self {
            mode: ObservationMode::Paper,
            ..Self::default()
        }
    }

    /// The observation layout these settings describe.
    pub fn layout(&self) -> ObservationLayout {
        ObservationLayout {
            mode: self.mode,
            lookahead_steps: self.lookahead_steps as usize,
        }
    }

    /// Checks every field's range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_range(
            "observation.lookahead_steps",
            self.lookahead_steps,
            1,
            LOOKAHEAD_STEPS_MAX,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_lookahead_is_out_of_range() {
        let sut = ObservationSettings {
            lookahead_steps: 0,
            ..ObservationSettings::default()
        };
        assert_eq!(
            sut.validate().unwrap_err().to_string(),
            "`observation.lookahead_steps` = 0 is out of range: allowed [1, 12]"
        );
    }

    #[test]
    fn largest_lookahead_fits_the_transition_observation() {
        let sut = ObservationSettings {
            lookahead_steps: LOOKAHEAD_STEPS_MAX,
            ..ObservationSettings::default()
        };
        assert!(sut.layout().validate().is_ok());
        assert!(sut.layout().dim() <= crate::msg::OBS_MAX);
    }
}
