//! The fixed-rate control loop: [`ControlLoop`] and its configuration [`LoopConfig`].
//!
//! - [`schedule`]: [`schedule::Schedule`], absolute deadlines with missed ones counted and skipped.
//! - [`window`]: [`window::EpisodeClip`], the episode's audio aligned by capture time.
//! - [`scoring`]: the hooks that score sound and bring new weights ([`scoring::StepScorer`],
//!   [`scoring::EpisodeScorer`], [`scoring::WeightsSource`]).
//! - [`episode`]: the episode lifecycle around the steps (reset, score, publish, swap,
//!   shutdown).
//! - [`settings`]: [`LoopConfig::from_settings`], the loop's configuration from `Settings`.
//!
//! # One step, in data-flow order ([`ControlLoop::step`])
//! 1. wait for the step's absolute deadline (missed deadlines are skipped and reported to the
//!    safety guard's loop watchdog);
//! 2. read the finger's *measured* state;
//! 3. drain the microphone into the episode clip, placing samples by capture time;
//! 4. build the observation (`shared::obs`) with the amplitude of the newest complete window;
//! 5. run the policy (`shared::policy`): sampled when training, the mean when deploying;
//! 6. turn the action into a target (itself, or the last target plus it in `delta` mode) and
//!    pass it through the [`SafetyGuard`] (and check the hand-link watchdog);
//! 7. command the hand;
//! 8. record the transition in the episode's preallocated buffer.
//!
//! The step's amplitude reward (eq. 1) is filled in after the last step, from the step's own
//! window of the aligned clip (see [`window`] for why), and the episode is published whole.
//! A step allocates nothing: every buffer is sized in [`ControlLoop::new`].

pub mod contact;
pub mod episode;
pub mod schedule;
pub mod scoring;
pub mod settings;
pub mod window;

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;
use rand_distr::StandardNormal;
use shared::config::ActionMode as ActionMeaning;
use shared::config::{AngleSource, EndTermsAt};
use shared::msg::{EpisodeFlags, OBS_MAX, Phase, Transition};
use shared::obs::{ObsError, ObsInput, ObservationBuilder, ObservationLayout};
use shared::policy::{ActionMode, PolicyScratch};
use thiserror::Error;

use crate::audio::{AudioError, AudioSource};
use crate::clock::Clock;
use crate::hand::{FingerState, Hand, HandError};
use crate::ipc::publisher::Outbox;
use crate::policy_slot::PolicySlot;
use crate::safety::{SafetyError, SafetyGuard, SafetyLimits, WatchdogLimits};
use contact::PadContact;
use schedule::{Schedule, ScheduleError};
use scoring::StepScorer;
use window::{ClipError, ClipSpec, EpisodeClip};

use crate::script::{OpenLoopPolicy, ScriptedTap};

pub use episode::{EpisodeReport, Hooks, ResetFailure, ResetReport, ResetSpec, SwapReport};
pub use settings::SettingsError;

/// The reference's per-step targets the extended observation looks ahead into, its strokes for
/// the beat timing, and the plan a `plan_offset` policy's actions are offsets from.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ReferenceTracks {
    /// Reference mean amplitude of each step's window (dBFS), one per step.
    pub amp_dbfs: Vec<f32>,
    /// Reference onset-strength envelope sampled once per step, one per step.
    pub onset: Vec<f32>,
    /// The reference's attacks as the scoring aims them (s from the first step), ascending.
    pub attacks_s: Vec<f32>,
    /// Each attack's stroke peak level (dBFS).
    pub attack_levels_dbfs: Vec<f32>,
    /// The scripted tap planned for this reference from the rig fit, which a `plan_offset`
    /// action is added to; `None` in the other action modes.
    pub plan: Option<ScriptedTap>,
}

