//! A recorded human reference tap, loaded and precomputed for the rewards.
//!
//! Two separate steps:
//!
//! - **Loading** (file I/O): [`crate::wav::load_wav`] reads the WAV as mono 44.1 kHz samples.
//! - **Precompute** (pure): [`ReferenceTap::from_samples`] fits the clip to the episode length
//!   and computes what the rewards need: per-step target levels, the onset envelope (per frame
//!   and per step), onsets, beats and peak level. A longer clip is trimmed only where the cut
//!   holds no beat; [`ReferenceTap::fit`] says what was cut. Failures are [`TapError`]s.
//!
//! [`ReferenceTap::load`] chains both; its failures are [`ReferenceError`]s naming the file.

use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::features::{
    ClipAnalyzer, ClipFeatures, FeatureError, HOP_LENGTH, SAMPLE_RATE_HZ, window_rms_dbfs,
};
use crate::wav::{LoadNote, MIN_CLIP_SAMPLES, WavError, load_wav};

/// A WAV file that cannot serve as a reference. Each message names the file.
#[derive(Debug, Error)]
pub enum ReferenceError {
    /// The file cannot be read as a clip.
    #[error(transparent)]
    Wav(#[from] WavError),
    /// The clip loaded but cannot be precomputed for the given episode.
    #[error("`{path}` cannot serve as the reference tap", path = path.display())]
    Tap {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: TapError,
    },
}

/// Reference samples that cannot be precomputed for an episode. `Copy`, no heap payload.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum TapError {
    /// 44.1 kHz divided by the control rate is not a whole number of samples per step.
    #[error("control rate {control_hz} Hz does not split 44100 Hz into whole samples per step")]
    ControlRate {
        /// The rejected control rate (Hz).
        control_hz: u32,
    },
    /// The episode duration is not a positive whole number of control steps.
    #[error("episode duration {duration_s} s is not a positive whole number of control steps")]
    Duration {
        /// The rejected duration (s).
        duration_s: f64,
    },
    /// Fewer samples than one control step or one STFT frame.
    #[error("{len_samples} samples is too short: at least {min_samples} needed")]
    TooShort {
        /// Samples given.
        len_samples: usize,
        /// The minimum: the larger of one control step and [`MIN_CLIP_SAMPLES`].
        min_samples: usize,
    },
    /// The clip is longer than the episode and a beat lies in the part that would be cut.
    #[error(
        "a beat at {beat_s:.3} s lies past the {episode_s:.3} s episode: cut the clip so that \
         its taps fall inside the episode"
    )]
    BeatPastEpisode {
        /// Time of the first beat past the episode's end (s from the clip's start).
        beat_s: f64,
        /// The episode's duration (s).
        episode_s: f64,
    },
    /// The feature analysis rejected the samples (a sample is not finite).
    #[error("feature analysis failed")]
    Features(#[from] FeatureError),
}

/// How the reference clip was fitted to the episode length.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LengthFit {
    /// The clip was exactly the episode length.
    Exact,
    /// The clip was longer; its tail was dropped.
    Trimmed {
        /// Samples dropped from the end.
        dropped_samples: usize,
    },
    /// The clip was shorter; zeros were appended.
    Padded {
        /// Zeros appended at the end.
        added_samples: usize,
    },
}

/// A reference tap at 44.1 kHz, fitted to one episode and precomputed for the rewards.
///
/// Step `k` of the episode covers samples `[k * spp, (k + 1) * spp)`, `spp = 44100 / control_hz`.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceTap {
    control_hz: u32,
    samples_per_step: usize,
    samples: Vec<f32>,
    fit: LengthFit,
    features: ClipFeatures,
    step_level_dbfs: Vec<f32>,
    step_onset_env: Vec<f64>,
}

