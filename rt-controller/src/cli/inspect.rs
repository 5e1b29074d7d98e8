//! `rt-controller inspect FILE.wav`: what soundtap hears in a WAV file.
//!
//! Text (default): sample rate, length, peak level, noise floor, librosa's onsets, soundtap's
//! beats and any load notes. `--json`: one JSON object with librosa's field names
//! (`onset_env`, `onset_frames`, `onset_times`, `rms_db`) plus `beat_count`, `beat_times`,
//! `peak_dbfs`, `sample_rate_hz` and `n_samples`; notes then go to stderr. `--plot FILE.png`
//! also draws the waveform and the onset envelope with onsets and beats marked.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use serde::Serialize;
use shared::plot::{ClipTrace, Panel, draw_figure};

use super::AnalysedClip;

/// Arguments of `inspect`.
#[derive(Debug, Clone, clap::Args)]
#[command(
    about = "Print a WAV file's sound features: onsets, beats, peak level",
    long_about = "Print a WAV file's sound features as soundtap computes them for rewards: \
                  librosa 0.11's onset strength and onsets, soundtap's beat count (onsets with a \
                  real rise in level), peak level and per-frame RMS. The whole file is analysed. \
                  Stereo files are averaged to mono and other sample rates resampled to 44.1 kHz; \
                  both are reported."
)]
pub struct Args {
    /// The WAV file (16, 24 or 32-bit integer, or 32-bit float; any channel count and rate).
    pub file: PathBuf,
    /// Print one JSON object (librosa's field names) instead of text.
    #[arg(long)]
    pub json: bool,
    /// Also draw the waveform and onset envelope, onsets and beats marked, into this PNG.
    #[arg(long, value_name = "FILE.png")]
    pub plot: Option<PathBuf>,
}

/// The `--json` object.
#[derive(Debug, Serialize)]
struct InspectJson<'a> {
    sample_rate_hz: u32,
    n_samples: usize,
    onset_env: &'a [f64],
    onset_frames: &'a [usize],
    onset_times: &'a [f64],
    rms_db: &'a [f64],
    beat_count: usize,
    beat_times: &'a [f64],
    peak_dbfs: f64,
}

/// Runs `inspect`, writing the report to stdout (and notes to stderr with `--json`).
pub fn run(args: &Args) -> anyhow::Result<()> {
    let stdout = std::io::stdout();
    let stderr = std::io::stderr();
    run_to(args, &mut stdout.lock(), &mut stderr.lock())
}

/// Runs `inspect` with explicit output streams.
pub fn run_to(args: &Args, out: &mut dyn Write, err: &mut dyn Write) -> anyhow::Result<()> {
    let clip = AnalysedClip::from_file(&args.file)?;
    if args.json {
        clip.write_notes(err)?;
        write_json(&clip, out)?;
    } else {
        write_text(args, &clip, out)?;
    }
    if let Some(png) = &args.plot {
        let title = args.file.display().to_string();
        let label = args
            .file
            .file_name()
            .map_or_else(|| title.clone(), |name| name.to_string_lossy().into_owned());
        let trace = ClipTrace {
            label: &label,
            samples: &clip.loaded.samples,
            features: &clip.features,
        };
        draw_figure(
            png,
            &title,
            &[Panel::Waveform, Panel::OnsetEnvelope],
            &[trace],
        )
        .with_context(|| format!("cannot draw the plot `{}`", png.display()))?;
        let sink: &mut dyn Write = if args.json { err } else { out };
        writeln!(sink, "plot:        {}", png.display())?;
    }
    Ok(())
}

fn write_json(clip: &AnalysedClip, out: &mut dyn Write) -> anyhow::Result<()> {
    let f = &clip.features;
    let json = InspectJson {
        sample_rate_hz: f.sample_rate_hz,
        n_samples: f.len_samples,
        onset_env: &f.onset_env,
        onset_frames: &f.onset_frames,
        onset_times: &f.onset_times_s,
        rms_db: &f.rms_db,
        beat_count: f.beat_count(),
        beat_times: &f.beat_times_s,
        peak_dbfs: f.peak_dbfs,
    };
    serde_json::to_writer(&mut *out, &json)?;
    writeln!(out)?;
    Ok(())
}

fn seconds_list(times_s: &[f64]) -> String {
    if times_s.is_empty() {
        return "none".to_owned();
    }
    let list: Vec<String> = times_s.iter().map(|t| format!("{t:.3}")).collect();
    format!("{} s", list.join(", "))
}

