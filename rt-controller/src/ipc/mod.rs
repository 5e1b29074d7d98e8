//! The controller's side of iceoryx2.
//!
//! - [`queue`]: [`queue::OutboundQueue`], the loop's lock-free hand-over of finished
//!   episodes, and [`queue::StatusBoard`], the counters the heartbeat reports.
//! - [`publisher`]: [`publisher::TransitionPublisher`], the non-real-time thread that drains
//!   the queue into iceoryx2 (transitions, the ready event, summaries, heartbeats) and the
//!   episode log, and [`publisher::Outbox`], the loop's handle on it.
//! - [`weights`]: [`weights::WeightsSubscriber`], polled between episodes for new policy
//!   weights and the learner's heartbeat.
//!
//! Service names and QoS come from `shared::msg::services`, under a configurable prefix.
//! Nodes are created with signal handling disabled (ctrlc owns SIGINT/SIGTERM, see
//! [`crate::shutdown`]); with iceoryx2's default configuration, creating a node removes the
//! resources of dead nodes, so a crashed controller does not block the next one.

pub mod publisher;
pub mod queue;
pub mod weights;
