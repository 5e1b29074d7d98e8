//! The `[control]` section: loop rate, episode length, audio rate, joint limits, reset and watchdog.
//!
//! - [`ControlSettings`]: the section, with the values derived from it
//!   ([`ControlSettings::steps_per_episode`], [`ControlSettings::samples_per_step`], ...).
//! - [`ActionMode`]: what the policy's action means.
//! - The outer bounds no setting may widen: [`SAFE_ANGLE_MIN_RAD`], [`SAFE_ANGLE_MAX_RAD`],
//!   [`SAFE_VELOCITY_LIMIT_RAD_S`] (the paper's safety envelope) and [`HAND_API_WATCHDOG_MS`].

use serde::{Deserialize, Serialize};

use super::{ConfigError, check_range};

/// Lowest joint angle any setting may allow (rad): the paper's lower joint bound.
pub const SAFE_ANGLE_MIN_RAD: f64 = 0.087;
/// Highest joint angle any setting may allow (rad): the paper's upper joint bound.
pub const SAFE_ANGLE_MAX_RAD: f64 = 1.047;
/// Highest commanded joint speed any setting may allow (rad/s): the paper's velocity bound.
pub const SAFE_VELOCITY_LIMIT_RAD_S: f64 = 8.0;
/// The Ability Hand leaves API mode this long after its last valid frame (ms).
pub const HAND_API_WATCHDOG_MS: u32 = 300;

/// Highest allowed `hand_link_timeout_ms`: leaves 100 ms of the hand's own watchdog to bring the
/// finger to rest before the hand drops out of API mode.
const HAND_LINK_TIMEOUT_MAX_MS: u32 = HAND_API_WATCHDOG_MS - 100;

/// How many control periods the link may stay silent before the watchdog trips; one late reply
/// must not trip it.
const HAND_LINK_TIMEOUT_MIN_PERIODS: u64 = 2;

/// What the policy's one action number means. The safety guard then limits the commanded speed to
/// `velocity_limit_rad_s` and clamps the target to `[angle_min_rad, angle_max_rad]` in both modes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionMode {
    /// The action is the absolute joint target (rad), as in the paper.
    Absolute,
    /// The action is the change of the joint target over this step (rad).
    Delta,
    /// The action is the joint target measured from the pad (rad): the target is the angle
    /// where the finger last stopped against the pad plus the action, so a policy's stroke
    /// keeps its timing when the pad moves. The observation's angles are measured from the
    /// pad too. The default.
    #[default]
    PadRelative,
    /// The action is an offset (rad) from the scripted tap the warm start plans for the
    /// reference from a measured rig fit, with no probe: the target is the plan's at the step's
    /// time plus the action, so a policy whose actions are all 0 plays the plan, and learning
    /// only corrects it (residual RL). The observation's angles are absolute. Needs a rig fit
    /// (`--rig-fit`).
    PlanOffset,
}

/// `[control]`: the fixed-rate loop, the episode, the joint limits, the reset and the watchdog.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlSettings {
    /// Control-loop rate (Hz); one step per period, on absolute deadlines. Paper: 50.
    pub control_hz: u32,
    /// Length of one episode (s); `episode_duration_s * control_hz` must be a whole number of
    /// steps. Paper: 1.
    pub episode_duration_s: f64,
    /// Audio capture rate (Hz); must be a multiple of `control_hz` so every step's window holds
    /// the same whole number of samples. Paper: 44100.
    pub sample_rate_hz: u32,
    /// Lowest joint target the safety guard lets through (rad). Paper: 0.087.
    pub angle_min_rad: f64,
    /// Highest joint target the safety guard lets through (rad). Paper: 1.047.
    pub angle_max_rad: f64,
    /// Largest commanded joint speed (rad/s); a step changes the target by at most
    /// `velocity_limit_rad_s / control_hz`. Paper: 8.
    pub velocity_limit_rad_s: f64,
    /// Joint angle the finger rests at between episodes and on a fault or shutdown (rad).
    pub rest_angle_rad: f64,
    /// What the policy's action means.
    pub action_mode: ActionMode,
    /// The reset ends once the finger has been still and the room quiet for this long (s).
    pub settle_time_s: f64,
    /// The room counts as quiet while every audio window's RMS stays below this level (dBFS).
    pub settle_quiet_dbfs: f64,
    /// The finger counts as still while its measured speed stays below this (rad/s).
    pub settle_still_rad_s: f64,
    /// A reset that has not settled after this long fails and is reported (s).
    pub reset_timeout_s: f64,
    /// The watchdog trips, sending the finger to rest and flagging the episode, when no valid
    /// reply came from the hand for this long (ms); well inside the hand's own 300 ms.
    pub hand_link_timeout_ms: u32,
    /// Largest disagreement between where an audio block's capture timestamp puts it and where
    /// the previous block ended that still counts as one unbroken stream (ms). A larger jump is
    /// a gap or an overlap and flags the episode. Raise it for inputs whose timestamps jitter.
    pub audio_jitter_tolerance_ms: f64,
}

