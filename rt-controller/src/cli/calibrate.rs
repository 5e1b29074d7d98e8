//! `rt-controller calibrate`: the simulator against a lab's recordings.
//!
//! Without `--fit`, simulated single and double taps are compared with the recordings figure
//! by figure (values outside the real range, widened by the documented tolerance, marked `*`),
//! then each recording of one or two taps with the simulated tap of its kind (residuals). The
//! world is the nominal one at the reference session's recorder gain (`CALIBRATION_GAIN_DB`),
//! or that of a settings file (`--config`, such as one `--fit` wrote).
//! `--fit --out FILE` fits the recorder gain, the pad's T60 scale and its frequency scale to
//! the recordings (`sim::calibration_fit`), prints the fit's residuals and those of held-out
//! recordings (`--check`), and writes the fit as a settings file for `train --config`.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use shared::config::sim::SimSettings;

use super::options::SettingsArgs;
use super::progress::terminal_bar;
use crate::sim::SAMPLE_RATE_HZ;
use crate::sim::calibration::analyse;
use crate::sim::calibration_fit::{
    FitError, MAX_EVALUATIONS, Recording, TapFigures, TapOptions, fit, lab_world,
};
use crate::sim::calibration_report::{comparison_report, fit_report, fitted_settings_file};
use crate::sim::episode::{CALIBRATION_SPEED_RAD_S, calibration_world};

/// Arguments of `calibrate`.
#[derive(Debug, Args)]
#[command(
    about = "Compare simulated taps with real recordings, or fit the simulator to them",
    long_about = "Compare simulated taps with real recordings, or fit the simulator to them.\n\n\
        Without --fit: the scripted single and double taps, simulated in the nominal world at \
        the reference session's recorder gain (3 dB over nominal) or in the world of --config, \
        against the recordings' figures (band shares, centroid, fall 20 dB, decay T60, peak, \
        level, floor); values outside the real range widened by the tolerance are marked *. \
        Each recording of one or two taps is then compared with the simulated tap of its kind.\n\n\
        With --fit --out FILE: least squares over the figures that identify them fits the \
        recorder gain (from the level; written as sim.reference_gain_db), the pad's T60 scale \
        (from the decay T60; sim.pad.t60_scale) and its frequency scale (from the centroid; \
        sim.pad.freq_scale), from the default preset's values and within its spans, and writes them as a settings \
        file for `train --config`. Everything else keeps the default preset's value: the band \
        shares mix the contact pulse, attack noise and mode levels; a hot recording's peak is \
        clipped; the floor is set after the gain; the room's tail is too far under the tap to \
        be told from the pad's decay; the finger leaves no figure. --check FILE... reports the \
        fitted world's residuals on held-out recordings."
)]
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
    /// A settings file (as `train --config` takes) whose simulated world is compared instead of
    /// the nominal one.
    #[arg(long, value_name = "FILE", conflicts_with = "fit")]
    config: Option<PathBuf>,
    /// Fits the recorder gain, T60 scale and frequency scale to the recordings (needs --out).
    #[arg(long, requires = "out")]
    fit: bool,
    /// Where --fit writes its settings file.
    #[arg(long, value_name = "FILE.toml", requires = "fit")]
    out: Option<PathBuf>,
    /// Held-out recordings the fitted world is checked on (not fitted to).
    #[arg(long, value_name = "FILE", num_args = 1.., requires = "fit")]
    check: Vec<PathBuf>,
}

/// Runs `calibrate`.
pub fn run(args: &CalibrateArgs) -> anyhow::Result<()> {
    let taps = TapOptions {
        speed_rad_s: args.sim_speed,
        seed: args.seed,
    };
    match &args.out {
        Some(out) if args.fit => run_fit(args, taps, out),
        _ => run_compare(args, taps),
    }
}

/// A recording's label (its file stem) and samples at [`SAMPLE_RATE_HZ`], through the loader
/// every command uses (validated, mono, 44.1 kHz).
fn read(path: &Path) -> anyhow::Result<(String, Vec<f32>)> {
    let label = path.file_stem().unwrap_or_default().to_string_lossy();
    Ok((label.into_owned(), shared::wav::load_wav(path)?.samples))
}

fn recordings(paths: &[PathBuf]) -> anyhow::Result<Vec<Recording>> {
    paths
        .iter()
        .map(|path| {
            let (label, samples) = read(path)?;
            Ok(Recording::new(&label, &samples, SAMPLE_RATE_HZ)?)
        })
        .collect()
}

