//! The numbers the report takes from a run's CSVs: [`EpisodeMetrics`] (`episodes.csv`) and
//! [`UpdateMetrics`] (`updates.csv`), where each PPO update falls among the episodes
//! ([`update_markers`]) and the wall time ([`session_wall_time_s`], [`monotonic_span_s`]).

use std::path::Path;

use shared::msg::EpisodeFlags;

use super::ReportError;
use super::csv_table::CsvTable;

/// The flag bits of a warm-start episode (`SCRIPTED | DEMONSTRATION | LABELLED`): who played
/// it, not a fault.
const SCRIPT_FLAGS: u64 = (EpisodeFlags::CLEAN_DEMONSTRATION.0 | EpisodeFlags::LABELLED.0) as u64;
/// `SCRIPTED | LABELLED`: the warm start's script played the episode, or labelled what the
/// policy played.
const SCRIPTED_FLAG: u64 = (EpisodeFlags::SCRIPTED.0 | EpisodeFlags::LABELLED.0) as u64;

/// What the report reads from `episodes.csv`, one entry per row in file order.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeMetrics {
    /// Episode returns (the `return` column).
    pub returns: Vec<f64>,
    /// True for the warm start's probes, demonstrations and labelled episodes (the `played_by`
    /// column, or the `SCRIPTED` and `LABELLED` flags in files without it): the script played
    /// them, or labelled them for cloning.
    pub scripted: Vec<bool>,
    /// Whether each episode matched its reference (`success`), if recorded.
    pub success: Option<Vec<bool>>,
    /// Policy version that played each episode (`policy_version`).
    pub policy_versions: Option<Vec<u64>>,
    /// Controller-clock start of each episode (`t_start_ns`, ns).
    pub start_ns: Option<Vec<u64>>,
    /// Episodes with a fault flag (corrupted, as the controller saw them); the warm start's
    /// own flags are no fault.
    pub flagged: Option<usize>,
}

impl EpisodeMetrics {
    /// Reads `episodes.csv`; it needs a `return` column and at least one row.
    pub fn read(path: &Path) -> Result<Self, ReportError> {
        let table = CsvTable::read(path)?;
        if table.is_empty() {
            return Err(ReportError::NoEpisodes(path.to_path_buf()));
        }
        let returns: Vec<f64> = table.column("return")?.ok_or_else(|| ReportError::Csv {
            path: path.to_path_buf(),
            line: 1,
            reason: "no `return` column".to_owned(),
        })?;
        let flags = table.column::<u64>("flags")?;
        let scripted = match (table.column::<String>("played_by")?, &flags) {
            (Some(played_by), _) => played_by.iter().map(|p| p != "policy").collect(),
            (None, Some(flags)) => flags.iter().map(|f| f & SCRIPTED_FLAG != 0).collect(),
            (None, None) => vec![false; returns.len()],
        };
        Ok(Self {
            returns,
            scripted,
            success: table
                .column::<u8>("success")?
                .map(|cells| cells.iter().map(|&c| c != 0).collect()),
            policy_versions: table.column("policy_version")?,
            start_ns: table.column("t_start_ns")?,
            flagged: flags.map(|flags| flags.iter().filter(|&&f| f & !SCRIPT_FLAGS != 0).count()),
        })
    }

    /// The policy's episodes: `(episode number from 1, return)`.
    pub fn policy_returns(&self) -> Vec<(f64, f64)> {
        self.of_policy(true)
    }

    /// The warm start's episodes: `(episode number from 1, return)`.
    pub fn scripted_returns(&self) -> Vec<(f64, f64)> {
        self.of_policy(false)
    }

    fn of_policy(&self, policy: bool) -> Vec<(f64, f64)> {
        self.returns
            .iter()
            .zip(&self.scripted)
            .enumerate()
            .filter(|(_, (_, scripted))| **scripted != policy)
            .map(|(i, (r, _))| (i as f64 + 1.0, *r))
            .collect()
    }

    /// Whether each of the policy's episodes matched the reference, in order, if recorded.
    pub fn policy_success(&self) -> Option<Vec<bool>> {
        let success = self.success.as_ref()?;
        Some(
            success
                .iter()
                .zip(&self.scripted)
                .filter(|(_, scripted)| !**scripted)
                .map(|(s, _)| *s)
                .collect(),
        )
    }
}

/// What the report reads from `updates.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct UpdateMetrics {
    /// Number of rows: PPO updates logged.
    pub count: usize,
    /// Policy version each update produced (`policy_version`).
    pub policy_versions: Option<Vec<u64>>,
    /// Transitions trained on by the last update (`global_step`).
    pub last_global_step: Option<u64>,
    /// Seconds since its learner session started, per update (`time/wall_s`).
    pub wall_s: Option<Vec<f64>>,
}

impl UpdateMetrics {
    /// Reads `updates.csv` (it may hold no row yet).
    pub fn read(path: &Path) -> Result<Self, ReportError> {
        let table = CsvTable::read(path)?;
        Ok(Self {
            count: table.len(),
            policy_versions: table.column("policy_version")?,
            last_global_step: table
                .column::<u64>("global_step")?
                .and_then(|steps| steps.last().copied()),
            wall_s: table.column("time/wall_s")?,
        })
    }
}

