//! The Slaney mel filterbank of librosa's `filters.mel(sr, n_fft=2048, n_mels=128)`.
//!
//! [`MelFilterbank`] keeps only each band's non-zero run of FFT bins (a triangle), so applying it
//! costs about two multiplications per bin. The weights are computed with librosa's float64
//! formulas ([`hz_to_mel`], [`mel_to_hz`], numpy's `linspace` and `rfftfreq`) and rounded to
//! `f32` at the two points where librosa stores them in its float32 weight matrix.

use std::ops::Range;

use super::N_FFT;
use super::stft::N_BINS;

const F_SP: f64 = 200.0 / 3.0;
const MIN_LOG_HZ: f64 = 1000.0;

/// Lowest mel value of the logarithmic part of the Slaney scale, `1000 / (200/3)`
/// (14.999999999999998 in float64).
pub fn min_log_mel() -> f64 {
    MIN_LOG_HZ / F_SP
}

fn log_step() -> f64 {
    6.4_f64.ln() / 27.0
}

/// Slaney mel of a frequency (Hz): linear below 1 kHz, logarithmic above.
pub fn hz_to_mel(frequency_hz: f64) -> f64 {
    if frequency_hz >= MIN_LOG_HZ {
        min_log_mel() + (frequency_hz / MIN_LOG_HZ).ln() / log_step()
    } else {
        frequency_hz / F_SP
    }
}

/// Frequency (Hz) of a Slaney mel value; the inverse of [`hz_to_mel`].
pub fn mel_to_hz(mel: f64) -> f64 {
    if mel >= min_log_mel() {
        MIN_LOG_HZ * (log_step() * (mel - min_log_mel())).exp()
    } else {
        F_SP * mel
    }
}

/// numpy's `linspace(start, stop, num)` with the end point included.
fn linspace(start: f64, stop: f64, num: usize) -> Vec<f64> {
    let step = (stop - start) / (num - 1) as f64;
    let mut out: Vec<f64> = (0..num).map(|i| i as f64 * step + start).collect();
    if let Some(last) = out.last_mut() {
        *last = stop;
    }
    out
}

/// The edges of the mel bands (Hz): `n_mels + 2` points equally spaced in mel from 0 Hz to
/// `fmax_hz`, librosa's `mel_frequencies(n_mels + 2, fmin=0, fmax=fmax_hz)`.
pub fn mel_band_edges_hz(n_mels: usize, fmax_hz: f64) -> Vec<f64> {
    linspace(hz_to_mel(0.0), hz_to_mel(fmax_hz), n_mels + 2)
        .into_iter()
        .map(mel_to_hz)
        .collect()
}

/// Triangular mel bands with Slaney area normalisation, stored sparsely.
#[derive(Debug, Clone)]
pub struct MelFilterbank {
    bins: Vec<Range<usize>>,
    weights: Vec<Vec<f64>>,
}

impl MelFilterbank {
    /// Builds `n_mels` bands from 0 Hz to `sample_rate_hz / 2` over the [`N_BINS`] bins of an
    /// [`N_FFT`]-point real FFT.
    pub fn new(sample_rate_hz: u32, n_mels: usize) -> Self {
        let sr = f64::from(sample_rate_hz);
        let bin_hz = 1.0 / (N_FFT as f64 * (1.0 / sr));
        let fft_freqs: Vec<f64> = (0..N_BINS).map(|k| k as f64 * bin_hz).collect();
        let edges = mel_band_edges_hz(n_mels, sr / 2.0);
        let mut bins = Vec::with_capacity(n_mels);
        let mut weights = Vec::with_capacity(n_mels);
        for band in edges.windows(3) {
            let (lo, mid, hi) = (band[0], band[1], band[2]);
            let area_norm = 2.0 / (hi - lo);
            let dense: Vec<f64> = fft_freqs
                .iter()
                .map(|&f| {
                    let lower = -(lo - f) / (mid - lo);
                    let upper = (hi - f) / (hi - mid);
                    // librosa stores the triangle in a float32 matrix, then scales it in place.
                    let triangle = f64::from(lower.min(upper).max(0.0) as f32);
                    f64::from((triangle * area_norm) as f32)
                })
                .collect();
            let start = dense.iter().position(|&w| w > 0.0).unwrap_or(0);
            let end = dense
                .iter()
                .rposition(|&w| w > 0.0)
                .map_or(start, |i| i + 1);
            weights.push(dense[start..end].to_vec());
            bins.push(start..end);
        }
        Self { bins, weights }
    }

