//! Payloads that cross iceoryx2 between the controller and the learner.
//!
//! Every type here is `#[repr(C)]`, fixed-size, free of pointers and heap memory, and derives
//! iceoryx2's `ZeroCopySend`; its `#[type_name]` carries a version so that processes built from
//! different layouts refuse to open each other's services.
//!
//! - [`Transition`]: one control step, published by the controller.
//! - [`EpisodeSummary`]: the scored episode, published after its transitions.
//! - [`WeightsHeader`]: the user header of a weights message whose payload is an `[f32]` slice.
//! - [`Heartbeat`]: each process's liveness and counters.
//! - [`services`]: the service names under a prefix, and the one place their QoS is set.

mod episode;
pub mod services;
mod status;
mod transition;
mod weights;

pub use episode::{EpisodeSummary, Judgement, NO_RIG_SEED, SuccessCriterion};
pub use status::{Heartbeat, Phase, ProcessRole};
pub use transition::{EpisodeFlags, OBS_MAX, Transition};
pub use weights::{WeightsHeader, WeightsOrigin};
