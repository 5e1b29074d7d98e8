//! What `train` and `tap` share: the options [`SettingsArgs`] (`--config`, `--preset`) and
//! [`DeviceArgs`] (`--hand`, `--audio`), [`load_reference`], and [`Session`], a started
//! control loop on a [`Rig`] with the scorers for one reference, which plays episodes one at a
//! time ([`Session::play`]) and shuts the hand down ([`Session::shutdown`]); [`describe`] puts
//! an episode in one line.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use shared::config::Settings;
use shared::msg::EpisodeFlags;
use shared::reference::ReferenceTap;

use super::device_spec::{AudioSpec, HandSpec};
use super::rig::{Rig, RigClock};
use crate::audio::AudioSource;
use crate::control::scoring::WeightsSource;
use crate::control::{ControlLoop, EpisodeReport, Hooks, LoopConfig, ResetFailure};
use crate::hand::Hand;
use crate::ipc::publisher::Outbox;
use crate::policy_slot::PolicySlot;
use crate::score::aim::ReferenceAim;
use crate::score::{AmplitudeScorer, ClipScorer, tap_scorers};
use crate::shutdown::StopFlag;
use crate::sim::SimWorld;

/// Resets that may fail in a row before the command gives up.
pub const MAX_RESET_FAILURES: u32 = 3;

/// A built-in settings preset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Preset {
    /// soundtap's defaults (`shared/config/default.toml`).
    Default,
    /// The paper's setup (`shared/config/paper.toml`).
    Paper,
}

/// Where the settings come from.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct SettingsArgs {
    /// Settings file (TOML); keys it leaves out take the default preset's values.
    #[arg(long, value_name = "FILE", conflicts_with = "preset")]
    pub config: Option<PathBuf>,
    /// A built-in preset instead of a file [default: default].
    #[arg(long, value_enum)]
    pub preset: Option<Preset>,
    /// Draws the simulated rig (hand, pad, room, microphone) from the settings' spans for the
    /// seed instead of using the nominal rig (sets `sim.draw_rig`).
    #[arg(long)]
    pub draw_rig: bool,
    /// Recorder gain over the nominal rig's at which the reference was recorded (dB; sets
    /// `sim.reference_gain_db`): the simulated rig hears the reference this much quieter.
    #[arg(long, value_name = "DB", allow_negative_numbers = true)]
    pub reference_gain_db: Option<f64>,
}

impl SettingsArgs {
    /// The settings file, the preset, or the default preset, with the flags' overrides;
    /// validated.
    pub fn load(&self) -> anyhow::Result<Settings> {
        let mut settings = match (&self.config, self.preset) {
            (Some(path), _) => Settings::load(path)?,
            (None, Some(Preset::Paper)) => Settings::paper(),
            (None, Some(Preset::Default) | None) => Settings::default(),
        };
        settings.sim.draw_rig |= self.draw_rig;
        if let Some(gain_db) = self.reference_gain_db {
            settings.sim.reference_gain_db = gain_db;
        }
        settings
            .validate()
            .context("the settings with the command's flags")?;
        Ok(settings)
    }
}

/// Which hand and microphone to drive.
#[derive(Debug, Clone, clap::Args)]
pub struct DeviceArgs {
    /// The hand: `sim`, or `serial:PORT` for the Ability Hand.
    #[arg(long, default_value = "sim", value_name = "sim|serial:PORT")]
    pub hand: HandSpec,
    /// The microphone: `sim`, or `cpal` / `cpal:DEVICE` for an audio input. With a serial hand
    /// and `sim`, the simulated room hears no tap.
    #[arg(long, default_value = "sim", value_name = "sim|cpal[:DEVICE]")]
    pub audio: AudioSpec,
}

