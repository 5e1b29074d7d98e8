//! `learner report`: the figures and the summary of a run directory (the paper's Figs 3-5).
//!
//! [`generate`] reads a run directory described by [`ReportOptions`] and writes, into the run
//! directory or `--out`, four files; it returns a [`ReportSummary`] (files written, notes on what
//! was missing) or a [`ReportError`].
//!
//! | file written | what it shows |
//! | --- | --- |
//! | `learning_curve.png` | episode return per episode, its centred moving average and a band of ± one standard deviation over the same window (5 % of the episodes, at least 5), and a dashed vertical line where each PPO update happened (Fig. 3) |
//! | `waveform_overlay.png` | the reference and the final generated clip overlaid on one time axis, with librosa onsets and beats (Fig. 4) |
//! | `onset_overlay.png` | the two clips' onset strength envelopes, onsets and beats (Fig. 5) |
//! | `report.md` | key settings and the settings files, episode and update counts, wall time, return at the start and end, the evaluation, the figures and the WAVs to listen to |
//!
//! # The run directory it reads
//! Only `episodes.csv` is required. Every other input is optional: what exists is reported,
//! what is missing is named in the report's last section and as a note.
//!
//! | path | written by | content | without it |
//! | --- | --- | --- | --- |
//! | `episodes.csv` | `learner serve` ([`crate::metrics::EpisodeLog`]) | one row per episode; the report reads `return`, `policy_version`, `t_start_ns` and `flags` | error |
//! | `updates.csv` | `learner serve` ([`crate::metrics::UpdateLog`]) | one row per PPO update; the report reads `policy_version`, `global_step` and `time/wall_s` | no update count, markers or learner wall time |
//! | `*.toml` (top level) | `learner serve` writes `settings.toml` (`[ppo]`); a script may add the controller's settings | shown verbatim; the key settings are looked up in all of them (`preset`, `reward.mode`, `observation.mode`, `ppo.*`) | "not recorded" |
//! | `eval.json` | `rt-controller tap --json` | one JSON object; nested objects are flattened to dotted keys; `success_rate`, `beat_count_accuracy`, `onset_error_ms`, `peak_error_db` and `dtw_norm` are listed first, the others after; an array of objects in it gives per-episode rows | no evaluation table |
//! | `eval.jsonl` or `eval.csv` | the evaluation script | per-episode evaluation rows (one JSON object per line, or a CSV with a header) | rows from `eval.json`, if any |
//! | `held-out.csv` | `rt-controller train --held-out-references` | one row per held-out reference and check; the report reads `episodes_played`, `policy_version`, `reference_beats`, `episodes` and `success_rate` | no held-out squares or table |
//! | `reference.wav` | the run's setup | the reference tap | no overlays |
//! | `eval/*.wav`, else `wav/*.wav` | the evaluation / the controller | generated clips, sorted by file name (zero-pad numbers); the last is the final episode | no overlays |
//! | `policy.bin`, `checkpoints/update-NNNNNN/` | `learner serve` | listed | listed as missing |
//!
//! Inputs that exist but do not parse (a CSV row of the wrong width, a bad number, TOML or JSON
//! that does not parse, a WAV that does not decode) are errors naming the file.
//!
//! Modules, in the order the report is built: [`run_files`] (what the directory holds),
//! [`csv_table`], [`run_metrics`] and [`held_out`] (the CSVs), [`smoothing`] and
//! [`learning_curve`] (Fig. 3),
//! [`overlays`] (Figs 4 and 5), [`settings_summary`], [`evaluation`], [`markdown`].

pub mod csv_table;
pub mod evaluation;
pub mod held_out;
pub mod learning_curve;
pub mod markdown;
pub mod overlays;
pub mod run_files;
pub mod run_metrics;
pub mod settings_summary;
pub mod smoothing;

use std::path::{Path, PathBuf};

use shared::features::FeatureError;
use shared::plot::PlotError;
use shared::wav::WavError;
use thiserror::Error;

