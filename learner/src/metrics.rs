//! Per-update and per-episode CSV files of a run: [`UpdateLog`] (`updates.csv`, CleanRL's metric
//! names) and [`EpisodeLog`] (`episodes.csv`, from the controller's `EpisodeSummary`).
//!
//! Both files are appended to, so a resumed run continues them; the header is written only when a
//! file is new. Every row is flushed at once, so a crash loses nothing already logged. Each
//! update is also logged through `tracing`.

use std::fs::{File, OpenOptions};
use std::path::Path;

use shared::msg::{EpisodeFlags, EpisodeSummary, SuccessCriterion};

use crate::ppo::UpdateStats;
use crate::rollout::DropCounts;

/// Columns of `updates.csv`, in order.
pub const UPDATE_COLUMNS: [&str; 21] = [
    "update",
    "policy_version",
    "global_step",
    "losses/policy_loss",
    "losses/value_loss",
    "losses/entropy",
    "losses/old_approx_kl",
    "losses/approx_kl",
    "losses/clipfrac",
    "losses/explained_variance",
    "losses/grad_norm",
    "charts/learning_rate",
    "charts/episodic_return",
    "rollout/episodes",
    "rollout/transitions",
    "rollout/epochs",
    "dropped/stale",
    "dropped/flagged",
    "dropped/incomplete",
    "dropped/malformed",
    "time/wall_s",
];

/// Columns of `episodes.csv`, in order.
pub const EPISODE_COLUMNS: [&str; 20] = [
    "run_id",
    "episode",
    "policy_version",
    "t_start_ns",
    "n_steps",
    "return",
    "reward_amp",
    "reward_onset",
    "reward_timing",
    "reward_hit",
    "beat_count",
    "reference_beat_count",
    "onset_error_ms",
    "peak_error_db",
    "dtw_norm",
    "flags",
    "attack_error_ms",
    "rig_seed",
    "played_by",
    "success",
];

/// Who played an episode, as `episodes.csv` names it: `policy`, `probe` (the warm start's
/// calibration), `demonstration` (the warm start's script, for cloning) or `labelled` (the
/// policy, each step labelled with the script's target, for cloning).
pub fn played_by(flags: EpisodeFlags) -> &'static str {
    if flags.contains(EpisodeFlags::LABELLED) {
        "labelled"
    } else if flags.contains(EpisodeFlags::DEMONSTRATION) {
        "demonstration"
    } else if flags.contains(EpisodeFlags::SCRIPTED) {
        "probe"
    } else {
        "policy"
    }
}

/// One row of `updates.csv`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateRow {
    /// Updates done, including this one.
    pub update: u64,
    /// Version of the weights this update produced.
    pub policy_version: u64,
    /// Transitions trained on so far.
    pub global_step: u64,
    /// What the update measured.
    pub stats: UpdateStats,
    /// Episodes dropped so far, by reason (cumulative).
    pub dropped: DropCounts,
    /// Seconds since the learner started.
    pub wall_s: f64,
}

/// A CSV writer appending to `path`; writes `header` first when the file is new or empty.
fn open_with_header(path: &Path, header: &[&str]) -> std::io::Result<csv::Writer<File>> {
    let is_new = std::fs::metadata(path)
        .map(|m| m.len() == 0)
        .unwrap_or(true);
    let file = OpenOptions::new().create(true).append(true).open(path)?;
    let mut writer = csv::WriterBuilder::new()
        .has_headers(false)
        .from_writer(file);
    if is_new {
        writer.write_record(header)?;
        writer.flush()?;
    }
    Ok(writer)
}

/// The cells of one `updates.csv` row, in [`UPDATE_COLUMNS`] order.
#[derive(serde::Serialize)]
struct UpdateCells {
    update: u64,
    policy_version: u64,
    global_step: u64,
    policy_loss: f32,
    value_loss: f32,
    entropy: f32,
    old_approx_kl: f32,
    approx_kl: f32,
    clipfrac: f32,
    explained_variance: f32,
    grad_norm: f32,
    learning_rate: f32,
    episodic_return: f32,
    episodes: usize,
    transitions: usize,
    epochs: usize,
    dropped_stale: u64,
    dropped_flagged: u64,
    dropped_incomplete: u64,
    dropped_malformed: u64,
    wall_s: f64,
}

