//! The subcommands' arguments and their thin runners over the library.
//!
//! - [`simulate`]: one scripted episode in the simulated world, written to a WAV.
//! - [`calibrate`]: simulated taps against real recordings, as a table.
//! - [`synthesize`]: the project's bundled human reference taps.

pub mod calibrate;
pub mod simulate;
pub mod synthesize;
