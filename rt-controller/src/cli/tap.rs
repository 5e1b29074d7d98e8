//! `rt-controller tap`: a trained policy plays a reference, and how well it matched.
//! [`TapArgs`] are the options, [`run`] the command, [`TapSummary`] what it reports.
//!
//! Each of `--episodes` episodes takes the policy's mean action (no sampling) on the rig
//! (`--hand`, `--audio`; the simulator by default, its noise on, seeded by `--seed`). An
//! episode is judged by [`EpisodeSummary::judge`]: the beat count right, the mean absolute error of the matched
//! onsets at most [`shared::msg::SUCCESS_ONSET_ERROR_MS`], the peak level within [`shared::msg::SUCCESS_PEAK_ERROR_DB`].
//!
//! Output: one line per episode, then the summary. With `--json` the episode lines go to
//! stderr and stdout holds one JSON object, its last line, with exactly `success_rate`,
//! `beat_count_accuracy`, `onset_error_ms`, `peak_error_db` and `dtw_norm`: means over the
//! episodes (the onset error over the episodes where an onset matched, `null` if none did;
//! the peak error as a magnitude). `--wait-key` waits for Enter before each episode;
//! `--save-wav DIR` writes each episode's clip as `DIR/episode-NNN.wav`; `--jsonl FILE` writes
//! one [`EpisodeRow`] per episode as a line of JSON (what `learner report` tabulates).

use std::io::BufRead;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use shared::msg::EpisodeSummary;
use shared::policy::{ActionMode, PolicyFile};

use super::rig::Rig;
use super::session::{
    DeviceArgs, Played, Session, SettingsArgs, describe, heard_offset_note, load_reference,
    reference_heard_on,
};
use crate::clock::MonotonicClock;
use crate::control::LoopConfig;
use crate::ipc::publisher::Outbox;
use crate::policy_slot::PolicySlot;
use crate::shutdown::{StopFlag, install_signal_handler};
use crate::sim::episode::to_i16;
use crate::sim::wav::write_mono_i16;

/// Options of `tap`.
#[derive(Debug, Clone, clap::Args)]
pub struct TapArgs {
    /// The trained policy (a policy file).
    #[arg(long, value_name = "FILE")]
    pub policy: PathBuf,
    /// The reference tap to reproduce (WAV).
    #[arg(long, value_name = "WAV")]
    pub reference: PathBuf,
    /// Episodes to play.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: u64,
    /// Print the summary as one JSON object, the last line on stdout.
    #[arg(long)]
    pub json: bool,
    /// Seed of the simulated world: the training run's seed evaluates on the rig it trained on.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Simulated episodes already played on this rig: the world moves on by this many (the
    /// pad's drift walks on) before the first evaluation episode, so evaluating after
    /// `train --seed S --episodes N` with `--seed S --after-episodes N` plays the rig as
    /// training left it, with fresh episode noise.
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub after_episodes: u64,
    /// Wait for Enter before each episode.
    #[arg(long)]
    pub wait_key: bool,
    /// Write each episode's clip to DIR/episode-NNN.wav (16-bit mono).
    #[arg(long, value_name = "DIR")]
    pub save_wav: Option<PathBuf>,
    /// Write each episode's figures to FILE, one JSON object per line.
    #[arg(long, value_name = "FILE")]
    pub jsonl: Option<PathBuf>,
    /// Where the settings come from (those the policy was trained with).
    #[command(flatten)]
    pub settings: SettingsArgs,
    /// The hand and the microphone.
    #[command(flatten)]
    pub devices: DeviceArgs,
}

/// Means over the episodes played.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TapSummary {
    /// Share of successful episodes.
    pub success_rate: f64,
    /// Share of episodes with the right beat count.
    pub beat_count_accuracy: f64,
    /// Mean of the episodes' onset errors (ms), over the episodes where an onset matched.
    pub onset_error_ms: Option<f64>,
    /// Mean magnitude of the peak level error (dB).
    pub peak_error_db: f64,
    /// Mean normalised DTW distance of the onset envelopes.
    pub dtw_norm: f64,
}

impl TapSummary {
    /// The means over `episodes` (all zero, no onset error, when there are none).
    pub fn of(episodes: &[EpisodeSummary]) -> Self {
        let n = episodes.len().max(1) as f64;
        let share = |pred: &dyn Fn(&EpisodeSummary) -> bool| {
            episodes.iter().filter(|e| pred(e)).count() as f64 / n
        };
        let mean = |value: &dyn Fn(&EpisodeSummary) -> f32| {
            episodes.iter().map(|e| f64::from(value(e))).sum::<f64>() / n
        };
        let onset: Vec<f64> = episodes
            .iter()
            .map(|e| f64::from(e.onset_error_ms))
            .filter(|v| v.is_finite())
            .collect();
        Self {
            success_rate: share(&|e| e.judge().success),
            beat_count_accuracy: share(&|e| e.judge().beat_count_ok),
            onset_error_ms: (!onset.is_empty())
                .then(|| onset.iter().sum::<f64>() / onset.len() as f64),
            peak_error_db: mean(&|e| e.peak_error_db.abs()),
            dtw_norm: mean(&|e| e.dtw_norm),
        }
    }

