//! A training run on a started [`Session`]: which policy plays, when the controller waits for
//! the learner, and when the warm start runs again ([`train`], by a [`TrainingPlan`]).
//!
//! - [`session`]: [`Session`], the started loop and its scorers; [`reference_heard_on`].
//! - [`player`]: [`EpisodePlayer`], episodes within the budget, counted in a [`TrainSummary`].
//! - [`warm_start`]: the warm start's probes ([`warm_start::calibrate`]) and demonstrations
//!   ([`warm_start::demonstrate`]).
//! - [`refresh`]: [`refresh::MatchWindow`], whether the policy still matches.
//! - [`held_out_check`]: [`HeldOutCheck`], references the run never trains on, played every
//!   few policy versions.
//! - [`setup`], [`launch`] and [`run_dir`]: a run from a command's [`setup::TrainOptions`],
//!   launched in steps the command prints between ([`launch::PreparedRun`]), its files in a
//!   [`run_dir::RunDir`].
//!
//! # The run
//! 1. **The first policy.** The controller never plays weights nobody trained. With the warm
//!    start, it plays the probes and the demonstrations, then holds the finger at rest until
//!    the learner's clone of them arrives ([`WeightsOrigin::Clone`]); a clone that does not
//!    come is asked for again by playing the demonstrations once more. Without it, it holds the
//!    finger at rest until the learner's first policy arrives, unless the run started from a
//!    policy file. In lockstep mode it first waits for the learner's first weights, so the
//!    learner listens before the probes play.
//! 2. **Policy episodes**, one after the other, newer weights swapped in between them. In
//!    lockstep mode ([`LearnerPace::Lockstep`], for a simulated rig faster than the learner)
//!    the controller waits at rest after every rollout until the next policy arrives; freely
//!    ([`LearnerPace::Free`], a real hand, slower than the learner) it never waits.
//! 3. **The held-out check**, if the run has one: before a policy episode, a policy at least
//!    `every_versions` versions newer than the last checked first plays the held-out
//!    references on a simulated copy of the rig ([`HeldOutCheck`]).
//! 4. **The refresh.** When too few of the policy's last episodes match the reference
//!    (`warm_start.refresh_*`), the warm start runs again from its last fit, as in 1.
//!
//! A wait gives up with an error after [`TrainingPlan::learner_timeout_ns`] of wall time.

pub mod held_out_check;
pub mod launch;
pub mod player;
pub mod refresh;
pub mod run_dir;
pub mod session;
pub mod setup;
pub mod warm_start;

use anyhow::bail;
use shared::msg::{EpisodeFlags, SuccessCriterion, WeightsOrigin};

use crate::clock::MonotonicClock;
use crate::control::scoring::WeightsSource;
use crate::control::{EpisodeReport, ScriptRole, ScriptedEpisode};
use crate::policy_slot::PolicySlot;
use crate::script::ScriptedTap;
pub use held_out_check::HeldOutCheck;
pub use player::{EpisodePlayer, TrainSummary};
use refresh::MatchWindow;
pub use session::{Played, ScoredReference, Session, reference_heard_on};
use warm_start::WarmStart;

/// Start of the pad-finding probe's stroke (s).
const PAD_PROBE_START_S: f64 = 0.2;

/// How long the controller waits for a clone before playing the demonstrations again (ns): a
/// clone takes a few seconds, so a learner that started late or restarted missed them.
const DEMONSTRATE_AGAIN_AFTER_NS: u64 = 20_000_000_000;

/// Where a run says what it does: a progress display, a log, a test.
pub trait TrainingObserver {
    /// One line about the run (a probe, a wait, a refit).
    fn note(&self, line: &str);
    /// One played episode, judged by `criterion`.
    fn episode(&self, report: &EpisodeReport, criterion: &SuccessCriterion);
}

/// How the controller keeps pace with the learner.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LearnerPace {
    /// Waits at rest after every rollout of `rollout_steps` clean transitions until the next
    /// policy arrives, so every episode is played by the newest policy (a simulated rig, far
    /// faster than the learner).
    Lockstep {
        /// Clean transitions per learner rollout (`ppo.n_steps`).
        rollout_steps: u64,
    },
    /// Never waits once trained weights play: newer ones are swapped in between episodes as
    /// they arrive (a real hand, slower than the learner).
    Free,
}

/// What a training run plays by.
#[derive(Debug)]
pub struct TrainingPlan {
    /// Episodes to play, every one the hand played (none: until stopped).
    pub episodes: Option<u64>,
    /// Lockstep or free.
    pub pace: LearnerPace,
    /// The warm start, if the run has one.
    pub warm_start: Option<WarmStart>,
    /// The run starts from a policy file: it plays from the first episode.
    pub starts_from_policy_file: bool,
    /// Longest wall-clock wait for the learner's next policy (ns).
    pub learner_timeout_ns: u64,
    /// Held-out references played every few policy versions, if any.
    pub held_out: Option<HeldOutCheck>,
}

