//! [`Provenance`]: which code, settings and seed made a run directory or a policy file.
//!
//! The code is named by the crate version and, when built from a git checkout, the commit
//! (with a flag for uncommitted changes to tracked files), both fixed at build time by
//! `shared/build.rs`. The settings are named by [`settings_hash`] of the settings file's text as
//! written into the run directory, so a file on disk can be checked against the record.
//!
//! A run directory keeps every start of every program in `provenance.toml`
//! ([`Provenance::append_to_dir`]): one `[[session]]` table each, appended, never rewritten.

use std::fmt;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::fnv::fnv1a_64;

/// File of a run directory's provenance records.
pub const PROVENANCE_FILE: &str = "provenance.toml";

/// The crate version of this build (the workspace's, shared by every soundtap crate).
pub const CODE_VERSION: &str = env!("CARGO_PKG_VERSION");

/// What made a run directory or a policy file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Provenance {
    /// The program that wrote it (`rt-controller`, `learner`).
    pub program: String,
    /// Its crate version.
    pub code_version: String,
    /// The git commit it was built from (40 hex digits); `None` when built outside a checkout.
    pub git_commit: Option<String>,
    /// Whether tracked files differed from that commit when it was built.
    pub uncommitted_changes: bool,
    /// [`settings_hash`] of the settings the program ran with, as written to its settings file.
    pub settings_hash: String,
    /// The seed the program ran with.
    pub seed: u64,
}

impl Provenance {
    /// The record of this build running as `program` with the settings file `settings_text`
    /// and `seed`.
    pub fn of_this_build(program: &str, settings_text: &str, seed: u64) -> Self {
        let commit = build_commit();
        Self {
            program: program.to_owned(),
            code_version: CODE_VERSION.to_owned(),
            git_commit: commit.map(str::to_owned),
            uncommitted_changes: commit.is_some() && built_dirty(),
            settings_hash: settings_hash(settings_text),
            seed,
        }
    }

    /// Appends this record as a `[[session]]` table to `dir/`[`PROVENANCE_FILE`], creating the
    /// file if needed; returns its path.
    pub fn append_to_dir(&self, dir: &Path) -> io::Result<PathBuf> {
        let path = dir.join(PROVENANCE_FILE);
        let table = toml::to_string(self).map_err(io::Error::other)?;
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)?;
        file.write_all(format!("[[session]]\n{table}\n").as_bytes())?;
        Ok(path)
    }

    /// Every record in `dir/`[`PROVENANCE_FILE`], oldest first.
    pub fn read_dir_records(dir: &Path) -> io::Result<Vec<Self>> {
        /// The file's shape.
        #[derive(Deserialize)]
        struct Records {
            #[serde(default)]
            session: Vec<Provenance>,
        }
        let text = std::fs::read_to_string(dir.join(PROVENANCE_FILE))?;
        let records: Records = toml::from_str(&text).map_err(io::Error::other)?;
        Ok(records.session)
    }
}

impl fmt::Display for Provenance {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} {}", self.program, self.code_version)?;
        match &self.git_commit {
            Some(commit) if self.uncommitted_changes => {
                write!(f, " (commit {commit} with uncommitted changes)")?;
            }
            Some(commit) => write!(f, " (commit {commit})")?,
            None => write!(f, " (not built from a git checkout)")?,
        }
        write!(f, ", settings {}, seed {}", self.settings_hash, self.seed)
    }
}

/// The hash that names a settings file: FNV-1a (64-bit) of its UTF-8 text, as 16 lowercase hex
/// digits.
pub fn settings_hash(settings_text: &str) -> String {
    format!("{:016x}", fnv1a_64(&[settings_text.as_bytes()]))
}

/// The commit this build was made from, if `build.rs` found one.
fn build_commit() -> Option<&'static str> {
    option_env!("VERGEN_GIT_SHA").filter(|sha| is_commit(sha))
}

/// Whether `build.rs` saw uncommitted changes to tracked files.
fn built_dirty() -> bool {
    option_env!("VERGEN_GIT_DIRTY") == Some("true")
}

/// Whether `text` is a full git object name (40 hex digits), not vergen's placeholder.
fn is_commit(text: &str) -> bool {
    text.len() == 40 && text.bytes().all(|b| b.is_ascii_hexdigit())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sut() -> Provenance {
        Provenance {
            program: "learner".to_owned(),
            code_version: "0.1.0".to_owned(),
            git_commit: Some("0123456789abcdef0123456789abcdef01234567".to_owned()),
            uncommitted_changes: false,
            settings_hash: settings_hash("[ppo]\nseed = 1\n"),
            seed: 1,
        }
    }

    #[test]
    fn the_settings_hash_is_pinned_and_tells_texts_apart() {
        assert_eq!(settings_hash(""), "cbf29ce484222325");
        assert_eq!(settings_hash("a"), "af63dc4c8601ec8c");
        assert_ne!(
            settings_hash("[ppo]\nseed = 1\n"),
            settings_hash("[ppo]\nseed = 2\n")
        );
    }

    #[test]
    fn this_build_names_its_version_and_the_commit_of_the_checkout() {
        let sut = Provenance::of_this_build("rt-controller", "x", 7);
        assert_eq!(sut.code_version, env!("CARGO_PKG_VERSION"));
        assert_eq!((sut.program.as_str(), sut.seed), ("rt-controller", 7));
        let head = std::process::Command::new("git")
            .args(["rev-parse", "HEAD"])
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output();
        match head {
            Ok(out) if out.status.success() => {
                let head = String::from_utf8_lossy(&out.stdout).trim().to_owned();
                assert_eq!(sut.git_commit.as_deref(), Some(head.as_str()));
            }
            _ => assert_eq!(sut.git_commit, None, "no checkout, yet a commit"),
        }
    }

    #[test]
    fn records_are_appended_never_rewritten() {
        let dir = tempfile::tempdir().unwrap();
        let first = sut();
        let second = Provenance {
            program: "rt-controller".to_owned(),
            git_commit: None,
            seed: 9,
            ..sut()
        };
        first.append_to_dir(dir.path()).unwrap();
        let path = second.append_to_dir(dir.path()).unwrap();
        assert_eq!(path, dir.path().join(PROVENANCE_FILE));
        assert_eq!(
            Provenance::read_dir_records(dir.path()).unwrap(),
            vec![first, second]
        );
    }

    #[test]
    fn the_line_names_version_commit_settings_and_seed() {
        let line = sut().to_string();
        assert_eq!(
            line,
            format!(
                "learner 0.1.0 (commit 0123456789abcdef0123456789abcdef01234567), settings {}, seed 1",
                settings_hash("[ppo]\nseed = 1\n")
            )
        );
        let dirty = Provenance {
            uncommitted_changes: true,
            ..sut()
        };
        assert!(dirty.to_string().contains("with uncommitted changes"));
        let unknown = Provenance {
            git_commit: None,
            ..sut()
        };
        assert!(
            unknown
                .to_string()
                .contains("not built from a git checkout")
        );
    }

    #[test]
    fn only_full_object_names_count_as_commits() {
        assert!(is_commit("0123456789abcdef0123456789abcdef01234567"));
        assert!(!is_commit("VERGEN_IDEMPOTENT_OUTPUT"));
        assert!(!is_commit("0123456"));
    }
}
