//! A recorded take and the reference clip cut from it: the peak, the tap's onset, where the
//! clip starts ([`select_clip`], by [`Trim`]) and the live level meter's line.

use thiserror::Error;

/// A sample at or above this magnitude counts as clipped.
pub const CLIP_LEVEL: f32 = 0.999;
/// The onset is the first sample reaching this fraction of the peak (-20 dB).
const ONSET_FRACTION: f32 = 0.1;
/// Width of the level meter (characters), spanning -60..0 dBFS.
const METER_WIDTH: usize = 30;

/// A take no clip can be cut from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum TakeError {
    /// Fewer samples were captured than the clip holds.
    #[error("only {captured} samples were captured, the clip needs {needed}")]
    TooShort {
        /// Samples captured.
        captured: usize,
        /// Samples the clip needs.
        needed: usize,
    },
    /// Nothing but zeros: no tap to trim around.
    #[error("the recording is silent: no tap to trim around")]
    Silent,
}

/// Where the saved clip starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Trim {
    /// `--pre-roll-s` before the tap's onset.
    Tap,
    /// Right after the countdown.
    Start,
}

/// Largest magnitude in `samples` (0 when empty).
fn peak(samples: &[f32]) -> f32 {
    samples.iter().fold(0f32, |m, s| m.max(s.abs()))
}

/// Peak level of `samples` (dBFS); -inf when all are zero or there are none.
pub fn peak_dbfs(samples: &[f32]) -> f32 {
    20.0 * peak(samples).log10()
}

/// Index of the first sample reaching a tenth (-20 dB) of the peak, if there is any sound.
pub fn find_onset(samples: &[f32]) -> Option<usize> {
    let peak = peak(samples);
    if peak <= 0.0 {
        return None;
    }
    samples
        .iter()
        .position(|s| s.abs() >= ONSET_FRACTION * peak)
}

/// The clip `[start, start + clip_len)` to keep from `samples`, and the onset within it.
pub fn select_clip(
    samples: &[f32],
    trim: Trim,
    clip_len: usize,
    pre_roll_len: usize,
) -> Result<(usize, Option<usize>), TakeError> {
    if samples.len() < clip_len {
        return Err(TakeError::TooShort {
            captured: samples.len(),
            needed: clip_len,
        });
    }
    match trim {
        Trim::Start => Ok((0, None)),
        Trim::Tap => {
            let onset = find_onset(samples).ok_or(TakeError::Silent)?;
            let start = onset
                .saturating_sub(pre_roll_len)
                .min(samples.len() - clip_len);
            Ok((start, Some(onset - start)))
        }
    }
}

/// A one-line level meter: a bar over -60..0 dBFS, the level, and `CLIP` when clipped.
pub fn meter_line(level_dbfs: f32, clipped: bool) -> String {
    let fraction = ((level_dbfs + 60.0) / 60.0).clamp(0.0, 1.0);
    let filled = (fraction * METER_WIDTH as f32).round() as usize;
    let bar: String = (0..METER_WIDTH)
        .map(|i| if i < filled { '#' } else { '.' })
        .collect();
    let level = if level_dbfs.is_finite() {
        format!("{level_dbfs:6.1} dBFS")
    } else {
        "  -inf dBFS".to_owned()
    };
    format!("[{bar}] {level}{}", if clipped { "  CLIP" } else { "" })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn peak_level_is_in_dbfs() {
        assert!((peak_dbfs(&[0.0, -0.5, 0.25]) + 6.0206).abs() < 1e-3);
        assert_eq!(peak_dbfs(&[1.0]), 0.0);
        assert_eq!(peak_dbfs(&[]), f32::NEG_INFINITY);
    }

    #[test]
    fn onset_is_the_first_sample_within_20_db_of_the_peak() {
        let mut samples = vec![0.001f32; 100];
        samples[40] = 0.05;
        samples[50] = 0.8;
        samples[60] = -0.6;
        assert_eq!(find_onset(&samples), Some(50));
        samples[45] = 0.09;
        assert_eq!(find_onset(&samples), Some(45));
        assert_eq!(find_onset(&[0.0; 10]), None);
    }

    #[test]
    fn tap_trim_keeps_the_pre_roll_before_the_onset() {
        let mut samples = vec![0.0f32; 1000];
        samples[600] = 0.9;
        assert_eq!(
            select_clip(&samples, Trim::Tap, 200, 50).unwrap(),
            (550, Some(50))
        );
    }

    #[test]
    fn tap_trim_near_the_edges_stays_inside_the_capture() {
        let mut early = vec![0.0f32; 1000];
        early[10] = 0.9;
        assert_eq!(
            select_clip(&early, Trim::Tap, 200, 50).unwrap(),
            (0, Some(10))
        );
        let mut late = vec![0.0f32; 1000];
        late[950] = 0.9;
        assert_eq!(
            select_clip(&late, Trim::Tap, 200, 50).unwrap(),
            (800, Some(150))
        );
    }

    #[test]
    fn start_trim_keeps_the_beginning() {
        assert_eq!(
            select_clip(&[0.0; 300], Trim::Start, 200, 50).unwrap(),
            (0, None)
        );
    }

    #[test]
    fn clips_fail_on_short_or_silent_captures() {
        let err = select_clip(&[0.5; 10], Trim::Start, 20, 0).unwrap_err();
        assert_eq!(
            err,
            TakeError::TooShort {
                captured: 10,
                needed: 20
            }
        );
        assert!(err.to_string().contains("only 10 samples"), "{err}");
        let err = select_clip(&[0.0; 30], Trim::Tap, 20, 0).unwrap_err();
        assert!(err.to_string().contains("silent"), "{err}");
    }

    #[test]
    fn meter_fills_with_level_and_flags_clipping() {
        assert_eq!(
            meter_line(-60.0, false),
            format!("[{}]  -60.0 dBFS", ".".repeat(30))
        );
        assert_eq!(
            meter_line(0.0, true),
            format!("[{}]    0.0 dBFS  CLIP", "#".repeat(30))
        );
        assert!(meter_line(-30.0, false).starts_with(&format!(
            "[{}{}]",
            "#".repeat(15),
            ".".repeat(15)
        )));
        assert!(meter_line(f32::NEG_INFINITY, false).contains("-inf"));
    }
}
