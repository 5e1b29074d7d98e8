//! What `learner serve` and `learner offline` share: a [`TrainingSession`] in a run directory,
//! opened from [`SessionOptions`], failing with [`SessionError`].
//!
//! Opening a session creates the run directory, builds a fresh [`Trainer`] or resumes one from a
//! checkpoint, writes `settings.toml` and opens the metrics files. Then, per PPO update,
//! [`TrainingSession::update`] trains on a rollout, writes `policy.bin`, appends a row to
//! `updates.csv` and, every `checkpoint_every_updates`, saves a checkpoint;
//! [`TrainingSession::finish`] saves the final one. Where the rollouts come from (iceoryx2 or
//! episode logs) is the caller's business.
//!
//! | file | content |
//! | --- | --- |
//! | `settings.toml` | the resolved PPO settings (`[ppo]`) |
//! | `provenance.toml` | one record per session and program: code version, git commit, settings hash, seed (`shared::provenance`) |
//! | `updates.csv`, `episodes.csv` | metrics, appended to across sessions ([`crate::metrics`]) |
//! | `policy.bin` | the latest deployable policy (`shared::policy::PolicyFile`) |
//! | `checkpoints/update-NNNNNN/` | resumable training state ([`crate::checkpoint`]) |

use std::path::{Path, PathBuf};

use shared::config::ppo::PpoSettings;
use shared::config::{ConfigError, WarmStartSettings};
use shared::msg::{EpisodeSummary, SuccessCriterion, Transition};
use shared::policy::{PolicyError, PolicyFile, PolicyFileError, PolicyWeights};
use shared::provenance::Provenance;
use thiserror::Error;

use crate::bc::BcStats;
use crate::checkpoint::{self, CheckpointError};
use crate::clock::monotonic_ns;
use crate::export::export;
use crate::import::{ImportError, import};
use crate::metrics::{EpisodeLog, UpdateLog, UpdateRow};
use crate::rollout::{DropCounts, Rollout};
use crate::trainer::Trainer;

/// File of the resolved settings in a run directory.
pub const SETTINGS_FILE: &str = "settings.toml";
/// File of the per-update metrics.
pub const UPDATES_FILE: &str = "updates.csv";
/// File of the per-episode metrics.
pub const EPISODES_FILE: &str = "episodes.csv";
/// File of the latest deployable policy.
pub const POLICY_FILE: &str = "policy.bin";
/// Directory of the checkpoints.
pub const CHECKPOINTS_DIR: &str = "checkpoints";

/// Where a session trains and what it starts from.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionOptions {
    /// Directory of the run (created if missing).
    pub run_dir: PathBuf,
    /// Settings of a fresh run; when resuming, `Some` must equal the checkpoint's, `None` takes them.
    pub settings: Option<PpoSettings>,
    /// A checkpoint directory, or a run directory whose newest checkpoint is taken.
    pub resume: Option<PathBuf>,
    /// Observation length of a fresh run.
    pub obs_dim: usize,
    /// When an episode matches its reference (the `success` column of `episodes.csv`).
    pub criterion: SuccessCriterion,
}

