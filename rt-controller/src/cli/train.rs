//! `rt-controller train`: plays training episodes and publishes them for the learner.
//! [`TrainArgs`] are the options, [`run`] the command.
//!
//! # What happens
//! 1. The settings are resolved (`--config` or `--preset`, then `--prefix`) and written to the
//!    run directory with the reference WAV (`--reference`, or the bundled single tap); see
//!    [`super::run_dir`].
//! 2. The rig is opened (`--hand`, `--audio`; the simulator by default, seeded by `--seed`),
//!    the publisher thread starts (iceoryx2 services under the prefix, episode log in the run
//!    directory) and the weights subscriber opens.
//! 3. The run itself is [`crate::training::train`]: the warm start, the policy's episodes, the
//!    waits for the learner and the refresh, forever or `--episodes` times. Between episodes
//!    the newest valid weights from the learner are swapped in.
//! 4. Ctrl-C or SIGTERM ends the episode after the current step (published, flagged
//!    truncated), walks the finger to rest, leaves API mode, publishes what is queued and
//!    exits 0.
//!
//! Progress: a bar on a terminal, else one line per episode on stdout.
//!
//! # The initial policy
//! `--policy FILE` starts from a policy file, played from the first episode. Its layout must be
//! the settings' (the learner's weights follow the settings), else the run is refused naming both
//! layouts; the learner continues from it with `learner serve --policy FILE`. Otherwise the
//! controller plays only what the learner trained: the warm start's script until the clone
//! arrives, or nothing (the finger at rest) until the learner's first policy does. Its slot is
//! sized by [`initial_layout`]: the observation the settings build and the learner's actor.

use std::path::PathBuf;

use anyhow::Context;
use iceoryx2::prelude::{LogLevel, ipc, set_log_level};
use shared::config::Settings;
use shared::msg::WeightsOrigin;
use shared::policy::{ActionMode, PolicyFile, PolicyLayout, PolicyWeights};
use shared::reference::ReferenceTap;

use super::options::{DeviceArgs, SettingsArgs, load_reference};
use super::progress::Progress;
use super::run_dir::RunDir;
use crate::clock::{MonotonicClock, unix_time_s};
use crate::control::LoopConfig;
use crate::ipc::publisher::{PublisherConfig, TransitionPublisher};
use crate::ipc::weights::WeightsSubscriber;
use crate::policy_slot::PolicySlot;
use crate::realtime::{lock_memory, set_fifo_priority};
use crate::rig::{Rig, RigClock};
use crate::score::aim::ReferenceAim;
use crate::shutdown::{StopFlag, install_signal_handler};
use crate::training::session::heard_offset_note;
use crate::training::warm_start::WarmStart;
use crate::training::{
    LearnerPace, Session, TrainSummary, TrainingObserver, TrainingPlan, reference_heard_on,
};
use crate::warm_start::{CalibrationError, Calibrator};

/// The reference played when `--reference` is not given: the project's synthesised human
/// single tap (`references/single_tap.wav`).
pub const BUNDLED_REFERENCE: &[u8] = include_bytes!("../../../references/single_tap.wav");

/// `SCHED_FIFO` priority of the loop thread with `--realtime`.
pub const REALTIME_PRIORITY: i32 = 80;

/// Longest wait for the learner's next policy (ns): an update or a clone takes seconds here,
/// so a minute means the learner is gone.
pub const LEARNER_TIMEOUT_NS: u64 = 60_000_000_000;