impl ReferenceTap {
    /// Fits `samples` (mono, 44.1 kHz) to `duration_s * control_hz` steps, trimming the tail or
    /// padding with zeros at the end ([`Self::fit`] says which), and precomputes the features.
    /// A tail is trimmed only if it holds no beat of the whole clip (else
    /// [`TapError::BeatPastEpisode`]): the episode would imitate silence where the tap was.
    pub fn from_samples(
        samples: &[f32],
        control_hz: u32,
        duration_s: f64,
    ) -> Result<Self, TapError> {
        if control_hz == 0 || !SAMPLE_RATE_HZ.is_multiple_of(control_hz) {
            return Err(TapError::ControlRate { control_hz });
        }
        let samples_per_step = (SAMPLE_RATE_HZ / control_hz) as usize;
        let steps = duration_s * f64::from(control_hz);
        let n_steps = steps.round();
        if !steps.is_finite() || n_steps < 1.0 || (steps - n_steps).abs() > 1e-9 * n_steps {
            return Err(TapError::Duration { duration_s });
        }
        let min_samples = samples_per_step.max(MIN_CLIP_SAMPLES);
        if samples.len() < min_samples {
            return Err(TapError::TooShort {
                len_samples: samples.len(),
                min_samples,
            });
        }
        let episode_len = n_steps as usize * samples_per_step;
        let fit = match samples.len().cmp(&episode_len) {
            std::cmp::Ordering::Equal => LengthFit::Exact,
            std::cmp::Ordering::Greater => LengthFit::Trimmed {
                dropped_samples: samples.len() - episode_len,
            },
            std::cmp::Ordering::Less => LengthFit::Padded {
                added_samples: episode_len - samples.len(),
            },
        };
        if let LengthFit::Trimmed { .. } = fit {
            check_no_beat_past(samples, episode_len)?;
        }
        let mut fitted = samples[..samples.len().min(episode_len)].to_vec();
        fitted.resize(episode_len, 0.0);
        let features = ClipAnalyzer::new(SAMPLE_RATE_HZ, episode_len)?.analyze(&fitted)?;
        let step_level_dbfs = fitted
            .chunks_exact(samples_per_step)
            .map(window_rms_dbfs)
            .collect();
        let step_onset_env =
            per_step_envelope(&features.onset_env, samples_per_step, n_steps as usize);
        Ok(Self {
            control_hz,
            samples_per_step,
            samples: fitted,
            fit,
            features,
            step_level_dbfs,
            step_onset_env,
        })
    }

    /// Loads `path` with [`load_wav`] and precomputes it; also returns the load notes.
    pub fn load(
        path: &Path,
        control_hz: u32,
        duration_s: f64,
    ) -> Result<(Self, Vec<LoadNote>), ReferenceError> {
        let clip = load_wav(path)?;
        let tap = Self::from_samples(&clip.samples, control_hz, duration_s).map_err(|source| {
            ReferenceError::Tap {
                path: path.to_owned(),
                source,
            }
        })?;
        Ok((tap, clip.notes))
    }

    /// Control rate the steps were cut for (Hz).
    pub fn control_hz(&self) -> u32 {
        self.control_hz
    }

    /// Samples per control step (`44100 / control_hz`).
    pub fn samples_per_step(&self) -> usize {
        self.samples_per_step
    }

    /// Number of control steps in the episode.
    pub fn n_steps(&self) -> usize {
        self.step_level_dbfs.len()
    }

    /// The fitted samples (mono, 44.1 kHz, exactly `n_steps * samples_per_step`).
    pub fn samples(&self) -> &[f32] {
        &self.samples
    }

    /// How the clip was fitted to the episode length.
    pub fn fit(&self) -> LengthFit {
        self.fit
    }

    /// All clip features of the fitted reference (envelope, onsets, beats, RMS, peak).
    pub fn features(&self) -> &ClipFeatures {
        &self.features
    }

    /// Target RMS level of each step's window (dBFS, floored at -100), by
    /// [`window_rms_dbfs`]: the reference side of the amplitude reward.
    pub fn step_level_dbfs(&self) -> &[f32] {
        &self.step_level_dbfs
    }

    /// The onset envelope per frame (librosa's `onset_strength`, `1 + len / 512` values).
    pub fn onset_env(&self) -> &[f64] {
        &self.features.onset_env
    }

    /// The onset envelope resampled to one value per step, for observation lookahead: the
    /// maximum over the frames centred inside the step's window (so no peak is lost), or the
    /// frame nearest the window's centre when none is (control faster than 86 Hz).
    pub fn step_onset_env(&self) -> &[f64] {
        &self.step_onset_env
    }

    /// librosa's onset frames (spurious ones included).
    pub fn onset_frames(&self) -> &[usize] {
        &self.features.onset_frames
    }

    /// librosa's onset times (s).
    pub fn onset_times_s(&self) -> &[f64] {
        &self.features.onset_times_s
    }

    /// The beats (real taps) among the onsets, in seconds.
    pub fn beat_times_s(&self) -> &[f64] {
        &self.features.beat_times_s
    }

    /// The beat count the generated sound must reproduce.
    pub fn beat_count(&self) -> usize {
        self.features.beat_count()
    }

