//! Judging a trained policy on a rig: [`Evaluation`] opens a session per rig (the training rig
//! as training left it, or a held-out one), checks that a rig can make the reference's level
//! ([`Evaluation::reach`]) and plays deterministic episodes ([`Evaluation::training_rig`],
//! [`held_out`]), telling an [`EvaluationObserver`] about each; [`summary`] holds the figures
//! ([`TapSummary`], [`EpisodeRow`], [`TapReport`]).
//!
//! # Fresh noise
//! A simulated rig draws every evaluation episode's noise from streams no training episode
//! uses (`SimWorld::use_evaluation_noise`), so a policy is never judged on the noise it was
//! trained on.

pub mod held_out;
pub mod plan_fit;
pub mod plan_tracking;
pub mod reach;
pub mod summary;

use anyhow::Context;
use shared::config::Settings;
use shared::msg::{EpisodeSummary, WeightsOrigin};
use shared::policy::{ActionMode, PolicyWeights};
use shared::reference::ReferenceTap;

use crate::clock::MonotonicClock;
use crate::control::{EpisodeReport, LoopConfig};
use crate::ipc::publisher::Outbox;
use crate::policy_slot::PolicySlot;
use crate::rig::{AudioSpec, HandSpec, Pace, Rig};
use crate::shutdown::StopFlag;
use crate::training::session::heard_offset_note;
use crate::training::{Played, ScoredReference, Session, reference_heard_on};
use crate::warm_start::{CalibrationState, RigFit};

pub use held_out::{HeldOut, HeldOutRig};
pub use plan_fit::PlanCalibration;
pub use plan_tracking::PlanTracker;
pub use reach::Reach;
pub use summary::{EpisodeRow, FineTuneSummary, FittedPlan, TapReport, TapSummary};

/// Where an evaluation says what it does: the `tap` command's output, a test.
pub trait EvaluationObserver {
    /// Before each episode on a rig (`index` counts the rig's episodes from 0); `Ok(false)`
    /// ends the rig's episodes (the input ran out).
    fn before_episode(&self, index: usize) -> anyhow::Result<bool>;
    /// One played episode on `rig`, whose loop still holds the episode's clip.
    fn episode(&self, rig: &RigSession, report: &EpisodeReport) -> anyhow::Result<()>;
    /// One line about the evaluation (a rig's reach, a held-out rig's outcome).
    fn note(&self, line: &str);
}

/// The devices and settings an evaluation opens its sessions with.
#[derive(Debug, Clone)]
pub struct Evaluation<'a> {
    /// The settings the policy was trained with.
    pub settings: &'a Settings,
    /// The hand.
    pub hand: &'a HandSpec,
    /// The microphone.
    pub audio: &'a AudioSpec,
    /// The simulated rig's pace.
    pub pace: Pace,
    /// The reference as loaded, before a rig hears it.
    pub reference: &'a ReferenceTap,
    /// The policy and its version.
    pub policy: (&'a PolicyWeights, u64),
    /// Episodes played on each rig.
    pub episodes: u64,
    /// The rig fit a `plan_offset` policy's plan comes from (`None` in the other action modes).
    pub rig_fit: Option<&'a RigFit>,
    /// The calibration a `plan_offset` policy's fine-tune ended on
    /// ([`Evaluation::calibrate_plan`]): the policy plays on its plan instead of the one
    /// `rig_fit` gives, and `track_plan` goes on from it.
    pub fitted_calibration: Option<CalibrationState>,
    /// A `plan_offset` policy's plan follows the rig: after each judged episode it is fitted
    /// again from the episode's sound ([`PlanTracker`]).
    pub track_plan: bool,
    /// Ends the evaluation early.
    pub stop: StopFlag,
}

