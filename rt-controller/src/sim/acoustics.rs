//! Everything between an impact and the converter, one substep at a time: [`Acoustics`]
//! (pad and motor noise → microphone filters and gain → room → background) driven by a
//! [`SubstepDrive`]. The microphone and room are linear and time-invariant, so running the
//! microphone first is the same sound at less cost (see `room`).
//!
//! The chain's session values are drawn from their own streams; [`Acoustics::nominal_norm`]
//! fixes the reference-unit scale so a nominal 0.6 m/s tap peaks at `reference_peak_dbfs` at
//! nominal gain, whatever the session's randomised pad, room and microphone do to it.

use rand_chacha::ChaCha8Rng;
use shared::config::sim::SimSettings;

use super::ambience::{Ambience, AmbienceParams, TransientStart};
use super::motor::{MotorDrive, MotorNoise, MotorParams};
use super::pad::{ContactParams, Pad, PadModes};
use super::room::{MicChain, MicParams, Room, RoomParams};
use super::stream::{Draw, Stream, normal, stream_rng, uniform};
use super::timebase::SUBSTEP_SAMPLES;
use super::transient::TransientKind;

const NORM_SPEED_M_S: f64 = 0.6;

/// The world's input to the acoustics for one substep.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct SubstepDrive {
    /// An impact: offset into the substep (samples) and normal tip speed (m/s).
    pub impact: Option<(f64, f64)>,
    /// The fingertip rests on the pad (mutes the ring).
    pub in_contact: bool,
    /// The joint's motion, for the motor noise.
    pub motor: MotorDrive,
}

/// The session's drawn acoustic values.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct AcousticSession {
    contact: ContactParams,
    modes: PadModes,
    room: RoomParams,
    mic: MicParams,
    ambience: AmbienceParams,
    motor: MotorParams,
}

impl AcousticSession {
    /// Draws the session from `seed`.
    pub(crate) fn draw(settings: &SimSettings, seed: u64) -> Self {
        let r = settings.draws_rig();
        let mut pad_rng = stream_rng(seed, Stream::SessionPad, 0);
        let mut pad_draw = Draw::new(&mut pad_rng, r);
        let contact = ContactParams::draw(&settings.contact, &settings.pad, &mut pad_draw);
        let modes = PadModes::draw(&settings.pad, &mut pad_draw);
        let mut room_rng = stream_rng(seed, Stream::SessionRoom, 0);
        let mut room_draw = Draw::new(&mut room_rng, r);
        let room = RoomParams::draw(&settings.room, &mut room_draw);
        let mic = MicParams::draw(
            &settings.mic,
            settings.pad.reference_peak_dbfs,
            &mut room_draw,
        );
        let mut amb_rng = stream_rng(seed, Stream::SessionAmbience, 0);
        let ambience = AmbienceParams::draw(&settings.ambience, &mut Draw::new(&mut amb_rng, r));
        let ref_per_fs = libm::pow(10.0, -settings.pad.reference_peak_dbfs / 20.0);
        let mut motor_rng = stream_rng(seed, Stream::SessionMotor, 0);
        let motor = MotorParams::draw(
            &settings.motor,
            ref_per_fs,
            &mut Draw::new(&mut motor_rng, r),
        );
        Self {
            contact,
            modes,
            room,
            mic,
            ambience,
            motor,
        }
    }

    /// Whether the session has mains hum.
    pub(crate) fn has_hum(&self) -> bool {
        self.ambience.hum
    }

    /// Replaces the contact values (the human reference uses a fingertip, not the robot's).
    pub(crate) fn set_contact(&mut self, contact: ContactParams) {
        self.contact = contact;
    }

    /// The contact values.
    pub(crate) fn contact(&self) -> ContactParams {
        self.contact
    }

    /// Acoustic delay from pad to microphone (samples).
    pub(crate) fn propagation_samples(&self) -> f64 {
        self.mic.propagation_samples
    }
}

/// The acoustic chain.
#[derive(Debug, Clone)]
pub(crate) struct Acoustics {
    mic_params: MicParams,
    gain_episode_db: f64,
    pad: Pad,
    motor: MotorNoise,
    room: Room,
    mic: MicChain,
    ambience: Ambience,
    pad_rng: ChaCha8Rng,
}

impl Acoustics {
    /// The scale from the bank's sum to reference units, found by striking the nominal pad.
    pub(crate) fn nominal_norm(settings: &SimSettings) -> f64 {
        let nominal = SimSettings {
            randomize: false,
            ..settings.clone()
        };
        let session = AcousticSession::draw(&nominal, 0);
        let mut contact = session.contact;
        contact.bump_probability = 0.0;
        contact.attack_noise_db = -300.0;
        let mut rng = stream_rng(0, Stream::EpisodePad, 0);
        let mut pad = Pad::new(contact, &session.modes, 1.0, &mut rng);
        let mut room = Room::new(session.room);
        pad.strike(0.0, NORM_SPEED_M_S, &mut rng);
        let mut peak = 0.0f32;
        for s in 0..441 {
            let mut block = [0.0; SUBSTEP_SAMPLES];
            pad.render((s * SUBSTEP_SAMPLES) as u64, &mut block);
            room.process(&mut block);
            peak = block.iter().fold(peak, |m, v| m.max(v.abs()));
        }
        if peak > 0.0 {
            1.0 / f64::from(peak)
        } else {
            1.0
        }
    }

