//! The controller's side of iceoryx2.
//!
//! - [`queue`]: [`queue::OutboundQueue`], the loop's lock-free hand-over of finished
//!   episodes, and [`queue::StatusBoard`], the counters the heartbeat reports.

pub mod queue;
