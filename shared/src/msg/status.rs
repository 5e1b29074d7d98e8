//! The heartbeat each process publishes so that the other sees whether it lives.

use iceoryx2::prelude::*;
use serde::{Deserialize, Serialize};

/// Which process sent a heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum ProcessRole {
    /// The real-time controller.
    Controller = 1,
    /// The PPO learner.
    Learner = 2,
}

/// What a process is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Phase {
    /// Starting up.
    Starting = 0,
    /// Controller: resetting the finger between episodes.
    Resetting = 1,
    /// Controller: running an episode.
    Running = 2,
    /// Controller: scoring and publishing an episode. Learner: waiting for transitions.
    Collecting = 3,
    /// Learner: running a PPO update.
    Updating = 4,
    /// Shutting down.
    Stopping = 5,
    /// Stopped on a fault.
    Faulted = 6,
    /// Controller: holding the finger at rest until the learner's next policy arrives.
    Waiting = 7,
}

/// Liveness and counters of one process.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend, Serialize, Deserialize)]
#[type_name("soundtap::Heartbeat.v1")]
pub struct Heartbeat {
    /// Sender's clock time (ns, CLOCK_MONOTONIC or the simulated clock).
    pub t_ns: u64,
    /// Newest policy version the sender holds (controller) or published (learner).
    pub policy_version: u64,
    /// Episodes played (controller) or received (learner).
    pub episodes: u64,
    /// Transitions the sender could not deliver or had to drop.
    pub dropped: u64,
    /// Controller: missed deadlines. Learner: PPO updates done.
    pub counter: u64,
    /// Weights messages rejected by the controller.
    pub rejected_weights: u32,
    /// Code of the last error (0 = none).
    pub last_error: u32,
    /// [`ProcessRole`] as u8.
    pub role: u8,
    /// [`Phase`] as u8.
    pub phase: u8,
    /// Explicit padding so the layout has no hidden bytes (not serialised).
    #[serde(skip)]
    pub pad: [u8; 6],
}
