//! The fixed-rate control loop and its parts.
//!
//! - [`schedule`]: [`schedule::Schedule`], absolute deadlines with missed ones counted and skipped.
//! - [`window`]: [`window::EpisodeClip`], the episode's audio aligned by capture time.

pub mod schedule;
pub mod window;
