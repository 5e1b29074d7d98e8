//! `learner`: the command line of soundtap's PPO process.
//!
//! `learner serve --run-dir DIR [--config FILE] [--preset default|from-scratch|paper] [--prefix P]
//! [--resume DIR | --policy FILE] [--updates N]` trains from the controller's transitions and
//! publishes weights; a progress bar counts updates. Ctrl-C (or SIGTERM) saves a checkpoint and
//! exits 0.
//!
//! `learner offline --log FILE... --run-dir DIR [--config FILE] [--preset default|from-scratch|paper]
//! [--resume DIR] [--passes N]` trains the same way from the controller's episode logs, with a
//! progress bar over the updates the logs give.
//!
//! `learner distill --log FILE... --run-dir DIR [--config FILE] [--preset ...]` clones every
//! warm-start demonstration in the logs of runs on many references into one policy.
//!
//! `learner serve ... --connect tls/HOST:PORT --certs DIR` trains for a controller on another host
//! (the prosthesis PC's `rt-controller train --listen`), over the link (`shared::link`), which
//! then runs on a thread beside the training; `learner link --connect ... --certs DIR` runs that
//! end of the link alone, beside a `learner serve` on the same `--prefix`.
//!
//! `learner report RUN_DIR [--out DIR]` draws the learning curve and the reference/generated
//! overlays and writes `report.md` (see `learner::report` for the files it reads).

use std::num::NonZeroU32;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use iceoryx2::prelude::ipc;
use indicatif::{ProgressBar, ProgressStyle};
use learner::offline::{OfflineOptions, OfflineTraining};
use learner::report::{ReportOptions, generate};
use learner::server::{ServeOptions, serve};
use learner::session::{Progress, SessionOptions, SessionSummary};
use shared::config::{Preset as BasePreset, Settings};
use shared::msg::SuccessCriterion;
use shared::obs::PAPER_DIM;
use shared::policy::PolicyFile;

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
    /// Train from the controller's episode logs (episodes.log in its run directory), with the same
    /// update as `serve`.
    ///
    /// Reads every log given, in order. A damaged tail (a controller killed mid-write) is reported
    /// with a warning and skipped; the records before it are used. The transitions are grouped
    /// into episodes as `serve` groups them, and run through the same PPO update: flagged and
    /// incomplete episodes are dropped and counted (the dropped/* columns of updates.csv), and
    /// an update starts whenever whole episodes hold ppo.n_steps transitions.
    ///
    /// Episodes of every policy version are used: logged data comes from older policies by
    /// definition, so ppo.max_policy_lag does not apply. PPO's ratio is taken against the
    /// behaviour log-probability stored in the log, so its clipping bounds how far an update
    /// moves from the policy that played; losses/clipfrac and losses/approx_kl show how far off
    /// policy the data has become.
    ///
    /// The run directory receives what `serve` writes: settings.toml, updates.csv, episodes.csv
    /// (each logged episode once), policy.bin after every update, and checkpoints. Ctrl-C stops
    /// before the next update and saves a checkpoint.
    #[command(after_long_help = OFFLINE_EXAMPLES)]
    Offline(OfflineArgs),
    /// One policy for many references, from the warm starts of runs fitted to each: clones
    /// every clean demonstration in the controller's episode logs at once.
    ///
    /// Each log comes from `rt-controller train` on one reference; its warm start played
    /// demonstrations of the script fitted to that reference. Cloning those that matched their
    /// reference (by the settings' `[success]`) all together, by
    /// the settings' `[warm_start]` cloning keys (`bc_epochs`, `bc_learning_rate`, `log_std`),
    /// gives one policy that follows the reference its observation shows. Probes and policy
    /// episodes are read and listed in episodes.csv, not trained on; no PPO update runs.
    ///
    /// The run directory receives settings.toml, episodes.csv, policy.bin and a checkpoint,
    /// which `learner serve --resume` or `--policy` can go on from.
    #[command(after_long_help = DISTILL_EXAMPLES)]
    Distill(DistillArgs),
    /// Figures (learning curve, waveform and onset overlays) and a markdown summary of a run.
    Report(ReportArgs),
    /// The workstation's end of the link to a controller on another host, alone: carries its
    /// transitions, episodes and heartbeats to this host's iceoryx2 services under --prefix,
    /// and the learner's weights and heartbeats back, over TLS with the lab's certificates.
    ///
    /// `learner serve --connect` runs the same inside the learner; this command is for a
    /// learner started on its own, or a link to restart without restarting the learner.
    /// Ctrl-C stops it and prints what it carried and lost.
    Link(LinkArgs),
}

