//! [`Calibrator`]: fits the scripted tap to the reference on the rig, one probe episode at a
//! time.
//!
//! The script has one stroke per reference beat. After each probe the strokes are paired with
//! the beats heard (in order when the counts agree, else each reference beat with the nearest
//! unused one) and each paired stroke is corrected:
//! - **timing**: the start moves by the attack's error against the reference's attack (both
//!   timed to the sample, [`crate::score::attack`]) plus a frame offset. The offset starts at the
//!   middle of the window of attacks that keep the reference's beat in its frame
//!   ([`crate::score::aim`]); once the attacks agree within 2 ms but the librosa beat still falls in
//!   another frame than the reference's, it moves by 4 ms towards the reference's frame (at
//!   most ±12 ms);
//! - **level**: the speed scales by `10^(ΔdB / (20 α))` with the assumed loudness exponent
//!   `α` = 1.2 (loudness ~ speed^α), within `[0.5, control.velocity_limit_rad_s]` rad/s; the
//!   start then also moves by the change of the travel time to the pad, `d (1/v' - 1/v)`,
//!   `d` being the stroke's travel (highest measured angle minus rest);
//! - a stroke nobody heard is sped up by 40 % (it was too soft to count, or missed the pad).
//!
//! A probe that succeeds (by [`EpisodeSummary::judge`]) leaves the script as it is;
//! calibration is done after two successes in a row.

use shared::config::ControlSettings;
use shared::features::{ClipAnalyzer, ClipFeatures, FeatureError};
use shared::msg::{EpisodeSummary, SuccessCriterion};
use shared::reference::ReferenceTap;
use thiserror::Error;

use crate::score::aim::{ReferenceAim, ShiftWindow};
use crate::score::attack::{StrokeSound, measure_strokes};
use crate::script::{MAX_STROKES, ScriptedTap};

/// Assumed exponent of loudness against impact speed.
const LOUDNESS_EXPONENT: f64 = 1.2;
/// Slowest stroke the calibration sets (rad/s).
const MIN_SPEED_RAD_S: f64 = 0.5;
/// First guess of a stroke's speed (rad/s).
const INITIAL_SPEED_RAD_S: f64 = 6.0;
/// First guess of the time from a stroke's start to its sound (s): a travel of 0.6 rad at the
/// initial speed plus the joint's lag.
const INITIAL_LEAD_S: f64 = 0.135;
/// Factor on the speed of a stroke nobody heard.
const UNHEARD_SPEED_FACTOR: f64 = 1.4;
/// Attack error below which the frame offset may move (s).
const ALIGNED_S: f64 = 0.002;
/// Step of the frame offset (s).
const FRAME_OFFSET_STEP_S: f64 = 0.004;
/// Farthest a heard beat may be from a reference beat to be paired with it (s).
const PAIRING_WINDOW_S: f64 = 0.15;
/// Shortest travel assumed for the travel-time correction (rad).
const MIN_TRAVEL_RAD: f64 = 0.05;
/// Successes in a row that end the calibration.
const SUCCESSES_TO_FINISH: u32 = 2;

/// Why the script cannot be fitted to a reference.
#[derive(Debug, Error, PartialEq)]
pub enum CalibrationError {
    /// The reference has no beat to imitate.
    #[error("the reference has no beat, so there is no tap to fit the script to")]
    NoBeat,
    /// The reference has more beats than a script holds.
    #[error("the reference has {0} beats; the scripted tap holds at most {MAX_STROKES}")]
    TooManyBeats(usize),
    /// The clip analysis failed.
    #[error("analysing a probe: {0}")]
    Features(#[from] FeatureError),
}

/// How a probe went.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProbeOutcome {
    /// The probe matched the reference (beat count, onset and peak).
    pub success: bool,
    /// Strokes paired with a heard beat.
    pub paired: usize,
    /// Largest attack error of a paired stroke (ms, signed: late is positive).
    pub worst_attack_error_ms: f64,
    /// Largest level error of a paired stroke (dB, signed: loud is positive).
    pub worst_level_error_db: f64,
}

/// The scripted tap being fitted to one reference, and what fitting it needs.
#[derive(Debug)]
pub struct Calibrator {
    script: ScriptedTap,
    reference: Vec<StrokeSound>,
    frame_offsets_s: [f64; MAX_STROKES],
    windows: [ShiftWindow; MAX_STROKES],
    max_speed_rad_s: f64,
    analyzer: ClipAnalyzer,
    features: ClipFeatures,
    criterion: SuccessCriterion,
    successes_in_a_row: u32,
}

