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
/// [`super::clip::ClipAnalysis`], with which [`super::SoundtapScorer`] aims eq. 3) and handed to the warm start's calibrator,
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
    let landing = landing_windows_s(reference, sample_rate_hz, beat_times_s, analyzer, features)?;
    Ok(landing.map(Option::unwrap_or_default))
}

/// For each of `targets_s` (beat times, at most [`MAX_STROKES`] used), the range of shifts of
/// `clip` (s, late positive, within ±12 ms) over which its beat of that rank falls on the
/// target, with the clip's beat count equal to the targets'; the range nearest to no shift
/// when there are several, `None` when no shift lands it. With the clip's own beats as the
/// targets this is each beat's frame window; with the reference's beats and a recording of the
/// rig, how far the rig's stroke must move to sound in the reference's frames.
pub fn landing_windows_s(
    clip: &[f32],
    sample_rate_hz: u32,
    targets_s: &[f64],
    analyzer: &mut ClipAnalyzer,
    features: &mut ClipFeatures,
) -> Result<[Option<ShiftWindow>; MAX_STROKES], FeatureError> {
    let rate = f64::from(sample_rate_hz);
    let steps = SHIFT_STEPS_MAX as i64;
    let beats = targets_s.len().min(MAX_STROKES);
    let mut lands = [[false; 2 * SHIFT_STEPS_MAX + 1]; MAX_STROKES];
    let mut shifted = vec![0.0f32; clip.len()];
    for step in -steps..=steps {
        let shift_samples = (step as f64 * SHIFT_STEP_S * rate).round() as i64;
        shift_into(clip, shift_samples, &mut shifted);
        analyzer.analyze_into(&shifted, features)?;
        if features.beat_times_s.len() != targets_s.len() {
            continue;
        }
        for (k, lands_k) in lands.iter_mut().enumerate().take(beats) {
            let on_target = matches!(
                (features.beat_times_s.get(k), targets_s.get(k)),
                (Some(a), Some(b)) if (a - b).abs() < SAME_FRAME_S
            );
            if let Some(slot) = usize::try_from(step + steps)
                .ok()
                .and_then(|i| lands_k.get_mut(i))
            {
                *slot = on_target;
            }
        }
    }
    let mut windows = [None; MAX_STROKES];
    for (window, lands_k) in windows.iter_mut().zip(&lands).take(beats) {
        *window = nearest_run(lands_k, steps).map(|(lo, hi)| ShiftWindow {
            early_s: lo as f64 * SHIFT_STEP_S,
            late_s: hi as f64 * SHIFT_STEP_S,
        });
    }
    Ok(windows)
}

/// Steps either side of no shift that [`landing_windows_s`] tries: 12 ms, a little over one
/// frame.
const SHIFT_STEPS_MAX: usize = 24;

/// The run of `true` in `lands` (index `i` is shift step `i - steps`) nearest to step 0, as
/// (first, last) shift steps.
fn nearest_run(lands: &[bool], steps: i64) -> Option<(i64, i64)> {
    let mut best: Option<(i64, i64)> = None;
    let mut i = 0;
    while i < lands.len() {
        if !lands.get(i).copied().unwrap_or(false) {
            i += 1;
            continue;
        }
        let start = i;
        while lands.get(i + 1).copied().unwrap_or(false) {
            i += 1;
        }
        let run = (start as i64 - steps, i as i64 - steps);
        let distance = |(lo, hi): (i64, i64)| {
            if lo > 0 {
                lo
            } else if hi < 0 {
                -hi
            } else {
                0
            }
        };
        if best.is_none_or(|b| distance(run) < distance(b)) {
            best = Some(run);
        }
        i += 1;
    }
    best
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
            assert!(
                aim_s.abs() <= SHIFT_STEP_S * SHIFT_STEPS_MAX as f64,
                "{aim_s}"
            );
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
    fn a_clip_one_frame_late_lands_on_the_reference_beat_once_moved_earlier() {
        let reference = tap_at(11_100);
        let mut analyzer = ClipAnalyzer::new(RATE, reference.len()).unwrap();
        let mut features = ClipFeatures::with_capacity(reference.len());
        analyzer.analyze_into(&reference, &mut features).unwrap();
        let targets = features.beat_times_s.clone();
        let late = tap_at(11_100 + 512);
        let window = landing_windows_s(&late, RATE, &targets, &mut analyzer, &mut features)
            .unwrap()[0]
            .unwrap();
        assert!(window.late_s < 0.0, "{window:?}");
        let moved = (11_100.0 + 512.0 + window.middle_s() * 44_100.0) as usize;
        let c = tap_at(moved);
        analyzer.analyze_into(&c, &mut features).unwrap();
        assert_eq!(features.beat_times_s, targets);
        assert_eq!(
            nearest_run(&[false, true, true, false, true], 2),
            Some((-1, 0))
        );
        assert_eq!(
            nearest_run(&[true, false, false, false, false, true], 2),
            Some((-2, -2))
        );
        assert_eq!(
            nearest_run(&[false, false, false, false, true], 2),
            Some((2, 2))
        );
        assert_eq!(nearest_run(&[false; 5], 2), None);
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
