//! The online training loop: [`serve`] receives transitions over iceoryx2, runs PPO updates and
//! publishes weights, with [`ServeOptions`] and [`ServeError`].
//!
//! Per wake-up (the controller's transitions-ready event, or a 100 ms timeout): drain transitions
//! into the [`RolloutCollector`], drain episode summaries into `episodes.csv`, publish a heartbeat
//! (at most once a second), and for every full rollout: update, export, publish the weights with
//! the next version, append to `updates.csv`, write `policy.bin` and, every
//! `checkpoint_every_updates`, a checkpoint. On a stop request (Ctrl-C) or after the requested
//! number of updates it saves a final checkpoint and returns.
//!
//! A run directory holds `settings.toml` (the resolved settings), `updates.csv`, `episodes.csv`,
//! `policy.bin` (the latest deployable policy) and `checkpoints/update-NNNNNN/`.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use iceoryx2::service::Service;
use shared::config::WarmStartSettings;
use shared::config::ppo::PpoSettings;
use shared::msg::{Heartbeat, Phase, ProcessRole};
use shared::policy::{PolicyError, PolicyFile, PolicyFileError};
use thiserror::Error;

use crate::checkpoint::{self, CheckpointError};
use crate::clock::monotonic_ns;
use crate::export::{export, policy_layout};
use crate::ipc::{IpcError, LearnerIpc};
use crate::metrics::{EpisodeLog, UpdateLog, UpdateRow};
use crate::rollout::{DropCounts, RolloutCollector};
use crate::trainer::Trainer;

/// How long one wait for transitions lasts before the loop looks at its stop flag again.
const WAIT: Duration = Duration::from_millis(100);
/// Minimum time between two heartbeats.
const HEARTBEAT_PERIOD_NS: u64 = 1_000_000_000;

/// What [`serve`] needs to know.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// Directory of the run (created if missing).
    pub run_dir: PathBuf,
    /// Prefix of the iceoryx2 service names.
    pub prefix: String,
    /// Settings of a fresh run; when resuming, `Some` must equal the checkpoint's, `None` takes them.
    pub settings: Option<PpoSettings>,
    /// A checkpoint directory, or a run directory whose newest checkpoint is taken.
    pub resume: Option<PathBuf>,
    /// Stop after this many updates in this session (none: until stopped).
    pub max_updates: Option<u64>,
    /// Observation length of a fresh run.
    pub obs_dim: usize,
    /// The warm start to clone the demonstrations by, once `demo_episodes` have arrived;
    /// `None` when it is off.
    pub warm_start: Option<WarmStartSettings>,
}

/// A failure of the training loop.
#[derive(Debug, Error)]
pub enum ServeError {
    /// The transport failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// A checkpoint could not be read or written.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The actor could not be exported.
    #[error("cannot export the policy: {0}")]
    Export(#[from] PolicyError),
    /// The policy file could not be written.
    #[error(transparent)]
    PolicyFile(#[from] PolicyFileError),
    /// A run-directory file could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// `--resume` names a directory with no checkpoint.
    #[error("no checkpoint found in {0}")]
    NoCheckpoint(PathBuf),
    /// The settings do not serialise (should not happen).
    #[error("cannot write the settings: {0}")]
    Settings(String),
}

/// What one update reported, for a progress display.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// The row appended to `updates.csv`.
    pub row: UpdateRow,
    /// Updates done in this session.
    pub session_updates: u64,
    /// Episodes accepted or dropped so far in this session.
    pub episodes_received: u64,
}

/// How a session ended.
#[derive(Debug, Clone, PartialEq)]
pub struct ServeSummary {
    /// Updates done in this session.
    pub session_updates: u64,
    /// Policy version of the last published weights.
    pub policy_version: u64,
    /// The final checkpoint.
    pub checkpoint: PathBuf,
    /// Episodes dropped in this session, by reason.
    pub dropped: DropCounts,
}

/// Runs the learner until `stop` is set or `options.max_updates` updates are done; `on_update` is
/// called after every update.
pub fn serve<S: Service>(
    options: &ServeOptions,
    stop: &AtomicBool,
    on_update: &mut dyn FnMut(&Progress),
) -> Result<ServeSummary, ServeError> {
    let run_dir = &options.run_dir;
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| ServeError::Io { path, source }
    };
    std::fs::create_dir_all(run_dir).map_err(io(run_dir))?;
    let checkpoints = run_dir.join("checkpoints");
    let mut trainer = match &options.resume {
        Some(dir) => {
            let dir = resolve_checkpoint(dir)?;
            tracing::info!(checkpoint = %dir.display(), "resuming");
            checkpoint::load(&dir, options.settings.as_ref())?
        }
        None => Trainer::new(
            &options.settings.clone().unwrap_or_default(),
            options.obs_dim,
        ),
    };
    write_settings(trainer.settings(), &run_dir.join("settings.toml"))?;
    let mut update_log =
        UpdateLog::open(&run_dir.join("updates.csv")).map_err(io(&run_dir.join("updates.csv")))?;
    let mut episode_log = EpisodeLog::open(&run_dir.join("episodes.csv"))
        .map_err(io(&run_dir.join("episodes.csv")))?;

    let layout = policy_layout(&trainer);
    let ipc = LearnerIpc::<S>::open(&options.prefix, layout.n_params())?;
    tracing::info!(prefix = %options.prefix, %layout, "learner ready");
    publish(&ipc, &trainer, run_dir)?;

