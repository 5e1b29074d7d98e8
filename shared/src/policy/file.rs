//! [`PolicyFile`]: the deployable policy on disk, and [`PolicyFileError`].
//!
//! # Format (version 4)
//! | offset | bytes | field |
//! |---|---|---|
//! | 0 | 8 | magic [`POLICY_FILE_MAGIC`] = `STAPPOL\0` |
//! | 8 | 2 | format version, u16 little-endian ([`POLICY_FILE_VERSION`]) |
//! | 10 | 8 | body length `n`, u64 little-endian |
//! | 18 | n | body, postcard: the [`PolicyLayout`], the weights version (u64), the params (`[f32]`), the seed of the simulated rig it was trained on (`Option<u64>`), the [`Provenance`] of the program that wrote it (`Option`), the references it was trained on (`Option<String>`) |
//! | 18 + n | 4 | CRC-32 (`crc32fast`) of bytes `[0, 18 + n)`, u32 little-endian |
//!
//! Reading checks, in order: magic, version, length, checksum, then the decoded layout and
//! values, so a damaged file is always reported as damaged and never half-loaded. Version 3
//! files (the same body without the references) still load, with none, and version 2 files
//! (without the provenance either) with neither.

use std::io;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::{PolicyError, PolicyLayout, PolicyWeights};
use crate::provenance::Provenance;

/// First bytes of every policy file.
pub const POLICY_FILE_MAGIC: [u8; 8] = *b"STAPPOL\0";
/// The format version this build writes.
pub const POLICY_FILE_VERSION: u16 = 4;
/// The oldest format version this build reads (version 2: no provenance).
pub const OLDEST_READABLE_POLICY_FILE_VERSION: u16 = 2;

/// Magic, version and body length.
const HEADER_LEN: usize = 8 + 2 + 8;
/// The CRC-32 after the body.
const TRAILER_LEN: usize = 4;

/// A policy file that could not be read or written.
#[derive(Debug, Error)]
pub enum PolicyFileError {
    /// The file system refused.
    #[error("cannot {action} policy file {}: {source}", path.display())]
    Io {
        /// What was being done (`read`, `write`, `rename`).
        action: &'static str,
        /// The file concerned.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: io::Error,
    },
    /// The bytes do not start with [`POLICY_FILE_MAGIC`].
    #[error("not a soundtap policy file (bad magic bytes)")]
    NotAPolicyFile,
    /// The file was written in a format this build does not read.
    #[error(
        "unsupported policy file version {found} (this build reads versions {} to {supported})",
        OLDEST_READABLE_POLICY_FILE_VERSION
    )]
    UnsupportedVersion {
        /// Version in the file.
        found: u16,
        /// The newest version this build reads.
        supported: u16,
    },
    /// The file ends before its declared length.
    #[error("policy file is truncated: {found} bytes, expected {expected}")]
    Truncated {
        /// Bytes the header announces (or the smallest possible file).
        expected: usize,
        /// Bytes present.
        found: usize,
    },
    /// The file goes on past its declared length.
    #[error("policy file is corrupt: {extra} unexpected bytes after the end")]
    TrailingBytes {
        /// Bytes past the end.
        extra: usize,
    },
    /// The stored CRC-32 does not match the contents.
    #[error(
        "policy file is corrupt: checksum mismatch (stored {stored:#010x}, computed {computed:#010x})"
    )]
    ChecksumMismatch {
        /// CRC-32 in the file.
        stored: u32,
        /// CRC-32 of the contents.
        computed: u32,
    },
    /// The body passed the checksum but does not decode (written by a faulty writer).
    #[error("policy file body does not decode: {0}")]
    Malformed(#[source] postcard::Error),
    /// The body could not be encoded.
    #[error("cannot encode policy file body: {0}")]
    Encode(#[source] postcard::Error),
    /// The layout or the values are unusable (non-finite values, wrong count, bad layout).
    #[error("policy file holds unusable weights: {0}")]
    InvalidWeights(#[source] PolicyError),
    /// The file's layout is not the one the caller runs.
    #[error("policy file layout is {found}, expected {expected}")]
    LayoutMismatch {
        /// The layout the caller runs.
        expected: PolicyLayout,
        /// The layout in the file.
        found: PolicyLayout,
    },
}

/// A policy as deployed: its weights, the version they carry and where they were trained.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyFile {
    /// Version of the weights (0 = an initial policy; the learner's updates count from 1).
    pub weights_version: u64,
    /// The actor's layout and parameters.
    pub weights: PolicyWeights,
    /// Seed of the simulated rig the policy was trained on (the newest episode's); `None` for
    /// hardware or when unknown. Held-out evaluations avoid it.
    pub training_rig_seed: Option<u64>,
    /// The program, code, settings and seed that wrote the file; `None` in a version 2 file.
    pub provenance: Option<Provenance>,
    /// Which references it was trained on, in words (one reference, or the distribution of
    /// many); `None` when unknown, as in a file before version 4.
    pub trained_on: Option<String>,
}

/// The body as written (borrowing).
#[derive(Serialize)]
struct BodyRef<'a> {
    layout: &'a PolicyLayout,
    weights_version: u64,
    params: &'a [f32],
    training_rig_seed: Option<u64>,
    provenance: Option<&'a Provenance>,
    trained_on: Option<&'a str>,
}

