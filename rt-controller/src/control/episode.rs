//! The episode lifecycle around the steps: [`ControlLoop::reset`] (finger still, room quiet),
//! [`ControlLoop::finish_episode`] (wait for the last window, score, publish),
//! [`ControlLoop::swap_weights`], [`ControlLoop::run_episode`] (all phases in order) and
//! [`ControlLoop::shutdown`].
//!
//! ```text
//! reset ──▶ T steps ──▶ tail (last window arrives) ──▶ score ──▶ publish ──▶ swap weights
//!   │ fails: reported (ResetFailure), never retried here
//! ```
//! Every phase ticks on the loop's absolute schedule and keeps commanding the hand, so the
//! hand link never idles. Nothing between the steps allocates in the loop itself; what the
//! scoring hooks do is theirs to document.

use shared::config::EndTermsAt;
use shared::msg::{EpisodeFlags, EpisodeSummary, NO_RIG_SEED, Phase};

use super::ControlLoop;
use super::scoring::{EpisodeScore, EpisodeScorer, RewardParts, StepScorer, WeightsSource};
use crate::audio::AudioSource;
use crate::clock::Clock;
use crate::hand::{Hand, HandError};
use crate::ipc::weights::WeightsPoll;
use crate::safety::TripReason;
use crate::script::MAX_STROKES;
use crate::shutdown::StopFlag;

/// When the reset phase counts the finger as still and the room as quiet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResetSpec {
    /// Largest measured joint speed of a still finger (rad/s).
    pub still_velocity_rad_s: f32,
    /// Largest distance of a still finger from the rest angle (rad).
    pub still_angle_tol_rad: f32,
    /// Windows quieter than this are quiet (dBFS).
    pub quiet_level_dbfs: f32,
    /// How long the finger must stay still, then the room quiet (ns).
    pub settle_ns: u64,
    /// Longest wait for a still finger (ns).
    pub still_timeout_ns: u64,
    /// Longest wait, after the finger is still, for a quiet room (ns).
    pub quiet_timeout_ns: u64,
}

/// Why a reset did not end with a still finger in a quiet room. `Copy`, no heap.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ResetFailure {
    /// The finger did not settle at rest within the timeout.
    #[error("the finger did not come to rest in time")]
    FingerNotStill,
    /// The room stayed loud for the whole quiet timeout.
    #[error("the room did not become quiet in time")]
    RoomNotQuiet,
    /// The hand link timed out during the reset.
    #[error("the hand link failed during the reset")]
    HandLink(HandError),
    /// A stop was requested.
    #[error("a stop was requested")]
    Stopped,
}

/// How a successful reset went.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResetReport {
    /// Time from the reset's start to the end of the quiet settle time (ns).
    pub duration_ns: u64,
    /// Level of the last quiet window (dBFS).
    pub level_dbfs: f32,
}

/// The hooks an episode calls (see [`super::scoring`]).
pub struct Hooks<'a> {
    /// Per-step scoring.
    pub step_scorer: &'a mut dyn StepScorer,
    /// Episode-end scoring.
    pub episode_scorer: &'a mut dyn EpisodeScorer,
    /// New weights, polled between episodes; `None` to keep the policy.
    pub weights: Option<&'a mut dyn WeightsSource>,
}

/// What a finished episode was and whether it went out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeReport {
    /// The summary as published.
    pub summary: EpisodeSummary,
    /// Transitions recorded (fewer than `n_steps` when deadlines were skipped or it stopped).
    pub recorded_steps: u32,
    /// False when the outbox had no room and the episode was dropped (counted there).
    pub published: bool,
    /// True when a stop request cut the episode short.
    pub stopped: bool,
    /// Why the safety guard tripped, if it did.
    pub trip: Option<TripReason>,
}

/// What the weights poll between episodes did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SwapReport {
    /// What the weights source returned.
    pub poll: WeightsPoll,
    /// The version swapped in, if any.
    pub swapped: Option<u64>,
}

impl<H: Hand, A: AudioSource, C: Clock> ControlLoop<H, A, C> {
    /// One tick of a phase between episodes: waits for the next deadline, reads the finger,
    /// commands `target_rad` through the guard and drains the microphone. Returns the time.
    fn idle_tick(&mut self, target_rad: f32) -> u64 {
        self.schedule.wait(&mut self.clock);
        let now_ns = self.clock.now_ns();
        self.read_state(now_ns);
        let commanded_rad = self.guard.filter(target_rad);
        self.guard.check_hand_link(now_ns);
        self.command(now_ns, commanded_rad);
        self.drain_audio(now_ns);
        now_ns
    }

