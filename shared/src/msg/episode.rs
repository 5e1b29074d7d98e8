//! The scored episode.

use iceoryx2::prelude::*;

/// What an episode sounded like against its reference; published after the episode's transitions.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("soundtap::EpisodeSummary.v1")]
pub struct EpisodeSummary {
    /// Identifies the controller run (see `Transition::run_id`).
    pub run_id: u64,
    /// Version of the policy that played the episode.
    pub policy_version: u64,
    /// Controller-clock time of the episode's first step (ns).
    pub t_start_ns: u64,
    /// Episode number within the run.
    pub episode: u32,
    /// Number of steps played.
    pub n_steps: u32,
    /// Sum of the step rewards (eq. 5 over the episode).
    pub episode_return: f32,
    /// Sum of the amplitude terms (eq. 1), unweighted.
    pub reward_amp: f32,
    /// Onset-strength term (eq. 2), unweighted.
    pub reward_onset: f32,
    /// Onset-timing term (eq. 3), unweighted.
    pub reward_timing: f32,
    /// Hit term (eq. 4), unweighted.
    pub reward_hit: f32,
    /// Beats counted in the generated clip.
    pub beat_count: u32,
    /// Beats in the reference.
    pub reference_beat_count: u32,
    /// Mean absolute error of matched onsets (ms); NaN when nothing matched.
    pub onset_error_ms: f32,
    /// Generated peak minus reference peak (dB).
    pub peak_error_db: f32,
    /// Normalised DTW distance of the onset envelopes.
    pub dtw_norm: f32,
    /// Episode flags (`EpisodeFlags` bits).
    pub flags: u32,
    /// Explicit padding so the layout has no hidden bytes.
    pub pad: u32,
}
