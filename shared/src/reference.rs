//! A recorded human reference tap, loaded and precomputed for the rewards.
//!
//! Two separate steps:
//!
//! - **Loading** (file I/O): [`load_wav`] reads a WAV with hound (16, 24 or 32-bit integer PCM,
//!   or 32-bit float; any channel count) into a [`LoadedClip`] of mono samples at 44.1 kHz.
//!   Several channels are averaged and another sample rate is resampled with rubato; each is
//!   reported as a [`LoadNote`] so the user is told. Failures are [`ReferenceError`]s naming the
//!   file.
//! - **Precompute** (pure): [`ReferenceTap::from_samples`] fits the clip to the episode length
//!   and computes what the rewards need: per-step target levels, the onset envelope (per frame
//!   and per step), onsets, beats and peak level. Failures are [`TapError`]s.
//!
//! [`ReferenceTap::load`] chains both.
//!
//! Minimum length: a clip needs at least [`MIN_CLIP_SAMPLES`] = 2048 samples (46 ms, one full
//! STFT frame) and at least one control step.

use std::fmt;
use std::path::{Path, PathBuf};

use rubato::{
    Resampler, SincFixedIn, SincInterpolationParameters, SincInterpolationType, WindowFunction,
};
use thiserror::Error;

use crate::features::{
    ClipAnalyzer, ClipFeatures, FeatureError, HOP_LENGTH, MAX_SAMPLE_RATE_HZ, MIN_SAMPLE_RATE_HZ,
    N_FFT, SAMPLE_RATE_HZ, first_non_finite, window_rms_dbfs,
};

/// Shortest clip accepted (samples at 44.1 kHz): one full STFT frame.
pub const MIN_CLIP_SAMPLES: usize = N_FFT;

/// A WAV file that cannot serve as a reference. Each message names the file.
#[derive(Debug, Error)]
pub enum ReferenceError {
    /// The file is missing, unreadable, or not a valid WAV file.
    #[error("cannot read `{path}` as a WAV file", path = path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// hound's reason.
        #[source]
        source: hound::Error,
    },
    /// The WAV holds a sample format or rate soundtap does not read.
    #[error("`{path}` has an unsupported WAV format: {detail}", path = path.display())]
    Unsupported {
        /// The file.
        path: PathBuf,
        /// What is unsupported.
        detail: String,
    },
    /// The WAV holds no samples.
    #[error("`{path}` holds no samples", path = path.display())]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// The clip is shorter than [`MIN_CLIP_SAMPLES`].
    #[error(
        "`{path}` is too short: {len_samples} samples at 44100 Hz, at least {min_samples} needed",
        path = path.display()
    )]
    TooShort {
        /// The file.
        path: PathBuf,
        /// Its length after downmixing and resampling (samples at 44.1 kHz).
        len_samples: usize,
        /// The minimum.
        min_samples: usize,
    },
    /// A sample is NaN or infinite.
    #[error("`{path}` has a sample that is not finite at frame {index}", path = path.display())]
    NonFinite {
        /// The file.
        path: PathBuf,
        /// First bad sample frame (index per channel).
        index: usize,
    },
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
    /// The feature analysis rejected the samples (a sample is not finite).
    #[error("feature analysis failed")]
    Features(#[from] FeatureError),
}

/// Something the loader changed, for the user to be told.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoadNote {
    /// Several channels were averaged into one.
    Downmixed {
        /// Channel count of the file.
        channels: u16,
    },
    /// The file was resampled to 44.1 kHz.
    Resampled {
        /// Sample rate of the file (Hz).
        from_hz: u32,
        /// Sample rate after resampling (Hz).
        to_hz: u32,
    },
}

impl fmt::Display for LoadNote {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Downmixed { channels } => {
                write!(f, "downmixed {channels} channels to mono (mean)")
            }
            Self::Resampled { from_hz, to_hz } => write!(f, "resampled {from_hz} Hz to {to_hz} Hz"),
        }
    }
}

