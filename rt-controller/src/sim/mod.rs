//! The simulated world, the product's default when no hardware is attached.
//!
//! [`SimRig::new`] builds one world from [`SimSettings`] and a seed and hands out
//! its edges: [`SimHand`] (a [`Hand`]), [`SimMicrophone`] (an [`AudioSource`]), a [`SimClock`]
//! and [`SimWorld`], the simulator's own handle (episodes, fault injection, the fault log and
//! the ground truth tests check against). The control loop cannot tell it from hardware.
//!
//! **Sharing.** The loop is single-threaded, so the edges share the world through
//! `Rc<RefCell<_>>`: no lock on the hot path. Nothing calls out to user code while the world is
//! borrowed (the microphone copies blocks out before calling its sink), so a borrow never
//! fails in practice; if it did, the hand reports [`HandError::Protocol`] and the microphone
//! [`AudioError::StreamFailed`].
//!
//! **Time.** The world advances lazily: each hand or microphone call runs every whole joint
//! substep (10 samples, 227 µs) up to the `now_ns` it is given, which comes from the clock. The
//! clock jumps to deadlines, so a simulated second costs only its compute.
//!
//! **Audio timing.** A sample captured at time `t` is delivered stamped `t`, but only once
//! `now_ns ≥ t_last_of_block + latency`; [`SimWorld::input_latency_ns`] exposes the latency
//! applied, so tests can check that windows are aligned by capture time.
//!
//! Modules: `finger` (joint), `link` (latencies, sensors), `pad` (impact sound), `motor`,
//! `room` (room and microphone), `ambience` and `transient` (background), `recorder` (converter
//! and faults), `fault` (the log), `acoustics` (the chain), [`crate::script`] (the open-loop baseline),
//! [`episode`] (a simple episode runner), [`reference`] (human reference synthesis),
//! [`generated`] (the beats of a generated reference: drawn, or checked against the hand),
//! [`calibration`] (comparison with real recordings), [`calibration_fit`] (the simulator
//! fitted to a lab's recordings), [`calibration_report`] (both as `calibrate` prints them) and
//! `coordinate_search` (the fit's search).

mod acoustics;
mod ambience;
pub mod calibration;
pub mod calibration_fit;
pub mod calibration_report;
mod coordinate_search;
pub mod episode;
mod fault;
mod filter;
mod finger;
pub mod generated;
mod link;
mod motor;
mod noise_bank;
mod pad;
mod recorder;
pub mod reference;
mod room;
mod stream;
mod timebase;
mod transient;
mod world;

use std::cell::RefCell;
use std::rc::Rc;

use shared::config::ConfigError;
use shared::config::sim::SimSettings;
use thiserror::Error;

use crate::audio::{AudioError, AudioSource, AudioStats, TimedBlock};
use crate::clock::SimClock;
use crate::hand::{FingerState, Hand, HandError, HandStatus};

pub use fault::{FaultEvent, FaultKind};
pub use finger::SPEED_MAX_RAD_S;
pub use timebase::{SAMPLE_RATE_HZ, SUBSTEP_SAMPLES, sample_at_or_after_ns, sample_offset_ns};
pub use transient::TransientKind;
pub use world::ImpactEvent;

use world::World;

/// The hand leaves API mode this long after its last frame (ns).
pub const WATCHDOG_NS: u64 = 300_000_000;

/// A failure to build the simulator.
#[derive(Debug, Error, PartialEq)]
pub enum SimError {
    /// The settings are invalid.
    #[error("invalid simulator settings: {0}")]
    Settings(#[from] ConfigError),
}

/// The simulator's own handle on the world: episodes, fault injection and ground truth (the
/// pad's true angle, the true joint state, contacts, impacts, faults, latency). Ground truth
/// serves the simulated world's own set-up, its diagnostics (`simulate`) and tests; a rig keeps
/// only [`SimEpisodes`] ([`Self::into_episodes`]), so no loop, scoring, warm-start or learner
/// path can read what a real rig would not know.
#[derive(Debug, Clone)]
pub struct SimWorld {
    world: Rc<RefCell<World>>,
}

/// What a rig's session may do with the simulated world: start episodes, move past episodes,
/// switch to evaluation noise, and say how loud the rig makes a human tap (to hear the
/// reference through it). No ground truth: a rig's world cannot tell where the pad is.
///
/// ```compile_fail
/// fn pad_angle(rig: &rt_controller::rig::Rig) -> Option<f64> {
///     rig.world.as_ref().map(|world| world.pad_angle_rad())
/// }
/// ```
#[derive(Debug, Clone)]
pub struct SimEpisodes {
    world: SimWorld,
}

impl SimEpisodes {
    /// [`SimWorld::begin_episode`].
    pub fn begin_episode(&self) {
        self.world.begin_episode();
    }

