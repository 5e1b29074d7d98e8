//! A `plan_offset` policy's plan following the rig while the policy plays (`tap --track-plan`):
//! [`PlanTracker`] hears every judged episode and sets the plan for the next one.
//!
//! A rig drifts from episode to episode (a pad that settles, a motor that warms), and a plan
//! fitted once, by the rig fit or by a fine-tune's probes, falls behind it (`policies/README.md`
//! has the figures). The tracker goes on with the warm start's calibration
//! ([`Calibrator::observe`], [`Calibrator::following`]) through the judged episodes: each one's
//! sound measures the rig's lag and loudness again. After an episode that missed the reference,
//! the strokes it missed with are moved as after a probe. After one that matched, each stroke's
//! lag is the mean of those heard since, or moves by [`FOLLOW_LAG_GAIN`] of the error once that
//! mean would weigh the episode less, and the stroke is aimed again: a plan that matched near
//! the edge of the success bound moves to its middle before the drift takes it over. A
//! fine-tune's calibration ([`Evaluation::fitted_calibration`]) is gone on from, lags and aims
//! with its plan.
//!
//! One episode can mislead it: a click the recorder made, or a beat it lost, would move the
//! strokes for a rig that did not change. A drift moves a plan that matched by a few
//! milliseconds at a time, so when such a plan next misses by the beat count, or with its
//! attacks more than [`DRIFT_MISS_FACTOR`] times the success bound off, it is played once more
//! as it is. And a moved plan that misses too is given up for the last plan that matched, which
//! the next miss moves again from its own sound.
//!
//! The first episode plays the plan as given, so it is the zero-shot figure; what the later
//! ones learn is of the rig, from the policy's own episodes, and no weight changes.

use anyhow::Context;
use shared::msg::{EpisodeSummary, SuccessCriterion};

use super::{Evaluation, RigSession};
use crate::control::EpisodeReport;
use crate::script::ScriptedTap;
use crate::warm_start::{Calibrator, RigFit};

/// How many times the success bound on the attack (or on the onset, where the attack is not
/// judged) a plan that matched may miss by in its next episode and still be moved: more is no
/// drift of the rig but a fault of one episode.
pub const DRIFT_MISS_FACTOR: f32 = 2.0;

/// The least share of a matched episode's lag error the plan's strokes move by
/// ([`Calibrator::following`]): half, so one episode's noise moves a stroke by half of it, and a
/// lasting error is mostly gone after three episodes.
pub const FOLLOW_LAG_GAIN: f64 = 0.5;

/// The calibration that follows the rig through a `plan_offset` policy's judged episodes.
#[derive(Debug)]
pub struct PlanTracker {
    calibrator: Calibrator,
    criterion: SuccessCriterion,
    /// The last plan that matched the reference, if one has.
    matched: Option<ScriptedTap>,
    /// The plan that matched missed last episode by more than a drift, and was kept.
    held: bool,
}

impl PlanTracker {
    /// A tracker of the plan `rig` plays, planned from `fit` (or the evaluation's fitted plan).
    pub fn new(evaluation: &Evaluation, rig: &RigSession, fit: &RigFit) -> anyhow::Result<Self> {
        let criterion = evaluation.settings.success.criterion();
        let mut calibrator = evaluation
            .plan_calibrator(rig, fit)
            .context("following the rig with the plan")?
            .following(FOLLOW_LAG_GAIN);
        if let Some(fitted) = evaluation.fitted_calibration {
            calibrator.resume(fitted);
        }
        Ok(Self {
            calibrator,
            criterion,
            matched: None,
            held: false,
        })
    }

    /// Hears the episode `report` that `rig` just played, and sets the plan of its next one.
    pub fn follow(&mut self, rig: &mut RigSession, report: &EpisodeReport) -> anyhow::Result<()> {
        let control = &mut rig.session.control;
        match self.choose(&report.summary) {
            Choice::Keep => {}
            Choice::Play(plan) => {
                self.calibrator.play_next(plan);
                control.set_plan(plan);
            }
            Choice::Observe => {
                let pad_rad = control.pad_contact().estimate_rad().map(f64::from);
                self.calibrator
                    .observe(control.clip().episode_samples(), &report.summary, pad_rad)
                    .context("following the rig with the plan")?;
                control.set_plan(*self.calibrator.script());
            }
        }
        Ok(())
    }

