//! librosa's centred framing with zero padding (`center=True, pad_mode="constant"`).
//!
//! Frame `t` covers original samples `[t*HOP - N_FFT/2, t*HOP + N_FFT/2)`, centred on sample
//! `t*HOP`; samples outside the clip read as zero. A clip of `N` samples has `1 + N / HOP`
//! frames. [`FrameSpan`] says which part of a frame lies inside the clip.

use super::{HOP_LENGTH, N_FFT};

/// Number of centred frames of a clip of `len_samples` samples: `1 + len / HOP_LENGTH`.
pub fn frame_count(len_samples: usize) -> usize {
    1 + len_samples / HOP_LENGTH
}

/// Time of frame `frame` (s): `frame * HOP_LENGTH / sample_rate_hz`, as librosa's
/// `frames_to_time` (frames are centred, so there is no half-window offset).
pub fn frame_time_s(frame: usize, sample_rate_hz: u32) -> f64 {
    (frame * HOP_LENGTH) as f64 / f64::from(sample_rate_hz)
}

/// The part of one frame that lies inside the clip.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameSpan {
    /// Position inside the frame of the first in-clip sample (0..N_FFT).
    pub offset_in_frame: usize,
    /// First in-clip sample index of the frame.
    pub first_sample: usize,
    /// Number of in-clip samples (0..=N_FFT).
    pub len: usize,
}

impl FrameSpan {
    /// The in-clip part of frame `frame` of a clip of `len_samples` samples.
    pub fn of(frame: usize, len_samples: usize) -> Self {
        let centre = frame * HOP_LENGTH;
        let start = centre as isize - (N_FFT / 2) as isize;
        let first_sample = start.max(0) as usize;
        let end = (centre + N_FFT / 2).min(len_samples);
        Self {
            offset_in_frame: (first_sample as isize - start) as usize,
            first_sample,
            len: end.saturating_sub(first_sample),
        }
    }

    /// The in-clip samples of this frame.
    pub fn samples<'a>(&self, clip: &'a [f32]) -> &'a [f32] {
        clip.get(self.first_sample..self.first_sample + self.len)
            .unwrap_or(&[])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_second_at_44k1_has_87_frames() {
        assert_eq!(frame_count(44_100), 87);
        assert_eq!(frame_count(0), 1);
        assert_eq!(frame_count(511), 1);
        assert_eq!(frame_count(512), 2);
    }

    #[test]
    fn frame_three_is_at_librosa_time() {
        assert!((frame_time_s(3, 44_100) - 0.034_829_931_972_789).abs() < 1e-15);
    }

    #[test]
    fn first_frame_is_half_padding() {
        let sut = FrameSpan::of(0, 44_100);
        assert_eq!(
            sut,
            FrameSpan {
                offset_in_frame: 1024,
                first_sample: 0,
                len: 1024
            }
        );
        let second = FrameSpan::of(1, 44_100);
        assert_eq!(
            second,
            FrameSpan {
                offset_in_frame: 512,
                first_sample: 0,
                len: 1536
            }
        );
    }

    #[test]
    fn last_frame_of_one_second_has_956_padding_zeros() {
        let sut = FrameSpan::of(86, 44_100);
        assert_eq!(sut.first_sample, 43_008);
        assert_eq!(sut.offset_in_frame, 0);
        assert_eq!(N_FFT - sut.len, 956);
    }

    #[test]
    fn frame_of_empty_clip_is_all_padding() {
        let sut = FrameSpan::of(0, 0);
        assert_eq!(sut.len, 0);
        assert!(sut.samples(&[]).is_empty());
    }
}
