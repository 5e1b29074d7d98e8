//! The controller's files in a run directory: [`RunDir`].
//!
//! | file | content |
//! | --- | --- |
//! | `controller.toml` | the resolved settings the controller ran with, every key written out |
//! | `provenance.toml` | one record per start: code version, git commit, hash of `controller.toml`, seed (`shared::provenance`, shared with the learner when it writes into the same directory) |
//! | `reference.wav` | the reference tap the run imitates: as given (or the bundled one), or as the simulated rig hears it (`sim.reference_through_rig`) |
//! | `reference-<n>.wav` | with `train --references`, the `n`th reference after the first, as the rig hears it; episode `e` played reference `e mod count` (0: `reference.wav`) |
//! | `episodes.log` | the episode log (`shared::episode_log`): every transition and summary |
//!
//! The learner may share the directory: these names are the controller's own. A directory
//! that already holds an episode log gets `episodes-2.log`, `episodes-3.log`, ... so a
//! restarted controller never overwrites one. The default directory is
//! `runs/<UTC date>-<UTC time>-<name>`.

use std::path::{Path, PathBuf};

use anyhow::Context;
use shared::config::Settings;
use shared::features::SAMPLE_RATE_HZ;
use shared::provenance::Provenance;

/// File of the resolved settings.
pub const SETTINGS_FILE: &str = "controller.toml";
/// File of the reference tap.
pub const REFERENCE_FILE: &str = "reference.wav";

/// A run directory the controller writes into.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunDir {
    path: PathBuf,
}

impl RunDir {
    /// Creates `path` (and its parents) if needed.
    pub fn create(path: &Path) -> anyhow::Result<Self> {
        std::fs::create_dir_all(path)
            .with_context(|| format!("creating the run directory {}", path.display()))?;
        Ok(Self {
            path: path.to_owned(),
        })
    }

    /// `runs/<UTC yyyymmdd>-<hhmmss>-<name>` for the calendar time `unix_s`.
    pub fn default_path(unix_s: u64, name: &str) -> PathBuf {
        Path::new("runs").join(format!("{}-{name}", utc_stamp(unix_s)))
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes the settings as TOML to [`SETTINGS_FILE`], then appends the record of this run
    /// (this build, the hash of that file, `seed`) to the directory's provenance file; returns
    /// the record.
    pub fn write_settings(&self, settings: &Settings, seed: u64) -> anyhow::Result<Provenance> {
        let path = self.path.join(SETTINGS_FILE);
        let text = settings.to_toml_string()?;
        std::fs::write(&path, &text).with_context(|| format!("writing {}", path.display()))?;
        let provenance = Provenance::of_this_build("rt-controller", &text, seed);
        provenance
            .append_to_dir(&self.path)
            .with_context(|| format!("recording the provenance in {}", self.path.display()))?;
        Ok(provenance)
    }

    /// Writes the reference's bytes to [`REFERENCE_FILE`].
    pub fn write_reference(&self, wav_bytes: &[u8]) -> anyhow::Result<PathBuf> {
        let path = self.path.join(REFERENCE_FILE);
        std::fs::write(&path, wav_bytes).with_context(|| format!("writing {}", path.display()))?;
        Ok(path)
    }

    /// Writes `samples` (mono, 44.1 kHz) as a 16-bit WAV to [`REFERENCE_FILE`].
    pub fn write_reference_samples(&self, samples: &[f32]) -> anyhow::Result<PathBuf> {
        let path = self.path.join(REFERENCE_FILE);
        shared::wav::write_mono_i16(&path, samples, SAMPLE_RATE_HZ)?;
        Ok(path)
    }

    /// Writes `samples` (mono, 44.1 kHz) as a 16-bit WAV to `reference-<n>.wav`: the `n`th
    /// reference after the first of a run across several.
    pub fn write_further_reference(&self, n: usize, samples: &[f32]) -> anyhow::Result<PathBuf> {
        let path = self.path.join(format!("reference-{n}.wav"));
        shared::wav::write_mono_i16(&path, samples, SAMPLE_RATE_HZ)?;
        Ok(path)
    }

    /// The first episode-log name not taken yet: `episodes.log`, then `episodes-2.log`, ...
    pub fn fresh_episode_log(&self) -> PathBuf {
        std::iter::once(self.path.join("episodes.log"))
            .chain((2u32..).map(|n| self.path.join(format!("episodes-{n}.log"))))
            .find(|p| !p.exists())
            .unwrap_or_else(|| self.path.join("episodes.log"))
    }
}

/// `yyyymmdd-hhmmss` (UTC) of `unix_s` seconds since the epoch; instants past jiff's range
/// (year 9999) read as its last instant.
pub fn utc_stamp(unix_s: u64) -> String {
    i64::try_from(unix_s)
        .ok()
        .and_then(|s| jiff::Timestamp::from_second(s).ok())
        .unwrap_or(jiff::Timestamp::MAX)
        .strftime("%Y%m%d-%H%M%S")
        .to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_stamps_match_known_dates() {
        assert_eq!(utc_stamp(0), "19700101-000000");
        assert_eq!(utc_stamp(951_782_400), "20000229-000000");
        assert_eq!(utc_stamp(1_767_225_599), "20251231-235959");
        assert_eq!(utc_stamp(1_772_323_200 + 3_723), "20260301-010203");
    }

    #[test]
    fn the_default_path_lies_under_runs_and_names_the_command() {
        assert_eq!(
            RunDir::default_path(0, "train"),
            Path::new("runs/19700101-000000-train")
        );
    }

    #[test]
    fn an_existing_episode_log_is_never_reused() {
        let dir = tempfile::tempdir().unwrap();
        let sut = RunDir::create(&dir.path().join("a/b")).unwrap();
        let first = sut.fresh_episode_log();
        assert_eq!(first.file_name().unwrap(), "episodes.log");
        std::fs::write(&first, b"x").unwrap();
        let second = sut.fresh_episode_log();
        assert_eq!(second.file_name().unwrap(), "episodes-2.log");
    }

    #[test]
    fn settings_and_reference_are_written_into_the_directory() {
        let dir = tempfile::tempdir().unwrap();
        let sut = RunDir::create(dir.path()).unwrap();
        let provenance = sut.write_settings(&Settings::paper(), 4).unwrap();
        let settings = dir.path().join(SETTINGS_FILE);
        assert_eq!(Settings::load(&settings).unwrap(), Settings::paper());
        let text = std::fs::read_to_string(&settings).unwrap();
        assert_eq!(
            provenance,
            Provenance::of_this_build("rt-controller", &text, 4)
        );
        assert_eq!(
            Provenance::read_dir_records(dir.path()).unwrap(),
            vec![provenance]
        );
        let reference = sut.write_reference(b"RIFF").unwrap();
        assert_eq!(std::fs::read(reference).unwrap(), b"RIFF");
    }

    #[test]
    fn a_run_directory_under_a_file_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("file");
        std::fs::write(&file, b"x").unwrap();
        let err = RunDir::create(&file.join("run")).unwrap_err();
        assert!(err.to_string().contains("file/run"), "{err}");
    }
}
