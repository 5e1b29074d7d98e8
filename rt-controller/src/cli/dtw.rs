//! `rt-controller dtw A.wav B.wav`: how far apart two taps' onset envelopes are.
//!
//! Prints `{"dtw_norm": .., "path_length": ..}`: librosa's DTW of the two whole-file onset
//! strength envelopes, its end cost divided by the warping path's length (the mean absolute
//! envelope difference per aligned frame pair, in dB-flux units). Load notes go to stderr.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use serde::Serialize;
use shared::features::Dtw;

use super::AnalysedClip;

/// Arguments of `dtw`.
#[derive(Debug, Clone, clap::Args)]
#[command(
    about = "Print the normalised DTW distance between two WAV files' onset envelopes",
    long_about = "Print, as JSON, the normalised DTW distance between the onset strength \
                  envelopes of two WAV files (librosa 0.11's onset_strength and sequence.dtw): \
                  dtw_norm = accumulated cost / path_length, 0 for identical envelopes. This is \
                  the distance of the onset-strength reward."
)]
pub struct Args {
    /// First WAV file (rows of the DTW matrix).
    pub a: PathBuf,
    /// Second WAV file (columns of the DTW matrix).
    pub b: PathBuf,
}

#[derive(Debug, Serialize)]
struct DtwJson {
    dtw_norm: f64,
    path_length: usize,
}

/// Runs `dtw`, writing the JSON to stdout and load notes to stderr.
pub fn run(args: &Args) -> anyhow::Result<()> {
    let stdout = std::io::stdout();
    let stderr = std::io::stderr();
    run_to(args, &mut stdout.lock(), &mut stderr.lock())
}

/// Runs `dtw` with explicit output streams.
pub fn run_to(args: &Args, out: &mut dyn Write, err: &mut dyn Write) -> anyhow::Result<()> {
    let a = AnalysedClip::from_file(&args.a)?;
    let b = AnalysedClip::from_file(&args.b)?;
    for (path, clip) in [(&args.a, &a), (&args.b, &b)] {
        for note in &clip.loaded.notes {
            writeln!(err, "{}: note: {note}", path.display())?;
        }
    }
    let (env_a, env_b) = (&a.features.onset_env, &b.features.onset_env);
    let alignment = Dtw::checked_new(env_a.len(), env_b.len())
        .with_context(|| format!("comparing {} with {}", args.a.display(), args.b.display()))?
        .align(env_a, env_b)
        .context("DTW of the onset envelopes failed")?;
    let json = DtwJson {
        dtw_norm: alignment.dtw_norm,
        path_length: alignment.path_len,
    };
    serde_json::to_writer(&mut *out, &json)?;
    writeln!(out)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::test_wav;

    fn run_json(args: &Args) -> anyhow::Result<serde_json::Value> {
        let (mut out, mut err) = (Vec::new(), Vec::new());
        run_to(args, &mut out, &mut err)?;
        Ok(serde_json::from_slice(&out)?)
    }

    #[test]
    fn identical_files_are_zero_apart_on_the_diagonal() {
        let dir = tempfile::tempdir().unwrap();
        let a = test_wav::write(
            dir.path(),
            "a.wav",
            44_100,
            1,
            &test_wav::taps(44_100, &[0.3]),
        );
        let json = run_json(&Args { a: a.clone(), b: a }).unwrap();
        assert_eq!(json["dtw_norm"], 0.0);
        assert_eq!(json["path_length"], 87);
        assert_eq!(json.as_object().map(|o| o.len()), Some(2));
    }

    #[test]
    fn different_taps_are_apart() {
        let dir = tempfile::tempdir().unwrap();
        let a = test_wav::write(
            dir.path(),
            "a.wav",
            44_100,
            1,
            &test_wav::taps(44_100, &[0.3]),
        );
        let b = test_wav::write(
            dir.path(),
            "b.wav",
            44_100,
            1,
            &test_wav::taps(44_100, &[0.2, 0.6]),
        );
        let json = run_json(&Args { a, b }).unwrap();
        assert!(json["dtw_norm"].as_f64().unwrap() > 0.1, "{json}");
        assert!(json["path_length"].as_u64().unwrap() >= 87);
    }

    #[test]
    fn missing_second_file_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let a = test_wav::write(
            dir.path(),
            "a.wav",
            44_100,
            1,
            &test_wav::taps(44_100, &[0.3]),
        );
        let err = run_json(&Args {
            a,
            b: dir.path().join("gone.wav"),
        })
        .unwrap_err();
        assert!(format!("{err:#}").contains("gone.wav"), "{err:#}");
    }

    #[test]
    fn two_minute_long_files_are_refused_with_the_size_named_instead_of_aborting() {
        let dir = tempfile::tempdir().unwrap();
        let minute: Vec<f32> = (0..60)
            .flat_map(|_| test_wav::taps(44_100, &[0.3]))
            .collect();
        let a = test_wav::write(dir.path(), "a.wav", 44_100, 1, &minute);
        let b = test_wav::write(dir.path(), "b.wav", 44_100, 1, &minute);
        let err = run_json(&Args { a, b }).unwrap_err();
        let message = format!("{err:#}");
        assert!(
            message.contains("DTW of 5168 x 5168 frames needs 26708224 cells")
                && message.contains("over the limit of 16777216 cells"),
            "{message}"
        );
        assert!(
            message.contains("a.wav") && message.contains("b.wav"),
            "{message}"
        );
    }
}