    /// Phase 1: commands the rest angle, waits until the finger is still at rest for the
    /// settle time, then until the room is quiet (window level below the threshold) for the
    /// settle time, each bounded by its timeout. A failure is returned, not retried.
    pub fn reset(
        &mut self,
        scorer: &mut dyn StepScorer,
        stop: &StopFlag,
    ) -> Result<ResetReport, ResetFailure> {
        self.outbox.status().set_phase(Phase::Resetting);
        let spec = self.config.reset;
        let period_ns = self.config.period_ns;
        let rest_rad = self.config.safety.rest_angle_rad;
        let start_ns = self.clock.now_ns();
        self.guard.begin_episode(self.state.angle_rad, start_ns);
        self.schedule.restart(start_ns.saturating_add(period_ns));
        self.clip.begin(self.schedule.t0_ns());

        let mut phase_start_ns = start_ns;
        let mut still_ns = 0u64;
        loop {
            if stop.is_stop_requested() {
                return Err(ResetFailure::Stopped);
            }
            let now_ns = self.idle_tick(rest_rad);
            if self.guard.trip_reason() == Some(TripReason::HandLinkTimeout) {
                return Err(ResetFailure::HandLink(HandError::Timeout));
            }
            let state = self.state;
            let still = state.velocity_rad_s.abs() <= spec.still_velocity_rad_s
                && (state.angle_rad - rest_rad).abs() <= spec.still_angle_tol_rad;
            still_ns = if still { still_ns + period_ns } else { 0 };
            if still_ns >= spec.settle_ns {
                break;
            }
            if now_ns.saturating_sub(phase_start_ns) > spec.still_timeout_ns {
                return Err(ResetFailure::FingerNotStill);
            }
        }

        phase_start_ns = self.clock.now_ns();
        let mut checked = self.clip.complete_windows();
        let mut quiet_ns = 0u64;
        loop {
            if stop.is_stop_requested() {
                return Err(ResetFailure::Stopped);
            }
            let now_ns = self.idle_tick(rest_rad);
            if self.guard.trip_reason() == Some(TripReason::HandLinkTimeout) {
                return Err(ResetFailure::HandLink(HandError::Timeout));
            }
            while let Some(window) = self.clip.window(checked) {
                let level_dbfs = scorer.level_dbfs(window);
                checked += 1;
                quiet_ns = if level_dbfs < spec.quiet_level_dbfs {
                    quiet_ns + period_ns
                } else {
                    0
                };
                if quiet_ns >= spec.settle_ns {
                    return Ok(ResetReport {
                        duration_ns: now_ns.saturating_sub(start_ns),
                        level_dbfs,
                    });
                }
            }
            if self.clip.is_complete() {
                // The reset outlasted one clip: keep listening in a fresh one.
                let next_ns = self.schedule.deadline_ns(self.schedule.next_k());
                self.clip.begin(next_ns);
                checked = 0;
            }
            if now_ns.saturating_sub(phase_start_ns) > spec.quiet_timeout_ns {
                return Err(ResetFailure::RoomNotQuiet);
            }
        }
    }

    /// Marks the loop as waiting between episodes without running a period: for a simulated
    /// world that stands still while the learner works.
    pub fn pause_at_rest(&mut self) {
        self.outbox.status().set_phase(Phase::Waiting);
    }

    /// Holds the finger at rest for `periods` control periods between episodes, on the loop's
    /// schedule, keeping the hand link alive and the microphone drained (its audio is not
    /// kept). For waits outside an episode, e.g. for the learner's next policy.
    pub fn hold_rest(&mut self, periods: u32) {
        self.outbox.status().set_phase(Phase::Waiting);
        let rest_rad = self.config.safety.rest_angle_rad;
        let start_ns = self.clock.now_ns();
        self.schedule
            .restart(start_ns.saturating_add(self.config.period_ns));
        self.clip.begin(self.schedule.t0_ns());
        for _ in 0..periods {
            if self.clip.is_complete() {
                let next_ns = self.schedule.deadline_ns(self.schedule.next_k());
                self.clip.begin(next_ns);
            }
            self.idle_tick(rest_rad);
        }
    }