fn run_compare(args: &CalibrateArgs, taps: TapOptions) -> anyhow::Result<()> {
    let world = match &args.config {
        Some(path) => {
            let settings = SettingsArgs {
                config: Some(path.clone()),
                ..SettingsArgs::default()
            }
            .load()?;
            lab_world(&settings.sim)
        }
        None => calibration_world(),
    };
    let sim = TapFigures::simulate(&world, taps.speed_rad_s, taps.seed)?;
    let mut real = Vec::new();
    let mut comparable = Vec::new();
    for path in &args.real {
        let (label, samples) = read(path)?;
        match Recording::new(&label, &samples, SAMPLE_RATE_HZ) {
            Ok(recording) => {
                real.push((recording.label.clone(), recording.figures));
                comparable.push(recording);
            }
            Err(FitError::Kind { label, beats }) => {
                let figures = analyse(&samples, SAMPLE_RATE_HZ)
                    .with_context(|| format!("analysing {}", path.display()))?;
                println!("{label}: {beats} taps, so only in the table, without residuals");
                real.push((label, figures));
            }
            Err(err) => return Err(err.into()),
        }
    }
    println!("{}", comparison_report(&sim, &real, &comparable));
    Ok(())
}

fn run_fit(args: &CalibrateArgs, taps: TapOptions, out: &Path) -> anyhow::Result<()> {
    let fit_set = recordings(&args.real)?;
    let held_out = recordings(&args.check)?;
    let bar = terminal_bar(
        Some(MAX_EVALUATIONS as u64 + 1),
        "[{elapsed}] fitting: {pos} simulations (at most {len})",
    );
    let fitted = fit(&SimSettings::default(), &fit_set, taps, &mut || {
        if let Some(bar) = &bar {
            bar.inc(1);
        }
    })
    .context("fitting the simulator")?;
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
    println!("{}", fit_report(&fitted, &fit_set, &held_out));
    let text = fitted_settings_file(&fitted, &fit_set, taps)?;
    std::fs::write(out, text).with_context(|| format!("writing {}", out.display()))?;
    println!(
        "\nwrote {0}: train with `rt-controller train --config {0}`, compare again with \
         `rt-controller calibrate --config {0} --real FILE...`",
        out.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::script::TapKind;
    use crate::sim::calibration_fit::FitParams;
    use crate::sim::episode::record_scripted;

    #[test]
    fn a_fit_writes_a_settings_file_that_train_config_loads_with_the_fitted_values() {
        let dir = tempfile::tempdir().unwrap();
        let truth = FitParams {
            gain_db: 2.5,
            t60_scale: 1.5,
            freq_scale: 0.95,
        };
        let world = lab_world(&truth.applied_to(&SimSettings::default()));
        let real: Vec<PathBuf> = [(TapKind::Single, "single"), (TapKind::Double, "double")]
            .into_iter()
            .map(|(kind, name)| {
                let (clip, _) = record_scripted(&world, 1, kind, CALIBRATION_SPEED_RAD_S).unwrap();
                let path = dir.path().join(format!("{name}.wav"));
                shared::wav::write_mono_i16(&path, &clip.samples, 44_100).unwrap();
                path
            })
            .collect();
        let out = dir.path().join("fitted.toml");
        let args = CalibrateArgs {
            real: real.clone(),
            sim_speed: CALIBRATION_SPEED_RAD_S,
            seed: 1,
            config: None,
            fit: true,
            out: Some(out.clone()),
            check: real,
        };
        run(&args).unwrap();
        let sut = SettingsArgs {
            config: Some(out),
            ..SettingsArgs::default()
        }
        .load()
        .unwrap();
        let fitted = FitParams::of(&sut.sim);
        let recovered = (fitted.gain_db - truth.gain_db).abs() < 0.75
            && (fitted.t60_scale / truth.t60_scale - 1.0).abs() < 0.2
            && (fitted.freq_scale / truth.freq_scale - 1.0).abs() < 0.03;
        assert!(recovered, "{fitted:?}");
        let untouched = shared::config::Settings {
            sim: fitted.applied_to(&SimSettings::default()),
            ..shared::config::Settings::default()
        };
        assert_eq!(sut, untouched);
    }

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
            config: None,
            fit: false,
            out: None,
            check: Vec::new(),
        };
        let err = run(&args).unwrap_err();
        let loader = shared::wav::load_wav(&path).unwrap_err();
        assert_eq!(err.to_string(), loader.to_string());
        assert!(err.to_string().contains("not finite at frame 100"), "{err}");
    }
}
