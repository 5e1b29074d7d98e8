//! soundtap's real-time controller.
//!
//! The control loop sees three traits and nothing else: [`clock::Clock`] (time),
//! [`hand::Hand`] (the finger) and [`audio::AudioSource`] (timestamped microphone blocks).
//! Hardware and the simulator ([`sim`]) implement the same traits, so the loop cannot tell them apart.
//!
//! - [`control`]: [`control::ControlLoop`], the fixed-rate loop and the episode lifecycle.
//! - [`safety`]: [`safety::SafetyGuard`], the clamp, velocity limit and watchdogs.
//! - [`score`]: the scoring hooks built on `shared` ([`score::AmplitudeScorer`],
//!   [`score::ModeScorer`]: [`score::SoundtapScorer`] or [`score::PaperScorer`]).
//! - [`policy_slot`]: [`policy_slot::PolicySlot`], the policy double buffer.
//! - [`ipc`]: the publisher thread (which also writes the episode log, `shared::episode_log`) and
//!   the weights subscriber (iceoryx2).
//! - [`shutdown`] and [`realtime`]: the stop flag on SIGINT/SIGTERM, optional SCHED_FIFO and
//!   mlockall.
//! - [`script`]: [`script::ScriptedTap`], the open-loop scripted tap (baseline and warm-start
//!   plan).
//! - [`warm_start`]: calibrating the script to the reference on the rig, and its
//!   demonstrations for the learner.
//! - [`sim`]: the simulated finger, pad, room and microphone behind the same traits.
//! - [`rig`]: [`rig::Rig`], the hand, microphone and clock a command drives (`--hand`,
//!   `--audio`, `--pace`).
//! - [`training`]: a training run: the warm start, the policy's episodes, the waits for the
//!   learner and the refresh ([`training::train`]).
//! - [`evaluation`]: a trained policy judged on the training rig and on held-out rigs, with
//!   fresh noise.
//! - [`cli`]: the subcommands behind `main.rs`: they parse, wire and print (figures come from
//!   `shared::plot`).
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
pub mod cli;
pub mod clock;
pub mod control;
pub mod evaluation;
pub mod hand;
pub mod ipc;
pub mod policy_slot;
pub mod realtime;
pub mod rig;
pub mod safety;
pub mod score;
pub mod script;
pub mod shutdown;
pub mod sim;
pub mod training;
pub mod warm_start;