/// Plays the run `plan` describes on `session`, taking the learner's weights from `weights`.
pub fn train(
    session: &mut Session,
    weights: &mut dyn WeightsSource,
    mut plan: TrainingPlan,
    observer: &dyn TrainingObserver,
) -> anyhow::Result<TrainSummary> {
    let mut run = Run {
        player: EpisodePlayer::new(weights, plan.episodes),
        pace: plan.pace,
        timeout_ns: plan.learner_timeout_ns,
        observer,
    };
    let window_len = plan
        .warm_start
        .as_ref()
        .map_or(0, |w| w.settings.refresh_window_episodes as usize);
    if let LearnerPace::Lockstep { .. } = run.pace
        && !plan.starts_from_policy_file
    {
        run.observer
            .note("lockstep: waiting for the learner's first policy");
        run.wait_for(session, "the learner's first policy", |slot| {
            slot.version() > 0
        })?;
    }
    if plan.warm_start.is_none() && session.control.needs_pad() {
        run.find_pad(session)?;
    }
    match plan.warm_start.as_mut() {
        Some(warm) => run.warm_up(session, warm)?,
        None if !plan.starts_from_policy_file && session.control.policy().version() == 0 => {
            run.observer
                .note("waiting at rest for the learner's first policy");
            run.wait_for(session, "the learner's first policy", |slot| {
                slot.version() > 0
            })?;
        }
        None => {}
    }
    run.play_policy(
        session,
        (plan.warm_start.as_mut(), plan.held_out.as_mut()),
        MatchWindow::new(window_len),
    )?;
    let mut summary = run.player.into_summary();
    summary.rig_fit = plan
        .warm_start
        .as_ref()
        .and_then(|warm| warm.calibrator.rig_fit());
    Ok(summary)
}

/// A run in progress.
struct Run<'a, 'w> {
    player: EpisodePlayer<'w>,
    pace: LearnerPace,
    timeout_ns: u64,
    observer: &'a dyn TrainingObserver,
}

impl Run<'_, '_> {
    /// Policy episodes until the budget is spent or a stop is requested, with the held-out
    /// checks, the refresh and the lockstep waits.
    fn play_policy(
        &mut self,
        session: &mut Session,
        (mut warm_start, mut held_out): (Option<&mut WarmStart>, Option<&mut HeldOutCheck>),
        mut window: MatchWindow,
    ) -> anyhow::Result<()> {
        let mut clean_steps_since_swap = 0_u64;
        let mut version_noted = session.control.policy().version();
        while self.player.may_play() {
            let version_before = session.control.policy().version();
            if let Some(check) = held_out.as_deref_mut()
                && check.is_due(version_before)
            {
                let result = check.run(
                    session.control.policy(),
                    self.player.summary().episodes,
                    session.stop_flag(),
                )?;
                self.observer.note(&result.line());
            }
            if let Some(report) = self.player.play_one(session, self.observer)? {
                window.push(report.summary.judge(session.criterion()).success);
                if EpisodeFlags(report.summary.flags).is_clean() {
                    clean_steps_since_swap += u64::from(report.recorded_steps);
                }
            }
            if self.note_swap(session, &mut version_noted) {
                clean_steps_since_swap = 0;
            }
            if !self.player.may_play() {
                break;
            }
            if let Some(warm) = warm_start.as_deref_mut()
                && let Some(share) = window.share()
                && share < warm.settings.refresh_success_below
            {
                self.observer.note(&format!(
                    "warm start: the policy matched the reference in {:.0} % of its last {} \
                     episodes; fitting the script again",
                    share * 100.0,
                    warm.settings.refresh_window_episodes
                ));
                window.clear();
                self.player.count_refit();
                self.warm_up(session, warm)?;
                clean_steps_since_swap = 0;
                continue;
            }
            if let LearnerPace::Lockstep { rollout_steps } = self.pace
                && clean_steps_since_swap >= rollout_steps
                && session.control.policy().version() == version_before
            {
                self.wait_for(session, "the learner's next policy", |slot| {
                    slot.version() > version_before
                })?;
            }
            if self.note_swap(session, &mut version_noted) {
                clean_steps_since_swap = 0;
            }
        }
        Ok(())
    }