/// The body as read.
#[derive(Deserialize)]
struct Body {
    layout: PolicyLayout,
    weights_version: u64,
    params: Vec<f32>,
    training_rig_seed: Option<u64>,
    provenance: Option<Provenance>,
    trained_on: Option<String>,
}

/// The body of a version 3 file, as read.
#[derive(Deserialize)]
struct BodyV3 {
    layout: PolicyLayout,
    weights_version: u64,
    params: Vec<f32>,
    training_rig_seed: Option<u64>,
    provenance: Option<Provenance>,
}

/// The body of a version 2 file, as read.
#[derive(Deserialize)]
struct BodyV2 {
    layout: PolicyLayout,
    weights_version: u64,
    params: Vec<f32>,
    training_rig_seed: Option<u64>,
}

impl From<BodyV2> for Body {
    fn from(v2: BodyV2) -> Self {
        Self {
            layout: v2.layout,
            weights_version: v2.weights_version,
            params: v2.params,
            training_rig_seed: v2.training_rig_seed,
            provenance: None,
            trained_on: None,
        }
    }
}

impl From<BodyV3> for Body {
    fn from(v3: BodyV3) -> Self {
        Self {
            layout: v3.layout,
            weights_version: v3.weights_version,
            params: v3.params,
            training_rig_seed: v3.training_rig_seed,
            provenance: v3.provenance,
            trained_on: None,
        }
    }
}

impl PolicyFile {
    /// The file's bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>, PolicyFileError> {
        encode(&BodyRef {
            layout: self.weights.layout(),
            weights_version: self.weights_version,
            params: self.weights.params(),
            training_rig_seed: self.training_rig_seed,
            provenance: self.provenance.as_ref(),
            trained_on: self.trained_on.as_deref(),
        })
    }

    /// Reads a policy from the bytes of a file; every check of the format comes first.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, PolicyFileError> {
        let (version, body) = checked_body(bytes)?;
        let (decoded, rest) = match version {
            2 => postcard::take_from_bytes::<BodyV2>(body).map(|(v2, rest)| (Body::from(v2), rest)),
            3 => postcard::take_from_bytes::<BodyV3>(body).map(|(v3, rest)| (Body::from(v3), rest)),
            _ => postcard::take_from_bytes::<Body>(body),
        }
        .map_err(PolicyFileError::Malformed)?;
        if !rest.is_empty() {
            return Err(PolicyFileError::TrailingBytes { extra: rest.len() });
        }
        let weights = PolicyWeights::new(decoded.layout, decoded.params)
            .map_err(PolicyFileError::InvalidWeights)?;
        Ok(Self {
            weights_version: decoded.weights_version,
            weights,
            training_rig_seed: decoded.training_rig_seed,
            provenance: decoded.provenance,
            trained_on: decoded.trained_on,
        })
    }

    /// Writes the file atomically: to a sibling `<name>.tmp`, then renamed over `path`.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), PolicyFileError> {
        let path = path.as_ref();
        let bytes = self.to_bytes()?;
        let mut tmp_name = path.file_name().unwrap_or_default().to_os_string();
        tmp_name.push(".tmp");
        let tmp = path.with_file_name(tmp_name);
        std::fs::write(&tmp, bytes).map_err(|source| PolicyFileError::Io {
            action: "write",
            path: tmp.clone(),
            source,
        })?;
        std::fs::rename(&tmp, path).map_err(|source| PolicyFileError::Io {
            action: "rename",
            path: path.to_path_buf(),
            source,
        })
    }

    /// Reads a policy file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, PolicyFileError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| PolicyFileError::Io {
            action: "read",
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_bytes(&bytes)
    }

    /// Where the policy comes from, in a line: its version, the rig it was trained on, the
    /// references when recorded, and the program, code, settings and seed that wrote it.
    pub fn origin(&self) -> String {
        let rig = self.training_rig_seed.map_or_else(
            || "no simulated rig".to_owned(),
            |seed| format!("rig seed {seed}"),
        );
        let writer = self.provenance.as_ref().map_or_else(
            || "unknown (a version 2 policy file)".to_owned(),
            ToString::to_string,
        );
        let references = self
            .trained_on
            .as_ref()
            .map_or_else(String::new, |references| format!(" ({references})"));
        format!(
            "version {}, trained on {rig}{references}, written by {writer}",
            self.weights_version
        )
    }

    /// Reads a policy file and checks that it follows `expected`.
    pub fn load_expecting(
        path: impl AsRef<Path>,
        expected: &PolicyLayout,
    ) -> Result<Self, PolicyFileError> {
        let file = Self::load(path)?;
        let found = *file.weights.layout();
        if found != *expected {
            return Err(PolicyFileError::LayoutMismatch {
                expected: *expected,
                found,
            });
        }
        Ok(file)
    }
}