/// Options of `train`.
#[derive(Debug, Clone, clap::Args)]
pub struct TrainArgs {
    /// Episodes to play, probes and demonstrations included [default: until Ctrl-C].
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: Option<u64>,
    /// The reference tap to imitate (WAV) [default: the bundled single tap].
    #[arg(long, value_name = "WAV")]
    pub reference: Option<PathBuf>,
    /// Where the settings come from.
    #[command(flatten)]
    pub settings: SettingsArgs,
    /// Seed of the simulated world and the action sampling.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Run directory for the settings, the reference and the episode log
    /// [default: runs/<UTC date-time>-train].
    #[arg(long, value_name = "DIR")]
    pub run_dir: Option<PathBuf>,
    /// iceoryx2 service prefix, overriding `ipc.service_prefix`.
    #[arg(long, value_name = "P")]
    pub prefix: Option<String>,
    /// The hand and the microphone.
    #[command(flatten)]
    pub devices: DeviceArgs,
    /// Start from this policy file, played from the first episode (no warm start); its layout
    /// must be the settings'. Start the learner with the same `--policy FILE`.
    #[arg(long, value_name = "FILE")]
    pub policy: Option<PathBuf>,
    /// Run the loop under SCHED_FIFO with locked memory (warns and goes on when refused).
    #[arg(long)]
    pub realtime: bool,
    /// Wait for the learner between rollouts: before the first episode until its first policy
    /// arrives, and after every `ppo.n_steps` clean transitions until the next one does, so
    /// every episode is played by the newest policy. For a simulated rig at `--pace fast`,
    /// which runs far faster than the learner. Without it (a real hand, or `--pace
    /// real-time`), episodes follow each other and the learner's weights are swapped in as
    /// they arrive.
    #[arg(long)]
    pub lockstep: bool,
}

/// The policy layout of the controller's slot: the settings' observation and the learner's
/// actor (`ppo.hidden`, `ppo.activation`), so the learner's weights fit it.
pub fn initial_layout(settings: &Settings) -> PolicyLayout {
    PolicyLayout {
        obs_dim: settings.observation.layout().dim(),
        hidden: settings.ppo.hidden,
        activation: settings.ppo.activation,
    }
}

/// The settings of a run: the file or preset, with `--prefix` applied, validated.
pub fn resolve_settings(args: &TrainArgs) -> anyhow::Result<Settings> {
    let mut settings = args.settings.load()?;
    if let Some(prefix) = &args.prefix {
        settings.ipc.service_prefix = prefix.clone();
    }
    settings.validate().context("checking the settings")?;
    Ok(settings)
}

/// The policy slot to start from: the policy file's weights and version, or untrained weights
/// of the settings' layout at version 0, which are never played (the run waits for the
/// learner's).
fn initial_policy(args: &TrainArgs, settings: &Settings) -> anyhow::Result<PolicySlot> {
    match &args.policy {
        Some(path) => {
            let file =
                PolicyFile::load_expecting(path, &initial_layout(settings)).with_context(|| {
                    format!(
                        "loading the policy {}: the learner trains the settings' actor \
                         (`ppo.hidden`, `ppo.activation`, the observation) and the controller \
                         would refuse its weights; give the settings the policy was trained with",
                        path.display()
                    )
                })?;
            Ok(PolicySlot::new(
                file.weights,
                file.weights_version,
                WeightsOrigin::Update,
            ))
        }
        None => Ok(PolicySlot::new(
            PolicyWeights::initial(initial_layout(settings), args.seed)?,
            0,
            WeightsOrigin::Initial,
        )),
    }
}

/// Runs `train`; returns once the episodes are done or a stop was requested.
pub fn run(args: &TrainArgs) -> anyhow::Result<TrainSummary> {
    let stop = StopFlag::new();
    install_signal_handler(&stop).context("installing the Ctrl-C handler")?;
    run_until(args, stop)
}

/// The run directory with its settings and reference written, and the reference loaded.
fn prepare_run_dir(
    args: &TrainArgs,
    settings: &Settings,
) -> anyhow::Result<(RunDir, ReferenceTap, PathBuf)> {
    let run_dir = RunDir::create(
        &args
            .run_dir
            .clone()
            .unwrap_or_else(|| RunDir::default_path(unix_time_s(), "train")),
    )?;
    run_dir.write_settings(settings)?;
    let (reference, path) = match &args.reference {
        Some(path) => {
            let tap = load_reference(path, settings)?;
            let bytes =
                std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
            run_dir.write_reference(&bytes)?;
            (tap, path.clone())
        }
        None => {
            let path = run_dir.write_reference(BUNDLED_REFERENCE)?;
            (load_reference(&path, settings)?, path)
        }
    };
    Ok((run_dir, reference, path))
}

