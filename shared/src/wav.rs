//! WAV files, read and written in one place.
//!
//! - [`load_wav`] reads a WAV with hound (16, 24 or 32-bit integer PCM, or 32-bit float; any
//!   channel count) into a [`LoadedClip`] of mono samples at 44.1 kHz. Several channels are
//!   averaged and another sample rate is resampled with rubato; each is reported as a
//!   [`LoadNote`] so the user is told. A file that is empty, shorter than [`MIN_CLIP_SAMPLES`],
//!   in another format, or holds a sample that is not finite is a [`WavError`] naming the file.
//! - [`write_mono_i16`] writes mono 16-bit PCM through [`to_i16`].

use std::fmt;
use std::path::{Path, PathBuf};

use rubato::{
    Resampler, SincFixedIn, SincInterpolationParameters, SincInterpolationType, WindowFunction,
};
use thiserror::Error;

use crate::features::{
    MAX_SAMPLE_RATE_HZ, MIN_SAMPLE_RATE_HZ, N_FFT, SAMPLE_RATE_HZ, first_non_finite,
};

/// Shortest clip accepted (samples at 44.1 kHz): one full STFT frame.
pub const MIN_CLIP_SAMPLES: usize = N_FFT;

/// A WAV file that cannot be read or written as a clip. Each message names the file.
#[derive(Debug, Error)]
pub enum WavError {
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
    /// The file could not be created or written.
    #[error("cannot write `{path}` as a WAV file", path = path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// hound's reason.
        #[source]
        source: hound::Error,
    },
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