/// The format of a WAV file as stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SourceFormat {
    /// Sample rate of the file (Hz).
    pub sample_rate_hz: u32,
    /// Channel count.
    pub channels: u16,
    /// Bits per sample.
    pub bits_per_sample: u16,
    /// Whether samples are IEEE floats (otherwise integer PCM).
    pub float: bool,
    /// Length of the file (sample frames, per channel).
    pub len_frames: usize,
}

/// A WAV file read as mono samples at 44.1 kHz.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadedClip {
    /// Mono samples at [`SAMPLE_RATE_HZ`], full scale 1.
    pub samples: Vec<f32>,
    /// The file's own format.
    pub source: SourceFormat,
    /// What the loader changed (downmix, resampling), in the order applied.
    pub notes: Vec<LoadNote>,
}

/// Reads `path` as mono 44.1 kHz samples. Integer PCM is scaled by `2^(bits-1)` (16-bit reads
/// exactly as libsndfile's `int16 / 32768`).
pub fn load_wav(path: &Path) -> Result<LoadedClip, ReferenceError> {
    let read_err = |source| ReferenceError::Read {
        path: path.to_owned(),
        source,
    };
    let unsupported = |detail: String| ReferenceError::Unsupported {
        path: path.to_owned(),
        detail,
    };
    let mut reader = hound::WavReader::open(path).map_err(|e| match e {
        hound::Error::Unsupported => unsupported("hound cannot decode this encoding".into()),
        other => read_err(other),
    })?;
    let spec = reader.spec();
    if !(MIN_SAMPLE_RATE_HZ..=MAX_SAMPLE_RATE_HZ).contains(&spec.sample_rate) {
        return Err(unsupported(format!(
            "sample rate {} Hz (8000 to 192000 Hz expected)",
            spec.sample_rate
        )));
    }
    let float = spec.sample_format == hound::SampleFormat::Float;
    let interleaved: Vec<f32> = match (spec.sample_format, spec.bits_per_sample) {
        (hound::SampleFormat::Int, bits @ (16 | 24 | 32)) => {
            let scale = 1.0 / f64::from(1_u32 << (bits - 1));
            reader
                .samples::<i32>()
                .map(|s| s.map(|v| (f64::from(v) * scale) as f32))
                .collect::<Result<_, _>>()
                .map_err(read_err)?
        }
        (hound::SampleFormat::Float, 32) => reader
            .samples::<f32>()
            .collect::<Result<_, _>>()
            .map_err(read_err)?,
        (format, bits) => {
            let kind = if format == hound::SampleFormat::Float {
                "float"
            } else {
                "integer"
            };
            return Err(unsupported(format!(
                "{bits}-bit {kind} samples (16, 24 or 32-bit integer or 32-bit float expected)"
            )));
        }
    };
    let channels = usize::from(spec.channels.max(1));
    let source = SourceFormat {
        sample_rate_hz: spec.sample_rate,
        channels: spec.channels,
        bits_per_sample: spec.bits_per_sample,
        float,
        len_frames: interleaved.len() / channels,
    };
    if source.len_frames == 0 {
        return Err(ReferenceError::Empty {
            path: path.to_owned(),
        });
    }
    if let Some(index) = first_non_finite(&interleaved) {
        return Err(ReferenceError::NonFinite {
            path: path.to_owned(),
            index: index / channels,
        });
    }
    let mut notes = Vec::new();
    let mut samples = if channels > 1 {
        notes.push(LoadNote::Downmixed {
            channels: spec.channels,
        });
        downmix(&interleaved, channels)
    } else {
        interleaved
    };
    if spec.sample_rate != SAMPLE_RATE_HZ {
        samples = resample(&samples, spec.sample_rate, SAMPLE_RATE_HZ).map_err(|e| {
            unsupported(format!(
                "resampling from {} Hz failed: {e}",
                spec.sample_rate
            ))
        })?;
        notes.push(LoadNote::Resampled {
            from_hz: spec.sample_rate,
            to_hz: SAMPLE_RATE_HZ,
        });
    }
    if samples.len() < MIN_CLIP_SAMPLES {
        return Err(ReferenceError::TooShort {
            path: path.to_owned(),
            len_samples: samples.len(),
            min_samples: MIN_CLIP_SAMPLES,
        });
    }
    Ok(LoadedClip {
        samples,
        source,
        notes,
    })
}