    /// Peak sample level (dBFS).
    pub fn peak_dbfs(&self) -> f64 {
        self.features.peak_dbfs
    }
}

/// Refuses a clip longer than `episode_len` samples whose beats (counted over the whole clip)
/// include one at or past the episode's end.
fn check_no_beat_past(samples: &[f32], episode_len: usize) -> Result<(), TapError> {
    let episode_s = episode_len as f64 / f64::from(SAMPLE_RATE_HZ);
    let whole = ClipAnalyzer::new(SAMPLE_RATE_HZ, samples.len())?.analyze(samples)?;
    match whole.beat_times_s.iter().find(|&&t| t >= episode_s) {
        Some(&beat_s) => Err(TapError::BeatPastEpisode { beat_s, episode_s }),
        None => Ok(()),
    }
}

/// One envelope value per step: max over frames centred in the step, else the nearest frame.
fn per_step_envelope(env: &[f64], samples_per_step: usize, n_steps: usize) -> Vec<f64> {
    let n_frames = env.len();
    (0..n_steps)
        .map(|k| {
            let start = (k * samples_per_step).div_ceil(HOP_LENGTH).min(n_frames);
            let end = ((k + 1) * samples_per_step)
                .div_ceil(HOP_LENGTH)
                .min(n_frames);
            if start < end {
                env[start..end]
                    .iter()
                    .copied()
                    .fold(f64::NEG_INFINITY, f64::max)
            } else {
                let centre = (k as f64 + 0.5) * samples_per_step as f64 / HOP_LENGTH as f64;
                env[(centre.round() as usize).min(n_frames - 1)]
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tap_clip(len: usize) -> Vec<f32> {
        let mut clip = vec![0.0_f32; len];
        for (n, s) in clip.iter_mut().enumerate() {
            *s = 1e-3 * ((n * 7919 % 1000) as f32 / 500.0 - 1.0);
        }
        for (n, s) in clip[13_000..17_000].iter_mut().enumerate() {
            let t = n as f32 / 44_100.0;
            *s += 0.6 * (-t / 0.01).exp() * (2.0 * std::f32::consts::PI * 400.0 * t).sin();
        }
        clip
    }

    #[test]
    fn exact_episode_length_precomputes_every_step() {
        let clip = tap_clip(44_100);
        let sut = ReferenceTap::from_samples(&clip, 50, 1.0).unwrap();
        assert_eq!(sut.fit(), LengthFit::Exact);
        assert_eq!(
            (sut.control_hz(), sut.samples_per_step(), sut.n_steps()),
            (50, 882, 50)
        );
        assert_eq!(sut.samples(), clip.as_slice());
        assert_eq!(sut.onset_env().len(), 87);
        assert_eq!(sut.step_onset_env().len(), 50);
        assert_eq!(sut.beat_count(), 1);
        assert_eq!(sut.onset_times_s(), sut.features().onset_times_s.as_slice());
        assert!((sut.beat_times_s()[0] - 13_000.0 / 44_100.0).abs() < 0.03);
        // The tap starts at sample 13000: inside step 14 ([12348, 13230)).
        assert_eq!(
            sut.step_level_dbfs()[14],
            window_rms_dbfs(&clip[12_348..13_230])
        );
        let loudest =
            (0..50).max_by(|&a, &b| sut.step_level_dbfs()[a].total_cmp(&sut.step_level_dbfs()[b]));
        assert_eq!(loudest, Some(14));
        assert!((sut.peak_dbfs() - crate::features::rms::peak_dbfs(&clip)).abs() < 1e-12);
    }

    #[test]
    fn longer_clip_is_trimmed_and_shorter_one_padded_with_zeros() {
        let clip = tap_clip(50_000);
        let trimmed = ReferenceTap::from_samples(&clip, 50, 1.0).unwrap();
        assert_eq!(
            trimmed.fit(),
            LengthFit::Trimmed {
                dropped_samples: 5_900
            }
        );
        assert_eq!(trimmed.samples(), &clip[..44_100]);
        let padded = ReferenceTap::from_samples(&clip[..40_000], 50, 1.0).unwrap();
        assert_eq!(
            padded.fit(),
            LengthFit::Padded {
                added_samples: 4_100
            }
        );
        assert_eq!(padded.samples().len(), 44_100);
        assert!(padded.samples()[40_000..].iter().all(|&s| s == 0.0));
        assert_eq!(padded.step_level_dbfs()[49], -100.0);
    }

    #[test]
    fn a_long_clip_whose_tap_comes_after_the_episode_is_refused() {
        let mut clip = vec![0.0_f32; 10 * 44_100];
        let tap = tap_clip(44_100);
        clip[..44_100].copy_from_slice(&tap);
        assert!(ReferenceTap::from_samples(&clip, 50, 1.0).is_ok());
        // The same tap 5 s in: the episode's second would hold only silence.
        let mut late = vec![0.0_f32; 10 * 44_100];
        late[5 * 44_100..6 * 44_100].copy_from_slice(&tap);
        let err = ReferenceTap::from_samples(&late, 50, 1.0).unwrap_err();
        let TapError::BeatPastEpisode { beat_s, episode_s } = err else {
            panic!("{err:?}");
        };
        assert_eq!(episode_s, 1.0);
        assert!((beat_s - 5.3).abs() < 0.03, "{beat_s}");
        assert!(
            err.to_string().contains("past the 1.000 s episode"),
            "{err}"
        );
    }

    #[test]
    fn control_rate_that_does_not_divide_44100_is_an_error() {
        let clip = tap_clip(44_100);
        assert_eq!(
            ReferenceTap::from_samples(&clip, 48, 1.0),
            Err(TapError::ControlRate { control_hz: 48 })
        );
        assert!(ReferenceTap::from_samples(&clip, 0, 1.0).is_err());
    }

    #[test]
    fn duration_that_is_not_whole_steps_is_an_error() {
        let clip = tap_clip(44_100);
        for duration_s in [1.005, 0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(
                matches!(
                    ReferenceTap::from_samples(&clip, 50, duration_s),
                    Err(TapError::Duration { .. })
                ),
                "{duration_s}"
            );
        }
        assert!(ReferenceTap::from_samples(&clip, 50, 0.5).is_ok());
    }

    #[test]
    fn clip_shorter_than_a_step_or_a_frame_is_too_short() {
        assert_eq!(
            ReferenceTap::from_samples(&[0.0; 2_047], 50, 1.0),
            Err(TapError::TooShort {
                len_samples: 2_047,
                min_samples: 2_048
            })
        );
        // At 10 Hz one step is 4410 samples, more than one frame.
        assert_eq!(
            ReferenceTap::from_samples(&[0.0; 4_000], 10, 1.0),
            Err(TapError::TooShort {
                len_samples: 4_000,
                min_samples: 4_410
            })
        );
    }

    #[test]
    fn non_finite_sample_is_a_features_error() {
        let mut clip = tap_clip(44_100);
        clip[77] = f32::INFINITY;
        assert_eq!(
            ReferenceTap::from_samples(&clip, 50, 1.0),
            Err(TapError::Features(FeatureError::NonFinite { index: 77 }))
        );
    }

    #[test]
    fn load_wraps_a_tap_error_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ref.wav");
        crate::wav::write_mono_i16(&path, &[0.0; 44_100], 44_100).unwrap();
        let Err(err) = ReferenceTap::load(&path, 13, 1.0) else {
            panic!("13 Hz accepted");
        };
        assert!(matches!(
            err,
            ReferenceError::Tap {
                source: TapError::ControlRate { control_hz: 13 },
                ..
            }
        ));
        assert!(err.to_string().contains("ref.wav"), "{err}");
        let (tap, notes) = ReferenceTap::load(&path, 50, 1.0).unwrap();
        assert!(notes.is_empty());
        assert_eq!(tap.beat_count(), 0);
    }

    #[test]
    fn per_step_envelope_keeps_the_peak_or_takes_the_nearest_frame() {
        let env = [0.0, 1.0, 5.0, 2.0, 0.0, 0.0];
        // 882-sample steps: step 0 holds frame centres 0 and 512, step 1 holds 1024 and 1536.
        assert_eq!(per_step_envelope(&env, 882, 3), vec![1.0, 5.0, 0.0]);
        // 441-sample steps: step 1 ([441, 882)) holds centre 512; step 2 ([882, 1323)) holds
        // 1024; step 3 ([1323, 1764)) holds 1536; step 4 ([1764, 2205)) holds 2048 ...
        // and step 0 holds centre 0.
        assert_eq!(per_step_envelope(&env, 441, 4), vec![0.0, 1.0, 5.0, 2.0]);
        // 300-sample steps: step 2 ([600, 900)) holds no centre; its centre 750 is nearest to
        // frame 1 (512): 750 / 512 = 1.46 rounds to 1.
        assert_eq!(per_step_envelope(&env, 300, 3), vec![0.0, 1.0, 1.0]);
    }
}