    /// [`SimWorld::skip_episodes`].
    pub fn skip_episodes(&self, episodes: u64) {
        self.world.skip_episodes(episodes);
    }

    /// [`SimWorld::use_evaluation_noise`].
    pub fn use_evaluation_noise(&self) {
        self.world.use_evaluation_noise();
    }

    /// [`SimWorld::human_tap_level_offset_db`].
    pub fn human_tap_level_offset_db(&self) -> f64 {
        self.world.human_tap_level_offset_db()
    }
}

impl SimWorld {
    /// The handle a rig keeps: episodes without ground truth.
    pub fn into_episodes(self) -> SimEpisodes {
        SimEpisodes { world: self }
    }

    /// Starts the next episode: re-draws per-episode values (pad drift, ±5 % dynamics,
    /// latency jitter, gain), puts the finger at rest with zero velocity (it teleports; the
    /// controller's reset still finds it settled), clears a stall and pending commands, and
    /// silences pad, room and motor. Time goes on; audio already captured stays deliverable.
    pub fn begin_episode(&self) {
        self.world.borrow_mut().begin_episode();
    }

    /// How much louder this session hears a human tap than the nominal world where the
    /// bundled references were made (dB): its pad, room and microphone together. A reference
    /// WAV moved by this much sounds as a person's tap on this session's pad would.
    pub fn human_tap_level_offset_db(&self) -> f64 {
        self.world.borrow().human_tap_level_offset_db()
    }

    /// Moves the world on by `episodes` episodes without playing them: the pad's drift walks
    /// on as if they had been played, so the next episode is the one after them (as a `tap`
    /// evaluation after `episodes` training episodes on the same rig).
    pub fn skip_episodes(&self, episodes: u64) {
        self.world.borrow_mut().skip_episodes(episodes);
    }

    /// Draws every following episode's noise from streams no training episode uses, so an
    /// evaluation never replays the noise a policy was trained on; the rig, its pad drift so
    /// far and the episode count stay.
    pub fn use_evaluation_noise(&self) {
        self.world.borrow_mut().use_evaluation_noise();
    }

    /// Forces `kind` at capture time `at_ns` (one of [`FaultKind::INJECTABLE`]); false when
    /// the kind cannot be forced or too many are pending.
    pub fn inject_fault(&self, kind: FaultKind, at_ns: u64) -> bool {
        self.world.borrow_mut().inject_fault(kind, at_ns)
    }

    /// Every fault and transient injected so far, oldest first (a copy, for tests and reports).
    pub fn fault_log(&self) -> Vec<FaultEvent> {
        self.world.borrow().faults().to_vec()
    }

    /// Every audible impact so far, oldest first.
    pub fn impacts(&self) -> Vec<ImpactEvent> {
        self.world.borrow().impacts().to_vec()
    }

    /// Input latency applied to audio captured now (ns).
    pub fn input_latency_ns(&self) -> u64 {
        self.world.borrow().input_latency_ns()
    }

    /// This episode's pad surface angle (rad).
    pub fn pad_angle_rad(&self) -> f64 {
        self.world.borrow().pad_angle_rad()
    }

    /// The true joint angle at the world's current time (rad).
    pub fn true_angle_rad(&self) -> f64 {
        self.world.borrow().angle_rad()
    }

    /// The true joint velocity at the world's current time (rad/s).
    pub fn true_velocity_rad_s(&self) -> f64 {
        self.world.borrow().velocity_rad_s()
    }

    /// The target the joint currently follows, after the command latency (rad).
    pub fn applied_target_rad(&self) -> f64 {
        self.world.borrow().target_rad()
    }

    /// Whether the fingertip rests on the pad.
    pub fn in_contact(&self) -> bool {
        self.world.borrow().in_contact()
    }

    /// Whether halt-on-collision is active.
    pub fn is_stalled(&self) -> bool {
        self.world.borrow().is_stalled()
    }

    /// Episodes begun since construction (0 before the first `begin_episode`).
    pub fn episode(&self) -> u64 {
        self.world.borrow().episode()
    }

