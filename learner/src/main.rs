//! `learner`: the command line of soundtap's PPO process.
//!
//! `learner serve --run-dir DIR [--config FILE] [--preset default|paper] [--prefix P] [--resume DIR]
//! [--updates N] [--obs-dim N]` trains from the controller's transitions and publishes weights; a
//! progress bar counts updates. Ctrl-C (or SIGTERM) saves a checkpoint and exits 0.
//!
//! `learner report RUN_DIR [--out DIR]` draws the learning curve and the reference/generated
//! overlays and writes `report.md` (see `learner::report` for the files it reads).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use iceoryx2::prelude::ipc;
use indicatif::{ProgressBar, ProgressStyle};
use learner::report::{ReportOptions, generate};
use learner::server::{Progress, ServeOptions, serve};
use serde::Deserialize;
use shared::config::ppo::PpoSettings;
use shared::obs::PAPER_DIM;

/// soundtap's PPO learner: trains on the controller's transitions and pushes policy weights back.
#[derive(Debug, Parser)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Train online: receive transitions over iceoryx2, run PPO updates, publish weights.
    Serve(ServeArgs),
    /// Figures (learning curve, waveform and onset overlays) and a markdown summary of a run.
    Report(ReportArgs),
}

/// Which built-in PPO settings to start from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Preset {
    /// The project's defaults (CleanRL where the paper leaves a choice).
    Default,
    /// The paper's Table I and its code's choices.
    Paper,
}

#[derive(Debug, clap::Args)]
struct ServeArgs {
    /// Run directory: settings, CSV metrics, checkpoints and the policy file go here.
    #[arg(long)]
    run_dir: PathBuf,
    /// Settings file (TOML); its `[ppo]` table overrides the preset, other tables are ignored.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Built-in settings the config file starts from.
    #[arg(long, value_enum)]
    preset: Option<Preset>,
    /// Prefix of the iceoryx2 service names (the controller must use the same).
    #[arg(long, default_value = "soundtap")]
    prefix: String,
    /// Continue from a checkpoint directory, or from the newest checkpoint of a run directory.
    #[arg(long)]
    resume: Option<PathBuf>,
    /// Stop after this many updates.
    #[arg(long)]
    updates: Option<u64>,
    /// Observation length of a fresh run (6 = the paper's observation).
    #[arg(long, default_value_t = PAPER_DIM)]
    obs_dim: usize,
}

#[derive(Debug, clap::Args)]
struct ReportArgs {
    /// Run directory written by `learner serve` (and the evaluation script).
    run_dir: PathBuf,
    /// Directory for the figures and report.md (default: the run directory).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// The part of a settings file the learner reads.
#[derive(Debug, Deserialize)]
struct SettingsFile {
    #[serde(default)]
    ppo: Option<toml::Table>,
}

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Serve(args) => run_serve(&args),
        Command::Report(args) => run_report(&args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// Settings from the preset and the config file; `None` when neither was given (a resumed run
/// then keeps its checkpoint's settings).
fn resolve_settings(args: &ServeArgs) -> Result<Option<PpoSettings>> {
    if args.config.is_none() && args.preset.is_none() {
        return Ok(None);
    }
    let base = match args.preset.unwrap_or(Preset::Default) {
        Preset::Default => PpoSettings::default(),
        Preset::Paper => PpoSettings::paper(),
    };
    let settings = match &args.config {
        None => base,
        Some(path) => overlay(base, path)?,
    };
    settings.validate().context("invalid PPO settings")?;
    Ok(Some(settings))
}

/// `base` with the keys of the file's `[ppo]` table replaced.
fn overlay(base: PpoSettings, path: &Path) -> Result<PpoSettings> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read settings file {}", path.display()))?;
    let file: SettingsFile =
        toml::from_str(&text).with_context(|| format!("cannot parse {}", path.display()))?;
    let mut table = toml::Table::try_from(&base).context("cannot represent the preset")?;
    table.extend(file.ppo.unwrap_or_default());
    table
        .try_into()
        .with_context(|| format!("invalid [ppo] table in {}", path.display()))
}

fn run_serve(args: &ServeArgs) -> Result<()> {
    let options = ServeOptions {
        run_dir: args.run_dir.clone(),
        prefix: args.prefix.clone(),
        settings: resolve_settings(args)?,
        resume: args.resume.clone(),
        max_updates: args.updates,
        obs_dim: args.obs_dim,
    };
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        ctrlc::set_handler(move || stop.store(true, Ordering::Relaxed))
            .context("cannot install the Ctrl-C handler")?;
    }
    let bar = match args.updates {
        Some(n) => ProgressBar::new(n),
        None => ProgressBar::no_length(),
    };
    bar.set_style(
        ProgressStyle::with_template("{spinner} updates {pos}/{len} [{elapsed_precise}] {msg}")
            .context("bad progress template")?,
    );
    bar.set_message("waiting for transitions");
    let mut on_update = |p: &Progress| {
        let s = &p.row.stats;
        bar.set_position(p.session_updates);
        bar.set_message(format!(
            "v{} episodes {} return {:.3} pg {:.4} vf {:.4} ent {:.3} kl {:.4}",
            p.row.policy_version,
            p.episodes_received,
            s.mean_episode_return,
            s.policy_loss,
            s.value_loss,
            s.entropy,
            s.approx_kl
        ));
    };
    let summary = serve::<ipc::Service>(&options, &stop, &mut on_update)
        .with_context(|| format!("learner serve in {}", args.run_dir.display()))?;
    bar.finish_and_clear();
    eprintln!(
        "{} updates this session, policy version {}, checkpoint {}",
        summary.session_updates,
        summary.policy_version,
        summary.checkpoint.display()
    );
    Ok(())
}

fn run_report(args: &ReportArgs) -> Result<()> {
    let summary = generate(&ReportOptions {
        run_dir: args.run_dir.clone(),
        out_dir: args.out.clone(),
    })
    .with_context(|| format!("learner report of {}", args.run_dir.display()))?;
    for note in &summary.notes {
        eprintln!("note: {note}");
    }
    for path in &summary.written {
        println!("wrote {}", path.display());
    }
    Ok(())
}
