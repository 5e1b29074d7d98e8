//! The devices a command drives, chosen by `--hand` and `--audio` ([`spec`]): [`Rig`], built
//! by [`Rig::build`] at a [`Pace`], with its [`RigClock`] and [`RigError`].
//!
//! | `--hand` | `--audio` | hand | microphone | clock |
//! | --- | --- | --- | --- | --- |
//! | `sim` | `sim` | `SimHand` | `SimMicrophone` | the world's `SimClock` (faster than real time); with [`Pace::RealTime`] `MonotonicClock`, both shifted ([`shifted::TimeShifted`]) |
//! | `serial:PORT` | `cpal[:DEVICE]` | `SerialHand` | `CpalMicrophone` | `MonotonicClock` |
//! | `serial:PORT` | `sim` | `SerialHand` | `SimMicrophone`, [`shifted::TimeShifted`] | `MonotonicClock` |
//! | `sim` | `cpal[:DEVICE]` | `SimHand`, [`shifted::TimeShifted`] | `CpalMicrophone` | `MonotonicClock` |
//!
//! The mixed rigs are for bench checks of one real device: with a real hand and the simulated
//! microphone the simulated room hears no tap (the simulated finger stays at rest), and with
//! the simulated hand and a real microphone the room's sound has nothing to do with the finger.
//! Every rig with a simulated part draws its world from the run seed and the `[sim]` settings.

pub mod shifted;
pub mod spec;

use shared::config::Settings;

use crate::audio::AudioSource;
use crate::audio::cpal_source::{CpalMicrophone, CpalOpenError, CpalSettings};
use crate::clock::{Clock, MonotonicClock, SimClock};
use crate::hand::Hand;
use crate::hand::serial::{SerialHand, SerialHandSettings, SerialOpenError};
use crate::sim::{SimEpisodes, SimError, SimRig};
use shifted::TimeShifted;
pub use spec::{AudioSpec, HandSpec};

/// How fast an all-simulated rig runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Pace {
    /// As fast as the machine can simulate, on the world's simulated clock.
    #[default]
    Fast,
    /// At the wall clock's speed, as a real hand runs: the simulated devices on
    /// `CLOCK_MONOTONIC`, so a learner beside it sees the timing of the hardware.
    RealTime,
}

/// The loop's clock: simulated when every device is simulated (at [`Pace::Fast`]), else the
/// host's.
#[derive(Debug, Clone)]
pub enum RigClock {
    /// Jumps to each deadline.
    Sim(SimClock),
    /// `CLOCK_MONOTONIC`, sleeping to each deadline.
    Monotonic(MonotonicClock),
}

impl RigClock {
    /// True when the clock is the simulated one, which jumps to each deadline.
    pub fn is_simulated(&self) -> bool {
        matches!(self, Self::Sim(_))
    }
}

impl Clock for RigClock {
    fn now_ns(&self) -> u64 {
        match self {
            Self::Sim(clock) => clock.now_ns(),
            Self::Monotonic(clock) => clock.now_ns(),
        }
    }

    fn sleep_until_ns(&mut self, deadline_ns: u64) {
        match self {
            Self::Sim(clock) => clock.sleep_until_ns(deadline_ns),
            Self::Monotonic(clock) => clock.sleep_until_ns(deadline_ns),
        }
    }
}

/// A device could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    /// The simulator refused its settings.
    #[error("cannot build the simulator")]
    Sim(#[from] SimError),
    /// The hand's serial port did not open.
    #[error("cannot open the hand")]
    Serial(#[from] SerialOpenError),
    /// The audio input did not open.
    #[error("cannot open the audio input")]
    Audio(#[from] CpalOpenError),
}

/// The hand, microphone and clock of one run.
pub struct Rig {
    /// The finger.
    pub hand: Box<dyn Hand>,
    /// The microphone.
    pub audio: Box<dyn AudioSource>,
    /// The clock the loop runs on.
    pub clock: RigClock,
    /// The simulated world, when a part is simulated: its episodes, never its ground truth.
    pub world: Option<SimEpisodes>,
    /// What the rig is, in words, for the run's log.
    pub description: String,
    /// With a simulated microphone, how much louder its session hears a human tap than the
    /// nominal world (dB, [`SimEpisodes::human_tap_level_offset_db`]); `None` with a real microphone.
    pub simulated_reference_offset_db: Option<f64>,
}

impl std::fmt::Debug for Rig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Rig")
            .field("clock", &self.clock)
            .field("description", &self.description)
            .finish_non_exhaustive()
    }
}

