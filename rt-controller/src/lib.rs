//! soundtap's real-time controller.
//!
//! The control loop sees three traits and nothing else: [`clock::Clock`] (time),
//! [`hand::Hand`] (the finger) and [`audio::AudioSource`] (timestamped microphone blocks).
//! Hardware and the simulator ([`sim`]) implement the same traits, so the loop cannot tell them apart.
#![cfg_attr(
    not(test),
    deny(
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::panic,
        clippy::indexing_slicing
    )
)]

pub mod audio;
pub mod clock;
pub mod hand;
pub mod sim;