/// [`run`] with a caller's stop flag and no signal handler.
pub fn run_until(args: &TrainArgs, stop: StopFlag) -> anyhow::Result<TrainSummary> {
    let settings = resolve_settings(args)?;
    let (run_dir, reference, reference_path) = prepare_run_dir(args, &settings)?;
    let policy = initial_policy(args, &settings)?;
    let devices = &args.devices;
    let rig = Rig::build(
        &devices.hand,
        &devices.audio,
        devices.pace,
        &settings,
        args.seed,
    )?;
    let (reference, heard_offset_db) = reference_heard_on(&rig, &settings, reference)?;
    if let Some(offset_db) = heard_offset_db {
        run_dir.write_reference_samples(reference.samples())?;
        println!("{}", heard_offset_note(offset_db));
    }
    // iceoryx2 warns on stdout when it runs without a config file, which is the normal case.
    set_log_level(LogLevel::Error);
    let prefix = settings.ipc.service_prefix.clone();
    let episode_log = run_dir.fresh_episode_log();
    let publisher = TransitionPublisher::spawn::<ipc::Service, _>(
        publisher_config(&settings, Some(episode_log.clone())),
        rig.clock.clone(),
    )
    .with_context(|| format!("publishing under the service prefix {prefix:?}"))?;
    let mut weights = WeightsSubscriber::<ipc::Service>::open(
        "rt-controller-weights",
        &prefix,
        u64::from(settings.ipc.peer_timeout_ms) * 1_000_000,
    )
    .with_context(|| format!("subscribing to {prefix}/weights"))?;
    let config = LoopConfig::from_settings(
        &settings,
        &reference,
        MonotonicClock::read_ns(),
        args.seed,
        ActionMode::Stochastic,
    )?
    .with_rig_seed(rig.world.as_ref().map(|_| args.seed));
    println!(
        "training on the {}: reference {}, run directory {}, services {prefix}/*, episode log {}",
        rig.description,
        reference_path.display(),
        run_dir.path().display(),
        episode_log.display()
    );
    if args.realtime {
        enter_realtime(&rig.clock);
    }
    let outbox = publisher.outbox();
    let started = Session::start(
        rig,
        &settings,
        &reference,
        config,
        policy,
        outbox.clone(),
        stop,
    );
    let mut session = match started {
        Ok(session) => session,
        Err(e) => {
            let _ = publisher.finish();
            return Err(e);
        }
    };
    let progress = Progress::new(args.episodes, &prefix, outbox);
    let plan = plan_of(
        args,
        &settings,
        &reference,
        session.reference_aim(),
        &progress,
    );
    let trained =
        plan.and_then(|plan| crate::training::train(&mut session, &mut weights, plan, &progress));
    let shutdown = session.shutdown();
    let stats = publisher.finish().context("stopping the publisher")?;
    let mut summary = trained?;
    shutdown?;
    summary.policy_version = session.control.policy().version();
    summary.transitions_sent = stats.transitions_sent;
    summary.episodes_dropped = stats.dropped.episodes;
    progress.finish(&summary);
    Ok(summary)
}

/// The publisher thread's configuration for `settings`, writing `episode_log` if given.
fn publisher_config(settings: &Settings, episode_log: Option<PathBuf>) -> PublisherConfig {
    let ipc_settings = &settings.ipc;
    let n_steps = settings.control.steps_per_episode() as usize;
    let buffer = ipc_settings.transitions_buffer_len as usize;
    PublisherConfig {
        prefix: ipc_settings.service_prefix.clone(),
        node_name: "rt-controller".to_owned(),
        queue_capacity: 2 * (buffer + buffer / n_steps.max(1) + 2),
        transitions_buffer: buffer,
        heartbeat_period_ns: u64::from(ipc_settings.heartbeat_period_ms) * 1_000_000,
        episode_log,
    }
}

/// The run's plan: its budget, its pace with the learner and its warm start
/// (`warm_start.enabled`, unless `--policy` gives weights to start from; a reference the
/// script cannot be fitted to is said and skipped).
fn plan_of(
    args: &TrainArgs,
    settings: &Settings,
    reference: &ReferenceTap,
    aim: &ReferenceAim,
    progress: &Progress,
) -> anyhow::Result<TrainingPlan> {
    let warm_start = if !settings.warm_start.enabled || args.policy.is_some() {
        None
    } else {
        let criterion = settings.success.criterion();
        match Calibrator::new(reference, aim, &settings.control, criterion) {
            Ok(calibrator) => Some(WarmStart {
                calibrator,
                settings: settings.warm_start.clone(),
            }),
            Err(CalibrationError::Features(e)) => {
                return Err(e).context("analysing the reference for the warm start");
            }
            Err(reason) => {
                progress.note(&format!("warm start skipped: {reason}"));
                None
            }
        }
    };
    Ok(TrainingPlan {
        episodes: args.episodes,
        pace: if args.lockstep {
            LearnerPace::Lockstep {
                rollout_steps: settings.ppo.n_steps as u64,
            }
        } else {
            LearnerPace::Free
        },
        warm_start,
        starts_from_policy_file: args.policy.is_some(),
        learner_timeout_ns: LEARNER_TIMEOUT_NS,
    })
}