/// A session on one rig, with what its simulated part did to the reference.
#[derive(Debug)]
pub struct RigSession {
    /// The started session.
    pub session: Session,
    /// The outbox its episodes go to (detached: nothing is published).
    pub outbox: Outbox,
    /// How far the simulated rig moved the reference's level (dB), if it did.
    pub heard_offset_db: Option<f64>,
}

impl Evaluation<'_> {
    /// A session on the rig of `seed` (drawn when `draw_rig`), moved on by `after_episodes`
    /// played episodes, with evaluation noise, playing the policy's mean action.
    pub fn session_on(
        &self,
        seed: u64,
        draw_rig: bool,
        after_episodes: u64,
    ) -> anyhow::Result<RigSession> {
        let mut settings = self.settings.clone();
        settings.sim.draw_rig |= draw_rig;
        let rig = Rig::build(self.hand, self.audio, self.pace, &settings, seed)?;
        if let Some(world) = &rig.world {
            world.skip_episodes(after_episodes);
            world.use_evaluation_noise();
        }
        let (reference, heard_offset_db) =
            reference_heard_on(&rig, &settings, self.reference.clone())?;
        let config = LoopConfig::from_settings(
            &settings,
            &reference,
            MonotonicClock::read_ns(),
            seed,
            ActionMode::Deterministic,
        )?
        .with_rig_seed(rig.world.as_ref().map(|_| seed));
        let outbox = Outbox::detached(config.n_steps as usize + 2);
        let (weights, version) = self.policy;
        let policy = PolicySlot::new(weights.clone(), version, WeightsOrigin::Update);
        let mut scored = ScoredReference::new(
            &settings,
            &reference,
            rig.audio.sample_rate_hz(),
            self.rig_fit,
        )?;
        if let Some(fitted) = self.fitted_calibration
            && scored.tracks.plan.is_some()
        {
            scored.tracks.plan = Some(fitted.script);
        }
        let session = Session::start(
            rig,
            &settings,
            scored,
            config,
            policy,
            outbox.clone(),
            self.stop.clone(),
        )?;
        Ok(RigSession {
            session,
            outbox,
            heard_offset_db,
        })
    }

    /// Plays the episodes on the training rig of `seed`, moved on by `after_episodes` played
    /// episodes, after the full-speed probe, telling `observer` about each, and adds their rows
    /// to `rows`; fewer on a stop or when `observer` ends them.
    pub fn training_rig(
        &self,
        seed: u64,
        after_episodes: u64,
        observer: &dyn EvaluationObserver,
        rows: &mut Vec<EpisodeRow>,
    ) -> anyhow::Result<Vec<EpisodeSummary>> {
        let mut rig = self.session_on(seed, false, after_episodes)?;
        say_heard_offset(&rig, observer);
        // The full-speed probe finds the pad, as a lab touches it once before playing, and says
        // how loud the rig can tap.
        if let Some(reach) = self.reach(&mut rig)? {
            observer.note(&format!(
                "training rig: its full-speed tap peaks {:+.1} dB from the reference",
                reach.full_speed_peak_error_db
            ));
            if !reach.reachable {
                observer.note(&format!(
                    "training rig: {}",
                    reach::out_of_reach(
                        f64::from(reach.full_speed_peak_error_db),
                        "its full-speed tap"
                    )
                ));
            }
        }
        let played = self
            .plan_tracker(&rig)
            .and_then(|mut tracker| play(&mut rig, self.episodes, observer, tracker.as_mut()));
        let shutdown = rig.session.shutdown();
        let played = played?;
        shutdown?;
        let criterion = self.settings.success.criterion();
        rows.extend(played.iter().map(|e| EpisodeRow::of(e, seed, &criterion)));
        Ok(played)
    }

    /// The tracker of the plan `rig` plays, when the plan is to follow the rig and there is one.
    pub fn plan_tracker(&self, rig: &RigSession) -> anyhow::Result<Option<PlanTracker>> {
        match self.rig_fit {
            Some(fit)
                if self.track_plan && rig.session.control.config().reference.plan.is_some() =>
            {
                PlanTracker::new(self, rig, fit).map(Some)
            }
            _ => Ok(None),
        }
    }
}