    /// The summary as one line of JSON.
    pub fn to_json(&self) -> anyhow::Result<String> {
        Ok(serde_json::to_string(self)?)
    }
}

/// One evaluation episode's figures, a line of `--jsonl`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct EpisodeRow {
    /// Episode number of the run.
    pub episode: u32,
    /// Beats heard.
    pub beat_count: u32,
    /// Beats of the reference.
    pub reference_beat_count: u32,
    /// Mean absolute error of the matched onsets (ms); `null` when none matched.
    pub onset_error_ms: Option<f32>,
    /// Peak level minus the reference's (dB).
    pub peak_error_db: f32,
    /// Normalised DTW distance of the onset envelopes.
    pub dtw_norm: f32,
    /// Beat count right, onset and peak within their bounds.
    pub success: bool,
}

impl EpisodeRow {
    /// The row of `summary`.
    pub fn of(summary: &EpisodeSummary) -> Self {
        Self {
            episode: summary.episode,
            beat_count: summary.beat_count,
            reference_beat_count: summary.reference_beat_count,
            onset_error_ms: summary
                .onset_error_ms
                .is_finite()
                .then_some(summary.onset_error_ms),
            peak_error_db: summary.peak_error_db,
            dtw_norm: summary.dtw_norm,
            success: summary.judge().success,
        }
    }
}