/// Reads `path` as mono 44.1 kHz samples: decoded, checked (rate, format, length, finite
/// samples), downmixed and resampled, each change noted. Integer PCM is scaled by `2^(bits-1)`
/// (16-bit reads exactly as libsndfile's `int16 / 32768`). Every command reads WAVs through here.
pub fn load_wav(path: &Path) -> Result<LoadedClip, WavError> {
    let (spec, interleaved) = decode(path)?;
    let channels = usize::from(spec.channels.max(1));
    let source = SourceFormat {
        sample_rate_hz: spec.sample_rate,
        channels: spec.channels,
        bits_per_sample: spec.bits_per_sample,
        float: spec.sample_format == hound::SampleFormat::Float,
        len_frames: interleaved.len() / channels,
    };
    check_samples(path, &interleaved, &source)?;
    let (samples, notes) = to_mono_at_44k1(path, interleaved, &source)?;
    if samples.len() < MIN_CLIP_SAMPLES {
        return Err(WavError::TooShort {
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

/// Opens `path` and decodes its interleaved samples to full scale 1, refusing the rates and
/// sample formats soundtap does not read.
fn decode(path: &Path) -> Result<(hound::WavSpec, Vec<f32>), WavError> {
    let read_err = |source| WavError::Read {
        path: path.to_owned(),
        source,
    };
    let unsupported = |detail: String| WavError::Unsupported {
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
    let interleaved = match (spec.sample_format, spec.bits_per_sample) {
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
    Ok((spec, interleaved))
}

/// Refuses a file with no sample frame or with a sample that is NaN or infinite.
fn check_samples(path: &Path, interleaved: &[f32], source: &SourceFormat) -> Result<(), WavError> {
    if source.len_frames == 0 {
        return Err(WavError::Empty {
            path: path.to_owned(),
        });
    }
    if let Some(index) = first_non_finite(interleaved) {
        return Err(WavError::NonFinite {
            path: path.to_owned(),
            index: index / usize::from(source.channels.max(1)),
        });
    }
    Ok(())
}

/// Averages the channels and resamples to 44.1 kHz where the file needs it, noting each change.
fn to_mono_at_44k1(
    path: &Path,
    interleaved: Vec<f32>,
    source: &SourceFormat,
) -> Result<(Vec<f32>, Vec<LoadNote>), WavError> {
    let mut notes = Vec::new();
    let mut samples = if source.channels > 1 {
        notes.push(LoadNote::Downmixed {
            channels: source.channels,
        });
        downmix(&interleaved, usize::from(source.channels))
    } else {
        interleaved
    };
    if source.sample_rate_hz != SAMPLE_RATE_HZ {
        samples = resample(&samples, source.sample_rate_hz, SAMPLE_RATE_HZ).map_err(|e| {
            WavError::Unsupported {
                path: path.to_owned(),
                detail: format!("resampling from {} Hz failed: {e}", source.sample_rate_hz),
            }
        })?;
        notes.push(LoadNote::Resampled {
            from_hz: source.sample_rate_hz,
            to_hz: SAMPLE_RATE_HZ,
        });
    }
    Ok((samples, notes))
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

/// A sample of full scale 1 as 16-bit PCM, rounded and saturated: the exact inverse of the
/// `x / 32768` scaling of 16-bit input, so 16-bit samples are written back unchanged.
pub fn to_i16(sample: f32) -> i16 {
    (sample * 32_768.0).round().clamp(-32_768.0, 32_767.0) as i16
}

/// Writes `samples` (mono, full scale 1) to `path` as 16-bit PCM at `sample_rate_hz`, through
/// [`to_i16`].
pub fn write_mono_i16(path: &Path, samples: &[f32], sample_rate_hz: u32) -> Result<(), WavError> {
    let write_err = |source| WavError::Write {
        path: path.to_owned(),
        source,
    };
    let spec = hound::WavSpec {
        channels: 1,
        sample_rate: sample_rate_hz,
        bits_per_sample: 16,
        sample_format: hound::SampleFormat::Int,
    };
    let mut writer = hound::WavWriter::create(path, spec).map_err(write_err)?;
    for &sample in samples {
        writer.write_sample(to_i16(sample)).map_err(write_err)?;
    }
    writer.finalize().map_err(write_err)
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
        assert!(matches!(err, WavError::Read { .. }));
        assert!(err.to_string().contains("missing.wav"), "{err}");
        let text = dir.path().join("notes.wav");
        std::fs::write(&text, "not a wav file at all").unwrap();
        let err = load_wav(&text).unwrap_err();
        assert!(matches!(err, WavError::Read { .. }));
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
        assert!(matches!(err, WavError::Unsupported { .. }));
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
        assert!(matches!(err, WavError::Empty { .. }));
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
            WavError::TooShort {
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
            matches!(err, WavError::NonFinite { index: 1_000, .. }),
            "{err:?}"
        );
        assert!(err.to_string().contains("nan.wav"), "{err}");
    }

    #[test]
    fn a_written_clip_reads_back_exactly() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.wav");
        let samples: Vec<f32> = [0_i16, 1, -1, 32_767, -32_768, 1234]
            .iter()
            .cycle()
            .take(3_000)
            .map(|&v| f32::from(v) / 32_768.0)
            .collect();
        write_mono_i16(&path, &samples, 44_100).unwrap();
        assert_eq!(load_wav(&path).unwrap().samples, samples);
    }

    #[test]
    fn samples_convert_to_i16_with_rounding_and_saturation() {
        assert_eq!(to_i16(0.5), 16_384);
        assert_eq!(to_i16(-1.0), -32_768);
        assert_eq!(to_i16(1.0), 32_767);
        assert_eq!(to_i16(-12_345.0 / 32_768.0), -12_345);
        assert_eq!(to_i16(1.5), 32_767);
        assert_eq!(to_i16(-1.5), -32_768);
    }

    #[test]
    fn an_unwritable_path_is_a_write_error_naming_it() {
        let err = write_mono_i16(Path::new("/nonexistent/dir/x.wav"), &[0.0], 44_100).unwrap_err();
        assert!(matches!(err, WavError::Write { .. }));
        assert!(err.to_string().contains("/nonexistent/dir/x.wav"), "{err}");
    }

    #[test]
    fn arbitrary_and_damaged_files_never_panic_the_loader() {
        let dir = tempfile::tempdir().unwrap();
        let valid = write_wav(&dir, "valid.wav", int16(2, 48_000), |w| {
            for s in sine(MIN_CLIP_SAMPLES, 48_000.0, 440.0, 8000.0) {
                w.write_sample(s as i16).unwrap();
            }
        });
        let path = dir.path().join("fuzz.wav");
        crate::fuzz::never_panics(
            crate::fuzz::bytes_near(std::fs::read(valid).unwrap(), 256),
            |bytes| {
                std::fs::write(&path, bytes).unwrap();
                let _ = load_wav(&path);
            },
        );
    }
}