/// Examples at the end of `learner offline --help`.
const OFFLINE_EXAMPLES: &str = "Examples:
  # Train on one controller run, with the settings it ran with:
  learner offline --log runs/A/episodes.log --config runs/A/controller.toml --run-dir runs/A-offline

  # Two runs, each read four times over:
  learner offline --log runs/A/episodes.log runs/B/episodes.log --passes 4 --run-dir runs/AB

  # Continue that run on a newer log:
  learner offline --log runs/C/episodes.log --resume runs/AB --run-dir runs/AB";

/// Examples at the end of `learner distill --help`.
const DISTILL_EXAMPLES: &str = "Examples:
  # Two runs on two references, one policy for both:
  learner distill --log runs/single/episodes.log runs/double/episodes.log --run-dir runs/both

  # Every run of a directory, with the settings they ran with:
  learner distill --log runs/gen-*/episodes.log --config runs/gen-1/controller.toml --run-dir runs/gen";

/// Which built-in settings to start from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Preset {
    /// The project's defaults: PPO refining the warm start's clone.
    Default,
    /// PPO from random weights.
    FromScratch,
    /// The paper's Table I and its code's choices.
    Paper,
    /// A policy of offsets from the script a rig fit plans for each reference.
    PlanOffset,
}

impl Preset {
    /// The settings tree it names.
    fn base(self) -> BasePreset {
        match self {
            Self::Default => BasePreset::Default,
            Self::FromScratch => BasePreset::FromScratch,
            Self::Paper => BasePreset::Paper,
            Self::PlanOffset => BasePreset::PlanOffset,
        }
    }
}

/// Where a training session writes and what it starts from (`serve` and `offline`).
#[derive(Debug, clap::Args)]
struct SessionArgs {
    /// Run directory: settings, CSV metrics, checkpoints and the policy file go here.
    #[arg(long)]
    run_dir: PathBuf,
    /// Settings file (TOML, the controller's settings tree, e.g. its run directory's
    /// controller.toml): the learner reads `[ppo]` and the observation layout from it; keys it
    /// leaves out take the values of its base preset (its `base` key, else `--preset`, else the
    /// default preset).
    #[arg(long)]
    config: Option<PathBuf>,
    /// A built-in preset instead of a file (it must match the controller's settings); with
    /// `--config`, the base of a file that names none (one that names another is refused).
    #[arg(long, value_enum)]
    preset: Option<Preset>,
    /// Continue from a checkpoint directory, or from the newest checkpoint of a run directory.
    #[arg(long)]
    resume: Option<PathBuf>,
}

/// Where this host's end of the link connects, and with which certificates.
#[derive(Debug, clap::Args)]
struct ConnectArgs {
    /// Reach a controller on another host through the link, over TLS: the endpoint the hand's
    /// `rt-controller train --listen` listens on, e.g. tls/hand-pc.lab:7447.
    #[arg(long, value_name = "tls/HOST:PORT", requires = "certs")]
    connect: Option<String>,
    /// This host's certificates and the faults a test injects.
    #[command(flatten)]
    end: shared::link::EndArgs,
}

#[derive(Debug, clap::Args)]
struct LinkArgs {
    #[command(flatten)]
    link: ConnectArgs,
    /// Prefix of this host's iceoryx2 services (the learner's `--prefix`).
    #[arg(long, default_value = "soundtap")]
    prefix: String,
    /// Settings file (the controller's), for the policy layout the peer must share.
    #[arg(long)]
    config: Option<PathBuf>,
    /// A built-in preset instead of a file.
    #[arg(long, value_enum)]
    preset: Option<Preset>,
}

