//! The warm start: before PPO, fit the scripted tap to the reference on the rig and
//! demonstrate it to the learner (`[warm_start]` in the settings; off in paper mode).
//!
//! - [`calibrator`]: [`calibrator::Calibrator`], which moves each stroke's start and speed after
//!   every probe episode until the rig's tap matches the reference, timing each stroke with
//!   [`crate::score::attack`] and aiming it with [`crate::score::aim`].
//! - [`rig_fit`]: [`RigFit`], the rig's loudness and lead models a finished calibration
//!   measured, which later warm starts on the same rig start from.
//! - [`plan`](mod@plan): [`plan()`], the script a rig fit puts at a reference's beats before any
//!   probe, which a `plan_offset` policy's actions are offsets from.
//!
//! The `train` command plays the probes and then the demonstrations through the control loop
//! ([`crate::control::ControlLoop::set_script`]), so the learner gets them as ordinary
//! transitions, flagged `SCRIPTED` (probes: never trained on) or `SCRIPTED | DEMONSTRATION`
//! (demonstrations: cloned into the actor).

pub mod calibrator;
pub mod plan;
pub mod rig_fit;

pub use calibrator::{CalibrationError, CalibrationState, Calibrator, ProbeOutcome};
pub use plan::plan;
pub use rig_fit::{RIG_FIT_FILE, RigFit, RigFitError};
