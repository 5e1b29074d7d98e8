//! What a run directory holds: [`RunFiles::discover`] finds the report's inputs (the table in
//! [`super`]), and [`EpisodeWavs`] the generated clips, sorted by file name.

use std::path::{Path, PathBuf};

use super::{ReportError, io_error};

/// Sub-directories searched for generated clips, in order of preference, with the word the
/// report uses for their episodes.
const EPISODE_WAV_DIRS: [(&str, &str); 2] = [("eval", "evaluation episode"), ("wav", "episode")];

/// The generated clips of one sub-directory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EpisodeWavs {
    /// The sub-directory (`eval` or `wav`).
    pub dir_name: &'static str,
    /// What its clips are called in the report ("evaluation episode" or "episode").
    pub kind: &'static str,
    /// Its `*.wav` files, sorted by file name; never empty.
    pub paths: Vec<PathBuf>,
}

/// The inputs found in a run directory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunFiles {
    /// The run directory.
    pub run_dir: PathBuf,
    /// `episodes.csv` (always present).
    pub episodes_csv: PathBuf,
    /// `updates.csv`.
    pub updates_csv: Option<PathBuf>,
    /// The top-level `*.toml` files, sorted by name.
    pub settings_files: Vec<PathBuf>,
    /// `eval.json`.
    pub eval_json: Option<PathBuf>,
    /// `eval.jsonl`, else `eval.csv`.
    pub eval_rows: Option<PathBuf>,
    /// `held-out.csv`.
    pub held_out_csv: Option<PathBuf>,
    /// `reference.wav`.
    pub reference_wav: Option<PathBuf>,
    /// The clips of `eval/`, else of `wav/`.
    pub episode_wavs: Option<EpisodeWavs>,
    /// `policy.bin`.
    pub policy_file: Option<PathBuf>,
    /// The `checkpoints/update-*` directories, sorted by name (the last is the newest).
    pub checkpoints: Vec<PathBuf>,
}

impl RunFiles {
    /// Looks at `run_dir`; errors when it is missing, not a directory, or has no `episodes.csv`.
    pub fn discover(run_dir: &Path) -> Result<Self, ReportError> {
        match std::fs::metadata(run_dir) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(ReportError::RunDirMissing(run_dir.to_path_buf()));
            }
            Err(e) => return Err(io_error(run_dir)(e)),
            Ok(meta) if !meta.is_dir() => {
                return Err(ReportError::NotADirectory(run_dir.to_path_buf()));
            }
            Ok(_) => {}
        }
        let episodes_csv = run_dir.join("episodes.csv");
        if !episodes_csv.is_file() {
            return Err(ReportError::EpisodesMissing(run_dir.to_path_buf()));
        }
        let file = |name: &str| Some(run_dir.join(name)).filter(|p| p.is_file());
        let mut episode_wavs = None;
        for (dir_name, kind) in EPISODE_WAV_DIRS {
            let dir = run_dir.join(dir_name);
            let paths = if dir.is_dir() {
                sorted_entries(&dir, |p| p.is_file() && has_extension(p, "wav"))?
            } else {
                Vec::new()
            };
            if !paths.is_empty() {
                episode_wavs = Some(EpisodeWavs {
                    dir_name,
                    kind,
                    paths,
                });
                break;
            }
        }
        let checkpoints_dir = run_dir.join("checkpoints");
        let checkpoints = if checkpoints_dir.is_dir() {
            sorted_entries(&checkpoints_dir, |p| {
                p.is_dir()
                    && p.file_name()
                        .is_some_and(|n| n.to_string_lossy().starts_with("update-"))
            })?
        } else {
            Vec::new()
        };
        Ok(Self {
            run_dir: run_dir.to_path_buf(),
            updates_csv: file("updates.csv"),
            settings_files: sorted_entries(run_dir, |p| p.is_file() && has_extension(p, "toml"))?,
            eval_json: file("eval.json"),
            eval_rows: file("eval.jsonl").or_else(|| file("eval.csv")),
            held_out_csv: file("held-out.csv"),
            reference_wav: file("reference.wav"),
            episode_wavs,
            policy_file: file("policy.bin"),
            checkpoints,
            episodes_csv,
        })
    }

    /// The last generated clip by name: the final episode.
    pub fn final_wav(&self) -> Option<&Path> {
        self.episode_wavs
            .as_ref()
            .and_then(|w| w.paths.last())
            .map(PathBuf::as_path)
    }

    /// The first, middle and final generated clips with their role, e.g.
    /// ("first evaluation episode", `eval/ep-0001.wav`); empty without clips.
    pub fn selected_wavs(&self) -> Vec<(String, &Path)> {
        let Some(wavs) = &self.episode_wavs else {
            return Vec::new();
        };
        let last = wavs.paths.len().saturating_sub(1);
        let middle = last / 2;
        [("first", 0), ("middle", middle), ("final", last)]
            .into_iter()
            .filter_map(|(role, i)| {
                wavs.paths
                    .get(i)
                    .map(|p| (format!("{role} {}", wavs.kind), p.as_path()))
            })
            .collect()
    }

    /// `path` relative to the run directory when it lies inside it, else as given.
    pub fn display(&self, path: &Path) -> String {
        path.strip_prefix(&self.run_dir)
            .unwrap_or(path)
            .display()
            .to_string()
    }

    /// One line on the WAVs found, e.g. "reference.wav, 3 WAVs in eval/".
    pub fn wav_inventory(&self) -> String {
        let reference = if self.reference_wav.is_some() {
            "reference.wav"
        } else {
            "no reference.wav"
        };
        match &self.episode_wavs {
            Some(w) => format!("{reference}, {} WAVs in {}/", w.paths.len(), w.dir_name),
            None => format!("{reference}, no WAV in eval/ or wav/"),
        }
    }

    /// One sentence per optional input that is missing.
    pub fn missing_notes(&self) -> Vec<String> {
        let mut notes = Vec::new();
        let mut missing = |absent: bool, text: &str| {
            if absent {
                notes.push(text.to_owned());
            }
        };
        missing(
            self.updates_csv.is_none(),
            "no `updates.csv`: no update count, update markers or learner wall time",
        );
        missing(
            self.settings_files.is_empty(),
            "no settings file (`*.toml`): the configuration is not recorded",
        );
        missing(
            self.eval_json.is_none(),
            "no `eval.json`: no evaluation summary",
        );
        missing(
            self.reference_wav.is_none(),
            "no `reference.wav`: the reference clip is not in the run directory",
        );
        missing(
            self.episode_wavs.is_none(),
            "no WAV in `eval/` or `wav/`: no generated clip to listen to",
        );
        missing(
            self.policy_file.is_none(),
            "no `policy.bin`: no deployable policy",
        );
        missing(
            self.checkpoints.is_empty(),
            "no checkpoint in `checkpoints/`",
        );
        notes
    }
}

