//! `rt-controller tap`: a trained policy plays a reference, and how well it matched.
//! [`TapArgs`] are the options, [`run`] the command, [`TapReport`] what it reports.
//!
//! Without `--policy` it plays [`SHIPPED_GENERALIST`], one policy trained across generated
//! references, so a reference never trained on can be played at once. In `plan_offset` mode
//! (`--preset plan-offset`, which needs `--rig-fit`) it plays the untrained policy of offsets
//! instead, all 0: the script the rig fit plans for the reference, with no episode on it first.
//! There `--fine-tune N` plays up to N calibration probes that fit that plan to the reference on
//! the rig ([`crate::evaluation::plan_fit`]), and the policy is judged on the fitted plan.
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

use std::io::BufRead;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use shared::config::{ActionMode, Settings};
use shared::policy::{PolicyFile, PolicyWeights};
use shared::provenance::Provenance;
use shared::reference::ReferenceTap;

use super::fine_tune::{FineTuneRequest, fine_tune};
use super::options::{DeviceArgs, SettingsArgs, describe, load_reference, load_rig_fit};
use crate::control::EpisodeReport;
use crate::evaluation::{
    EpisodeRow, Evaluation, EvaluationObserver, FineTuneSummary, FittedPlan, RigSession, TapReport,
    TapSummary,
};
use crate::shutdown::{StopFlag, install_signal_handler};
use crate::training::setup::{check_playable, initial_layout};
use crate::warm_start::RigFit;

/// The policy `tap` plays without `--policy`: one generalist trained across generated
/// references for the default preset's nominal simulated rig (`scripts/train-generalist`).
pub const SHIPPED_GENERALIST: &[u8] = include_bytes!("../../../policies/generalist.bin");

/// How `tap` names [`SHIPPED_GENERALIST`].
pub const SHIPPED_GENERALIST_NAME: &str = "the shipped generalist (policies/generalist.bin)";

/// How `tap` names the policy it plays in `plan_offset` mode without `--policy`: the untrained
/// policy of offsets, all 0, so the plan the rig fit gives the reference plays as it is.
pub const UNTRAINED_PLAN_OFFSET_NAME: &str = "the untrained plan-offset policy (every offset 0)";

/// The fine-tune's labelled episodes by default: in 20-episode fine-tunes of the shipped
/// generalist on the four real references, seeds 1 to 3, four of them raised the mean success
/// from 0.84 (the demonstrations alone) to 0.92 (`policies/README.md`).
pub const FINE_TUNE_LABELLED_EPISODES: u32 = 4;

/// Options of `tap`.
#[derive(Debug, Clone, clap::Args)]
pub struct TapArgs {
    /// The trained policy (a policy file) [default: the shipped generalist,
    /// policies/generalist.bin, trained across generated references for the default preset's
    /// nominal rig by scripts/train-generalist; in `plan_offset` mode (`--preset plan-offset`),
    /// the untrained policy of offsets, all 0, which plays the plan the rig fit gives the
    /// reference].
    #[arg(long, value_name = "FILE")]
    pub policy: Option<PathBuf>,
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
    /// First fit the policy to the reference on this rig in N episodes, every one counted:
    /// the warm start's probes, the policy's labelled episodes (`--fine-tune-labelled`) and
    /// the script's demonstrations, which a learner process clones into the policy, then the
    /// clone. The fine-tuned policy is the one judged. A `plan_offset` policy's fine-tune
    /// plays only probes, at most N, which fit its plan to the reference from the rig fit
    /// (`--rig-fit`), and the policy is judged on that plan; no learner runs.
    #[arg(long, value_name = "N", conflicts_with = "after_episodes",
          value_parser = clap::value_parser!(u64).range(1..))]
    pub fine_tune: Option<u64>,
    /// The rig's fit (RUN_DIR/rig-fit.toml of an earlier calibration on the rig): the
    /// fine-tune's warm start starts from it, so it needs fewer probes, and a `plan_offset`
    /// policy (`control.action_mode`) plays its actions as offsets from the script it plans.
    #[arg(long, value_name = "FILE")]
    pub rig_fit: Option<PathBuf>,
    /// A `plan_offset` policy's plan follows the rig through the judged episodes: after each
    /// one that missed the reference, the strokes it missed with move as after a calibration
    /// probe, from the rig's lag and loudness that episode's sound measured again. The first
    /// episode plays the plan as given, and no weight changes. A rig drifts from episode to
    /// episode, and a plan fitted once falls behind it.
    #[arg(long)]
    pub track_plan: bool,
    /// Episodes of the fine-tune the policy plays after the probes, each step labelled with the
    /// script's target there and cloned with the demonstrations (DAgger: the clone also learns
    /// the states the policy reaches on this reference); 0: the demonstrations alone.
    #[arg(long, value_name = "L", default_value_t = FINE_TUNE_LABELLED_EPISODES,
          requires = "fine_tune", value_parser = clap::value_parser!(u32).range(0..=200))]
    pub fine_tune_labelled: u32,
    /// The fine-tune's run directory [default: runs/<UTC date-time>-fine-tune].
    #[arg(long, value_name = "DIR", requires = "fine_tune")]
    pub run_dir: Option<PathBuf>,
    /// The learner's binary for the fine-tune [default: `learner` beside this program].
    #[arg(long, value_name = "FILE", requires = "fine_tune")]
    pub learner: Option<PathBuf>,
    /// Where the settings come from (those the policy was trained with).
    #[command(flatten)]
    pub settings: SettingsArgs,
    /// The hand and the microphone.
    #[command(flatten)]
    pub devices: DeviceArgs,
}