use self::evaluation::Evaluation;
use self::held_out::HeldOutChecks;
use self::learning_curve::LearningCurve;
use self::markdown::{Figure, FigureStatus, ReportInputs};
use self::run_files::RunFiles;
use self::run_metrics::{EpisodeMetrics, UpdateMetrics, update_markers};
use self::settings_summary::SettingsSummary;
use self::smoothing::{centred_window_stats, smoothing_window, trailing_means};

/// A figure of the report: its file and its title (in the PNG and in `report.md`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FigureSpec {
    /// File name, written into the output directory.
    pub file_name: &'static str,
    /// Title.
    pub title: &'static str,
}

/// The paper's Fig. 3.
pub const LEARNING_CURVE: FigureSpec = FigureSpec {
    file_name: "learning_curve.png",
    title: "Learning curve: episode return",
};
/// The paper's Fig. 4.
pub const WAVEFORM_OVERLAY: FigureSpec = FigureSpec {
    file_name: "waveform_overlay.png",
    title: "Waveform: reference vs final generated clip",
};
/// The paper's Fig. 5.
pub const ONSET_OVERLAY: FigureSpec = FigureSpec {
    file_name: "onset_overlay.png",
    title: "Onset strength: reference vs final generated clip",
};
/// File name of the markdown summary.
pub const REPORT_MD: &str = "report.md";

/// What to report on and where to write.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReportOptions {
    /// The run directory to read.
    pub run_dir: PathBuf,
    /// Where the figures and `report.md` go (created if missing); `None` writes into the run
    /// directory.
    pub out_dir: Option<PathBuf>,
}

/// What [`generate`] did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReportSummary {
    /// The files written, figures first and `report.md` last.
    pub written: Vec<PathBuf>,
    /// What was missing or skipped, one sentence each.
    pub notes: Vec<String>,
}

