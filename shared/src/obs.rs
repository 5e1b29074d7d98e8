//! The observation the policy sees: [`ObservationLayout`] (which numbers, in which order) and
//! [`ObservationBuilder`] (builds one step's observation without allocating).
//!
//! # Layout
//! | index | constant | value | unit | modes |
//! |---|---|---|---|---|
//! | 0 | [`ANGLE_PREV_RAD`] | `q_{t-1}`, measured joint angle at the previous step | rad | both |
//! | 1 | [`ANGLE_RAD`] | `q_t`, measured joint angle now | rad | both |
//! | 2 | [`VELOCITY_PREV_RAD_S`] | `qdot_{t-1}` | rad/s | both |
//! | 3 | [`VELOCITY_RAD_S`] | `qdot_t` | rad/s | both |
//! | 4 | [`ACCEL_RAD_S2`] | `qddot_t = (qdot_t - qdot_{t-1}) / dt` | rad/s² | both |
//! | 5 | [`AMP_DBFS`] | `m~_t`, mean amplitude of the sound captured during the last step | dBFS | both |
//! | 6 | [`PHASE`] | `step / n_steps`, in `[0, 1)` | 1 | extended |
//! | 7 .. 7+L | [`ObservationLayout::amp_lookahead`] | reference amplitude at steps `step+1 ..= step+L` | dBFS | extended |
//! | 7+L .. 7+2L | [`ObservationLayout::onset_lookahead`] | reference onset envelope at steps `step+1 ..= step+L` | envelope units | extended |
//! | 7+2L | [`ObservationLayout::time_to_attack`] | time from this step to the reference's next attack, at most [`BEAT_HORIZON_S`] | s | extended |
//! | 8+2L | [`ObservationLayout::time_since_attack`] | time since the reference's last attack, at most [`BEAT_HORIZON_S`] | s | extended |
//! | 9+2L | [`ObservationLayout::next_attack_level`] | peak level of the reference's next stroke; [`SILENCE_DBFS`] after the last | dBFS | extended |
//!
//! `L` is `lookahead_steps`. The lookahead starts at the next step: the action chosen now can
//! only shape the windows still to come. Past the episode's last step the lookahead repeats the
//! reference's last value (edge padding), which avoids a jump the normaliser would magnify.
//!
//! The beat timing (the last three) is continuous where the per-step tracks are not: each
//! attack is timed to the sample ([`ObsInput::ref_attacks_s`], where the scoring aims it), so
//! the policy sees *when* within a step the next stroke must sound, and one mapping from "time
//! to the next attack" to the stroke serves every beat of every reference. A step's time is
//! `step * dt_s` from the episode's first step.
//!
//! # Angles
//! Which angle the builder is given is the caller's choice ([`ObsInput::angle_rad`]): the
//! measured one (soundtap) or the commanded one (the paper's code), absolute or measured from
//! the pad.
//!
//! # Velocity
//! *Paper mode* follows the paper: `qdot_t = (q_t - q_{t-1}) / dt`, numerical differences of the
//! measured angle (the hand's reported velocity is ignored). *Extended mode* uses the velocity
//! the hand measures, which is not delayed by half a step as a difference is. Both take the
//! acceleration as the difference of consecutive velocities. After [`ObservationBuilder::reset`]
//! the previous angle is the reset angle and the previous velocity is 0.

use std::ops::Range;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::msg::OBS_MAX;

