//! Sound features of a tap clip, matching librosa 0.11 numerically (see `librosa-features.md`).
//!
//! Everything runs in `f64` with plans, filterbank and scratch built once:
//!
//! - [`ClipAnalyzer`] → [`ClipFeatures`]: the whole-clip analysis scored at the end of an episode
//!   (onset strength envelope, librosa onsets, beats, per-frame RMS in dB, peak level).
//! - [`Dtw`] → [`DtwAlignment`]: librosa's dynamic time warping of two onset envelopes and the
//!   adopted normalised distance `D_end / path_len`.
//! - [`BeatCounter`] with its [`BeatRule`]: soundtap's own count of real taps among librosa's onsets.
//! - [`window_rms_dbfs`]: the per-step window level, allocation-free, for the real-time path.
//!
//! The stages are public for tests and reuse: [`frame`] (centred zero-padded framing),
//! [`stft`] (periodic Hann power spectra), [`mel`] (Slaney filterbank), [`db`] (power to dB with
//! the global floor), [`onset`] (envelope and peak picking), [`rms`] (levels in dBFS).
//!
//! Fixed librosa parameters: `n_fft` [`N_FFT`] = 2048, hop [`HOP_LENGTH`] = 512, [`N_MELS`] = 128
//! bands from 0 Hz to half the sample rate. At 44.1 kHz a 1 s clip has 87 frames.

pub mod analyzer;
pub mod beat;
pub mod db;
pub mod dtw;
pub mod frame;
pub mod mel;
pub mod onset;
pub mod rms;
pub mod stft;

pub use analyzer::{ClipAnalyzer, ClipFeatures};
pub use beat::{BeatCounter, BeatRule};
pub use dtw::{DTW_MAX_CELLS, Dtw, DtwAlignment};
pub use rms::{FLOOR_DBFS, amplitude_dbfs, window_rms_dbfs};

use thiserror::Error;

/// FFT length and analysis frame length (samples).
pub const N_FFT: usize = 2048;
/// Hop between frames (samples): 11.61 ms at 44.1 kHz.
pub const HOP_LENGTH: usize = 512;
/// Number of mel bands.
pub const N_MELS: usize = 128;
/// The sample rate soundtap's clips and references use (Hz).
pub const SAMPLE_RATE_HZ: u32 = 44_100;
/// Lowest sample rate the analyzer accepts (Hz).
pub const MIN_SAMPLE_RATE_HZ: u32 = 8_000;
/// Highest sample rate the analyzer accepts (Hz).
pub const MAX_SAMPLE_RATE_HZ: u32 = 192_000;

/// A feature computation that cannot run. `Copy`, with no heap payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum FeatureError {
    /// The sample rate is outside [`MIN_SAMPLE_RATE_HZ`, `MAX_SAMPLE_RATE_HZ`].
    #[error("sample rate {sample_rate_hz} Hz is outside [8000, 192000] Hz")]
    SampleRate {
        /// The rejected rate (Hz).
        sample_rate_hz: u32,
    },
    /// The clip is longer than the analyzer was built for.
    #[error("clip of {len_samples} samples exceeds the analyzer's {max_len_samples}")]
    TooLong {
        /// Length of the clip given (samples).
        len_samples: usize,
        /// Capacity the analyzer was built with (samples).
        max_len_samples: usize,
    },
    /// A sample is NaN or infinite.
    #[error("sample {index} is not finite")]
    NonFinite {
        /// Index of the first non-finite sample.
        index: usize,
    },
    /// DTW was given an empty sequence.
    #[error("DTW needs two non-empty sequences, got lengths {n} and {m}")]
    EmptySequence {
        /// Length of the first sequence.
        n: usize,
        /// Length of the second sequence.
        m: usize,
    },
    /// DTW was given sequences longer than its scratch was built for.
    #[error("DTW of {n} x {m} exceeds the scratch built for {max_n} x {max_m}")]
    SequenceTooLong {
        /// Length of the first sequence.
        n: usize,
        /// Length of the second sequence.
        m: usize,
        /// Capacity for the first sequence.
        max_n: usize,
        /// Capacity for the second sequence.
        max_m: usize,
    },
    /// DTW scratch for these lengths would exceed [`DTW_MAX_CELLS`].
    #[error(
        "DTW of {n} x {m} frames needs {cells} cells ({mib} MiB), over the limit of {max_cells} \
         cells (two clips of about 46 s each): cut the clips to their taps"
    )]
    DtwTooLarge {
        /// Length of the first sequence.
        n: usize,
        /// Length of the second sequence.
        m: usize,
        /// Cells the matrices would need (`n * m`).
        cells: u128,
        /// Memory they would take (MiB).
        mib: u128,
        /// The limit.
        max_cells: usize,
    },
    /// DTW was given a NaN or infinite value.
    #[error("DTW input holds a value that is not finite")]
    NonFiniteSequence,
}

/// Checks a sample rate against the analyzer's accepted range.
pub fn check_sample_rate(sample_rate_hz: u32) -> Result<(), FeatureError> {
    if (MIN_SAMPLE_RATE_HZ..=MAX_SAMPLE_RATE_HZ).contains(&sample_rate_hz) {
        Ok(())
    } else {
        Err(FeatureError::SampleRate { sample_rate_hz })
    }
}

/// Returns the index of the first sample that is NaN or infinite, if any.
pub fn first_non_finite(samples: &[f32]) -> Option<usize> {
    samples.iter().position(|s| !s.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sample_rate_range_is_inclusive_and_rejects_outside() {
        assert!(check_sample_rate(8_000).is_ok());
        assert!(check_sample_rate(192_000).is_ok());
        assert_eq!(
            check_sample_rate(0),
            Err(FeatureError::SampleRate { sample_rate_hz: 0 })
        );
        assert!(check_sample_rate(192_001).is_err());
    }

    #[test]
    fn first_non_finite_finds_nan_and_infinity() {
        assert_eq!(first_non_finite(&[0.0, 1.0]), None);
        assert_eq!(first_non_finite(&[0.0, f32::NAN]), Some(1));
        assert_eq!(first_non_finite(&[f32::INFINITY]), Some(0));
    }
}
