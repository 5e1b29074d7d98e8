//! `rt-controller synthesize-reference --kind single|double --out FILE [--seed N]`: the
//! project's own human reference tap, 1 s, 44.1 kHz, 16-bit mono. The bundled
//! `references/single_tap.wav` and `references/double_tap.wav` are this with `--seed 1`.

use std::path::PathBuf;

use crate::script::TapKind;
use crate::sim::{SAMPLE_RATE_HZ, reference};
use clap::Args;

/// Arguments of `synthesize-reference`.
#[derive(Debug, Args)]
pub struct SynthesizeArgs {
    /// single or double.
    #[arg(long)]
    kind: TapKind,
    /// Seed of the room and noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output WAV file.
    #[arg(long)]
    out: PathBuf,
}

/// Runs `synthesize-reference`.
pub fn run(args: &SynthesizeArgs) -> anyhow::Result<()> {
    let samples: Vec<f32> = reference::synthesize(args.kind, args.seed)
        .iter()
        .map(|&s| f32::from(s) / 32_768.0)
        .collect();
    shared::wav::write_mono_i16(&args.out, &samples, SAMPLE_RATE_HZ)?;
    println!("wrote {}", args.out.display());
    Ok(())
}