/// A report that could not be made.
#[derive(Debug, Error)]
pub enum ReportError {
    /// The run directory does not exist.
    #[error("run directory `{0}` does not exist")]
    RunDirMissing(PathBuf),
    /// The run directory is a file or something else that is not a directory.
    #[error("`{0}` is not a directory")]
    NotADirectory(PathBuf),
    /// The run directory has no `episodes.csv`.
    #[error("`{0}` has no episodes.csv: is it a run directory written by `learner serve`?")]
    EpisodesMissing(PathBuf),
    /// `episodes.csv` holds a header but no episode.
    #[error("`{0}` holds no episode yet")]
    NoEpisodes(PathBuf),
    /// A file or directory could not be read or written.
    #[error("`{path}`: {source}", path = path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A CSV file is malformed.
    #[error("`{path}` line {line}: {reason}", path = path.display())]
    Csv {
        /// The file.
        path: PathBuf,
        /// Line number (1 = the header).
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// A settings or evaluation file does not parse.
    #[error("`{path}` does not parse: {reason}", path = path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        reason: String,
    },
    /// A WAV could not be read.
    #[error(transparent)]
    Wav(#[from] WavError),
    /// A WAV could not be analysed.
    #[error("cannot analyse `{path}`: {source}", path = path.display())]
    Analysis {
        /// The WAV.
        path: PathBuf,
        /// Why.
        source: FeatureError,
    },
    /// A figure could not be drawn.
    #[error("cannot draw `{path}`: {source}", path = path.display())]
    Plot {
        /// The PNG.
        path: PathBuf,
        /// Why.
        source: PlotError,
    },
}

/// A closure turning an I/O error on `path` into a [`ReportError::Io`].
pub(crate) fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> ReportError + '_ {
    move |source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Reads the run directory and writes the three figures and `report.md`.
pub fn generate(options: &ReportOptions) -> Result<ReportSummary, ReportError> {
    let files = RunFiles::discover(&options.run_dir)?;
    let out_dir = options.out_dir.as_deref().unwrap_or(&options.run_dir);
    std::fs::create_dir_all(out_dir).map_err(io_error(out_dir))?;
    let mut notes = files.missing_notes();
    let mut written = Vec::new();

    let episodes = EpisodeMetrics::read(&files.episodes_csv)?;
    let updates = files
        .updates_csv
        .as_deref()
        .map(UpdateMetrics::read)
        .transpose()?;
    let policy = episodes.policy_returns();
    let policy_returns: Vec<f64> = policy.iter().map(|&(_, r)| r).collect();
    let window = smoothing_window(policy_returns.len());
    let stats = centred_window_stats(&policy_returns, window);
    let match_share = episodes.policy_success().map(|success| {
        let matched: Vec<f64> = success.iter().map(|&m| f64::from(u8::from(m))).collect();
        trailing_means(&matched, window)
            .into_iter()
            .zip(&policy)
            .map(|(share, &(x, _))| (x, share))
            .collect::<Vec<_>>()
    });
    let markers = match (&episodes.policy_versions, updates.as_ref()) {
        (
            Some(episode_versions),
            Some(UpdateMetrics {
                policy_versions: Some(update_versions),
                ..
            }),
        ) => update_markers(episode_versions, update_versions),
        // A missing updates.csv is noted already.
        (_, None) => Vec::new(),
        _ => {
            notes.push(
                "`policy_version` missing from `episodes.csv` or `updates.csv`: the learning curve \
                 has no update markers"
                    .to_owned(),
            );
            Vec::new()
        }
    };
    let held_out = files
        .held_out_csv
        .as_deref()
        .map(HeldOutChecks::read)
        .transpose()?
        .unwrap_or_default();
    let curve_path = out_dir.join(LEARNING_CURVE.file_name);
    LearningCurve {
        episodes: episodes.returns.len(),
        policy: &policy,
        stats: &stats,
        window,
        scripted: &episodes.scripted_returns(),
        match_share: match_share.as_deref(),
        update_markers: &markers,
        held_out: &held_out.points(),
    }
    .draw(&curve_path, LEARNING_CURVE.title)
    .map_err(|source| ReportError::Plot {
        path: curve_path.clone(),
        source,
    })?;
    written.push(curve_path);

    let overlay_status = match (&files.reference_wav, files.final_wav()) {
        (Some(reference), Some(generated)) => {
            let label = format!("generated ({})", files.display(generated));
            written.extend(overlays::draw(reference, generated, &label, out_dir)?);
            FigureStatus::Written
        }
        _ => {
            let reason = "needs `reference.wav` and at least one WAV in `eval/` or `wav/`";
            notes.push(format!(
                "overlay figures skipped: {reason} (found {})",
                files.wav_inventory()
            ));
            FigureStatus::Skipped(reason)
        }
    };
    let figures = [
        Figure {
            spec: LEARNING_CURVE,
            status: FigureStatus::Written,
        },
        Figure {
            spec: WAVEFORM_OVERLAY,
            status: overlay_status,
        },
        Figure {
            spec: ONSET_OVERLAY,
            status: overlay_status,
        },
    ];

    let settings = SettingsSummary::read(&files.settings_files)?;
    let evaluation = Evaluation::read(files.eval_json.as_deref(), files.eval_rows.as_deref())?;
    let markdown = markdown::render(&ReportInputs {
        files: &files,
        episodes: &episodes,
        updates: updates.as_ref(),
        window,
        stats: &stats,
        settings: &settings,
        evaluation: &evaluation,
        held_out: &held_out,
        figures: &figures,
        notes: &notes,
    });
    let report_path = out_dir.join(REPORT_MD);
    std::fs::write(&report_path, markdown).map_err(io_error(&report_path))?;
    written.push(report_path);
    Ok(ReportSummary { written, notes })
}

#[cfg(test)]
pub(crate) mod fixture {
    //! A synthetic run directory written with the learner's own CSV writers and hound.

    use std::path::{Path, PathBuf};

    use shared::msg::EpisodeSummary;

    use crate::metrics::{EpisodeLog, UpdateLog, UpdateRow};
    use crate::ppo::UpdateStats;
    use crate::rollout::DropCounts;

    /// Episodes in the fixture; the policy version steps up every [`EPISODES_PER_UPDATE`].
    pub const EPISODES: u32 = 60;
    /// Episodes played by each policy version.
    pub const EPISODES_PER_UPDATE: u32 = 10;