#[derive(Debug, clap::Args)]
struct ServeArgs {
    #[command(flatten)]
    link: ConnectArgs,
    #[command(flatten)]
    session: SessionArgs,
    /// Prefix of the iceoryx2 service names (the controller must use the same).
    #[arg(long, default_value = "soundtap")]
    prefix: String,
    /// Stop after this many updates.
    #[arg(long)]
    updates: Option<u64>,
    /// Clone the warm start's demonstrations but never run a PPO update: the clone-only
    /// ablation, against which PPO's own contribution is measured.
    #[arg(long)]
    clone_only: bool,
    /// Start from this policy file, the one the controller plays (`rt-controller train
    /// --policy FILE`): PPO continues from its actor and version, the critic starts afresh.
    #[arg(long, value_name = "FILE", conflicts_with = "resume")]
    policy: Option<PathBuf>,
    /// Which references the controller trains on, in words, recorded in the policy files (e.g.
    /// "the 4 WAVs of refs/, after a distillation on 900 generated references") [default: the
    /// --policy file's].
    #[arg(long, value_name = "TEXT")]
    trained_on: Option<String>,
}

#[derive(Debug, clap::Args)]
struct OfflineArgs {
    /// Episode logs written by `rt-controller train` (RUN_DIR/episodes.log, episodes-2.log, ...),
    /// read in the order given.
    #[arg(long = "log", value_name = "FILE", required = true, num_args = 1..)]
    logs: Vec<PathBuf>,
    #[command(flatten)]
    session: SessionArgs,
    /// How many times to read the logs through (more passes train more on the same episodes,
    /// further off policy).
    #[arg(long, value_name = "N", default_value = "1")]
    passes: NonZeroU32,
}