    /// Says so when the policy playing is no longer the version last noted, as soon as the
    /// swap is seen (before a stop can end the run), and returns whether it was.
    fn note_swap(&self, session: &Session, version_noted: &mut u64) -> bool {
        let version = session.control.policy().version();
        if version == *version_noted {
            return false;
        }
        *version_noted = version;
        self.observer
            .note(&format!("policy version {version} swapped in"));
        true
    }

    /// Plays one probe, a full-speed stroke from rest to the upper joint limit, so the finger
    /// stops against the pad and the loop knows where it is (pad-relative actions).
    fn find_pad(&mut self, session: &mut Session) -> anyhow::Result<()> {
        let control = session.control.config().safety;
        let probe = ScriptedEpisode {
            script: ScriptedTap::single_stroke_between(
                control.rest_angle_rad,
                control.angle_max_rad,
                PAD_PROBE_START_S,
                control.velocity_limit_rad_s,
            ),
            noise_rad: 0.0,
            role: ScriptRole::Probe,
        };
        while self.player.may_play() && session.control.needs_pad() {
            let played = warm_start::play_scripted(session, &mut self.player, self.observer, probe);
            if played?.is_none() {
                continue;
            }
            match session.control.pad_contact().estimate_rad() {
                Some(pad_rad) => self
                    .observer
                    .note(&format!("the finger found the pad at {pad_rad:.3} rad")),
                None => bail!(
                    "a full-speed stroke to the upper joint limit never stopped against the \
                     pad: is the pad within the finger's reach?"
                ),
            }
        }
        Ok(())
    }

    /// The warm start: probes, the policy's labelled episodes, demonstrations, and the wait at
    /// rest for their clone, playing the demonstrations again when the clone is long in coming.
    fn warm_up(&mut self, session: &mut Session, warm: &mut WarmStart) -> anyhow::Result<()> {
        warm_start::calibrate(session, &mut self.player, self.observer, warm)?;
        warm_start::label(session, &mut self.player, self.observer, warm)?;
        let version_before = session.control.policy().newest_version();
        let give_up_ns = MonotonicClock::read_ns().saturating_add(self.timeout_ns);
        loop {
            if warm_start::demonstrate(session, &mut self.player, self.observer, warm)? == 0 {
                return Ok(());
            }
            self.observer
                .note("warm start: waiting at rest for the learner's clone of the demonstrations");
            let is_clone = |slot: &PolicySlot| {
                slot.version() > version_before && slot.origin() == WeightsOrigin::Clone
            };
            let again_ns = MonotonicClock::read_ns().saturating_add(DEMONSTRATE_AGAIN_AFTER_NS);
            match self.rest_until(session, is_clone, again_ns.min(give_up_ns)) {
                Wait::Arrived | Wait::Stopped => return Ok(()),
                Wait::TimedOut if MonotonicClock::read_ns() >= give_up_ns => bail!(
                    "no clone of the warm start's demonstrations arrived from the learner within \
                     {} s",
                    self.timeout_ns / 1_000_000_000
                ),
                Wait::TimedOut => self.observer.note(
                    "warm start: no clone yet; playing the demonstrations again for the learner",
                ),
            }
        }
    }

    /// Holds the finger at rest until the policy in use satisfies `arrived`; an error after the
    /// learner timeout, naming `what` was awaited.
    fn wait_for(
        &mut self,
        session: &mut Session,
        what: &str,
        arrived: impl Fn(&PolicySlot) -> bool,
    ) -> anyhow::Result<()> {
        let give_up_ns = MonotonicClock::read_ns().saturating_add(self.timeout_ns);
        match self.rest_until(session, arrived, give_up_ns) {
            Wait::Arrived | Wait::Stopped => Ok(()),
            Wait::TimedOut => bail!(
                "{what} did not arrive within {} s",
                self.timeout_ns / 1_000_000_000
            ),
        }
    }

    /// Rests one period at a time, polling for weights, until `arrived`, a stop request or the
    /// wall-clock time `give_up_ns`.
    fn rest_until(
        &mut self,
        session: &mut Session,
        arrived: impl Fn(&PolicySlot) -> bool,
        give_up_ns: u64,
    ) -> Wait {
        loop {
            if arrived(session.control.policy()) {
                return Wait::Arrived;
            }
            if session.stop_flag().is_stop_requested() {
                self.player.note_stopped();
                return Wait::Stopped;
            }
            if MonotonicClock::read_ns() >= give_up_ns {
                return Wait::TimedOut;
            }
            session.rest_one_period(self.player.weights());
        }
    }
}

/// How a wait at rest ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Wait {
    /// What was awaited arrived.
    Arrived,
    /// A stop was requested.
    Stopped,
    /// The wall-clock limit passed.
    TimedOut,
}