    /// The controller-clock time the world has been simulated to (ns).
    pub fn time_ns(&self) -> u64 {
        self.world.borrow().time_ns()
    }

    /// Runs the world up to `now_ns` without reading anything.
    pub fn advance_to(&self, now_ns: u64) {
        self.world.borrow_mut().advance_to(now_ns);
    }
}

/// The simulated index finger.
#[derive(Debug)]
pub struct SimHand {
    world: Rc<RefCell<World>>,
    connected: bool,
    active: bool,
    last_frame_ns: u64,
    rest_angle_rad: f64,
}

impl SimHand {
    fn world(&self) -> Result<std::cell::RefMut<'_, World>, HandError> {
        self.world.try_borrow_mut().map_err(|_| HandError::Protocol)
    }

    fn frame(&mut self, now_ns: u64) -> Result<(), HandError> {
        if !self.connected {
            return Err(HandError::NotConnected);
        }
        if self.active && now_ns.saturating_sub(self.last_frame_ns) > WATCHDOG_NS {
            self.active = false;
        }
        self.last_frame_ns = now_ns;
        Ok(())
    }
}

impl Hand for SimHand {
    fn connect(&mut self, now_ns: u64) -> Result<(), HandError> {
        self.world()?.advance_to(now_ns);
        self.connected = true;
        self.last_frame_ns = now_ns;
        Ok(())
    }

    fn activate(&mut self, now_ns: u64) -> Result<(), HandError> {
        self.frame(now_ns)?;
        self.world()?.advance_to(now_ns);
        self.active = true;
        Ok(())
    }

    fn read_state(&mut self, now_ns: u64) -> Result<FingerState, HandError> {
        self.frame(now_ns)?;
        let (m, t_ns) = self.world()?.measure(now_ns);
        let status = if m.stalled { HandStatus::STALLED } else { 0 };
        Ok(FingerState {
            t_ns,
            angle_rad: m.angle_rad as f32,
            velocity_rad_s: m.velocity_rad_s as f32,
            current_a: m.current_a as f32,
            status: HandStatus(status),
        })
    }

    fn command(&mut self, now_ns: u64, target_rad: f32) -> Result<(), HandError> {
        self.frame(now_ns)?;
        if !self.active {
            return Err(HandError::NotActive);
        }
        self.world()?.send_command(now_ns, f64::from(target_rad));
        Ok(())
    }

    fn deactivate(&mut self, now_ns: u64) -> Result<(), HandError> {
        self.frame(now_ns)?;
        let rest = self.rest_angle_rad;
        self.world()?.send_command(now_ns, rest);
        self.active = false;
        Ok(())
    }
}

/// The simulated microphone and recorder.
#[derive(Debug)]
pub struct SimMicrophone {
    world: Rc<RefCell<World>>,
    started: bool,
    start_ns: u64,
    samples: Vec<f32>,
    blocks: Vec<(u64, usize)>,
    stats: AudioStats,
}

impl AudioSource for SimMicrophone {
    fn sample_rate_hz(&self) -> u32 {
        SAMPLE_RATE_HZ
    }

    fn start(&mut self, now_ns: u64) -> Result<(), AudioError> {
        self.started = true;
        self.start_ns = now_ns;
        Ok(())
    }