    /// Number of bands.
    pub fn n_mels(&self) -> usize {
        self.bins.len()
    }

    /// Bins with a non-zero weight in band `band` (empty if the band is empty or out of range).
    pub fn band_bins(&self, band: usize) -> Range<usize> {
        self.bins.get(band).cloned().unwrap_or(0..0)
    }

    /// Weight of FFT bin `bin` in band `band` (0 outside the band's triangle).
    pub fn weight(&self, band: usize, bin: usize) -> f64 {
        let range = self.band_bins(band);
        if !range.contains(&bin) {
            return 0.0;
        }
        self.weights
            .get(band)
            .and_then(|w| w.get(bin - range.start))
            .copied()
            .unwrap_or(0.0)
    }

    /// Mel power `out[i] = sum_k W[i, k] * power[k]` for every band (`out` holds `n_mels`).
    pub fn apply(&self, power: &[f64], out: &mut [f64]) {
        for ((o, range), w) in out.iter_mut().zip(&self.bins).zip(&self.weights) {
            *o = power
                .get(range.clone())
                .unwrap_or(&[])
                .iter()
                .zip(w)
                .map(|(p, w)| p * w)
                .sum();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::{N_MELS, SAMPLE_RATE_HZ};

    #[test]
    fn slaney_scale_matches_librosa_constants() {
        assert_eq!(min_log_mel(), 14.999999999999998);
        assert!((hz_to_mel(22_050.0) - 59.992_474_637_467_37).abs() < 1e-12);
        assert!((hz_to_mel(500.0) - 7.5).abs() < 1e-12);
        for f in [0.0, 300.0, 999.0, 1000.0, 4321.0, 22_050.0] {
            assert!((mel_to_hz(hz_to_mel(f)) - f).abs() < 1e-9 * f.max(1.0));
        }
    }

    #[test]
    fn band_edges_match_librosa() {
        let sut = mel_band_edges_hz(128, 22_050.0);
        assert_eq!(sut.len(), 130);
        assert_eq!(sut[0], 0.0);
        assert!((sut[1] - 31.0039).abs() < 1e-4);
        assert!((sut[2] - 62.0077).abs() < 1e-4);
        assert!((sut[127] - 20_684.10).abs() < 1e-2);
        assert!((sut[128] - 21_356.13).abs() < 1e-2);
        assert!((sut[129] - 22_050.0).abs() < 1e-9);
    }

    #[test]
    fn dc_bin_has_zero_weight_and_nyquist_about_zero_in_every_band() {
        let sut = MelFilterbank::new(SAMPLE_RATE_HZ, N_MELS);
        for band in 0..N_MELS {
            assert_eq!(sut.weight(band, 0), 0.0);
            assert!(sut.weight(band, N_BINS - 1) < 1e-15);
        }
    }

    #[test]
    fn band_zero_uses_only_bins_one_and_two() {
        let sut = MelFilterbank::new(SAMPLE_RATE_HZ, N_MELS);
        assert_eq!(sut.band_bins(0), 1..3);
        assert!((sut.weight(0, 1) - 0.022_401_5).abs() < 1e-7);
        assert!((sut.weight(0, 2) - 0.019_705_1).abs() < 1e-7);
    }

    #[test]
    fn no_band_is_empty_at_44k1() {
        let sut = MelFilterbank::new(SAMPLE_RATE_HZ, N_MELS);
        assert_eq!(sut.n_mels(), 128);
        assert!((0..N_MELS).all(|b| !sut.band_bins(b).is_empty()));
    }

    #[test]
    fn apply_sums_weighted_power_of_each_band() {
        let sut = MelFilterbank::new(SAMPLE_RATE_HZ, N_MELS);
        let mut power = vec![0.0; N_BINS];
        power[1] = 2.0;
        power[2] = 3.0;
        let mut out = vec![0.0; N_MELS];
        sut.apply(&power, &mut out);
        let expected = 2.0 * sut.weight(0, 1) + 3.0 * sut.weight(0, 2);
        assert!((out[0] - expected).abs() < 1e-15);
        assert_eq!(out[50], 0.0);
    }
}
