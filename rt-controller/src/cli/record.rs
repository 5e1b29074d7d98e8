//! `rt-controller record`: a reference tap from the microphone. [`RecordArgs`] are the options,
//! [`run`] records and writes the WAV, [`RecordSummary`] is what it reports.
//!
//! # What happens
//!
//! 1. The input opens at 44.1 kHz (see [`crate::audio::cpal_source`]) and starts at once, so
//!    the countdown already shows the room's level.
//! 2. After `--countdown-s`, the command listens ([`crate::audio::recording::record`]) for
//!    `--listen-s` (by default the clip length plus 2 s with `--trim tap`, the clip length with
//!    `--trim start`), with a live peak meter and a clipping warning on stderr.
//! 3. The clip of `--duration-s` is cut out:
//!    - `--trim tap` (default): it starts `--pre-roll-s` (0.25 s, like the human references whose
//!      first onset lies at 0.255 s) before the tap's onset. The onset is the first sample
//!      reaching a tenth (-20 dB) of the loudest sample; a clip that would run past the end is
//!      moved earlier.
//!    - `--trim start`: the first `--duration-s` after the countdown.
//! 4. The clip is written as 16-bit 44.1 kHz mono WAV, and the peak level, length and any
//!    clipped samples or lost audio are printed.

use std::path::PathBuf;

use anyhow::{Context, ensure};

use crate::audio::cpal_source::{CpalMicrophone, CpalSettings, SAMPLE_RATE_HZ};
use crate::audio::recording::{TakeObserver, TakeTiming, record};
use crate::audio::take::{CLIP_LEVEL, Trim, meter_line, peak_dbfs};
use crate::clock::MonotonicClock;

/// Options of `record`.
#[derive(Debug, Clone, clap::Args)]
pub struct RecordArgs {
    /// Output WAV file (16-bit, 44.1 kHz, mono).
    #[arg(long)]
    pub out: PathBuf,
    /// Input device: a substring of its name or id (see `devices`); the default input if absent.
    #[arg(long)]
    pub device: Option<String>,
    /// Length of the saved clip (s).
    #[arg(long, default_value_t = 1.0)]
    pub duration_s: f64,
    /// Countdown before listening starts (s).
    #[arg(long, default_value_t = 3.0)]
    pub countdown_s: f64,
    /// How long to listen after the countdown (s) [default: duration + 2 with `--trim tap`,
    /// duration with `--trim start`].
    #[arg(long)]
    pub listen_s: Option<f64>,
    /// Where the clip starts.
    #[arg(long, value_enum, default_value_t = Trim::Tap)]
    pub trim: Trim,
    /// With `--trim tap`: audio kept before the onset (s).
    #[arg(long, default_value_t = 0.25)]
    pub pre_roll_s: f64,
}

/// What was recorded.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordSummary {
    /// The WAV written.
    pub out: PathBuf,
    /// The input used.
    pub device: String,
    /// Clip length (s).
    pub length_s: f64,
    /// Peak level of the clip (dBFS; -inf for silence).
    pub peak_dbfs: f32,
    /// Samples in the clip at or above full scale.
    pub clipped_samples: usize,
    /// Onset of the tap inside the clip (s), with `--trim tap`.
    pub onset_s: Option<f64>,
    /// Audio blocks lost while listening (the recording has gaps if this is not 0).
    pub lost_blocks: u64,
}

/// A peak below this suggests nothing was heard (dBFS).
const QUIET_PEAK_DBFS: f32 = -40.0;

impl RecordArgs {
    /// The listening time after defaults (s).
    pub fn listen_s(&self) -> f64 {
        self.listen_s.unwrap_or(match self.trim {
            Trim::Tap => self.duration_s + 2.0,
            Trim::Start => self.duration_s,
        })
    }

    /// Checks the options against each other.
    pub fn validate(&self) -> anyhow::Result<()> {
        let in_range = |v: f64, lo: f64, hi: f64| v.is_finite() && v >= lo && v <= hi;
        ensure!(
            in_range(self.duration_s, 0.01, 60.0),
            "--duration-s must lie in [0.01, 60], got {}",
            self.duration_s
        );
        ensure!(
            in_range(self.countdown_s, 0.0, 60.0),
            "--countdown-s must lie in [0, 60], got {}",
            self.countdown_s
        );
        let listen_s = self.listen_s();
        ensure!(
            in_range(listen_s, self.duration_s, 120.0),
            "--listen-s must lie in [duration ({}), 120], got {listen_s}",
            self.duration_s
        );
        ensure!(
            self.pre_roll_s.is_finite()
                && self.pre_roll_s >= 0.0
                && self.pre_roll_s < self.duration_s,
            "--pre-roll-s must lie in [0, duration), got {}",
            self.pre_roll_s
        );
        Ok(())
    }
}

