//! The `[observation]` section: what the policy sees.
//!
//! - [`ObservationSettings`]: the section.
//! - [`ObservationMode`] (defined in `shared::obs`): the paper's 6 numbers or soundtap's extended observation.

use serde::{Deserialize, Serialize};

use super::{ConfigError, check_range};
use crate::obs::ObservationLayout;
pub use crate::obs::ObservationMode;

/// Most reference steps the extended observation may look ahead: paper part (6) + episode phase
/// (1) + two numbers per lookahead step + the beat timing (3) must fit in `msg::OBS_MAX`.
pub const LOOKAHEAD_STEPS_MAX: u32 = crate::obs::LOOKAHEAD_MAX as u32;

/// Which joint angle the observation's angles (and the velocities differenced from them in
/// paper mode) are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AngleSource {
    /// The angle the hand measures. The default.
    #[default]
    Measured,
    /// The target last commanded, after the safety guard, as the paper's code observed.
    Commanded,
}

/// `[observation]`: the observation mode, the extended mode's lookahead and the angle source.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObservationSettings {
    /// Which observation the policy gets.
    pub mode: ObservationMode,
    /// Upcoming reference steps in the extended observation (steps); ignored in paper mode.
    pub lookahead_steps: u32,
    /// Which angle the observation holds.
    pub angle_source: AngleSource,
}

impl Default for ObservationSettings {
    fn default() -> Self {
        Self {
            mode: ObservationMode::Extended,
            lookahead_steps: 5,
            angle_source: AngleSource::Measured,
        }
    }
}

impl ObservationSettings {
    /// The paper code's 6-number observation, of commanded angles.
    pub fn paper() -> Self {
        Self {
            mode: ObservationMode::Paper,
            angle_source: AngleSource::Commanded,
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
            "`observation.lookahead_steps` = 0 is out of range: allowed [1, 11]"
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
