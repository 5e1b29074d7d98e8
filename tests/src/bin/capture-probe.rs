//! `capture-probe`: runs a real cpal capture in a process of its own, so a test can give it its
//! own `HOME` (and so its own `~/.asoundrc`) before libasound reads its configuration, which it
//! does once per process.
//!
//! - `samples [--device NAME] --count N`: captures N samples through `CpalMicrophone` and prints
//!   them (as 16-bit values) and every block's timestamp as JSON on stdout.
//! - `record --device NAME --out FILE --duration-s S`: `rt-controller record` without countdown,
//!   trimmed from the start.
//! - `devices`: `rt-controller devices`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, bail};
use clap::{Parser, Subcommand};
use rt_controller::audio::AudioSource;
use rt_controller::audio::cpal_source::{CpalMicrophone, CpalSettings};
use rt_controller::cli::{devices, record};
use rt_controller::clock::{Clock, MonotonicClock};

/// A real cpal capture in its own process, for whole-system tests.
#[derive(Debug, Parser)]
struct Args {
    #[command(subcommand)]
    probe: Probe,
}

#[derive(Debug, Subcommand)]
enum Probe {
    /// Capture COUNT samples and print them with their block timestamps as JSON.
    Samples {
        /// Substring of the input's name or id; the default input if absent.
        #[arg(long)]
        device: Option<String>,
        /// Samples to capture.
        #[arg(long)]
        count: usize,
    },
    /// Record a clip from the start (no countdown).
    Record {
        /// Substring of the input's name or id.
        #[arg(long)]
        device: String,
        /// Output WAV.
        #[arg(long)]
        out: PathBuf,
        /// Clip length (s).
        #[arg(long)]
        duration_s: f64,
    },
    /// List devices.
    Devices,
}

/// Longest wait for the samples asked for (ns).
const CAPTURE_TIMEOUT_NS: u64 = 5_000_000_000;

fn capture(device: Option<String>, count: usize) -> anyhow::Result<serde_json::Value> {
    let settings = CpalSettings {
        device,
        ..CpalSettings::default()
    };
    let mut mic = CpalMicrophone::open(&settings).context("opening the input")?;
    let mut clock = MonotonicClock;
    let start_ns = clock.now_ns();
    mic.start(start_ns).context("starting the input")?;
    let mut samples: Vec<i16> = Vec::with_capacity(count);
    let mut block_t_first_ns = Vec::new();
    let mut block_lens = Vec::new();
    while samples.len() < count {
        let now_ns = clock.now_ns();
        if now_ns - start_ns > CAPTURE_TIMEOUT_NS {
            bail!("only {} of {count} samples arrived in 5 s", samples.len());
        }
        mic.drain(now_ns, &mut |block| {
            if samples.len() < count {
                block_t_first_ns.push(block.t_first_ns);
                block_lens.push(block.samples.len());
                let room = count - samples.len();
                samples.extend(
                    block
                        .samples
                        .iter()
                        .take(room)
                        .map(|s| (s * 32768.0).round() as i16),
                );
            }
        })
        .context("draining the input")?;
        clock.sleep_until_ns(now_ns + 5_000_000);
    }
    mic.stop();
    let stats = mic.stats();
    let format = mic.format();
    Ok(serde_json::json!({
        "device": mic.device_label(),
        "channels": format.channels,
        "sample_format": format.sample_format.to_string(),
        "samples": samples,
        "block_t_first_ns": block_t_first_ns,
        "block_lens": block_lens,
        "overruns": stats.overruns,
        "stream_errors": stats.stream_errors,
    }))
}

fn run(args: Args) -> anyhow::Result<()> {
    match args.probe {
        Probe::Samples { device, count } => {
            println!("{}", capture(device, count)?);
            Ok(())
        }
        Probe::Record {
            device,
            out,
            duration_s,
        } => {
            let args = record::RecordArgs {
                out,
                device: Some(device),
                duration_s,
                countdown_s: 0.0,
                listen_s: None,
                trim: rt_controller::audio::take::Trim::Start,
                pre_roll_s: 0.0,
            };
            record::run(&args).map(|_| ())
        }
        Probe::Devices => devices::run(
            &devices::DevicesArgs::default(),
            &mut std::io::stdout().lock(),
        ),
    }
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
