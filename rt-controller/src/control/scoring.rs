//! The loop's scoring hooks: [`StepScorer`] (the step amplitude, eq. 1), [`EpisodeScorer`]
//! (the episode-end terms, eq. 2-4, and the weighting of eq. 5) and [`WeightsSource`] (new
//! policies between episodes), with the values they return ([`EpisodeScore`],
//! [`RewardParts`]).
//!
//! The loop computes no sound feature and no reward itself: the implementations come from
//! `shared::features`, `shared::reward` and the reference tap (`shared::reference`), so the
//! controller, the offline tools and the tests score with the same code.
//!
//! # When each hook runs
//! - [`StepScorer::level_dbfs`]: in every step, on the newest complete window (the
//!   observation's amplitude), and in the reset phase (is the room quiet?). On the deadline
//!   path: it must not allocate.
//! - [`StepScorer::amplitude_reward`]: after the last step, once per step, on that step's
//!   window of the finished clip aligned by capture time (see [`super::window`]).
//! - [`EpisodeScorer`]: after the last step, outside the deadline path.
//! - [`WeightsSource::poll`]: between episodes.

use shared::msg::EpisodeFlags;

use crate::ipc::weights::{WeightsPoll, WeightsSubscriber};
use crate::policy_slot::PolicySlot;

/// Per-step sound scoring.
pub trait StepScorer {
    /// Mean amplitude of a window (dBFS), as the observation reports it; an empty window
    /// (nothing has arrived yet) gives the implementation's silence floor. Must not allocate.
    fn level_dbfs(&mut self, window: &[f32]) -> f32;

    /// Amplitude reward (eq. 1, unweighted) of step `step` whose window is `window`.
    fn amplitude_reward(&mut self, step: u32, window: &[f32]) -> f32;
}

/// The episode-end terms and metrics of one clip.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EpisodeScore {
    /// Onset-strength term (eq. 2), unweighted.
    pub reward_onset: f32,
    /// Onset-timing term (eq. 3), unweighted.
    pub reward_timing: f32,
    /// Hit term (eq. 4), unweighted.
    pub reward_hit: f32,
    /// Beats counted in the clip.
    pub beat_count: u32,
    /// Beats in the reference.
    pub reference_beat_count: u32,
    /// Mean absolute error of matched onsets (ms); NaN when nothing matched.
    pub onset_error_ms: f32,
    /// Clip peak minus reference peak (dB).
    pub peak_error_db: f32,
    /// Normalised DTW distance of the onset envelopes.
    pub dtw_norm: f32,
    /// Mean absolute error of the matched beats' attacks, timed to the sample, against the
    /// reference's own (ms); NaN when none matched.
    pub attack_error_ms: f32,
    /// Defects the scorer found in the clip (e.g. [`EpisodeFlags::AUDIO_DROPOUT`]).
    pub flags: EpisodeFlags,
}

/// The unweighted reward terms of one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RewardParts {
    /// Amplitude term (eq. 1).
    pub amp: f32,
    /// Onset-strength term (eq. 2); non-zero on the last step only.
    pub onset: f32,
    /// Onset-timing term (eq. 3); non-zero on the last step only.
    pub timing: f32,
    /// Hit term (eq. 4); non-zero on the last step only.
    pub hit: f32,
}

/// Episode-end scoring.
pub trait EpisodeScorer {
    /// Scores the episode's clip (`n_steps` windows, aligned by capture time, at the audio
    /// source's sample rate).
    fn score_episode(&mut self, clip: &[f32]) -> EpisodeScore;

    /// The step's total reward from its terms (eq. 5: the weighted sum).
    fn total_reward(&self, parts: RewardParts) -> f32;
}

/// Where new policy weights come from between episodes.
pub trait WeightsSource {
    /// Offers the newest valid weights, if any, to `slot` at `now_ns`.
    fn poll(&mut self, now_ns: u64, slot: &mut PolicySlot) -> WeightsPoll;
}

impl<S: iceoryx2::service::Service> WeightsSource for WeightsSubscriber<S> {
    fn poll(&mut self, now_ns: u64, slot: &mut PolicySlot) -> WeightsPoll {
        WeightsSubscriber::poll(self, now_ns, slot)
    }
}
