//! What the loop's tests and benchmarks share: a [`Fixture`] (settings with the nominal
//! simulated world, the bundled single-tap reference, the loop configuration and scorers built
//! from them, loops on a `SimRig`), policies with a known action, and [`WatchedHand`], which
//! injects into the simulated hand the faults the simulator cannot produce (a NaN measurement,
//! a dead link) and records its deactivation.
#![allow(dead_code)]

use std::path::Path;

use rt_controller::clock::SimClock;
use rt_controller::control::{ControlLoop, LoopConfig};
use rt_controller::hand::{FingerState, Hand, HandError};
use rt_controller::ipc::publisher::Outbox;
use rt_controller::ipc::queue::Outgoing;
use rt_controller::policy_slot::PolicySlot;
use rt_controller::score::{AmplitudeScorer, ModeScorer, tap_scorers};
use rt_controller::sim::{SimHand, SimMicrophone, SimRig, SimWorld};
use shared::config::Settings;
use shared::config::sim::SimSettings;
use shared::msg::{EpisodeSummary, Transition, WeightsOrigin};
use shared::policy::{ActionMode, Activation, ParamBlock, PolicyLayout, PolicyWeights};
use shared::reference::ReferenceTap;

pub const MS: u64 = 1_000_000;
pub const PERIOD_NS: u64 = 20 * MS;
pub const N_STEPS: u32 = 50;
pub const REST_RAD: f32 = 0.087;

/// The loop on the simulator, with any hand in front of the simulated one.
pub type SimLoop<H = SimHand> = ControlLoop<H, SimMicrophone, SimClock>;

/// Settings, reference and the seed of the simulated world.
#[derive(Debug, Clone)]
pub struct Fixture {
    pub settings: Settings,
    pub reference: ReferenceTap,
    pub seed: u64,
    pub action_mode: ActionMode,
}

/// The bundled single tap, cut for `settings`.
pub fn bundled_reference(settings: &Settings) -> ReferenceTap {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../references/single_tap.wav");
    let control = &settings.control;
    ReferenceTap::load(&path, control.control_hz, control.episode_duration_s)
        .unwrap()
        .0
}

impl Fixture {
    /// The default settings in the nominal, fault-free simulated world, with absolute joint
    /// targets: the loop's tests command known targets.
    pub fn new() -> Self {
        let mut settings = Settings {
            sim: SimSettings::paper(),
            ..Settings::default()
        };
        settings.control.action_mode = shared::config::ActionMode::Absolute;
        Self::with_settings(settings)
    }

    /// `settings` against the bundled single tap.
    pub fn with_settings(settings: Settings) -> Self {
        let reference = bundled_reference(&settings);
        Self {
            settings,
            reference,
            seed: 3,
            action_mode: ActionMode::Stochastic,
        }
    }

    /// The loop configuration the settings give (run 42).
    pub fn config(&self) -> LoopConfig {
        LoopConfig::from_settings(
            &self.settings,
            &self.reference,
            42,
            self.seed,
            self.action_mode,
        )
        .unwrap()
    }

    /// The observation length the settings build.
    pub fn obs_dim(&self) -> usize {
        self.settings.observation.layout().dim()
    }

    /// The step and episode scorers for the reference.
    pub fn scorers(&self) -> (AmplitudeScorer, ModeScorer) {
        tap_scorers(
            &self.settings.reward,
            &self.settings.success.criterion(),
            &self.reference,
            44_100,
            N_STEPS as usize,
        )
        .unwrap()
    }

    /// A simulated rig of the fixture's world.
    pub fn rig(&self) -> SimRig {
        SimRig::new(&self.settings.sim, self.seed).unwrap()
    }

    /// A started loop on the simulator whose hand is `wrap(SimHand)`, playing `policy`.
    pub fn started_with<H: Hand>(
        &self,
        policy: PolicySlot,
        outbox: Outbox,
        config: LoopConfig,
        wrap: impl FnOnce(SimHand) -> H,
    ) -> (SimLoop<H>, SimWorld) {
        let (hand, microphone, clock, world) = self.rig().into_parts();
        let mut sut =
            ControlLoop::new(wrap(hand), microphone, clock, config, policy, outbox).unwrap();
        sut.start().unwrap();
        (sut, world)
    }

