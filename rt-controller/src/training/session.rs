//! [`Session`]: a started control loop on a [`Rig`] with the scorers for its reference, or for
//! each of several ([`Session::add_references`], a [`ScoredReference`] each), which plays
//! episodes one at a time ([`Session::play`]), holds the finger at rest between them
//! ([`Session::rest_one_period`]) and shuts the hand down ([`Session::shutdown`]); and
//! [`reference_heard_on`], the reference as the rig's microphone hears it.
//!
//! # Several references
//! A session given more references plays them in turn, one per episode: episode `e` (the
//! loop's episode number) plays reference `e mod n`, the session's own first. Each is scored
//! once, when added; between episodes the session trades what it holds (the scorers and the
//! tracks the observation looks ahead into) for the next one's, so the switch moves buffers
//! built ahead of time and allocates nothing.

use anyhow::{Context, bail};
use shared::config::{ActionMode, Settings};
use shared::msg::SuccessCriterion;
use shared::reference::ReferenceTap;

use crate::audio::AudioSource;
use crate::clock::{Clock, MonotonicClock};
use crate::control::scoring::WeightsSource;
use crate::control::{
    ControlLoop, EpisodeReport, Hooks, LoopConfig, ReferenceTracks, ResetFailure,
};
use crate::hand::Hand;
use crate::ipc::publisher::Outbox;
use crate::policy_slot::PolicySlot;
use crate::rig::{Rig, RigClock};
use crate::score::aim::ReferenceAim;
use crate::score::{AmplitudeScorer, ModeScorer, tap_scorers};
use crate::shutdown::StopFlag;
use crate::sim::SimEpisodes;
use crate::warm_start::{RigFit, plan};

/// Resets that may fail in a row before the command gives up.
pub const MAX_RESET_FAILURES: u32 = 3;

/// Wall time a fast simulated rig waits per period at rest (ns): its own clock jumps, so the
/// wall clock paces the wait for a learner instead of a busy loop.
const SIMULATED_REST_WALL_NS: u64 = 2_000_000;

/// The reference as the rig's microphone hears it: with a simulated microphone and
/// `sim.reference_through_rig`, its level moves by the session's human-tap offset
/// ([`Rig::simulated_reference_offset_db`]) less the gain it was recorded at
/// (`sim.reference_gain_db`; samples clipped to full scale); otherwise as it
/// is. Also returns the offset applied (dB), if any.
pub fn reference_heard_on(
    rig: &Rig,
    settings: &Settings,
    reference: ReferenceTap,
) -> anyhow::Result<(ReferenceTap, Option<f64>)> {
    let offset_db = match rig.simulated_reference_offset_db {
        Some(rig_db) if settings.sim.reference_through_rig => {
            rig_db - settings.sim.reference_gain_db
        }
        _ => return Ok((reference, None)),
    };
    if offset_db == 0.0 {
        return Ok((reference, None));
    }
    let gain = 10f64.powf(offset_db / 20.0) as f32;
    let samples: Vec<f32> = reference
        .samples()
        .iter()
        .map(|x| (x * gain).clamp(-1.0, 1.0))
        .collect();
    let control = &settings.control;
    let heard =
        ReferenceTap::from_samples(&samples, control.control_hz, control.episode_duration_s)
            .context("moving the reference to the simulated microphone's level")?;
    Ok((heard, Some(offset_db)))
}

/// The line saying how far [`reference_heard_on`] moved the reference's level.
pub fn heard_offset_note(offset_db: f64) -> String {
    format!(
        "the simulated rig (its pad, room and microphone) hears the reference {offset_db:+.1} dB \
         from the WAV's level (sim.reference_through_rig)"
    )
}

/// A reference scored ahead of time: what a [`Session`] needs to play an episode against it.
pub struct ScoredReference {
    /// The per-step tracks the extended observation looks ahead into, and the strokes.
    pub tracks: ReferenceTracks,
    /// The per-step amplitude scorer (eq. 1).
    pub step_scorer: AmplitudeScorer,
    /// The episode-end scorer (eq. 2-4, the match).
    pub episode_scorer: ModeScorer,
}

