//! `learner`: the command line of soundtap's PPO process.
//!
//! `learner serve --run-dir DIR [--config FILE] [--preset default|paper] [--prefix P] [--resume DIR]
//! [--updates N] [--obs-dim N]` trains from the controller's transitions and publishes weights; a
//! progress bar counts updates. Ctrl-C (or SIGTERM) saves a checkpoint and exits 0.
//!
//! `learner report RUN_DIR [--out DIR]` draws the learning curve and the reference/generated
//! overlays and writes `report.md` (see `learner::report` for the files it reads).

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use iceoryx2::prelude::ipc;
use indicatif::{ProgressBar, ProgressStyle};
use learner::report::{ReportOptions, generate};
use learner::server::{Progress, ServeOptions, serve};
use shared::config::Settings;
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
    /// Settings file (TOML, the controller's settings tree): the learner reads `[ppo]` and the
    /// observation layout from it; keys it leaves out take the default preset's values.
    #[arg(long, conflicts_with = "preset")]
    config: Option<PathBuf>,
    /// A built-in preset instead of a file (the controller must use the same).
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
}

#[derive(Debug, clap::Args)]
struct ReportArgs {
    /// Run directory written by `learner serve` (and the evaluation script).
    run_dir: PathBuf,
    /// Directory for the figures and report.md (default: the run directory).
    #[arg(long)]
    out: Option<PathBuf>,
}

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    // iceoryx2 warns on every start that no config file was found; its defaults are what the
    // learner wants (including the cleanup of dead nodes), so only errors are worth printing.
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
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

/// The whole settings tree from the config file or the preset (the default preset for a fresh run);
/// `None` for a resumed run given neither, which keeps its checkpoint's settings.
fn resolve_settings(args: &ServeArgs) -> Result<Option<Settings>> {
    let settings = match (&args.config, args.preset) {
        (None, None) if args.resume.is_some() => return Ok(None),
        (None, None) => Settings::default(),
        (Some(path), _) => Settings::load(path)?,
        (None, Some(Preset::Default)) => Settings::default(),
        (None, Some(Preset::Paper)) => Settings::paper(),
    };
    settings.validate().context("invalid settings")?;
    Ok(Some(settings))
}

fn run_serve(args: &ServeArgs) -> Result<()> {
    let settings = resolve_settings(args)?;
    let options = ServeOptions {
        run_dir: args.run_dir.clone(),
        prefix: args.prefix.clone(),
        settings: settings.as_ref().map(|s| s.ppo.clone()),
        resume: args.resume.clone(),
        max_updates: args.updates,
        obs_dim: settings
            .as_ref()
            .map_or(PAPER_DIM, |s| s.observation.layout().dim()),
        warm_start: settings
            .as_ref()
            .map(|s| s.warm_start.clone())
            .filter(|w| w.enabled),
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
