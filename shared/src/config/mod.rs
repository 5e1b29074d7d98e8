//! The settings tree shared by the controller and the learner.
//!
//! One [`Settings`] value is read from TOML, then validated once by [`Settings::validate`]; every
//! error names the key, the bad value and the allowed range.
//!
//! - [`Settings`]: the whole tree, with the presets [`Settings::default`] and [`Settings::paper`]
//!   (also written out, with a comment per key, in `shared/config/{default,paper}.toml`).
//! - [`ControlSettings`] (`[control]`): loop rate, episode length, audio rate, joint limits, reset,
//!   watchdog, [`ActionMode`].
//! - [`ObservationSettings`] (`[observation]`): [`ObservationMode`] and the reference lookahead.
//! - [`RewardSettings`] (`[reward]`): [`RewardMode`], the weights and scales of eq. 1-5.
//! - [`IpcSettings`] (`[ipc]`): service prefix, transitions buffer, heartbeat.
//! - [`sim::SimSettings`] (`[sim]`): the simulated world and its domain randomisation.
//! - [`WarmStartSettings`] (`[warm_start]`): calibration probes, demonstrations and behaviour
//!   cloning before PPO.
//! - [`SuccessSettings`] (`[success]`): when an episode matches its reference.
//! - [`GeneratorSettings`] (`[generator]`): the spans generated reference taps are drawn from.
//! - [`Preset`]: the built-in trees, and the base a settings file is layered over.
//! - [`ConfigError`] and [`check_range`], the one range check every section uses.
//!
//! # Files
//! Every struct rejects unknown keys (`deny_unknown_fields`), at the top level and in every
//! section, and every value must have the key's type. A section or key left out takes its value
//! from the file's base preset, so a user file may hold only the keys it changes: the preset its
//! top-level `base` key names (`base = "paper"`; every preset file names its own, so a copy keeps
//! it), else the one the caller names ([`Settings::load_over`], the command line's `--preset`),
//! else the default preset. A `base` and a caller's preset that differ are refused.

mod control;
mod generator;
mod ipc;
mod observation;
pub mod ppo;
mod preset;
mod reward;
pub mod sim;
mod success;
mod warm_start;

use std::path::Path;

use serde::{Deserialize, Serialize};
use thiserror::Error;

pub use control::{
    ActionMode, ControlSettings, HAND_API_WATCHDOG_MS, SAFE_ANGLE_MAX_RAD, SAFE_ANGLE_MIN_RAD,
    SAFE_VELOCITY_LIMIT_RAD_S,
};
pub use generator::{GENERATED_BEATS_MAX, GeneratorSettings};
pub use ipc::IpcSettings;
pub use observation::{AngleSource, LOOKAHEAD_STEPS_MAX, ObservationMode, ObservationSettings};
pub use preset::{BASE_KEY, Preset};
pub use reward::{EndTermsAt, PAPER_HIT_THRESHOLD_DBFS, RewardMode, RewardSettings};
pub use success::SuccessSettings;
pub use warm_start::WarmStartSettings;

