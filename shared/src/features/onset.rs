//! librosa's onset strength envelope and its `onset_detect` peak picking.
//!
//! - [`onset_envelope_into`]: mean over mel bands of the positive first difference of the
//!   log-mel spectrogram, three leading zeros, trimmed to the frame count (`onset_strength`).
//! - [`PeakPicker`]: min–max normalisation over the clip, then the exact numba kernel of
//!   `util.peak_pick` with `onset_detect`'s defaults (2/1/8/9 frames, wait 2, delta 0.07 at
//!   44.1 kHz), in librosa's float32 arithmetic.

use super::{HOP_LENGTH, N_FFT};

/// Leading zeros of the envelope: `lag + n_fft / (2 hop)` = 1 + 2 = 3.
pub const ENVELOPE_PAD_FRAMES: usize = 1 + N_FFT / (2 * HOP_LENGTH);

/// Onset strength from a frame-major log-mel matrix (`n_frames` rows of `n_mels` dB values):
/// `env[t] = mean_f max(0, L[t-2][f] - L[t-3][f])` for t >= 3 and `env[0..3] = 0`.
/// Writes `n_frames` values into `out`.
pub fn onset_envelope_into(log_mel: &[f64], n_mels: usize, out: &mut Vec<f64>) {
    let n_frames = log_mel.len() / n_mels;
    out.clear();
    out.extend(std::iter::repeat_n(0.0, ENVELOPE_PAD_FRAMES.min(n_frames)));
    let rows = log_mel.chunks_exact(n_mels);
    let flux = rows.clone().zip(rows.skip(1)).map(|(prev, next)| {
        let rise: f64 = prev.iter().zip(next).map(|(p, n)| (n - p).max(0.0)).sum();
        rise / n_mels as f64
    });
    let missing = n_frames - out.len();
    out.extend(flux.take(missing));
}

/// librosa's `onset_detect` peak picking, with its parameters for one sample rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeakPicker {
    /// Frames before `n` that `n` must be the maximum of (30 ms).
    pub pre_max: usize,
    /// Frames from `n` on (inclusive) that `n` must be the maximum of (1: no look-ahead).
    pub post_max: usize,
    /// Frames before `n` in the mean (100 ms).
    pub pre_avg: usize,
    /// Frames from `n` on (inclusive) in the mean (100 ms + 1).
    pub post_avg: usize,
    /// Frames skipped after a detection (30 ms).
    pub wait: usize,
    /// Margin above the local mean, in normalised units, as librosa's float32 0.07.
    pub delta: f32,
}

/// `python: seconds * sr // hop`, the frame counts `onset_detect` derives from durations.
fn frames_of(seconds: f64, sample_rate_hz: u32) -> usize {
    (seconds * f64::from(sample_rate_hz) / HOP_LENGTH as f64).floor() as usize
}

impl PeakPicker {
    /// `onset_detect`'s defaults at `sample_rate_hz` (2/1/8/9/2 frames at 44.1 kHz).
    pub fn for_sample_rate(sample_rate_hz: u32) -> Self {
        Self {
            pre_max: frames_of(0.03, sample_rate_hz),
            post_max: frames_of(0.0, sample_rate_hz) + 1,
            pre_avg: frames_of(0.10, sample_rate_hz),
            post_avg: frames_of(0.10, sample_rate_hz) + 1,
            wait: frames_of(0.03, sample_rate_hz),
            delta: 0.07,
        }
    }

    /// Onset frames of `env`, ascending, into `out`. `normalised` is scratch for the float32
    /// copy normalised to [0, 1]. A constant envelope (digital silence) gives no onsets.
    pub fn pick(&self, env: &[f64], normalised: &mut Vec<f32>, out: &mut Vec<usize>) {
        out.clear();
        normalised.clear();
        normalised.extend(env.iter().map(|&v| v as f32));
        let min = normalised.iter().copied().fold(f32::INFINITY, f32::min);
        normalised.iter_mut().for_each(|v| *v -= min);
        let max = normalised.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let denominator = max + f32::MIN_POSITIVE;
        normalised.iter_mut().for_each(|v| *v /= denominator);
        if !normalised.iter().any(|&v| v != 0.0) || !normalised.iter().all(|v| v.is_finite()) {
            return;
        }
        self.pick_normalised(normalised, out);
    }

    /// The numba kernel `__peak_pick` on an already normalised envelope.
    fn pick_normalised(&self, x: &[f32], out: &mut Vec<usize>) {
        let len = x.len();
        let Some(&first) = x.first() else {
            return;
        };
        let mut n = 1;
        if first >= window_max(x, 0, self.post_max.min(len))
            && passes_mean(first, x, 0, self.post_avg.min(len), self.delta)
        {
            out.push(0);
            n = self.wait + 1;
        }
        while n < len {
            let value = x[n];
            let is_local_max = value
                == window_max(
                    x,
                    n.saturating_sub(self.pre_max),
                    (n + self.post_max).min(len),
                );
            if is_local_max
                && passes_mean(
                    value,
                    x,
                    n.saturating_sub(self.pre_avg),
                    (n + self.post_avg).min(len),
                    self.delta,
                )
            {
                out.push(n);
                n += self.wait + 1;
            } else {
                n += 1;
            }
        }
    }
}