fn write_text(args: &Args, clip: &AnalysedClip, out: &mut dyn Write) -> anyhow::Result<()> {
    let f = &clip.features;
    let source = &clip.loaded.source;
    writeln!(out, "file:        {}", args.file.display())?;
    let encoding = if source.float { "float" } else { "integer" };
    writeln!(
        out,
        "format:      {} Hz, {} channel(s), {}-bit {encoding}",
        source.sample_rate_hz, source.channels, source.bits_per_sample
    )?;
    writeln!(
        out,
        "analysed at: {} Hz mono, {:.3} s ({} samples, {} frames of 512)",
        f.sample_rate_hz,
        f.duration_s(),
        f.len_samples,
        f.n_frames()
    )?;
    writeln!(out, "peak:        {:.2} dBFS", f.peak_dbfs)?;
    writeln!(
        out,
        "noise floor: {:.1} dBFS (20th percentile of 10 ms window levels)",
        f.noise_floor_dbfs
    )?;
    writeln!(
        out,
        "onsets:      {} (librosa onset_detect): {}",
        f.onset_frames.len(),
        seconds_list(&f.onset_times_s)
    )?;
    writeln!(
        out,
        "beats:       {} (onsets >= 6 dB above the floor and >= -50 dBFS): {}",
        f.beat_count(),
        seconds_list(&f.beat_times_s)
    )?;
    clip.write_notes(out)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::test_wav;

    fn run_capture(args: &Args) -> (anyhow::Result<()>, String, String) {
        let (mut out, mut err) = (Vec::new(), Vec::new());
        let result = run_to(args, &mut out, &mut err);
        (
            result,
            String::from_utf8(out).unwrap(),
            String::from_utf8(err).unwrap(),
        )
    }

    #[test]
    fn text_report_names_onsets_beats_and_level() {
        let dir = tempfile::tempdir().unwrap();
        let file = test_wav::write(
            dir.path(),
            "t.wav",
            44_100,
            1,
            &test_wav::taps(44_100, &[0.3]),
        );
        let sut = Args {
            file,
            json: false,
            plot: None,
        };
        let (result, out, err) = run_capture(&sut);
        result.unwrap();
        assert!(err.is_empty());
        assert!(
            out.contains("format:      44100 Hz, 1 channel(s), 16-bit integer"),
            "{out}"
        );
        assert!(out.contains("44100 samples, 87 frames"), "{out}");
        assert!(out.contains("beats:       1 "), "{out}");
        assert!(!out.contains("note:"), "{out}");
    }

    #[test]
    fn json_has_librosa_field_names_and_notes_go_to_stderr() {
        let dir = tempfile::tempdir().unwrap();
        let samples = test_wav::taps(48_000, &[0.2, 0.6]);
        let file = test_wav::write(dir.path(), "st.wav", 48_000, 2, &samples);
        let sut = Args {
            file,
            json: true,
            plot: None,
        };
        let (result, out, err) = run_capture(&sut);
        result.unwrap();
        let json: serde_json::Value = serde_json::from_str(&out).unwrap();
        for field in ["onset_env", "onset_frames", "onset_times", "rms_db"] {
            assert_eq!(
                json[field].as_array().map(Vec::is_empty),
                Some(false),
                "{field}"
            );
        }
        assert_eq!(json["beat_count"], 2);
        assert_eq!(json["n_samples"], 44_100);
        assert_eq!(json["onset_env"].as_array().map(Vec::len), Some(87));
        assert!(json["peak_dbfs"].as_f64().unwrap() < 0.0);
        assert!(
            err.contains("note: downmixed 2 channels to mono (mean)"),
            "{err}"
        );
        assert!(
            err.contains("note: resampled 48000 Hz to 44100 Hz"),
            "{err}"
        );
    }

    #[test]
    fn plot_option_writes_a_png() {
        let dir = tempfile::tempdir().unwrap();
        let file = test_wav::write(
            dir.path(),
            "p.wav",
            44_100,
            1,
            &test_wav::taps(44_100, &[0.3]),
        );
        let png = dir.path().join("p.png");
        let sut = Args {
            file,
            json: false,
            plot: Some(png.clone()),
        };
        let (result, out, _) = run_capture(&sut);
        result.unwrap();
        assert!(out.contains("plot:"), "{out}");
        assert!(std::fs::read(&png).unwrap().starts_with(b"\x89PNG"));
    }

    #[test]
    fn missing_file_is_an_error_naming_it() {
        let sut = Args {
            file: PathBuf::from("/no/such/tap.wav"),
            json: false,
            plot: None,
        };
        let (result, out, _) = run_capture(&sut);
        let message = format!("{:#}", result.unwrap_err());
        assert!(message.contains("/no/such/tap.wav"), "{message}");
        assert!(message.contains("No such file"), "{message}");
        assert!(out.is_empty());
    }
}