/// A session that could not start, write its files or checkpoint.
#[derive(Debug, Error)]
pub enum SessionError {
    /// The settings are out of range.
    #[error("invalid settings: {0}")]
    InvalidSettings(#[from] ConfigError),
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
    /// `resume` names a directory with no checkpoint.
    #[error("no checkpoint found in {0}")]
    NoCheckpoint(PathBuf),
    /// A policy to start from does not fit the settings.
    #[error("cannot start from the policy: {0}")]
    Import(#[from] ImportError),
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

/// The outcome of one [`TrainingSession::update`].
#[derive(Debug, Clone, PartialEq)]
pub struct Updated {
    /// The row appended to `updates.csv`.
    pub row: UpdateRow,
    /// The new actor, as written to `policy.bin`.
    pub weights: PolicyWeights,
}

/// How a session ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SessionSummary {
    /// Updates done in this session.
    pub session_updates: u64,
    /// Policy version of the last weights (those in `policy.bin`).
    pub policy_version: u64,
    /// The final checkpoint.
    pub checkpoint: PathBuf,
}

/// A trainer and the files of its run directory.
pub struct TrainingSession {
    run_dir: PathBuf,
    trainer: Trainer,
    update_log: UpdateLog,
    episode_log: EpisodeLog,
    t0_ns: u64,
    session_updates: u64,
    training_rig_seed: Option<u64>,
    trained_on: Option<String>,
    provenance: Provenance,
}

impl TrainingSession {
    /// Checks the settings, creates the run directory, builds or resumes the trainer, writes
    /// `settings.toml`, appends the session's provenance to `provenance.toml` and opens the
    /// metrics files.
    pub fn open(options: &SessionOptions) -> Result<Self, SessionError> {
        if let Some(settings) = &options.settings {
            settings.validate()?;
        }
        let run_dir = &options.run_dir;
        std::fs::create_dir_all(run_dir).map_err(io(run_dir))?;
        let trainer = match &options.resume {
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
        let settings_text = write_settings(trainer.settings(), &run_dir.join(SETTINGS_FILE))?;
        let provenance =
            Provenance::of_this_build("learner", &settings_text, trainer.settings().seed);
        provenance.append_to_dir(run_dir).map_err(io(run_dir))?;
        let updates = run_dir.join(UPDATES_FILE);
        let update_log = UpdateLog::open(&updates).map_err(io(&updates))?;
        let episodes = run_dir.join(EPISODES_FILE);
        let episode_log = EpisodeLog::open(&episodes, options.criterion).map_err(io(&episodes))?;
        Ok(Self {
            run_dir: run_dir.clone(),
            trainer,
            update_log,
            episode_log,
            t0_ns: monotonic_ns(),
            session_updates: 0,
            training_rig_seed: None,
            trained_on: None,
            provenance,
        })
    }

    /// The trainer (settings, counters, model).
    pub fn trainer(&self) -> &Trainer {
        &self.trainer
    }

    /// Updates done in this session.
    pub fn session_updates(&self) -> u64 {
        self.session_updates
    }

    /// Records, for the policy files from now on, which references the policy is trained on
    /// (`PolicyFile::trained_on`).
    pub fn set_trained_on(&mut self, references: String) {
        self.trained_on = Some(references);
    }

    /// Exports the current actor and writes it to `policy.bin`; returns the weights.
    pub fn save_policy(&self) -> Result<PolicyWeights, SessionError> {
        let weights = export(&self.trainer)?;
        PolicyFile {
            weights_version: self.trainer.counters().policy_version,
            weights: weights.clone(),
            training_rig_seed: self.training_rig_seed,
            provenance: Some(self.provenance.clone()),
            trained_on: self.trained_on.clone(),
        }
        .save(self.run_dir.join(POLICY_FILE))?;
        Ok(weights)
    }

    /// Clones the warm start's demonstrations into the trainer
    /// ([`Trainer::clone_demonstrations`]), then writes `policy.bin` and a checkpoint; returns
    /// what cloning achieved and the new weights.
    pub fn clone_demonstrations(
        &mut self,
        demos: &[Vec<Transition>],
        warm: &WarmStartSettings,
    ) -> Result<(BcStats, PolicyWeights), SessionError> {
        let stats = self.trainer.clone_demonstrations(demos, warm);
        let weights = self.save_policy()?;
        checkpoint::save(&self.trainer, &self.run_dir.join(CHECKPOINTS_DIR))?;
        Ok((stats, weights))
    }

    /// Starts from `policy` instead of the initial actor ([`import`]): its weights become policy
    /// `version`, PPO goes on at `learning_rate`.
    pub fn adopt_policy(
        &mut self,
        policy: &PolicyWeights,
        version: u64,
        learning_rate: f64,
    ) -> Result<(), SessionError> {
        import(&mut self.trainer, policy, version, learning_rate)?;
        Ok(())
    }

    /// Carries on the version count from `version` ([`Trainer::adopt_version`]).
    pub fn adopt_version(&mut self, version: u64) {
        self.trainer.adopt_version(version);
    }

    /// Appends an episode summary to `episodes.csv`, and remembers the simulated rig it was
    /// played on for the policy files (`PolicyFile::training_rig_seed`).
    pub fn record_episode(&mut self, summary: &EpisodeSummary) -> Result<(), SessionError> {
        self.training_rig_seed = summary.simulated_rig_seed();
        self.episode_log
            .append(summary)
            .map_err(io(&self.run_dir.join(EPISODES_FILE)))
    }

    /// One PPO update on `rollout`, then `policy.bin`, a row of `updates.csv` (with the
    /// collector's cumulative `dropped` counts) and, when due, a checkpoint.
    pub fn update(
        &mut self,
        rollout: &Rollout,
        dropped: DropCounts,
    ) -> Result<Updated, SessionError> {
        let stats = self.trainer.update(rollout);
        self.session_updates += 1;
        let weights = self.save_policy()?;
        let counters = self.trainer.counters();
        let row = UpdateRow {
            update: counters.updates,
            policy_version: counters.policy_version,
            global_step: counters.transitions,
            stats,
            dropped,
            wall_s: monotonic_ns().saturating_sub(self.t0_ns) as f64 * 1e-9,
        };
        self.update_log
            .append(&row)
            .map_err(io(&self.run_dir.join(UPDATES_FILE)))?;
        if counters
            .updates
            .is_multiple_of(self.trainer.settings().checkpoint_every_updates)
        {
            checkpoint::save(&self.trainer, &self.run_dir.join(CHECKPOINTS_DIR))?;
        }
        Ok(Updated { row, weights })
    }

    /// Saves the final checkpoint.
    pub fn finish(self) -> Result<SessionSummary, SessionError> {
        let checkpoint = checkpoint::save(&self.trainer, &self.run_dir.join(CHECKPOINTS_DIR))?;
        tracing::info!(checkpoint = %checkpoint.display(), "stopped");
        Ok(SessionSummary {
            session_updates: self.session_updates,
            policy_version: self.trainer.counters().policy_version,
            checkpoint,
        })
    }
}

/// Builds a [`SessionError::Io`] for `path`.
fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SessionError {
    let path = path.to_path_buf();
    move |source| SessionError::Io { path, source }
}

/// A checkpoint directory itself, or the newest checkpoint of a run directory.
fn resolve_checkpoint(dir: &Path) -> Result<PathBuf, SessionError> {
    if dir.join("manifest.json").is_file() {
        return Ok(dir.to_path_buf());
    }
    checkpoint::latest(&dir.join(CHECKPOINTS_DIR))
        .or_else(|| checkpoint::latest(dir))
        .ok_or_else(|| SessionError::NoCheckpoint(dir.to_path_buf()))
}

/// Writes the resolved settings as a `[ppo]` table; returns the text written.
fn write_settings(settings: &PpoSettings, path: &Path) -> Result<String, SessionError> {
    let text =
        checkpoint::settings_toml(settings).map_err(|e| SessionError::Settings(e.to_string()))?;
    std::fs::write(path, &text).map_err(io(path))?;
    Ok(text)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::synthetic::zero_policy_rollout;

    /// Small settings: rollouts of two 50-step episodes, one epoch, a checkpoint every 2 updates.
    pub(crate) fn settings() -> PpoSettings {
        PpoSettings {
            n_steps: 100,
            minibatch_size: 50,
            update_epochs: 1,
            hidden: [16, 16],
            checkpoint_every_updates: 2,
            ..PpoSettings::default()
        }
    }

    fn options(dir: &Path) -> SessionOptions {
        SessionOptions {
            run_dir: dir.join("run"),
            settings: Some(settings()),
            resume: None,
            obs_dim: 6,
            criterion: SuccessCriterion::SOUNDTAP,
        }
    }

    fn rollout(seed: u64) -> Rollout {
        zero_policy_rollout(0.5, seed)
    }

    #[test]
    fn updates_write_the_policy_the_metrics_and_due_checkpoints() {
        let dir = tempfile::tempdir().unwrap();
        let options = options(dir.path());
        let mut sut = TrainingSession::open(&options).unwrap();
        let dropped = DropCounts {
            flagged: 3,
            ..DropCounts::default()
        };
        let first = sut.update(&rollout(1), dropped).unwrap();
        assert_eq!((first.row.update, first.row.policy_version), (1, 2));
        assert_eq!(first.row.dropped, dropped);
        let policy = PolicyFile::load(options.run_dir.join(POLICY_FILE)).unwrap();
        assert_eq!(policy.weights_version, 2);
        assert_eq!(policy.weights, first.weights);
        let checkpoints = options.run_dir.join(CHECKPOINTS_DIR);
        assert!(checkpoint::latest(&checkpoints).is_none());
        sut.update(&rollout(2), dropped).unwrap();
        assert_eq!(
            checkpoint::latest(&checkpoints),
            Some(checkpoints.join(checkpoint::dir_name(2)))
        );
        assert_eq!(sut.session_updates(), 2);
        sut.record_episode(&EpisodeSummary::default()).unwrap();
        let summary = sut.finish().unwrap();
        assert_eq!(
            summary,
            SessionSummary {
                session_updates: 2,
                policy_version: 3,
                checkpoint: checkpoints.join(checkpoint::dir_name(2)),
            }
        );
        let updates = std::fs::read_to_string(options.run_dir.join(UPDATES_FILE)).unwrap();
        assert_eq!(updates.lines().count(), 3);
        let episodes = std::fs::read_to_string(options.run_dir.join(EPISODES_FILE)).unwrap();
        assert_eq!(episodes.lines().count(), 2);
        assert!(options.run_dir.join(SETTINGS_FILE).is_file());
    }

    #[test]
    fn the_policy_and_every_session_record_their_provenance() {
        let dir = tempfile::tempdir().unwrap();
        let options = options(dir.path());
        let mut sut = TrainingSession::open(&options).unwrap();
        sut.update(&rollout(1), DropCounts::default()).unwrap();
        sut.update(&rollout(2), DropCounts::default()).unwrap();
        sut.finish().unwrap();
        let settings_text = std::fs::read_to_string(options.run_dir.join(SETTINGS_FILE)).unwrap();
        let expected = Provenance::of_this_build("learner", &settings_text, settings().seed);
        let policy = PolicyFile::load(options.run_dir.join(POLICY_FILE)).unwrap();
        assert_eq!(policy.provenance.as_ref(), Some(&expected));
        assert_eq!(
            expected.settings_hash,
            shared::provenance::settings_hash(&settings_text)
        );
        let resumed = SessionOptions {
            resume: Some(options.run_dir.clone()),
            ..options.clone()
        };
        TrainingSession::open(&resumed).unwrap();
        assert_eq!(
            Provenance::read_dir_records(&options.run_dir).unwrap(),
            vec![expected.clone(), expected]
        );
    }

    #[test]
    fn a_resumed_session_continues_the_counters_of_the_run_directory() {
        let dir = tempfile::tempdir().unwrap();
        let options = options(dir.path());
        let mut first = TrainingSession::open(&options).unwrap();
        first.update(&rollout(1), DropCounts::default()).unwrap();
        first.finish().unwrap();
        let resumed = SessionOptions {
            resume: Some(options.run_dir.clone()),
            settings: None,
            ..options
        };
        let mut sut = TrainingSession::open(&resumed).unwrap();
        assert_eq!(sut.trainer().counters().policy_version, 2);
        let updated = sut.update(&rollout(2), DropCounts::default()).unwrap();
        assert_eq!((updated.row.update, updated.row.policy_version), (2, 3));
        assert_eq!(sut.session_updates(), 1);
    }

    #[test]
    fn invalid_settings_are_refused_before_the_run_directory_is_made() {
        let dir = tempfile::tempdir().unwrap();
        let options = SessionOptions {
            settings: Some(PpoSettings {
                clip_coef: -1.0,
                ..settings()
            }),
            ..options(dir.path())
        };
        let err = TrainingSession::open(&options).err().unwrap();
        assert!(matches!(err, SessionError::InvalidSettings(_)), "{err}");
        assert!(!options.run_dir.exists());
    }

    #[test]
    fn resuming_from_a_directory_without_checkpoint_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let options = SessionOptions {
            resume: Some(dir.path().to_path_buf()),
            ..options(dir.path())
        };
        let err = TrainingSession::open(&options).err().unwrap();
        assert!(matches!(err, SessionError::NoCheckpoint(_)), "{err}");
    }
}
