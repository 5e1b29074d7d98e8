//! `rt-controller synthesize-reference`: a human reference tap, 1 s, 44.1 kHz, 16-bit mono,
//! synthesised in the nominal simulated world.
//!
//! - `--kind single|double`: the project's own taps. The bundled `references/single_tap.wav` and
//!   `references/double_tap.wav` are these with `--seed 1`.
//! - `--times T,... [--levels DB,...]`: beats at the given attack times and levels (dB against
//!   a firm tap, the bundled single), checked against what the simulated hand can play.
//! - `--beats N`: N beats drawn from the settings' `[generator]` spans for `--seed`.

use std::path::PathBuf;

use anyhow::Context;
use clap::{ArgGroup, Args};

use super::options::{Preset, SettingsArgs};
use crate::script::TapKind;
use crate::sim::generated::{BeatRules, GeneratedBeat};
use crate::sim::{SAMPLE_RATE_HZ, reference};

/// Arguments of `synthesize-reference`.
#[derive(Debug, Args)]
#[command(group(ArgGroup::new("what").required(true).args(["kind", "times", "beats"])))]
pub struct SynthesizeArgs {
    /// One of the project's own taps: single or double.
    #[arg(long)]
    kind: Option<TapKind>,
    /// Attack times of the beats (s, comma-separated, increasing), e.g. 0.25,0.6,0.9. Each gap
    /// must be at least the hand's stroke (out to the pad and back at the velocity limit, plus
    /// the motor lag).
    #[arg(long, value_delimiter = ',', value_name = "S,...")]
    times: Option<Vec<f64>>,
    /// Level of each beat in `--times` against a firm tap, the bundled single (dB,
    /// comma-separated; one per time) [default: 0 for every beat].
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "DB,...",
        allow_negative_numbers = true,
        requires = "times"
    )]
    levels: Option<Vec<f64>>,
    /// Draws this many beats (1 to 4) from the settings' `[generator]` spans for `--seed`.
    #[arg(long, value_name = "N")]
    beats: Option<usize>,
    /// Seed of the room and noise, and of the drawn beats.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output WAV file.
    #[arg(long)]
    out: PathBuf,
    /// Settings file (TOML) whose hand, episode and `[generator]` spans the beats are held to;
    /// keys it leaves out take the values of its base preset.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// A built-in preset instead of a file [default: default]; with `--config`, the base of a
    /// file that names none.
    #[arg(long, value_enum)]
    preset: Option<Preset>,
    /// Holds the beats to every drawn rig of the settings' spans (the farthest pad, the slowest
    /// motor) instead of the nominal rig.
    #[arg(long)]
    draw_rig: bool,
}

/// Runs `synthesize-reference`.
pub fn run(args: &SynthesizeArgs) -> anyhow::Result<()> {
    let samples = match (args.kind, &args.times, args.beats) {
        (Some(kind), _, _) => reference::synthesize(kind, args.seed),
        (None, times, beats) => {
            let settings = SettingsArgs {
                config: args.config.clone(),
                preset: args.preset,
                draw_rig: args.draw_rig,
                ..SettingsArgs::default()
            }
            .load()?;
            let rules = BeatRules::new(&settings);
            let drawn = match (times, beats) {
                (Some(times), _) => {
                    let given = given_beats(times, args.levels.as_deref())?;
                    rules
                        .check(&given)
                        .context("the simulated hand cannot play these beats")?;
                    given
                }
                (None, Some(beats)) => rules.draw(&settings.generator, beats, args.seed)?,
                (None, None) => anyhow::bail!("give --kind, --times or --beats"),
            };
            for (i, beat) in drawn.iter().enumerate() {
                println!(
                    "beat {}: attack {:.3} s, level {:+.1} dB",
                    i + 1,
                    beat.onset_s,
                    beat.level_db
                );
            }
            reference::synthesize_beats(&drawn, args.seed)
        }
    };
    shared::wav::write_mono_i16(&args.out, &reference::to_float(&samples), SAMPLE_RATE_HZ)?;
    println!("wrote {}", args.out.display());
    Ok(())
}

/// The beats of `--times` and `--levels` (0 dB each when no levels are given).
fn given_beats(times: &[f64], levels: Option<&[f64]>) -> anyhow::Result<Vec<GeneratedBeat>> {
    let levels = match levels {
        Some(levels) if levels.len() != times.len() => anyhow::bail!(
            "{} times but {} levels: give one level per time",
            times.len(),
            levels.len()
        ),
        Some(levels) => levels.to_vec(),
        None => vec![0.0; times.len()],
    };
    Ok(times
        .iter()
        .zip(levels)
        .map(|(&onset_s, level_db)| GeneratedBeat { onset_s, level_db })
        .collect())
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(flatten)]
        args: SynthesizeArgs,
    }

    fn parse(extra: &[&str], out: &std::path::Path) -> SynthesizeArgs {
        let mut argv = vec!["synthesize-reference", "--out", out.to_str().unwrap()];
        argv.extend_from_slice(extra);
        Cli::try_parse_from(argv).unwrap().args
    }

    #[test]
    fn given_times_and_levels_write_a_clip_of_that_many_beats() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("triple.wav");
        run(&parse(
            &["--times", "0.2,0.45,0.7", "--levels", "0,-2,-4"],
            &out,
        ))
        .unwrap();
        let clip = crate::cli::AnalysedClip::from_file(&out).unwrap();
        assert_eq!(clip.loaded.samples.len(), 44_100);
        assert_eq!(
            clip.features.onset_times_s.len(),
            3,
            "{:?}",
            clip.features.onset_times_s
        );
    }

    #[test]
    fn a_gap_the_hand_cannot_play_writes_nothing_and_says_why() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("fast.wav");
        let err = run(&parse(&["--times", "0.25,0.3"], &out)).unwrap_err();
        assert!(
            format!("{err:#}").contains("less than the hand's stroke"),
            "{err:#}"
        );
        assert!(!out.exists());
    }

    #[test]
    fn with_draw_rig_a_gap_is_held_to_the_farthest_pad_and_slowest_motor() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("double.wav");
        run(&parse(&["--times", "0.25,0.42"], &out)).unwrap();
        let err = run(&parse(&["--times", "0.25,0.42", "--draw-rig"], &out)).unwrap_err();
        assert!(format!("{err:#}").contains("0.231 s"), "{err:#}");
    }

    #[test]
    fn levels_must_pair_with_times() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("x.wav");
        let err = run(&parse(&["--times", "0.25,0.6", "--levels", "0"], &out)).unwrap_err();
        assert!(err.to_string().contains("2 times but 1 levels"), "{err}");
    }

    #[test]
    fn drawn_beats_are_the_same_for_a_seed() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a.wav"), dir.path().join("b.wav"));
        run(&parse(&["--beats", "2", "--seed", "9"], &a)).unwrap();
        run(&parse(&["--beats", "2", "--seed", "9"], &b)).unwrap();
        assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    }

    #[test]
    fn kind_times_and_beats_exclude_each_other() {
        let argv = ["x", "--out", "o.wav", "--kind", "single", "--beats", "2"];
        assert!(Cli::try_parse_from(argv).is_err());
        assert!(Cli::try_parse_from(["x", "--out", "o.wav"]).is_err());
    }
}