/// Index of `q_{t-1}` (rad).
pub const ANGLE_PREV_RAD: usize = 0;
/// Index of `q_t` (rad).
pub const ANGLE_RAD: usize = 1;
/// Index of `qdot_{t-1}` (rad/s).
pub const VELOCITY_PREV_RAD_S: usize = 2;
/// Index of `qdot_t` (rad/s).
pub const VELOCITY_RAD_S: usize = 3;
/// Index of `qddot_t` (rad/s²).
pub const ACCEL_RAD_S2: usize = 4;
/// Index of `m~_t`, the last step's mean amplitude (dBFS).
pub const AMP_DBFS: usize = 5;
/// Length of the paper's observation.
pub const PAPER_DIM: usize = 6;
/// Index of the episode phase (extended mode).
pub const PHASE: usize = 6;
/// Index where the lookahead starts (extended mode).
pub const LOOKAHEAD_START: usize = 7;
/// Beat-timing entries after the lookahead (extended mode).
pub const BEAT_TIMING_LEN: usize = 3;
/// Longest lookahead that fits in `msg::OBS_MAX`.
pub const LOOKAHEAD_MAX: usize = (OBS_MAX - LOOKAHEAD_START - BEAT_TIMING_LEN) / 2;
/// Longest time to or since an attack the observation tells apart (s): beyond it the next
/// stroke is far off, or the last one long done.
pub const BEAT_HORIZON_S: f32 = 0.5;
/// The next attack's level once the reference has no more strokes (dBFS).
pub const SILENCE_DBFS: f32 = -100.0;

/// Which observation the policy gets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObservationMode {
    /// The paper's 6 numbers.
    Paper,
    /// The paper's 6, the episode phase and a lookahead of the reference.
    Extended,
}

/// Which numbers the observation holds, and so its length.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct ObservationLayout {
    /// Paper or extended.
    pub mode: ObservationMode,
    /// Steps of reference lookahead (extended mode; ignored in paper mode).
    pub lookahead_steps: usize,
}

impl ObservationLayout {
    /// The paper's observation.
    pub const fn paper() -> Self {
        Self {
            mode: ObservationMode::Paper,
            lookahead_steps: 0,
        }
    }

    /// The extended observation with `lookahead_steps` of reference lookahead.
    pub const fn extended(lookahead_steps: usize) -> Self {
        Self {
            mode: ObservationMode::Extended,
            lookahead_steps,
        }
    }

    /// Number of values: 6 (paper) or `10 + 2 · lookahead_steps` (extended).
    pub fn dim(&self) -> usize {
        match self.mode {
            ObservationMode::Paper => PAPER_DIM,
            ObservationMode::Extended => self
                .lookahead_steps
                .saturating_mul(2)
                .saturating_add(LOOKAHEAD_START + BEAT_TIMING_LEN),
        }
    }

    /// Checks that the observation fits in a transition (`dim() <= msg::OBS_MAX`).
    pub fn validate(&self) -> Result<(), ObsError> {
        let dim = self.dim();
        if dim > OBS_MAX {
            return Err(ObsError::TooLarge { dim, max: OBS_MAX });
        }
        Ok(())
    }

    /// Indices of the reference-amplitude lookahead (empty in paper mode).
    pub fn amp_lookahead(&self) -> Range<usize> {
        let len = self.extended_lookahead();
        LOOKAHEAD_START..LOOKAHEAD_START + len
    }

    /// Indices of the reference-onset lookahead (empty in paper mode).
    pub fn onset_lookahead(&self) -> Range<usize> {
        let start = self.amp_lookahead().end;
        start..start + self.extended_lookahead()
    }

    /// Index of the time to the reference's next attack (extended mode).
    pub fn time_to_attack(&self) -> Option<usize> {
        (self.mode == ObservationMode::Extended).then(|| self.onset_lookahead().end)
    }

    /// Index of the time since the reference's last attack (extended mode).
    pub fn time_since_attack(&self) -> Option<usize> {
        self.time_to_attack().map(|i| i + 1)
    }

    /// Index of the reference's next stroke level (extended mode).
    pub fn next_attack_level(&self) -> Option<usize> {
        self.time_to_attack().map(|i| i + 2)
    }

    /// The lookahead length that applies in this mode.
    fn extended_lookahead(&self) -> usize {
        match self.mode {
            ObservationMode::Paper => 0,
            ObservationMode::Extended => self.lookahead_steps.min(LOOKAHEAD_MAX),
        }
    }
}

