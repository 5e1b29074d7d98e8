//! What `train` and `tap` share: the options [`SettingsArgs`] (`--config`, `--preset`) and
//! [`DeviceArgs`] (`--hand`, `--audio`, `--pace`), [`load_reference`], and [`describe`], an
//! episode in one line.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use shared::config::{Preset as BasePreset, Settings};
use shared::msg::{EpisodeFlags, SuccessCriterion};
use shared::reference::{LengthFit, ReferenceTap};

use crate::control::EpisodeReport;
use crate::rig::{AudioSpec, HandSpec, Pace};
use crate::warm_start::RigFit;

/// A built-in settings preset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Preset {
    /// soundtap's defaults (`shared/config/default.toml`): the warm start's clone, refined by
    /// PPO.
    Default,
    /// PPO from random weights (`shared/config/from-scratch.toml`).
    FromScratch,
    /// The paper's setup (`shared/config/paper.toml`).
    Paper,
    /// A policy of offsets from the script a rig fit plans for each reference
    /// (`shared/config/plan-offset.toml`): untrained, it plays the plan (needs `--rig-fit`).
    PlanOffset,
}

impl Preset {
    /// The settings tree it names.
    pub fn base(self) -> BasePreset {
        match self {
            Self::Default => BasePreset::Default,
            Self::FromScratch => BasePreset::FromScratch,
            Self::Paper => BasePreset::Paper,
            Self::PlanOffset => BasePreset::PlanOffset,
        }
    }
}

/// Where the settings come from.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct SettingsArgs {
    /// Settings file (TOML); keys it leaves out take the values of its base preset (its `base`
    /// key, else `--preset`, else the default preset).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// A built-in preset instead of a file [default: default]; with `--config`, the base of a
    /// file that names none (one that names another is refused).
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
        let preset = self.preset.map(Preset::base);
        let mut settings = match &self.config {
            Some(path) => Settings::load_over(path, preset)?,
            None => preset.unwrap_or(BasePreset::Default).settings(),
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
    /// How fast a simulated hand and microphone run: `fast` (simulated time, far faster than a
    /// hand) or `real-time` (the wall clock, as a real hand runs). A rig with a real device
    /// always runs in real time.
    #[arg(long, value_enum, default_value_t = Pace::Fast)]
    pub pace: Pace,
}

/// Loads the rig fit a command's `--rig-fit` names, if it names one.
pub fn load_rig_fit(path: Option<&Path>) -> anyhow::Result<Option<RigFit>> {
    path.map(RigFit::load)
        .transpose()
        .context("the warm start's --rig-fit")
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
    let samples_s = |n: usize| n as f64 / f64::from(shared::features::SAMPLE_RATE_HZ);
    match tap.fit() {
        LengthFit::Exact => {}
        LengthFit::Trimmed { dropped_samples } => eprintln!(
            "reference {}: cut to the {:.3} s episode: the last {:.3} s (no beat in them) are dropped",
            path.display(),
            control.episode_duration_s,
            samples_s(dropped_samples)
        ),
        LengthFit::Padded { added_samples } => eprintln!(
            "reference {}: {:.3} s of silence appended to fill the {:.3} s episode",
            path.display(),
            samples_s(added_samples),
            control.episode_duration_s
        ),
    }
    Ok(tap)
}

/// One episode in a line: return, beat count, onset, attack and peak errors, DTW, whether it
/// matched by `criterion`, who played it, flags.
pub fn describe(report: &EpisodeReport, criterion: &SuccessCriterion) -> String {
    let s = &report.summary;
    let beats_ok = if s.beat_count == s.reference_beat_count {
        "ok"
    } else {
        "wrong"
    };
    let flags = EpisodeFlags(s.flags);
    let player = if flags.contains(EpisodeFlags::SCRIPTED) {
        "script".to_owned()
    } else {
        format!("policy v{}", s.policy_version)
    };
    format!(
        "episode {}: return {:.3}, beats {}/{} ({beats_ok}), onset error {:.1} ms, attack error \
         {:.1} ms, peak error {:+.1} dB, dtw {:.3}, {}, {player}{}",
        s.episode,
        s.episode_return,
        s.beat_count,
        s.reference_beat_count,
        s.onset_error_ms,
        s.attack_error_ms,
        s.peak_error_db,
        s.dtw_norm,
        if s.judge(criterion).success {
            "matches"
        } else {
            "no match"
        },
        if flags.faults().is_clean() {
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
                attack_error_ms: 1.25,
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
        let criterion = SuccessCriterion::SOUNDTAP;
        assert_eq!(
            describe(&report(1, EpisodeFlags::CLEAN), &criterion),
            "episode 4: return 1.500, beats 1/1 (ok), onset error 2.2 ms, attack error 1.2 ms, \
             peak error -1.5 dB, dtw 0.125, matches, policy v3"
        );
        let flagged = describe(&report(2, EpisodeFlags::AUDIO_DROPOUT), &criterion);
        assert!(flagged.contains("beats 2/1 (wrong)"), "{flagged}");
        assert!(flagged.contains("no match"), "{flagged}");
        assert!(flagged.ends_with("flags 0x01"), "{flagged}");
        let probe = describe(&report(1, EpisodeFlags::SCRIPTED), &criterion);
        assert!(probe.ends_with("matches, script"), "{probe}");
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
