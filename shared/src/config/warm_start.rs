//! The `[warm_start]` section: how soundtap starts PPO from a calibrated scripted tap instead of
//! from random weights.
//!
//! The controller first fits the scripted tap (`rt-controller`'s `warm_start` module) to the
//! reference on the rig itself: every calibration probe plays the script, measures when and how
//! loud each stroke sounded, and moves each stroke's start and speed towards the reference's
//! onset and peak. It then plays demonstrations of the fitted script; the learner clones them
//! into the actor (and fits the critic to their returns) and publishes that policy, which PPO
//! refines. Off in paper mode, where PPO starts from random weights as in the paper.

use serde::{Deserialize, Serialize};

use super::{ConfigError, check_range};

/// `[warm_start]`: calibration probes, demonstrations and behaviour cloning.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WarmStartSettings {
    /// Starts PPO from the calibrated script when true; from random weights when false.
    pub enabled: bool,
    /// Most calibration probes before the demonstrations (episodes); calibration stops earlier
    /// once two probes in a row match the reference.
    pub max_calibration_episodes: u32,
    /// Demonstrations of the fitted script the actor is cloned from (episodes).
    pub demo_episodes: u32,
    /// Standard deviation of the noise on the demonstrated targets (rad), so the clone also
    /// sees states next to the script's and learns to come back.
    pub demo_noise_rad: f64,
    /// Labelled episodes before the demonstrations, when trained weights are in play (a policy
    /// file the run started from, or the clone at a refresh): the policy plays them, and each
    /// step is labelled with the fitted script's clean target there, so the clone learns what
    /// to do in the states the policy itself reaches, not only in the script's (DAgger). A
    /// label is right wherever the script is: it is a function of the time into the episode
    /// alone. 0: none.
    pub labelled_episodes: u32,
    /// Passes of behaviour cloning over the demonstrations (epochs).
    pub bc_epochs: u32,
    /// Adam step size of behaviour cloning.
    pub bc_learning_rate: f64,
    /// Log standard deviation of the action after cloning (log rad): how far PPO explores
    /// around the clone. Small enough that the exploration noise alone does not move a beat
    /// into the next onset frame.
    pub log_std: f64,
    /// PPO's Adam step size from a clone on (it replaces `ppo.learning_rate`, which is the step
    /// size from random weights): where the adaptive schedule starts, or throughout.
    pub ppo_learning_rate: f64,
    /// Policy episodes in the window the refresh watches (0: never refresh). When fewer than
    /// `refresh_success_below` of a full window matched the reference (the pad moved, say),
    /// `train` fits the script again from where it was, demonstrates it, and the learner
    /// clones it again.
    pub refresh_window_episodes: u32,
    /// Share of the window's policy episodes that must match the reference, below which the
    /// warm start runs again.
    pub refresh_success_below: f64,
}

impl Default for WarmStartSettings {
    fn default() -> Self {
        Self {
            enabled: true,
            max_calibration_episodes: 12,
            demo_episodes: 6,
            demo_noise_rad: 0.01,
            labelled_episodes: 0,
            bc_epochs: 200,
            bc_learning_rate: 1e-3,
            log_std: -5.5,
            ppo_learning_rate: 3e-5,
            refresh_window_episodes: 25,
            refresh_success_below: 0.3,
        }
    }
}

impl WarmStartSettings {
    /// The paper's start: random weights, no warm start.
    pub fn paper() -> Self {
        Self {
            enabled: false,
            ..Self::default()
        }
    }

    /// Checks every field's range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_range(
            "warm_start.max_calibration_episodes",
            self.max_calibration_episodes,
            1,
            200,
        )?;
        check_range("warm_start.demo_episodes", self.demo_episodes, 1, 200)?;
        check_range("warm_start.demo_noise_rad", self.demo_noise_rad, 0.0, 0.2)?;
        check_range(
            "warm_start.labelled_episodes",
            self.labelled_episodes,
            0,
            200,
        )?;
        check_range("warm_start.bc_epochs", self.bc_epochs, 1, 10_000)?;
        check_range(
            "warm_start.bc_learning_rate",
            self.bc_learning_rate,
            1e-6,
            1e-1,
        )?;
        check_range("warm_start.log_std", self.log_std, -7.0, 1.0)?;
        check_range(
            "warm_start.ppo_learning_rate",
            self.ppo_learning_rate,
            1e-8,
            1.0,
        )?;
        check_range(
            "warm_start.refresh_window_episodes",
            self.refresh_window_episodes,
            0,
            10_000,
        )?;
        check_range(
            "warm_start.refresh_success_below",
            self.refresh_success_below,
            0.0,
            1.0,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate_and_paper_turns_it_off() {
        assert!(WarmStartSettings::default().validate().is_ok());
        assert!(!WarmStartSettings::paper().enabled);
    }

    #[test]
    fn a_refresh_threshold_above_one_is_out_of_range() {
        let sut = WarmStartSettings {
            refresh_success_below: 1.5,
            ..WarmStartSettings::default()
        };
        let message = sut.validate().unwrap_err().to_string();
        assert!(
            message.contains("warm_start.refresh_success_below"),
            "{message}"
        );
    }

    #[test]
    fn zero_demonstrations_are_out_of_range() {
        let sut = WarmStartSettings {
            demo_episodes: 0,
            ..WarmStartSettings::default()
        };
        assert_eq!(
            sut.validate().unwrap_err().to_string(),
            "`warm_start.demo_episodes` = 0 is out of range: allowed [1, 200]"
        );
    }
}