    fn drain(
        &mut self,
        now_ns: u64,
        sink: &mut dyn FnMut(TimedBlock<'_>),
    ) -> Result<usize, AudioError> {
        if !self.started {
            return Err(AudioError::NotStarted);
        }
        self.samples.clear();
        self.blocks.clear();
        {
            let mut world = self
                .world
                .try_borrow_mut()
                .map_err(|_| AudioError::StreamFailed)?;
            world.advance_to(now_ns);
            let ring = world.ring();
            let (samples, blocks, start) = (&mut self.samples, &mut self.blocks, self.start_ns);
            while ring.pop_available(now_ns, &mut |meta, block| {
                // Room for the whole ring was reserved, so these pushes never allocate.
                if meta.t_first_ns >= start && samples.len() + block.len() <= samples.capacity() {
                    blocks.push((meta.t_first_ns, block.len()));
                    samples.extend_from_slice(block);
                }
            }) {}
            self.stats.overruns = ring.overruns();
        }
        let mut offset = 0;
        for &(t_first_ns, len) in &self.blocks {
            if let Some(samples) = self.samples.get(offset..offset + len) {
                sink(TimedBlock {
                    t_first_ns,
                    samples,
                });
            }
            offset += len;
        }
        Ok(offset)
    }

    fn stop(&mut self) {
        self.started = false;
    }

    fn stats(&self) -> AudioStats {
        self.stats
    }
}

/// A simulated rig: hand, microphone and clock over one world, plus the simulator's handle.
#[derive(Debug)]
pub struct SimRig {
    /// The finger.
    pub hand: SimHand,
    /// The microphone.
    pub microphone: SimMicrophone,
    /// The clock the loop must use (starts at 0).
    pub clock: SimClock,
    /// The simulator's own handle.
    pub world: SimWorld,
}

impl SimRig {
    /// Validates `settings` and builds a world for run seed `seed` (session values drawn now).
    pub fn new(settings: &SimSettings, seed: u64) -> Result<Self, SimError> {
        settings.validate()?;
        let clock = SimClock::new(0);
        let world = Rc::new(RefCell::new(World::new(settings, seed, 0)));
        let (capacity, period) = {
            let mut w = world.borrow_mut();
            let ring = w.ring();
            (ring.capacity_samples(), ring.period())
        };
        Ok(Self {
            hand: SimHand {
                world: Rc::clone(&world),
                connected: false,
                active: false,
                last_frame_ns: 0,
                rest_angle_rad: settings.finger.rest_angle_rad,
            },
            microphone: SimMicrophone {
                world: Rc::clone(&world),
                started: false,
                start_ns: 0,
                samples: Vec::with_capacity(capacity),
                blocks: Vec::with_capacity(capacity / period.max(1) + 1),
                stats: AudioStats::default(),
            },
            clock,
            world: SimWorld { world },
        })
    }

    /// The parts, for a loop that owns them separately.
    pub fn into_parts(self) -> (SimHand, SimMicrophone, SimClock, SimWorld) {
        (self.hand, self.microphone, self.clock, self.world)
    }
}

#[cfg(test)]
mod tests {
    use super::calibration::{CalibrationReport, DECAY_T60, LEVEL, TOLERANCE, analyse};
    use super::episode::{
        CALIBRATION_SPEED_RAD_S, calibration_clips, calibration_world, record_scripted,
        run_open_loop,
    };
    use super::*;
    use crate::clock::Clock;
    use crate::script::{ScriptedTap, TapKind};
    use shared::config::sim::Span;

    const GOLDEN_CRC: u32 = 1_280_088_704;

    fn ready(settings: &SimSettings, seed: u64) -> SimRig {
        let mut rig = SimRig::new(settings, seed).unwrap();
        rig.hand.connect(0).unwrap();
        rig.hand.activate(0).unwrap();
        rig.microphone.start(0).unwrap();
        rig
    }

    fn run(rig: &mut SimRig, kind: TapKind, speed: f64) -> Vec<f32> {
        let script = ScriptedTap::new(kind, speed);
        run_open_loop(
            &mut rig.hand,
            &mut rig.microphone,
            &mut rig.clock,
            &script,
            1.0,
            50.0,
        )
        .unwrap()
        .samples
    }

    fn quiet() -> SimSettings {
        SimSettings::paper()
    }

    fn crc(samples: &[f32]) -> u32 {
        let bytes: Vec<u8> = samples
            .iter()
            .flat_map(|&s| shared::wav::to_i16(s).to_le_bytes())
            .collect();
        crc32fast::hash(&bytes)
    }