/// Loads the reference WAV at `path`, cut for `settings`' episode; says on stderr what the
/// loader changed (downmix, resampling, length).
pub fn load_reference(path: &Path, settings: &Settings) -> anyhow::Result<ReferenceTap> {
    if !path.exists() {
        bail!("the reference WAV {} does not exist", path.display());
    }
    let control = &settings.control;
    let (tap, notes) = ReferenceTap::load(path, control.control_hz, control.episode_duration_s)
        .with_context(|| format!("loading the reference {}", path.display()))?;
    for note in notes {
        eprintln!("reference {}: {note}", path.display());
    }
    Ok(tap)
}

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
    pub world: Option<SimWorld>,
    step_scorer: AmplitudeScorer,
    clip_scorer: ClipScorer,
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
    /// Builds the scorers for `reference`, the loop on `rig` with `config` and `policy`, and
    /// starts it (hand connected and active, microphone running).
    pub fn start(
        rig: Rig,
        settings: &Settings,
        reference: &ReferenceTap,
        config: LoopConfig,
        policy: PolicySlot,
        outbox: Outbox,
        stop: StopFlag,
    ) -> anyhow::Result<Self> {
        let n_steps = config.n_steps as usize;
        let (step_scorer, clip_scorer) = tap_scorers(
            &settings.reward,
            reference,
            rig.audio.sample_rate_hz(),
            n_steps,
        )
        .context("scoring against the reference")?;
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
            step_scorer,
            clip_scorer,
            stop,
            reset_failures: 0,
        })
    }

    /// The reference's strokes and their frame-centre aim, as the episode scorer measured them.
    pub fn reference_aim(&self) -> &ReferenceAim {
        self.clip_scorer.reference_aim()
    }

    /// Plays one episode: begins it in the simulated world, resets, runs the steps, scores and
    /// publishes, then polls `weights` and swaps. Fails after [`MAX_RESET_FAILURES`] failed
    /// resets in a row.
    pub fn play(&mut self, weights: Option<&mut dyn WeightsSource>) -> anyhow::Result<Played> {
        if self.stop.is_stop_requested() {
            return Ok(Played::Stopped);
        }
        if let Some(world) = &self.world {
            world.begin_episode();
        }
        let mut hooks = Hooks {
            step_scorer: &mut self.step_scorer,
            episode_scorer: &mut self.clip_scorer,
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

    /// Walks the finger to rest, deactivates the hand (leaves API mode) and stops the
    /// microphone.
    pub fn shutdown(&mut self) -> anyhow::Result<()> {
        self.control
            .shutdown()
            .context("deactivating the hand at shutdown")
    }
}

/// One episode in a line: return, beat count, onset and peak errors, DTW, policy, flags.
pub fn describe(report: &EpisodeReport) -> String {
    let s = &report.summary;
    let beats_ok = if s.beat_count == s.reference_beat_count {
        "ok"
    } else {
        "wrong"
    };
    let flags = EpisodeFlags(s.flags);
    format!(
        "episode {}: return {:.3}, beats {}/{} ({beats_ok}), onset error {:.1} ms, peak error \
         {:+.1} dB, dtw {:.3}, policy v{}{}",
        s.episode,
        s.episode_return,
        s.beat_count,
        s.reference_beat_count,
        s.onset_error_ms,
        s.peak_error_db,
        s.dtw_norm,
        s.policy_version,
        if flags.is_clean() {
            String::new()
        } else {
            format!(", flags {:#04x}", flags.0)
        }
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(beats: u32, flags: EpisodeFlags) -> EpisodeReport {
        EpisodeReport {
            summary: shared::msg::EpisodeSummary {
                episode: 4,
                episode_return: 1.5,
                beat_count: beats,
                reference_beat_count: 1,
                onset_error_ms: 2.25,
                peak_error_db: -1.5,
                dtw_norm: 0.125,
                policy_version: 3,
                flags: flags.0,
                ..shared::msg::EpisodeSummary::default()
            },
            recorded_steps: 50,
            published: true,
            stopped: false,
            trip: None,
        }
    }

    #[test]
    fn an_episode_is_described_in_one_line_with_its_match_figures() {
        assert_eq!(
            describe(&report(1, EpisodeFlags::CLEAN)),
            "episode 4: return 1.500, beats 1/1 (ok), onset error 2.2 ms, peak error -1.5 dB, \
             dtw 0.125, policy v3"
        );
        let flagged = describe(&report(2, EpisodeFlags::AUDIO_DROPOUT));
        assert!(flagged.contains("beats 2/1 (wrong)"), "{flagged}");
        assert!(flagged.ends_with("flags 0x01"), "{flagged}");
    }

    #[test]
    fn no_settings_option_gives_the_default_preset() {
        let sut = SettingsArgs::default();
        assert_eq!(sut.load().unwrap(), Settings::default());
    }

    #[test]
    fn the_paper_preset_gives_the_paper_settings() {
        let sut = SettingsArgs {
            preset: Some(Preset::Paper),
            ..SettingsArgs::default()
        };
        assert_eq!(sut.load().unwrap(), Settings::paper());
    }

    #[test]
    fn a_missing_settings_file_is_an_error_naming_it() {
        let sut = SettingsArgs {
            config: Some(PathBuf::from("/nonexistent/soundtap.toml")),
            ..SettingsArgs::default()
        };
        let message = format!("{:#}", sut.load().unwrap_err());
        assert!(message.contains("/nonexistent/soundtap.toml"), "{message}");
    }

    #[test]
    fn the_rig_and_reference_gain_flags_override_the_preset() {
        let sut = SettingsArgs {
            draw_rig: true,
            reference_gain_db: Some(3.0),
            ..SettingsArgs::default()
        };
        let settings = sut.load().unwrap();
        assert!(settings.sim.draws_rig());
        assert_eq!(settings.sim.reference_gain_db, 3.0);
    }

    #[test]
    fn a_reference_gain_out_of_range_is_an_error_naming_the_key() {
        let sut = SettingsArgs {
            reference_gain_db: Some(90.0),
            ..SettingsArgs::default()
        };
        let message = format!("{:#}", sut.load().unwrap_err());
        assert!(message.contains("sim.reference_gain_db"), "{message}");
    }

    #[test]
    fn a_missing_reference_is_an_error_naming_it() {
        let err =
            load_reference(Path::new("/nonexistent/tap.wav"), &Settings::default()).unwrap_err();
        assert!(
            err.to_string()
                .contains("/nonexistent/tap.wav does not exist"),
            "{err}"
        );
    }

    #[test]
    fn a_file_that_is_not_a_wav_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notes.wav");
        std::fs::write(&path, "not audio").unwrap();
        let message = format!(
            "{:#}",
            load_reference(&path, &Settings::default()).unwrap_err()
        );
        assert!(message.contains("notes.wav"), "{message}");
    }
}