impl Calibrator {
    /// A calibrator for `reference`, whose strokes and frame offsets are `aim`, with the joint
    /// limits of `control`, judging probes by `criterion`; the first script aims each stroke at
    /// its reference beat with a guessed lead.
    pub fn new(
        reference: &ReferenceTap,
        aim: &ReferenceAim,
        control: &ControlSettings,
        criterion: SuccessCriterion,
    ) -> Result<Self, CalibrationError> {
        let rate = reference.features().sample_rate_hz;
        let strokes = aim.strokes().to_vec();
        match strokes.len() {
            0 => return Err(CalibrationError::NoBeat),
            n if n > MAX_STROKES => return Err(CalibrationError::TooManyBeats(n)),
            _ => {}
        }
        let max_speed_rad_s = control.velocity_limit_rad_s.max(MIN_SPEED_RAD_S);
        let mut script = ScriptedTap {
            starts_s: [0.0; MAX_STROKES],
            speeds_rad_s: [INITIAL_SPEED_RAD_S.min(max_speed_rad_s); MAX_STROKES],
            strokes: strokes.len(),
            rest_rad: control.rest_angle_rad,
            reach_rad: control.angle_max_rad,
            dwell_s: ScriptedTap::DEFAULT_DWELL_S,
        };
        let max_len = reference.samples().len() + reference.samples_per_step();
        let analyzer = ClipAnalyzer::new(rate, max_len)?;
        let features = ClipFeatures::with_capacity(max_len);
        let frame_offsets_s = aim.aim_offsets_s();
        for ((start, stroke), offset_s) in script
            .starts_s
            .iter_mut()
            .zip(&strokes)
            .zip(&frame_offsets_s)
        {
            *start = (stroke.attack_s + offset_s - INITIAL_LEAD_S).max(0.0);
        }
        Ok(Self {
            script,
            reference: strokes,
            frame_offsets_s,
            windows: aim.windows(),
            max_speed_rad_s,
            analyzer,
            features,
            criterion,
            successes_in_a_row: 0,
        })
    }

    /// The script to play next.
    pub fn script(&self) -> &ScriptedTap {
        &self.script
    }

    /// Starts calibrating again from the current script (after the rig changed): the next
    /// probes must match anew.
    pub fn recalibrate(&mut self) {
        self.successes_in_a_row = 0;
    }

    /// True once enough probes in a row have matched the reference.
    pub fn is_done(&self) -> bool {
        self.successes_in_a_row >= SUCCESSES_TO_FINISH
    }

    /// Learns from one probe: `clip` is its aligned audio, `summary` its score and
    /// `max_angle_rad` the highest joint angle measured during it.
    pub fn observe(
        &mut self,
        clip: &[f32],
        summary: &EpisodeSummary,
        max_angle_rad: f64,
    ) -> Result<ProbeOutcome, CalibrationError> {
        self.analyzer.analyze_into(clip, &mut self.features)?;
        let heard = measure_strokes(
            clip,
            self.features.sample_rate_hz,
            &self.features.beat_times_s,
        );
        let pairs = pair(&self.reference, &heard);
        let success = summary.judge(&self.criterion).success;
        let mut outcome = ProbeOutcome {
            success,
            paired: pairs.iter().flatten().count(),
            worst_attack_error_ms: 0.0,
            worst_level_error_db: 0.0,
        };
        let travel_rad = (max_angle_rad - self.script.rest_rad).max(MIN_TRAVEL_RAD);
        let references = self.reference.clone();
        for (k, (reference, paired)) in references.iter().zip(&pairs).enumerate() {
            let heard_stroke = paired.and_then(|j| heard.get(j));
            if let Some(h) = heard_stroke {
                let attack_error_s = h.attack_s - reference.attack_s;
                let level_error_db = h.peak_dbfs - reference.peak_dbfs;
                if attack_error_s.abs() > outcome.worst_attack_error_ms.abs() * 1e-3 {
                    outcome.worst_attack_error_ms = attack_error_s * 1e3;
                }
                if level_error_db.abs() > outcome.worst_level_error_db.abs() {
                    outcome.worst_level_error_db = level_error_db;
                }
            }
            if !success {
                self.correct_stroke(k, reference, heard_stroke, travel_rad);
            }
        }
        self.successes_in_a_row = if success {
            self.successes_in_a_row + 1
        } else {
            0
        };
        self.keep_strokes_in_order();
        Ok(outcome)
    }