    /// Writes `episodes.csv` (returns rising from about -40 towards 0 with an alternating
    /// wiggle) and `updates.csv` (one row per version step) into `dir`.
    pub fn write_csvs(dir: &Path) {
        let mut episodes = EpisodeLog::open(
            &dir.join("episodes.csv"),
            shared::msg::SuccessCriterion::SOUNDTAP,
        )
        .unwrap();
        for n in 0..EPISODES {
            let wiggle = if n % 2 == 0 { 4.0 } else { -4.0 };
            // The first three are the warm start's probes; late policy episodes match.
            let flags = if n < 3 {
                shared::msg::EpisodeFlags::SCRIPTED.0
            } else {
                u32::from(n == 7)
            };
            let matched = n >= EPISODES / 2;
            episodes
                .append(&EpisodeSummary {
                    episode: n,
                    policy_version: u64::from(n / EPISODES_PER_UPDATE),
                    t_start_ns: 5_000_000_000 + u64::from(n) * 1_500_000_000,
                    n_steps: 50,
                    episode_return: -40.0 * (-(n as f32) / 20.0).exp() + wiggle,
                    flags,
                    beat_count: 1,
                    reference_beat_count: 1,
                    onset_error_ms: if matched { 0.0 } else { f32::NAN },
                    attack_error_ms: if matched { 1.0 } else { f32::NAN },
                    ..EpisodeSummary::default()
                })
                .unwrap();
        }
        let mut updates = UpdateLog::open(&dir.join("updates.csv")).unwrap();
        for update in 1..EPISODES / EPISODES_PER_UPDATE {
            updates
                .append(&UpdateRow {
                    update: u64::from(update),
                    policy_version: u64::from(update),
                    global_step: u64::from(update * EPISODES_PER_UPDATE * 50),
                    stats: UpdateStats::default(),
                    dropped: DropCounts::default(),
                    wall_s: f64::from(update) * 15.0,
                })
                .unwrap();
        }
    }

    /// 1 s at 44.1 kHz of low noise with decaying 400 Hz taps at `taps_s`, peak `level`.
    pub fn taps(taps_s: &[f32], level: f32) -> Vec<f32> {
        (0..44_100_usize)
            .map(|n| {
                let t = n as f32 / 44_100.0;
                let noise = 1e-3 * ((n * 7919 % 1000) as f32 / 500.0 - 1.0);
                let taps: f32 = taps_s
                    .iter()
                    .filter(|&&at| t >= at)
                    .map(|&at| {
                        let dt = t - at;
                        level * (-dt / 0.02).exp() * (2.0 * std::f32::consts::PI * 400.0 * dt).sin()
                    })
                    .sum();
                noise + taps
            })
            .collect()
    }

    /// Writes `samples` as a 16-bit mono 44.1 kHz WAV at `path`, creating its directory.
    pub fn write_wav(path: &Path, samples: &[f32]) -> PathBuf {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        let spec = hound::WavSpec {
            channels: 1,
            sample_rate: 44_100,
            bits_per_sample: 16,
            sample_format: hound::SampleFormat::Int,
        };
        let mut writer = hound::WavWriter::create(path, spec).unwrap();
        for &s in samples {
            writer.write_sample((s * 32_767.0) as i16).unwrap();
        }
        writer.finalize().unwrap();
        path.to_path_buf()
    }

    /// Writes the reference (a double tap) and three evaluation clips, the last close to it.
    pub fn write_wavs(dir: &Path) {
        write_wav(&dir.join("reference.wav"), &taps(&[0.25, 0.55], 0.6));
        write_wav(&dir.join("eval/ep-0001.wav"), &taps(&[0.4], 0.2));
        write_wav(&dir.join("eval/ep-0002.wav"), &taps(&[0.3, 0.7], 0.4));
        write_wav(&dir.join("eval/ep-0003.wav"), &taps(&[0.26, 0.57], 0.5));
    }

    /// True when `path` is a non-empty PNG file.
    pub fn is_png(path: &Path) -> bool {
        std::fs::read(path)
            .is_ok_and(|bytes| bytes.len() > 100 && bytes.starts_with(b"\x89PNG\r\n\x1a\n"))
    }
}

#[cfg(test)]
mod tests {
    use super::fixture::{is_png, write_csvs, write_wavs};
    use super::*;

    fn options(run_dir: &Path) -> ReportOptions {
        ReportOptions {
            run_dir: run_dir.to_path_buf(),
            out_dir: None,
        }
    }

