//! Levels in dBFS: per-step window RMS, clip peak, and librosa's per-frame `feature.rms`.
//!
//! [`window_rms_dbfs`] is the paper's "mean amplitude in dB of the step's window" as soundtap
//! reads it (`20 log10(rms)`, floored at [`FLOOR_DBFS`]); it allocates nothing and runs on the
//! real-time path. [`frame_rms_into`] and [`frame_rms_db_in_place`] reproduce
//! `librosa.feature.rms` and `amplitude_to_db` on the centred frames of [`super::frame`].

use super::db::power_to_db_in_place;
use super::frame::frame_count;
use super::{HOP_LENGTH, N_FFT};

/// Lowest level reported (dBFS): librosa's `amin` of 1e-5 in amplitude.
pub const FLOOR_DBFS: f64 = -100.0;

/// An amplitude in dBFS, `20 log10(amplitude)`, floored at [`FLOOR_DBFS`].
pub fn amplitude_dbfs(amplitude: f64) -> f64 {
    mean_square_dbfs(amplitude * amplitude)
}

/// A mean square (power) in dBFS, `10 log10(ms)`, floored at [`FLOOR_DBFS`].
fn mean_square_dbfs(mean_square: f64) -> f64 {
    (10.0 * mean_square.log10()).max(FLOOR_DBFS)
}

/// RMS level of one window in dBFS, `20 log10(sqrt(mean(x^2)))`, floored at [`FLOOR_DBFS`].
/// An empty window reads [`FLOOR_DBFS`]. Sums in `f64`; allocates nothing.
pub fn window_rms_dbfs(samples: &[f32]) -> f32 {
    if samples.is_empty() {
        return FLOOR_DBFS as f32;
    }
    mean_square_dbfs(sum_of_squares(samples) / samples.len() as f64) as f32
}

/// `sum(x^2)` in `f64`, over eight interleaved partial sums so the additions pipeline.
pub fn sum_of_squares(samples: &[f32]) -> f64 {
    let mut lanes = [0.0_f64; 8];
    let chunks = samples.chunks_exact(8);
    let tail: f64 = chunks
        .remainder()
        .iter()
        .map(|&s| f64::from(s) * f64::from(s))
        .sum();
    for chunk in chunks {
        for (lane, &s) in lanes.iter_mut().zip(chunk) {
            *lane += f64::from(s) * f64::from(s);
        }
    }
    lanes.iter().sum::<f64>() + tail
}

/// Peak level of a clip in dBFS: `20 log10(max |x|)`, floored at [`FLOOR_DBFS`].
pub fn peak_dbfs(samples: &[f32]) -> f64 {
    let peak = samples.iter().fold(0.0_f32, |m, s| m.max(s.abs()));
    amplitude_dbfs(f64::from(peak))
}

/// librosa's `feature.rms(y)`: for each centred frame, `sqrt(sum(x^2) / N_FFT)` with the
/// padding zeros counted and no window. Writes `frame_count(samples.len())` values into `out`.
///
/// A frame spans the four hop blocks `t-2 .. t+1` (`[512 b, 512 (b + 1))`), so each block's sum
/// of squares is computed once and the frame sums roll over them.
pub fn frame_rms_into(samples: &[f32], out: &mut Vec<f64>) {
    const BLOCKS_PER_FRAME: usize = N_FFT / HOP_LENGTH;
    let block_sum = |b: usize| {
        let start = (b * HOP_LENGTH).min(samples.len());
        let end = ((b + 1) * HOP_LENGTH).min(samples.len());
        samples.get(start..end).map_or(0.0, sum_of_squares)
    };
    // blocks[i] holds block t - 2 + i for the frame t being summed; blocks before 0 are zeros.
    let mut blocks = [0.0; BLOCKS_PER_FRAME];
    blocks[2] = block_sum(0);
    out.clear();
    for t in 0..frame_count(samples.len()) {
        blocks[BLOCKS_PER_FRAME - 1] = block_sum(t + 1);
        let sum_sq: f64 = blocks.iter().sum();
        out.push((sum_sq / N_FFT as f64).sqrt());
        blocks.rotate_left(1);
    }
}

