//! Offline training from the controller's episode logs (`learner offline`): [`OfflineTraining`]
//! opened from [`OfflineOptions`], ending in an [`OfflineSummary`] or an [`OfflineError`].
//!
//! The logs ([`logs`]) are read whole first, so a missing or foreign file fails before the run
//! directory is touched. Their messages are then replayed ([`replay`]) through the same
//! `RolloutCollector` as `learner serve`, and every full rollout goes through the same
//! [`TrainingSession::update`], so a run directory trained offline holds what `serve` writes
//! (`settings.toml`, `updates.csv`, `episodes.csv`, `policy.bin`, `checkpoints/`).
//!
//! # Off-policy data
//! Every logged episode comes from a policy older than the one being trained, so the online
//! stale-version filter (`ppo.max_policy_lag`) is not applied: every clean episode is used, as
//! if on-policy. PPO's ratio is taken against the behaviour policy's log-probability stored in
//! the log, so the clipped surrogate bounds how far each update moves from the policy that
//! played (an importance ratio, not a pretence that the data is fresh); `losses/clipfrac` and
//! `losses/approx_kl` in `updates.csv` show how far off-policy the data has become, which grows
//! with more passes over the same logs. Advantages use the current critic, as online.
//!
//! # Distilling
//! [`OfflineTraining::distill`] clones every clean warm-start demonstration in the logs at once
//! into one policy: runs fitted to many references (one warm start each) become one policy that
//! plays them all, the starting point of a policy across references.
//!
//! # Resuming
//! `resume` restores the whole training state (weights, Adam, normaliser, RNG, counters), so
//! versions and `updates.csv` continue; the logs are read from their start again.

pub mod logs;
pub mod replay;

use std::collections::{HashMap, HashSet};
use std::num::NonZeroU32;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

use thiserror::Error;

use self::logs::{LogFile, LogReadError, LogReport, read_logs};
use self::replay::{Replay, ReplayEvent, ReplayPlan};
use shared::config::WarmStartSettings;
use shared::msg::{SuccessCriterion, Transition};

use crate::bc::BcStats;
use crate::rollout::{DropCounts, is_labelled};
use crate::session::{Progress, SessionError, SessionOptions, SessionSummary, TrainingSession};

/// What [`OfflineTraining::open`] needs to know.
#[derive(Debug, Clone, PartialEq)]
pub struct OfflineOptions {
    /// The episode logs, read in this order.
    pub logs: Vec<PathBuf>,
    /// Run directory, settings and checkpoint to resume from.
    pub session: SessionOptions,
    /// How many times the logs are read through.
    pub passes: NonZeroU32,
}

/// A failure of offline training.
#[derive(Debug, Error)]
pub enum OfflineError {
    /// An episode log could not be used.
    #[error(transparent)]
    Log(#[from] LogReadError),
    /// The session could not start, write its files or checkpoint.
    #[error(transparent)]
    Session(#[from] SessionError),
    /// A distillation found nothing to clone.
    #[error(
        "the logs hold no clean warm-start demonstration that matched its reference ({missed} \
         missed it); runs of `rt-controller train` with the warm start enabled write them"
    )]
    NoDemonstrations {
        /// Clean demonstrations that did not match their reference.
        missed: usize,
    },
}

/// How an offline session ended.
#[derive(Debug, Clone, PartialEq)]
pub struct OfflineSummary {
    /// Updates, last policy version and final checkpoint.
    pub session: SessionSummary,
    /// Episodes dropped, by reason, over all passes.
    pub dropped: DropCounts,
    /// Transitions left at the end, too few for another rollout (not trained on).
    pub left_over_transitions: usize,
    /// True when a stop request ended the session before the replay did.
    pub stopped_early: bool,
}

/// How a distillation ended.
#[derive(Debug, Clone, PartialEq)]
pub struct DistillSummary {
    /// Demonstration episodes cloned, labelled ones included.
    pub demonstrations: usize,
    /// Of them, the policy's episodes labelled by the script.
    pub labelled: usize,
    /// Clean demonstrations left out: they, or for a labelled one the script that labelled it,
    /// did not match their reference.
    pub missed_demonstrations: usize,
    /// What cloning achieved.
    pub clone: BcStats,
    /// Episodes dropped, by reason.
    pub dropped: DropCounts,
    /// The policy version written and the final checkpoint.
    pub session: SessionSummary,
}