/// A bad observation layout or step input. `Copy`, with no heap payload (real-time path).
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum ObsError {
    /// The layout does not fit in a transition.
    #[error("observation of {dim} values exceeds the transition's capacity of {max}")]
    TooLarge {
        /// `ObservationLayout::dim()`.
        dim: usize,
        /// `msg::OBS_MAX`.
        max: usize,
    },
    /// The output slice is shorter than the observation.
    #[error("observation needs {needed} values, output holds {found}")]
    OutputTooShort {
        /// `ObservationLayout::dim()`.
        needed: usize,
        /// Length of the output slice.
        found: usize,
    },
    /// The step period is not a positive finite number.
    #[error("step period {dt_s} s is not positive and finite")]
    InvalidPeriod {
        /// The period given (s).
        dt_s: f32,
    },
    /// The step lies outside the episode.
    #[error("step {step} is outside an episode of {n_steps} steps")]
    StepOutOfRange {
        /// Step given.
        step: u32,
        /// Episode length given.
        n_steps: u32,
    },
    /// A reference track does not have one value per step (extended mode).
    #[error(
        "reference tracks must have {expected} values (one per step): amplitude has {amp}, onset has {onset}"
    )]
    ReferenceLength {
        /// `n_steps`.
        expected: usize,
        /// Length of the amplitude track.
        amp: usize,
        /// Length of the onset track.
        onset: usize,
    },
}

/// What one step contributes to its observation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObsInput<'a> {
    /// Measured joint angle now (rad).
    pub angle_rad: f32,
    /// Measured joint velocity now (rad/s); used in extended mode only.
    pub velocity_rad_s: f32,
    /// Time since the previous step (s), the control period.
    pub dt_s: f32,
    /// Mean amplitude of the sound captured during the last step (dBFS).
    pub step_amp_dbfs: f32,
    /// Step number within the episode, from 0.
    pub step: u32,
    /// Number of steps in the episode.
    pub n_steps: u32,
    /// Reference mean amplitude per step, the whole episode (dBFS); extended mode only.
    pub ref_amp_dbfs: &'a [f32],
    /// Reference onset envelope per step, the whole episode; extended mode only.
    pub ref_onset: &'a [f32],
    /// The reference's attacks, ascending (s from the first step), as the scoring aims them;
    /// extended mode only.
    pub ref_attacks_s: &'a [f32],
    /// Each attack's stroke peak level (dBFS), one per attack; extended mode only.
    pub ref_attack_levels_dbfs: &'a [f32],
}

/// Builds observations step by step, remembering the previous angle and velocity.
#[derive(Debug, Clone, PartialEq)]
pub struct ObservationBuilder {
    layout: ObservationLayout,
    angle_prev_rad: f32,
    velocity_prev_rad_s: f32,
}

impl ObservationBuilder {
    /// A builder for `layout`, as after `reset(0.0)`.
    pub fn new(layout: ObservationLayout) -> Result<Self, ObsError> {
        layout.validate()?;
        Ok(Self {
            layout,
            angle_prev_rad: 0.0,
            velocity_prev_rad_s: 0.0,
        })
    }

    /// The layout this builder writes.
    pub fn layout(&self) -> &ObservationLayout {
        &self.layout
    }

    /// Starts an episode with the finger at rest at `angle_rad`.
    pub fn reset(&mut self, angle_rad: f32) {
        self.angle_prev_rad = angle_rad;
        self.velocity_prev_rad_s = 0.0;
    }

