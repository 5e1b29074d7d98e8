//! The run's episode log: every episode's transitions and summary, appended to one file by
//! [`EpisodeLogWriter`] and read back by [`EpisodeLogReader`], which stops at a damaged tail.
//!
//! The controller writes it from its non-real-time publisher thread, never from the step; the
//! learner reads it for offline training. Both take the format from here, so they cannot disagree.
//!
//! # File format (version 3, little-endian)
//! | part | bytes | content |
//! |---|---|---|
//! | header | 8 | magic `b"STAPLOG\0"` |
//! | | 4 | format version `u32` (3) |
//! | | 4 | reserved, zero |
//! | each record | 4 | `n`: length of the postcard bytes, `u32` |
//! | | `n` | postcard encoding of a [`LogRecord`] |
//! | | 4 | CRC-32 (crc32fast, IEEE) of the length field and the postcard bytes |
//!
//! A crash can leave a partial last record; a reader returns every complete record before it
//! and reports how many bytes it skipped ([`LogContents::skipped_bytes`]) and why
//! ([`TailDefect`]).
//!
//! # Record types
//! A record holds the message the controller published, [`crate::msg::Transition`] or
//! [`crate::msg::EpisodeSummary`], serialised field by field without their padding; the
//! observation is stored whole, [`OBS_MAX`](crate::msg::OBS_MAX) entries. Version 1 stored
//! separate serde mirrors with only the used observation entries; it is no longer read.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use crate::msg::{EpisodeSummary, Transition};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The file's first eight bytes.
pub const MAGIC: [u8; 8] = *b"STAPLOG\0";
/// The format version this module writes and reads.
pub const FORMAT_VERSION: u32 = 3;
const HEADER_LEN: usize = 16;
/// Largest record accepted when reading; a longer length field means a damaged file.
pub const MAX_RECORD_LEN: u32 = 1 << 20;

/// A log that cannot be written or read.
#[derive(Debug, Error)]
pub enum LogError {
    /// The file could not be created, written or read.
    #[error("episode log I/O failed")]
    Io(#[from] std::io::Error),
    /// The file does not start with the episode-log magic.
    #[error("not an episode log (bad magic)")]
    BadMagic,
    /// The file is shorter than its header.
    #[error("episode log header is truncated")]
    TruncatedHeader,
    /// The file was written in a format version this build does not read.
    #[error("episode log format version {0} is not supported (expected {FORMAT_VERSION})")]
    UnsupportedVersion(u32),
    /// A record could not be encoded.
    #[error("could not encode a log record")]
    Encode(#[source] postcard::Error),
    /// An encoded record exceeds [`MAX_RECORD_LEN`].
    #[error("log record of {0} bytes exceeds the maximum")]
    RecordTooLong(usize),
}

/// One entry of the log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum LogRecord {
    /// One step of an episode.
    Transition(Transition),
    /// The episode's summary, after its transitions.
    Summary(EpisodeSummary),
}

/// Appends records to a new log file.
#[derive(Debug)]
pub struct EpisodeLogWriter {
    file: BufWriter<File>,
    scratch: Vec<u8>,
}

impl EpisodeLogWriter {
    /// Creates the log at `path` and writes its header; fails if the file exists.
    pub fn create(path: &Path) -> Result<Self, LogError> {
        let file = File::options().write(true).create_new(true).open(path)?;
        let mut file = BufWriter::new(file);
        file.write_all(&MAGIC)?;
        file.write_all(&FORMAT_VERSION.to_le_bytes())?;
        file.write_all(&0u32.to_le_bytes())?;
        file.flush()?;
        Ok(Self {
            file,
            scratch: Vec::with_capacity(512),
        })
    }

    /// Appends one record (buffered; see [`EpisodeLogWriter::flush`]).
    pub fn append(&mut self, record: &LogRecord) -> Result<(), LogError> {
        let mut body = std::mem::take(&mut self.scratch);
        body.clear();
        body.extend_from_slice(&[0; 4]);
        let mut body = postcard::to_extend(record, body).map_err(LogError::Encode)?;
        let payload_len = body.len() - 4;
        let len = u32::try_from(payload_len)
            .ok()
            .filter(|&n| n <= MAX_RECORD_LEN)
            .ok_or(LogError::RecordTooLong(payload_len))?;
        if let Some(prefix) = body.get_mut(..4) {
            prefix.copy_from_slice(&len.to_le_bytes());
        }
        let crc = crc32fast::hash(&body);
        body.extend_from_slice(&crc.to_le_bytes());
        let written = self.file.write_all(&body);
        self.scratch = body;
        Ok(written?)
    }

