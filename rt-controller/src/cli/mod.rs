//! The subcommands' arguments and their thin runners over the library.
//!
//! - [`train`]: training episodes published for the learner ([`crate::training`]); [`tap`]: a
//!   trained policy judged against a reference, after [`fine_tune`] fitted it to the reference
//!   on the rig when asked. Both run a [`crate::training::Session`] on a
//!   [`crate::rig::Rig`] and share [`options`]; `train` keeps its files in a
//!   [`crate::training::run_dir::RunDir`].
//! - [`inspect`]: a WAV's sound features as text, JSON or a PNG plot; [`dtw`]: the normalised
//!   DTW distance between two WAVs' onset envelopes. Both read files through
//!   [`AnalysedClip::from_file`], which loads a WAV as mono 44.1 kHz (saying what it downmixed or
//!   resampled) and analyses all of it.
//! - [`link`]: the hand's end of the link to a learner on another host (`train --listen`, `link`).
//! - [`devices`]: what is plugged in (audio inputs, serial ports).
//! - [`record`]: a reference tap from the microphone (the take recorded by
//!   [`crate::audio::recording`], the clip cut by [`crate::audio::take`]).
//! - [`progress`]: what `train` shows while it runs.
//! - [`simulate`]: one scripted episode in the simulated world, written to a WAV.
//! - [`calibrate`]: simulated taps against real recordings, as a table, or the simulator fitted
//!   to them (`--fit`).
//! - [`synthesize`]: the project's bundled human reference taps.

pub mod calibrate;
pub mod devices;
pub mod dtw;
pub mod fine_tune;
pub mod inspect;
pub mod link;
pub mod options;
pub mod progress;
pub mod record;
pub mod simulate;
pub mod synthesize;
pub mod tap;
pub mod train;

use std::path::Path;

use anyhow::Context;
use shared::features::{ClipAnalyzer, ClipFeatures, SAMPLE_RATE_HZ};
use shared::wav::{LoadedClip, load_wav};

/// A WAV file loaded and analysed whole.
#[derive(Debug, Clone)]
pub struct AnalysedClip {
    /// The samples (mono, 44.1 kHz), the file's own format and the load notes.
    pub loaded: LoadedClip,
    /// Features of the whole clip.
    pub features: ClipFeatures,
}

impl AnalysedClip {
    /// Loads `path` with [`load_wav`] and analyses every sample of it.
    pub fn from_file(path: &Path) -> anyhow::Result<Self> {
        let loaded = load_wav(path)?;
        let features = ClipAnalyzer::new(SAMPLE_RATE_HZ, loaded.samples.len())
            .and_then(|mut analyzer| analyzer.analyze(&loaded.samples))
            .with_context(|| format!("cannot analyse `{}`", path.display()))?;
        Ok(Self { loaded, features })
    }

    /// Writes one `note: ...` line per load note (downmix, resampling) to `out`.
    pub fn write_notes(&self, out: &mut dyn std::io::Write) -> std::io::Result<()> {
        self.loaded
            .notes
            .iter()
            .try_for_each(|note| writeln!(out, "note: {note}"))
    }
}

#[cfg(test)]
pub(crate) mod test_wav {
    //! WAV fixtures for the subcommand tests.

    use std::path::{Path, PathBuf};

    /// Writes a 16-bit WAV of `channels` identical channels holding `samples` at `rate_hz`.
    pub fn write(dir: &Path, name: &str, rate_hz: u32, channels: u16, samples: &[f32]) -> PathBuf {
        let path = dir.join(name);
        let spec = hound::WavSpec {
            channels,
            sample_rate: rate_hz,
            bits_per_sample: 16,
            sample_format: hound::SampleFormat::Int,
        };
        let mut writer = hound::WavWriter::create(&path, spec).unwrap();
        for &s in samples {
            for _ in 0..channels {
                writer.write_sample((s * 32_767.0) as i16).unwrap();
            }
        }
        writer.finalize().unwrap();
        path
    }

    /// 1 s at `rate_hz` of low noise with decaying 400 Hz taps at `taps_s`.
    pub fn taps(rate_hz: u32, taps_s: &[f32]) -> Vec<f32> {
        let rate = rate_hz as f32;
        (0..rate_hz as usize)
            .map(|n| {
                let noise = 1e-3 * ((n * 7919 % 1000) as f32 / 500.0 - 1.0);
                let tap: f32 = taps_s
                    .iter()
                    .map(|&at| n as f32 / rate - at)
                    .filter(|&t| t >= 0.0)
                    .map(|t| {
                        0.6 * (-t / 0.01).exp() * (2.0 * std::f32::consts::PI * 400.0 * t).sin()
                    })
                    .sum();
                noise + tap
            })
            .collect()
    }
}
