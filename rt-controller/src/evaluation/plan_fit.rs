//! The fine-tune of a `plan_offset` policy (`tap --fine-tune N` with `control.action_mode =
//! "plan_offset"`): [`Evaluation::calibrate_plan`] fits the plan the policy's actions are
//! offsets from to the reference on the rig, and the policy is then judged on that plan.
//!
//! The plan starts as the script the rig fit puts at the reference's beats
//! ([`crate::warm_start::plan()`]). The warm start's calibration probes ([`Calibrator`]) then
//! move each stroke's start and speed after every probe until two in a row match the
//! reference, or the episodes run out. No learner takes part: the policy's weights stay as they
//! are, and what the probes learned of this rig and reference lives in the plan.

use anyhow::Context;

use super::{Evaluation, EvaluationObserver, RigSession, play_one};
use crate::control::{ScriptRole, ScriptedEpisode};
use crate::training::warm_start::describe_probe;
use crate::warm_start::{CalibrationError, CalibrationState, Calibrator, RigFit};

/// The plan the probes fitted, and how far they got.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanCalibration {
    /// The calibration they ended on: the fitted plan (its `script`), and the lags and aims
    /// that `--track-plan` goes on from.
    pub state: CalibrationState,
    /// Probes played.
    pub probes: u64,
    /// The last two probes matched the reference.
    pub calibrated: bool,
}

impl Evaluation<'_> {
    /// A calibration of the plan `fit` gives the reference as `rig` hears it, judged by the
    /// settings' success criterion.
    pub fn plan_calibrator(
        &self,
        rig: &RigSession,
        fit: &RigFit,
    ) -> Result<Calibrator, CalibrationError> {
        Ok(Calibrator::new(
            self.reference,
            rig.session.reference_aim(),
            &self.settings.control,
            self.settings.success.criterion(),
        )?
        .starting_from(fit))
    }

    /// Plays at most `episodes` calibration probes on the training rig of `seed`, starting
    /// from the plan `fit` gives, telling `observer` about each; returns the plan they fitted.
    pub fn calibrate_plan(
        &self,
        seed: u64,
        episodes: u64,
        fit: &RigFit,
        observer: &dyn EvaluationObserver,
    ) -> anyhow::Result<PlanCalibration> {
        let mut rig = self.session_on(seed, false, 0)?;
        let mut calibrator = self
            .plan_calibrator(&rig, fit)
            .context("fitting the plan to the reference")?;
        let mut probes = 0;
        let played = (|| {
            while probes < episodes && !calibrator.is_done() {
                rig.session.control.set_script(Some(ScriptedEpisode {
                    script: *calibrator.script(),
                    noise_rad: 0.0,
                    role: ScriptRole::Probe,
                }));
                let played = play_one(&mut rig);
                rig.session.control.set_script(None);
                let Some(report) = played? else {
                    break;
                };
                probes += 1;
                let pad_rad = rig
                    .session
                    .control
                    .pad_contact()
                    .estimate_rad()
                    .map(f64::from);
                let outcome = calibrator
                    .observe(
                        rig.session.control.clip().episode_samples(),
                        &report.summary,
                        pad_rad,
                    )
                    .context("fitting the plan to the reference")?;
                observer.note(&format!(
                    "plan fine-tune: {}",
                    describe_probe(probes, &outcome)
                ));
            }
            anyhow::Ok(())
        })();
        let shutdown = rig.session.shutdown();
        played?;
        shutdown?;
        Ok(PlanCalibration {
            state: calibrator.state(),
            probes,
            calibrated: calibrator.is_done(),
        })
    }
}