/// An invalid or unreadable settings file.
#[derive(Debug, Error, PartialEq)]
pub enum ConfigError {
    /// The settings file could not be read.
    #[error("cannot read settings file `{path}`: {reason}")]
    Read {
        /// The file as given.
        path: String,
        /// What the operating system said.
        reason: String,
    },
    /// A settings file did not parse or validate; `error` says why.
    #[error("settings file `{path}`: {error}")]
    InFile {
        /// The file as given.
        path: String,
        /// The parse or validation error.
        error: Box<ConfigError>,
    },
    /// The TOML text did not parse or did not match the settings tree (unknown key, wrong type).
    #[error("settings do not parse: {0}")]
    Parse(String),
    /// The settings could not be written as TOML.
    #[error("settings do not serialise: {0}")]
    Serialize(String),
    /// A value lies outside its allowed range.
    #[error("`{key}` = {value} is out of range: allowed {allowed}")]
    OutOfRange {
        /// Dotted path of the key, e.g. `control.control_hz`.
        key: String,
        /// The value that was given, as written.
        value: String,
        /// The allowed range or set, in words.
        allowed: String,
    },
    /// A value that is not a number breaks its rule (e.g. a malformed service prefix).
    #[error("`{key}` = {value:?} is invalid: expected {expected}")]
    Invalid {
        /// Dotted path of the key.
        key: String,
        /// The value that was given.
        value: String,
        /// What the key accepts, in words.
        expected: String,
    },
    /// Values that are each in range contradict each other; the text names the keys and values.
    #[error("settings are inconsistent: {0}")]
    Inconsistent(String),
    /// The file's `base` key and the caller (`--preset`) name different presets.
    #[error(
        "the file builds on `base = \"{file}\"` but `--preset {preset}` was given: drop \
         `--preset`, or change `base` to \"{preset}\""
    )]
    BaseConflict {
        /// The preset the file's `base` key names.
        file: Preset,
        /// The preset the caller named.
        preset: Preset,
    },
}

/// Checks that `value` lies in the closed range `[min, max]`, naming `key` in the error.
pub fn check_range<T>(key: &str, value: T, min: T, max: T) -> Result<(), ConfigError>
where
    T: PartialOrd + std::fmt::Display + Copy,
{
    // A NaN compares false both ways and is rejected here too.
    if value >= min && value <= max {
        Ok(())
    } else {
        Err(ConfigError::OutOfRange {
            key: key.to_owned(),
            value: value.to_string(),
            allowed: format!("[{min}, {max}]"),
        })
    }
}

/// Everything both processes are configured with, one section per concern.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Settings {
    /// `[control]`: the control loop, the episode, joint limits, reset and watchdog.
    pub control: ControlSettings,
    /// `[observation]`: what the policy sees.
    pub observation: ObservationSettings,
    /// `[reward]`: eq. 1-5 and how they are read.
    pub reward: RewardSettings,
    /// `[ipc]`: the iceoryx2 transport between the two processes.
    pub ipc: IpcSettings,
    /// `[ppo]`: the learner's PPO hyperparameters.
    pub ppo: ppo::PpoSettings,
    /// `[sim]`: the simulated finger, pad, room and microphone.
    pub sim: sim::SimSettings,
    /// `[warm_start]`.
    pub warm_start: WarmStartSettings,
    /// `[success]`: when an episode matches its reference.
    pub success: SuccessSettings,
    /// `[generator]`: the spans generated reference taps are drawn from.
    pub generator: GeneratorSettings,
}

impl Settings {
    /// The layout of the policy these settings play and train: their observation, and the
    /// learner's actor (`ppo.hidden`, `ppo.activation`).
    pub fn policy_layout(&self) -> crate::policy::PolicyLayout {
        crate::policy::PolicyLayout {
            obs_dim: self.observation.layout().dim(),
            hidden: self.ppo.hidden,
            activation: self.ppo.activation,
        }
    }

    /// The paper's setup as its text and its public code fix it: 50 Hz, 1 s episodes, 44.1 kHz,
    /// the Table I joint and velocity limits, the paper's 6-number observation and the paper
    /// code's reward (weights 1/100/100/100), in the nominal, fault-free simulated world.
    pub fn paper() -> Self {
        Self {
            // The control defaults are the paper's values, but for the action: the paper's is
            // the absolute joint target.
            control: ControlSettings {
                action_mode: ActionMode::Absolute,
                ..ControlSettings::default()
            },
            observation: ObservationSettings::paper(),
            reward: RewardSettings::paper(),
            ipc: IpcSettings::default(),
            ppo: ppo::PpoSettings::paper(),
            sim: sim::SimSettings::paper(),
            warm_start: WarmStartSettings::paper(),
            success: SuccessSettings::paper(),
            generator: GeneratorSettings::default(),
        }
    }