/// Everything the loop needs besides its devices, policy and outbox.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopConfig {
    /// Identifies the run in every transition (the host's `CLOCK_MONOTONIC` at its start, ns).
    pub run_id: u64,
    /// Control period (ns); config `control.control_hz`.
    pub period_ns: u64,
    /// Steps per episode (`T = duration_s * control_hz`).
    pub n_steps: u32,
    /// Joint limits; `period_s` is replaced by `period_ns`.
    pub safety: SafetyLimits,
    /// Watchdog limits.
    pub watchdog: WatchdogLimits,
    /// How the reset phase decides that the finger is still and the room quiet.
    pub reset: ResetSpec,
    /// Capture time kept after the last window (ns), for the episode-end scoring.
    pub clip_margin_ns: u64,
    /// Timestamp disagreement between consecutive audio blocks still taken as contiguous.
    pub jitter_tolerance_samples: u32,
    /// Longest wait after the last step for its window to arrive (ns): more than the input
    /// latency plus one audio block.
    pub tail_timeout_ns: u64,
    /// Observation layout (`paper` or `extended`); its dimension must match the policy's.
    pub observation: ObservationLayout,
    /// Which angle the observation holds (config `observation.angle_source`).
    pub angle_source: AngleSource,
    /// Sample when training, take the mean when deploying.
    pub action_mode: ActionMode,
    /// Steps one draw of the exploration noise is held for (config `ppo.noise_hold_steps`):
    /// 1 draws afresh every step, `n_steps` once per episode.
    pub noise_hold_steps: u32,
    /// What the action means: the joint target, or its change over the step (config
    /// `control.action_mode`).
    pub action_meaning: ActionMeaning,
    /// Seed of the action-sampling stream.
    pub seed: u64,
    /// Seed of the simulated rig, recorded in every episode summary; `None` on hardware.
    pub rig_seed: Option<u64>,
    /// Where the episode-end terms of eq. 3 and 4 are paid (config `reward.end_terms_at`).
    pub end_terms_at: EndTermsAt,
    /// Reference tracks for the extended observation (ignored in paper mode).
    pub reference: ReferenceTracks,
}