    let settings = trainer.settings().clone();
    let mut collector = RolloutCollector::new(trainer.obs_dim(), settings.max_policy_lag);
    let t0_ns = monotonic_ns();
    let mut last_heartbeat_ns = 0u64;
    let mut session_updates = 0u64;
    let mut episode_log_error: Option<std::io::Error> = None;
    let heartbeat = |trainer: &Trainer, collector: &RolloutCollector, phase: Phase| Heartbeat {
        t_ns: monotonic_ns(),
        policy_version: trainer.counters().policy_version,
        episodes: collector.accepted_episodes() + collector.dropped().total(),
        dropped: collector.dropped().total(),
        counter: trainer.counters().updates,
        role: ProcessRole::Learner as u8,
        phase: phase as u8,
        ..Heartbeat::default()
    };

    while !stop.load(Ordering::Relaxed) && options.max_updates.is_none_or(|n| session_updates < n) {
        ipc.wait(WAIT)?;
        ipc.connect_late_subscribers()?;
        let version = trainer.counters().policy_version;
        ipc.drain_transitions(|t| collector.push(t, version))?;
        ipc.drain_episodes(|e| {
            if let Err(err) = episode_log.append(&e) {
                episode_log_error.get_or_insert(err);
            }
        })?;
        if let Some(source) = episode_log_error.take() {
            return Err(ServeError::Io {
                path: run_dir.join("episodes.csv"),
                source,
            });
        }
        let now = monotonic_ns();
        if now.saturating_sub(last_heartbeat_ns) >= HEARTBEAT_PERIOD_NS {
            ipc.publish_heartbeat(heartbeat(&trainer, &collector, Phase::Collecting))?;
            last_heartbeat_ns = now;
        }

        if let Some(warm) = &options.warm_start
            && let Some(demos) = collector.take_demonstrations_if(warm.demo_episodes as usize)
        {
            ipc.publish_heartbeat(heartbeat(&trainer, &collector, Phase::Updating))?;
            let stats = trainer.clone_demonstrations(&demos, warm);
            tracing::info!(
                demonstrations = demos.len(),
                transitions = stats.transitions,
                epochs = stats.epochs,
                action_rmse_rad = stats.action_rmse_rad,
                value_rmse = stats.value_rmse,
                policy_version = trainer.counters().policy_version,
                "cloned the warm start's demonstrations"
            );
            publish(&ipc, &trainer, run_dir)?;
            checkpoint::save(&trainer, &checkpoints)?;
        }
        while let Some(rollout) = collector.take_if_ready(settings.n_steps) {
            ipc.publish_heartbeat(heartbeat(&trainer, &collector, Phase::Updating))?;
            let stats = trainer.update(&rollout);
            publish(&ipc, &trainer, run_dir)?;
            session_updates += 1;
            let counters = trainer.counters();
            let row = UpdateRow {
                update: counters.updates,
                policy_version: counters.policy_version,
                global_step: counters.transitions,
                stats,
                dropped: collector.dropped(),
                wall_s: monotonic_ns().saturating_sub(t0_ns) as f64 * 1e-9,
            };
            update_log
                .append(&row)
                .map_err(io(&run_dir.join("updates.csv")))?;
            if counters.updates % settings.checkpoint_every_updates == 0 {
                checkpoint::save(&trainer, &checkpoints)?;
            }
            on_update(&Progress {
                row,
                session_updates,
                episodes_received: collector.accepted_episodes() + collector.dropped().total(),
            });
            if options.max_updates.is_some_and(|n| session_updates >= n) {
                break;
            }
        }
    }

    ipc.publish_heartbeat(heartbeat(&trainer, &collector, Phase::Stopping))?;
    let checkpoint = checkpoint::save(&trainer, &checkpoints)?;
    tracing::info!(checkpoint = %checkpoint.display(), "stopped");
    Ok(ServeSummary {
        session_updates,
        policy_version: trainer.counters().policy_version,
        checkpoint,
        dropped: collector.dropped(),
    })
}

/// Exports the current actor, publishes it under its version and writes `policy.bin`.
fn publish<S: Service>(
    ipc: &LearnerIpc<S>,
    trainer: &Trainer,
    run_dir: &Path,
) -> Result<(), ServeError> {
    let weights = export(trainer)?;
    let version = trainer.counters().policy_version;
    ipc.publish_weights(&weights, version, monotonic_ns())?;
    PolicyFile {
        weights_version: version,
        weights,
    }
    .save(run_dir.join("policy.bin"))?;
    Ok(())
}

/// A checkpoint directory itself, or the newest checkpoint of a run directory.
fn resolve_checkpoint(dir: &Path) -> Result<PathBuf, ServeError> {
    if dir.join("manifest.json").is_file() {
        return Ok(dir.to_path_buf());
    }
    checkpoint::latest(&dir.join("checkpoints"))
        .or_else(|| checkpoint::latest(dir))
        .ok_or_else(|| ServeError::NoCheckpoint(dir.to_path_buf()))
}

/// Writes the resolved settings as a `[ppo]` table.
fn write_settings(settings: &PpoSettings, path: &Path) -> Result<(), ServeError> {
    let text =
        checkpoint::settings_toml(settings).map_err(|e| ServeError::Settings(e.to_string()))?;
    std::fs::write(path, text).map_err(|source| ServeError::Io {
        path: path.to_path_buf(),
        source,
    })
}
