//! The episode logs of an offline run, read into memory in the order given: [`read_logs`] gives a
//! [`LogFile`] (records and [`LogReport`]) per file, or a [`LogReadError`].
//!
//! A damaged tail (a crash mid-write, a flipped byte) ends what is read of that file: the records
//! before it are kept, the rest is skipped, and the skip is logged as a warning and kept in the
//! file's report. A file that cannot be read at all (missing, not an episode log, another format
//! version) is an error naming it.

use std::path::{Path, PathBuf};

use shared::episode_log::{EpisodeLogReader, LogContents, LogError, LogRecord, TailDefect};
use thiserror::Error;

/// What was read from one log file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogReport {
    /// The file.
    pub path: PathBuf,
    /// Transitions read.
    pub transitions: usize,
    /// Episode summaries read.
    pub summaries: usize,
    /// Bytes after the last complete record that were skipped (0 for an intact file).
    pub skipped_bytes: u64,
    /// Why reading stopped before the end of the file, if it did.
    pub tail: Option<TailDefect>,
}

/// A log that cannot be used.
#[derive(Debug, Error)]
pub enum LogReadError {
    /// The file is missing, unreadable or not an episode log of this format version.
    #[error("cannot read the episode log {}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: LogError,
    },
}

/// One log file: its records in file order and what was read.
#[derive(Debug, Clone, PartialEq)]
pub struct LogFile {
    /// The messages the controller published, in file order.
    pub records: Vec<LogRecord>,
    /// What was read.
    pub report: LogReport,
}

impl LogFile {
    /// The records of the log at `path`, read as `contents`; warns when the tail was damaged.
    pub fn from_contents(path: &Path, contents: LogContents) -> Self {
        let summaries = contents
            .records
            .iter()
            .filter(|r| matches!(r, LogRecord::Summary(_)))
            .count();
        let n_records = contents.records.len();
        let report = LogReport {
            path: path.to_path_buf(),
            transitions: n_records - summaries,
            summaries,
            skipped_bytes: contents.skipped_bytes,
            tail: contents.tail,
        };
        match report.tail {
            Some(defect) => tracing::warn!(
                "{}: damaged tail skipped ({defect}): {} bytes after record {n_records}; the \
                 {n_records} records before it are used",
                path.display(),
                report.skipped_bytes,
            ),
            None => tracing::info!(
                path = %path.display(),
                transitions = report.transitions,
                summaries = report.summaries,
                "episode log read"
            ),
        }
        Self {
            records: contents.records,
            report,
        }
    }
}

/// Reads every file of `paths`, in order; fails on the first that cannot be read.
pub fn read_logs(paths: &[PathBuf]) -> Result<Vec<LogFile>, LogReadError> {
    paths
        .iter()
        .map(|path| {
            let contents = EpisodeLogReader::read(path).map_err(|source| LogReadError::Read {
                path: path.clone(),
                source,
            })?;
            Ok(LogFile::from_contents(path, contents))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::episode_log::EpisodeLogWriter;
    use shared::msg::{EpisodeSummary, Transition};

    fn steps(episode: u32, n: u32) -> Vec<Transition> {
        (0..n)
            .map(|step| Transition {
                episode,
                step,
                n_steps: n,
                obs_len: 2,
                done: u8::from(step + 1 == n),
                ..Transition::default()
            })
            .collect()
    }

    fn write_log(path: &Path, episodes: u32) {
        let mut writer = EpisodeLogWriter::create(path).unwrap();
        for e in 0..episodes {
            let summary = EpisodeSummary {
                episode: e,
                ..EpisodeSummary::default()
            };
            writer.append_episode(&steps(e, 3), &summary).unwrap();
        }
    }

    #[test]
    fn logs_are_read_in_the_order_given_as_the_published_messages() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a.log"), dir.path().join("b.log"));
        write_log(&a, 2);
        write_log(&b, 1);
        let sut = read_logs(&[a.clone(), b]).unwrap();
        assert_eq!(sut.len(), 2);
        assert_eq!((sut[0].records.len(), sut[1].records.len()), (8, 4));
        assert_eq!(sut[0].records[0], LogRecord::Transition(steps(0, 3)[0]));
        assert!(matches!(
            sut[0].records[3],
            LogRecord::Summary(EpisodeSummary { episode: 0, .. })
        ));
        let report = &sut[0].report;
        assert_eq!((report.transitions, report.summaries), (6, 2));
        assert_eq!((report.skipped_bytes, report.tail), (0, None));
        assert_eq!(report.path, a);
    }

    #[test]
    fn a_damaged_tail_keeps_the_records_before_it_and_is_reported() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("episodes.log");
        write_log(&path, 2);
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 5]).unwrap();
        let sut = read_logs(std::slice::from_ref(&path)).unwrap();
        assert_eq!(sut[0].records.len(), 7);
        let report = &sut[0].report;
        assert_eq!(report.tail, Some(TailDefect::Truncated));
        assert!(report.skipped_bytes > 0);
        assert_eq!((report.transitions, report.summaries), (6, 1));
    }

    #[test]
    fn a_missing_file_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("nowhere/episodes.log");
        let err = read_logs(std::slice::from_ref(&missing)).unwrap_err();
        assert!(matches!(err, LogReadError::Read { .. }), "{err}");
        assert!(
            err.to_string().contains(&missing.display().to_string()),
            "{err}"
        );
    }

    #[test]
    fn a_file_that_is_not_an_episode_log_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("policy.bin");
        std::fs::write(&path, b"STAPPOL\0 and more bytes").unwrap();
        let err = read_logs(&[path]).unwrap_err();
        assert!(
            matches!(
                err,
                LogReadError::Read {
                    source: LogError::BadMagic,
                    ..
                }
            ),
            "{err}"
        );
    }
}
