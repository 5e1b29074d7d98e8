//! The loop's configuration from the settings tree: [`LoopConfig::from_settings`] and
//! [`ReferenceTracks::from_reference`], with [`SettingsError`].
//!
//! | `LoopConfig` field | from |
//! | --- | --- |
//! | `period_ns`, `n_steps` | `control.control_hz`, `control.episode_duration_s` |
//! | `safety` | `control.angle_min_rad`, `angle_max_rad`, `velocity_limit_rad_s`, `rest_angle_rad` |
//! | `watchdog` | `control.hand_link_timeout_ms` ([`WatchdogLimits::derived`]) |
//! | `reset` | `control.settle_still_rad_s`, `settle_quiet_dbfs`, `settle_time_s`, `reset_timeout_s` (each phase), and [`REST_ANGLE_TOLERANCE_RAD`] |
//! | `jitter_tolerance_samples` | `control.audio_jitter_tolerance_ms` at `control.sample_rate_hz` |
//! | `observation` | `observation.mode`, `observation.lookahead_steps` |
//! | `action_meaning` | `control.action_mode` |
//! | `reference` | the reference tap's per-step level and onset envelope (its strokes and plan are added by the session) |
//! | `clip_margin_ns`, `tail_timeout_ns` | fixed: no margin (scoring uses the episode's windows), [`TAIL_TIMEOUT_NS`] |
//!
//! The run's identity (`run_id`), the sampling seed and whether actions are sampled or the
//! mean come from the command, not the settings.

use shared::config::Settings;
use shared::policy::ActionMode;
use shared::reference::ReferenceTap;
use thiserror::Error;

use super::{LoopConfig, ReferenceTracks, ResetSpec};
use crate::safety::{SafetyLimits, WatchdogLimits};
use crate::score::aim::ReferenceAim;
use crate::script::ScriptedTap;

/// A still finger lies this close to the rest angle (rad): the sensor's noise and the position
/// controller's deadband stay well inside it.
pub const REST_ANGLE_TOLERANCE_RAD: f32 = 0.02;

/// Longest wait after the last step for its window to arrive (ns): more than the 5-30 ms input
/// latency of USB recorders plus one audio block.
pub const TAIL_TIMEOUT_NS: u64 = 200_000_000;

const NS_PER_S: f64 = 1e9;

/// Settings and reference that do not fit together.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum SettingsError {
    /// The reference was cut for another episode than the settings describe.
    #[error(
        "the reference was cut into {reference_steps} steps at {reference_hz} Hz, but the \
         settings run {n_steps} steps at {control_hz} Hz"
    )]
    Reference {
        /// Steps of the reference.
        reference_steps: usize,
        /// Control rate the reference was cut for (Hz).
        reference_hz: u32,
        /// Steps per episode of the settings.
        n_steps: u32,
        /// Control rate of the settings (Hz).
        control_hz: u32,
    },
}

impl ReferenceTracks {
    /// The reference's per-step level (dBFS) and onset envelope, for the extended observation;
    /// no strokes yet (see [`ReferenceTracks::with_strokes`]).
    pub fn from_reference(reference: &ReferenceTap) -> Self {
        Self {
            amp_dbfs: reference.step_level_dbfs().to_vec(),
            onset: reference
                .step_onset_env()
                .iter()
                .map(|&v| v as f32)
                .collect(),
            attacks_s: Vec::new(),
            attack_levels_dbfs: Vec::new(),
            plan: None,
        }
    }

    /// The tracks with `plan`, which a `plan_offset` action is added to.
    #[must_use]
    pub fn with_plan(self, plan: Option<ScriptedTap>) -> Self {
        Self { plan, ..self }
    }

    /// The tracks with the reference's strokes as the scoring aims them: `aim`'s attack targets
    /// and stroke levels.
    #[must_use]
    pub fn with_strokes(self, aim: &ReferenceAim) -> Self {
        Self {
            attacks_s: aim.attack_targets_s().map(|t| t as f32).collect(),
            attack_levels_dbfs: aim.strokes().iter().map(|s| s.peak_dbfs as f32).collect(),
            ..self
        }
    }
}