/// Prints a meter line in place on stderr.
fn show_meter(prefix: &str, samples: &[f32]) {
    if samples.is_empty() {
        return;
    }
    let clipped = samples.iter().any(|s| s.abs() >= CLIP_LEVEL);
    eprint!("\r{prefix} {}   ", meter_line(peak_dbfs(samples), clipped));
}

/// The live meter on stderr: the countdown, then the listening level.
struct Meter;

impl TakeObserver for Meter {
    fn countdown(&mut self, left_s: f64, tick: &[f32]) {
        show_meter(&format!("tap in {:.0} s", left_s.ceil()), tick);
    }

    fn listening_starts(&mut self) {
        eprintln!("\nTap now!");
    }

    fn listening(&mut self, tick: &[f32]) {
        show_meter("listening", tick);
    }
}

/// Records, trims and writes the clip; prints progress on stderr and the summary on stdout.
pub fn run(args: &RecordArgs) -> anyhow::Result<RecordSummary> {
    args.validate()?;
    let settings = CpalSettings {
        device: args.device.clone(),
        ..CpalSettings::default()
    };
    let mut mic = CpalMicrophone::open(&settings).context("opening the microphone")?;
    let device = mic.device_label().to_owned();
    eprintln!("Recording from {device}");
    let timing = TakeTiming {
        countdown_s: args.countdown_s,
        listen_s: args.listen_s(),
    };
    let capture = record(&mut mic, &mut MonotonicClock, timing, &mut Meter)?;
    eprintln!();
    let clip = capture.cut(args.trim, args.duration_s, args.pre_roll_s)?;
    shared::wav::write_mono_i16(&args.out, clip.samples, capture.sample_rate_hz)?;

    let summary = RecordSummary {
        out: args.out.clone(),
        device,
        length_s: clip.samples.len() as f64 / f64::from(capture.sample_rate_hz),
        peak_dbfs: peak_dbfs(clip.samples),
        clipped_samples: clip
            .samples
            .iter()
            .filter(|s| s.abs() >= CLIP_LEVEL)
            .count(),
        onset_s: clip.onset_s,
        lost_blocks: capture.lost_blocks,
    };
    print_summary(&summary);
    Ok(summary)
}

fn print_summary(summary: &RecordSummary) {
    println!("wrote {}", summary.out.display());
    println!(
        "  length   {:.3} s (16-bit, {SAMPLE_RATE_HZ} Hz, mono)",
        summary.length_s
    );
    println!("  peak     {:.1} dBFS", summary.peak_dbfs);
    if let Some(onset_s) = summary.onset_s {
        println!("  onset    {onset_s:.3} s into the clip");
    }
    if summary.clipped_samples > 0 {
        println!(
            "  warning: {} samples clipped; lower the input gain and record again",
            summary.clipped_samples
        );
    }
    if summary.peak_dbfs < QUIET_PEAK_DBFS {
        println!("  warning: the peak is very low; was the tap heard?");
    }
    if summary.lost_blocks > 0 {
        println!(
            "  warning: {} audio blocks were lost while listening; the clip may have gaps",
            summary.lost_blocks
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args() -> RecordArgs {
        RecordArgs {
            out: PathBuf::from("x.wav"),
            device: None,
            duration_s: 1.0,
            countdown_s: 3.0,
            listen_s: None,
            trim: Trim::Tap,
            pre_roll_s: 0.25,
        }
    }

    #[test]
    fn listen_time_defaults_depend_on_the_trim() {
        assert_eq!(args().listen_s(), 3.0);
        let start = RecordArgs {
            trim: Trim::Start,
            ..args()
        };
        assert_eq!(start.listen_s(), 1.0);
    }

    #[test]
    fn bad_options_are_rejected_naming_the_option() {
        type Spoil = fn(&mut RecordArgs);
        let cases: [(&str, Spoil); 5] = [
            ("--duration-s", |a| a.duration_s = 0.0),
            ("--duration-s", |a| a.duration_s = f64::NAN),
            ("--countdown-s", |a| a.countdown_s = -1.0),
            ("--listen-s", |a| a.listen_s = Some(0.5)),
            ("--pre-roll-s", |a| a.pre_roll_s = 1.0),
        ];
        for (option, spoil) in cases {
            let mut bad = args();
            spoil(&mut bad);
            let err = bad.validate().unwrap_err();
            assert!(err.to_string().contains(option), "{option}: {err}");
        }
        assert!(args().validate().is_ok());
    }
}