/// The entries of `dir` that `keep` accepts, sorted by file name.
fn sorted_entries(dir: &Path, keep: impl Fn(&Path) -> bool) -> Result<Vec<PathBuf>, ReportError> {
    let mut paths = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io_error(dir))? {
        let path = entry.map_err(io_error(dir))?.path();
        if keep(&path) {
            paths.push(path);
        }
    }
    paths.sort_by(|a, b| a.file_name().cmp(&b.file_name()));
    Ok(paths)
}

fn has_extension(path: &Path, extension: &str) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case(extension))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn touch(path: &Path) {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, b"x").unwrap();
    }

    fn run_dir() -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap();
        touch(&dir.path().join("episodes.csv"));
        dir
    }

    #[test]
    fn eval_clips_are_sorted_by_name_and_non_wavs_ignored() {
        let dir = run_dir();
        for name in ["ep-0010.wav", "ep-0002.WAV", "notes.txt", "ep-0001.wav"] {
            touch(&dir.path().join("eval").join(name));
        }
        let sut = RunFiles::discover(dir.path()).unwrap();
        let names: Vec<String> = sut
            .episode_wavs
            .as_ref()
            .unwrap()
            .paths
            .iter()
            .map(|p| sut.display(p))
            .collect();
        assert_eq!(
            names,
            ["eval/ep-0001.wav", "eval/ep-0002.WAV", "eval/ep-0010.wav"]
        );
        assert_eq!(
            sut.final_wav(),
            Some(dir.path().join("eval/ep-0010.wav").as_path())
        );
    }

    #[test]
    fn wav_directory_is_used_when_eval_has_no_clips() {
        let dir = run_dir();
        std::fs::create_dir(dir.path().join("eval")).unwrap();
        touch(&dir.path().join("wav/episode-000001.wav"));
        touch(&dir.path().join("wav/episode-000002.wav"));
        let sut = RunFiles::discover(dir.path()).unwrap();
        let roles: Vec<(String, String)> = sut
            .selected_wavs()
            .into_iter()
            .map(|(role, p)| (role, sut.display(p)))
            .collect();
        assert_eq!(
            roles,
            [
                (
                    "first episode".to_owned(),
                    "wav/episode-000001.wav".to_owned()
                ),
                (
                    "middle episode".to_owned(),
                    "wav/episode-000001.wav".to_owned()
                ),
                (
                    "final episode".to_owned(),
                    "wav/episode-000002.wav".to_owned()
                ),
            ]
        );
    }

    #[test]
    fn eval_jsonl_is_preferred_to_eval_csv_and_settings_are_all_toml_files() {
        let dir = run_dir();
        for name in [
            "eval.csv",
            "eval.jsonl",
            "settings.toml",
            "controller.toml",
            "policy.bin",
        ] {
            touch(&dir.path().join(name));
        }
        std::fs::create_dir_all(dir.path().join("checkpoints/update-000010")).unwrap();
        std::fs::create_dir_all(dir.path().join("checkpoints/update-000005")).unwrap();
        let sut = RunFiles::discover(dir.path()).unwrap();
        assert_eq!(sut.eval_rows, Some(dir.path().join("eval.jsonl")));
        let settings: Vec<String> = sut.settings_files.iter().map(|p| sut.display(p)).collect();
        assert_eq!(settings, ["controller.toml", "settings.toml"]);
        assert_eq!(
            sut.checkpoints.last(),
            Some(&dir.path().join("checkpoints/update-000010"))
        );
        assert_eq!(
            sut.missing_notes(),
            [
                "no `updates.csv`: no update count, update markers or learner wall time",
                "no `eval.json`: no evaluation summary",
                "no `reference.wav`: the reference clip is not in the run directory",
                "no WAV in `eval/` or `wav/`: no generated clip to listen to",
            ]
        );
    }

    #[test]
    fn a_file_given_as_run_directory_is_an_error() {
        let dir = run_dir();
        let err = RunFiles::discover(&dir.path().join("episodes.csv")).unwrap_err();
        assert!(matches!(err, ReportError::NotADirectory(_)), "{err}");
    }

    #[test]
    fn without_clips_nothing_is_selected_and_the_inventory_says_so() {
        let dir = run_dir();
        let sut = RunFiles::discover(dir.path()).unwrap();
        assert!(sut.selected_wavs().is_empty());
        assert_eq!(sut.final_wav(), None);
        assert_eq!(
            sut.wav_inventory(),
            "no reference.wav, no WAV in eval/ or wav/"
        );
    }
}