/// Where each update falls on the learning curve's episode axis (episodes numbered from 1):
/// the update that produced version `v` lies after the episodes played by older versions,
/// at `count(version < v) + 0.5`.
pub fn update_markers(episode_versions: &[u64], update_versions: &[u64]) -> Vec<f64> {
    update_versions
        .iter()
        .map(|&v| episode_versions.iter().filter(|&&e| e < v).count() as f64 + 0.5)
        .collect()
}

/// The learner's wall time over all its sessions (s): `time/wall_s` restarts at zero when a run
/// is resumed, so each session contributes its last value.
pub fn session_wall_time_s(wall_s: &[f64]) -> f64 {
    let mut total_s = 0.0;
    let mut previous: Option<f64> = None;
    for &w in wall_s {
        if let Some(p) = previous.filter(|&p| w < p) {
            total_s += p;
        }
        previous = Some(w);
    }
    total_s + previous.unwrap_or(0.0)
}

/// Time from the first to the last episode start (s), summed over runs of increasing
/// timestamps (a clock that restarted begins a new run).
pub fn monotonic_span_s(t_ns: &[u64]) -> f64 {
    let mut span_ns = 0u64;
    for pair in t_ns.windows(2) {
        if let [a, b] = pair
            && b >= a
        {
            span_ns += b - a;
        }
    }
    span_ns as f64 * 1e-9
}

#[cfg(test)]
mod tests {
    use super::super::fixture::{EPISODES, EPISODES_PER_UPDATE, write_csvs};
    use super::*;

    #[test]
    fn the_learners_own_csvs_are_read() {
        let dir = tempfile::tempdir().unwrap();
        write_csvs(dir.path());
        let episodes = EpisodeMetrics::read(&dir.path().join("episodes.csv")).unwrap();
        assert_eq!(episodes.returns.len(), EPISODES as usize);
        assert!((episodes.returns[0] - -36.0).abs() < 1e-4);
        assert_eq!(episodes.policy_versions.as_ref().unwrap()[10], 1);
        assert_eq!(episodes.flagged, Some(1));
        assert_eq!(episodes.scripted_returns().len(), 3);
        assert_eq!(episodes.policy_returns().len(), EPISODES as usize - 3);
        assert_eq!(episodes.policy_returns()[0].0, 4.0);
        let success = episodes.policy_success().unwrap();
        assert_eq!(success.len(), EPISODES as usize - 3);
        assert!(success[success.len() - 1]);
        let updates = UpdateMetrics::read(&dir.path().join("updates.csv")).unwrap();
        assert_eq!(updates.count, (EPISODES / EPISODES_PER_UPDATE - 1) as usize);
        assert_eq!(updates.policy_versions.unwrap(), [1, 2, 3, 4, 5]);
        assert_eq!(updates.last_global_step, Some(2500));
        assert_eq!(updates.wall_s.unwrap().last(), Some(&75.0));
    }

    #[test]
    fn an_older_file_tells_the_scripts_episodes_by_their_flag() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("episodes.csv");
        std::fs::write(&path, "return,flags\n1,64\n2,192\n3,0\n4,1\n").unwrap();
        let sut = EpisodeMetrics::read(&path).unwrap();
        assert_eq!(sut.scripted, [true, true, false, false]);
        assert_eq!(sut.flagged, Some(1));
        assert_eq!(sut.success, None);
        assert_eq!(sut.policy_returns(), [(3.0, 3.0), (4.0, 4.0)]);
    }

    #[test]
    fn episodes_csv_without_a_return_column_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("episodes.csv");
        std::fs::write(&path, "episode\n1\n").unwrap();
        let err = EpisodeMetrics::read(&path).unwrap_err();
        assert!(err.to_string().contains("no `return` column"), "{err}");
    }

    #[test]
    fn updates_fall_after_the_episodes_of_older_versions() {
        let episodes = [0, 0, 0, 1, 1, 0, 2];
        // Version 1 follows the three version-0 episodes and the late one that still ran on v0.
        assert_eq!(update_markers(&episodes, &[1, 2, 3]), [4.5, 6.5, 7.5]);
        assert!(update_markers(&episodes, &[]).is_empty());
    }

    #[test]
    fn wall_time_adds_up_resumed_sessions() {
        assert_eq!(session_wall_time_s(&[10.0, 20.0, 30.0]), 30.0);
        assert_eq!(session_wall_time_s(&[10.0, 30.0, 5.0, 12.0]), 42.0);
        assert_eq!(session_wall_time_s(&[]), 0.0);
    }

    #[test]
    fn episode_span_skips_clock_restarts() {
        let t_ns = [1_000_000_000, 3_000_000_000, 500_000_000, 1_500_000_000];
        assert!((monotonic_span_s(&t_ns) - 3.0).abs() < 1e-12);
        assert_eq!(monotonic_span_s(&[7]), 0.0);
    }
}