    /// Writes this step's observation into `out[..dim]` and returns `dim`.
    ///
    /// On error nothing is remembered, so the next step still differences against the last
    /// good one.
    pub fn build(&mut self, input: &ObsInput<'_>, out: &mut [f32]) -> Result<usize, ObsError> {
        let dim = self.layout.dim();
        if out.len() < dim {
            return Err(ObsError::OutputTooShort {
                needed: dim,
                found: out.len(),
            });
        }
        if !(input.dt_s.is_finite() && input.dt_s > 0.0) {
            return Err(ObsError::InvalidPeriod { dt_s: input.dt_s });
        }
        if input.step >= input.n_steps {
            return Err(ObsError::StepOutOfRange {
                step: input.step,
                n_steps: input.n_steps,
            });
        }
        let extended = self.layout.mode == ObservationMode::Extended;
        let n_steps = input.n_steps as usize;
        if extended && (input.ref_amp_dbfs.len() != n_steps || input.ref_onset.len() != n_steps) {
            return Err(ObsError::ReferenceLength {
                expected: n_steps,
                amp: input.ref_amp_dbfs.len(),
                onset: input.ref_onset.len(),
            });
        }

        let velocity_rad_s = if extended {
            input.velocity_rad_s
        } else {
            (input.angle_rad - self.angle_prev_rad) / input.dt_s
        };
        let accel_rad_s2 = (velocity_rad_s - self.velocity_prev_rad_s) / input.dt_s;
        let paper = [
            self.angle_prev_rad,
            input.angle_rad,
            self.velocity_prev_rad_s,
            velocity_rad_s,
            accel_rad_s2,
            input.step_amp_dbfs,
        ];
        out.iter_mut().zip(paper).for_each(|(o, v)| *o = v);

        if extended {
            if let Some(phase) = out.get_mut(PHASE) {
                *phase = input.step as f32 / input.n_steps as f32;
            }
            let first = input.step as usize + 1;
            fill_lookahead(
                out.get_mut(self.layout.amp_lookahead()),
                input.ref_amp_dbfs,
                first,
            );
            fill_lookahead(
                out.get_mut(self.layout.onset_lookahead()),
                input.ref_onset,
                first,
            );
            let timing = beat_timing(input);
            if let Some(index) = self.layout.time_to_attack()
                && let Some(slots) = out.get_mut(index..index + BEAT_TIMING_LEN)
            {
                slots.copy_from_slice(&timing);
            }
        }

        self.angle_prev_rad = input.angle_rad;
        self.velocity_prev_rad_s = velocity_rad_s;
        Ok(dim)
    }
}

/// Time to the next attack, time since the last one (both capped at [`BEAT_HORIZON_S`]) and
/// the next stroke's level, at `input`'s step.
fn beat_timing(input: &ObsInput<'_>) -> [f32; BEAT_TIMING_LEN] {
    let t_s = input.step as f32 * input.dt_s;
    let next = input.ref_attacks_s.iter().position(|&a| a >= t_s);
    let time_to = next
        .and_then(|i| input.ref_attacks_s.get(i))
        .map_or(BEAT_HORIZON_S, |&a| (a - t_s).min(BEAT_HORIZON_S));
    let last = next.map_or(input.ref_attacks_s.len(), |i| i).checked_sub(1);
    let time_since = last
        .and_then(|i| input.ref_attacks_s.get(i))
        .map_or(BEAT_HORIZON_S, |&a| (t_s - a).min(BEAT_HORIZON_S));
    let level = next
        .and_then(|i| input.ref_attack_levels_dbfs.get(i))
        .copied()
        .unwrap_or(SILENCE_DBFS);
    [time_to, time_since, level]
}