    /// PPO from random weights: the default preset with the warm start off and PPO's settings
    /// for a start from random weights ([`ppo::PpoSettings::from_scratch`]).
    pub fn from_scratch() -> Self {
        Self {
            ppo: ppo::PpoSettings::from_scratch(),
            warm_start: WarmStartSettings {
                enabled: false,
                ..WarmStartSettings::default()
            },
            ..Self::default()
        }
    }

    /// A policy of offsets from the plan a rig fit gives each reference (residual RL): the
    /// default preset with `control.action_mode = "plan_offset"`, the warm start off and PPO's
    /// settings for a policy that starts as the plan itself ([`ppo::PpoSettings::plan_offset`]).
    pub fn plan_offset() -> Self {
        let mut settings = Self {
            ppo: ppo::PpoSettings::plan_offset(),
            warm_start: WarmStartSettings {
                enabled: false,
                ..WarmStartSettings::default()
            },
            ..Self::default()
        };
        settings.control.action_mode = ActionMode::PlanOffset;
        settings
    }

    /// Parses TOML text over its base preset (its `base` key, else the default preset) and
    /// validates it.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        Self::from_toml_str_over(text, None)
    }

    /// Parses TOML text over its base preset and validates it. The base is the preset its
    /// `base` key names, else `preset`, else the default preset; a `base` other than `preset`
    /// is an error ([`ConfigError::BaseConflict`]).
    pub fn from_toml_str_over(text: &str, preset: Option<Preset>) -> Result<Self, ConfigError> {
        let settings = preset::layered(text, preset)?;
        settings.validate()?;
        Ok(settings)
    }

    /// Reads, parses and validates a settings file over its base preset (its `base` key, else
    /// the default preset); every error names the file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        Self::load_over(path, None)
    }

    /// Reads, parses and validates a settings file over its base preset, as
    /// [`Settings::from_toml_str_over`] chooses it; every error names the file.
    pub fn load_over(path: impl AsRef<Path>, preset: Option<Preset>) -> Result<Self, ConfigError> {
        let path = path.as_ref();
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Read {
            path: shown.clone(),
            reason: e.to_string(),
        })?;
        Self::from_toml_str_over(&text, preset).map_err(|error| ConfigError::InFile {
            path: shown,
            error: Box::new(error),
        })
    }

    /// The settings as TOML, every key written out (what a run directory stores).
    pub fn to_toml_string(&self) -> Result<String, ConfigError> {
        toml::to_string(self).map_err(|e| ConfigError::Serialize(e.to_string()))
    }

    /// Checks every numeric field against its range and the rules that tie fields together.
    /// Returns the first violation found; never panics.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.control.validate()?;
        self.observation.validate()?;
        self.reward.validate()?;
        self.ipc.validate()?;
        self.ipc.validate_against(&self.control)?;
        self.ppo.validate()?;
        self.sim.validate()?;
        self.warm_start.validate()?;
        self.success.validate()?;
        self.generator.validate()?;
        if self.warm_start.enabled && self.control.action_mode == ActionMode::Delta {
            return Err(ConfigError::Inconsistent(
                "`warm_start.enabled` = true needs `control.action_mode` = \"absolute\", \
                 \"pad_relative\" or \"plan_offset\" (got \"delta\"): the demonstrations are \
                 joint targets"
                    .to_owned(),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    const DEFAULT_TOML: &str = include_str!("../../config/default.toml");
    const FROM_SCRATCH_TOML: &str = include_str!("../../config/from-scratch.toml");
    const PAPER_TOML: &str = include_str!("../../config/paper.toml");
    const PLAN_OFFSET_TOML: &str = include_str!("../../config/plan-offset.toml");

    fn parse_error(text: &str) -> String {
        match Settings::from_toml_str(text) {
            Err(ConfigError::Parse(message)) => message,
            other => panic!("expected a parse error, got {other:?}"),
        }
    }

    #[test]
    fn check_range_names_key_value_and_range() {
        let err = check_range("control.control_hz", 0.5, 1.0, 1000.0).unwrap_err();
        assert_eq!(
            err.to_string(),
            "`control.control_hz` = 0.5 is out of range: allowed [1, 1000]"
        );
    }

    #[test]
    fn check_range_rejects_nan() {
        assert!(check_range("x", f64::NAN, 0.0, 1.0).is_err());
    }

    #[test]
    fn default_toml_file_parses_to_exactly_the_default_settings() {
        let sut = Settings::from_toml_str(DEFAULT_TOML).unwrap();
        assert_eq!(sut, Settings::default());
    }

    #[test]
    fn from_scratch_toml_file_parses_to_exactly_the_from_scratch_settings() {
        let sut = Settings::from_toml_str(FROM_SCRATCH_TOML).unwrap();
        assert_eq!(sut, Settings::from_scratch());
    }

    #[test]
    fn paper_toml_file_parses_to_exactly_the_paper_settings() {
        let sut = Settings::from_toml_str(PAPER_TOML).unwrap();
        assert_eq!(sut, Settings::paper());
    }

    #[test]
    fn plan_offset_toml_file_parses_to_exactly_the_plan_offset_settings() {
        let sut = Settings::from_toml_str(PLAN_OFFSET_TOML).unwrap();
        assert_eq!(sut, Settings::plan_offset());
    }

    #[test]
    fn every_preset_validates() {
        for preset in Preset::ALL {
            assert_eq!(preset.settings().validate(), Ok(()), "{preset}");
        }
    }

    #[test]
    fn preset_files_write_out_every_key() {
        // A key missing from a preset file falls back to the default and can still compare
        // equal, so the key sets are compared as well.
        fn collect(prefix: &str, table: &toml::Table, out: &mut Vec<String>) {
            for (key, value) in table {
                let path = format!("{prefix}{key}");
                match value.as_table() {
                    Some(inner) => collect(&format!("{path}."), inner, out),
                    None => out.push(path),
                }
            }
        }
        fn keys(text: &str) -> Vec<String> {
            let table: toml::Table = toml::from_str(text).unwrap();
            let mut keys = Vec::new();
            collect("", &table, &mut keys);
            keys.sort();
            keys
        }
        let mut full = keys(&Settings::default().to_toml_string().unwrap());
        full.push(BASE_KEY.to_owned());
        full.sort();
        assert_eq!(keys(DEFAULT_TOML), full);
        assert_eq!(keys(FROM_SCRATCH_TOML), full);
        assert_eq!(keys(PAPER_TOML), full);
        assert_eq!(keys(PLAN_OFFSET_TOML), full);
    }

    #[test]
    fn each_preset_file_names_itself_as_its_base() {
        for (text, preset) in [
            (DEFAULT_TOML, Preset::Default),
            (FROM_SCRATCH_TOML, Preset::FromScratch),
            (PAPER_TOML, Preset::Paper),
            (PLAN_OFFSET_TOML, Preset::PlanOffset),
        ] {
            let table: toml::Table = toml::from_str(text).unwrap();
            assert_eq!(
                table.get(BASE_KEY).and_then(toml::Value::as_str),
                Some(preset.name())
            );
        }
    }

    /// `text` with the lines that set `key` (in any section) left out: a trimmed copy.
    fn without_key(text: &str, key: &str) -> String {
        text.lines()
            .filter(|line| !line.starts_with(&format!("{key} =")))
            .map(|line| format!("{line}\n"))
            .collect()
    }

    #[test]
    fn a_trimmed_copy_of_paper_toml_takes_its_missing_keys_from_the_paper() {
        let trimmed = without_key(PAPER_TOML, "action_mode");
        assert!(!trimmed.contains("action_mode"));
        let sut = Settings::from_toml_str(&trimmed).unwrap();
        assert_eq!(sut, Settings::paper());
    }

    #[test]
    fn a_file_names_its_base_and_overrides_only_its_keys() {
        let sut =
            Settings::from_toml_str("base = \"paper\"\n[control]\ncontrol_hz = 100\n").unwrap();
        let mut expected = Settings::paper();
        expected.control.control_hz = 100;
        assert_eq!(sut, expected);
    }

    #[test]
    fn a_base_fills_missing_keys_inside_an_inline_table() {
        let sut = Settings::from_toml_str(
            "base = \"paper\"\n[sim.finger]\ntau_m_ms = { nominal = 9.0 }\n",
        )
        .unwrap();
        let mut expected = Settings::paper();
        expected.sim.finger.tau_m_ms.nominal = 9.0;
        assert_eq!(sut, expected);
    }

    #[test]
    fn the_caller_names_the_base_of_a_file_without_one() {
        let text = "[control]\ncontrol_hz = 100\n";
        let sut = Settings::from_toml_str_over(text, Some(Preset::FromScratch)).unwrap();
        let mut expected = Settings::from_scratch();
        expected.control.control_hz = 100;
        assert_eq!(sut, expected);
        assert_eq!(
            Settings::from_toml_str_over("base = \"paper\"\n", Some(Preset::Paper)).unwrap(),
            Settings::paper()
        );
    }

    #[test]
    fn a_base_other_than_the_callers_preset_is_refused_naming_both() {
        let err =
            Settings::from_toml_str_over("base = \"paper\"\n", Some(Preset::Default)).unwrap_err();
        assert_eq!(
            err,
            ConfigError::BaseConflict {
                file: Preset::Paper,
                preset: Preset::Default
            }
        );
        let message = err.to_string();
        assert!(message.contains("base = \"paper\""), "{message}");
        assert!(message.contains("--preset default"), "{message}");
    }

    #[test]
    fn an_unknown_base_is_refused_naming_the_presets() {
        for text in ["base = \"papr\"\n", "base = 3\n"] {
            let err = Settings::from_toml_str(text).unwrap_err();
            assert!(
                matches!(&err, ConfigError::Invalid { key, .. } if key == BASE_KEY),
                "{err}"
            );
            assert!(err.to_string().contains("\"from-scratch\""), "{err}");
        }
    }

    #[test]
    fn an_error_in_a_layered_file_points_at_its_own_line() {
        let message = parse_error("base = \"paper\"\n\n[control]\ncontrol_hz = \"fifty\"\n");
        assert!(message.contains("line 4"), "{message}");
        assert!(message.contains("control_hz"), "{message}");
    }

    #[test]
    fn presets_differ_where_the_paper_differs() {
        let sut = Settings::paper();
        assert_ne!(sut, Settings::default());
        assert_eq!(sut.observation.mode, ObservationMode::Paper);
        assert_eq!(sut.reward.mode, RewardMode::Paper);
        assert!(!sut.sim.randomize);
        assert!(Settings::default().sim.randomize);
    }

    #[test]
    fn invalid_sim_value_names_its_dotted_key() {
        let err = Settings::from_toml_str(
            "[sim.finger]\ntau_m_ms = { nominal = -1.0, min = -1.0, max = 15.0 }\n",
        )
        .unwrap_err();
        assert!(err.to_string().contains("sim.finger.tau_m_ms"), "{err}");
    }

    #[test]
    fn empty_text_gives_the_default_settings() {
        assert_eq!(Settings::from_toml_str("").unwrap(), Settings::default());
    }

    #[test]
    fn partial_file_overrides_only_its_keys() {
        let sut = Settings::from_toml_str("[control]\ncontrol_hz = 100\n").unwrap();
        let mut expected = Settings::default();
        expected.control.control_hz = 100;
        assert_eq!(sut, expected);
    }

    #[test]
    fn settings_survive_a_round_trip_through_toml() {
        for sut in [
            Settings::default(),
            Settings::from_scratch(),
            Settings::paper(),
            Settings::plan_offset(),
        ] {
            let text = sut.to_toml_string().unwrap();
            assert_eq!(Settings::from_toml_str(&text).unwrap(), sut);
        }
    }

    #[test]
    fn unknown_top_level_key_is_rejected() {
        let message = parse_error("learning_rate = 0.1\n");
        assert!(message.contains("learning_rate"), "{message}");
    }

    #[test]
    fn unknown_top_level_section_is_rejected() {
        let message = parse_error("[controll]\ncontrol_hz = 50\n");
        assert!(message.contains("controll"), "{message}");
    }

    #[test]
    fn unknown_nested_key_is_rejected_in_every_section() {
        for section in [
            "control",
            "observation",
            "reward",
            "ipc",
            "sim",
            "sim.finger",
        ] {
            let message = parse_error(&format!("[{section}]\nbogus_key = 1\n"));
            assert!(message.contains("bogus_key"), "{section}: {message}");
        }
    }

    #[test]
    fn wrong_type_is_rejected_naming_the_key() {
        let message = parse_error("[control]\ncontrol_hz = \"fifty\"\n");
        assert!(message.contains("control_hz"), "{message}");
    }

    #[test]
    fn float_where_an_integer_is_expected_is_rejected() {
        let message = parse_error("[control]\nsample_rate_hz = 44100.5\n");
        assert!(message.contains("sample_rate_hz"), "{message}");
    }

    #[test]
    fn unknown_enum_value_is_rejected() {
        let message = parse_error("[observation]\nmode = \"full\"\n");
        assert!(message.contains("full"), "{message}");
    }

    #[test]
    fn out_of_range_value_names_key_value_and_range() {
        let err = Settings::from_toml_str("[control]\nvelocity_limit_rad_s = 9.5\n").unwrap_err();
        assert_eq!(
            err.to_string(),
            "`control.velocity_limit_rad_s` = 9.5 is out of range: allowed [0.01, 8]"
        );
    }

    #[test]
    fn out_of_range_value_in_each_section_names_its_dotted_key() {
        let cases = [
            ("[control]\ncontrol_hz = 0\n", "control.control_hz"),
            (
                "[observation]\nlookahead_steps = 99\n",
                "observation.lookahead_steps",
            ),
            ("[reward]\nw_hit = -1.0\n", "reward.w_hit"),
            (
                "[ipc]\ntransitions_buffer_len = 0\n",
                "ipc.transitions_buffer_len",
            ),
        ];
        for (text, key) in cases {
            match Settings::from_toml_str(text) {
                Err(ConfigError::OutOfRange { key: got, .. }) => assert_eq!(got, key),
                other => panic!("{key}: expected OutOfRange, got {other:?}"),
            }
        }
    }

    #[test]
    fn non_finite_values_are_rejected() {
        for text in [
            "[control]\nepisode_duration_s = nan\n",
            "[reward]\nw_amp = inf\n",
            "[reward]\ntiming_scale_s = -inf\n",
        ] {
            assert!(
                matches!(
                    Settings::from_toml_str(text),
                    Err(ConfigError::OutOfRange { .. })
                ),
                "{text}"
            );
        }
    }

    #[test]
    fn cross_field_violation_is_rejected_naming_both_keys() {
        let err = Settings::from_toml_str("[control]\nangle_min_rad = 0.5\nangle_max_rad = 0.4\n")
            .unwrap_err();
        let message = err.to_string();
        assert!(matches!(err, ConfigError::Inconsistent(_)), "{message}");
        assert!(message.contains("control.angle_min_rad"), "{message}");
        assert!(message.contains("control.angle_max_rad"), "{message}");
    }

    #[test]
    fn transitions_buffer_smaller_than_an_episode_is_rejected() {
        let err = Settings::from_toml_str("[ipc]\ntransitions_buffer_len = 10\n").unwrap_err();
        assert!(matches!(err, ConfigError::Inconsistent(_)), "{err}");
        assert!(
            err.to_string().contains("ipc.transitions_buffer_len"),
            "{err}"
        );
    }

    #[test]
    fn unreadable_file_error_names_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("missing.toml");
        let err = Settings::load(&path).unwrap_err();
        assert!(matches!(err, ConfigError::Read { .. }), "{err}");
        assert!(err.to_string().contains("missing.toml"), "{err}");
    }

    #[test]
    fn invalid_file_error_names_the_file_and_the_key() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.toml");
        std::fs::write(&path, "[control]\ncontrol_hz = 0\n").unwrap();
        let message = Settings::load(&path).unwrap_err().to_string();
        assert!(message.contains("bad.toml"), "{message}");
        assert!(message.contains("control.control_hz"), "{message}");
    }

    /// A value for one field: usually kept (None), else NaN, anything, or a plausible number.
    fn maybe_float() -> impl Strategy<Value = Option<f64>> {
        prop::option::weighted(
            0.08,
            prop_oneof![Just(f64::NAN), any::<f64>(), -60.0f64..2.0, 0.0f64..4.0],
        )
    }

    fn maybe_count() -> impl Strategy<Value = Option<u32>> {
        prop::option::weighted(
            0.08,
            prop_oneof![Just(0u32), any::<u32>(), 0u32..100, 0u32..100_000],
        )
    }

    /// The default settings with a few fields replaced, so that some stay valid.
    fn perturbed_settings() -> impl Strategy<Value = Settings> {
        (
            prop::array::uniform9(maybe_float()),
            prop::array::uniform8(maybe_float()),
            prop::array::uniform7(maybe_count()),
        )
            .prop_map(|(control_f, reward_f, counts)| {
                let mut s = Settings::default();
                let c = &mut s.control;
                let r = &mut s.reward;
                let floats = [
                    &mut c.episode_duration_s,
                    &mut c.angle_min_rad,
                    &mut c.angle_max_rad,
                    &mut c.velocity_limit_rad_s,
                    &mut c.rest_angle_rad,
                    &mut c.settle_time_s,
                    &mut c.settle_quiet_dbfs,
                    &mut c.settle_still_rad_s,
                    &mut c.reset_timeout_s,
                    &mut r.w_amp,
                    &mut r.w_onset,
                    &mut r.w_timing,
                    &mut r.w_hit,
                    &mut r.amp_scale_db,
                    &mut r.timing_scale_s,
                    &mut r.onset_miss_penalty_s,
                    &mut r.hit_threshold_dbfs,
                ];
                for (field, value) in floats
                    .into_iter()
                    .zip(control_f.into_iter().chain(reward_f))
                {
                    if let Some(value) = value {
                        *field = value;
                    }
                }
                let integers = [
                    &mut c.control_hz,
                    &mut c.sample_rate_hz,
                    &mut c.hand_link_timeout_ms,
                    &mut s.observation.lookahead_steps,
                    &mut s.ipc.transitions_buffer_len,
                    &mut s.ipc.heartbeat_period_ms,
                    &mut s.ipc.peer_timeout_ms,
                ];
                for (field, value) in integers.into_iter().zip(counts) {
                    if let Some(value) = value {
                        *field = value;
                    }
                }
                s
            })
    }

    proptest! {
        #[test]
        fn validation_never_panics_and_accepted_settings_keep_their_invariants(
            sut in perturbed_settings()
        ) {
            if sut.validate().is_ok() {
                let c = &sut.control;
                prop_assert!(c.steps_per_episode() >= 1);
                prop_assert_eq!(c.samples_per_step() * c.control_hz, c.sample_rate_hz);
                prop_assert!(c.angle_min_rad <= c.rest_angle_rad);
                prop_assert!(c.rest_angle_rad <= c.angle_max_rad);
                prop_assert!(c.max_step_change_rad() > 0.0);
                prop_assert!(sut.ipc.transitions_buffer_len >= c.steps_per_episode());
            }
        }
    }

    #[test]
    fn valid_file_loads() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("paper.toml");
        std::fs::write(&path, PAPER_TOML).unwrap();
        assert_eq!(Settings::load(&path).unwrap(), Settings::paper());
    }
}