    #[test]
    fn a_full_run_directory_gives_three_figures_and_a_report() {
        let dir = tempfile::tempdir().unwrap();
        write_csvs(dir.path());
        write_wavs(dir.path());
        std::fs::write(
            dir.path().join("eval.json"),
            r#"{"success_rate": 0.8, "beat_count_accuracy": 0.9, "onset_error_ms": 3.25,
                "peak_error_db": -1.5, "dtw_norm": 0.12}"#,
        )
        .unwrap();
        let settings = crate::checkpoint::settings_toml(&shared::config::ppo::PpoSettings::paper());
        std::fs::write(dir.path().join("settings.toml"), settings.unwrap()).unwrap();
        let sut = generate(&options(dir.path())).unwrap();
        let names: Vec<_> = sut
            .written
            .iter()
            .map(|p| p.file_name().unwrap().to_str().unwrap())
            .collect();
        assert_eq!(
            names,
            [
                LEARNING_CURVE.file_name,
                WAVEFORM_OVERLAY.file_name,
                ONSET_OVERLAY.file_name,
                REPORT_MD,
            ]
        );
        for png in &sut.written[..3] {
            assert!(is_png(png), "{}", png.display());
        }
        let report = std::fs::read_to_string(dir.path().join(REPORT_MD)).unwrap();
        for expected in [
            "## Training",
            "## Configuration",
            "## Evaluation",
            "## Figures",
            "## Audio",
            "| episodes | 60 |",
            "| PPO updates | 5 |",
            "![Learning curve: episode return](learning_curve.png)",
            "![Waveform: reference vs final generated clip](waveform_overlay.png)",
            "![Onset strength: reference vs final generated clip](onset_overlay.png)",
            "`reference.wav`",
            "| first evaluation episode | `eval/ep-0001.wav` |",
            "| middle evaluation episode | `eval/ep-0002.wav` |",
            "| final evaluation episode | `eval/ep-0003.wav` |",
            "| success rate | 0.8 |",
            "| onset error (ms) | 3.25 |",
            "| transitions per update | `ppo.n_steps` | 2000 |",
            "### `settings.toml`",
            "[ppo]",
        ] {
            assert!(
                report.contains(expected),
                "missing {expected:?} in\n{report}"
            );
        }
    }

    #[test]
    fn held_out_checks_give_a_table_by_beat_count() {
        let dir = tempfile::tempdir().unwrap();
        write_csvs(dir.path());
        std::fs::write(
            dir.path().join("held-out.csv"),
            "episodes_played,policy_version,reference,reference_beats,episodes,success_rate,\
             attack_error_ms,peak_error_db\n\
             0,1,a.wav,1,2,0.5,1.0,0.5\n\
             0,1,b.wav,2,2,0.0,,1.5\n\
             30,4,a.wav,1,2,1.0,1.0,0.5\n\
             30,4,b.wav,2,2,0.5,2.0,1.0\n",
        )
        .unwrap();
        generate(&options(dir.path())).unwrap();
        let report = std::fs::read_to_string(dir.path().join(REPORT_MD)).unwrap();
        for expected in [
            "## Held-out references",
            "| episodes played | policy version | held-out episodes | success | 1 beat(s) | 2 beat(s) |",
            "| 0 | 1 | 4 | 0.25 | 0.50 | 0.00 |",
            "| 30 | 4 | 4 | 0.75 | 1.00 | 0.50 |",
        ] {
            assert!(
                report.contains(expected),
                "missing {expected:?} in\n{report}"
            );
        }
        assert!(is_png(&dir.path().join(LEARNING_CURVE.file_name)));
    }

    #[test]
    fn out_option_writes_elsewhere_and_leaves_the_run_directory_alone() {
        let dir = tempfile::tempdir().unwrap();
        write_csvs(dir.path());
        let out = dir.path().join("figures/here");
        let sut = generate(&ReportOptions {
            run_dir: dir.path().to_path_buf(),
            out_dir: Some(out.clone()),
        })
        .unwrap();
        assert!(sut.written.iter().all(|p| p.starts_with(&out)));
        assert!(out.join(REPORT_MD).is_file());
        assert!(!dir.path().join(REPORT_MD).exists());
    }

