//! The held-out checks in the report: [`HeldOutChecks::read`] takes `held-out.csv` (written by
//! `rt-controller train --held-out-references`, one row per reference and check) and gives
//! each check's success, over all its references and by beat count, against the episodes the
//! run had played when it ran.

use std::collections::BTreeMap;
use std::path::Path;

use super::ReportError;
use super::csv_table::CsvTable;

/// One check: the policy version it judged and the success of its episodes.
#[derive(Debug, Clone, PartialEq)]
pub struct HeldOutCheck {
    /// Episodes the training run had played when the check ran.
    pub episodes_played: u64,
    /// The policy version checked.
    pub policy_version: u64,
    /// Held-out episodes played in the check.
    pub episodes: u64,
    /// Share of them that succeeded.
    pub success_rate: f64,
    /// By the references' beat count: (episodes, share that succeeded).
    pub by_beats: BTreeMap<u32, (u64, f64)>,
}

/// Every check of a run, in the order they ran.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct HeldOutChecks {
    /// The checks.
    pub checks: Vec<HeldOutCheck>,
}

impl HeldOutChecks {
    /// Reads `held-out.csv` at `path`: rows of one check share `episodes_played` and
    /// `policy_version`, and are next to each other.
    pub fn read(path: &Path) -> Result<Self, ReportError> {
        let table = CsvTable::read(path)?;
        let missing = |name: &str| ReportError::Csv {
            path: path.to_path_buf(),
            line: 1,
            reason: format!("no `{name}` column"),
        };
        let column = |name: &'static str| table.column::<f64>(name)?.ok_or_else(|| missing(name));
        let played = column("episodes_played")?;
        let versions = column("policy_version")?;
        let beats = column("reference_beats")?;
        let episodes = column("episodes")?;
        let success = column("success_rate")?;
        let mut checks: Vec<HeldOutCheck> = Vec::new();
        for i in 0..played.len() {
            let (played, version) = (played[i] as u64, versions[i] as u64);
            let (n, successes) = (episodes[i] as u64, success[i] * episodes[i]);
            let same = checks
                .last()
                .is_some_and(|c| c.episodes_played == played && c.policy_version == version);
            if !same {
                checks.push(HeldOutCheck {
                    episodes_played: played,
                    policy_version: version,
                    episodes: 0,
                    success_rate: 0.0,
                    by_beats: BTreeMap::new(),
                });
            }
            let Some(check) = checks.last_mut() else {
                continue;
            };
            let total = check.success_rate * check.episodes as f64 + successes;
            check.episodes += n;
            check.success_rate = total / check.episodes.max(1) as f64;
            let (beat_n, beat_share) = check.by_beats.entry(beats[i] as u32).or_default();
            let beat_total = *beat_share * *beat_n as f64 + successes;
            *beat_n += n;
            *beat_share = beat_total / (*beat_n).max(1) as f64;
        }
        Ok(Self { checks })
    }

    /// `(episode, success share)` of each check, placed just after the last episode played
    /// before it, for the learning curve.
    pub fn points(&self) -> Vec<(f64, f64)> {
        self.checks
            .iter()
            .map(|c| (c.episodes_played as f64 + 0.5, c.success_rate))
            .collect()
    }

    /// Every beat count any check played.
    pub fn beat_counts(&self) -> Vec<u32> {
        let mut beats: Vec<u32> = self
            .checks
            .iter()
            .flat_map(|c| c.by_beats.keys().copied())
            .collect();
        beats.sort_unstable();
        beats.dedup();
        beats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_of_one_check_are_pooled_overall_and_by_beat_count() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("held-out.csv");
        std::fs::write(
            &path,
            "episodes_played,policy_version,reference,reference_beats,episodes,success_rate,\
             attack_error_ms,peak_error_db\n\
             0,9,a.wav,1,2,1.0,1.0,0.5\n\
             0,9,b.wav,2,2,0.5,,1.5\n\
             0,9,c.wav,2,4,0.0,3.0,2.0\n\
             40,14,a.wav,1,2,0.5,2.0,0.5\n",
        )
        .unwrap();
        let sut = HeldOutChecks::read(&path).unwrap();
        assert_eq!(sut.checks.len(), 2);
        let first = &sut.checks[0];
        assert_eq!(
            (first.episodes_played, first.policy_version, first.episodes),
            (0, 9, 8)
        );
        assert!((first.success_rate - 3.0 / 8.0).abs() < 1e-12);
        assert_eq!(first.by_beats[&1], (2, 1.0));
        let (n, share) = first.by_beats[&2];
        assert_eq!(n, 6);
        assert!((share - 1.0 / 6.0).abs() < 1e-12);
        assert_eq!(sut.points(), [(0.5, 0.375), (40.5, 0.5)]);
        assert_eq!(sut.beat_counts(), [1, 2]);
    }

    #[test]
    fn a_file_without_a_needed_column_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("held-out.csv");
        std::fs::write(&path, "episodes_played,policy_version\n0,1\n").unwrap();
        let message = HeldOutChecks::read(&path).unwrap_err().to_string();
        assert!(message.contains("reference_beats"), "{message}");
    }
}