impl Rig {
    /// Opens the devices `hand` and `audio` name; simulated parts use `settings.sim` and
    /// `seed`, the serial hand takes its limits and rest angle from `settings.control`. `pace`
    /// applies to an all-simulated rig; one with a real device runs at the wall clock's pace.
    pub fn build(
        hand: &HandSpec,
        audio: &AudioSpec,
        pace: Pace,
        settings: &Settings,
        seed: u64,
    ) -> Result<Self, RigError> {
        let sim = || SimRig::new(&settings.sim, seed).map(SimRig::into_parts);
        let origin_ns = MonotonicClock::read_ns();
        let rig = match (hand, audio) {
            (HandSpec::Sim, AudioSpec::Sim) if pace == Pace::RealTime => {
                let (sim_hand, sim_microphone, _, world) = sim()?;
                Self {
                    hand: Box::new(TimeShifted::new(sim_hand, origin_ns)),
                    audio: Box::new(TimeShifted::new(sim_microphone, origin_ns)),
                    clock: RigClock::Monotonic(MonotonicClock),
                    simulated_reference_offset_db: Some(world.human_tap_level_offset_db()),
                    world: Some(world.into_episodes()),
                    description: format!(
                        "simulated hand and microphone at real-time pace (seed {seed})"
                    ),
                }
            }
            (HandSpec::Sim, AudioSpec::Sim) => {
                let (sim_hand, sim_microphone, sim_clock, world) = sim()?;
                Self {
                    hand: Box::new(sim_hand),
                    audio: Box::new(sim_microphone),
                    clock: RigClock::Sim(sim_clock),
                    simulated_reference_offset_db: Some(world.human_tap_level_offset_db()),
                    world: Some(world.into_episodes()),
                    description: format!("simulated hand and microphone (seed {seed})"),
                }
            }
            (HandSpec::Serial { port_path }, AudioSpec::Sim) => {
                let hand = serial_hand(port_path, settings)?;
                let (_, sim_microphone, _, world) = sim()?;
                Self {
                    hand: Box::new(hand),
                    audio: Box::new(TimeShifted::new(sim_microphone, origin_ns)),
                    clock: RigClock::Monotonic(MonotonicClock),
                    simulated_reference_offset_db: Some(world.human_tap_level_offset_db()),
                    world: Some(world.into_episodes()),
                    description: format!(
                        "Ability Hand on {port_path} with the simulated microphone (seed \
                         {seed}); the simulated room hears no tap"
                    ),
                }
            }
            (HandSpec::Sim, AudioSpec::Cpal { device }) => {
                let microphone = cpal_microphone(device)?;
                let (sim_hand, _, _, world) = sim()?;
                let label = microphone.device_label().to_owned();
                Self {
                    hand: Box::new(TimeShifted::new(sim_hand, origin_ns)),
                    audio: Box::new(microphone),
                    clock: RigClock::Monotonic(MonotonicClock),
                    simulated_reference_offset_db: None,
                    world: Some(world.into_episodes()),
                    description: format!(
                        "simulated hand (seed {seed}) with the microphone {label}; the \
                         microphone does not hear the simulated finger"
                    ),
                }
            }
            (HandSpec::Serial { port_path }, AudioSpec::Cpal { device }) => {
                let hand = serial_hand(port_path, settings)?;
                let microphone = cpal_microphone(device)?;
                let description = format!(
                    "Ability Hand on {port_path} with the microphone {}",
                    microphone.device_label()
                );
                Self {
                    hand: Box::new(hand),
                    audio: Box::new(microphone),
                    clock: RigClock::Monotonic(MonotonicClock),
                    world: None,
                    description,
                    simulated_reference_offset_db: None,
                }
            }
        };
        Ok(rig)
    }
}

fn serial_hand(
    port_path: &str,
    settings: &Settings,
) -> Result<SerialHand<serialport::TTYPort, MonotonicClock>, SerialOpenError> {
    let control = &settings.control;
    SerialHand::open(
        SerialHandSettings {
            port_path: port_path.to_owned(),
            target_range_rad: [control.angle_min_rad as f32, control.angle_max_rad as f32],
            rest_angle_rad: control.rest_angle_rad as f32,
            ..SerialHandSettings::default()
        },
        MonotonicClock,
    )
}

fn cpal_microphone(device: &Option<String>) -> Result<CpalMicrophone, CpalOpenError> {
    CpalMicrophone::open(&CpalSettings {
        device: device.clone(),
        ..CpalSettings::default()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_all_simulated_rig_runs_on_the_simulated_clock() {
        let sut = Rig::build(
            &HandSpec::Sim,
            &AudioSpec::Sim,
            Pace::Fast,
            &Settings::default(),
            3,
        )
        .unwrap();
        assert!(matches!(sut.clock, RigClock::Sim(_)));
        assert!(sut.world.is_some());
        assert_eq!(sut.audio.sample_rate_hz(), 44_100);
        assert!(sut.description.contains("seed 3"));
    }

    #[test]
    fn a_real_time_simulated_rig_runs_on_the_wall_clock() {
        let sut = Rig::build(
            &HandSpec::Sim,
            &AudioSpec::Sim,
            Pace::RealTime,
            &Settings::default(),
            3,
        )
        .unwrap();
        assert!(matches!(sut.clock, RigClock::Monotonic(_)));
        assert!(sut.world.is_some());
        assert!(sut.description.contains("real-time pace"));
    }

    #[test]
    fn a_missing_serial_port_is_an_error_naming_it() {
        let hand = HandSpec::Serial {
            port_path: "/dev/soundtap-no-such-port".to_owned(),
        };
        let err =
            Rig::build(&hand, &AudioSpec::Sim, Pace::Fast, &Settings::default(), 1).unwrap_err();
        let chain = format!("{:#}", anyhow::Error::from(err));
        assert!(chain.contains("/dev/soundtap-no-such-port"), "{chain}");
    }

    #[test]
    fn invalid_sim_settings_are_an_error_naming_the_key() {
        let mut settings = Settings::default();
        settings.sim.finger.tau_m_ms.nominal = -1.0;
        let err =
            Rig::build(&HandSpec::Sim, &AudioSpec::Sim, Pace::Fast, &settings, 1).unwrap_err();
        let chain = format!("{:#}", anyhow::Error::from(err));
        assert!(chain.contains("sim.finger.tau_m_ms"), "{chain}");
    }
}
