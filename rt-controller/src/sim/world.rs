//! The whole simulated world behind the traits: [`World`] steps the finger, its link and the
//! acoustic chain substep by substep up to the time it is asked about, and records impacts
//! ([`ImpactEvent`]) and faults.

use shared::config::sim::SimSettings;

use super::acoustics::{AcousticSession, Acoustics, SubstepDrive, episode_latency_ns};
use super::fault::{FaultEvent, FaultKind, FaultLog};
use super::finger::{Finger, FingerParams};
use super::link::{JointSample, Link, LinkParams};
use super::motor::MotorDrive;
use super::recorder::{BlockRing, Recorder, RecorderParams};
use super::stream::{Draw, Stream, normal, stream_rng};
use super::timebase::{
    SUBSTEP_SAMPLES, sample_at_or_after_ns, sample_offset_ns, substeps_until_ns,
};
use super::transient::TransientKind;

const LOG_CAPACITY: usize = 4096;
const FORCED_TRANSIENTS: usize = 4;

/// Added to an episode's number to key its noise streams in evaluation: evaluation episodes
/// draw their noise (drift steps, dynamics, latency, gain, sensor, pad, motor, room and fault
/// noise) from streams no training episode of a run of fewer than 2^48 episodes uses.
pub(crate) const EVALUATION_NOISE_KEY: u64 = 1 << 48;

/// An audible impact of the fingertip on the pad.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImpactEvent {
    /// Capture sample at which the sound reaches the microphone, from the world's origin.
    pub sample: u64,
    /// Controller-clock time of the impact itself (ns).
    pub t_ns: u64,
    /// Normal tip speed (m/s).
    pub tip_speed_m_s: f64,
}

/// Finger, link, acoustics and recorder over one timeline.
#[derive(Debug)]
pub(crate) struct World {
    settings: SimSettings,
    seed: u64,
    episode: u64,
    noise_key_offset: u64,
    origin_ns: u64,
    substep: u64,
    session_finger: FingerParams,
    finger_params: FingerParams,
    finger: Finger,
    link: Link,
    acoustics: Acoustics,
    propagation_samples: f64,
    recorder: Recorder,
    session_latency_s: f64,
    log: FaultLog,
    impacts: Vec<ImpactEvent>,
    forced: [Option<(TransientKind, u64)>; FORCED_TRANSIENTS],
    block: [f32; SUBSTEP_SAMPLES],
}

impl World {
    /// A world whose sample 0 is captured at `origin_ns`; settings must be valid.
    pub(crate) fn new(settings: &SimSettings, seed: u64, origin_ns: u64) -> Self {
        let r = settings.draws_rig();
        let mut finger_rng = stream_rng(seed, Stream::SessionFinger, 0);
        let mut draw = Draw::new(&mut finger_rng, r);
        let mut contact_rng = stream_rng(seed, Stream::SessionPad, 1);
        let mut contact_draw = Draw::new(&mut contact_rng, r);
        let restitution = contact_draw.span(settings.contact.restitution);
        let backlash = contact_draw
            .span(settings.contact.backlash_deg)
            .to_radians();
        let session_finger = FingerParams::draw(
            &settings.finger,
            restitution,
            backlash,
            settings.contact.min_speed_m_s,
            &mut draw,
        );
        let link = LinkParams::new(
            draw.span(settings.finger.command_latency_ms) * 1e-3,
            draw.span(settings.finger.feedback_latency_ms) * 1e-3,
            draw.span(settings.finger.position_noise_deg).to_radians(),
            settings.finger.velocity_noise_rad_s,
        );
        let session = AcousticSession::draw(settings, seed);
        let mut fault_rng = stream_rng(seed, Stream::SessionFaults, 0);
        let recorder_params = RecorderParams::draw(
            &settings.mic,
            &settings.faults,
            &mut Draw::new(&mut fault_rng, r),
        );
        let acoustics = Acoustics::new(settings, &session, seed, 0);
        let mut log = FaultLog::with_capacity(LOG_CAPACITY);
        if session.has_hum() {
            log.push(FaultEvent {
                kind: FaultKind::MainsHum,
                sample: 0,
                t_ns: origin_ns,
                len_samples: 0,
            });
        }
        let latency_ns = episode_latency_ns(settings, recorder_params.latency_s, seed, 0);
        let mut recorder = Recorder::new(
            recorder_params,
            origin_ns,
            stream_rng(seed, Stream::EpisodeFaults, 0),
        );
        recorder.begin_episode(latency_ns, stream_rng(seed, Stream::EpisodeFaults, 0));
        let mut world = Self {
            settings: settings.clone(),
            seed,
            episode: 0,
            noise_key_offset: 0,
            origin_ns,
            substep: 0,
            session_finger,
            finger_params: session_finger,
            finger: Finger::at_rest(settings.finger.rest_angle_rad),
            link: Link::new(link, stream_rng(seed, Stream::EpisodeLink, 0)),
            propagation_samples: session.propagation_samples(),
            acoustics,
            recorder,
            session_latency_s: recorder_params.latency_s,
            log,
            impacts: Vec::with_capacity(LOG_CAPACITY),
            forced: [None; FORCED_TRANSIENTS],
            block: [0.0; SUBSTEP_SAMPLES],
        };
        world.finger_params = world.draw_episode_finger(0, session_finger.pad_angle_rad);
        world.record_joint();
        world
    }

