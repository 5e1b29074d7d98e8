//! `rt-controller tap`: a trained policy plays a reference, and how well it matched.
//! [`TapArgs`] are the options, [`run`] the command, [`TapReport`] what it reports.
//!
//! Before the first episode on each rig one probe, the scripted tap at the velocity limit,
//! finds the pad and measures how loud the rig can tap. Each of `--episodes` episodes then
//! takes the policy's mean action (no sampling) on the rig
//! (`--hand`, `--audio`; the simulator by default, its noise on, seeded by `--seed`, every
//! episode's noise drawn from the evaluation streams, never from training's). An episode is
//! judged by the settings' `[success]` bounds: the beat count right, the librosa onset error,
//! the attack error timed to the sample and the peak level within them. With
//! `--held-out-rigs K` the policy then plays as many episodes on each of K drawn rigs training
//! never saw ([`crate::evaluation`] says how they are chosen and checked).
//!
//! Output: one line per episode, then the summary. With `--json` the episode lines go to
//! stderr and stdout holds one JSON object, its last line: `success_rate`,
//! `beat_count_accuracy`, `onset_error_ms`, `attack_error_ms`, `peak_error_db` and
//! `dtw_norm` on the training rig (means over the episodes; the errors over the episodes where
//! one matched, `null` if none did; the peak error as a magnitude), and with held-out rigs
//! `held_out`: the same means over all their episodes, and `rigs`, each rig by seed.
//! `--wait-key` waits for Enter before each episode; `--save-wav DIR` writes each training-rig
//! episode's clip as `DIR/episode-NNN.wav`; `--jsonl FILE` writes one
//! [`EpisodeRow`] per episode as a line of JSON (what `learner report` tabulates).

use std::collections::BTreeMap;
use std::io::BufRead;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use shared::msg::EpisodeSummary;
use shared::policy::PolicyFile;

use super::options::{DeviceArgs, SettingsArgs, describe, load_reference};
use crate::evaluation::{EpisodeRow, Evaluation, RigSession, TapSummary, held_out_seeds};
use crate::evaluation::{HELD_OUT_MAX_TRIES, play_one};
use crate::shutdown::{StopFlag, install_signal_handler};
use crate::training::session::heard_offset_note;

/// Options of `tap`.
#[derive(Debug, Clone, clap::Args)]
pub struct TapArgs {
    /// The trained policy (a policy file).
    #[arg(long, value_name = "FILE")]
    pub policy: PathBuf,
    /// The reference tap to reproduce (WAV).
    #[arg(long, value_name = "WAV")]
    pub reference: PathBuf,
    /// Episodes to play on each rig.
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
    /// Then play the policy on K drawn rigs that training never saw (seeds from 10000 on,
    /// without the training seed the policy file records), each checked first for reaching the
    /// reference's level, and report them apart.
    #[arg(long, default_value_t = 0, value_name = "K")]
    pub held_out_rigs: u64,
    /// Wait for Enter before each episode.
    #[arg(long)]
    pub wait_key: bool,
    /// Write each training-rig episode's clip to DIR/episode-NNN.wav (16-bit mono).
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

/// One held-out rig's figures.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct HeldOutRig {
    /// Peak of the full-speed probe minus the reference's (dB).
    pub full_speed_peak_error_db: f32,
    /// The means over its episodes.
    #[serde(flatten)]
    pub summary: TapSummary,
}

/// The held-out rigs together.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct HeldOut {
    /// The means over every held-out episode.
    #[serde(flatten)]
    pub summary: TapSummary,
    /// Each rig that reached the reference's level, by seed.
    pub rigs: BTreeMap<u64, HeldOutRig>,
    /// Seeds skipped because their full-speed tap fell short of the reference's level, with
    /// how far short (dB).
    pub unreachable: BTreeMap<u64, f32>,
}

/// What `tap` reports: the training rig, and the held-out rigs when asked for.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TapReport {
    /// The means on the training rig.
    #[serde(flatten)]
    pub training_rig: TapSummary,
    /// The held-out rigs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub held_out: Option<HeldOut>,
}