impl From<&UpdateRow> for UpdateCells {
    fn from(row: &UpdateRow) -> Self {
        let s = &row.stats;
        let d = &row.dropped;
        Self {
            update: row.update,
            policy_version: row.policy_version,
            global_step: row.global_step,
            policy_loss: s.policy_loss,
            value_loss: s.value_loss,
            entropy: s.entropy,
            old_approx_kl: s.old_approx_kl,
            approx_kl: s.approx_kl,
            clipfrac: s.clipfrac,
            explained_variance: s.explained_variance,
            grad_norm: s.grad_norm,
            learning_rate: s.learning_rate,
            episodic_return: s.mean_episode_return,
            episodes: s.n_episodes,
            transitions: s.n_transitions,
            epochs: s.epochs,
            dropped_stale: d.stale,
            dropped_flagged: d.flagged,
            dropped_incomplete: d.incomplete,
            dropped_malformed: d.malformed,
            // Milliseconds are plenty for a wall time.
            wall_s: (row.wall_s * 1000.0).round() / 1000.0,
        }
    }
}

/// Appends rows to `updates.csv`.
pub struct UpdateLog {
    writer: csv::Writer<File>,
}

impl UpdateLog {
    /// Opens (or creates) the file at `path`.
    pub fn open(path: &Path) -> std::io::Result<Self> {
        Ok(Self {
            writer: open_with_header(path, &UPDATE_COLUMNS)?,
        })
    }

    /// Appends one row and logs it.
    pub fn append(&mut self, row: &UpdateRow) -> std::io::Result<()> {
        let s = &row.stats;
        let d = &row.dropped;
        tracing::info!(
            update = row.update,
            policy_version = row.policy_version,
            policy_loss = s.policy_loss,
            value_loss = s.value_loss,
            entropy = s.entropy,
            approx_kl = s.approx_kl,
            clipfrac = s.clipfrac,
            explained_variance = s.explained_variance,
            grad_norm = s.grad_norm,
            episodic_return = s.mean_episode_return,
            dropped_stale = d.stale,
            dropped_flagged = d.flagged,
            "ppo update"
        );
        self.writer.serialize(UpdateCells::from(row))?;
        self.writer.flush()
    }
}

/// The cells of one `episodes.csv` row, in [`EPISODE_COLUMNS`] order.
#[derive(serde::Serialize)]
struct EpisodeCells {
    run_id: u64,
    episode: u32,
    policy_version: u64,
    t_start_ns: u64,
    n_steps: u32,
    episode_return: f32,
    reward_amp: f32,
    reward_onset: f32,
    reward_timing: f32,
    reward_hit: f32,
    beat_count: u32,
    reference_beat_count: u32,
    onset_error_ms: f32,
    peak_error_db: f32,
    dtw_norm: f32,
    flags: u32,
    attack_error_ms: f32,
    /// Empty when the rig was not simulated.
    rig_seed: Option<u64>,
    played_by: &'static str,
    success: u8,
}

/// Appends rows to `episodes.csv`.
pub struct EpisodeLog {
    writer: csv::Writer<File>,
    criterion: SuccessCriterion,
}

impl EpisodeLog {
    /// Opens (or creates) the file at `path`; episodes are judged by `criterion`.
    pub fn open(path: &Path, criterion: SuccessCriterion) -> std::io::Result<Self> {
        Ok(Self {
            writer: open_with_header(path, &EPISODE_COLUMNS)?,
            criterion,
        })
    }

