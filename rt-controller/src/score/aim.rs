//! Where each stroke should sound: the window of attack times that keeps the reference beat's
//! onset frame ([`frame_windows_s`]), narrowed to the attack bound of the success criterion, and
//! the reference's strokes with those windows, [`ReferenceAim`].
//!
//! librosa's onsets come in frames of 512 samples (11.6 ms at 44.1 kHz). A stroke's beat lands
//! in the reference beat's frame for any attack inside a window about a frame wide, and the
//! reference's own attack may sit near one edge of it, where a millisecond of the rig's jitter
//! moves the beat a whole frame. Shifting the reference itself by a few milliseconds either way
//! and analysing it again finds each beat's window. A successful stroke must also sound within
//! the attack bound of the reference's own attack, so the aim is the middle of the shifts that
//! keep both: the reference's own attack when it sits well inside its frame, a little towards the
//! frame's middle when it sits near an edge.

use shared::features::{ClipAnalyzer, ClipFeatures, FeatureError};
use shared::reference::ReferenceTap;

use super::attack::{StrokeSound, measure_strokes};
use crate::script::MAX_STROKES;

/// Step of the trial shifts (s).
const SHIFT_STEP_S: f64 = 0.0005;
/// Largest trial shift either way (s): a little over one frame.
const SHIFT_MAX_S: f64 = 0.012;
/// Closest two beat times count as the same frame (s).
const SAME_FRAME_S: f64 = 1e-6;

/// A range of shifts of a stroke's attack against the reference's own (s, late is positive).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ShiftWindow {
    /// Earliest shift (s, at most 0).
    pub early_s: f64,
    /// Latest shift (s, at least 0).
    pub late_s: f64,
}

impl ShiftWindow {
    /// The window's middle (s).
    pub fn middle_s(&self) -> f64 {
        0.5 * (self.early_s + self.late_s)
    }

    /// The shifts this window and `[-bound_s, bound_s]` share.
    #[must_use]
    pub fn within(self, bound_s: f64) -> Self {
        Self {
            early_s: self.early_s.max(-bound_s),
            late_s: self.late_s.min(bound_s),
        }
    }

    /// `shift_s` moved into the window.
    pub fn clamp(&self, shift_s: f64) -> f64 {
        shift_s.clamp(self.early_s, self.late_s)
    }
}

/// The reference's strokes and where each should sound. Measured once per reference (by
/// [`super::ClipScorer`], which aims eq. 3 with it) and handed to the warm start's calibrator,
/// which aims the script with it.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceAim {
    strokes: Vec<StrokeSound>,
    windows: [ShiftWindow; MAX_STROKES],
}

impl ReferenceAim {
    /// Measures `reference`'s strokes and their [`frame_windows_s`], each narrowed to
    /// `attack_bound_s` (the success criterion's attack bound, if it judges one); `analyzer` and
    /// `features` are sized for it.
    pub fn measure(
        reference: &ReferenceTap,
        analyzer: &mut ClipAnalyzer,
        features: &mut ClipFeatures,
        attack_bound_s: Option<f64>,
    ) -> Result<Self, FeatureError> {
        let rate = reference.features().sample_rate_hz;
        let beats_s = reference.beat_times_s();
        let mut windows = frame_windows_s(reference.samples(), rate, beats_s, analyzer, features)?;
        if let Some(bound_s) = attack_bound_s {
            windows.iter_mut().for_each(|w| *w = w.within(bound_s));
        }
        Ok(Self {
            strokes: measure_strokes(reference.samples(), rate, beats_s),
            windows,
        })
    }

    /// The stroke behind each reference beat, in beat order.
    pub fn strokes(&self) -> &[StrokeSound] {
        &self.strokes
    }

    /// Each stroke's window of shifts that keep its frame (and the attack bound); zero past
    /// [`MAX_STROKES`] and past the last stroke.
    pub fn windows(&self) -> [ShiftWindow; MAX_STROKES] {
        self.windows
    }

    /// Each stroke's aimed shift, the middle of its window (s).
    pub fn aim_offsets_s(&self) -> [f64; MAX_STROKES] {
        self.windows.map(|w| w.middle_s())
    }

    /// Each stroke's aimed attack time (s), in beat order.
    pub fn attack_targets_s(&self) -> impl Iterator<Item = f64> + '_ {
        self.strokes.iter().enumerate().map(|(k, stroke)| {
            stroke.attack_s + self.windows.get(k).map_or(0.0, ShiftWindow::middle_s)
        })
    }
}