    /// Phases 3 and 4: waits (bounded) for the last window to arrive while holding the
    /// finger, fills in every step's amplitude reward from its aligned window, adds the
    /// episode-end terms to the last step, flags the episode, and hands the transitions and
    /// the summary to the outbox. `stopped` marks an episode cut short by a stop request.
    pub fn finish_episode(
        &mut self,
        step_scorer: &mut dyn StepScorer,
        episode_scorer: &mut dyn EpisodeScorer,
        stopped: bool,
    ) -> EpisodeReport {
        self.outbox.status().set_phase(Phase::Collecting);
        self.wait_for_tail();
        let score = episode_scorer.score_episode(self.clip.episode_samples());
        let flags = self.episode_flags(stopped).with(score.flags);
        let mut summary = self.summary_of(&score);
        if let Some(last) = self.recorded.checked_sub(1) {
            self.fill_rewards(
                last,
                &score,
                flags,
                step_scorer,
                episode_scorer,
                &mut summary,
            );
        }
        self.publish(summary, flags, stopped)
    }

    /// Holds the last target until the clip's tail has arrived or the tail timeout has passed.
    fn wait_for_tail(&mut self) {
        let end_ns = self.schedule.deadline_ns(u64::from(self.config.n_steps));
        let give_up_ns = end_ns.saturating_add(self.config.tail_timeout_ns);
        while !self.clip.is_complete() && self.clock.now_ns() < give_up_ns {
            let hold_rad = self.guard.last_target_rad();
            self.idle_tick(hold_rad);
        }
    }

    /// The episode's flags before scoring: the loop's own, the clip's and the safety guard's,
    /// an audio gap, a truncated or late episode, and the script's.
    fn episode_flags(&self, stopped: bool) -> EpisodeFlags {
        let mut flags = self
            .flags
            .with(self.clip.flags())
            .with(self.guard.episode_flags());
        if !self.clip.is_complete() || self.audio.stats().overruns > self.audio_overruns_at_start {
            flags = flags.with(EpisodeFlags::AUDIO_GAP);
        }
        if self.recorded < self.config.n_steps as usize {
            flags = flags.with(if stopped {
                EpisodeFlags::TRUNCATED
            } else {
                EpisodeFlags::DEADLINE_MISSED
            });
        }
        if stopped {
            flags = flags.with(EpisodeFlags::TRUNCATED);
        }
        if let Some(script) = &self.script {
            flags = flags.with(script.flags());
        }
        flags
    }

    /// The summary's identity and sound figures; the rewards are added by [`Self::fill_rewards`].
    fn summary_of(&self, score: &EpisodeScore) -> EpisodeSummary {
        EpisodeSummary {
            run_id: self.config.run_id,
            policy_version: self.policy.version(),
            t_start_ns: self.schedule.t0_ns(),
            rig_seed: self.config.rig_seed.unwrap_or(NO_RIG_SEED),
            episode: self.episode,
            n_steps: self.recorded as u32,
            beat_count: score.beat_count,
            reference_beat_count: score.reference_beat_count,
            onset_error_ms: score.onset_error_ms,
            peak_error_db: score.peak_error_db,
            dtw_norm: score.dtw_norm,
            attack_error_ms: score.attack_error_ms,
            ..EpisodeSummary::default()
        }
    }

    /// Writes every recorded step's reward parts, total, flags and `done` into its transition
    /// (eq. 1 per step, eq. 2 at the last step `last`, eq. 3 and 4 at their beats' steps) and
    /// sums them into `summary`.
    fn fill_rewards(
        &mut self,
        last: usize,
        score: &EpisodeScore,
        flags: EpisodeFlags,
        step_scorer: &mut dyn StepScorer,
        episode_scorer: &mut dyn EpisodeScorer,
        summary: &mut EpisodeSummary,
    ) {
        let beat_share = self.beat_shares(last);
        let clip = &self.clip;
        for (i, t) in self.transitions.iter_mut().take(self.recorded).enumerate() {
            let amp = clip
                .window(t.step)
                .map_or(0.0, |window| step_scorer.amplitude_reward(t.step, window));
            let done = i == last;
            let share = beat_share(i);
            let parts = RewardParts {
                amp,
                onset: if done { score.reward_onset } else { 0.0 },
                timing: score.reward_timing * share,
                hit: score.reward_hit * share,
            };
            t.reward_amp = parts.amp;
            t.reward_onset = parts.onset;
            t.reward_timing = parts.timing;
            t.reward_hit = parts.hit;
            t.reward = episode_scorer.total_reward(parts);
            t.flags = flags.0;
            t.done = u8::from(done);
            summary.episode_return += t.reward;
            summary.reward_amp += parts.amp;
        }
        summary.reward_onset = score.reward_onset;
        summary.reward_timing = score.reward_timing;
        summary.reward_hit = score.reward_hit;
    }