/// Tells `observer` how far the simulated rig moved the reference's level, if it did.
fn say_heard_offset(rig: &RigSession, observer: &dyn EvaluationObserver) {
    if let Some(offset_db) = rig.heard_offset_db {
        observer.note(&heard_offset_note(offset_db));
    }
}

/// Plays up to `episodes` episodes on `rig`, telling `observer` about each, and `tracker` when
/// the plan follows the rig; stops early on a stop or when `observer` ends them.
pub fn play(
    rig: &mut RigSession,
    episodes: u64,
    observer: &dyn EvaluationObserver,
    mut tracker: Option<&mut PlanTracker>,
) -> anyhow::Result<Vec<EpisodeSummary>> {
    let mut played = Vec::new();
    while (played.len() as u64) < episodes {
        if !observer.before_episode(played.len())? {
            break;
        }
        let Some(report) = play_one(rig)? else {
            break;
        };
        observer.episode(rig, &report)?;
        if let Some(tracker) = tracker.as_deref_mut() {
            tracker.follow(rig, &report)?;
        }
        played.push(report.summary);
    }
    Ok(played)
}

/// Plays one episode on `rig`, retrying failed resets; `None` when a stop came first.
pub fn play_one(rig: &mut RigSession) -> anyhow::Result<Option<EpisodeReport>> {
    loop {
        match rig
            .session
            .play(None)
            .context("playing an evaluation episode")?
        {
            Played::Episode(report) => {
                while rig.outbox.queue().pop().is_some() {}
                return Ok((!report.stopped).then_some(report));
            }
            Played::ResetFailed(failure) => eprintln!("reset failed: {failure}; trying again"),
            Played::Stopped => return Ok(None),
        }
    }
}

#[cfg(test)]
mod tests {
    use shared::config::ControlSettings;

    use super::reach::full_speed_probe;
    use super::*;
    use crate::control::scoring::WeightsSource;
    use crate::ipc::weights::WeightsPoll;
    use crate::script::TapKind;
    use crate::sim::reference::{synthesize, to_float};

    /// The bundled-style single tap, as loaded.
    fn single_tap(settings: &Settings) -> ReferenceTap {
        let samples = to_float(&synthesize(TapKind::Single, 1));
        let control = &settings.control;
        ReferenceTap::from_samples(&samples, control.control_hz, control.episode_duration_s)
            .unwrap()
    }

    /// The samples the microphone heard in the full-speed probe, the first episode of `rig`.
    fn probe_clip(mut rig: RigSession, control: &ControlSettings) -> Vec<f32> {
        let clip = play_probe(&mut rig, control);
        rig.session.shutdown().unwrap();
        clip
    }

    /// Plays the full-speed probe on `rig`; returns the samples the microphone heard.
    fn play_probe(rig: &mut RigSession, control: &ControlSettings) -> Vec<f32> {
        rig.session
            .control
            .set_script(Some(full_speed_probe(control)));
        play_one(rig).unwrap().unwrap();
        rig.session.control.clip().episode_samples().to_vec()
    }

    /// The untrained weights of `settings`' layout.
    fn initial_weights(settings: &Settings) -> PolicyWeights {
        PolicyWeights::initial(
            crate::training::setup::initial_layout(settings),
            settings.ppo.seed,
        )
        .unwrap()
    }