/// For each of the reference's beats (`beat_times_s`, at most [`MAX_STROKES`] used), the range
/// of shifts of its attack that keep its beat in the same frame. `reference` is the reference
/// clip at `sample_rate_hz`; `analyzer` and `features` are sized for it.
pub fn frame_windows_s(
    reference: &[f32],
    sample_rate_hz: u32,
    beat_times_s: &[f64],
    analyzer: &mut ClipAnalyzer,
    features: &mut ClipFeatures,
) -> Result<[ShiftWindow; MAX_STROKES], FeatureError> {
    let rate = f64::from(sample_rate_hz);
    let steps = (SHIFT_MAX_S / SHIFT_STEP_S).round() as i64;
    let beats = beat_times_s.len().min(MAX_STROKES);
    let mut lowest = [0i64; MAX_STROKES];
    let mut highest = [0i64; MAX_STROKES];
    let mut still_early = [true; MAX_STROKES];
    let mut still_late = [true; MAX_STROKES];
    let mut shifted = vec![0.0f32; reference.len()];
    for distance in 1..=steps {
        for direction in [-1i64, 1] {
            let step = direction * distance;
            let shift_samples = (step as f64 * SHIFT_STEP_S * rate).round() as i64;
            shift_into(reference, shift_samples, &mut shifted);
            analyzer.analyze_into(&shifted, features)?;
            let same_count = features.beat_times_s.len() == beat_times_s.len();
            for k in 0..beats {
                let open = if direction < 0 {
                    &mut still_early
                } else {
                    &mut still_late
                };
                let Some(open_k) = open.get_mut(k) else {
                    continue;
                };
                let kept = same_count
                    && matches!(
                        (features.beat_times_s.get(k), beat_times_s.get(k)),
                        (Some(a), Some(b)) if (a - b).abs() < SAME_FRAME_S
                    );
                if !*open_k || !kept {
                    *open_k = false;
                    continue;
                }
                let bound = if direction < 0 {
                    lowest.get_mut(k)
                } else {
                    highest.get_mut(k)
                };
                if let Some(bound) = bound {
                    *bound = step;
                }
            }
        }
    }
    let mut windows = [ShiftWindow::default(); MAX_STROKES];
    for ((window, lo), hi) in windows.iter_mut().zip(lowest).zip(highest).take(beats) {
        *window = ShiftWindow {
            early_s: lo as f64 * SHIFT_STEP_S,
            late_s: hi as f64 * SHIFT_STEP_S,
        };
    }
    Ok(windows)
}

/// Writes `samples` delayed by `shift_samples` (advanced when negative) into `out`, which has
/// their length; the samples shifted in are silence.
fn shift_into(samples: &[f32], shift_samples: i64, out: &mut [f32]) {
    let len = samples.len() as i64;
    for (i, x) in out.iter_mut().enumerate() {
        let from = i as i64 - shift_samples;
        *x = if (0..len).contains(&from) {
            samples.get(from as usize).copied().unwrap_or(0.0)
        } else {
            0.0
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const RATE: u32 = 44_100;

    /// One second of faint noise with a decaying 700 Hz tap at sample `at`.
    fn tap_at(at: usize) -> Vec<f32> {
        (0..44_100)
            .map(|i| {
                let noise = 1e-4 * (((i * 7_919) % 1_000) as f32 / 500.0 - 1.0);
                let tap = if i >= at {
                    let t = (i - at) as f32 / 44_100.0;
                    0.5 * (-t / 0.03).exp() * (std::f32::consts::TAU * 700.0 * t).sin()
                } else {
                    0.0
                };
                noise + tap
            })
            .collect()
    }

    fn windows(clip: &[f32]) -> [ShiftWindow; MAX_STROKES] {
        let mut analyzer = ClipAnalyzer::new(RATE, clip.len()).unwrap();
        let mut features = ClipFeatures::with_capacity(clip.len());
        analyzer.analyze_into(clip, &mut features).unwrap();
        let beats = features.beat_times_s.clone();
        assert_eq!(beats.len(), 1, "{beats:?}");
        frame_windows_s(clip, RATE, &beats, &mut analyzer, &mut features).unwrap()
    }

    #[test]
    fn an_attack_aimed_at_the_window_middle_keeps_the_frame_for_jitter_either_way() {
        for at in [11_000, 11_150, 11_300, 11_450] {
            let clip = tap_at(at);
            let aim_s = windows(&clip)[0].middle_s();
            assert!(aim_s.abs() <= SHIFT_MAX_S, "{aim_s}");
            let aimed = at as i64 + (aim_s * 44_100.0).round() as i64;
            let beat = |attack: i64| {
                let c = tap_at(attack as usize);
                let mut analyzer = ClipAnalyzer::new(RATE, c.len()).unwrap();
                let mut features = ClipFeatures::with_capacity(c.len());
                analyzer.analyze_into(&c, &mut features).unwrap();
                features.beat_times_s.first().copied()
            };
            let reference = beat(at as i64);
            for jitter in [-88i64, 0, 88] {
                assert_eq!(beat(aimed + jitter), reference, "tap at {at}, aim {aim_s}");
            }
        }
    }

    #[test]
    fn the_aim_stays_within_the_attack_bound_of_the_references_own_attack() {
        for at in [11_000, 11_150, 11_300, 11_450] {
            let window = windows(&tap_at(at))[0];
            assert!(window.early_s <= 0.0 && window.late_s >= 0.0, "{window:?}");
            let bounded = window.within(0.005);
            assert!(bounded.early_s >= -0.005 && bounded.late_s <= 0.005);
            assert!(bounded.middle_s().abs() <= 0.005, "{bounded:?}");
            assert_eq!(bounded.clamp(0.02), bounded.late_s);
        }
    }

    #[test]
    fn shifting_delays_or_advances_with_silence_shifted_in() {
        let mut out = [9.0f32; 4];
        shift_into(&[1.0, 2.0, 3.0, 4.0], 1, &mut out);
        assert_eq!(out, [0.0, 1.0, 2.0, 3.0]);
        shift_into(&[1.0, 2.0, 3.0, 4.0], -2, &mut out);
        assert_eq!(out, [3.0, 4.0, 0.0, 0.0]);
    }
}