/// Maximum of `x[start..end]` (negative infinity if empty).
fn window_max(x: &[f32], start: usize, end: usize) -> f32 {
    x.get(start..end)
        .unwrap_or(&[])
        .iter()
        .copied()
        .fold(f32::NEG_INFINITY, f32::max)
}

/// `value >= mean(x[start..end]) + delta` as numba evaluates it: a sequential float32 sum,
/// divided by the count in float64, plus the float32 delta.
fn passes_mean(value: f32, x: &[f32], start: usize, end: usize, delta: f32) -> bool {
    let window = x.get(start..end).unwrap_or(&[]);
    let sum: f32 = window.iter().fold(0.0, |acc, &v| acc + v);
    let mean = f64::from(sum) / window.len() as f64;
    f64::from(value) >= mean + f64::from(delta)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn picks(env: &[f64]) -> Vec<usize> {
        let sut = PeakPicker::for_sample_rate(44_100);
        let (mut scratch, mut out) = (Vec::new(), Vec::new());
        sut.pick(env, &mut scratch, &mut out);
        out
    }

    #[test]
    fn parameters_at_44k1_are_2_1_8_9_2() {
        let sut = PeakPicker::for_sample_rate(44_100);
        assert_eq!(
            (
                sut.pre_max,
                sut.post_max,
                sut.pre_avg,
                sut.post_avg,
                sut.wait
            ),
            (2, 1, 8, 9, 2)
        );
        assert_eq!(f64::from(sut.delta), 0.070_000_000_298_023_22);
    }

    #[test]
    fn envelope_has_three_leading_zeros_and_keeps_frame_count() {
        // Three frames of two bands: rises of (1, 3) then (-1, 2) give flux 2 and 1.
        let log_mel = [0.0, 0.0, 1.0, 3.0, 0.0, 5.0, 0.0, 5.0, 0.0, 5.0];
        let mut sut = Vec::new();
        onset_envelope_into(&log_mel, 2, &mut sut);
        // Five frames: three zeros, then flux[0] and flux[1]; the last two differences drop.
        assert_eq!(sut, vec![0.0, 0.0, 0.0, 2.0, 1.0]);
    }

    #[test]
    fn envelope_of_fewer_than_three_frames_is_all_zero() {
        let mut sut = Vec::new();
        onset_envelope_into(&[1.0, 2.0, 5.0, 9.0], 2, &mut sut);
        assert_eq!(sut, vec![0.0, 0.0]);
    }

    #[test]
    fn constant_envelope_gives_no_onsets() {
        assert!(picks(&[0.0; 87]).is_empty());
        assert!(picks(&[3.0; 87]).is_empty());
        assert!(picks(&[]).is_empty());
    }

    #[test]
    fn single_spike_is_picked() {
        let mut env = vec![0.0; 40];
        env[20] = 5.0;
        assert_eq!(picks(&env), vec![20]);
    }

    #[test]
    fn first_rising_frame_that_clears_the_mean_wins_without_look_ahead() {
        let mut env = vec![0.0; 40];
        env[20] = 4.0;
        env[21] = 5.0;
        // Frame 20 is the max of x[18..21] and clears the mean; 21 and 22 are then skipped.
        assert_eq!(picks(&env), vec![20]);
    }

    #[test]
    fn wait_skips_two_frames_after_a_detection() {
        let mut env = vec![0.0; 40];
        env[10] = 5.0;
        env[13] = 5.0;
        env[12] = 5.0;
        // 10 picked, 11 and 12 skipped; 13 equals the max of x[11..14] and is picked.
        assert_eq!(picks(&env), vec![10, 13]);
    }

    #[test]
    fn frame_zero_can_be_picked_and_then_waits() {
        let mut env = vec![0.0; 30];
        env[0] = 5.0;
        env[2] = 5.0;
        env[3] = 5.0;
        // Frame 0 passes (max of x[0..1], above the mean of x[0..9]); frames 1 and 2 are skipped.
        assert_eq!(picks(&env), vec![0, 3]);
    }

    #[test]
    fn last_frame_uses_a_truncated_mean_window() {
        let mut env = vec![0.0; 30];
        env[29] = 1.0;
        assert_eq!(picks(&env), vec![29]);
    }

    #[test]
    fn peak_below_mean_plus_delta_is_rejected() {
        // Normalised by the spike at 10, a bump of 0.05 fails `>= mean + 0.07` and one of 0.1
        // passes (0.1 >= 0.1 / 17 + 0.07).
        let mut env = vec![0.0; 60];
        env[10] = 1.0;
        env[30] = 0.05;
        env[50] = 0.1;
        assert_eq!(picks(&env), vec![10, 50]);
    }
}
