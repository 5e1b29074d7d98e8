//! The loop's scoring hooks implemented with `shared`: [`AmplitudeScorer`] (the step level and
//! eq. 1, a [`StepScorer`](crate::control::scoring::StepScorer)) and [`ModeScorer`] (eq. 2-4,
//! eq. 5 and the episode metrics, an [`EpisodeScorer`](crate::control::scoring::EpisodeScorer):
//! the [`SoundtapScorer`] or the [`PaperScorer`], as `reward.mode` says), both built against one
//! [`ReferenceTap`] by [`tap_scorers`].
//!
//! - [`amplitude`]: the step level (`shared::features::window_rms_dbfs`) and eq. 1 against the
//!   reference's per-step level (dBFS RMS in soundtap mode, `100 mean|x|` in paper mode).
//! - [`clip`]: what both episode scorers share, [`clip::ClipScoring`]: the whole-clip analysis
//!   at the episode end (`shared::features::ClipAnalyzer`: onset envelope, onsets, beats, peak),
//!   DTW against the reference envelope, the metrics of the episode summary and the end terms of
//!   `shared::reward::RewardFunction` from what the mode compares.
//! - [`soundtap`]: eq. 2 on the DTW, eq. 3 on the beats' attacks against the reference's aimed
//!   ones.
//! - [`paper`]: eq. 2-3 on the clips after the paper code's preprocessing (samples under the
//!   threshold zeroed, clips and envelopes max-normalised).
//! - [`mode`]: [`ModeScorer`], the scorer `reward.mode` picks.
//! - [`attack`]: each beat's attack timed to the sample, and its level.
//! - [`aim`]: where inside its onset frame each reference beat's attack is best matched.
//! - [`dropout`]: recorder dropouts (runs of digital zeros inside the clip).
//!
//! # Allocation
//! Everything is sized in [`tap_scorers`]: scoring a step and scoring an episode clip up to the
//! reference's length plus one step allocate nothing.

pub mod aim;
pub mod amplitude;
pub mod attack;
pub mod clip;
pub mod dropout;
pub mod mode;
pub mod paper;
pub mod soundtap;

use shared::config::RewardSettings;
use shared::features::{FeatureError, SAMPLE_RATE_HZ};
use shared::msg::SuccessCriterion;
use shared::reference::ReferenceTap;
use thiserror::Error;

pub use amplitude::AmplitudeScorer;
pub use mode::ModeScorer;
pub use paper::PaperScorer;
pub use soundtap::SoundtapScorer;

/// Scorers that cannot be built for this reference and audio source.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum ScorerError {
    /// The audio source delivers another rate than the reference's 44.1 kHz.
    #[error("the audio source delivers {audio_hz} Hz but the reference is at {reference_hz} Hz")]
    SampleRate {
        /// The audio source's rate (Hz).
        audio_hz: u32,
        /// The reference's rate (Hz).
        reference_hz: u32,
    },
    /// The reference was cut for another episode length than the loop runs.
    #[error("the reference has {reference_steps} steps but an episode has {episode_steps}")]
    Steps {
        /// Steps the reference was cut into.
        reference_steps: usize,
        /// Steps of the loop's episode.
        episode_steps: usize,
    },
    /// The feature analysis rejected the reference.
    #[error("the reference cannot be analysed")]
    Features(#[from] FeatureError),
}

/// Both scorers for episodes of `n_steps` against `reference`, heard by an audio source at
/// `audio_hz`, scored as `settings` say, with eq. 3 aimed inside `criterion`'s bounds.
pub fn tap_scorers(
    settings: &RewardSettings,
    criterion: &SuccessCriterion,
    reference: &ReferenceTap,
    audio_hz: u32,
    n_steps: usize,
) -> Result<(AmplitudeScorer, ModeScorer), ScorerError> {
    if audio_hz != SAMPLE_RATE_HZ {
        return Err(ScorerError::SampleRate {
            audio_hz,
            reference_hz: SAMPLE_RATE_HZ,
        });
    }
    if reference.n_steps() != n_steps {
        return Err(ScorerError::Steps {
            reference_steps: reference.n_steps(),
            episode_steps: n_steps,
        });
    }
    Ok((
        AmplitudeScorer::new(settings, reference),
        ModeScorer::new(settings, criterion, reference)?,
    ))
}

#[cfg(test)]
pub(crate) mod test_clips {
    //! Clips for the scorers' tests.

    use shared::reference::ReferenceTap;

    /// 1 s of faint noise with a decaying 400 Hz burst of peak `amplitude` at each of `at_s`.
    pub fn clip(amplitude: f32, at_s: &[f64]) -> Vec<f32> {
        let mut clip: Vec<f32> = (0..44_100)
            .map(|n| 1e-3 * (((n * 7919) % 17) as f32 / 8.0 - 1.0))
            .collect();
        for &t0 in at_s {
            let start = (t0 * 44_100.0) as usize;
            for (n, s) in clip[start..].iter_mut().take(4_000).enumerate() {
                let t = n as f32 / 44_100.0;
                *s +=
                    amplitude * (-t / 0.01).exp() * (2.0 * std::f32::consts::PI * 400.0 * t).sin();
            }
        }
        clip
    }

    /// The reference of the scorers' tests: a burst of 0.5 at 0.3 s, cut for 1 s episodes at 50 Hz.
    pub fn reference() -> ReferenceTap {
        ReferenceTap::from_samples(&clip(0.5, &[0.3]), 50, 1.0).unwrap()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reference() -> ReferenceTap {
        let mut samples = vec![0.0f32; 44_100];
        for (n, s) in samples.iter_mut().enumerate().skip(11_025).take(2_000) {
            *s = 0.5 * (-(n as f32 - 11_025.0) / 300.0).exp();
        }
        ReferenceTap::from_samples(&samples, 50, 1.0).unwrap()
    }

    #[test]
    fn scorers_are_built_for_a_matching_rate_and_length() {
        assert!(
            tap_scorers(
                &RewardSettings::default(),
                &SuccessCriterion::SOUNDTAP,
                &reference(),
                44_100,
                50
            )
            .is_ok()
        );
    }

    #[test]
    fn another_audio_rate_is_refused() {
        let err = tap_scorers(
            &RewardSettings::default(),
            &SuccessCriterion::SOUNDTAP,
            &reference(),
            48_000,
            50,
        )
        .unwrap_err();
        assert_eq!(
            err,
            ScorerError::SampleRate {
                audio_hz: 48_000,
                reference_hz: 44_100
            }
        );
    }

    #[test]
    fn another_episode_length_is_refused() {
        let err = tap_scorers(
            &RewardSettings::default(),
            &SuccessCriterion::SOUNDTAP,
            &reference(),
            44_100,
            100,
        )
        .unwrap_err();
        assert_eq!(
            err,
            ScorerError::Steps {
                reference_steps: 50,
                episode_steps: 100
            }
        );
    }
}
