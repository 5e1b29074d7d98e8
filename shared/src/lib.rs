//! What both soundtap processes speak.
//!
//! - [`config`]: the one `Settings` tree (TOML, validated once), with the `default` and `paper` presets.
//! - [`episode_log`]: the run's episode log file (every transition and summary), written by the
//!   controller and read back for offline training.
//! - [`msg`]: the `#[repr(C)]` payloads that cross iceoryx2 (transitions, weights header, heartbeat) and the
//!   service names with their QoS ([`msg::services`]).
//! - [`features`]: librosa-matching sound features (onset strength, onsets, beats, RMS, DTW).
//! - [`obs`]: the observation layout (paper or extended) and its allocation-free builder.
//! - [`policy`]: the actor's flat weights (`PolicyWeights`), its allocation-free forward pass,
//!   Gaussian sampling, the policy file and the checks on a weights message.
//! - [`provenance`]: which code (crate version, git commit), settings (hash) and seed made a run
//!   directory or a policy file.
//! - [`reference`]: a reference tap loaded from a WAV and precomputed for the rewards.
//! - [`wav`]: WAV files read (validated, mono, 44.1 kHz) and written, for every command.
//! - [`reward`]: the paper's reward, eq. 1-5, as pure functions (`RewardFunction`), in soundtap's and the
//!   paper code's reading.
//! - [`link`]: the link between hosts: the services over Zenoh with mutual TLS.
//! - [`logging`]: the `tracing` subscriber of both binaries (stderr, `RUST_LOG`).
//! - [`test_support`]: how a test that cannot run on a machine says so (stderr; a failure under CI).
//! - [`alloc_count`]: the counting global allocator of the tests that prove code allocates nothing.
//! - `plot` (cargo feature `plot`): PNG figures of clips, waveforms and onset-strength envelopes.

pub mod alloc_count;
pub mod config;
pub mod episode_log;
pub mod features;
mod fnv;
#[cfg(test)]
mod fuzz;
pub mod link;
pub mod logging;
pub mod msg;
pub mod obs;
#[cfg(feature = "plot")]
pub mod plot;
pub mod policy;
pub mod provenance;
pub mod reference;
pub mod reward;
pub mod test_support;
pub mod wav;
