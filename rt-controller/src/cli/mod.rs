//! The subcommands' arguments and their thin runners over the library.
//!
//! - [`train`]: training episodes published for the learner; [`tap`]: a trained policy
//!   judged against a reference. Both run a [`session::Session`] on a [`rig::Rig`] and keep
//!   their files in a [`run_dir::RunDir`].
//! - [`devices`]: what is plugged in (audio inputs, serial ports).
//! - [`record`]: a reference tap from the microphone.
//! - [`device_spec`]: the `--hand`/`--audio` values.
//! - [`simulate`]: one scripted episode in the simulated world, written to a WAV.
//! - [`calibrate`]: simulated taps against real recordings, as a table.
//! - [`synthesize`]: the project's bundled human reference taps.

pub mod calibrate;
pub mod device_spec;
pub mod devices;
pub mod record;
pub mod rig;
pub mod run_dir;
pub mod session;
pub mod simulate;
pub mod synthesize;
pub mod tap;
pub mod train;