    /// Appends an episode's transitions, then its summary, then flushes.
    pub fn append_episode(
        &mut self,
        transitions: &[Transition],
        summary: &EpisodeSummary,
    ) -> Result<(), LogError> {
        for t in transitions {
            self.append(&LogRecord::Transition(*t))?;
        }
        self.append(&LogRecord::Summary(*summary))?;
        self.flush()
    }

    /// Writes buffered records to the file.
    pub fn flush(&mut self) -> Result<(), LogError> {
        Ok(self.file.flush()?)
    }
}

/// Why a reader stopped before the end of the file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TailDefect {
    /// The file ends inside a record's length, body or checksum.
    Truncated,
    /// A length field exceeds [`MAX_RECORD_LEN`].
    BadLength,
    /// A record's checksum does not match its bytes.
    BadChecksum,
    /// A record's checksum matched but its bytes are not a [`LogRecord`].
    Undecodable,
}

impl std::fmt::Display for TailDefect {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Truncated => "the file ends inside a record",
            Self::BadLength => "a record's length field is out of range",
            Self::BadChecksum => "a record's checksum does not match its bytes",
            Self::Undecodable => "a record with a valid checksum does not decode",
        })
    }
}

/// Everything a reader recovered from a log.
#[derive(Debug, Clone, PartialEq)]
pub struct LogContents {
    /// Every complete record, in file order.
    pub records: Vec<LogRecord>,
    /// Bytes after the last complete record that were not read (0 for an intact file).
    pub skipped_bytes: u64,
    /// Why the reader stopped early, if it did.
    pub tail: Option<TailDefect>,
}

/// Reads logs written by [`EpisodeLogWriter`].
#[derive(Debug, Clone, Copy, Default)]
pub struct EpisodeLogReader;

impl EpisodeLogReader {
    /// Reads the log at `path`.
    pub fn read(path: &Path) -> Result<LogContents, LogError> {
        Self::parse(&std::fs::read(path)?)
    }

    /// Parses a whole log held in memory.
    pub fn parse(bytes: &[u8]) -> Result<LogContents, LogError> {
        let header = bytes.get(..HEADER_LEN).ok_or(LogError::TruncatedHeader)?;
        let (magic, rest) = header.split_at(MAGIC.len());
        if magic != MAGIC {
            return Err(LogError::BadMagic);
        }
        let version = u32::from_le_bytes(le4(rest));
        if version != FORMAT_VERSION {
            return Err(LogError::UnsupportedVersion(version));
        }
        let mut records = Vec::new();
        let mut offset = HEADER_LEN;
        let tail = loop {
            let Some(remaining) = bytes.get(offset..) else {
                break Some(TailDefect::Truncated);
            };
            if remaining.is_empty() {
                break None;
            }
            match parse_record(remaining) {
                Ok((record, used)) => {
                    records.push(record);
                    offset += used;
                }
                Err(defect) => break Some(defect),
            }
        };
        Ok(LogContents {
            records,
            skipped_bytes: (bytes.len().saturating_sub(offset)) as u64,
            tail,
        })
    }
}

/// The first four bytes of `b` (zero-padded when shorter).
fn le4(b: &[u8]) -> [u8; 4] {
    let mut out = [0; 4];
    for (o, i) in out.iter_mut().zip(b) {
        *o = *i;
    }
    out
}