/// Writes `track[first + j]` into `out[j]`, repeating the track's last value past its end.
fn fill_lookahead(out: Option<&mut [f32]>, track: &[f32], first: usize) {
    let (Some(out), Some(last)) = (out, track.last()) else {
        return;
    };
    let upcoming = track.iter().skip(first).chain(std::iter::repeat(last));
    out.iter_mut().zip(upcoming).for_each(|(o, v)| *o = *v);
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT_S: f32 = 0.02;

    fn input(angle_rad: f32, velocity_rad_s: f32, step: u32) -> ObsInput<'static> {
        ObsInput {
            angle_rad,
            velocity_rad_s,
            dt_s: DT_S,
            step_amp_dbfs: -40.0,
            step,
            n_steps: 4,
            ref_amp_dbfs: &[-60.0, -50.0, -40.0, -30.0],
            ref_onset: &[0.0, 1.0, 2.0, 3.0],
            ref_attacks_s: &[0.025],
            ref_attack_levels_dbfs: &[-6.0],
        }
    }

    fn close(got: &[f32], expected: &[f32]) -> bool {
        got.len() == expected.len() && got.iter().zip(expected).all(|(g, e)| (g - e).abs() < 1e-4)
    }

    #[test]
    fn dims_follow_the_mode() {
        assert_eq!(ObservationLayout::paper().dim(), 6);
        assert_eq!(ObservationLayout::extended(0).dim(), 10);
        assert_eq!(ObservationLayout::extended(4).dim(), 18);
        assert_eq!(ObservationLayout::extended(LOOKAHEAD_MAX).dim(), 32);
    }

    #[test]
    fn lookahead_ranges_follow_the_phase() {
        let sut = ObservationLayout::extended(3);
        assert_eq!(sut.amp_lookahead(), 7..10);
        assert_eq!(sut.onset_lookahead(), 10..13);
        assert!(ObservationLayout::paper().amp_lookahead().is_empty());
    }

    #[test]
    fn a_layout_larger_than_a_transition_is_rejected() {
        let err = ObservationBuilder::new(ObservationLayout::extended(12)).unwrap_err();
        assert_eq!(err, ObsError::TooLarge { dim: 34, max: 32 });
    }

    #[test]
    fn paper_mode_differences_the_measured_angle() {
        let mut sut = ObservationBuilder::new(ObservationLayout::paper()).unwrap();
        sut.reset(0.1);
        let mut out = [0.0; OBS_MAX];
        // qdot = (0.12 - 0.1) / 0.02 = 1; qddot = (1 - 0) / 0.02 = 50. The measured 9.0 is ignored.
        assert_eq!(sut.build(&input(0.12, 9.0, 0), &mut out), Ok(6));
        assert!(
            close(&out[..6], &[0.1, 0.12, 0.0, 1.0, 50.0, -40.0]),
            "{out:?}"
        );
        // qdot = (0.16 - 0.12) / 0.02 = 2; qddot = (2 - 1) / 0.02 = 50.
        assert_eq!(sut.build(&input(0.16, 9.0, 1), &mut out), Ok(6));
        assert!(
            close(&out[..6], &[0.12, 0.16, 1.0, 2.0, 50.0, -40.0]),
            "{out:?}"
        );
        assert!(out[6..].iter().all(|v| *v == 0.0), "past dim untouched");
    }

    #[test]
    fn extended_mode_uses_the_measured_velocity_phase_and_lookahead() {
        let mut sut = ObservationBuilder::new(ObservationLayout::extended(2)).unwrap();
        sut.reset(0.1);
        let mut out = [0.0; 14];
        // qddot = (0.5 - 0) / 0.02 = 25; phase 0/4; lookahead steps 1 and 2; the attack at
        // 25 ms is 25 ms away, none was before it, its level -6 dBFS.
        assert_eq!(sut.build(&input(0.12, 0.5, 0), &mut out), Ok(14));
        let expected = [
            0.1, 0.12, 0.0, 0.5, 25.0, -40.0, 0.0, -50.0, -40.0, 1.0, 2.0, 0.025, 0.5, -6.0,
        ];
        assert!(close(&out, &expected), "{out:?}");
    }

    #[test]
    fn lookahead_past_the_end_repeats_the_last_reference_value() {
        let mut sut = ObservationBuilder::new(ObservationLayout::extended(3)).unwrap();
        let mut out = [0.0; 16];
        sut.build(&input(0.1, 0.0, 2), &mut out).unwrap();
        assert!(
            close(&out[6..13], &[0.5, -30.0, -30.0, -30.0, 3.0, 3.0, 3.0]),
            "{out:?}"
        );
        sut.build(&input(0.1, 0.0, 3), &mut out).unwrap();
        assert!(
            close(&out[6..13], &[0.75, -30.0, -30.0, -30.0, 3.0, 3.0, 3.0]),
            "{out:?}"
        );
    }

    #[test]
    fn the_beat_timing_counts_to_the_next_attack_and_from_the_last_within_the_horizon() {
        let attacks = [0.25f32, 0.6];
        let levels = [-4.0f32, -9.0];
        let at = |step: u32| {
            let input = ObsInput {
                step,
                n_steps: 50,
                ref_attacks_s: &attacks,
                ref_attack_levels_dbfs: &levels,
                ..input(0.1, 0.0, 0)
            };
            beat_timing(&input)
        };
        assert!(close(&at(0), &[0.25, 0.5, -4.0]));
        assert!(close(&at(12), &[0.01, 0.5, -4.0]));
        assert!(close(&at(13), &[0.34, 0.01, -9.0]));
        assert!(close(&at(49), &[0.5, 0.38, SILENCE_DBFS]));
        let none = ObsInput {
            ref_attacks_s: &[],
            ref_attack_levels_dbfs: &[],
            ..input(0.1, 0.0, 2)
        };
        assert!(close(&beat_timing(&none), &[0.5, 0.5, SILENCE_DBFS]));
    }

    #[test]
    fn paper_mode_ignores_the_reference_tracks() {
        let mut sut = ObservationBuilder::new(ObservationLayout::paper()).unwrap();
        let mut out = [0.0; 6];
        let step = ObsInput {
            ref_amp_dbfs: &[],
            ref_onset: &[],
            ..input(0.1, 0.0, 0)
        };
        assert_eq!(sut.build(&step, &mut out), Ok(6));
    }

    #[test]
    fn a_short_output_is_rejected() {
        let mut sut = ObservationBuilder::new(ObservationLayout::extended(1)).unwrap();
        let mut out = [0.0; 8];
        assert_eq!(
            sut.build(&input(0.1, 0.0, 0), &mut out),
            Err(ObsError::OutputTooShort {
                needed: 12,
                found: 8
            })
        );
    }

    #[test]
    fn a_non_positive_or_nan_period_is_rejected() {
        let mut sut = ObservationBuilder::new(ObservationLayout::paper()).unwrap();
        let mut out = [0.0; 6];
        for dt_s in [0.0, -0.02, f32::NAN, f32::INFINITY] {
            let step = ObsInput {
                dt_s,
                ..input(0.1, 0.0, 0)
            };
            assert!(matches!(
                sut.build(&step, &mut out),
                Err(ObsError::InvalidPeriod { .. })
            ));
        }
    }

    #[test]
    fn a_step_outside_the_episode_is_rejected() {
        let mut sut = ObservationBuilder::new(ObservationLayout::paper()).unwrap();
        let mut out = [0.0; 6];
        assert_eq!(
            sut.build(&input(0.1, 0.0, 4), &mut out),
            Err(ObsError::StepOutOfRange {
                step: 4,
                n_steps: 4
            })
        );
        let empty = ObsInput {
            n_steps: 0,
            ..input(0.1, 0.0, 0)
        };
        assert!(matches!(
            sut.build(&empty, &mut out),
            Err(ObsError::StepOutOfRange { n_steps: 0, .. })
        ));
    }

    #[test]
    fn reference_tracks_of_the_wrong_length_are_rejected_in_extended_mode() {
        let mut sut = ObservationBuilder::new(ObservationLayout::extended(1)).unwrap();
        let mut out = [0.0; 12];
        let step = ObsInput {
            ref_onset: &[0.0; 3],
            ..input(0.1, 0.0, 0)
        };
        assert_eq!(
            sut.build(&step, &mut out),
            Err(ObsError::ReferenceLength {
                expected: 4,
                amp: 4,
                onset: 3
            })
        );
    }

    #[test]
    fn a_failed_step_leaves_the_history_unchanged() {
        let mut sut = ObservationBuilder::new(ObservationLayout::paper()).unwrap();
        sut.reset(0.1);
        let mut out = [0.0; 6];
        let bad = ObsInput {
            dt_s: 0.0,
            ..input(0.5, 0.0, 0)
        };
        assert!(sut.build(&bad, &mut out).is_err());
        sut.build(&input(0.12, 0.0, 0), &mut out).unwrap();
        assert!(close(&out[..2], &[0.1, 0.12]));
    }

    #[test]
    fn modes_read_from_snake_case_names() {
        let layout: ObservationLayout =
            serde_json::from_str(r#"{"mode":"extended","lookahead_steps":5}"#).unwrap();
        assert_eq!(layout, ObservationLayout::extended(5));
    }
}