    /// Moves stroke `k`'s start and speed after a probe where it sounded as `heard`.
    fn correct_stroke(
        &mut self,
        k: usize,
        reference: &StrokeSound,
        heard: Option<&StrokeSound>,
        travel_rad: f64,
    ) {
        let (Some(start), Some(speed), Some(offset), Some(window)) = (
            self.script.starts_s.get(k).copied(),
            self.script.speeds_rad_s.get(k).copied(),
            self.frame_offsets_s.get_mut(k),
            self.windows.get(k),
        ) else {
            return;
        };
        let (new_speed, attack_shift_s) = match heard {
            Some(h) => {
                let mut error_s = h.attack_s - (reference.attack_s + *offset);
                let frame_error_s = h.beat_s - reference.beat_s;
                if error_s.abs() < ALIGNED_S && frame_error_s.abs() > 1e-6 {
                    *offset =
                        window.clamp(*offset - FRAME_OFFSET_STEP_S * frame_error_s.signum());
                    error_s = h.attack_s - (reference.attack_s + *offset);
                }
                let level_db = reference.peak_dbfs - h.peak_dbfs;
                let factor = 10f64.powf(level_db / (20.0 * LOUDNESS_EXPONENT));
                (speed * factor, error_s)
            }
            None => (speed * UNHEARD_SPEED_FACTOR, 0.0),
        };
        let new_speed = new_speed.clamp(MIN_SPEED_RAD_S, self.max_speed_rad_s);
        let travel_change_s = travel_rad * (1.0 / new_speed - 1.0 / speed);
        if let (Some(s), Some(v)) = (
            self.script.starts_s.get_mut(k),
            self.script.speeds_rad_s.get_mut(k),
        ) {
            *s = (start - attack_shift_s - travel_change_s).max(0.0);
            *v = new_speed;
        }
    }

    /// Keeps each stroke's start after the previous one's.
    fn keep_strokes_in_order(&mut self) {
        let strokes = self.script.strokes;
        let mut previous = f64::NEG_INFINITY;
        for start in self.script.starts_s.iter_mut().take(strokes) {
            *start = start.max(previous);
            previous = *start;
        }
    }
}