    fn draw_episode_finger(&self, episode: u64, pad_before: f64) -> FingerParams {
        if !self.settings.randomize {
            return self.session_finger;
        }
        let mut rng = stream_rng(self.seed, Stream::EpisodeFinger, self.noise_key(episode));
        let span = self.settings.finger.pad_angle_rad;
        let pad = if episode == 0 {
            pad_before
        } else {
            (pad_before + self.settings.finger.pad_drift_episode_rad * normal(&mut rng))
                .clamp(span.min, span.max)
        };
        self.session_finger
            .for_episode(self.settings.finger.dynamics_episode_frac, pad, &mut rng)
    }

    /// How much louder this session hears a human tap than the nominal world (dB,
    /// [`super::reference::human_tap_level_offset_db`]).
    pub(crate) fn human_tap_level_offset_db(&self) -> f64 {
        super::reference::human_tap_level_offset_db(&self.settings, self.seed)
    }

    /// The key of episode `episode`'s noise streams.
    fn noise_key(&self, episode: u64) -> u64 {
        episode.wrapping_add(self.noise_key_offset)
    }

    /// Draws every following episode's noise from the evaluation streams
    /// ([`EVALUATION_NOISE_KEY`]); the rig and what was played on it stay.
    pub(crate) fn use_evaluation_noise(&mut self) {
        self.noise_key_offset = EVALUATION_NOISE_KEY;
    }

    /// Counts `episodes` episodes as played: the pad drift walks through each of them, so the
    /// next [`Self::begin_episode`] draws what it would after them.
    pub(crate) fn skip_episodes(&mut self, episodes: u64) {
        for _ in 0..episodes {
            self.episode += 1;
            self.finger_params =
                self.draw_episode_finger(self.episode, self.finger_params.pad_angle_rad);
        }
    }

    /// Starts the next episode: re-draws the per-episode values, puts the finger at rest
    /// (zero velocity, no stall, pending commands dropped) and silences pad, room and motor.
    /// Time goes on; audio captured before stays deliverable.
    pub(crate) fn begin_episode(&mut self) {
        self.episode += 1;
        self.finger_params =
            self.draw_episode_finger(self.episode, self.finger_params.pad_angle_rad);
        let key = self.noise_key(self.episode);
        self.finger = Finger::at_rest(self.settings.finger.rest_angle_rad);
        self.link
            .begin_episode(stream_rng(self.seed, Stream::EpisodeLink, key));
        let first = self.substep * SUBSTEP_SAMPLES as u64;
        self.acoustics
            .begin_episode(&self.settings, self.seed, key, first);
        let latency = episode_latency_ns(&self.settings, self.session_latency_s, self.seed, key);
        self.recorder
            .begin_episode(latency, stream_rng(self.seed, Stream::EpisodeFaults, key));
        self.forced = [None; FORCED_TRANSIENTS];
        self.record_joint();
    }

    /// Runs every whole substep that ends at or before `now_ns`.
    pub(crate) fn advance_to(&mut self, now_ns: u64) {
        let target = substeps_until_ns(now_ns.saturating_sub(self.origin_ns));
        while self.substep < target {
            self.step();
        }
    }

    fn step(&mut self) {
        if let Some(target) = self.link.due(self.substep) {
            self.finger.set_target(target);
        }
        let step = self.finger.step(&self.finger_params);
        let first = self.substep * SUBSTEP_SAMPLES as u64;
        let drive = SubstepDrive {
            impact: step
                .impact
                .map(|i| (i.frac * SUBSTEP_SAMPLES as f64, i.tip_speed_m_s)),
            in_contact: step.in_contact,
            motor: MotorDrive {
                velocity_start_rad_s: step.velocity_start_rad_s,
                velocity_end_rad_s: step.velocity_end_rad_s,
                desired_rad_s: step.desired_rad_s,
                pressing: step.pressing && !self.finger.is_blocked(),
                max_speed_rad_s: self.finger_params.max_speed_rad_s,
            },
        };
        if let Some(i) = step.impact
            && self.impacts.len() < self.impacts.capacity()
        {
            let at = first as f64 + i.frac * SUBSTEP_SAMPLES as f64;
            self.impacts.push(ImpactEvent {
                sample: (at + self.propagation_samples).ceil() as u64,
                t_ns: self.origin_ns
                    + sample_offset_ns(first)
                    + (i.frac * 1e9 * super::timebase::SUBSTEP_S) as u64,
                tip_speed_m_s: i.tip_speed_m_s,
            });
        }
        self.start_forced_transients(first);
        if let Some(t) = self.acoustics.render(first, &drive, &mut self.block) {
            self.log_at(FaultKind::Transient(t.kind), t.sample, t.len);
        }
        self.recorder.push(first, &self.block, &mut self.log);
        self.substep += 1;
        self.record_joint();
    }

