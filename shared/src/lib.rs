//! What both soundtap processes speak.
//!
//! - [`config`]: the one `Settings` tree (TOML, validated once), with the `default` and `paper` presets.
//! - [`msg`]: the `#[repr(C)]` payloads that cross iceoryx2 (transitions, weights header, heartbeat) and the
//!   service names with their QoS.
//! - [`features`]: librosa-matching sound features (onset strength, onsets, beats, RMS, DTW).
//! - [`reference`](mod@reference): a reference tap loaded from a WAV and precomputed for the rewards.

pub mod config;
pub mod features;
pub mod msg;
pub mod reference;