/// For each reference stroke, the index of the heard stroke paired with it: in order when the
/// counts agree, else the nearest unused one within [`PAIRING_WINDOW_S`].
fn pair(reference: &[StrokeSound], heard: &[StrokeSound]) -> Vec<Option<usize>> {
    if reference.len() == heard.len() {
        return (0..heard.len()).map(Some).collect();
    }
    let mut used = vec![false; heard.len()];
    reference
        .iter()
        .map(|r| {
            let nearest = heard
                .iter()
                .enumerate()
                .filter(|(j, h)| {
                    !used.get(*j).copied().unwrap_or(true)
                        && (h.attack_s - r.attack_s).abs() <= PAIRING_WINDOW_S
                })
                .min_by(|(_, a), (_, b)| {
                    (a.attack_s - r.attack_s)
                        .abs()
                        .total_cmp(&(b.attack_s - r.attack_s).abs())
                })
                .map(|(j, _)| j);
            if let Some(slot) = nearest.and_then(|j| used.get_mut(j)) {
                *slot = true;
            }
            nearest
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::score::ClipScorer;
    use shared::config::RewardSettings;

    /// One second of low noise with a decaying 600 Hz tap of `amplitude` at `at_s`.
    fn tap_clip(at_s: f64, amplitude: f32) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        (0..44_100)
            .map(|i| {
                let t = i as f64 / 44_100.0 - at_s;
                let tap = if t >= 0.0 {
                    amplitude
                        * (-(t as f32) / 0.03).exp()
                        * (std::f32::consts::TAU * 600.0 * t as f32).sin()
                } else {
                    0.0
                };
                tap + 1e-3 * rng.random_range(-1.0f32..1.0)
            })
            .collect()
    }

    /// A calibrator for `reference`, aimed as the episode scorer aims it.
    fn calibrator_for(reference: &ReferenceTap) -> Result<Calibrator, CalibrationError> {
        let scorer = ClipScorer::new(
            &RewardSettings::default(),
            &SuccessCriterion::SOUNDTAP,
            reference,
        )
        .unwrap();
        Calibrator::new(
            reference,
            scorer.reference_aim(),
            &ControlSettings::default(),
            SuccessCriterion::SOUNDTAP,
        )
    }

    fn calibrator(reference_at_s: f64) -> Calibrator {
        let reference =
            ReferenceTap::from_samples(&tap_clip(reference_at_s, 0.5), 50, 1.0).unwrap();
        calibrator_for(&reference).unwrap()
    }

    #[test]
    fn the_first_script_aims_one_stroke_per_reference_beat_ahead_of_it() {
        let sut = calibrator(0.3);
        assert_eq!(sut.script().strokes, 1);
        let aim_s = sut.frame_offsets_s[0];
        assert!(aim_s.abs() <= 0.006, "{aim_s}");
        assert!((sut.script().starts_s[0] - (0.3 + aim_s - INITIAL_LEAD_S)).abs() < 0.002);
    }

    #[test]
    fn a_late_soft_probe_moves_the_stroke_earlier_and_faster() {
        let mut sut = calibrator(0.3);
        let before = *sut.script();
        let summary = EpisodeSummary {
            beat_count: 1,
            reference_beat_count: 1,
            onset_error_ms: 23.2,
            peak_error_db: -6.0,
            ..EpisodeSummary::default()
        };
        let outcome = sut.observe(&tap_clip(0.32, 0.25), &summary, 0.7).unwrap();
        assert!(!outcome.success);
        assert_eq!(outcome.paired, 1);
        assert!(
            (outcome.worst_attack_error_ms - 20.0).abs() < 1.0,
            "{outcome:?}"
        );
        assert!(
            (outcome.worst_level_error_db + 6.0).abs() < 0.5,
            "{outcome:?}"
        );
        let after = sut.script();
        let expected_speed = (before.speeds_rad_s[0] * 10f64.powf(6.0 / 24.0)).min(8.0);
        assert!(
            (after.speeds_rad_s[0] - expected_speed).abs() < 0.2,
            "{after:?}"
        );
        let travel_change_s =
            (0.7 - after.rest_rad) * (1.0 / after.speeds_rad_s[0] - 1.0 / before.speeds_rad_s[0]);
        let expected_start =
            before.starts_s[0] - (0.020 - sut.frame_offsets_s[0]) - travel_change_s;
        assert!(
            (after.starts_s[0] - expected_start).abs() < 0.001,
            "{after:?}"
        );
    }

    #[test]
    fn two_matching_probes_in_a_row_finish_and_leave_the_script_alone() {
        let mut sut = calibrator(0.3);
        let before = *sut.script();
        let summary = EpisodeSummary {
            beat_count: 1,
            reference_beat_count: 1,
            onset_error_ms: 0.0,
            peak_error_db: 0.5,
            ..EpisodeSummary::default()
        };
        sut.observe(&tap_clip(0.301, 0.5), &summary, 0.7).unwrap();
        assert!(!sut.is_done());
        sut.observe(&tap_clip(0.301, 0.5), &summary, 0.7).unwrap();
        assert!(sut.is_done());
        assert_eq!(*sut.script(), before);
    }

    #[test]
    fn a_reference_without_a_beat_cannot_be_fitted() {
        let silence = vec![0.0f32; 44_100];
        let reference = ReferenceTap::from_samples(&silence, 50, 1.0).unwrap();
        assert_eq!(
            calibrator_for(&reference).unwrap_err(),
            CalibrationError::NoBeat
        );
    }

    fn stroke(attack_s: f64) -> StrokeSound {
        StrokeSound {
            beat_s: attack_s,
            attack_s,
            peak_dbfs: -6.0,
        }
    }

    #[test]
    fn equal_counts_pair_in_order() {
        let got = pair(&[stroke(0.2), stroke(0.5)], &[stroke(0.3), stroke(0.9)]);
        assert_eq!(got, vec![Some(0), Some(1)]);
    }

    #[test]
    fn a_missing_stroke_pairs_the_nearest_and_leaves_the_other_unheard() {
        let got = pair(&[stroke(0.2), stroke(0.55)], &[stroke(0.56)]);
        assert_eq!(got, vec![None, Some(0)]);
        let extra = pair(&[stroke(0.3)], &[stroke(0.1), stroke(0.31)]);
        assert_eq!(extra, vec![Some(1)]);
    }
}