    #[test]
    fn same_seed_gives_the_same_bytes_and_another_seed_differs() {
        let settings = SimSettings::drawn_rigs();
        let a = record_scripted(&settings, 7, TapKind::Single, 7.0)
            .unwrap()
            .0
            .samples;
        let b = record_scripted(&settings, 7, TapKind::Single, 7.0)
            .unwrap()
            .0
            .samples;
        let c = record_scripted(&settings, 8, TapKind::Single, 7.0)
            .unwrap()
            .0
            .samples;
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn a_scripted_episode_matches_its_golden_hash() {
        let (recording, _) =
            record_scripted(&SimSettings::drawn_rigs(), 42, TapKind::Double, 7.0).unwrap();
        assert_eq!(
            crc(&recording.samples),
            GOLDEN_CRC,
            "update GOLDEN_CRC only for an intended model change"
        );
    }

    #[test]
    fn audio_is_stamped_by_capture_time_and_held_back_by_the_latency() {
        let mut rig = ready(&quiet(), 1);
        let latency = rig.world.input_latency_ns();
        assert!((5_000_000..=30_000_000).contains(&latency), "{latency}");
        let mut blocks: Vec<(u64, usize)> = Vec::new();
        for k in 4..=20u64 {
            let now = k * 10_000_000;
            rig.clock.sleep_until_ns(now);
            rig.microphone
                .drain(now, &mut |b| blocks.push((b.t_first_ns, b.samples.len())))
                .unwrap();
            let &(t, len) = blocks.last().unwrap();
            let t_last = t + sample_offset_ns(len as u64 - 1);
            assert!(t_last + latency <= now);
            assert!(t_last + latency + sample_offset_ns(2 * len as u64) > now);
        }
        let mut expected = 0u64;
        for (t, len) in blocks {
            assert_eq!(sample_at_or_after_ns(t), expected);
            expected += len as u64;
        }
    }

    #[test]
    fn an_impact_sounds_in_the_clip_at_its_capture_time() {
        let mut rig = ready(&quiet(), 2);
        let clip = run(&mut rig, TapKind::Single, 7.0);
        let impacts = rig.world.impacts();
        let first = impacts.first().expect("the script reaches the pad");
        let onset = clip.iter().position(|x| x.abs() > 0.03).unwrap() as i64;
        let delta = onset - first.sample as i64;
        assert!(
            (0..=88).contains(&delta),
            "onset {onset} impact {}",
            first.sample
        );
    }

    #[test]
    fn faster_impacts_are_louder() {
        let peaks: Vec<f32> = [2.0, 3.5, 5.0, 6.5, 8.0]
            .iter()
            .map(|&speed| {
                let mut rig = ready(&quiet(), 3);
                run(&mut rig, TapKind::Single, speed)
                    .iter()
                    .fold(0.0f32, |m, v| m.max(v.abs()))
            })
            .collect();
        assert!(peaks.windows(2).all(|w| w[1] > w[0]), "{peaks:?}");
    }

    #[test]
    fn a_nominal_tap_at_0_6_m_s_peaks_near_minus_6_dbfs() {
        let mut rig = ready(&quiet(), 4);
        let clip = run(&mut rig, TapKind::Single, 7.0);
        let impact = rig.world.impacts()[0];
        let peak_db = 20.0 * clip.iter().fold(0.0f32, |m, v| m.max(v.abs())).log10() as f64;
        let expected = -6.0 + 20.0 * 1.2 * (impact.tip_speed_m_s / 0.6).log10();
        assert!(
            (peak_db - expected).abs() < 2.5,
            "{peak_db} vs {expected} at {}",
            impact.tip_speed_m_s
        );
    }

    #[test]
    fn a_stall_blocks_the_finger_then_clears_when_commanded_back() {
        let mut rig = ready(&quiet(), 5);
        let now = 20_000_000;
        rig.clock.sleep_until_ns(now);
        rig.hand.command(now, 1.047).unwrap();
        let mut t = now;
        for _ in 0..20 {
            t += 20_000_000;
            rig.clock.sleep_until_ns(t);
            rig.hand.command(t, 1.047).unwrap();
        }
        let state = rig.hand.read_state(t).unwrap();
        assert!(state.status.is_stalled());
        let pad = rig.world.pad_angle_rad();
        assert!(
            (f64::from(state.angle_rad) - pad).abs() < 0.03,
            "{} vs {pad}",
            state.angle_rad
        );
        assert!(rig.world.in_contact());
        rig.hand.command(t, 0.2).unwrap();
        for _ in 0..20 {
            t += 20_000_000;
            rig.clock.sleep_until_ns(t);
            rig.hand.command(t, 0.2).unwrap();
        }
        let state = rig.hand.read_state(t).unwrap();
        assert!(!state.status.is_stalled());
        assert!((state.angle_rad - 0.2).abs() < 0.02, "{}", state.angle_rad);
    }

    #[test]
    fn the_hand_follows_the_lifecycle_and_its_watchdog() {
        let mut rig = SimRig::new(&quiet(), 6).unwrap();
        assert_eq!(rig.hand.read_state(0), Err(HandError::NotConnected));
        rig.hand.connect(0).unwrap();
        assert_eq!(rig.hand.command(0, 0.3), Err(HandError::NotActive));
        rig.hand.activate(0).unwrap();
        rig.hand.command(1_000_000, 0.3).unwrap();
        assert_eq!(
            rig.hand.command(400_000_000, 0.3),
            Err(HandError::NotActive)
        );
        rig.hand.activate(400_000_000).unwrap();
        rig.hand.command(410_000_000, 0.3).unwrap();
        rig.hand.deactivate(420_000_000).unwrap();
        assert_eq!(
            rig.hand.command(430_000_000, 0.3),
            Err(HandError::NotActive)
        );
    }

    #[test]
    fn draining_before_start_is_refused() {
        let mut rig = SimRig::new(&quiet(), 6).unwrap();
        assert_eq!(
            rig.microphone.drain(0, &mut |_| {}),
            Err(AudioError::NotStarted)
        );
    }

    #[test]
    fn invalid_settings_are_refused_with_their_key() {
        let mut settings = quiet();
        settings.finger.tau_m_ms.nominal = -1.0;
        let err = SimRig::new(&settings, 1).unwrap_err();
        assert!(err.to_string().contains("sim.finger.tau_m_ms"), "{err}");
    }

    #[test]
    fn begin_episode_rests_the_finger_and_redraws_episode_values() {
        let mut rig = ready(&SimSettings::default(), 7);
        run(&mut rig, TapKind::Single, 7.0);
        let latency = rig.world.input_latency_ns();
        let pad = rig.world.pad_angle_rad();
        rig.world.begin_episode();
        assert_eq!(rig.world.episode(), 1);
        assert_eq!(rig.world.true_angle_rad(), rig_rest());
        assert_eq!(rig.world.true_velocity_rad_s(), 0.0);
        assert_ne!(rig.world.input_latency_ns(), latency);
        assert_ne!(rig.world.pad_angle_rad(), pad);
        assert!((rig.world.pad_angle_rad() - pad).abs() < 0.05);
    }

    #[test]
    fn an_episode_does_not_depend_on_what_earlier_episodes_did() {
        let second_episode = |first: TapKind| {
            let mut rig = ready(&SimSettings::drawn_rigs(), 21);
            run(&mut rig, first, 7.0);
            rig.world.begin_episode();
            run(&mut rig, TapKind::Single, 7.0)
        };
        let a = second_episode(TapKind::Single);
        let b = second_episode(TapKind::Double);
        assert_eq!(a, b);
    }

    fn rig_rest() -> f64 {
        SimSettings::default().finger.rest_angle_rad
    }

    fn with_fault(kind: FaultKind, at_s: f64) -> (Vec<f32>, Vec<f32>, Vec<FaultEvent>) {
        let clean = run(&mut ready(&quiet(), 11), TapKind::Single, 7.0);
        let mut rig = ready(&quiet(), 11);
        assert!(rig.world.inject_fault(kind, (at_s * 1e9) as u64));
        let faulty = run(&mut rig, TapKind::Single, 7.0);
        (clean, faulty, rig.world.fault_log())
    }

    #[test]
    fn each_injected_fault_is_logged_and_visible_in_the_audio() {
        let period = SimSettings::default().mic.period_frames as usize;
        for kind in FaultKind::INJECTABLE {
            let (clean, faulty, log) = with_fault(kind, 0.6);
            let event = log
                .iter()
                .find(|e| e.kind == kind)
                .unwrap_or_else(|| panic!("{kind:?} not logged"));
            let s = event.sample as usize;
            assert!((26_000..27_000).contains(&s), "{kind:?} at {s}");
            let diff: Vec<usize> = (0..clean.len())
                .filter(|&i| clean[i] != faulty[i])
                .collect();
            assert!(!diff.is_empty(), "{kind:?} left no trace");
            assert!(
                diff.iter()
                    .all(|&i| i >= s && i < s + event.len_samples as usize + period),
                "{kind:?}"
            );
            match kind {
                FaultKind::ZeroFilledGap | FaultKind::DroppedSamples => {
                    assert!(
                        faulty[s..s + event.len_samples as usize]
                            .iter()
                            .all(|v| *v == 0.0),
                        "{kind:?}"
                    );
                }
                FaultKind::RepeatedBlock => {
                    assert_eq!(faulty[s..s + period], faulty[s - period..s]);
                }
                FaultKind::CrcClick => {
                    assert_eq!(diff, vec![s]);
                    assert!((faulty[s] - clean[s]).abs() > 0.4);
                }
                _ => {}
            }
        }
    }

    #[test]
    fn overload_is_logged_as_clipping_and_limited_to_full_scale() {
        let mut settings = quiet();
        settings.mic.gain_db = Span::fixed(20.0);
        let mut rig = ready(&settings, 12);
        let clip = run(&mut rig, TapKind::Single, 8.0);
        assert!(
            rig.world
                .fault_log()
                .iter()
                .any(|e| e.kind == FaultKind::Clipping)
        );
        assert!(clip.iter().all(|v| v.abs() <= 1.0));
        assert!(clip.iter().any(|v| v.abs() > 0.99));
    }

    #[test]
    fn mains_hum_is_logged_and_audible_at_the_mains_frequency() {
        let bin_power = |x: &[f32], f: f64| {
            let (mut re, mut im) = (0.0, 0.0);
            for (n, v) in x.iter().enumerate() {
                let w = std::f64::consts::TAU * f * n as f64 / 44_100.0;
                re += f64::from(*v) * w.cos();
                im += f64::from(*v) * w.sin();
            }
            re * re + im * im
        };
        let mut settings = quiet();
        let off = run(&mut ready(&settings, 13), TapKind::Single, 1.0);
        settings.ambience.hum_probability = 1.0;
        settings.ambience.hum_level_dbfs = Span::fixed(-65.0);
        let mut rig = ready(&settings, 13);
        let on = run(&mut rig, TapKind::Single, 1.0);
        assert!(
            rig.world
                .fault_log()
                .iter()
                .any(|e| e.kind == FaultKind::MainsHum)
        );
        let ratio = [50.0, 60.0]
            .iter()
            .map(|f| bin_power(&on, *f) / bin_power(&off, *f))
            .fold(0.0, f64::max);
        assert!(ratio > 5.0, "{ratio}");
    }

    #[test]
    #[ignore = "long suite: scripts/learning-benchmark --long-suite"]
    fn random_faults_follow_their_rates() {
        let mut settings = quiet();
        settings.faults.dropout_per_clip = Span::fixed(1.0);
        settings.faults.crc_click_per_clip = 1.0;
        settings.ambience.transient_rate_per_s = Span::fixed(1.0);
        let mut counts = [0usize; 3];
        for seed in 0..12 {
            let (_, rig) = record_scripted(&settings, seed, TapKind::Single, 7.0).unwrap();
            for e in rig.world.fault_log() {
                match e.kind {
                    FaultKind::ZeroFilledGap
                    | FaultKind::DroppedSamples
                    | FaultKind::RepeatedBlock => counts[0] += 1,
                    FaultKind::CrcClick => counts[1] += 1,
                    FaultKind::Transient(_) => counts[2] += 1,
                    _ => {}
                }
            }
        }
        assert!(counts.iter().all(|c| (3..40).contains(c)), "{counts:?}");
    }

    #[test]
    fn simulated_taps_fall_inside_the_range_of_the_human_references() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/refs");
        let names = [
            "human_single_a",
            "human_single_b",
            "human_double_a",
            "human_double_b",
        ];
        let paths: Vec<std::path::PathBuf> = names
            .iter()
            .map(|n| std::path::Path::new(dir).join(format!("{n}.wav")))
            .collect();
        if !paths.iter().all(|p| p.exists()) {
            shared::test_support::skip(format_args!("the human reference clips are not in {dir}"));
            return;
        }
        let mut report = CalibrationReport::default();
        for (name, path) in names.iter().zip(&paths) {
            let clip = shared::wav::load_wav(path).unwrap();
            report.real.push((
                name.to_string(),
                analyse(&clip.samples, SAMPLE_RATE_HZ).unwrap(),
            ));
        }
        for (label, samples) in
            calibration_clips(&calibration_world(), CALIBRATION_SPEED_RAD_S, 1).unwrap()
        {
            report
                .sim
                .push((label, analyse(&samples, SAMPLE_RATE_HZ).unwrap()));
        }
        println!("{}", report.render(&TOLERANCE));
        // The level and decay T60 are what `calibrate --fit` fits; the nominal world was tuned
        // on the other figures (the human taps' 10 ms level lies over the scripted tap's there).
        let deviations: Vec<_> = report
            .deviations(&TOLERANCE)
            .into_iter()
            .filter(|d| d.figure != LEVEL && d.figure != DECAY_T60)
            .collect();
        assert!(deviations.is_empty(), "{deviations:#?}");
    }
}