/// librosa's `amplitude_to_db(rms)`: `10 log10(max(1e-10, rms^2))`, then floored at the clip's
/// maximum minus 80 dB. Converts `values` from linear RMS to dB in place.
pub fn frame_rms_db_in_place(values: &mut [f64]) {
    for v in values.iter_mut() {
        *v *= *v;
    }
    power_to_db_in_place(values);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn full_scale_square_wave_is_zero_dbfs() {
        let sut: Vec<f32> = (0..882)
            .map(|n| if n % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        assert_eq!(window_rms_dbfs(&sut), 0.0);
    }

    #[test]
    fn sine_of_amplitude_half_reads_minus_9_03_dbfs() {
        // RMS of a sine is A / sqrt(2). 441 Hz at 44.1 kHz has 100 samples per period, so
        // 800 samples hold exactly 8 periods.
        let sut: Vec<f32> = (0..800)
            .map(|n| 0.5 * (2.0 * std::f64::consts::PI * n as f64 / 100.0).sin() as f32)
            .collect();
        let expected = 20.0 * (0.5 / 2.0_f64.sqrt()).log10();
        assert!((f64::from(window_rms_dbfs(&sut)) - expected).abs() < 1e-4);
    }

    #[test]
    fn silence_and_empty_windows_read_the_floor() {
        assert_eq!(window_rms_dbfs(&[0.0; 882]), -100.0);
        assert_eq!(window_rms_dbfs(&[]), -100.0);
        assert_eq!(window_rms_dbfs(&[1e-7; 10]), -100.0);
    }

    #[test]
    fn peak_dbfs_takes_the_largest_magnitude() {
        assert!((peak_dbfs(&[0.1, -0.5, 0.25]) - 20.0 * 0.5_f64.log10()).abs() < 1e-12);
        assert_eq!(peak_dbfs(&[0.0; 4]), -100.0);
    }

    #[test]
    fn frame_rms_counts_padding_zeros() {
        let clip = vec![1.0_f32; 44_100];
        let mut sut = Vec::new();
        frame_rms_into(&clip, &mut sut);
        assert_eq!(sut.len(), 87);
        // Frame 0 holds 1024 ones and 1024 zeros; frame 1 1536 ones; frame 2 is full.
        assert!((sut[0] - 0.5_f64.sqrt()).abs() < 1e-12);
        assert!((sut[1] - 0.75_f64.sqrt()).abs() < 1e-12);
        assert!((sut[2] - 1.0).abs() < 1e-12);
        // Frame 86 holds 2048 - 956 = 1092 ones.
        assert!((sut[86] - (1092.0_f64 / 2048.0).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn frame_rms_equals_direct_sum_over_each_frame() {
        let clip: Vec<f32> = (0..5_000)
            .map(|n| (n * 37 % 101) as f32 / 50.0 - 1.0)
            .collect();
        let mut sut = Vec::new();
        frame_rms_into(&clip, &mut sut);
        assert_eq!(sut.len(), 10);
        for (t, &got) in sut.iter().enumerate() {
            let span = crate::features::frame::FrameSpan::of(t, clip.len());
            let direct: f64 = span
                .samples(&clip)
                .iter()
                .map(|&s| f64::from(s).powi(2))
                .sum();
            assert!((got - (direct / 2048.0).sqrt()).abs() < 1e-12, "frame {t}");
        }
    }

    #[test]
    fn sum_of_squares_covers_the_tail_after_whole_lanes() {
        assert_eq!(sum_of_squares(&[]), 0.0);
        assert_eq!(sum_of_squares(&[2.0; 11]), 44.0);
        assert_eq!(sum_of_squares(&[1.0, -3.0]), 10.0);
    }

    #[test]
    fn frame_rms_db_applies_the_80_db_floor_of_the_clip() {
        let mut sut = vec![1.0, 1e-3, 1e-5, 0.0];
        frame_rms_db_in_place(&mut sut);
        assert!((sut[0]).abs() < 1e-12);
        assert!((sut[1] + 60.0).abs() < 1e-9);
        assert_eq!(sut[2], -80.0);
        assert_eq!(sut[3], -80.0);
    }
}