impl Default for ControlSettings {
    /// The paper's loop, episode, audio rate and limits, plus soundtap's reset and watchdog.
    fn default() -> Self {
        Self {
            control_hz: 50,
            episode_duration_s: 1.0,
            sample_rate_hz: 44_100,
            angle_min_rad: SAFE_ANGLE_MIN_RAD,
            angle_max_rad: SAFE_ANGLE_MAX_RAD,
            velocity_limit_rad_s: SAFE_VELOCITY_LIMIT_RAD_S,
            rest_angle_rad: SAFE_ANGLE_MIN_RAD,
            action_mode: ActionMode::PadRelative,
            settle_time_s: 0.2,
            settle_quiet_dbfs: -45.0,
            settle_still_rad_s: 0.05,
            reset_timeout_s: 3.0,
            hand_link_timeout_ms: 100,
            audio_jitter_tolerance_ms: 1.0,
        }
    }
}

impl ControlSettings {
    /// One control period (s).
    pub fn period_s(&self) -> f64 {
        1.0 / f64::from(self.control_hz)
    }

    /// Steps per episode, `T = episode_duration_s * control_hz` (whole on validated settings).
    pub fn steps_per_episode(&self) -> u32 {
        // Validation guarantees the product is whole and fits; the cast only drops rounding noise.
        (self.episode_duration_s * f64::from(self.control_hz)).round() as u32
    }

    /// Audio samples in one step's window (0 when `control_hz` is 0, which validation rejects).
    pub fn samples_per_step(&self) -> u32 {
        self.sample_rate_hz
            .checked_div(self.control_hz)
            .unwrap_or(0)
    }

    /// [`Self::audio_jitter_tolerance_ms`] in whole samples at `sample_rate_hz` (rounded).
    pub fn audio_jitter_tolerance_samples(&self) -> u32 {
        (self.audio_jitter_tolerance_ms * f64::from(self.sample_rate_hz) / 1000.0).round() as u32
    }

    /// Largest change of the joint target in one step (rad).
    pub fn max_step_change_rad(&self) -> f64 {
        self.velocity_limit_rad_s * self.period_s()
    }