    /// A started loop on the simulator playing `policy`.
    pub fn started(&self, policy: PolicySlot, outbox: Outbox) -> (SimLoop, SimWorld) {
        self.started_with(policy, outbox, self.config(), |hand| hand)
    }

    /// Fresh weights of version 0 for the fixture's observation.
    pub fn initial_policy(&self) -> PolicySlot {
        PolicySlot::new(
            PolicyWeights::initial(layout(self.obs_dim()), 5).unwrap(),
            0,
            WeightsOrigin::Initial,
        )
    }

    /// A policy whose mean action is `action_rad` whatever it observes.
    pub fn constant_policy(&self, action_rad: f32) -> PolicySlot {
        PolicySlot::new(
            constant_weights(self.obs_dim(), action_rad),
            0,
            WeightsOrigin::Initial,
        )
    }
}

impl Default for Fixture {
    fn default() -> Self {
        Self::new()
    }
}

/// The actor layout for `obs_dim` observation entries.
pub fn layout(obs_dim: usize) -> PolicyLayout {
    PolicyLayout::new(obs_dim, Activation::Tanh)
}

/// Weights whose mean action is exactly `action_rad`: the output layer's weights are zero and
/// its bias is the action.
pub fn constant_weights(obs_dim: usize, action_rad: f32) -> PolicyWeights {
    let layout = layout(obs_dim);
    let mut params = PolicyWeights::initial(layout, 7).unwrap().into_params();
    params[layout.range(ParamBlock::L3Weight)].fill(0.0);
    params[layout.range(ParamBlock::L3Bias)].fill(action_rad);
    PolicyWeights::new(layout, params).unwrap()
}

/// Everything queued in `outbox`, transitions and summaries apart.
pub fn published(outbox: &Outbox) -> (Vec<Transition>, Vec<EpisodeSummary>) {
    let (mut transitions, mut summaries) = (Vec::new(), Vec::new());
    while let Some(message) = outbox.queue().pop() {
        match message {
            Outgoing::Transition(t) => transitions.push(t),
            Outgoing::Summary(s) => summaries.push(s),
        }
    }
    (transitions, summaries)
}

/// A fault the simulator cannot produce, injected in front of a hand.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// The measured angle reads NaN at this command (counted from 0 over the hand's life).
    NanAngleAt(u64),
    /// From this command on, every command and read fails: the link is lost.
    LinkLostFrom(u64),
}

/// `inner` with an optional injected [`Fault`], recording whether it was deactivated.
#[derive(Debug)]
pub struct WatchedHand<H> {
    pub inner: H,
    fault: Option<Fault>,
    commands: u64,
    pub deactivated: bool,
}

impl<H> WatchedHand<H> {
    pub fn new(inner: H, fault: Option<Fault>) -> Self {
        Self {
            inner,
            fault,
            commands: 0,
            deactivated: false,
        }
    }

    fn link_lost(&self) -> bool {
        matches!(self.fault, Some(Fault::LinkLostFrom(n)) if self.commands >= n)
    }
}

impl<H: Hand> Hand for WatchedHand<H> {
    fn connect(&mut self, now_ns: u64) -> Result<(), HandError> {
        self.inner.connect(now_ns)
    }

    fn activate(&mut self, now_ns: u64) -> Result<(), HandError> {
        self.inner.activate(now_ns)
    }

    fn read_state(&mut self, now_ns: u64) -> Result<FingerState, HandError> {
        if self.link_lost() {
            return Err(HandError::LinkLost);
        }
        let state = self.inner.read_state(now_ns)?;
        if self.fault == Some(Fault::NanAngleAt(self.commands)) {
            return Ok(FingerState {
                angle_rad: f32::NAN,
                ..state
            });
        }
        Ok(state)
    }

    fn command(&mut self, now_ns: u64, target_rad: f32) -> Result<(), HandError> {
        self.commands += 1;
        if self.link_lost() {
            return Err(HandError::LinkLost);
        }
        self.inner.command(now_ns, target_rad)
    }

    fn deactivate(&mut self, now_ns: u64) -> Result<(), HandError> {
        self.deactivated = true;
        self.inner.deactivate(now_ns)
    }
}