/// The logs read, the session open and the updates counted: ready to [`run`](Self::run).
pub struct OfflineTraining {
    files: Vec<LogFile>,
    session: TrainingSession,
    passes: NonZeroU32,
    plan: ReplayPlan,
}

impl OfflineTraining {
    /// Reads every log, then opens the session and counts the updates the replay will run.
    pub fn open(options: &OfflineOptions) -> Result<Self, OfflineError> {
        let files = read_logs(&options.logs)?;
        let session = TrainingSession::open(&options.session)?;
        let trainer = session.trainer();
        let plan = ReplayPlan::of(
            &files,
            options.passes,
            trainer.obs_dim(),
            trainer.settings().n_steps,
        );
        Ok(Self {
            files,
            session,
            passes: options.passes,
            plan,
        })
    }

    /// What was read from each log.
    pub fn reports(&self) -> impl Iterator<Item = &LogReport> {
        self.files.iter().map(|f| &f.report)
    }

    /// What the replay will yield: updates, summaries, dropped episodes.
    pub fn plan(&self) -> &ReplayPlan {
        &self.plan
    }

    /// Observation length of the model being trained.
    pub fn obs_dim(&self) -> usize {
        self.session.trainer().obs_dim()
    }

    /// Writes the current policy, replays the logs into updates (calling `on_update` after each)
    /// and saves the final checkpoint; a set `stop` ends it before the next update.
    pub fn run(
        mut self,
        stop: &AtomicBool,
        on_update: &mut dyn FnMut(&Progress),
    ) -> Result<OfflineSummary, OfflineError> {
        self.session.save_policy()?;
        let trainer = self.session.trainer();
        let mut replay = Replay::new(
            &self.files,
            self.passes,
            trainer.obs_dim(),
            trainer.settings().n_steps,
        );
        let mut stopped_early = false;
        while let Some(event) = replay.next() {
            match event {
                ReplayEvent::Summary(summary) => self.session.record_episode(summary)?,
                ReplayEvent::Rollout(rollout) => {
                    if stop.load(Ordering::Relaxed) {
                        stopped_early = true;
                        break;
                    }
                    let updated = self.session.update(&rollout, replay.dropped())?;
                    on_update(&Progress {
                        row: updated.row,
                        session_updates: self.session.session_updates(),
                        episodes_received: replay.episodes_seen(),
                    });
                }
            }
        }
        Ok(OfflineSummary {
            dropped: replay.dropped(),
            left_over_transitions: if stopped_early {
                0
            } else {
                replay.pending_transitions()
            },
            stopped_early,
            session: self.session.finish()?,
        })
    }
}

impl OfflineTraining {
    /// Reads the logs once and clones together every clean warm-start demonstration that
    /// matched its reference by `criterion` into the policy, by `warm`'s cloning settings
    /// ([`TrainingSession::clone_demonstrations`]), writing `policy.bin`, `episodes.csv` and a
    /// checkpoint; no PPO update runs. A demonstration of a script that missed its reference
    /// (a calibration that ran out of probes) would teach the policy a wrong tap for what its
    /// observation shows, so it is left out and counted. A labelled episode is judged by its
    /// script, not by what the policy played ([`split_by_match`]).
    pub fn distill(
        self,
        warm: &WarmStartSettings,
        criterion: &SuccessCriterion,
        references: Option<&str>,
    ) -> Result<DistillSummary, OfflineError> {
        let Self {
            files, mut session, ..
        } = self;
        let trainer = session.trainer();
        let mut replay = Replay::new(
            &files,
            NonZeroU32::MIN,
            trainer.obs_dim(),
            trainer.settings().n_steps,
        );
        let mut matched = HashSet::new();
        for event in replay.by_ref() {
            if let ReplayEvent::Summary(summary) = event {
                session.record_episode(summary)?;
                if summary.judge(criterion).success {
                    matched.insert((summary.run_id, summary.episode));
                }
            }
        }
        let (demos, missed) = split_by_match(replay.take_demonstrations(), &matched);
        let labelled = demos.iter().filter(|demo| is_labelled(demo)).count();
        if demos.is_empty() {
            return Err(OfflineError::NoDemonstrations {
                missed: missed.len(),
            });
        }
        let runs = demos
            .iter()
            .filter_map(|demo| demo.first().map(|t| t.run_id))
            .collect::<HashSet<_>>()
            .len();
        let cloned = format!("the warm-start demonstrations of {runs} runs, distilled");
        session.set_trained_on(match references {
            Some(references) => format!("{references}; {cloned}"),
            None => cloned,
        });
        let (clone, _) = session.clone_demonstrations(&demos, warm)?;
        Ok(DistillSummary {
            demonstrations: demos.len(),
            labelled,
            missed_demonstrations: missed.len(),
            clone,
            dropped: replay.dropped(),
            session: session.finish()?,
        })
    }
}