    /// One episode of `weights` (version 1) per rig, on the fast simulated rig.
    fn one_episode_on_the_simulator<'a>(
        settings: &'a Settings,
        reference: &'a ReferenceTap,
        weights: &'a PolicyWeights,
    ) -> Evaluation<'a> {
        Evaluation {
            settings,
            hand: &HandSpec::Sim,
            audio: &AudioSpec::Sim,
            pace: Pace::Fast,
            reference,
            policy: (weights, 1),
            episodes: 1,
            rig_fit: None,
            fitted_calibration: None,
            track_plan: false,
            stop: StopFlag::new(),
        }
    }

    /// A learner that never publishes.
    struct SilentLearner;

    impl WeightsSource for SilentLearner {
        fn poll(&mut self, _now_ns: u64, _slot: &mut PolicySlot) -> WeightsPoll {
            WeightsPoll::Nothing
        }
    }

    /// The second probe of a session on a fast simulated rig, after `waits` periods of waiting
    /// at rest for weights that never come.
    fn probe_after_waiting(evaluation: &Evaluation, waits: u32) -> Vec<f32> {
        let control = &evaluation.settings.control;
        let mut rig = evaluation.session_on(1, false, 0).unwrap();
        play_probe(&mut rig, control);
        for _ in 0..waits {
            rig.session.rest_one_period(&mut SilentLearner);
        }
        probe_clip(rig, control)
    }

    #[test]
    fn a_wait_for_the_learner_does_not_move_a_fast_simulated_world() {
        let settings = Settings::default();
        let reference = single_tap(&settings);
        let weights = initial_weights(&settings);
        let evaluation = one_episode_on_the_simulator(&settings, &reference, &weights);
        // However long the learner takes, the next episode hears the same world: a lockstep run
        // plays the same episodes for the same seed.
        let after_short_wait = probe_after_waiting(&evaluation, 2);
        let after_long_wait = probe_after_waiting(&evaluation, 37);
        assert!(
            after_short_wait.iter().any(|&x| x != 0.0),
            "the probe is heard"
        );
        assert!(
            after_short_wait == after_long_wait,
            "the episode after a wait depends on its length"
        );
    }

    #[test]
    fn evaluation_episodes_hear_other_noise_than_the_training_episodes_of_the_same_rig() {
        let settings = Settings::default();
        let reference = single_tap(&settings);
        let weights = initial_weights(&settings);
        let evaluation = one_episode_on_the_simulator(&settings, &reference, &weights);
        let seed = 1;
        let evaluated = probe_clip(
            evaluation.session_on(seed, false, 0).unwrap(),
            &settings.control,
        );
        // The same rig and episode, started as training starts it: the training noise streams.
        let rig = Rig::build(&HandSpec::Sim, &AudioSpec::Sim, Pace::Fast, &settings, seed).unwrap();
        let (heard, _) = reference_heard_on(&rig, &settings, reference.clone()).unwrap();
        let config = LoopConfig::from_settings(
            &settings,
            &heard,
            MonotonicClock::read_ns(),
            seed,
            ActionMode::Deterministic,
        )
        .unwrap();
        let outbox = Outbox::detached(config.n_steps as usize + 2);
        let scored =
            ScoredReference::new(&settings, &heard, rig.audio.sample_rate_hz(), None).unwrap();
        let session = Session::start(
            rig,
            &settings,
            scored,
            config,
            PolicySlot::new(weights.clone(), 1, WeightsOrigin::Update),
            outbox.clone(),
            StopFlag::new(),
        )
        .unwrap();
        let trained = probe_clip(
            RigSession {
                session,
                outbox,
                heard_offset_db: None,
            },
            &settings.control,
        );
        assert!(evaluated.iter().any(|&x| x != 0.0), "the probe is heard");
        // A rig replays its streams exactly, so the difference is the streams' and nothing else.
        let evaluated_again = probe_clip(
            evaluation.session_on(seed, false, 0).unwrap(),
            &settings.control,
        );
        assert_eq!(evaluated, evaluated_again);
        assert_eq!(evaluated.len(), trained.len());
        let differing = evaluated
            .iter()
            .zip(&trained)
            .filter(|(a, b)| a != b)
            .count();
        assert!(
            differing > evaluated.len() / 2,
            "evaluation replays training noise: {differing} of {} samples differ",
            evaluated.len()
        );
    }
}
