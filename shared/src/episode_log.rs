//! The run's episode log: every episode's transitions and summary, appended to one file by
//! [`EpisodeLogWriter`] and read back by [`EpisodeLogReader`], which stops at a damaged tail.
//!
//! The controller writes it from its non-real-time publisher thread, never from the step; the
//! learner reads it for offline training. Both take the format from here, so they cannot disagree.
//!
//! # File format (version 1, little-endian)
//! | part | bytes | content |
//! |---|---|---|
//! | header | 8 | magic `b"STAPLOG\0"` |
//! | | 4 | format version `u32` (1) |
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
//! [`crate::msg::Transition`] and [`crate::msg::EpisodeSummary`] are `#[repr(C)]` iceoryx2
//! payloads without serde, so the log stores serde mirrors of them, [`TransitionRecord`] and
//! [`SummaryRecord`], with conversions both ways. The mirrors drop the padding and keep only
//! the used part of the observation.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use crate::msg::{EpisodeSummary, OBS_MAX, Transition};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The file's first eight bytes.
pub const MAGIC: [u8; 8] = *b"STAPLOG\0";
/// The format version this module writes and reads.
pub const FORMAT_VERSION: u32 = 1;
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

/// A logged transition has more observation entries than a [`Transition`] holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
#[error("observation of {0} entries exceeds the transition capacity")]
pub struct ObservationTooLong(pub usize);

/// Serde mirror of [`Transition`] (field meanings and units as there).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransitionRecord {
    /// See [`Transition::t_step_ns`].
    pub t_step_ns: u64,
    /// See [`Transition::t_send_ns`].
    pub t_send_ns: u64,
    /// See [`Transition::run_id`].
    pub run_id: u64,
    /// See [`Transition::policy_version`].
    pub policy_version: u64,
    /// See [`Transition::episode`].
    pub episode: u32,
    /// See [`Transition::step`].
    pub step: u32,
    /// See [`Transition::n_steps`].
    pub n_steps: u32,
    /// The used part of [`Transition::obs`].
    pub obs: Vec<f32>,
    /// See [`Transition::action`].
    pub action: f32,
    /// See [`Transition::log_prob`].
    pub log_prob: f32,
    /// See [`Transition::commanded_rad`].
    pub commanded_rad: f32,
    /// See [`Transition::reward`].
    pub reward: f32,
    /// See [`Transition::reward_amp`].
    pub reward_amp: f32,
    /// See [`Transition::reward_onset`].
    pub reward_onset: f32,
    /// See [`Transition::reward_timing`].
    pub reward_timing: f32,
    /// See [`Transition::reward_hit`].
    pub reward_hit: f32,
    /// See [`Transition::flags`].
    pub flags: u32,
    /// See [`Transition::done`].
    pub done: bool,
}

impl From<&Transition> for TransitionRecord {
    fn from(t: &Transition) -> Self {
        Self {
            t_step_ns: t.t_step_ns,
            t_send_ns: t.t_send_ns,
            run_id: t.run_id,
            policy_version: t.policy_version,
            episode: t.episode,
            step: t.step,
            n_steps: t.n_steps,
            obs: t.observation().to_vec(),
            action: t.action,
            log_prob: t.log_prob,
            commanded_rad: t.commanded_rad,
            reward: t.reward,
            reward_amp: t.reward_amp,
            reward_onset: t.reward_onset,
            reward_timing: t.reward_timing,
            reward_hit: t.reward_hit,
            flags: t.flags,
            done: t.is_done(),
        }
    }
}

impl TryFrom<&TransitionRecord> for Transition {
    type Error = ObservationTooLong;

    fn try_from(r: &TransitionRecord) -> Result<Self, Self::Error> {
        let mut obs = [0.0; OBS_MAX];
        let used = obs
            .get_mut(..r.obs.len())
            .ok_or(ObservationTooLong(r.obs.len()))?;
        used.copy_from_slice(&r.obs);
        Ok(Self {
            t_step_ns: r.t_step_ns,
            t_send_ns: r.t_send_ns,
            run_id: r.run_id,
            policy_version: r.policy_version,
            episode: r.episode,
            step: r.step,
            n_steps: r.n_steps,
            // The length fits: it was checked against OBS_MAX above.
            obs_len: r.obs.len() as u32,
            obs,
            action: r.action,
            log_prob: r.log_prob,
            commanded_rad: r.commanded_rad,
            reward: r.reward,
            reward_amp: r.reward_amp,
            reward_onset: r.reward_onset,
            reward_timing: r.reward_timing,
            reward_hit: r.reward_hit,
            flags: r.flags,
            done: u8::from(r.done),
            pad: [0; 3],
        })
    }
}