/// Splits `demos` (in the order played) into those to clone and those left out. One the
/// script played is kept when it matched its reference (`matched` holds the `(run_id,
/// episode)` of those that did). A labelled one is kept when the next demonstration its run's
/// script played did: the controller plays a warm start's labelled episodes just before its
/// demonstrations, so that is the script that labelled it, and what the policy itself played
/// does not matter.
fn split_by_match(
    demos: Vec<Vec<Transition>>,
    matched: &HashSet<(u64, u32)>,
) -> (Vec<Vec<Transition>>, Vec<Vec<Transition>>) {
    let mut next_script_matched: HashMap<u64, bool> = HashMap::new();
    let mut keep = vec![false; demos.len()];
    for (index, demo) in demos.iter().enumerate().rev() {
        let Some(first) = demo.first() else {
            continue;
        };
        keep[index] = if is_labelled(demo) {
            next_script_matched
                .get(&first.run_id)
                .copied()
                .unwrap_or(false)
        } else {
            let script_matched = matched.contains(&(first.run_id, first.episode));
            next_script_matched.insert(first.run_id, script_matched);
            script_matched
        };
    }
    let (kept, missed): (Vec<_>, Vec<_>) = demos.into_iter().zip(keep).partition(|(_, k)| *k);
    (
        kept.into_iter().map(|(demo, _)| demo).collect(),
        missed.into_iter().map(|(demo, _)| demo).collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::session::tests::settings;
    use crate::session::{EPISODES_FILE, POLICY_FILE, UPDATES_FILE};
    use crate::synthetic::TargetTask;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use shared::episode_log::EpisodeLogWriter;
    use shared::msg::{EpisodeFlags, EpisodeSummary};
    use shared::policy::PolicyFile;
    use std::path::Path;

    const OBS_DIM: usize = 6;

    /// `dir/episodes.log` of `episodes` synthetic 50-step episodes played by version 0; those
    /// listed in `flagged` carry a dropout flag.
    fn write_log(dir: &Path, episodes: u32, flagged: &[u32]) -> PathBuf {
        let path = dir.join("episodes.log");
        let task = TargetTask {
            target: 0.5,
            n_steps: 50,
            obs_dim: OBS_DIM,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut writer = EpisodeLogWriter::create(&path).unwrap();
        for e in 0..episodes {
            let mut steps = task.play(e, 0, &mut |_| 0.0, 0.0, &mut rng);
            let mut summary = EpisodeSummary {
                episode: e,
                n_steps: 50,
                episode_return: steps.iter().map(|t| t.reward).sum(),
                ..EpisodeSummary::default()
            };
            if flagged.contains(&e) {
                let dropout = EpisodeFlags::AUDIO_DROPOUT.0;
                steps.iter_mut().for_each(|t| t.flags = dropout);
                summary.flags = dropout;
            }
            writer.append_episode(&steps, &summary).unwrap();
        }
        path
    }

    /// `dir/episodes.log` of `episodes` clean demonstrations of the target action 0.3, after
    /// one probe, by the controller run `run_id`; those listed in `missed` missed their
    /// reference by 9 dB.
    fn write_demonstrations(dir: &Path, run_id: u64, episodes: u32, missed: &[u32]) -> PathBuf {
        std::fs::create_dir_all(dir).unwrap();
        let path = dir.join("episodes.log");
        let task = TargetTask {
            target: 0.3,
            n_steps: 50,
            obs_dim: OBS_DIM,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut writer = EpisodeLogWriter::create(&path).unwrap();
        for e in 0..=episodes {
            let flags = if e == 0 {
                EpisodeFlags::SCRIPTED
            } else {
                EpisodeFlags::CLEAN_DEMONSTRATION
            };
            let mut steps = task.play(e, 1, &mut |_| 0.3, -4.0, &mut rng);
            steps.iter_mut().for_each(|t| {
                t.flags = flags.0;
                t.run_id = run_id;
            });
            let summary = EpisodeSummary {
                episode: e,
                n_steps: 50,
                run_id,
                flags: flags.0,
                peak_error_db: if missed.contains(&e) { 9.0 } else { 0.5 },
                ..EpisodeSummary::default()
            };
            writer.append_episode(&steps, &summary).unwrap();
        }
        path
    }

    #[test]
    fn distilling_clones_every_log_s_matched_demonstrations_together_and_no_probe() {
        let dir = tempfile::tempdir().unwrap();
        let a = write_demonstrations(&dir.path().join("a"), 7, 3, &[2]);
        let b = write_demonstrations(&dir.path().join("b"), 8, 2, &[]);
        let options = options(dir.path(), vec![a, b], 1);
        let warm = WarmStartSettings {
            bc_epochs: 30,
            ..WarmStartSettings::default()
        };
        let summary = OfflineTraining::open(&options)
            .unwrap()
            .distill(&warm, &SuccessCriterion::SOUNDTAP, Some("two test taps"))
            .unwrap();
        assert_eq!(summary.demonstrations, 4);
        assert_eq!(summary.missed_demonstrations, 1);
        assert_eq!(summary.clone.transitions, 4 * 50);
        assert_eq!(summary.session.session_updates, 0);
        let policy = PolicyFile::load(options.session.run_dir.join(POLICY_FILE)).unwrap();
        assert_eq!(policy.weights_version, summary.session.policy_version);
        assert!(summary.session.policy_version > 1);
        assert_eq!(
            policy.trained_on.as_deref(),
            Some("two test taps; the warm-start demonstrations of 2 runs, distilled")
        );
        let episodes =
            std::fs::read_to_string(options.session.run_dir.join(EPISODES_FILE)).unwrap();
        assert_eq!(episodes.lines().count(), 1 + 4 + 3);
    }

    /// A one-step demonstration of episode `episode` of run `run_id`, labelled or played by
    /// the script.
    fn demo(run_id: u64, episode: u32, labelled: bool) -> Vec<Transition> {
        let flags = if labelled {
            EpisodeFlags::LABELLED_DEMONSTRATION
        } else {
            EpisodeFlags::CLEAN_DEMONSTRATION
        };
        vec![Transition {
            run_id,
            episode,
            flags: flags.0,
            ..Transition::default()
        }]
    }

    #[test]
    fn a_labelled_episode_is_judged_by_the_next_demonstration_of_its_run_s_script() {
        let demos = vec![
            demo(1, 1, true),
            demo(2, 1, true),
            demo(1, 2, true),
            demo(1, 3, false),
            demo(2, 2, false),
            demo(1, 9, true),
            demo(1, 10, false),
            demo(3, 1, true),
        ];
        let matched = HashSet::from([(1, 3)]);
        let (kept, missed) = split_by_match(demos, &matched);
        let ids = |demos: &[Vec<Transition>]| {
            demos
                .iter()
                .map(|d| (d[0].run_id, d[0].episode))
                .collect::<Vec<_>>()
        };
        assert_eq!(ids(&kept), [(1, 1), (1, 2), (1, 3)]);
        assert_eq!(ids(&missed), [(2, 1), (2, 2), (1, 9), (1, 10), (3, 1)]);
    }

    #[test]
    fn distilling_logs_without_a_matched_demonstration_says_so() {
        let dir = tempfile::tempdir().unwrap();
        let log = write_demonstrations(&dir.path().join("a"), 7, 2, &[1, 2]);
        let options = options(dir.path(), vec![log], 1);
        let err = OfflineTraining::open(&options)
            .unwrap()
            .distill(
                &WarmStartSettings::default(),
                &SuccessCriterion::SOUNDTAP,
                None,
            )
            .unwrap_err();
        assert!(
            matches!(err, OfflineError::NoDemonstrations { missed: 2 }),
            "{err}"
        );
        assert!(err.to_string().contains("2 missed"), "{err}");
    }

    fn options(dir: &Path, logs: Vec<PathBuf>, passes: u32) -> OfflineOptions {
        OfflineOptions {
            logs,
            session: SessionOptions {
                run_dir: dir.join("run"),
                settings: Some(settings()),
                resume: None,
                obs_dim: OBS_DIM,
                criterion: shared::msg::SuccessCriterion::SOUNDTAP,
            },
            passes: NonZeroU32::new(passes).unwrap(),
        }
    }

    fn run(options: &OfflineOptions) -> (OfflineSummary, Vec<Progress>) {
        let mut progress = Vec::new();
        let sut = OfflineTraining::open(options).unwrap();
        let summary = sut
            .run(&AtomicBool::new(false), &mut |p| progress.push(*p))
            .unwrap();
        (summary, progress)
    }

    #[test]
    fn a_log_is_trained_on_as_planned_and_flagged_episodes_are_excluded() {
        let dir = tempfile::tempdir().unwrap();
        let log = write_log(dir.path(), 9, &[4]);
        let options = options(dir.path(), vec![log], 1);
        let sut = OfflineTraining::open(&options).unwrap();
        let plan = *sut.plan();
        assert_eq!(plan.updates, 4);
        assert_eq!(plan.dropped.flagged, 1);
        let mut progress = Vec::new();
        let summary = sut
            .run(&AtomicBool::new(false), &mut |p| progress.push(*p))
            .unwrap();
        assert_eq!(summary.session.session_updates, plan.updates);
        assert_eq!(summary.session.policy_version, 5);
        assert_eq!(summary.dropped.flagged, 1);
        assert_eq!(summary.left_over_transitions, 0);
        assert!(!summary.stopped_early);
        let versions: Vec<u64> = progress.iter().map(|p| p.row.policy_version).collect();
        assert_eq!(versions, vec![2, 3, 4, 5]);
        assert_eq!(progress[3].row.dropped.flagged, 1);
        assert!(progress.iter().all(|p| p.row.stats.n_transitions == 100));

        let run_dir = &options.session.run_dir;
        let policy = PolicyFile::load(run_dir.join(POLICY_FILE)).unwrap();
        assert_eq!(policy.weights_version, 5);
        let updates = std::fs::read_to_string(run_dir.join(UPDATES_FILE)).unwrap();
        assert_eq!(updates.lines().count(), 1 + 4);
        let episodes = std::fs::read_to_string(run_dir.join(EPISODES_FILE)).unwrap();
        assert_eq!(episodes.lines().count(), 1 + 9);
        assert!(summary.session.checkpoint.join("manifest.json").is_file());
    }

    #[test]
    fn more_passes_run_more_updates_over_the_same_episodes() {
        let dir = tempfile::tempdir().unwrap();
        let log = write_log(dir.path(), 3, &[]);
        let (summary, _) = run(&options(dir.path(), vec![log], 4));
        // 12 episodes of 50 steps in rollouts of 100.
        assert_eq!(summary.session.session_updates, 6);
        let run_dir = dir.path().join("run");
        let episodes = std::fs::read_to_string(run_dir.join(EPISODES_FILE)).unwrap();
        assert_eq!(episodes.lines().count(), 1 + 3);
    }

    #[test]
    fn a_resumed_session_continues_the_versions() {
        let dir = tempfile::tempdir().unwrap();
        let log = write_log(dir.path(), 4, &[]);
        let first = options(dir.path(), vec![log], 1);
        let (done, _) = run(&first);
        assert_eq!(done.session.policy_version, 3);
        let resumed = OfflineOptions {
            session: SessionOptions {
                resume: Some(first.session.run_dir.clone()),
                settings: None,
                ..first.session.clone()
            },
            ..first.clone()
        };
        let (summary, progress) = run(&resumed);
        assert_eq!(
            (
                summary.session.session_updates,
                summary.session.policy_version
            ),
            (2, 5)
        );
        assert_eq!(progress[0].row.update, 3);
        let updates = std::fs::read_to_string(first.session.run_dir.join(UPDATES_FILE)).unwrap();
        assert_eq!(updates.lines().count(), 1 + 4);
    }

    #[test]
    fn a_stop_request_ends_the_session_with_a_checkpoint_before_any_update() {
        let dir = tempfile::tempdir().unwrap();
        let log = write_log(dir.path(), 4, &[]);
        let options = options(dir.path(), vec![log], 1);
        let sut = OfflineTraining::open(&options).unwrap();
        let summary = sut.run(&AtomicBool::new(true), &mut |_| {}).unwrap();
        assert!(summary.stopped_early);
        assert_eq!(
            (
                summary.session.session_updates,
                summary.session.policy_version
            ),
            (0, 1)
        );
        assert!(summary.session.checkpoint.join("manifest.json").is_file());
    }

    #[test]
    fn a_missing_log_fails_before_the_run_directory_is_made() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("missing.log");
        let options = options(dir.path(), vec![missing.clone()], 1);
        let err = OfflineTraining::open(&options).err().unwrap();
        assert!(matches!(err, OfflineError::Log(_)), "{err}");
        assert!(err.to_string().contains(&missing.display().to_string()));
        assert!(!options.session.run_dir.exists());
    }
}