    /// Checks every field's range and the rules between them.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_range("control.control_hz", self.control_hz, 1, 1000)?;
        check_range(
            "control.episode_duration_s",
            self.episode_duration_s,
            0.1,
            60.0,
        )?;
        check_range("control.sample_rate_hz", self.sample_rate_hz, 8000, 192_000)?;
        check_range(
            "control.angle_min_rad",
            self.angle_min_rad,
            SAFE_ANGLE_MIN_RAD,
            SAFE_ANGLE_MAX_RAD,
        )?;
        check_range(
            "control.angle_max_rad",
            self.angle_max_rad,
            SAFE_ANGLE_MIN_RAD,
            SAFE_ANGLE_MAX_RAD,
        )?;
        check_range(
            "control.velocity_limit_rad_s",
            self.velocity_limit_rad_s,
            0.01,
            SAFE_VELOCITY_LIMIT_RAD_S,
        )?;
        check_range(
            "control.rest_angle_rad",
            self.rest_angle_rad,
            SAFE_ANGLE_MIN_RAD,
            SAFE_ANGLE_MAX_RAD,
        )?;
        check_range("control.settle_time_s", self.settle_time_s, 0.0, 10.0)?;
        check_range(
            "control.settle_quiet_dbfs",
            self.settle_quiet_dbfs,
            -120.0,
            0.0,
        )?;
        check_range(
            "control.settle_still_rad_s",
            self.settle_still_rad_s,
            0.001,
            SAFE_VELOCITY_LIMIT_RAD_S,
        )?;
        check_range("control.reset_timeout_s", self.reset_timeout_s, 0.1, 60.0)?;
        check_range(
            "control.hand_link_timeout_ms",
            self.hand_link_timeout_ms,
            10,
            HAND_LINK_TIMEOUT_MAX_MS,
        )?;
        check_range(
            "control.audio_jitter_tolerance_ms",
            self.audio_jitter_tolerance_ms,
            0.0,
            10.0,
        )?;
        self.validate_consistency()
    }

    fn validate_consistency(&self) -> Result<(), ConfigError> {
        if self.angle_min_rad >= self.angle_max_rad {
            return Err(ConfigError::Inconsistent(format!(
                "`control.angle_min_rad` = {} must be below `control.angle_max_rad` = {}",
                self.angle_min_rad, self.angle_max_rad
            )));
        }
        if self.rest_angle_rad < self.angle_min_rad || self.rest_angle_rad > self.angle_max_rad {
            return Err(ConfigError::Inconsistent(format!(
                "`control.rest_angle_rad` = {} must lie in [`control.angle_min_rad` = {}, \
                 `control.angle_max_rad` = {}]",
                self.rest_angle_rad, self.angle_min_rad, self.angle_max_rad
            )));
        }
        if !self.sample_rate_hz.is_multiple_of(self.control_hz) {
            return Err(ConfigError::Inconsistent(format!(
                "`control.sample_rate_hz` = {} must be a multiple of `control.control_hz` = {} \
                 so that every step holds a whole number of samples",
                self.sample_rate_hz, self.control_hz
            )));
        }
        let steps = self.episode_duration_s * f64::from(self.control_hz);
        if (steps - steps.round()).abs() > 1e-9 * steps.max(1.0) {
            return Err(ConfigError::Inconsistent(format!(
                "`control.episode_duration_s` = {} times `control.control_hz` = {} is {steps}, \
                 not a whole number of steps",
                self.episode_duration_s, self.control_hz
            )));
        }
        if self.reset_timeout_s <= self.settle_time_s {
            return Err(ConfigError::Inconsistent(format!(
                "`control.reset_timeout_s` = {} must exceed `control.settle_time_s` = {}",
                self.reset_timeout_s, self.settle_time_s
            )));
        }
        let min_timeout_ms = HAND_LINK_TIMEOUT_MIN_PERIODS * 1000 / u64::from(self.control_hz);
        if u64::from(self.hand_link_timeout_ms) * u64::from(self.control_hz)
            < HAND_LINK_TIMEOUT_MIN_PERIODS * 1000
        {
            return Err(ConfigError::Inconsistent(format!(
                "`control.hand_link_timeout_ms` = {} must span at least \
                 {HAND_LINK_TIMEOUT_MIN_PERIODS} periods of `control.control_hz` = {} \
                 (about {min_timeout_ms} ms)",
                self.hand_link_timeout_ms, self.control_hz
            )));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inconsistency(sut: &ControlSettings) -> String {
        match sut.validate() {
            Err(ConfigError::Inconsistent(message)) => message,
            other => panic!("expected an inconsistency, got {other:?}"),
        }
    }

    #[test]
    fn default_derives_fifty_steps_of_882_samples() {
        let sut = ControlSettings::default();
        assert_eq!(sut.steps_per_episode(), 50);
        assert_eq!(sut.samples_per_step(), 882);
        assert_eq!(sut.audio_jitter_tolerance_samples(), 44);
        assert!((sut.period_s() - 0.02).abs() < 1e-15);
        assert!((sut.max_step_change_rad() - 0.16).abs() < 1e-12);
    }

    #[test]
    fn steps_per_episode_absorbs_rounding_noise() {
        let sut = ControlSettings {
            control_hz: 30,
            episode_duration_s: 0.1 * 3.0 * 10.0 / 3.0,
            sample_rate_hz: 48_000,
            ..ControlSettings::default()
        };
        assert_eq!(sut.validate(), Ok(()));
        assert_eq!(sut.steps_per_episode(), 30);
    }

    #[test]
    fn samples_per_step_of_zero_rate_is_zero_not_a_panic() {
        let sut = ControlSettings {
            control_hz: 0,
            ..ControlSettings::default()
        };
        assert_eq!(sut.samples_per_step(), 0);
        assert!(sut.validate().is_err());
    }

    #[test]
    fn angle_limits_may_not_widen_the_safety_envelope() {
        let sut = ControlSettings {
            angle_max_rad: 1.2,
            ..ControlSettings::default()
        };
        assert_eq!(
            sut.validate().unwrap_err().to_string(),
            "`control.angle_max_rad` = 1.2 is out of range: allowed [0.087, 1.047]"
        );
    }

    #[test]
    fn rest_angle_outside_the_joint_limits_is_inconsistent() {
        let sut = ControlSettings {
            angle_min_rad: 0.2,
            rest_angle_rad: 0.1,
            ..ControlSettings::default()
        };
        let message = inconsistency(&sut);
        assert!(
            message.contains("control.rest_angle_rad` = 0.1"),
            "{message}"
        );
    }

    #[test]
    fn audio_jitter_tolerance_beyond_ten_ms_is_out_of_range() {
        let sut = ControlSettings {
            audio_jitter_tolerance_ms: 12.0,
            ..ControlSettings::default()
        };
        assert_eq!(
            sut.validate().unwrap_err().to_string(),
            "`control.audio_jitter_tolerance_ms` = 12 is out of range: allowed [0, 10]"
        );
    }

    #[test]
    fn rest_angle_at_the_lower_limit_is_allowed() {
        let sut = ControlSettings::default();
        assert_eq!(sut.rest_angle_rad, sut.angle_min_rad);
        assert_eq!(sut.validate(), Ok(()));
    }

    #[test]
    fn sample_rate_not_a_multiple_of_control_rate_is_inconsistent() {
        let sut = ControlSettings {
            control_hz: 64,
            episode_duration_s: 1.0,
            sample_rate_hz: 44_100,
            ..ControlSettings::default()
        };
        let message = inconsistency(&sut);
        assert!(
            message.contains("control.sample_rate_hz` = 44100"),
            "{message}"
        );
    }

    #[test]
    fn fractional_step_count_is_inconsistent() {
        let sut = ControlSettings {
            episode_duration_s: 1.01,
            ..ControlSettings::default()
        };
        let message = inconsistency(&sut);
        assert!(
            message.contains("control.episode_duration_s` = 1.01"),
            "{message}"
        );
    }

    #[test]
    fn reset_timeout_not_above_settle_time_is_inconsistent() {
        let sut = ControlSettings {
            settle_time_s: 3.0,
            reset_timeout_s: 3.0,
            ..ControlSettings::default()
        };
        let message = inconsistency(&sut);
        assert!(message.contains("control.reset_timeout_s"), "{message}");
    }

    #[test]
    fn link_timeout_shorter_than_two_periods_is_inconsistent() {
        let sut = ControlSettings {
            control_hz: 20,
            sample_rate_hz: 44_100,
            hand_link_timeout_ms: 50,
            ..ControlSettings::default()
        };
        let message = inconsistency(&sut);
        assert!(
            message.contains("control.hand_link_timeout_ms` = 50"),
            "{message}"
        );
    }

    #[test]
    fn link_timeout_beyond_the_hand_watchdog_margin_is_out_of_range() {
        let sut = ControlSettings {
            hand_link_timeout_ms: 300,
            ..ControlSettings::default()
        };
        assert_eq!(
            sut.validate().unwrap_err().to_string(),
            "`control.hand_link_timeout_ms` = 300 is out of range: allowed [10, 200]"
        );
    }
}
