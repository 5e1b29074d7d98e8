//! What both soundtap processes speak.
//!
//! - [`config`]: the one `Settings` tree (TOML, validated once), with the `default` and `paper` presets.
//! - [`msg`]: the `#[repr(C)]` payloads that cross iceoryx2 (transitions, weights header, heartbeat) and the
//!   service names with their QoS ([`msg::services`]).
//! - [`obs`]: the observation layout (paper or extended) and its allocation-free builder.
//! - [`policy`]: the actor's flat weights (`PolicyWeights`), its allocation-free forward pass,
//!   Gaussian sampling, the policy file and the checks on a weights message.

pub mod config;
pub mod msg;
pub mod obs;
pub mod policy;