    /// The share of eq. 3 and 4 step `i` of an episode whose last recorded step is `last` is
    /// paid: all of them at the last step, or with `end_terms_at = beats` one share per
    /// reference attack at the step whose window holds it (a step past `last` pays at `last`).
    fn beat_shares(&self, last: usize) -> impl Fn(usize) -> f32 + use<H, A, C> {
        let period_s = self.period_s;
        let attacks = self.config.reference.attacks_s.len();
        let mut steps = [last; MAX_STROKES];
        let beats = match self.config.end_terms_at {
            EndTermsAt::Beats if attacks > 0 => {
                for (slot, &t_s) in steps.iter_mut().zip(&self.config.reference.attacks_s) {
                    *slot = ((t_s / period_s).floor().max(0.0) as usize).min(last);
                }
                attacks.min(MAX_STROKES)
            }
            _ => 1,
        };
        move |i| {
            let hits = steps.iter().take(beats).filter(|&&s| s == i).count();
            hits as f32 / beats as f32
        }
    }

    /// Phase 4 done: hands the transitions and the summary to the outbox and moves on to the
    /// next episode.
    fn publish(
        &mut self,
        mut summary: EpisodeSummary,
        flags: EpisodeFlags,
        stopped: bool,
    ) -> EpisodeReport {
        summary.flags = flags.0;
        self.contact.end_episode();
        let recorded = self.transitions.get(..self.recorded).unwrap_or_default();
        let published = self.outbox.push_episode(recorded, &summary).is_ok();
        self.episode = self.episode.wrapping_add(1);
        let status = self.outbox.status();
        status.set_episodes(u64::from(self.episode));
        status.set_missed_deadlines(self.guard.counters().missed_deadlines);
        status.set_last_error(self.guard.trip_reason().map_or(0, TripReason::code));
        EpisodeReport {
            summary,
            recorded_steps: self.recorded as u32,
            published,
            stopped,
            trip: self.guard.trip_reason(),
        }
    }

    /// Phase 5: polls `source` for newer weights and swaps them in. Call between episodes only.
    pub fn swap_weights(&mut self, source: Option<&mut dyn WeightsSource>) -> SwapReport {
        let now_ns = self.clock.now_ns();
        let poll = source.map_or(WeightsPoll::Nothing, |s| s.poll(now_ns, &mut self.policy));
        if matches!(poll, WeightsPoll::Rejected(_) | WeightsPoll::SlotRefused(_)) {
            self.rejected_weights = self.rejected_weights.saturating_add(1);
        }
        let swapped = self.policy.swap_if_pending();
        let status = self.outbox.status();
        status.set_policy_version(self.policy.version());
        status.set_rejected_weights(self.rejected_weights);
        SwapReport { poll, swapped }
    }

    /// One whole episode: reset, `T` steps (checking `stop` between steps), score, publish,
    /// swap. A stop request during the steps ends the episode early: it is published flagged
    /// [`EpisodeFlags::TRUNCATED`] and the guard starts walking the finger to rest.
    pub fn run_episode(
        &mut self,
        hooks: &mut Hooks<'_>,
        stop: &StopFlag,
    ) -> Result<EpisodeReport, ResetFailure> {
        self.reset(&mut *hooks.step_scorer, stop)?;
        self.begin_episode();
        let mut stopped = false;
        while self.step(&mut *hooks.step_scorer).is_some() {
            if stop.is_stop_requested() {
                self.guard.trip(TripReason::StopRequested);
                stopped = true;
                break;
            }
        }
        let report =
            self.finish_episode(&mut *hooks.step_scorer, &mut *hooks.episode_scorer, stopped);
        let weights: Option<&mut dyn WeightsSource> = match &mut hooks.weights {
            Some(source) => Some(&mut **source),
            None => None,
        };
        self.swap_weights(weights);
        Ok(report)
    }

    /// Walks the finger to rest at the velocity limit, deactivates the hand and stops the
    /// microphone. Returns the hand's deactivation result.
    pub fn shutdown(&mut self) -> Result<(), HandError> {
        self.outbox.status().set_phase(Phase::Stopping);
        self.guard.trip(TripReason::StopRequested);
        let limits = self.config.safety;
        let span_rad = limits.angle_max_rad - limits.angle_min_rad;
        let max_ticks = (span_rad / limits.max_step_rad()).ceil() as u32 + 2;
        let start_ns = self.clock.now_ns();
        self.schedule
            .restart(start_ns.saturating_add(self.config.period_ns));
        for _ in 0..max_ticks {
            if self.guard.is_at_rest() {
                break;
            }
            self.idle_tick(limits.rest_angle_rad);
        }
        let now_ns = self.clock.now_ns();
        let deactivated = self.hand.deactivate(now_ns);
        self.audio.stop();
        deactivated
    }
}