/// Mean of the channels of each interleaved frame.
fn downmix(interleaved: &[f32], channels: usize) -> Vec<f32> {
    interleaved
        .chunks_exact(channels)
        .map(|frame| (frame.iter().map(|&s| f64::from(s)).sum::<f64>() / channels as f64) as f32)
        .collect()
}

/// Band-limited sinc resampling of a whole mono signal to `round(len * to / from)` samples.
///
/// rubato 0.16's `SincFixedIn` starts its first chunk half a filter early, so its output is
/// already aligned with the input to within one output sample (23 us; 0.08 sample from 48 kHz, a
/// test checks it) and no delay is dropped. The tail is flushed with zero input.
fn resample(samples: &[f32], from_hz: u32, to_hz: u32) -> Result<Vec<f32>, String> {
    const CHUNK: usize = 1024;
    let ratio = f64::from(to_hz) / f64::from(from_hz);
    let params = SincInterpolationParameters {
        sinc_len: 256,
        f_cutoff: 0.95,
        interpolation: SincInterpolationType::Cubic,
        oversampling_factor: 256,
        window: WindowFunction::BlackmanHarris2,
    };
    let mut resampler =
        SincFixedIn::<f64>::new(ratio, 1.0, params, CHUNK, 1).map_err(|e| e.to_string())?;
    let failed = |e: rubato::ResampleError| e.to_string();
    let input: Vec<f64> = samples.iter().map(|&s| f64::from(s)).collect();
    let wanted = (samples.len() as f64 * ratio).round() as usize;
    let mut output: Vec<f64> = Vec::with_capacity(wanted + 2 * CHUNK);
    let mut chunks = input.chunks_exact(CHUNK);
    for chunk in chunks.by_ref() {
        output.extend(resampler.process(&[chunk], None).map_err(failed)?.concat());
    }
    output.extend(
        resampler
            .process_partial(Some(&[chunks.remainder()]), None)
            .map_err(failed)?
            .concat(),
    );
    while output.len() < wanted {
        output.extend(
            resampler
                .process_partial::<&[f64]>(None, None)
                .map_err(failed)?
                .concat(),
        );
    }
    Ok(output.iter().take(wanted).map(|&s| s as f32).collect())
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
    use std::f64::consts::PI;

    fn spec(
        channels: u16,
        sample_rate: u32,
        bits: u16,
        format: hound::SampleFormat,
    ) -> hound::WavSpec {
        hound::WavSpec {
            channels,
            sample_rate,
            bits_per_sample: bits,
            sample_format: format,
        }
    }

    fn int16(channels: u16, sample_rate: u32) -> hound::WavSpec {
        spec(channels, sample_rate, 16, hound::SampleFormat::Int)
    }

    /// Writes a WAV into `dir` with `write` filling it, returns its path.
    fn write_wav(
        dir: &tempfile::TempDir,
        name: &str,
        spec: hound::WavSpec,
        write: impl FnOnce(&mut hound::WavWriter<std::io::BufWriter<std::fs::File>>),
    ) -> PathBuf {
        let path = dir.path().join(name);
        let mut writer = hound::WavWriter::create(&path, spec).unwrap();
        write(&mut writer);
        writer.finalize().unwrap();
        path
    }

    fn sine(len: usize, sample_rate_hz: f64, frequency_hz: f64, amplitude: f64) -> Vec<f64> {
        (0..len)
            .map(|n| amplitude * (2.0 * PI * frequency_hz * n as f64 / sample_rate_hz).sin())
            .collect()
    }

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
    fn mono_16_bit_at_44k1_reads_exactly_with_no_notes() {
        let dir = tempfile::tempdir().unwrap();
        let path = write_wav(&dir, "a.wav", int16(1, 44_100), |w| {
            for v in [-32_768_i16, -1, 0, 1, 16_384, 32_767]
                .iter()
                .cycle()
                .take(3_000)
            {
                w.write_sample(*v).unwrap();
            }
        });
        let sut = load_wav(&path).unwrap();
        assert!(sut.notes.is_empty());
        assert_eq!(sut.samples.len(), 3_000);
        assert_eq!(
            &sut.samples[..6],
            &[
                -1.0,
                -1.0 / 32_768.0,
                0.0,
                1.0 / 32_768.0,
                0.5,
                32_767.0 / 32_768.0
            ]
        );
        assert_eq!(
            sut.source,
            SourceFormat {
                sample_rate_hz: 44_100,
                channels: 1,
                bits_per_sample: 16,
                float: false,
                len_frames: 3_000
            }
        );
    }

    #[test]
    fn int_24_and_32_bit_and_float_files_scale_to_full_scale_one() {
        let dir = tempfile::tempdir().unwrap();
        let p24 = write_wav(
            &dir,
            "24.wav",
            spec(1, 44_100, 24, hound::SampleFormat::Int),
            |w| {
                (0..3_000).for_each(|_| w.write_sample(-4_194_304_i32).unwrap());
            },
        );
        let p32 = write_wav(
            &dir,
            "32.wav",
            spec(1, 44_100, 32, hound::SampleFormat::Int),
            |w| {
                (0..3_000).for_each(|_| w.write_sample(1_073_741_824_i32).unwrap());
            },
        );
        let pf = write_wav(
            &dir,
            "f.wav",
            spec(1, 44_100, 32, hound::SampleFormat::Float),
            |w| {
                (0..3_000).for_each(|_| w.write_sample(0.25_f32).unwrap());
            },
        );
        assert!(load_wav(&p24).unwrap().samples.iter().all(|&s| s == -0.5));
        assert!(load_wav(&p32).unwrap().samples.iter().all(|&s| s == 0.5));
        let float = load_wav(&pf).unwrap();
        assert!(float.source.float);
        assert!(float.samples.iter().all(|&s| s == 0.25));
    }

    #[test]
    fn stereo_is_downmixed_by_the_mean_and_noted() {
        let dir = tempfile::tempdir().unwrap();
        let path = write_wav(&dir, "st.wav", int16(2, 44_100), |w| {
            for _ in 0..3_000 {
                w.write_sample(16_384_i16).unwrap();
                w.write_sample(0_i16).unwrap();
            }
        });
        let sut = load_wav(&path).unwrap();
        assert_eq!(sut.notes, vec![LoadNote::Downmixed { channels: 2 }]);
        assert_eq!(sut.samples.len(), 3_000);
        assert!(sut.samples.iter().all(|&s| s == 0.25));
        assert_eq!(
            sut.notes[0].to_string(),
            "downmixed 2 channels to mono (mean)"
        );
    }

    #[test]
    fn another_rate_is_resampled_to_44k1_in_time_and_level_and_noted() {
        let dir = tempfile::tempdir().unwrap();
        let path = write_wav(
            &dir,
            "48k.wav",
            spec(1, 48_000, 32, hound::SampleFormat::Float),
            |w| {
                for v in sine(48_000, 48_000.0, 1_000.0, 0.5) {
                    w.write_sample(v as f32).unwrap();
                }
            },
        );
        let sut = load_wav(&path).unwrap();
        assert_eq!(
            sut.notes,
            vec![LoadNote::Resampled {
                from_hz: 48_000,
                to_hz: 44_100
            }]
        );
        assert_eq!(sut.notes[0].to_string(), "resampled 48000 Hz to 44100 Hz");
        assert_eq!(sut.samples.len(), 44_100);
        // Away from the edges the output is the same sine sampled at 44.1 kHz, aligned within
        // 0.08 sample (a 1 kHz sine of amplitude 0.5 moves 0.0057 in that time).
        let want = sine(44_100, 44_100.0, 1_000.0, 0.5);
        let worst = sut.samples[2_000..42_000]
            .iter()
            .zip(&want[2_000..42_000])
            .map(|(&g, w)| (f64::from(g) - w).abs())
            .fold(0.0, f64::max);
        assert!(worst < 0.007, "worst difference {worst}");
    }

    #[test]
    fn missing_and_non_wav_files_are_read_errors_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("missing.wav");
        let err = load_wav(&missing).unwrap_err();
        assert!(matches!(err, ReferenceError::Read { .. }));
        assert!(err.to_string().contains("missing.wav"), "{err}");
        let text = dir.path().join("notes.wav");
        std::fs::write(&text, "not a wav file at all").unwrap();
        let err = load_wav(&text).unwrap_err();
        assert!(matches!(err, ReferenceError::Read { .. }));
        assert!(err.to_string().contains("notes.wav"), "{err}");
    }

    #[test]
    fn eight_bit_and_very_low_rate_files_are_unsupported() {
        let dir = tempfile::tempdir().unwrap();
        let p8 = write_wav(
            &dir,
            "8bit.wav",
            spec(1, 44_100, 8, hound::SampleFormat::Int),
            |w| {
                (0..3_000).for_each(|_| w.write_sample(5_i8).unwrap());
            },
        );
        let err = load_wav(&p8).unwrap_err();
        assert!(matches!(err, ReferenceError::Unsupported { .. }));
        assert!(
            err.to_string().contains("8bit.wav") && err.to_string().contains("8-bit"),
            "{err}"
        );
        let low = write_wav(&dir, "4k.wav", int16(1, 4_000), |w| {
            (0..3_000).for_each(|_| w.write_sample(5_i16).unwrap());
        });
        let err = load_wav(&low).unwrap_err();
        assert!(err.to_string().contains("4000 Hz"), "{err}");
    }

    #[test]
    fn empty_file_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = write_wav(&dir, "empty.wav", int16(1, 44_100), |_| {});
        let err = load_wav(&path).unwrap_err();
        assert!(matches!(err, ReferenceError::Empty { .. }));
        assert_eq!(
            err.to_string(),
            format!("`{}` holds no samples", path.display())
        );
    }

    #[test]
    fn file_shorter_than_one_stft_frame_is_too_short() {
        let dir = tempfile::tempdir().unwrap();
        let path = write_wav(&dir, "short.wav", int16(1, 44_100), |w| {
            (0..2_047).for_each(|_| w.write_sample(5_i16).unwrap());
        });
        let err = load_wav(&path).unwrap_err();
        assert!(matches!(
            err,
            ReferenceError::TooShort {
                len_samples: 2_047,
                min_samples: 2_048,
                ..
            }
        ));
        assert!(err.to_string().contains("short.wav"), "{err}");
    }

    #[test]
    fn nan_sample_is_a_non_finite_error_with_its_frame() {
        let dir = tempfile::tempdir().unwrap();
        let path = write_wav(
            &dir,
            "nan.wav",
            spec(2, 44_100, 32, hound::SampleFormat::Float),
            |w| {
                for n in 0..6_000 {
                    w.write_sample(if n == 2_001 { f32::NAN } else { 0.0 })
                        .unwrap();
                }
            },
        );
        let err = load_wav(&path).unwrap_err();
        assert!(
            matches!(err, ReferenceError::NonFinite { index: 1_000, .. }),
            "{err:?}"
        );
        assert!(err.to_string().contains("nan.wav"), "{err}");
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
        let path = write_wav(&dir, "ref.wav", int16(1, 44_100), |w| {
            (0..44_100).for_each(|_| w.write_sample(0_i16).unwrap());
        });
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
