//! `rt-controller simulate --script single|double [--seed N] [--speed RAD_S] --out FILE.wav`:
//! one 1 s episode of the scripted tap through the whole simulated world (randomisation and
//! noise on unless `--paper`), written as 16-bit mono WAV.

use std::path::PathBuf;

use crate::script::{ScriptedTap, TapKind};
use crate::sim::SAMPLE_RATE_HZ;
use crate::sim::episode::record_scripted;
use anyhow::Context;
use clap::Args;
use shared::config::sim::SimSettings;

/// Arguments of `simulate`.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// The scripted tap: single or double.
    #[arg(long)]
    script: TapKind,
    /// Run seed (session and episode draws, noise).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Speed of the stroke towards the pad (rad/s).
    #[arg(long, default_value_t = ScriptedTap::DEFAULT_SPEED_RAD_S)]
    speed: f64,
    /// Use the nominal world (randomisation, transients and faults off).
    #[arg(long, conflicts_with = "draw_rig")]
    paper: bool,
    /// Draw the rig (hand, pad, room, microphone) for the seed instead of the nominal rig.
    #[arg(long)]
    draw_rig: bool,
    /// Output WAV file.
    #[arg(long)]
    out: PathBuf,
}

/// Runs `simulate`.
pub fn run(args: &SimulateArgs) -> anyhow::Result<()> {
    let settings = if args.paper {
        SimSettings::paper()
    } else if args.draw_rig {
        SimSettings::drawn_rigs()
    } else {
        SimSettings::default()
    };
    let (recording, rig) = record_scripted(&settings, args.seed, args.script, args.speed)
        .context("simulated episode failed")?;
    shared::wav::write_mono_i16(&args.out, &recording.samples, SAMPLE_RATE_HZ)?;
    let peak = recording.samples.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    println!(
        "wrote {} ({} samples, peak {:.1} dBFS)",
        args.out.display(),
        recording.samples.len(),
        20.0 * peak.log10()
    );
    println!(
        "pad at {:.3} rad, input latency {:.1} ms",
        rig.world.pad_angle_rad(),
        rig.world.input_latency_ns() as f64 * 1e-6
    );
    for impact in rig.world.impacts() {
        println!(
            "impact at {:.4} s, tip speed {:.3} m/s",
            impact.t_ns as f64 * 1e-9,
            impact.tip_speed_m_s
        );
    }
    for fault in rig.world.fault_log() {
        println!(
            "fault {:?} at {:.4} s, {} samples",
            fault.kind,
            fault.t_ns as f64 * 1e-9,
            fault.len_samples
        );
    }
    Ok(())
}