    fn start_forced_transients(&mut self, first: u64) {
        let last = first + SUBSTEP_SAMPLES as u64 - 1;
        for i in 0..FORCED_TRANSIENTS {
            let Some(Some((kind, at))) = self.forced.get(i).copied() else {
                continue;
            };
            if at <= last
                && let Some(len) = self.acoustics.start_transient(kind)
            {
                self.log_at(FaultKind::Transient(kind), first, len);
                if let Some(slot) = self.forced.get_mut(i) {
                    *slot = None;
                }
            }
        }
    }

    fn log_at(&mut self, kind: FaultKind, sample: u64, len_samples: u64) {
        self.log.push(FaultEvent {
            kind,
            sample,
            t_ns: self.origin_ns + sample_offset_ns(sample),
            len_samples,
        });
    }

    fn record_joint(&mut self) {
        self.link.record(JointSample {
            substep: self.substep,
            angle_rad: self.finger.angle_rad(),
            velocity_rad_s: self.finger.velocity_rad_s(),
            current_a: self.finger.current_a(&self.finger_params),
            stalled: self.finger.is_blocked(),
        });
    }

    /// Queues a joint target sent at `now_ns`.
    pub(crate) fn send_command(&mut self, now_ns: u64, target_rad: f64) {
        self.advance_to(now_ns);
        self.link.send(self.substep, target_rad);
    }

    /// What the sensors report at `now_ns`, and the controller-clock time it refers to.
    pub(crate) fn measure(&mut self, now_ns: u64) -> (JointSample, u64) {
        self.advance_to(now_ns);
        let m = self.link.measure(self.substep);
        let t_ns = self.origin_ns + sample_offset_ns(m.substep * SUBSTEP_SAMPLES as u64);
        (m, t_ns)
    }

    /// Forces a fault at capture time `at_ns`; false if the kind cannot be forced or its queue is full.
    pub(crate) fn inject_fault(&mut self, kind: FaultKind, at_ns: u64) -> bool {
        let sample = sample_at_or_after_ns(at_ns.saturating_sub(self.origin_ns));
        match kind {
            FaultKind::Transient(t) => match self.forced.iter_mut().find(|f| f.is_none()) {
                Some(slot) => {
                    *slot = Some((t, sample));
                    true
                }
                None => false,
            },
            FaultKind::ZeroFilledGap
            | FaultKind::DroppedSamples
            | FaultKind::RepeatedBlock
            | FaultKind::CrcClick => self.recorder.force(kind, sample),
            FaultKind::Clipping | FaultKind::MainsHum => false,
        }
    }

    /// The delivered-block ring.
    pub(crate) fn ring(&mut self) -> &mut BlockRing {
        self.recorder.ring()
    }

    /// Every logged fault.
    pub(crate) fn faults(&self) -> &[FaultEvent] {
        self.log.events()
    }

    /// Every audible impact so far.
    pub(crate) fn impacts(&self) -> &[ImpactEvent] {
        &self.impacts
    }

    /// The input latency applied now (ns).
    pub(crate) fn input_latency_ns(&self) -> u64 {
        self.recorder.latency_ns()
    }

    /// This episode's pad angle (rad).
    pub(crate) fn pad_angle_rad(&self) -> f64 {
        self.finger_params.pad_angle_rad
    }

    /// The true joint angle now (rad).
    pub(crate) fn angle_rad(&self) -> f64 {
        self.finger.angle_rad()
    }

    /// The true joint velocity now (rad/s).
    pub(crate) fn velocity_rad_s(&self) -> f64 {
        self.finger.velocity_rad_s()
    }

    /// Episodes begun since construction.
    pub(crate) fn episode(&self) -> u64 {
        self.episode
    }

    /// The controller-clock time the world has simulated up to (ns).
    pub(crate) fn time_ns(&self) -> u64 {
        self.origin_ns + sample_offset_ns(self.substep * SUBSTEP_SAMPLES as u64)
    }

    /// The joint's target as the finger sees it (rad), after the command latency.
    pub(crate) fn target_rad(&self) -> f64 {
        self.finger.target_rad()
    }

    /// Whether the fingertip rests on the pad.
    pub(crate) fn in_contact(&self) -> bool {
        self.finger.in_contact()
    }

    /// The finger's halt-on-collision state.
    pub(crate) fn is_stalled(&self) -> bool {
        self.finger.is_blocked()
    }
}
