//! A `plan_offset` policy's plan following the rig while the policy plays (`tap --track-plan`):
//! [`PlanTracker`] hears every judged episode and moves the plan for the next one.
//!
//! A rig drifts from episode to episode (a pad that settles, a motor that warms), and a plan
//! fitted once, by the rig fit or by a fine-tune's probes, falls behind it (`policies/README.md`
//! has the figures). The tracker goes on with the warm start's calibration
//! ([`Calibrator::observe`]) through the judged episodes: each one's sound measures the rig's lag
//! and loudness again, and after an episode that missed the reference, the strokes it missed
//! with are moved as after a probe. An episode that matched leaves the plan as it is.
//!
//! The first episode plays the plan as given, so it is the zero-shot figure; what the later
//! ones learn is of the rig, from the policy's own episodes, and no weight changes.

use anyhow::Context;

use super::{Evaluation, RigSession};
use crate::control::EpisodeReport;
use crate::warm_start::{Calibrator, RigFit};

/// The calibration that follows the rig through a `plan_offset` policy's judged episodes.
#[derive(Debug)]
pub struct PlanTracker {
    calibrator: Calibrator,
}

impl PlanTracker {
    /// A tracker of the plan `rig` plays, planned from `fit` (or the evaluation's fitted plan).
    pub fn new(evaluation: &Evaluation, rig: &RigSession, fit: &RigFit) -> anyhow::Result<Self> {
        let mut calibrator = Calibrator::new(
            evaluation.reference,
            rig.session.reference_aim(),
            &evaluation.settings.control,
            evaluation.settings.success.criterion(),
        )
        .context("following the rig with the plan")?
        .starting_from(fit);
        if let Some(plan) = evaluation.fitted_plan {
            calibrator = calibrator.playing(plan);
        }
        Ok(Self { calibrator })
    }

    /// Hears the episode `report` that `rig` just played, and sets the plan of its next one.
    pub fn follow(&mut self, rig: &mut RigSession, report: &EpisodeReport) -> anyhow::Result<()> {
        let control = &mut rig.session.control;
        let pad_rad = control.pad_contact().estimate_rad().map(f64::from);
        self.calibrator
            .observe(control.clip().episode_samples(), &report.summary, pad_rad)
            .context("following the rig with the plan")?;
        control.set_plan(*self.calibrator.script());
        Ok(())
    }
}