/// Runs `tap`; returns what it reported (fewer episodes on Ctrl-C).
pub fn run(args: &TapArgs) -> anyhow::Result<TapReport> {
    let stop = StopFlag::new();
    install_signal_handler(&stop).context("installing the Ctrl-C handler")?;
    let settings = args.settings.load()?;
    let plan_offset = settings.control.action_mode == ActionMode::PlanOffset;
    if args.track_plan && !plan_offset {
        bail!(
            "--track-plan moves the plan a `plan_offset` policy's actions are offsets from, and \
             these settings are in another `control.action_mode`: give --preset plan-offset, or \
             a config with `control.action_mode = \"plan_offset\"`"
        );
    }
    let (file, name) = match &args.policy {
        Some(path) => {
            if !path.exists() {
                bail!("the policy file {} does not exist", path.display());
            }
            let file = PolicyFile::load(path)
                .with_context(|| format!("loading the policy {}", path.display()))?;
            (file, path.display().to_string())
        }
        None if plan_offset => (
            PolicyFile {
                weights_version: 0,
                weights: PolicyWeights::initial(initial_layout(&settings), settings.ppo.seed)?
                    .with_zero_output(),
                training_rig_seed: None,
                provenance: Some(Provenance::of_this_build(
                    "rt-controller",
                    &settings.to_toml_string()?,
                    settings.ppo.seed,
                )),
                trained_on: Some("nothing: every offset is 0".to_owned()),
            },
            UNTRAINED_PLAN_OFFSET_NAME.to_owned(),
        ),
        None => (
            PolicyFile::from_bytes(SHIPPED_GENERALIST)
                .context("reading the shipped generalist policy")?,
            SHIPPED_GENERALIST_NAME.to_owned(),
        ),
    };
    let layout = settings.observation.layout();
    if file.weights.layout().obs_dim != layout.dim() {
        bail!(
            "the policy {name} takes {} observation entries but the settings build {} \
             (`observation.mode` = {:?}, `observation.lookahead_steps` = {}); give the settings \
             it was trained with (--config or --preset)",
            file.weights.layout().obs_dim,
            layout.dim(),
            layout.mode,
            layout.lookahead_steps
        );
    }
    let origin = format!("policy {name}: {}", file.origin());
    if args.json {
        eprintln!("{origin}");
    } else {
        println!("{origin}");
    }
    let reference = load_reference(&args.reference, &settings)?;
    check_playable(&reference, &settings, &args.devices.hand)
        .with_context(|| format!("the reference {}", args.reference.display()))?;
    let rig_fit = load_rig_fit(args.rig_fit.as_deref())?;
    let (file, fine_tuned, fitted_calibration) = match args.fine_tune {
        Some(episodes) if plan_offset => {
            let fit = rig_fit.as_ref().context(
                "a plan_offset policy's fine-tune fits its plan starting from the rig's fit: \
                 give it with --rig-fit",
            )?;
            let evaluation = Evaluation {
                episodes,
                ..evaluation(args, &settings, &reference, &file, Some(fit), stop.clone())
            };
            let output = EpisodeOutput {
                args,
                save_wav: None,
            };
            let fitted = evaluation.calibrate_plan(args.seed, episodes, fit, &output)?;
            let plan = &fitted.state.script;
            let summary = FineTuneSummary {
                episodes: fitted.probes,
                policy_episodes: 0,
                policy_version: file.weights_version,
                policy: args
                    .policy
                    .clone()
                    .unwrap_or_else(|| UNTRAINED_PLAN_OFFSET_NAME.into()),
                plan: Some(FittedPlan {
                    probes: fitted.probes,
                    calibrated: fitted.calibrated,
                    starts_s: plan.starts_s.iter().take(plan.strokes).copied().collect(),
                    speeds_rad_s: plan
                        .speeds_rad_s
                        .iter()
                        .take(plan.strokes)
                        .copied()
                        .collect(),
                }),
            };
            (file, Some(summary), Some(fitted.state))
        }
        Some(episodes) => {
            let request = FineTuneRequest {
                episodes,
                policy: &file,
                reference: &args.reference,
                settings: &settings,
                seed: args.seed,
                devices: &args.devices,
                rig_fit,
                labelled_episodes: args.fine_tune_labelled,
                run_dir: args.run_dir.clone(),
                learner: args.learner.clone(),
            };
            let (tuned, played) = fine_tune(&request, stop.clone())?;
            (tuned, Some(played), None)
        }
        None => (file, None, None),
    };
    let after_episodes = fine_tuned
        .as_ref()
        .map_or(args.after_episodes, |played| played.episodes);
    if let Some(dir) = &args.save_wav {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating the WAV directory {}", dir.display()))?;
    }
    let evaluation = Evaluation {
        fitted_calibration,
        ..evaluation(args, &settings, &reference, &file, rig_fit.as_ref(), stop)
    };
    let output = EpisodeOutput {
        args,
        save_wav: args.save_wav.as_deref(),
    };
    let mut rows = Vec::new();
    let episodes = evaluation.training_rig(args.seed, after_episodes, &output, &mut rows)?;
    let mut report = TapReport {
        training_rig: TapSummary::of(&episodes, &settings.success.criterion()),
        held_out: None,
        fine_tune: fine_tuned,
    };
    if args.held_out_rigs > 0 {
        let output = EpisodeOutput {
            save_wav: None,
            ..output
        };
        let held_out = evaluation.held_out_rigs(
            args.held_out_rigs,
            file.training_rig_seed,
            &output,
            &mut rows,
        )?;
        report.held_out = Some(held_out);
    }
    if let Some(path) = &args.jsonl {
        write_jsonl(path, &rows)?;
    }
    print_report(args, episodes.len(), &report)?;
    Ok(report)
}