/// Runs `tap`; returns what it reported (fewer episodes on Ctrl-C).
pub fn run(args: &TapArgs) -> anyhow::Result<TapReport> {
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
    let evaluation = Evaluation {
        settings: &settings,
        hand: &args.devices.hand,
        audio: &args.devices.audio,
        pace: args.devices.pace,
        reference: &reference,
        policy: (&file.weights, file.weights_version),
        stop,
    };
    let criterion = settings.success.criterion();
    let mut rows = Vec::new();
    let mut rig = evaluation.session_on(args.seed, false, args.after_episodes)?;
    say_heard_offset(&rig);
    // The full-speed probe finds the pad, as a lab touches it once before playing, and says
    // how loud the rig can tap.
    if let Some(reach) = evaluation.reach(&mut rig)? {
        eprintln!(
            "training rig: its full-speed tap peaks {:+.1} dB from the reference",
            reach.full_speed_peak_error_db
        );
    }
    let played = play(&mut rig, args, args.save_wav.as_deref());
    let shutdown = rig.session.shutdown();
    let episodes = played?;
    shutdown?;
    rows.extend(
        episodes
            .iter()
            .map(|e| EpisodeRow::of(e, args.seed, &criterion)),
    );
    let mut report = TapReport {
        training_rig: TapSummary::of(&episodes, &criterion),
        held_out: None,
    };
    if args.held_out_rigs > 0 {
        let held_out = held_out_rigs(&evaluation, args, file.training_rig_seed, &mut rows)?;
        report.held_out = Some(held_out);
    }
    if let Some(path) = &args.jsonl {
        write_jsonl(path, &rows)?;
    }
    print_report(args, episodes.len(), &report)?;
    Ok(report)
}

/// Plays the policy on `args.held_out_rigs` held-out rigs that reach the reference's level,
/// adding their episodes' rows to `rows`.
fn held_out_rigs(
    evaluation: &Evaluation<'_>,
    args: &TapArgs,
    training_seed: Option<u64>,
    rows: &mut Vec<EpisodeRow>,
) -> anyhow::Result<HeldOut> {
    let criterion = evaluation.settings.success.criterion();
    let mut rigs = BTreeMap::new();
    let mut unreachable = BTreeMap::new();
    let mut all = Vec::new();
    let tries = args.held_out_rigs.saturating_mul(HELD_OUT_MAX_TRIES);
    for seed in held_out_seeds(training_seed).take(tries as usize) {
        if rigs.len() as u64 >= args.held_out_rigs || evaluation.stop.is_stop_requested() {
            break;
        }
        let mut rig = evaluation.session_on(seed, true, 0)?;
        let outcome = held_out_rig(evaluation, &mut rig, args, seed);
        let shutdown = rig.session.shutdown();
        let outcome = outcome?;
        shutdown?;
        match outcome {
            RigOutcome::Unreachable(short_db) => {
                eprintln!(
                    "held-out rig {seed}: its full-speed tap peaks {short_db:+.1} dB from the \
                     reference; it cannot make the reference's level, trying the next seed"
                );
                unreachable.insert(seed, short_db);
            }
            RigOutcome::Played(reach_db, episodes) => {
                rows.extend(episodes.iter().map(|e| EpisodeRow::of(e, seed, &criterion)));
                let summary = TapSummary::of(&episodes, &criterion);
                eprintln!(
                    "held-out rig {seed}: success {:.0} % over {} episodes",
                    100.0 * summary.success_rate,
                    episodes.len()
                );
                rigs.insert(
                    seed,
                    HeldOutRig {
                        full_speed_peak_error_db: reach_db,
                        summary,
                    },
                );
                all.extend(episodes);
            }
            RigOutcome::Stopped => break,
        }
    }
    if (rigs.len() as u64) < args.held_out_rigs && !evaluation.stop.is_stop_requested() {
        eprintln!(
            "note: only {} of {} held-out rigs reached the reference's level within {tries} seeds",
            rigs.len(),
            args.held_out_rigs
        );
    }
    Ok(HeldOut {
        summary: TapSummary::of(&all, &criterion),
        rigs,
        unreachable,
    })
}

/// What one held-out rig gave.
enum RigOutcome {
    /// The full-speed probe fell short by this much (dB).
    Unreachable(f32),
    /// The probe's peak error (dB) and the episodes played.
    Played(f32, Vec<EpisodeSummary>),
    /// A stop came first.
    Stopped,
}

fn held_out_rig(
    evaluation: &Evaluation<'_>,
    rig: &mut RigSession,
    args: &TapArgs,
    seed: u64,
) -> anyhow::Result<RigOutcome> {
    say_heard_offset(rig);
    let Some(reach) = evaluation.reach(rig)? else {
        return Ok(RigOutcome::Stopped);
    };
    if !reach.reachable {
        return Ok(RigOutcome::Unreachable(reach.full_speed_peak_error_db));
    }
    eprintln!("held-out rig {seed}: playing {} episodes", args.episodes);
    let episodes = play(rig, args, None)?;
    Ok(RigOutcome::Played(reach.full_speed_peak_error_db, episodes))
}