impl ScoredReference {
    /// Scores `reference` for episodes of `settings`, heard by an audio source at `audio_hz`;
    /// in `plan_offset` mode also plans its script from `rig_fit`, which that mode needs.
    pub fn new(
        settings: &Settings,
        reference: &ReferenceTap,
        audio_hz: u32,
        rig_fit: Option<&RigFit>,
    ) -> anyhow::Result<Self> {
        let criterion = settings.success.criterion();
        let (step_scorer, episode_scorer) = tap_scorers(
            &settings.reward,
            &criterion,
            reference,
            audio_hz,
            settings.control.steps_per_episode() as usize,
        )
        .context("scoring against the reference")?;
        let aim = episode_scorer.reference_aim();
        let plan = if settings.control.action_mode == ActionMode::PlanOffset {
            let Some(fit) = rig_fit else {
                bail!(
                    "`control.action_mode` = \"plan_offset\" plays the policy's actions as \
                     offsets from the script a rig fit plans for the reference: give the rig's \
                     fit with --rig-fit (RUN_DIR/rig-fit.toml of a finished warm start on it)"
                );
            };
            Some(
                plan(reference, aim, &settings.control, criterion, fit)
                    .context("planning the script the policy's actions are offsets from")?,
            )
        } else {
            None
        };
        let tracks = ReferenceTracks::from_reference(reference)
            .with_strokes(aim)
            .with_plan(plan);
        Ok(Self {
            tracks,
            step_scorer,
            episode_scorer,
        })
    }
}

/// The control loop of a command, on any rig.
pub type RigLoop = ControlLoop<Box<dyn Hand>, Box<dyn AudioSource>, RigClock>;

/// What one call of [`Session::play`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Played {
    /// An episode ran (possibly cut short by a stop request: see `report.stopped`).
    Episode(EpisodeReport),
    /// The reset failed (reported, not retried here); the count in a row is below the limit.
    ResetFailed(ResetFailure),
    /// A stop was requested before the episode began.
    Stopped,
}

/// A started loop, its scorers and the simulated world, if any.
pub struct Session {
    /// The loop.
    pub control: RigLoop,
    /// The simulated world, when part of the rig is simulated.
    pub world: Option<SimEpisodes>,
    step_scorer: AmplitudeScorer,
    episode_scorer: ModeScorer,
    /// Every reference the session plays in turn, the one in play as `None` (the session holds
    /// its parts); empty for a session of one reference.
    references: Vec<Option<ScoredReference>>,
    /// Index in `references` of the reference in play.
    playing: usize,
    criterion: SuccessCriterion,
    stop: StopFlag,
    reset_failures: u32,
}

impl std::fmt::Debug for Session {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Session")
            .field("episode", &self.control.episode_number())
            .field("world", &self.world)
            .field("reset_failures", &self.reset_failures)
            .finish_non_exhaustive()
    }
}

impl Session {
    /// Builds the loop on `rig` with `config` and `policy` for the `scored` reference, and
    /// starts it (hand connected and active, microphone running).
    pub fn start(
        rig: Rig,
        settings: &Settings,
        scored: ScoredReference,
        mut config: LoopConfig,
        policy: PolicySlot,
        outbox: Outbox,
        stop: StopFlag,
    ) -> anyhow::Result<Self> {
        config.reference = scored.tracks;
        let audio_hz = rig.audio.sample_rate_hz();
        if audio_hz != settings.control.sample_rate_hz {
            bail!(
                "the audio input delivers {audio_hz} Hz but `control.sample_rate_hz` = {}",
                settings.control.sample_rate_hz
            );
        }
        let mut control = ControlLoop::new(rig.hand, rig.audio, rig.clock, config, policy, outbox)
            .context("building the control loop")?;
        control
            .start()
            .context("starting the hand and the microphone")?;
        Ok(Self {
            control,
            world: rig.world,
            step_scorer: scored.step_scorer,
            episode_scorer: scored.episode_scorer,
            references: Vec::new(),
            playing: 0,
            criterion: settings.success.criterion(),
            stop,
            reset_failures: 0,
        })
    }

    /// Adds `references`, played in turn after the session's own from the next episode on (see
    /// the module's section); each is scored now, for the episodes of `settings` (planned from
    /// `rig_fit` in `plan_offset` mode).
    pub fn add_references(
        &mut self,
        settings: &Settings,
        references: &[ReferenceTap],
        rig_fit: Option<&RigFit>,
    ) -> anyhow::Result<()> {
        let audio_hz = self.control.audio().sample_rate_hz();
        if self.references.is_empty() {
            self.references.push(None);
        }
        for reference in references {
            let scored = ScoredReference::new(settings, reference, audio_hz, rig_fit)?;
            self.references.push(Some(scored));
        }
        Ok(())
    }