/// Writes one JSON line per episode to `path`.
fn write_jsonl(path: &Path, episodes: &[EpisodeSummary]) -> anyhow::Result<()> {
    let mut text = String::new();
    for episode in episodes {
        text.push_str(&serde_json::to_string(&EpisodeRow::of(episode))?);
        text.push('\n');
    }
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

/// Runs `tap`; returns the summary of the episodes played (fewer on Ctrl-C).
pub fn run(args: &TapArgs) -> anyhow::Result<TapSummary> {
    let stop = StopFlag::new();
    install_signal_handler(&stop).context("installing the Ctrl-C handler")?;
    let settings = args.settings.load()?;
    if !args.policy.exists() {
        bail!("the policy file {} does not exist", args.policy.display());
    }
    let file = PolicyFile::load(&args.policy)
        .with_context(|| format!("loading the policy {}", args.policy.display()))?;
    let layout = settings.observation.layout();
    if file.weights.layout().obs_dim != layout.dim() {
        bail!(
            "the policy {} takes {} observation entries but the settings build {} \
             (`observation.mode` = {:?}, `observation.lookahead_steps` = {}); give the settings \
             it was trained with (--config or --preset)",
            args.policy.display(),
            file.weights.layout().obs_dim,
            layout.dim(),
            layout.mode,
            layout.lookahead_steps
        );
    }
    let reference = load_reference(&args.reference, &settings)?;
    if let Some(dir) = &args.save_wav {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating the WAV directory {}", dir.display()))?;
    }
    let rig = Rig::build(
        &args.devices.hand,
        &args.devices.audio,
        &settings,
        args.seed,
    )?;
    if let Some(world) = &rig.world {
        world.skip_episodes(args.after_episodes);
    }
    let (reference, heard_offset_db) = reference_heard_on(&rig, &settings, reference)?;
    if let Some(offset_db) = heard_offset_db {
        eprintln!("{}", heard_offset_note(offset_db));
    }
    let config = LoopConfig::from_settings(
        &settings,
        &reference,
        MonotonicClock::read_ns(),
        args.seed,
        ActionMode::Deterministic,
    )?;
    let outbox = Outbox::detached(config.n_steps as usize + 2);
    let policy = PolicySlot::new(file.weights, file.weights_version);
    let mut session = Session::start(
        rig,
        &settings,
        &reference,
        config,
        policy,
        outbox.clone(),
        stop,
    )?;
    let played = play(&mut session, &outbox, args);
    let shutdown = session.shutdown();
    let episodes = played?;
    shutdown?;
    if let Some(path) = &args.jsonl {
        write_jsonl(path, &episodes)?;
    }
    let summary = TapSummary::of(&episodes);
    report_summary(args, episodes.len(), &summary)?;
    Ok(summary)
}

/// Plays the episodes, reporting each; stops early on Ctrl-C or end of input.
fn play(
    session: &mut Session,
    outbox: &Outbox,
    args: &TapArgs,
) -> anyhow::Result<Vec<EpisodeSummary>> {
    let mut episodes = Vec::new();
    let mut stdin = std::io::stdin().lock();
    while (episodes.len() as u64) < args.episodes {
        if args.wait_key {
            eprintln!("press Enter to play episode {}", episodes.len());
            let mut line = String::new();
            if stdin.read_line(&mut line).context("reading stdin")? == 0 {
                break;
            }
        }
        let report = match session.play(None)? {
            Played::Episode(report) => report,
            Played::ResetFailed(failure) => {
                eprintln!("reset failed: {failure}; trying again");
                continue;
            }
            Played::Stopped => break,
        };
        while outbox.queue().pop().is_some() {}
        if report.stopped {
            break;
        }
        if let Some(dir) = &args.save_wav {
            save_clip(dir, report.summary.episode, session)?;
        }
        let judgement = report.summary.judge();
        let line = format!(
            "{}, {}",
            describe(&report),
            if judgement.success {
                "success"
            } else {
                "no success"
            }
        );
        if args.json {
            eprintln!("{line}");
        } else {
            println!("{line}");
        }
        episodes.push(report.summary);
    }
    Ok(episodes)
}

/// Writes the last episode's clip to `dir/episode-NNN.wav`.
fn save_clip(dir: &Path, episode: u32, session: &Session) -> anyhow::Result<()> {
    let path = dir.join(format!("episode-{episode:03}.wav"));
    let clip = session.control.clip();
    write_mono_i16(
        &path,
        &to_i16(clip.episode_samples()),
        clip.spec().sample_rate_hz,
    )
    .with_context(|| format!("writing {}", path.display()))
}

fn report_summary(args: &TapArgs, played: usize, summary: &TapSummary) -> anyhow::Result<()> {
    if args.json {
        println!("{}", summary.to_json()?);
        return Ok(());
    }
    let onset = summary
        .onset_error_ms
        .map_or_else(|| "none matched".to_owned(), |ms| format!("{ms:.2} ms"));
    println!(
        "{played} episodes: success {:.0} %, beat count right {:.0} %, onset error {onset}, \
         |peak error| {:.2} dB, dtw {:.3}",
        100.0 * summary.success_rate,
        100.0 * summary.beat_count_accuracy,
        summary.peak_error_db,
        summary.dtw_norm
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode(beats: u32, onset_error_ms: f32, peak_error_db: f32, dtw: f32) -> EpisodeSummary {
        EpisodeSummary {
            beat_count: beats,
            reference_beat_count: 1,
            onset_error_ms,
            peak_error_db,
            dtw_norm: dtw,
            ..EpisodeSummary::default()
        }
    }

    #[test]
    fn the_summary_averages_the_episodes() {
        let sut = TapSummary::of(&[
            episode(1, 2.0, -1.0, 0.5),
            episode(1, f32::NAN, 3.0, 1.5),
            episode(2, 4.0, 0.0, 1.0),
            episode(1, 3.0, 0.5, 1.0),
        ]);
        assert_eq!(sut.success_rate, 0.5);
        assert_eq!(sut.beat_count_accuracy, 0.75);
        assert_eq!(sut.onset_error_ms, Some(3.0));
        assert_eq!(sut.peak_error_db, 1.125);
        assert_eq!(sut.dtw_norm, 1.0);
    }

    #[test]
    fn the_json_line_holds_exactly_the_five_means() {
        let sut = TapSummary::of(&[episode(1, f32::NAN, 0.0, 0.5)]);
        let value: serde_json::Value = serde_json::from_str(&sut.to_json().unwrap()).unwrap();
        let mut keys: Vec<&str> = value
            .as_object()
            .unwrap()
            .keys()
            .map(String::as_str)
            .collect();
        keys.sort_unstable();
        assert_eq!(
            keys,
            [
                "beat_count_accuracy",
                "dtw_norm",
                "onset_error_ms",
                "peak_error_db",
                "success_rate"
            ]
        );
        assert!(value["onset_error_ms"].is_null());
    }

    #[test]
    fn an_episode_row_carries_its_figures_and_judgement() {
        let sut = EpisodeRow::of(&episode(1, 3.0, 1.5, 0.4));
        let value: serde_json::Value = serde_json::to_value(sut).unwrap();
        assert_eq!(value["success"], true);
        assert_eq!(value["beat_count"], 1);
        assert_eq!(value["onset_error_ms"], 3.0);
        let unmatched = EpisodeRow::of(&episode(1, f32::NAN, 0.0, 0.5));
        assert!(serde_json::to_value(unmatched).unwrap()["onset_error_ms"].is_null());
    }
}