/// Asks for SCHED_FIFO and locked memory; says what the system refused.
fn enter_realtime(clock: &RigClock) {
    if clock.is_simulated() {
        eprintln!(
            "note: the simulated rig runs on simulated time, as fast as it can; --realtime \
             changes only its scheduling"
        );
    }
    if let Err(warning) = set_fifo_priority(REALTIME_PRIORITY) {
        eprintln!("warning: {warning}");
    }
    if let Err(warning) = lock_memory() {
        eprintln!("warning: {warning}");
    }
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Debug, Parser)]
    struct Command {
        #[command(flatten)]
        args: TrainArgs,
    }

    fn args(run_dir: &std::path::Path, test: &str, extra: &[&str]) -> TrainArgs {
        let prefix = format!("test-{}-train-{test}", std::process::id());
        let run_dir = run_dir.display().to_string();
        let base = ["train", "--prefix", &prefix, "--run-dir", &run_dir];
        Command::parse_from(base.iter().chain(extra)).args
    }

    #[test]
    fn two_episodes_are_played_published_and_logged_in_the_run_directory() {
        let dir = tempfile::tempdir().unwrap();
        let sut = run_until(
            &args(dir.path(), "two", &["--episodes", "2", "--seed", "5"]),
            StopFlag::new(),
        )
        .unwrap();
        assert_eq!(
            (sut.episodes, sut.policy_version, sut.transitions_sent),
            (2, 0, 100)
        );
        assert!(!sut.stopped);
        assert_eq!(sut.episodes_dropped, 0);
        for file in ["controller.toml", "reference.wav", "episodes.log"] {
            assert!(dir.path().join(file).exists(), "{file}");
        }
        let heard = shared::wav::load_wav(&dir.path().join("reference.wav")).unwrap();
        assert_eq!(
            heard.samples.len(),
            44_100,
            "the reference as the run heard it"
        );
    }

    #[test]
    fn a_stop_requested_before_the_start_plays_nothing_and_rests() {
        let dir = tempfile::tempdir().unwrap();
        let stop = StopFlag::new();
        stop.request_stop();
        let sut = run_until(&args(dir.path(), "stopped", &[]), stop).unwrap();
        assert!(sut.stopped);
        assert_eq!((sut.episodes, sut.transitions_sent), (0, 0));
    }

    #[test]
    fn a_second_run_in_the_same_directory_keeps_the_first_episode_log() {
        let dir = tempfile::tempdir().unwrap();
        for _ in 0..2 {
            run_until(
                &args(dir.path(), "again", &["--episodes", "1"]),
                StopFlag::new(),
            )
            .unwrap();
        }
        assert!(dir.path().join("episodes.log").exists());
        assert!(dir.path().join("episodes-2.log").exists());
    }

    #[test]
    fn an_invalid_prefix_is_refused_naming_the_key() {
        let dir = tempfile::tempdir().unwrap();
        let run_dir = dir.path().display().to_string();
        let parsed = Command::parse_from(["train", "--prefix", "", "--run-dir", &run_dir]).args;
        let message = format!("{:#}", resolve_settings(&parsed).unwrap_err());
        assert!(message.contains("ipc.service_prefix"), "{message}");
    }

    #[test]
    fn a_policy_file_is_started_from_with_its_version() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("policy.bin");
        PolicyFile {
            weights_version: 9,
            weights: PolicyWeights::initial(initial_layout(&Settings::default()), 2).unwrap(),
            training_rig_seed: None,
        }
        .save(&path)
        .unwrap();
        let path_arg = path.display().to_string();
        let sut = run_until(
            &args(
                dir.path(),
                "policy",
                &["--episodes", "1", "--policy", &path_arg],
            ),
            StopFlag::new(),
        )
        .unwrap();
        assert_eq!(sut.policy_version, 9);
    }
}
