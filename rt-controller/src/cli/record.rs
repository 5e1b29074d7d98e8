//! `rt-controller record`: a reference tap from the microphone. [`RecordArgs`] are the options,
//! [`run`] records and writes the WAV, [`RecordSummary`] is what it reports.
//!
//! # What happens
//!
//! 1. The input opens at 44.1 kHz (see [`crate::audio::cpal_source`]) and starts at once, so
//!    the countdown already shows the room's level.
//! 2. After `--countdown-s`, the command listens for `--listen-s` (by default the clip length
//!    plus 2 s with `--trim tap`, the clip length with `--trim start`), with a live peak meter and a
//!    clipping warning on stderr.
//! 3. The clip of `--duration-s` is cut out:
//!    - `--trim tap` (default): it starts `--pre-roll-s` (0.25 s, like the human references whose
//!      first onset lies at 0.255 s) before the tap's onset. The onset is the first sample
//!      reaching a tenth (-20 dB) of the loudest sample; a clip that would run past the end is
//!      moved earlier.
//!    - `--trim start`: the first `--duration-s` after the countdown.
//! 4. The clip is written as 16-bit 44.1 kHz mono WAV, and the peak level, length and any
//!    clipped samples or lost audio are printed.

use std::path::PathBuf;

use anyhow::{Context, bail, ensure};

use crate::audio::AudioSource;
use crate::audio::cpal_source::{CpalMicrophone, CpalSettings, SAMPLE_RATE_HZ};
use crate::audio::take::{CLIP_LEVEL, Trim, meter_line, peak_dbfs, select_clip};
use crate::clock::{Clock, MonotonicClock};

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
/// Meter refresh and drain period (ns).
const TICK_NS: u64 = 50_000_000;
/// Listening gives up when no audio arrives for this long (ns).
const SILENT_INPUT_NS: u64 = 3_000_000_000;

fn seconds_to_samples(seconds: f64) -> usize {
    (seconds * f64::from(SAMPLE_RATE_HZ)).round() as usize
}

fn seconds_to_ns(seconds: f64) -> u64 {
    (seconds * 1e9).round() as u64
}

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

/// Drains everything the microphone has, appending at most `room` samples to `keep` (when
/// given); returns the samples of this tick for the meter.
fn drain_tick(
    mic: &mut CpalMicrophone,
    now_ns: u64,
    keep: Option<(&mut Vec<f32>, usize)>,
    tick: &mut Vec<f32>,
) -> anyhow::Result<()> {
    tick.clear();
    mic.drain(now_ns, &mut |block| tick.extend_from_slice(block.samples))
        .context("reading the microphone")?;
    if let Some((kept, limit)) = keep {
        let room = limit.saturating_sub(kept.len());
        kept.extend(tick.iter().take(room));
    }
    Ok(())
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
    let mut clock = MonotonicClock;
    mic.start(clock.now_ns())
        .context("starting the microphone")?;

    let mut tick = Vec::new();
    let countdown_end_ns = clock
        .now_ns()
        .saturating_add(seconds_to_ns(args.countdown_s));
    while clock.now_ns() < countdown_end_ns {
        let now_ns = clock.now_ns();
        let left_s = (countdown_end_ns - now_ns) as f64 * 1e-9;
        drain_tick(&mut mic, now_ns, None, &mut tick)?;
        show_meter(&format!("tap in {:.0} s", left_s.ceil()), &tick);
        clock.sleep_until_ns(now_ns.saturating_add(TICK_NS).min(countdown_end_ns));
    }

    let listen_len = seconds_to_samples(args.listen_s());
    let mut captured: Vec<f32> = Vec::with_capacity(listen_len);
    let lost_before = mic.stats().overruns;
    let mut last_audio_ns = clock.now_ns();
    eprintln!("\nTap now!");
    while captured.len() < listen_len {
        let now_ns = clock.now_ns();
        drain_tick(
            &mut mic,
            now_ns,
            Some((&mut captured, listen_len)),
            &mut tick,
        )?;
        if tick.is_empty() {
            if now_ns.saturating_sub(last_audio_ns) > SILENT_INPUT_NS {
                bail!("the microphone delivered no audio for 3 s");
            }
        } else {
            last_audio_ns = now_ns;
        }
        show_meter("listening", &tick);
        if captured.len() < listen_len {
            clock.sleep_until_ns(now_ns.saturating_add(TICK_NS));
        }
    }
    let lost_blocks = mic.stats().overruns.saturating_sub(lost_before);
    mic.stop();
    eprintln!();

    let clip_len = seconds_to_samples(args.duration_s);
    let pre_roll_len = seconds_to_samples(args.pre_roll_s);
    let (start, onset) = select_clip(&captured, args.trim, clip_len, pre_roll_len)?;
    let clip = captured
        .get(start..start + clip_len)
        .context("clip lies outside the capture")?;
    shared::wav::write_mono_i16(&args.out, clip, SAMPLE_RATE_HZ)?;

    let summary = RecordSummary {
        out: args.out.clone(),
        device,
        length_s: clip.len() as f64 / f64::from(SAMPLE_RATE_HZ),
        peak_dbfs: peak_dbfs(clip),
        clipped_samples: clip.iter().filter(|s| s.abs() >= CLIP_LEVEL).count(),
        onset_s: onset.map(|i| i as f64 / f64::from(SAMPLE_RATE_HZ)),
        lost_blocks,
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
        let cases = [
            (
                "--duration-s",
                RecordArgs {
                    duration_s: 0.0,
                    ..args()
                },
            ),
            (
                "--duration-s",
                RecordArgs {
                    duration_s: f64::NAN,
                    ..args()
                },
            ),
            (
                "--countdown-s",
                RecordArgs {
                    countdown_s: -1.0,
                    ..args()
                },
            ),
            (
                "--listen-s",
                RecordArgs {
                    listen_s: Some(0.5),
                    ..args()
                },
            ),
            (
                "--pre-roll-s",
                RecordArgs {
                    pre_roll_s: 1.0,
                    ..args()
                },
            ),
        ];
        for (option, bad) in cases {
            let err = bad.validate().unwrap_err();
            assert!(err.to_string().contains(option), "{option}: {err}");
        }
        assert!(args().validate().is_ok());
    }
}