/// The evaluation of `file` on `reference` the command line asks for: `--episodes` on each rig,
/// with the plan `rig_fit` gives a `plan_offset` policy.
fn evaluation<'a>(
    args: &'a TapArgs,
    settings: &'a Settings,
    reference: &'a ReferenceTap,
    file: &'a PolicyFile,
    rig_fit: Option<&'a RigFit>,
    stop: StopFlag,
) -> Evaluation<'a> {
    Evaluation {
        settings,
        hand: &args.devices.hand,
        audio: &args.devices.audio,
        pace: args.devices.pace,
        reference,
        policy: (&file.weights, file.weights_version),
        episodes: args.episodes,
        rig_fit,
        fitted_calibration: None,
        track_plan: args.track_plan,
        stop,
    }
}

/// Where `tap` shows its episodes: each one's line (stderr with `--json`, else stdout), its
/// clip in `save_wav`, the waits for Enter (`--wait-key`), the notes on stderr.
#[derive(Debug, Clone, Copy)]
struct EpisodeOutput<'a> {
    args: &'a TapArgs,
    save_wav: Option<&'a Path>,
}

impl EvaluationObserver for EpisodeOutput<'_> {
    fn before_episode(&self, index: usize) -> anyhow::Result<bool> {
        if !self.args.wait_key {
            return Ok(true);
        }
        eprintln!("press Enter to play episode {index}");
        let mut line = String::new();
        let read = std::io::stdin()
            .lock()
            .read_line(&mut line)
            .context("reading stdin")?;
        Ok(read > 0)
    }

    fn episode(&self, rig: &RigSession, report: &EpisodeReport) -> anyhow::Result<()> {
        if let Some(dir) = self.save_wav {
            save_clip(dir, report.summary.episode, rig)?;
        }
        let line = describe(report, rig.session.criterion());
        if self.args.json {
            eprintln!("{line}");
        } else {
            println!("{line}");
        }
        Ok(())
    }

    fn note(&self, line: &str) {
        eprintln!("{line}");
    }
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
