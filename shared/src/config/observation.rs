//! The `[observation]` section: what the policy sees.
//!
//! - [`ObservationSettings`]: the section.
//! - [`ObservationMode`]: the paper's 6 numbers or soundtap's extended observation.

use serde::{Deserialize, Serialize};

use super::{ConfigError, check_range};

/// Most reference steps the extended observation may look ahead. Paper part (6) + episode phase
/// (1) + two numbers per lookahead step (24) = 31, within `msg::OBS_MAX` (32).
pub const LOOKAHEAD_STEPS_MAX: u32 = 12;

/// Which observation the policy gets (layouts in `shared::obs`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObservationMode {
    /// The paper's 6 numbers: `q_{t-1}, q_t, qdot_{t-1}, qdot_t, qddot_t` from the measured joint
    /// state, and the generated sound's level over the last step.
    Paper,
    /// The paper's 6 numbers, the episode phase, and the reference's per-step amplitude and
    /// onset envelope for the next `lookahead_steps` steps. The default.
    #[default]
    Extended,
}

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
        let used = 6 + 1 + 2 * LOOKAHEAD_STEPS_MAX as usize;
        assert!(used <= crate::msg::OBS_MAX);
    }
}