/// Serde mirror of [`EpisodeSummary`] (field meanings and units as there).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SummaryRecord {
    /// See [`EpisodeSummary::run_id`].
    pub run_id: u64,
    /// See [`EpisodeSummary::policy_version`].
    pub policy_version: u64,
    /// See [`EpisodeSummary::t_start_ns`].
    pub t_start_ns: u64,
    /// See [`EpisodeSummary::episode`].
    pub episode: u32,
    /// See [`EpisodeSummary::n_steps`].
    pub n_steps: u32,
    /// See [`EpisodeSummary::episode_return`].
    pub episode_return: f32,
    /// See [`EpisodeSummary::reward_amp`].
    pub reward_amp: f32,
    /// See [`EpisodeSummary::reward_onset`].
    pub reward_onset: f32,
    /// See [`EpisodeSummary::reward_timing`].
    pub reward_timing: f32,
    /// See [`EpisodeSummary::reward_hit`].
    pub reward_hit: f32,
    /// See [`EpisodeSummary::beat_count`].
    pub beat_count: u32,
    /// See [`EpisodeSummary::reference_beat_count`].
    pub reference_beat_count: u32,
    /// See [`EpisodeSummary::onset_error_ms`].
    pub onset_error_ms: f32,
    /// See [`EpisodeSummary::peak_error_db`].
    pub peak_error_db: f32,
    /// See [`EpisodeSummary::dtw_norm`].
    pub dtw_norm: f32,
    /// See [`EpisodeSummary::flags`].
    pub flags: u32,
}

impl From<&EpisodeSummary> for SummaryRecord {
    fn from(s: &EpisodeSummary) -> Self {
        Self {
            run_id: s.run_id,
            policy_version: s.policy_version,
            t_start_ns: s.t_start_ns,
            episode: s.episode,
            n_steps: s.n_steps,
            episode_return: s.episode_return,
            reward_amp: s.reward_amp,
            reward_onset: s.reward_onset,
            reward_timing: s.reward_timing,
            reward_hit: s.reward_hit,
            beat_count: s.beat_count,
            reference_beat_count: s.reference_beat_count,
            onset_error_ms: s.onset_error_ms,
            peak_error_db: s.peak_error_db,
            dtw_norm: s.dtw_norm,
            flags: s.flags,
        }
    }
}

impl From<&SummaryRecord> for EpisodeSummary {
    fn from(r: &SummaryRecord) -> Self {
        Self {
            run_id: r.run_id,
            policy_version: r.policy_version,
            t_start_ns: r.t_start_ns,
            episode: r.episode,
            n_steps: r.n_steps,
            episode_return: r.episode_return,
            reward_amp: r.reward_amp,
            reward_onset: r.reward_onset,
            reward_timing: r.reward_timing,
            reward_hit: r.reward_hit,
            beat_count: r.beat_count,
            reference_beat_count: r.reference_beat_count,
            onset_error_ms: r.onset_error_ms,
            peak_error_db: r.peak_error_db,
            dtw_norm: r.dtw_norm,
            flags: r.flags,
            pad: 0,
        }
    }
}

/// One entry of the log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum LogRecord {
    /// One step of an episode.
    Transition(TransitionRecord),
    /// The episode's summary, after its transitions.
    Summary(SummaryRecord),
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
            self.append(&LogRecord::Transition(t.into()))?;
        }
        self.append(&LogRecord::Summary(summary.into()))?;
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
            expected.extend(steps.iter().map(|t| LogRecord::Transition(t.into())));
            expected.push(LogRecord::Summary((&summary(episode)).into()));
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
        let LogRecord::Transition(first) = &got.records[0] else {
            panic!("first record is not a transition");
        };
        assert_eq!(Transition::try_from(first).unwrap(), transition(0, 0));
    }

    #[test]
    fn a_summary_converts_back_to_the_payload() {
        let record = SummaryRecord::from(&summary(1));
        let back = EpisodeSummary::from(&record);
        assert_eq!(format!("{back:?}"), format!("{:?}", summary(1)));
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
    fn an_unknown_version_is_an_error() {
        let mut bytes = MAGIC.to_vec();
        bytes.extend_from_slice(&2u32.to_le_bytes());
        bytes.extend_from_slice(&[0; 4]);
        assert!(matches!(
            EpisodeLogReader::parse(&bytes),
            Err(LogError::UnsupportedVersion(2))
        ));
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
    fn an_observation_longer_than_the_payload_is_refused() {
        let mut record = TransitionRecord::from(&transition(0, 0));
        record.obs = vec![0.0; OBS_MAX + 1];
        assert_eq!(
            Transition::try_from(&record),
            Err(ObservationTooLong(OBS_MAX + 1))
        );
    }
}