    /// The chain for `session`, with episode 0's random streams, starting at `first_sample`.
    pub(crate) fn new(
        settings: &SimSettings,
        session: &AcousticSession,
        seed: u64,
        first_sample: u64,
    ) -> Self {
        let norm = Self::nominal_norm(settings);
        let mut pad_rng = stream_rng(seed, Stream::EpisodePad, 0);
        let pad = Pad::new(session.contact, &session.modes, norm, &mut pad_rng);
        let mut acoustics = Self {
            mic_params: session.mic,
            gain_episode_db: 0.0,
            pad,
            motor: MotorNoise::new(session.motor, stream_rng(seed, Stream::EpisodeMotor, 0)),
            room: Room::new(session.room),
            mic: MicChain::new(&session.mic, 0.0),
            ambience: Ambience::new(
                session.ambience.clone(),
                stream_rng(seed, Stream::EpisodeAmbience, 0),
                first_sample,
            ),
            pad_rng,
        };
        acoustics.draw_episode_gain(settings, seed, 0);
        acoustics
    }

    fn draw_episode_gain(&mut self, settings: &SimSettings, seed: u64, episode: u64) {
        let mut rng = stream_rng(seed, Stream::EpisodeMic, episode);
        let spread = settings.mic.gain_episode_db;
        self.gain_episode_db = if settings.randomize {
            uniform(&mut rng, -spread, spread)
        } else {
            0.0
        };
        self.mic.set_gain(&self.mic_params, self.gain_episode_db);
    }

    /// Silences the pad, room and microphone and starts episode `episode`'s streams at `first_sample`.
    pub(crate) fn begin_episode(
        &mut self,
        settings: &SimSettings,
        seed: u64,
        episode: u64,
        first_sample: u64,
    ) {
        self.pad_rng = stream_rng(seed, Stream::EpisodePad, episode);
        self.pad.reset(&mut self.pad_rng);
        self.room.reset();
        self.mic.reset();
        self.motor
            .reset(stream_rng(seed, Stream::EpisodeMotor, episode));
        self.ambience.begin_episode(
            stream_rng(seed, Stream::EpisodeAmbience, episode),
            first_sample,
        );
        self.draw_episode_gain(settings, seed, episode);
    }

    /// Starts a transient now; its length (samples), or `None` when the room is full.
    pub(crate) fn start_transient(&mut self, kind: TransientKind) -> Option<u64> {
        self.ambience.start_transient(kind)
    }

    /// Renders the substep starting at `first_sample` into `out` (full-scale units, before the converter).
    pub(crate) fn render(
        &mut self,
        first_sample: u64,
        drive: &SubstepDrive,
        out: &mut [f32; SUBSTEP_SAMPLES],
    ) -> Option<TransientStart> {
        self.pad.set_muted(drive.in_contact);
        if let Some((offset, speed)) = drive.impact {
            let at = first_sample as f64 + offset + self.mic_params.propagation_samples;
            self.pad.strike(at, speed, &mut self.pad_rng);
        }
        self.pad.render(first_sample, out);
        self.motor.render(&drive.motor, out);
        self.mic.process(out);
        self.room.process(out);
        self.ambience.render(first_sample, out)
    }
}

/// Draws the episode's input latency around the session's (ns), at least 1 ms.
pub(crate) fn episode_latency_ns(
    settings: &SimSettings,
    session_latency_s: f64,
    seed: u64,
    episode: u64,
) -> u64 {
    let mut rng = stream_rng(seed, Stream::EpisodeMic, episode ^ 0x4C41_5445_4E43_5900);
    let jitter = if settings.randomize {
        normal(&mut rng) * settings.mic.latency_episode_ms * 1e-3
    } else {
        0.0
    };
    ((session_latency_s + jitter).max(1e-3) * 1e9) as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_nominal_tap_peaks_at_the_reference_level() {
        let mut settings = SimSettings::paper();
        settings.contact.bump_probability = 0.0;
        settings.pad.attack_noise_db.nominal = -20.0;
        let session = AcousticSession::draw(&settings, 1);
        let mut sut = Acoustics::new(&settings, &session, 1, 0);
        let mut peak = 0.0f32;
        for s in 0..2000u64 {
            let drive = SubstepDrive {
                impact: (s == 10).then_some((0.0, 0.6)),
                ..SubstepDrive::default()
            };
            let mut block = [0.0; SUBSTEP_SAMPLES];
            sut.render(s * SUBSTEP_SAMPLES as u64, &drive, &mut block);
            peak = block.iter().fold(peak, |m, v| m.max(v.abs()));
        }
        let db = 20.0 * f64::from(peak).log10();
        assert!((db + 6.0).abs() < 1.0, "{db}");
    }
}