impl LoopConfig {
    /// The loop's configuration for validated `settings` and a `reference` cut for them (see
    /// the module table), for run `run_id`, sampling with `seed` in `action_mode`.
    pub fn from_settings(
        settings: &Settings,
        reference: &ReferenceTap,
        run_id: u64,
        seed: u64,
        action_mode: ActionMode,
    ) -> Result<Self, SettingsError> {
        let control = &settings.control;
        let n_steps = control.steps_per_episode();
        if reference.n_steps() != n_steps as usize || reference.control_hz() != control.control_hz {
            return Err(SettingsError::Reference {
                reference_steps: reference.n_steps(),
                reference_hz: reference.control_hz(),
                n_steps,
                control_hz: control.control_hz,
            });
        }
        let period_ns = (NS_PER_S / f64::from(control.control_hz)).round() as u64;
        let seconds_ns = |s: f64| (s * NS_PER_S).round() as u64;
        let reset_timeout_ns = seconds_ns(control.reset_timeout_s);
        Ok(Self {
            run_id,
            period_ns,
            n_steps,
            safety: SafetyLimits {
                angle_min_rad: control.angle_min_rad as f32,
                angle_max_rad: control.angle_max_rad as f32,
                velocity_limit_rad_s: control.velocity_limit_rad_s as f32,
                period_s: control.period_s() as f32,
                rest_angle_rad: control.rest_angle_rad as f32,
            },
            watchdog: WatchdogLimits::derived(
                u64::from(control.hand_link_timeout_ms) * 1_000_000,
                n_steps,
            ),
            reset: ResetSpec {
                still_velocity_rad_s: control.settle_still_rad_s as f32,
                still_angle_tol_rad: REST_ANGLE_TOLERANCE_RAD,
                quiet_level_dbfs: control.settle_quiet_dbfs as f32,
                settle_ns: seconds_ns(control.settle_time_s),
                still_timeout_ns: reset_timeout_ns,
                quiet_timeout_ns: reset_timeout_ns,
            },
            clip_margin_ns: 0,
            jitter_tolerance_samples: control.audio_jitter_tolerance_samples(),
            tail_timeout_ns: TAIL_TIMEOUT_NS,
            observation: settings.observation.layout(),
            angle_source: settings.observation.angle_source,
            action_mode,
            noise_hold_steps: settings.ppo.noise_hold_steps,
            action_meaning: control.action_mode,
            seed,
            rig_seed: None,
            end_terms_at: settings.reward.end_terms_at,
            reference: ReferenceTracks::from_reference(reference),
        })
    }

    /// The configuration with the simulated rig's seed recorded in every episode summary.
    #[must_use]
    pub fn with_rig_seed(self, rig_seed: Option<u64>) -> Self {
        Self { rig_seed, ..self }
    }
}

#[cfg(test)]
mod tests {
    use shared::config::ActionMode as ActionMeaning;
    use shared::obs::ObservationLayout;

    use super::*;

    fn reference(control_hz: u32) -> ReferenceTap {
        let mut samples = vec![0.0f32; 44_100];
        samples[11_025..12_000].fill(0.3);
        ReferenceTap::from_samples(&samples, control_hz, 1.0).unwrap()
    }

    #[test]
    fn the_default_settings_map_to_the_papers_loop() {
        let sut = LoopConfig::from_settings(
            &Settings::default(),
            &reference(50),
            7,
            3,
            ActionMode::Stochastic,
        )
        .unwrap();
        assert_eq!((sut.period_ns, sut.n_steps), (20_000_000, 50));
        assert_eq!(sut.safety, SafetyLimits::paper(0.02));
        assert_eq!(sut.watchdog, WatchdogLimits::derived(100_000_000, 50));
        assert_eq!(
            sut.reset,
            ResetSpec {
                still_velocity_rad_s: 0.05,
                still_angle_tol_rad: REST_ANGLE_TOLERANCE_RAD,
                quiet_level_dbfs: -45.0,
                settle_ns: 200_000_000,
                still_timeout_ns: 3_000_000_000,
                quiet_timeout_ns: 3_000_000_000,
            }
        );
        assert_eq!(sut.jitter_tolerance_samples, 44);
        assert_eq!(sut.observation, ObservationLayout::extended(5));
        assert_eq!(sut.action_meaning, ActionMeaning::PadRelative);
        assert_eq!((sut.run_id, sut.seed), (7, 3));
        assert_eq!(sut.reference.amp_dbfs.len(), 50);
        assert_eq!(sut.reference.onset.len(), 50);
    }

    #[test]
    fn the_reference_tracks_are_the_taps_per_step_values() {
        let tap = reference(50);
        let sut = ReferenceTracks::from_reference(&tap);
        assert_eq!(sut.amp_dbfs, tap.step_level_dbfs());
        assert!(sut.amp_dbfs[12] > -20.0 && sut.amp_dbfs[40] == -100.0);
        assert!(
            sut.onset
                .iter()
                .zip(tap.step_onset_env())
                .all(|(a, b)| *a == *b as f32)
        );
    }

    #[test]
    fn paper_settings_give_the_paper_observation_and_rates() {
        let mut settings = Settings::paper();
        settings.control.action_mode = ActionMeaning::Delta;
        settings.control.velocity_limit_rad_s = 4.0;
        let sut =
            LoopConfig::from_settings(&settings, &reference(50), 0, 0, ActionMode::Deterministic)
                .unwrap();
        assert_eq!(sut.observation.dim(), ObservationLayout::paper().dim());
        assert_eq!(sut.observation.mode, ObservationLayout::paper().mode);
        assert_eq!(sut.action_meaning, ActionMeaning::Delta);
        assert_eq!(sut.action_mode, ActionMode::Deterministic);
        assert_eq!(sut.safety.velocity_limit_rad_s, 4.0);
    }

    #[test]
    fn a_reference_cut_for_another_rate_is_refused() {
        let err = LoopConfig::from_settings(
            &Settings::default(),
            &reference(100),
            0,
            0,
            ActionMode::Stochastic,
        )
        .unwrap_err();
        assert_eq!(
            err,
            SettingsError::Reference {
                reference_steps: 100,
                reference_hz: 100,
                n_steps: 50,
                control_hz: 50
            }
        );
        assert!(err.to_string().contains("100 steps at 100 Hz"), "{err}");
    }
}
