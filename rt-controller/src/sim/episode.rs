//! A simple fixed-step episode runner over the controller traits: [`run_open_loop`] drives an
//! [`OpenLoopPolicy`] through any [`Hand`], [`AudioSource`] and [`Clock`], and assembles the
//! clip by capture time into an [`EpisodeRecording`]. [`ready_rig`] starts a simulated rig,
//! [`play_scripted`] plays a scripted tap on it and [`record_scripted`] does both. (The real control loop lives elsewhere; this one only needs to be
//! right, not real-time.)

use shared::config::sim::SimSettings;
use thiserror::Error;

use crate::audio::{AudioError, AudioSource};
use crate::clock::Clock;
use crate::hand::{FingerState, Hand, HandError};

use super::{SimError, SimRig};
use crate::script::{OpenLoopPolicy, ScriptedTap, TapKind};

/// How long past the episode's end the runner may keep draining, to cover the input latency
/// (s); it stops as soon as the clip's last sample has arrived.
pub const DRAIN_MARGIN_S: f64 = 0.2;

/// A failure while running an episode.
#[derive(Debug, Error, PartialEq)]
pub enum EpisodeError {
    /// The hand failed.
    #[error("hand: {0}")]
    Hand(#[from] HandError),
    /// The microphone failed.
    #[error("audio: {0}")]
    Audio(#[from] AudioError),
    /// The simulator could not be built.
    #[error(transparent)]
    Sim(#[from] SimError),
}

/// What one episode produced.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeRecording {
    /// The clip: sample `i` was captured `i / fs` after `t_start_ns`; never-delivered samples are 0.
    pub samples: Vec<f32>,
    /// Controller-clock time of the episode's start (ns).
    pub t_start_ns: u64,
    /// The finger state read at each control step.
    pub states: Vec<FingerState>,
}

/// Runs `duration_s` of `policy` at `control_hz` from the clock's current time; the hand must
/// be active and the microphone started.
pub fn run_open_loop(
    hand: &mut dyn Hand,
    microphone: &mut dyn AudioSource,
    clock: &mut dyn Clock,
    policy: &dyn OpenLoopPolicy,
    duration_s: f64,
    control_hz: f64,
) -> Result<EpisodeRecording, EpisodeError> {
    let rate = f64::from(microphone.sample_rate_hz());
    let len = (duration_s * rate).round() as usize;
    let mut samples = vec![0.0f32; len];
    let period_ns = (1e9 / control_hz).round() as u64;
    let steps = (duration_s * control_hz).round() as u64;
    let drain_steps = (DRAIN_MARGIN_S * control_hz).ceil() as u64;
    let t_start_ns = clock.now_ns();
    let mut states = Vec::with_capacity(steps as usize);
    let mut delivered_to = 0usize;
    for k in 0..steps + drain_steps {
        if k >= steps && delivered_to >= len {
            break;
        }
        clock.sleep_until_ns(t_start_ns + k * period_ns);
        let now = clock.now_ns();
        let state = hand.read_state(now)?;
        if k < steps {
            states.push(state);
        }
        let t_s = (k * period_ns) as f64 * 1e-9;
        hand.command(now, policy.target_rad(t_s) as f32)?;
        microphone.drain(now, &mut |block| {
            let Some(dt) = block.t_first_ns.checked_sub(t_start_ns) else {
                return;
            };
            let first = (dt as f64 * rate * 1e-9).round() as usize;
            delivered_to = delivered_to.max(first + block.samples.len());
            for (i, x) in block.samples.iter().enumerate() {
                if let Some(slot) = samples.get_mut(first + i) {
                    *slot = *x;
                }
            }
        })?;
    }
    Ok(EpisodeRecording {
        samples,
        t_start_ns,
        states,
    })
}

/// Builds a rig from `settings` and `seed`, connects it and records one 1 s episode of the
/// scripted `kind` at `speed_rad_s` at 50 Hz.
pub fn record_scripted(
    settings: &SimSettings,
    seed: u64,
    kind: TapKind,
    speed_rad_s: f64,
) -> Result<(EpisodeRecording, SimRig), EpisodeError> {
    let mut rig = ready_rig(settings, seed)?;
    let recording = play_scripted(&mut rig, &ScriptedTap::new(kind, speed_rad_s))?;
    Ok((recording, rig))
}

/// A rig of `settings` for `seed` with the hand connected and active and the microphone
/// started, at time 0.
pub fn ready_rig(settings: &SimSettings, seed: u64) -> Result<SimRig, EpisodeError> {
    let mut rig = SimRig::new(settings, seed)?;
    rig.hand.connect(0)?;
    rig.hand.activate(0)?;
    rig.microphone.start(0)?;
    Ok(rig)
}

/// One 1 s episode of `script` on `rig` at 50 Hz, from wherever its world stands.
pub fn play_scripted(
    rig: &mut SimRig,
    script: &ScriptedTap,
) -> Result<EpisodeRecording, EpisodeError> {
    run_open_loop(
        &mut rig.hand,
        &mut rig.microphone,
        &mut rig.clock,
        script,
        1.0,
        50.0,
    )
}

/// Speed of the simulated strokes that `calibrate` compares with the human references: a firm
/// tap at top speed (rad/s).
pub const CALIBRATION_SPEED_RAD_S: f64 = 8.0;
/// Recorder gain of the calibration world (dB over nominal): the reference session was recorded
/// hot (its taps peak at 0 dBFS and three of eight clips clip), which lies inside the ±8 dB the
/// randomisation draws from. Matched by peak; plain `calibrate` compares at it, while
/// `calibrate --fit` fits the gain to the taps' 10 ms level ([`super::calibration_fit`]).
pub const CALIBRATION_GAIN_DB: f64 = 3.0;

/// The nominal world (`SimSettings::paper()`) at the reference session's recorder gain.
pub fn calibration_world() -> SimSettings {
    let mut settings = SimSettings::paper();
    settings.mic.gain_db.nominal = CALIBRATION_GAIN_DB;
    settings
}

/// The simulated clips `calibrate` compares with real ones: the scripted single and double
/// tap at `speed_rad_s` in the world of `settings` (normally [`calibration_world`]), labelled.
pub fn calibration_clips(
    settings: &SimSettings,
    speed_rad_s: f64,
    seed: u64,
) -> Result<Vec<(String, Vec<f32>)>, EpisodeError> {
    [
        (TapKind::Single, "sim single"),
        (TapKind::Double, "sim double"),
    ]
    .into_iter()
    .map(|(kind, label)| {
        let (recording, _) = record_scripted(settings, seed, kind, speed_rad_s)?;
        Ok((label.to_owned(), recording.samples))
    })
    .collect()
}