/// A loop that cannot be built from its configuration.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum LoopError {
    /// The period or step count is zero.
    #[error("invalid schedule")]
    Schedule(#[from] ScheduleError),
    /// The episode clip cannot be sized.
    #[error("invalid audio clip")]
    Clip(#[from] ClipError),
    /// The safety limits are unusable.
    #[error("invalid safety limits")]
    Safety(#[from] SafetyError),
    /// The observation layout is unusable.
    #[error("invalid observation layout")]
    Observation(#[from] ObsError),
    /// The policy expects another observation length than the layout builds.
    #[error("the policy takes {policy} observation entries but the layout builds {observation}")]
    ObsDimMismatch {
        /// The policy layout's `obs_dim`.
        policy: usize,
        /// The observation layout's dimension.
        observation: usize,
    },
    /// The extended observation needs one reference value per step.
    #[error("reference tracks need {expected} values per track, got {amp} and {onset}")]
    ReferenceLength {
        /// `n_steps`.
        expected: usize,
        /// Length of the amplitude track.
        amp: usize,
        /// Length of the onset track.
        onset: usize,
    },
}

/// The hand or microphone could not be started.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum StartError {
    /// The hand refused to connect, activate or report its state.
    #[error("hand start failed")]
    Hand(#[from] HandError),
    /// The microphone did not start.
    #[error("audio start failed")]
    Audio(#[from] AudioError),
}

/// What one step did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    /// Step index within the episode.
    pub step: u32,
    /// The step's deadline (ns).
    pub deadline_ns: u64,
    /// Deadlines skipped just before it.
    pub skipped: u64,
    /// The policy's raw action (rad; NaN when the forward pass failed).
    pub action: f32,
    /// The target commanded after the safety guard (rad).
    pub commanded_rad: f32,
}

/// What the warm start's script does in an episode ([`ScriptedEpisode::role`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScriptRole {
    /// A calibration probe: the script plays ([`EpisodeFlags::SCRIPTED`]).
    Probe,
    /// A demonstration for behaviour cloning: the script plays, and each transition's `action`
    /// is its clean target ([`EpisodeFlags::CLEAN_DEMONSTRATION`]).
    Demonstration,
    /// A labelled demonstration: the policy plays, and each transition's `action` is the
    /// script's clean target at that step, not the policy's
    /// ([`EpisodeFlags::LABELLED_DEMONSTRATION`]).
    Labels,
}

/// An episode of the warm start's script ([`ControlLoop::set_script`]): played by it instead
/// of the policy, or labelling what the policy plays.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScriptedEpisode {
    /// The script: its target at each step's time into the episode is the step's action.
    pub script: ScriptedTap,
    /// Standard deviation of the noise added to the played target (rad) where the script
    /// plays; the transition's `action` keeps the clean target.
    pub noise_rad: f32,
    /// Probe, demonstration or labels.
    pub role: ScriptRole,
}

impl ScriptedEpisode {
    /// The flags every episode of this script carries.
    pub fn flags(&self) -> EpisodeFlags {
        match self.role {
            ScriptRole::Probe => EpisodeFlags::SCRIPTED,
            ScriptRole::Demonstration => EpisodeFlags::CLEAN_DEMONSTRATION,
            ScriptRole::Labels => EpisodeFlags::LABELLED_DEMONSTRATION,
        }
    }
}

/// The real-time controller: one finger, one microphone, one clock, one policy.
#[derive(Debug)]
pub struct ControlLoop<H: Hand, A: AudioSource, C: Clock> {
    hand: H,
    audio: A,
    clock: C,
    config: LoopConfig,
    period_s: f32,
    schedule: Schedule,
    clip: EpisodeClip,
    guard: SafetyGuard,
    policy: PolicySlot,
    scratch: PolicyScratch,
    obs_builder: ObservationBuilder,
    obs: [f32; OBS_MAX],
    rng: ChaCha8Rng,
    /// The standard normal draw of the exploration noise held now.
    noise_z: f32,
    outbox: Outbox,
    transitions: Vec<Transition>,
    recorded: usize,
    state: FingerState,
    episode: u32,
    flags: EpisodeFlags,
    audio_overruns_at_start: u64,
    rejected_weights: u32,
    script: Option<ScriptedEpisode>,
    contact: PadContact,
}

impl<H: Hand, A: AudioSource, C: Clock> ControlLoop<H, A, C> {
    /// Builds the loop and every buffer it will use; nothing moves yet (see
    /// [`ControlLoop::start`]).
    pub fn new(
        hand: H,
        audio: A,
        clock: C,
        mut config: LoopConfig,
        policy: PolicySlot,
        outbox: Outbox,
    ) -> Result<Self, LoopError> {
        let schedule = Schedule::new(0, config.period_ns)?;
        let clip = EpisodeClip::new(ClipSpec {
            sample_rate_hz: audio.sample_rate_hz(),
            period_ns: config.period_ns,
            n_steps: config.n_steps,
            margin_ns: config.clip_margin_ns,
            jitter_tolerance_samples: config.jitter_tolerance_samples,
        })?;
        let period_s = (config.period_ns as f64 * 1e-9) as f32;
        config.safety.period_s = period_s;
        let guard = SafetyGuard::new(config.safety, config.watchdog)?;
        let obs_builder = ObservationBuilder::new(config.observation)?;
        let observation = config.observation.dim();
        let policy_dim = policy.layout().obs_dim;
        if policy_dim != observation {
            return Err(LoopError::ObsDimMismatch {
                policy: policy_dim,
                observation,
            });
        }
        let n_steps = config.n_steps as usize;
        let reference = &config.reference;
        if config.observation.mode == shared::obs::ObservationMode::Extended
            && (reference.amp_dbfs.len() != n_steps || reference.onset.len() != n_steps)
        {
            return Err(LoopError::ReferenceLength {
                expected: n_steps,
                amp: reference.amp_dbfs.len(),
                onset: reference.onset.len(),
            });
        }
        let scratch = PolicyScratch::new(policy.layout());
        let rng = ChaCha8Rng::seed_from_u64(config.seed);
        Ok(Self {
            hand,
            audio,
            clock,
            period_s,
            schedule,
            clip,
            guard,
            scratch,
            obs_builder,
            obs: [0.0; OBS_MAX],
            rng,
            noise_z: 0.0,
            outbox,
            transitions: vec![Transition::default(); n_steps],
            recorded: 0,
            state: FingerState::default(),
            episode: 0,
            flags: EpisodeFlags::CLEAN,
            audio_overruns_at_start: 0,
            rejected_weights: 0,
            script: None,
            contact: PadContact::new(),
            policy,
            config,
        })
    }

    /// Connects and activates the hand, starts the microphone and reads the first state.
    pub fn start(&mut self) -> Result<(), StartError> {
        self.outbox.status().set_phase(Phase::Starting);
        let now_ns = self.clock.now_ns();
        self.hand.connect(now_ns)?;
        self.hand.activate(now_ns)?;
        self.audio.start(now_ns)?;
        self.state = self.hand.read_state(now_ns)?;
        self.guard.begin_episode(self.state.angle_rad, now_ns);
        Ok(())
    }

    /// Starts an episode at the next period: its clip, schedule, observation history and
    /// safety counts begin afresh. Returns the first step's deadline (ns).
    pub fn begin_episode(&mut self) -> u64 {
        let now_ns = self.clock.now_ns();
        let t0_ns = now_ns.saturating_add(self.config.period_ns);
        self.schedule.restart(t0_ns);
        self.clip.begin(t0_ns);
        let angle = self.observed_angle_rad();
        self.obs_builder.reset(angle);
        self.guard.begin_episode(self.state.angle_rad, now_ns);
        self.recorded = 0;
        self.flags = EpisodeFlags::CLEAN;
        self.audio_overruns_at_start = self.audio.stats().overruns;
        self.outbox.status().set_phase(Phase::Running);
        t0_ns
    }

    /// Runs the next step of the episode at its deadline; `None` once the episode's steps
    /// are done (also when skipped deadlines ran past its end).
    pub fn step(&mut self, scorer: &mut dyn StepScorer) -> Option<StepReport> {
        let n_steps = u64::from(self.config.n_steps);
        if self.schedule.next_k() >= n_steps {
            return None;
        }
        let tick = self.schedule.wait(&mut self.clock);
        self.guard.check_loop(tick.skipped);
        let step = u32::try_from(tick.k)
            .ok()
            .filter(|&k| u64::from(k) < n_steps)?;
        let now_ns = self.clock.now_ns();

        self.sense(now_ns);
        let obs_len = self.observe(step, scorer);
        let (action, log_prob, target_rad) = self.decide(step, obs_len);
        let commanded_rad = self.guard.filter(target_rad);
        self.guard.check_hand_link(now_ns);
        self.command(now_ns, commanded_rad);
        self.record(
            tick.deadline_ns,
            step,
            obs_len,
            action,
            log_prob,
            commanded_rad,
        );
        Some(StepReport {
            step,
            deadline_ns: tick.deadline_ns,
            skipped: tick.skipped,
            action,
            commanded_rad,
        })
    }

    /// Reads the hand's state, updates the contact estimate and takes in the audio due by
    /// `now_ns`.
    fn sense(&mut self, now_ns: u64) {
        self.read_state(now_ns);
        self.contact.observe(
            &self.state,
            self.guard.last_target_rad(),
            self.config.safety.rest_angle_rad,
        );
        self.drain_audio(now_ns);
    }

    /// Builds step `step`'s observation into `self.obs` from the state, the newest complete
    /// audio window's level and the reference; returns its length (0 if it cannot be built).
    fn observe(&mut self, step: u32, scorer: &mut dyn StepScorer) -> usize {
        let level_dbfs = match self.clip.newest_complete_window() {
            Some((_, window)) => scorer.level_dbfs(window),
            None => scorer.level_dbfs(&[]),
        };
        let input = ObsInput {
            angle_rad: self.observed_angle_rad(),
            velocity_rad_s: self.state.velocity_rad_s,
            dt_s: self.period_s,
            step_amp_dbfs: level_dbfs,
            step,
            n_steps: self.config.n_steps,
            ref_amp_dbfs: &self.config.reference.amp_dbfs,
            ref_onset: &self.config.reference.onset,
            ref_attacks_s: &self.config.reference.attacks_s,
            ref_attack_levels_dbfs: &self.config.reference.attack_levels_dbfs,
        };
        self.obs_builder.build(&input, &mut self.obs).unwrap_or(0)
    }

    /// The action, its log-probability and the joint target it means: the script's target
    /// (with its exploration noise) in a scripted episode, else a sample of the policy; where
    /// the script labels, the policy's target with the script's clean action.
    fn decide(&mut self, step: u32, obs_len: usize) -> (f32, f32, f32) {
        let t_s = f64::from(step) * f64::from(self.period_s);
        let origin_rad = self.action_origin_rad(t_s);
        let scripted = self
            .script
            .map(|scripted| (scripted, scripted.script.target_rad(t_s) as f32));
        if let Some((scripted, clean_rad)) = scripted
            && scripted.role != ScriptRole::Labels
        {
            let noise: f32 = self.rng.sample(StandardNormal);
            let action = clean_rad - origin_rad;
            return (action, 0.0, clean_rad + scripted.noise_rad * noise);
        }
        let (action, log_prob, target_rad) = self.policy_decision(step, obs_len, origin_rad);
        match scripted {
            Some((_, clean_rad)) => (clean_rad - origin_rad, 0.0, target_rad),
            None => (action, log_prob, target_rad),
        }
    }

    /// The policy's action, its log-probability and the joint target it means.
    fn policy_decision(&mut self, step: u32, obs_len: usize, origin_rad: f32) -> (f32, f32, f32) {
        let noise_z = match self.config.action_mode {
            ActionMode::Stochastic => {
                if step.is_multiple_of(self.config.noise_hold_steps.max(1)) {
                    self.noise_z = self.rng.sample(StandardNormal);
                }
                self.noise_z
            }
            ActionMode::Deterministic => 0.0,
        };
        let sample = self.obs.get(..obs_len).and_then(|obs| {
            self.policy
                .current()
                .act_with_noise(obs, &mut self.scratch, noise_z)
                .ok()
        });
        // A failed forward pass becomes a NaN action: the guard holds the last target and
        // counts it, and the episode is flagged.
        let (action, log_prob) = sample.map_or((f32::NAN, 0.0), |s| (s.action, s.log_prob));
        let target_rad = match self.config.action_meaning {
            ActionMeaning::Absolute | ActionMeaning::PadRelative | ActionMeaning::PlanOffset => {
                origin_rad + action
            }
            ActionMeaning::Delta => self.guard.last_target_rad() + action,
        };
        (action, log_prob, target_rad)
    }

    /// Stores the step's transition (rewards are filled in when the episode ends).
    fn record(
        &mut self,
        t_step_ns: u64,
        step: u32,
        obs_len: usize,
        action: f32,
        log_prob: f32,
        commanded_rad: f32,
    ) {
        if let Some(t) = self.transitions.get_mut(self.recorded) {
            *t = Transition {
                t_step_ns,
                run_id: self.config.run_id,
                policy_version: self.policy.version(),
                episode: self.episode,
                step,
                n_steps: self.config.n_steps,
                obs_len: obs_len as u32,
                obs: self.obs,
                action,
                log_prob,
                commanded_rad,
                ..Transition::default()
            };
            self.recorded += 1;
        }
    }

    /// Where the action is measured from at `t_s` into the episode (rad): the pad's contact
    /// angle in `pad_relative` mode (the upper joint limit before the first contact), the
    /// reference's plan at `t_s` in `plan_offset` mode (the rest angle when there is none),
    /// else 0.
    fn action_origin_rad(&self, t_s: f64) -> f32 {
        match self.config.action_meaning {
            ActionMeaning::PlanOffset => self
                .config
                .reference
                .plan
                .map_or(self.config.safety.rest_angle_rad, |plan| {
                    plan.target_rad(t_s) as f32
                }),
            ActionMeaning::Absolute | ActionMeaning::Delta | ActionMeaning::PadRelative => {
                self.angle_origin_rad()
            }
        }
    }

    /// Where the observed angles are measured from (rad): the pad's contact angle in
    /// `pad_relative` mode (the upper joint limit before the first contact), else 0.
    fn angle_origin_rad(&self) -> f32 {
        match self.config.action_meaning {
            ActionMeaning::PadRelative => self.contact.origin_rad(self.config.safety.angle_max_rad),
            ActionMeaning::Absolute | ActionMeaning::Delta | ActionMeaning::PlanOffset => 0.0,
        }
    }

    /// The angle the observation holds now: measured or last commanded, from the angles' origin.
    fn observed_angle_rad(&self) -> f32 {
        let angle = match self.config.angle_source {
            AngleSource::Measured => self.state.angle_rad,
            AngleSource::Commanded => self.guard.last_target_rad(),
        };
        angle - self.angle_origin_rad()
    }

    /// The pad's contact angle as the loop measured it.
    pub fn pad_contact(&self) -> &PadContact {
        &self.contact
    }

    /// True when the policy's actions are measured from the pad (`pad_relative`) and the
    /// finger has not touched it yet: a probe should find it first.
    pub fn needs_pad(&self) -> bool {
        self.config.action_meaning == ActionMeaning::PadRelative
            && self.contact.estimate_rad().is_none()
    }

    /// Reads the measured state; on failure keeps the last one and flags the episode.
    fn read_state(&mut self, now_ns: u64) {
        match self.hand.read_state(now_ns) {
            Ok(state) => {
                self.state = state;
                self.guard.note_hand_ok(now_ns);
            }
            Err(_) => self.flags = self.flags.with(EpisodeFlags::HAND_FAULT),
        }
    }

    /// Commands `target_rad`; a failure flags the episode (the link watchdog does the rest).
    fn command(&mut self, now_ns: u64, target_rad: f32) {
        match self.hand.command(now_ns, target_rad) {
            Ok(()) => self.guard.note_hand_ok(now_ns),
            Err(_) => self.flags = self.flags.with(EpisodeFlags::HAND_FAULT),
        }
    }

    /// Moves every block captured by `now_ns` into the clip.
    fn drain_audio(&mut self, now_ns: u64) {
        let clip = &mut self.clip;
        if self
            .audio
            .drain(now_ns, &mut |block| clip.feed(block))
            .is_err()
        {
            self.flags = self.flags.with(EpisodeFlags::AUDIO_GAP);
        }
    }

    /// Plays the following episodes with `script` instead of the policy, until set to `None`.
    /// Call between episodes.
    pub fn set_script(&mut self, script: Option<ScriptedEpisode>) {
        self.script = script;
    }

    /// Replaces the plan of the reference in play, which a `plan_offset` action is added to,
    /// with `plan` (a copy, nothing allocated). Call between episodes.
    pub fn set_plan(&mut self, plan: ScriptedTap) {
        self.config.reference.plan = Some(plan);
    }

    /// Trades the reference tracks the observation looks ahead into for `tracks`, which then
    /// hold the ones it had: a move, nothing allocated. Refused, returning false, unless both
    /// tracks hold one value per step. Call between episodes.
    pub fn swap_reference(&mut self, tracks: &mut ReferenceTracks) -> bool {
        let n_steps = self.config.n_steps as usize;
        let fits = |t: &ReferenceTracks| t.amp_dbfs.len() == n_steps && t.onset.len() == n_steps;
        if !fits(tracks) || !fits(&self.config.reference) {
            return false;
        }
        std::mem::swap(&mut self.config.reference, tracks);
        true
    }

    /// The script playing the episodes, if any.
    pub fn script(&self) -> Option<&ScriptedEpisode> {
        self.script.as_ref()
    }

    /// The policy slot (current and pending weights).
    pub fn policy(&self) -> &PolicySlot {
        &self.policy
    }

    /// The policy slot, e.g. to offer weights outside [`ControlLoop::swap_weights`].
    pub fn policy_mut(&mut self) -> &mut PolicySlot {
        &mut self.policy
    }

    /// The safety guard.
    pub fn guard(&self) -> &SafetyGuard {
        &self.guard
    }

    /// The current episode's clip.
    pub fn clip(&self) -> &EpisodeClip {
        &self.clip
    }

    /// The transitions recorded so far in the current episode.
    pub fn transitions(&self) -> &[Transition] {
        self.transitions.get(..self.recorded).unwrap_or_default()
    }

    /// Number of the current (or next) episode.
    pub fn episode_number(&self) -> u32 {
        self.episode
    }

    /// The newest measured finger state.
    pub fn finger_state(&self) -> FingerState {
        self.state
    }

    /// The hand.
    pub fn hand(&self) -> &H {
        &self.hand
    }

    /// The microphone.
    pub fn audio(&self) -> &A {
        &self.audio
    }

    /// The clock.
    pub fn clock(&self) -> &C {
        &self.clock
    }

    /// The outbox the episodes go to.
    pub fn outbox(&self) -> &Outbox {
        &self.outbox
    }

    /// The configuration in force (with the safety period filled in).
    pub fn config(&self) -> &LoopConfig {
        &self.config
    }
}