#[derive(Debug, clap::Args)]
struct DistillArgs {
    /// Episode logs written by `rt-controller train` with the warm start, one run per reference.
    #[arg(long = "log", value_name = "FILE", required = true, num_args = 1..)]
    logs: Vec<PathBuf>,
    /// Which references the runs played, in words, for the policy file (e.g. "900 generated
    /// references, 1-3 beats, [generator] spans of the default preset"); the number of runs
    /// cloned is added.
    #[arg(long, value_name = "TEXT")]
    trained_on: Option<String>,
    #[command(flatten)]
    session: SessionArgs,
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
    shared::logging::init_stderr_logging();
    // iceoryx2 warns on every start that no config file was found; its defaults are what the
    // learner wants (including the cleanup of dead nodes), so only errors are worth printing.
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Serve(args) => run_serve(&args),
        Command::Offline(args) => run_offline(&args),
        Command::Distill(args) => run_distill(&args),
        Command::Report(args) => run_report(&args),
        Command::Link(args) => run_link(&args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

impl SessionArgs {
    /// The whole settings tree from the config file or the preset (the default preset for a fresh
    /// run); `None` for a resumed run given neither, which keeps its checkpoint's settings.
    fn settings(&self) -> Result<Option<Settings>> {
        let preset = self.preset.map(Preset::base);
        let settings = match (&self.config, preset) {
            (None, None) if self.resume.is_some() => return Ok(None),
            (Some(path), preset) => Settings::load_over(path, preset)?,
            (None, preset) => preset.unwrap_or(BasePreset::Default).settings(),
        };
        settings.validate().context("invalid settings")?;
        Ok(Some(settings))
    }

    /// The session these arguments describe.
    fn options(&self) -> Result<SessionOptions> {
        Ok(self.options_from(self.settings()?.as_ref()))
    }

    /// The session these arguments describe, with `settings` as [`Self::settings`] read them.
    fn options_from(&self, settings: Option<&Settings>) -> SessionOptions {
        SessionOptions {
            run_dir: self.run_dir.clone(),
            settings: settings.map(|s| s.ppo.clone()),
            resume: self.resume.clone(),
            obs_dim: settings.map_or(PAPER_DIM, |s| s.observation.layout().dim()),
            criterion: settings.map_or(SuccessCriterion::SOUNDTAP, |s| s.success.criterion()),
        }
    }
}

/// A flag that Ctrl-C (or SIGTERM) sets.
fn stop_flag() -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let handler_stop = Arc::clone(&stop);
    ctrlc::set_handler(move || handler_stop.store(true, Ordering::Relaxed))
        .context("cannot install the Ctrl-C handler")?;
    Ok(stop)
}

/// A progress bar over updates, of `len` updates (with the time left) when known.
fn update_bar(len: Option<u64>) -> Result<ProgressBar> {
    let (bar, template) = match len {
        Some(n) => (
            ProgressBar::new(n),
            "{spinner} updates {pos}/{len} [{elapsed_precise}, {eta_precise} left] {msg}",
        ),
        None => (
            ProgressBar::no_length(),
            "{spinner} updates {pos} [{elapsed_precise}] {msg}",
        ),
    };
    bar.set_style(ProgressStyle::with_template(template).context("bad progress template")?);
    Ok(bar)
}

/// Moves the bar to the update `p` reports and shows its key numbers.
fn show_update(bar: &ProgressBar, p: &Progress) {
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
}

fn run_serve(args: &ServeArgs) -> Result<()> {
    let settings = args.session.settings()?;
    let options = ServeOptions {
        session: args.session.options_from(settings.as_ref()),
        prefix: args.prefix.clone(),
        max_updates: args.updates,
        warm_start: settings
            .as_ref()
            .map(|s| s.warm_start.clone())
            .filter(|w| w.enabled),
        clone_only: args.clone_only,
        policy: args
            .policy
            .as_ref()
            .map(|path| {
                PolicyFile::load(path)
                    .with_context(|| format!("loading the policy {}", path.display()))
            })
            .transpose()?,
        trained_on: args.trained_on.clone(),
    };
    let link = args
        .link
        .options(&args.prefix, settings.as_ref())?
        .map(|options| shared::link::spawn(options).context("starting the link"))
        .transpose()?;
    let stop = stop_flag()?;
    let bar = update_bar(args.updates)?;
    bar.set_message("waiting for transitions");
    let served = serve::<ipc::Service>(&options, &stop, &mut |p| show_update(&bar, p))
        .with_context(|| format!("learner serve in {}", args.session.run_dir.display()));
    bar.finish_and_clear();
    if let Some(link) = link {
        eprintln!(
            "link: {}",
            link.finish().context("the link")?.final_report()
        );
    }
    let summary = served?;
    print_end(&summary.session);
    if summary.episodes_missing > 0 {
        eprintln!(
            "{} episodes never arrived (holes in the controller's episode numbers)",
            summary.episodes_missing
        );
    }
    Ok(())
}

impl ConnectArgs {
    /// The link these arguments ask for, under `prefix` with the policy layout of `settings`
    /// (the default preset's when none are given); `None` without `--connect`.
    fn options(
        &self,
        prefix: &str,
        settings: Option<&Settings>,
    ) -> Result<Option<shared::link::LinkOptions>> {
        let Some(connect) = &self.connect else {
            return Ok(None);
        };
        let default;
        let settings = match settings {
            Some(settings) => settings,
            None => {
                default = BasePreset::Default.settings();
                &default
            }
        };
        Ok(Some(self.end.options(
            shared::link::LinkRole::Workstation,
            connect,
            prefix,
            settings,
            learner::clock::monotonic_ns,
        )?))
    }
}

fn run_link(args: &LinkArgs) -> Result<()> {
    let preset = args.preset.map(Preset::base);
    let settings = match &args.config {
        Some(path) => Settings::load_over(path, preset)?,
        None => preset.unwrap_or(BasePreset::Default).settings(),
    };
    settings.validate().context("invalid settings")?;
    let options = args
        .link
        .options(&args.prefix, Some(&settings))?
        .context("learner link needs --connect tls/HOST:PORT and --certs DIR")?;
    let stop = stop_flag()?;
    eprintln!(
        "link: connecting to {} for the services {}/*",
        options.endpoint.as_str(),
        args.prefix
    );
    let stats = shared::link::run(&options, &stop, &mut |stats| eprintln!("link: {stats}"))
        .context("learner link")?;
    eprintln!("link stopped: {}", stats.final_report());
    Ok(())
}

fn run_offline(args: &OfflineArgs) -> Result<()> {
    let run_dir = &args.session.run_dir;
    let context = || format!("learner offline into {}", run_dir.display());
    let options = OfflineOptions {
        logs: args.logs.clone(),
        session: args.session.options()?,
        passes: args.passes,
    };
    let training = open_logs(&options).with_context(context)?;
    let plan = *training.plan();
    let d = plan.dropped;
    eprintln!(
        "{} updates over {} pass(es); dropped episodes: {} flagged, {} incomplete, {} malformed",
        plan.updates, args.passes, d.flagged, d.incomplete, d.malformed
    );
    if d.malformed > 0 {
        eprintln!(
            "warning: {} episodes have another observation length than the model's {}; give the \
             controller's settings with --config (its run directory's controller.toml)",
            d.malformed,
            training.obs_dim()
        );
    }
    let stop = stop_flag()?;
    let bar = update_bar(Some(plan.updates))?;
    let summary = training
        .run(&stop, &mut |p| show_update(&bar, p))
        .with_context(context)?;
    bar.finish_and_clear();
    if summary.stopped_early {
        eprintln!("stopped before the logs were used up");
    } else if summary.left_over_transitions > 0 {
        eprintln!(
            "{} transitions left over at the end (fewer than ppo.n_steps), not trained on",
            summary.left_over_transitions
        );
    }
    print_end(&summary.session);
    Ok(())
}

fn run_distill(args: &DistillArgs) -> Result<()> {
    let run_dir = &args.session.run_dir;
    let context = || format!("learner distill into {}", run_dir.display());
    let settings = args.session.settings()?;
    let options = OfflineOptions {
        logs: args.logs.clone(),
        session: args.session.options_from(settings.as_ref()),
        passes: NonZeroU32::MIN,
    };
    let warm = settings
        .map(|s| s.warm_start)
        .context("a resumed distillation needs the settings: give --config or --preset")?;
    let training = open_logs(&options).with_context(context)?;
    let bar = ProgressBar::new_spinner();
    bar.set_message("cloning the demonstrations");
    bar.enable_steady_tick(std::time::Duration::from_millis(200));
    let summary = training
        .distill(
            &warm,
            &options.session.criterion,
            args.trained_on.as_deref(),
        )
        .with_context(context)?;
    bar.finish_and_clear();
    let d = summary.dropped;
    eprintln!(
        "cloned {} demonstrations, {} of them labelled ({} transitions, {} epochs; {} that missed \
         their reference left out): action rmse {:.4} rad, value rmse {:.3}; dropped episodes: \
         {} flagged, {} incomplete, {} malformed",
        summary.demonstrations,
        summary.labelled,
        summary.clone.transitions,
        summary.clone.epochs,
        summary.missed_demonstrations,
        summary.clone.action_rmse_rad,
        summary.clone.value_rmse,
        d.flagged,
        d.incomplete,
        d.malformed
    );
    print_end(&summary.session);
    Ok(())
}

/// Reads the logs of `options` and opens its session, saying what each log held.
fn open_logs(options: &OfflineOptions) -> Result<OfflineTraining> {
    let training = OfflineTraining::open(options)?;
    for report in training.reports() {
        eprintln!(
            "read {}: {} transitions, {} episode summaries",
            report.path.display(),
            report.transitions,
            report.summaries
        );
    }
    Ok(training)
}

/// The last line of a training session.
fn print_end(summary: &SessionSummary) {
    eprintln!(
        "{} updates this session, policy version {}, checkpoint {}",
        summary.session_updates,
        summary.policy_version,
        summary.checkpoint.display()
    );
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