/// The bytes of a file holding these parts (not checked: the reader checks).
fn encode(body: &BodyRef<'_>) -> Result<Vec<u8>, PolicyFileError> {
    let body = postcard::to_allocvec(body).map_err(PolicyFileError::Encode)?;
    Ok(frame(POLICY_FILE_VERSION, &body))
}

/// Header, `body` and checksum of a file in format `version`.
fn frame(version: u16, body: &[u8]) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(HEADER_LEN + body.len() + TRAILER_LEN);
    bytes.extend_from_slice(&POLICY_FILE_MAGIC);
    bytes.extend_from_slice(&version.to_le_bytes());
    bytes.extend_from_slice(&(body.len() as u64).to_le_bytes());
    bytes.extend_from_slice(body);
    let crc = crc32fast::hash(&bytes);
    bytes.extend_from_slice(&crc.to_le_bytes());
    bytes
}

/// Checks magic, version, length and checksum; returns the format version and the body.
fn checked_body(bytes: &[u8]) -> Result<(u16, &[u8]), PolicyFileError> {
    let magic_len = bytes.len().min(POLICY_FILE_MAGIC.len());
    if bytes.get(..magic_len) != POLICY_FILE_MAGIC.get(..magic_len) {
        return Err(PolicyFileError::NotAPolicyFile);
    }
    let (Some(version), Some(body_len)) = (bytes.get(8..10), bytes.get(10..HEADER_LEN)) else {
        return Err(PolicyFileError::Truncated {
            expected: HEADER_LEN + TRAILER_LEN,
            found: bytes.len(),
        });
    };
    let version = u16::from_le_bytes(version.try_into().unwrap_or_default());
    if !(OLDEST_READABLE_POLICY_FILE_VERSION..=POLICY_FILE_VERSION).contains(&version) {
        return Err(PolicyFileError::UnsupportedVersion {
            found: version,
            supported: POLICY_FILE_VERSION,
        });
    }
    let body_len = u64::from_le_bytes(body_len.try_into().unwrap_or_default());
    let body_end = usize::try_from(body_len)
        .ok()
        .and_then(|n| n.checked_add(HEADER_LEN))
        .unwrap_or(usize::MAX);
    let total = body_end.saturating_add(TRAILER_LEN);
    if bytes.len() < total {
        return Err(PolicyFileError::Truncated {
            expected: total,
            found: bytes.len(),
        });
    }
    if bytes.len() > total {
        return Err(PolicyFileError::TrailingBytes {
            extra: bytes.len() - total,
        });
    }
    let (Some(covered), Some(stored)) = (bytes.get(..body_end), bytes.get(body_end..total)) else {
        return Err(PolicyFileError::Truncated {
            expected: total,
            found: bytes.len(),
        });
    };
    let stored = u32::from_le_bytes(stored.try_into().unwrap_or_default());
    let computed = crc32fast::hash(covered);
    if stored != computed {
        return Err(PolicyFileError::ChecksumMismatch { stored, computed });
    }
    Ok((version, covered.get(HEADER_LEN..).unwrap_or_default()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::Activation;

    /// A small layout, so that tests can damage every byte.
    const SMALL: PolicyLayout = PolicyLayout {
        obs_dim: 6,
        hidden: [2, 2],
        activation: Activation::Tanh,
    };

    fn sut() -> PolicyFile {
        PolicyFile {
            weights_version: 42,
            weights: PolicyWeights::initial(SMALL, 7).unwrap(),
            training_rig_seed: Some(5),
            provenance: Some(Provenance::of_this_build("learner", "[ppo]\n", 3)),
            trained_on: Some("2 generated references".to_owned()),
        }
    }

    #[test]
    fn bytes_round_trip() {
        let file = sut();
        let bytes = file.to_bytes().unwrap();
        assert_eq!(PolicyFile::from_bytes(&bytes).unwrap(), file);
    }

    #[test]
    fn file_starts_with_magic_and_version() {
        let bytes = sut().to_bytes().unwrap();
        assert_eq!(&bytes[..8], b"STAPPOL\0");
        assert_eq!(&bytes[8..10], &[4, 0]);
    }

    #[test]
    fn save_then_load_round_trips_the_paper_actor() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("policy.stp");
        let file = PolicyFile {
            weights_version: 3,
            weights: PolicyWeights::initial(PolicyLayout::new(6, Activation::Relu), 1).unwrap(),
            training_rig_seed: None,
            provenance: None,
            trained_on: None,
        };
        file.save(&path).unwrap();
        assert_eq!(PolicyFile::load(&path).unwrap(), file);
        assert!(!dir.path().join("policy.stp.tmp").exists());
    }

    #[test]
    fn load_expecting_accepts_the_same_layout() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p");
        sut().save(&path).unwrap();
        assert_eq!(PolicyFile::load_expecting(&path, &SMALL).unwrap(), sut());
    }

    #[test]
    fn load_expecting_rejects_another_layout() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p");
        sut().save(&path).unwrap();
        let expected = PolicyLayout::new(6, Activation::Tanh);
        let err = PolicyFile::load_expecting(&path, &expected).unwrap_err();
        assert!(matches!(
            err,
            PolicyFileError::LayoutMismatch { found: SMALL, .. }
        ));
        assert_eq!(
            err.to_string(),
            "policy file layout is obs 6 -> 2 -> 2 -> 1 (tanh), expected obs 6 -> 128 -> 128 -> 1 (tanh)"
        );
    }

    #[test]
    fn a_missing_file_is_an_io_error_naming_the_path() {
        let err = PolicyFile::load("/nonexistent/dir/policy.stp").unwrap_err();
        assert!(matches!(err, PolicyFileError::Io { action: "read", .. }));
        assert!(
            err.to_string().contains("/nonexistent/dir/policy.stp"),
            "{err}"
        );
    }

    #[test]
    fn wrong_magic_is_not_a_policy_file() {
        let mut bytes = sut().to_bytes().unwrap();
        bytes[0] = b'X';
        assert!(matches!(
            PolicyFile::from_bytes(&bytes),
            Err(PolicyFileError::NotAPolicyFile)
        ));
        assert!(matches!(
            PolicyFile::from_bytes(b"hello"),
            Err(PolicyFileError::NotAPolicyFile)
        ));
    }

    #[test]
    fn another_version_is_unsupported() {
        let mut bytes = sut().to_bytes().unwrap();
        bytes[8] = 1;
        let err = PolicyFile::from_bytes(&bytes).unwrap_err();
        assert!(matches!(
            err,
            PolicyFileError::UnsupportedVersion {
                found: 1,
                supported: 4
            }
        ));
        assert_eq!(
            err.to_string(),
            "unsupported policy file version 1 (this build reads versions 2 to 4)"
        );
    }

    #[test]
    fn the_provenance_is_kept() {
        let file = PolicyFile::from_bytes(&sut().to_bytes().unwrap()).unwrap();
        let provenance = file.provenance.unwrap();
        assert_eq!(provenance.program, "learner");
        assert_eq!(provenance.seed, 3);
        assert_eq!(
            provenance.settings_hash,
            crate::provenance::settings_hash("[ppo]\n")
        );
    }

    #[test]
    fn the_origin_names_version_rig_and_writer() {
        let file = sut();
        let writer = file.provenance.clone().unwrap();
        assert_eq!(
            file.origin(),
            format!(
                "version 42, trained on rig seed 5 (2 generated references), written by {writer}"
            )
        );
        let v2 = PolicyFile {
            training_rig_seed: None,
            provenance: None,
            trained_on: None,
            ..file
        };
        assert_eq!(
            v2.origin(),
            "version 42, trained on no simulated rig, written by unknown (a version 2 policy file)"
        );
    }

    #[test]
    fn a_version_2_file_loads_without_provenance() {
        #[derive(Serialize)]
        struct V2<'a> {
            layout: &'a PolicyLayout,
            weights_version: u64,
            params: &'a [f32],
            training_rig_seed: Option<u64>,
        }
        let file = sut();
        let body = postcard::to_allocvec(&V2 {
            layout: file.weights.layout(),
            weights_version: file.weights_version,
            params: file.weights.params(),
            training_rig_seed: file.training_rig_seed,
        })
        .unwrap();
        let loaded = PolicyFile::from_bytes(&frame(2, &body)).unwrap();
        assert_eq!(
            loaded,
            PolicyFile {
                provenance: None,
                trained_on: None,
                ..file
            }
        );
    }

    #[test]
    fn a_version_3_file_loads_without_the_references() {
        #[derive(Serialize)]
        struct V3<'a> {
            layout: &'a PolicyLayout,
            weights_version: u64,
            params: &'a [f32],
            training_rig_seed: Option<u64>,
            provenance: Option<&'a Provenance>,
        }
        let file = sut();
        let body = postcard::to_allocvec(&V3 {
            layout: file.weights.layout(),
            weights_version: file.weights_version,
            params: file.weights.params(),
            training_rig_seed: file.training_rig_seed,
            provenance: file.provenance.as_ref(),
        })
        .unwrap();
        let loaded = PolicyFile::from_bytes(&frame(3, &body)).unwrap();
        assert_eq!(
            loaded,
            PolicyFile {
                trained_on: None,
                ..file
            }
        );
    }

    #[test]
    fn every_truncation_is_reported_as_truncated() {
        let bytes = sut().to_bytes().unwrap();
        for len in 0..bytes.len() {
            let err = PolicyFile::from_bytes(&bytes[..len]).unwrap_err();
            assert!(
                matches!(err, PolicyFileError::Truncated { found, .. } if found == len),
                "length {len}: {err}"
            );
        }
    }

    #[test]
    fn extra_bytes_after_the_end_are_reported() {
        let mut bytes = sut().to_bytes().unwrap();
        bytes.extend_from_slice(&[0, 0, 0]);
        assert!(matches!(
            PolicyFile::from_bytes(&bytes),
            Err(PolicyFileError::TrailingBytes { extra: 3 })
        ));
    }

    #[test]
    fn a_corrupted_body_byte_fails_the_checksum() {
        let mut bytes = sut().to_bytes().unwrap();
        let mid = bytes.len() / 2;
        bytes[mid] ^= 0x10;
        let err = PolicyFile::from_bytes(&bytes).unwrap_err();
        assert!(
            matches!(err, PolicyFileError::ChecksumMismatch { .. }),
            "{err}"
        );
        assert!(err.to_string().contains("corrupt"));
    }

    #[test]
    fn corrupting_any_single_byte_is_detected() {
        let bytes = sut().to_bytes().unwrap();
        for i in 0..bytes.len() {
            let mut damaged = bytes.clone();
            damaged[i] ^= 0x01;
            assert!(PolicyFile::from_bytes(&damaged).is_err(), "byte {i}");
        }
    }

    fn body(params: &[f32]) -> BodyRef<'_> {
        BodyRef {
            layout: &SMALL,
            weights_version: 1,
            params,
            training_rig_seed: None,
            provenance: None,
            trained_on: None,
        }
    }

    #[test]
    fn non_finite_values_with_a_valid_checksum_are_rejected() {
        let mut params = sut().weights.into_params();
        params[20] = f32::INFINITY;
        let bytes = encode(&body(&params)).unwrap();
        let err = PolicyFile::from_bytes(&bytes).unwrap_err();
        assert!(matches!(
            err,
            PolicyFileError::InvalidWeights(PolicyError::NonFinite { index: 20, .. })
        ));
        assert!(err.to_string().contains("non-finite"), "{err}");
    }

    #[test]
    fn a_parameter_count_that_does_not_fit_the_layout_is_rejected() {
        let params = sut().weights.into_params();
        let bytes = encode(&body(&params[..params.len() - 1])).unwrap();
        assert!(matches!(
            PolicyFile::from_bytes(&bytes),
            Err(PolicyFileError::InvalidWeights(
                PolicyError::ParamCount { .. }
            ))
        ));
    }

    #[test]
    fn arbitrary_and_damaged_bytes_never_panic_the_reader() {
        let valid = sut().to_bytes().unwrap();
        crate::fuzz::never_panics(crate::fuzz::bytes_near(valid, 512), |bytes| {
            let _ = PolicyFile::from_bytes(bytes);
        });
    }
}