    /// How many references the session plays in turn (1 for a session of one).
    pub fn reference_count(&self) -> usize {
        self.references.len().max(1)
    }

    /// Index of the reference in play (0: the session's own).
    pub fn reference_in_play(&self) -> usize {
        self.playing
    }

    /// Puts reference `index` in play, trading the session's scorers and the loop's tracks for
    /// its own (moves only); an index out of range, or tracks the loop refuses, change nothing.
    fn play_reference(&mut self, index: usize) {
        if index == self.playing {
            return;
        }
        let Some(mut next) = self.references.get_mut(index).and_then(Option::take) else {
            return;
        };
        let back_to = if self.control.swap_reference(&mut next.tracks) {
            std::mem::swap(&mut self.step_scorer, &mut next.step_scorer);
            std::mem::swap(&mut self.episode_scorer, &mut next.episode_scorer);
            std::mem::replace(&mut self.playing, index)
        } else {
            index
        };
        if let Some(slot) = self.references.get_mut(back_to) {
            *slot = Some(next);
        }
    }

    /// The reference's strokes and where they are aimed, as the episode scorer measured them.
    pub fn reference_aim(&self) -> &ReferenceAim {
        self.episode_scorer.reference_aim()
    }

    /// Aims eq. 3 at `attacks_s`, where the warm start found the rig's own tap best placed
    /// ([`ModeScorer::aim_at`]).
    pub fn aim_attacks(&mut self, attacks_s: &[f64]) {
        self.episode_scorer.aim_at(attacks_s);
    }

    /// When an episode matches the reference (`[success]`).
    pub fn criterion(&self) -> &SuccessCriterion {
        &self.criterion
    }

    /// The stop flag the session checks.
    pub fn stop_flag(&self) -> &StopFlag {
        &self.stop
    }

    /// Plays one episode: begins it in the simulated world, resets, runs the steps, scores and
    /// publishes, then polls `weights` and swaps. Fails after [`MAX_RESET_FAILURES`] failed
    /// resets in a row.
    pub fn play(&mut self, weights: Option<&mut dyn WeightsSource>) -> anyhow::Result<Played> {
        if self.stop.is_stop_requested() {
            return Ok(Played::Stopped);
        }
        let episode = self.control.episode_number() as usize;
        self.play_reference(episode % self.reference_count());
        if let Some(world) = &self.world {
            world.begin_episode();
        }
        let mut hooks = Hooks {
            step_scorer: &mut self.step_scorer,
            episode_scorer: &mut self.episode_scorer,
            weights: match weights {
                Some(source) => Some(&mut *source),
                None => None,
            },
        };
        match self.control.run_episode(&mut hooks, &self.stop) {
            Ok(report) => {
                self.reset_failures = 0;
                Ok(Played::Episode(report))
            }
            Err(ResetFailure::Stopped) => Ok(Played::Stopped),
            Err(failure) => {
                self.reset_failures += 1;
                if self.reset_failures >= MAX_RESET_FAILURES {
                    bail!(
                        "the reset failed {} times in a row: {failure}",
                        self.reset_failures
                    );
                }
                Ok(Played::ResetFailed(failure))
            }
        }
    }

    /// Waits one control period between episodes, then polls `weights` and swaps newer ones in.
    /// A hand on the wall clock's time is held at rest for the period, keeping its link alive. A
    /// simulated rig running faster than real time pauses instead: its world stands still while
    /// the wall clock waits a little, so a wait for the learner neither spins nor moves the
    /// simulated time, and what the run plays next does not depend on how long the learner took.
    pub fn rest_one_period(&mut self, weights: &mut dyn WeightsSource) {
        if self.control.clock().is_simulated() {
            self.control.pause_at_rest();
            let mut wall = MonotonicClock;
            let now_ns = MonotonicClock::read_ns();
            wall.sleep_until_ns(now_ns.saturating_add(SIMULATED_REST_WALL_NS));
        } else {
            self.control.hold_rest(1);
        }
        self.control.swap_weights(Some(weights));
    }

    /// Walks the finger to rest, deactivates the hand (leaves API mode) and stops the
    /// microphone.
    pub fn shutdown(&mut self) -> anyhow::Result<()> {
        self.control
            .shutdown()
            .context("deactivating the hand at shutdown")
    }
}