/// Parses the record at the start of `b`; returns it and the bytes it used.
fn parse_record(b: &[u8]) -> Result<(LogRecord, usize), TailDefect> {
    let len_field = b.get(..4).ok_or(TailDefect::Truncated)?;
    let len = u32::from_le_bytes(le4(len_field));
    if len > MAX_RECORD_LEN {
        return Err(TailDefect::BadLength);
    }
    let body_end = 4 + len as usize;
    let checked = b.get(..body_end).ok_or(TailDefect::Truncated)?;
    let crc_field = b.get(body_end..body_end + 4).ok_or(TailDefect::Truncated)?;
    if crc32fast::hash(checked) != u32::from_le_bytes(le4(crc_field)) {
        return Err(TailDefect::BadChecksum);
    }
    let payload = checked.get(4..).ok_or(TailDefect::Truncated)?;
    match postcard::take_from_bytes::<LogRecord>(payload) {
        Ok((record, [])) => Ok((record, body_end + 4)),
        _ => Err(TailDefect::Undecodable),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn transition(episode: u32, step: u32) -> Transition {
        let mut t = Transition {
            t_step_ns: 1_000 + u64::from(step),
            t_send_ns: 2_000 + u64::from(step),
            run_id: 7,
            policy_version: 3,
            episode,
            step,
            n_steps: 4,
            obs_len: 6,
            action: 0.5,
            log_prob: -1.25,
            commanded_rad: 0.4,
            reward: 0.75,
            reward_amp: 0.7,
            flags: 2,
            done: u8::from(step == 3),
            ..Transition::default()
        };
        for (i, o) in t.obs.iter_mut().take(6).enumerate() {
            *o = i as f32 * 0.5 - f32::from(u16::try_from(step).unwrap());
        }
        t
    }

    fn summary(episode: u32) -> EpisodeSummary {
        EpisodeSummary {
            run_id: 7,
            policy_version: 3,
            t_start_ns: 1_000,
            episode,
            n_steps: 4,
            episode_return: 3.5,
            beat_count: 1,
            reference_beat_count: 1,
            onset_error_ms: f32::NAN,
            dtw_norm: 0.25,
            ..EpisodeSummary::default()
        }
    }

    /// Writes two episodes and returns the file bytes and the records expected back.
    fn two_episode_log(dir: &Path) -> (Vec<u8>, Vec<LogRecord>) {
        let path = dir.join("episodes.log");
        let mut sut = EpisodeLogWriter::create(&path).unwrap();
        let mut expected = Vec::new();
        for episode in 0..2 {
            let steps: Vec<_> = (0..4).map(|k| transition(episode, k)).collect();
            sut.append_episode(&steps, &summary(episode)).unwrap();
            expected.extend(steps.iter().map(|t| LogRecord::Transition(*t)));
            expected.push(LogRecord::Summary(summary(episode)));
        }
        drop(sut);
        (std::fs::read(&path).unwrap(), expected)
    }

    fn same_records(a: &[LogRecord], b: &[LogRecord]) -> bool {
        // Compare through the debug form so that NaN fields compare equal.
        format!("{a:?}") == format!("{b:?}")
    }

    #[test]
    fn episodes_round_trip_through_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let (_, expected) = two_episode_log(dir.path());
        let got = EpisodeLogReader::read(&dir.path().join("episodes.log")).unwrap();
        assert_eq!(got.records.len(), 10);
        assert!(same_records(&got.records, &expected));
        assert_eq!(got.skipped_bytes, 0);
        assert_eq!(got.tail, None);
        assert_eq!(got.records[0], LogRecord::Transition(transition(0, 0)));
    }

    #[test]
    fn padding_is_not_stored() {
        let mut padded = transition(0, 0);
        padded.pad = [1, 2, 3];
        let mut bytes = Vec::new();
        for t in [transition(0, 0), padded] {
            bytes.push(postcard::to_allocvec(&LogRecord::Transition(t)).unwrap());
        }
        assert_eq!(bytes[0], bytes[1]);
        let back: LogRecord = postcard::from_bytes(&bytes[1]).unwrap();
        assert_eq!(back, LogRecord::Transition(transition(0, 0)));
    }

    #[test]
    fn a_truncated_tail_is_skipped_and_reported() {
        let dir = tempfile::tempdir().unwrap();
        let (bytes, expected) = two_episode_log(dir.path());
        for cut in [1, 3, 5, 20] {
            let got = EpisodeLogReader::parse(&bytes[..bytes.len() - cut]).unwrap();
            assert_eq!(got.records.len(), 9, "cut {cut}");
            assert!(same_records(&got.records, &expected[..9]));
            assert_eq!(got.tail, Some(TailDefect::Truncated));
            let last_record_len =
                bytes.len() - HEADER_LEN - record_lengths(&bytes)[..9].iter().sum::<usize>();
            assert_eq!(got.skipped_bytes as usize, last_record_len - cut);
        }
    }

    /// Byte lengths of the records of an intact log.
    fn record_lengths(bytes: &[u8]) -> Vec<usize> {
        let mut lengths = Vec::new();
        let mut offset = HEADER_LEN;
        while offset < bytes.len() {
            let len = u32::from_le_bytes(le4(&bytes[offset..])) as usize;
            lengths.push(len + 8);
            offset += len + 8;
        }
        lengths
    }

    #[test]
    fn a_flipped_byte_in_the_tail_stops_the_reader_there() {
        let dir = tempfile::tempdir().unwrap();
        let (mut bytes, expected) = two_episode_log(dir.path());
        let lengths = record_lengths(&bytes);
        let last_start = bytes.len() - lengths[9];
        bytes[last_start + 6] ^= 0x40;
        let got = EpisodeLogReader::parse(&bytes).unwrap();
        assert!(same_records(&got.records, &expected[..9]));
        assert_eq!(got.tail, Some(TailDefect::BadChecksum));
        assert_eq!(got.skipped_bytes as usize, lengths[9]);
    }

    #[test]
    fn a_flipped_byte_mid_file_keeps_the_records_before_it() {
        let dir = tempfile::tempdir().unwrap();
        let (mut bytes, expected) = two_episode_log(dir.path());
        let lengths = record_lengths(&bytes);
        let third_start = HEADER_LEN + lengths[0] + lengths[1];
        bytes[third_start + lengths[2] - 1] ^= 0x01;
        let got = EpisodeLogReader::parse(&bytes).unwrap();
        assert!(same_records(&got.records, &expected[..2]));
        assert_eq!(got.tail, Some(TailDefect::BadChecksum));
        assert_eq!(got.skipped_bytes as usize, bytes.len() - third_start);
    }

    #[test]
    fn a_corrupted_length_field_is_reported_as_bad_length() {
        let dir = tempfile::tempdir().unwrap();
        let (mut bytes, _) = two_episode_log(dir.path());
        bytes[HEADER_LEN + 3] = 0xff;
        let got = EpisodeLogReader::parse(&bytes).unwrap();
        assert!(got.records.is_empty());
        assert_eq!(got.tail, Some(TailDefect::BadLength));
        assert_eq!(got.skipped_bytes as usize, bytes.len() - HEADER_LEN);
    }

    #[test]
    fn a_record_with_a_valid_checksum_but_garbage_inside_is_undecodable() {
        let mut bytes = MAGIC.to_vec();
        bytes.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        bytes.extend_from_slice(&[0; 4]);
        let mut record = 3u32.to_le_bytes().to_vec();
        record.extend_from_slice(&[9, 9, 9]);
        let crc = crc32fast::hash(&record);
        record.extend_from_slice(&crc.to_le_bytes());
        bytes.extend_from_slice(&record);
        let got = EpisodeLogReader::parse(&bytes).unwrap();
        assert_eq!(got.tail, Some(TailDefect::Undecodable));
        assert_eq!(got.skipped_bytes, 11);
    }

    #[test]
    fn a_tail_defect_says_what_is_wrong() {
        assert_eq!(
            TailDefect::Truncated.to_string(),
            "the file ends inside a record"
        );
        assert!(TailDefect::BadChecksum.to_string().contains("checksum"));
    }

    #[test]
    fn bad_magic_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let (mut bytes, _) = two_episode_log(dir.path());
        bytes[0] = b'X';
        assert!(matches!(
            EpisodeLogReader::parse(&bytes),
            Err(LogError::BadMagic)
        ));
    }

    #[test]
    fn a_short_header_is_an_error() {
        assert!(matches!(
            EpisodeLogReader::parse(&MAGIC),
            Err(LogError::TruncatedHeader)
        ));
    }

    #[test]
    fn another_version_is_an_error() {
        for version in [1, FORMAT_VERSION + 1] {
            let mut bytes = MAGIC.to_vec();
            bytes.extend_from_slice(&version.to_le_bytes());
            bytes.extend_from_slice(&[0; 4]);
            let err = EpisodeLogReader::parse(&bytes).unwrap_err();
            assert!(
                matches!(err, LogError::UnsupportedVersion(v) if v == version),
                "{err}"
            );
        }
    }

    #[test]
    fn an_empty_log_has_no_records_and_no_defect() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("empty.log");
        drop(EpisodeLogWriter::create(&path).unwrap());
        let got = EpisodeLogReader::read(&path).unwrap();
        assert!(got.records.is_empty());
        assert_eq!((got.skipped_bytes, got.tail), (0, None));
    }

    #[test]
    fn creating_over_an_existing_file_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.log");
        drop(EpisodeLogWriter::create(&path).unwrap());
        assert!(matches!(
            EpisodeLogWriter::create(&path),
            Err(LogError::Io(_))
        ));
    }

    #[test]
    fn arbitrary_and_damaged_logs_never_panic_the_reader() {
        let dir = tempfile::tempdir().unwrap();
        let (valid, _) = two_episode_log(dir.path());
        crate::fuzz::never_panics(crate::fuzz::bytes_near(valid, 512), |bytes| {
            let _ = EpisodeLogReader::parse(bytes);
        });
    }
}