    /// What to do after an episode of the current plan that scored `summary`.
    fn choose(&mut self, summary: &EpisodeSummary) -> Choice {
        let played = *self.calibrator.script();
        let matched = self.matched;
        let held = std::mem::take(&mut self.held);
        if summary.judge(&self.criterion).success {
            self.matched = Some(played);
            Choice::Observe
        } else if matched == Some(played) && !held && self.beyond_drift(summary) {
            self.held = true;
            Choice::Keep
        } else if let Some(matched) = matched.filter(|&m| m != played) {
            Choice::Play(matched)
        } else {
            Choice::Observe
        }
    }

    /// True when `summary` missed by more than a drift of the rig since the last episode
    /// explains: a beat heard more or less, or attacks [`DRIFT_MISS_FACTOR`] times the bound off.
    fn beyond_drift(&self, summary: &EpisodeSummary) -> bool {
        let (error_ms, bound_ms) = match self.criterion.attack_error_ms_max {
            Some(bound_ms) => (summary.attack_error_ms, bound_ms),
            None => (summary.onset_error_ms, self.criterion.onset_error_ms_max),
        };
        summary.beat_count != summary.reference_beat_count
            || error_ms.is_nan()
            || error_ms > DRIFT_MISS_FACTOR * bound_ms
    }
}

/// What the tracker does after an episode.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Choice {
    /// Play the same plan again, learning nothing from the episode.
    Keep,
    /// Play this plan (the last that matched) next, learning nothing from the episode.
    Play(ScriptedTap),
    /// Learn from the episode, and play the plan the calibration then sets.
    Observe,
}

#[cfg(test)]
mod tests {
    use shared::config::Settings;

    use super::*;
    use crate::script::TapKind;
    use crate::warm_start::plan::tests::{bundled, fit};

    /// A tracker of the bundled-style single tap from a rig fit.
    fn tracker() -> PlanTracker {
        let settings = Settings::default();
        let criterion = settings.success.criterion();
        let (reference, aim) = bundled(TapKind::Single);
        let calibrator = Calibrator::new(&reference, &aim, &settings.control, criterion)
            .unwrap()
            .starting_from(&fit());
        PlanTracker {
            calibrator,
            criterion,
            matched: None,
            held: false,
        }
    }

    fn episode(beats: u32, attack_error_ms: f32) -> EpisodeSummary {
        EpisodeSummary {
            beat_count: beats,
            reference_beat_count: 1,
            onset_error_ms: 0.0,
            attack_error_ms,
            peak_error_db: 0.0,
            ..EpisodeSummary::default()
        }
    }

    #[test]
    fn a_matched_plan_is_moved_after_a_drift_and_kept_once_after_a_fault() {
        let mut sut = tracker();
        // Before any match, every miss is learnt from.
        assert_eq!(sut.choose(&episode(2, 1.0)), Choice::Observe);
        assert_eq!(sut.choose(&episode(1, 1.0)), Choice::Observe);
        // A miss by a few milliseconds is a drift: learnt from.
        assert_eq!(sut.choose(&episode(1, 7.0)), Choice::Observe);
        assert_eq!(sut.choose(&episode(1, 1.0)), Choice::Observe);
        // A lost beat, or attacks far off, from a plan that just matched: kept once, then
        // learnt from if it misses again.
        assert_eq!(sut.choose(&episode(0, f32::NAN)), Choice::Keep);
        assert_eq!(sut.choose(&episode(1, 30.0)), Choice::Observe);
    }

    #[test]
    fn a_moved_plan_that_misses_gives_way_to_the_last_that_matched() {
        let mut sut = tracker();
        let matched = *sut.calibrator.script();
        assert_eq!(sut.choose(&episode(1, 1.0)), Choice::Observe);
        let moved = ScriptedTap {
            starts_s: matched.starts_s.map(|s| s + 0.01),
            ..matched
        };
        sut.calibrator.play_next(moved);
        assert_eq!(sut.choose(&episode(1, 8.0)), Choice::Play(matched));
    }
}