    /// Appends the row of one episode summary.
    pub fn append(&mut self, e: &EpisodeSummary) -> std::io::Result<()> {
        self.writer.serialize(EpisodeCells {
            run_id: e.run_id,
            episode: e.episode,
            policy_version: e.policy_version,
            t_start_ns: e.t_start_ns,
            n_steps: e.n_steps,
            episode_return: e.episode_return,
            reward_amp: e.reward_amp,
            reward_onset: e.reward_onset,
            reward_timing: e.reward_timing,
            reward_hit: e.reward_hit,
            beat_count: e.beat_count,
            reference_beat_count: e.reference_beat_count,
            onset_error_ms: e.onset_error_ms,
            peak_error_db: e.peak_error_db,
            dtw_norm: e.dtw_norm,
            flags: e.flags,
            attack_error_ms: e.attack_error_ms,
            rig_seed: e.simulated_rig_seed(),
            played_by: played_by(EpisodeFlags(e.flags)),
            success: u8::from(e.judge(&self.criterion).success),
        })?;
        self.writer.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(update: u64) -> UpdateRow {
        UpdateRow {
            update,
            policy_version: update + 1,
            global_step: 2000 * update,
            stats: UpdateStats {
                policy_loss: -0.01,
                approx_kl: 0.002,
                ..UpdateStats::default()
            },
            dropped: DropCounts {
                stale: 3,
                flagged: 1,
                ..DropCounts::default()
            },
            wall_s: 1.5,
        }
    }

    #[test]
    fn update_csv_has_cleanrl_columns_and_one_line_per_update() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("updates.csv");
        let mut sut = UpdateLog::open(&path).unwrap();
        sut.append(&row(1)).unwrap();
        sut.append(&row(2)).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3);
        let header: Vec<&str> = lines[0].split(',').collect();
        for name in [
            "losses/policy_loss",
            "losses/value_loss",
            "losses/entropy",
            "losses/approx_kl",
            "losses/clipfrac",
            "losses/explained_variance",
            "charts/learning_rate",
        ] {
            assert!(header.contains(&name), "{name} missing from {header:?}");
        }
        let cells: Vec<&str> = lines[2].split(',').collect();
        assert_eq!(cells.len(), UPDATE_COLUMNS.len());
        assert_eq!(cells[0], "2");
        assert_eq!(cells[7], "0.002");
        assert_eq!(cells[16], "3");
    }

    #[test]
    fn reopening_appends_without_a_second_header() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("updates.csv");
        UpdateLog::open(&path).unwrap().append(&row(1)).unwrap();
        UpdateLog::open(&path).unwrap().append(&row(2)).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.lines().filter(|l| l.starts_with("update,")).count(), 1);
        assert_eq!(text.lines().count(), 3);
    }

    #[test]
    fn episode_csv_writes_every_summary_field() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("episodes.csv");
        let mut sut = EpisodeLog::open(&path, SuccessCriterion::SOUNDTAP).unwrap();
        sut.append(&EpisodeSummary {
            episode: 4,
            episode_return: 12.5,
            beat_count: 2,
            flags: 1,
            attack_error_ms: 1.5,
            rig_seed: 3,
            ..EpisodeSummary::default()
        })
        .unwrap();
        sut.append(&EpisodeSummary {
            beat_count: 1,
            reference_beat_count: 1,
            flags: EpisodeFlags::SCRIPTED.0,
            rig_seed: shared::msg::NO_RIG_SEED,
            ..EpisodeSummary::default()
        })
        .unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let cells: Vec<&str> = text.lines().nth(1).unwrap().split(',').collect();
        assert_eq!(cells.len(), EPISODE_COLUMNS.len());
        assert_eq!(
            (cells[1], cells[5], cells[10], cells[15]),
            ("4", "12.5", "2", "1")
        );
        assert_eq!(
            (cells[16], cells[17], cells[18], cells[19]),
            ("1.5", "3", "policy", "0")
        );
        let probe: Vec<&str> = text.lines().nth(2).unwrap().split(',').collect();
        assert_eq!(
            (probe[17], probe[18], probe[19]),
            ("", "probe", "1"),
            "{probe:?}"
        );
    }

    #[test]
    fn played_by_names_the_policy_the_probe_the_demonstration_and_the_labelled_episode() {
        let names = [
            EpisodeFlags::CLEAN,
            EpisodeFlags::SCRIPTED,
            EpisodeFlags::CLEAN_DEMONSTRATION,
            EpisodeFlags::LABELLED_DEMONSTRATION,
            EpisodeFlags::LABELLED_DEMONSTRATION.with(EpisodeFlags::AUDIO_GAP),
        ]
        .map(played_by);
        assert_eq!(
            names,
            ["policy", "probe", "demonstration", "labelled", "labelled"]
        );
    }
}