fn say_heard_offset(rig: &RigSession) {
    if let Some(offset_db) = rig.heard_offset_db {
        eprintln!("{}", heard_offset_note(offset_db));
    }
}

/// Plays the episodes, reporting each; stops early on Ctrl-C or end of input.
fn play(
    rig: &mut RigSession,
    args: &TapArgs,
    save_wav: Option<&Path>,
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
        let Some(report) = play_one(rig)? else {
            break;
        };
        if let Some(dir) = save_wav {
            save_clip(dir, report.summary.episode, rig)?;
        }
        let line = describe(&report, rig.session.criterion());
        if args.json {
            eprintln!("{line}");
        } else {
            println!("{line}");
        }
        episodes.push(report.summary);
    }
    Ok(episodes)
}

/// Writes one JSON line per row to `path`.
fn write_jsonl(path: &Path, rows: &[EpisodeRow]) -> anyhow::Result<()> {
    let mut text = String::new();
    for row in rows {
        text.push_str(&serde_json::to_string(row)?);
        text.push('\n');
    }
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

/// Writes the last episode's clip to `dir/episode-NNN.wav`.
fn save_clip(dir: &Path, episode: u32, rig: &RigSession) -> anyhow::Result<()> {
    let path = dir.join(format!("episode-{episode:03}.wav"));
    let clip = rig.session.control.clip();
    Ok(shared::wav::write_mono_i16(
        &path,
        clip.episode_samples(),
        clip.spec().sample_rate_hz,
    )?)
}

/// One rig's means in a line.
fn summary_line(summary: &TapSummary) -> String {
    let ms =
        |v: Option<f64>| v.map_or_else(|| "none matched".to_owned(), |ms| format!("{ms:.2} ms"));
    format!(
        "success {:.0} %, beat count right {:.0} %, onset error {}, attack error {}, |peak \
         error| {:.2} dB, dtw {:.3}",
        100.0 * summary.success_rate,
        100.0 * summary.beat_count_accuracy,
        ms(summary.onset_error_ms),
        ms(summary.attack_error_ms),
        summary.peak_error_db,
        summary.dtw_norm
    )
}

fn print_report(args: &TapArgs, played: usize, report: &TapReport) -> anyhow::Result<()> {
    if args.json {
        println!("{}", serde_json::to_string(report)?);
        return Ok(());
    }
    println!(
        "training rig, {played} episodes: {}",
        summary_line(&report.training_rig)
    );
    if let Some(held_out) = &report.held_out {
        println!(
            "held-out rigs ({} of them): {}",
            held_out.rigs.len(),
            summary_line(&held_out.summary)
        );
        for (seed, rig) in &held_out.rigs {
            println!(
                "  rig {seed} (full-speed tap {:+.1} dB): {}",
                rig.full_speed_peak_error_db,
                summary_line(&rig.summary)
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use shared::msg::SuccessCriterion;

    use super::*;

    #[test]
    fn the_json_line_holds_the_training_rigs_means_and_the_held_out_rigs_apart() {
        let episode = EpisodeSummary {
            beat_count: 1,
            reference_beat_count: 1,
            onset_error_ms: f32::NAN,
            attack_error_ms: 2.0,
            ..EpisodeSummary::default()
        };
        let summary = TapSummary::of(&[episode], &SuccessCriterion::SOUNDTAP);
        let report = TapReport {
            training_rig: summary,
            held_out: None,
        };
        let value: serde_json::Value = serde_json::to_value(&report).unwrap();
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
                "attack_error_ms",
                "beat_count_accuracy",
                "dtw_norm",
                "onset_error_ms",
                "peak_error_db",
                "success_rate"
            ]
        );
        assert!(value["onset_error_ms"].is_null());
        let with_held_out = TapReport {
            held_out: Some(HeldOut {
                summary,
                rigs: BTreeMap::from([(
                    10_000,
                    HeldOutRig {
                        full_speed_peak_error_db: 3.0,
                        summary,
                    },
                )]),
                unreachable: BTreeMap::from([(10_001, -6.5)]),
            }),
            ..report
        };
        let value: serde_json::Value = serde_json::to_value(&with_held_out).unwrap();
        assert_eq!(value["held_out"]["attack_error_ms"], 2.0);
        assert_eq!(
            value["held_out"]["rigs"]["10000"]["full_speed_peak_error_db"],
            3.0
        );
        assert_eq!(value["held_out"]["unreachable"]["10001"], -6.5);
    }
}
