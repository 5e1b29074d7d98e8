//! Power spectra of centred frames: periodic Hann window, real FFT of [`N_FFT`] samples.
//!
//! [`PowerSpectrum`] owns one rustfft plan of half size (`N_FFT / 2` complex points), its
//! scratch and the twiddles that turn that complex FFT of the even/odd-packed frame into the
//! real FFT's [`N_BINS`] bins; nothing is allocated per frame. The result is librosa's
//! `|stft(y, n_fft=2048, hop_length=512, window="hann", center=True, pad_mode="constant")|^2`.

use std::f64::consts::PI;
use std::sync::Arc;

use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};

use super::N_FFT;
use super::frame::FrameSpan;

/// Number of real-FFT bins, `N_FFT / 2 + 1` = 1025. Bin `k` is at `k * sr / N_FFT` Hz.
pub const N_BINS: usize = N_FFT / 2 + 1;

const HALF: usize = N_FFT / 2;

/// scipy's `get_window("hann", n, fftbins=True)`: the periodic Hann window
/// `0.5 + 0.5 cos(-pi + 2 pi i / n)` (= `0.5 - 0.5 cos(2 pi i / n)`), computed as scipy does.
pub fn periodic_hann(len: usize) -> Vec<f64> {
    let step = 2.0 * PI / len as f64;
    (0..len)
        .map(|i| 0.5 + 0.5 * (-PI + i as f64 * step).cos())
        .collect()
}

/// Power spectrum of one centred frame at a time, with a reusable plan and scratch.
pub struct PowerSpectrum {
    fft: Arc<dyn Fft<f64>>,
    window: Vec<f64>,
    windowed: Vec<f64>,
    packed: Vec<Complex<f64>>,
    scratch: Vec<Complex<f64>>,
    twiddles: Vec<Complex<f64>>,
}

impl std::fmt::Debug for PowerSpectrum {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PowerSpectrum")
            .field("n_fft", &N_FFT)
            .finish()
    }
}

impl Default for PowerSpectrum {
    fn default() -> Self {
        Self::new()
    }
}

impl PowerSpectrum {
    /// Plans the FFT and builds the window, buffers and twiddles.
    pub fn new() -> Self {
        let fft = FftPlanner::new().plan_fft_forward(HALF);
        let scratch = vec![Complex::default(); fft.get_inplace_scratch_len()];
        let twiddles = (0..N_BINS)
            .map(|k| Complex::from_polar(1.0, -2.0 * PI * k as f64 / N_FFT as f64))
            .collect();
        Self {
            fft,
            window: periodic_hann(N_FFT),
            windowed: vec![0.0; N_FFT],
            packed: vec![Complex::default(); HALF],
            scratch,
            twiddles,
        }
    }

    /// Writes `|X[k]|^2`, k = 0..N_BINS, of frame `frame` of `clip` into `power`.
    pub fn frame_power(&mut self, clip: &[f32], frame: usize, power: &mut [f64; N_BINS]) {
        let span = FrameSpan::of(frame, clip.len());
        let inside = span.offset_in_frame..span.offset_in_frame + span.len;
        self.windowed.fill(0.0);
        for ((out, &w), &s) in self.windowed[inside.clone()]
            .iter_mut()
            .zip(&self.window[inside])
            .zip(span.samples(clip))
        {
            *out = f64::from(s) * w;
        }
        for (z, pair) in self.packed.iter_mut().zip(self.windowed.chunks_exact(2)) {
            *z = Complex::new(pair[0], pair[1]);
        }
        self.fft
            .process_with_scratch(&mut self.packed, &mut self.scratch);
        // z[m] = x[2m] + i x[2m+1] has Z[k] = E[k] + i O[k], with E and O the half-size spectra
        // of the even and odd samples; X[k] = E[k] + W^k O[k], W = exp(-2 pi i / N_FFT). With
        // Z[k] = a + ib and Z[N/2 - k] = c + id: 2E = (a + c) + i(b - d), 2O = (b + d) + i(c - a).
        let z0 = self.packed[0];
        power[0] = (z0.re + z0.im).powi(2);
        power[HALF] = (z0.re - z0.im).powi(2);
        let mirrored = self.packed[1..].iter().rev();
        for (((p, zk), zc), w) in power[1..HALF]
            .iter_mut()
            .zip(&self.packed[1..])
            .zip(mirrored)
            .zip(&self.twiddles[1..HALF])
        {
            let (even_re, even_im) = (zk.re + zc.re, zk.im - zc.im);
            let (odd_re, odd_im) = (zk.im + zc.im, zc.re - zk.re);
            let x_re = even_re + w.re * odd_re - w.im * odd_im;
            let x_im = even_im + w.re * odd_im + w.im * odd_re;
            *p = 0.25 * (x_re * x_re + x_im * x_im);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn periodic_hann_has_one_zero_and_peak_at_centre() {
        let sut = periodic_hann(2048);
        assert_eq!(sut[0], 0.0);
        assert_eq!(sut[1024], 1.0);
        assert!(sut[2047] > 0.0);
        let symmetric_twin = 0.5 - 0.5 * (2.0 * PI * 700.0 / 2048.0).cos();
        assert!((sut[700] - symmetric_twin).abs() < 1e-15);
        assert!((sut[1] - sut[2047]).abs() < 1e-15);
    }

    fn naive_power(frame: &[f64]) -> Vec<f64> {
        (0..N_BINS)
            .map(|k| {
                let x: Complex<f64> = frame
                    .iter()
                    .enumerate()
                    .map(|(n, &v)| {
                        Complex::from_polar(v, -2.0 * PI * (k * n) as f64 / N_FFT as f64)
                    })
                    .sum();
                x.norm_sqr()
            })
            .collect()
    }

    #[test]
    fn frame_power_equals_naive_dft_of_windowed_frame() {
        let clip: Vec<f32> = (0..6000)
            .map(|n| (n as f32 * 0.37).sin() * 0.6 + (n as f32 * 0.011).cos() * 0.3)
            .collect();
        let window = periodic_hann(N_FFT);
        let mut sut = PowerSpectrum::new();
        let mut power = [0.0; N_BINS];
        for frame in [0, 1, 5, 11] {
            sut.frame_power(&clip, frame, &mut power);
            let span = FrameSpan::of(frame, clip.len());
            let mut windowed = vec![0.0; N_FFT];
            for (i, &s) in span.samples(&clip).iter().enumerate() {
                let pos = span.offset_in_frame + i;
                windowed[pos] = f64::from(s) * window[pos];
            }
            let expected = naive_power(&windowed);
            let scale = expected.iter().cloned().fold(0.0, f64::max);
            for (k, (got, want)) in power.iter().zip(&expected).enumerate() {
                assert!(
                    (got - want).abs() <= 1e-9 * scale,
                    "frame {frame} bin {k}: {got} vs {want}"
                );
            }
        }
    }

    #[test]
    fn dc_clip_puts_its_energy_in_bins_zero_and_one() {
        let clip = vec![0.5_f32; 8192];
        let mut sut = PowerSpectrum::new();
        let mut power = [0.0; N_BINS];
        sut.frame_power(&clip, 6, &mut power);
        // Sum of the periodic Hann is N/2, so X[0] = 0.5 * 1024 and X[1] = -0.5 * 512.
        assert!((power[0] - 512.0_f64.powi(2)).abs() < 1e-6);
        assert!((power[1] - 256.0_f64.powi(2)).abs() < 1e-6);
        assert!(power[2..].iter().all(|&p| p < 1e-12));
    }
}