    #[test]
    fn missing_wavs_skip_the_overlays_with_a_note() {
        let dir = tempfile::tempdir().unwrap();
        write_csvs(dir.path());
        let sut = generate(&options(dir.path())).unwrap();
        assert_eq!(sut.written.len(), 2);
        assert!(is_png(&dir.path().join(LEARNING_CURVE.file_name)));
        assert!(!dir.path().join(WAVEFORM_OVERLAY.file_name).exists());
        assert!(!dir.path().join(ONSET_OVERLAY.file_name).exists());
        assert!(
            sut.notes
                .iter()
                .any(|n| n.starts_with("overlay figures skipped")),
            "{:?}",
            sut.notes
        );
        let report = std::fs::read_to_string(dir.path().join(REPORT_MD)).unwrap();
        assert!(
            report.contains("skipped: needs `reference.wav`"),
            "{report}"
        );
        assert!(report.contains("no `eval.json`"), "{report}");
    }

    #[test]
    fn a_reference_without_generated_clips_still_skips_the_overlays() {
        let dir = tempfile::tempdir().unwrap();
        write_csvs(dir.path());
        fixture::write_wav(
            &dir.path().join("reference.wav"),
            &fixture::taps(&[0.3], 0.5),
        );
        let sut = generate(&options(dir.path())).unwrap();
        assert_eq!(sut.written.len(), 2);
        assert!(!dir.path().join(WAVEFORM_OVERLAY.file_name).exists());
    }

    #[test]
    fn updates_without_policy_versions_give_a_curve_without_markers_and_a_note() {
        let dir = tempfile::tempdir().unwrap();
        write_csvs(dir.path());
        std::fs::write(dir.path().join("updates.csv"), "update\n1\n2\n").unwrap();
        let sut = generate(&options(dir.path())).unwrap();
        assert!(is_png(&dir.path().join(LEARNING_CURVE.file_name)));
        assert!(
            sut.notes.iter().any(|n| n.contains("no update markers")),
            "{:?}",
            sut.notes
        );
        let report = std::fs::read_to_string(dir.path().join(REPORT_MD)).unwrap();
        assert!(report.contains("| PPO updates | 2 |"), "{report}");
    }

    #[test]
    fn a_missing_run_directory_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("no-such-run");
        let err = generate(&options(&missing)).unwrap_err();
        assert!(
            matches!(err, ReportError::RunDirMissing(ref p) if *p == missing),
            "{err}"
        );
        assert!(err.to_string().contains("does not exist"));
    }

    #[test]
    fn a_run_directory_without_episodes_csv_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("updates.csv"), "update\n").unwrap();
        let err = generate(&options(dir.path())).unwrap_err();
        assert!(matches!(err, ReportError::EpisodesMissing(_)), "{err}");
        assert!(err.to_string().contains("episodes.csv"));
    }

    #[test]
    fn an_episodes_csv_with_only_a_header_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        crate::metrics::EpisodeLog::open(
            &dir.path().join("episodes.csv"),
            shared::msg::SuccessCriterion::SOUNDTAP,
        )
        .unwrap();
        let err = generate(&options(dir.path())).unwrap_err();
        assert!(matches!(err, ReportError::NoEpisodes(_)), "{err}");
    }

    #[test]
    fn a_figure_that_cannot_be_written_is_a_plot_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        write_csvs(dir.path());
        std::fs::create_dir(dir.path().join(LEARNING_CURVE.file_name)).unwrap();
        let err = generate(&options(dir.path())).unwrap_err();
        assert!(matches!(err, ReportError::Plot { .. }), "{err}");
        assert!(err.to_string().contains(LEARNING_CURVE.file_name), "{err}");
    }

    #[test]
    fn a_corrupt_reference_wav_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        write_csvs(dir.path());
        write_wavs(dir.path());
        std::fs::write(dir.path().join("reference.wav"), b"not a wav").unwrap();
        let err = generate(&options(dir.path())).unwrap_err();
        assert!(matches!(err, ReportError::Wav(_)), "{err}");
        assert!(err.to_string().contains("reference.wav"), "{err}");
    }
}
