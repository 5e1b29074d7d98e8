//! `rt-controller calibrate --real FILE.wav... [--sim-speed RAD_S] [--seed N]`: simulated single
//! and double taps in the nominal world (at the reference session's recorder gain) against real recordings, figure by figure; simulated
//! values outside the real range (widened by the documented tolerance) are marked `*`.
//! `--sim-settings FILE` calibrates another world (a TOML of simulator settings).

use std::path::PathBuf;

use crate::sim::SAMPLE_RATE_HZ;
use crate::sim::calibration::{CalibrationReport, FIGURE_NAMES, TOLERANCE, analyse};
use crate::sim::episode::{CALIBRATION_SPEED_RAD_S, calibration_clips, calibration_world};
use anyhow::Context;
use clap::Args;
use shared::config::sim::SimSettings;

/// Arguments of `calibrate`.
#[derive(Debug, Args)]
pub struct CalibrateArgs {
    /// Real recordings of taps on the pad (WAV).
    #[arg(long, num_args = 1.., required = true)]
    real: Vec<PathBuf>,
    /// Speed of the simulated strokes (rad/s).
    #[arg(long, default_value_t = CALIBRATION_SPEED_RAD_S)]
    sim_speed: f64,
    /// Seed of the simulated world.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// A TOML file of simulator settings (`sim` section contents) instead of the nominal world.
    #[arg(long)]
    sim_settings: Option<PathBuf>,
}

/// Runs `calibrate`.
pub fn run(args: &CalibrateArgs) -> anyhow::Result<()> {
    let mut report = CalibrationReport::default();
    for path in &args.real {
        let clip = shared::wav::load_wav(path)?;
        let figures = analyse(&clip.samples, SAMPLE_RATE_HZ)
            .with_context(|| format!("analysing {}", path.display()))?;
        let label = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        report.real.push((label, figures));
    }
    let settings = match &args.sim_settings {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            let settings: SimSettings =
                toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
            settings.validate()?;
            settings
        }
        None => calibration_world(),
    };
    for (label, samples) in
        calibration_clips(&settings, args.sim_speed, args.seed).context("simulating taps")?
    {
        let figures =
            analyse(&samples, SAMPLE_RATE_HZ).with_context(|| format!("analysing {label}"))?;
        report.sim.push((label, figures));
    }
    println!("{}", report.render(&TOLERANCE));
    let deviations = report.deviations(&TOLERANCE);
    if deviations.is_empty() {
        println!("every simulated figure lies inside the real range (tolerance included)");
    }
    for d in deviations {
        let name = FIGURE_NAMES.get(d.figure).copied().unwrap_or("?");
        println!(
            "* {}: {} = {:.1}, real {:.1}..{:.1}",
            d.clip, name, d.value, d.range.0, d.range.1
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_recording_with_a_nan_sample_is_refused_as_every_command_refuses_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("nan.wav");
        let spec = hound::WavSpec {
            channels: 1,
            sample_rate: 44_100,
            bits_per_sample: 32,
            sample_format: hound::SampleFormat::Float,
        };
        let mut writer = hound::WavWriter::create(&path, spec).unwrap();
        for n in 0..44_100 {
            writer
                .write_sample(if n == 100 { f32::NAN } else { 0.0 })
                .unwrap();
        }
        writer.finalize().unwrap();
        let args = CalibrateArgs {
            real: vec![path.clone()],
            sim_speed: CALIBRATION_SPEED_RAD_S,
            seed: 1,
            sim_settings: None,
        };
        let err = run(&args).unwrap_err();
        let loader = shared::wav::load_wav(&path).unwrap_err();
        assert_eq!(err.to_string(), loader.to_string());
        assert!(err.to_string().contains("not finite at frame 100"), "{err}");
    }
}
