//! The scored episode.

use iceoryx2::prelude::*;
use serde::{Deserialize, Serialize};

/// What an episode sounded like against its reference; published after the episode's transitions.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize)]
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
    /// Explicit padding so the layout has no hidden bytes (not serialised).
    #[serde(skip)]
    pub pad: u32,
}

/// Largest mean absolute onset error of a successful episode (ms).
pub const SUCCESS_ONSET_ERROR_MS: f32 = 5.0;
/// Largest peak level error of a successful episode (dB, either way).
pub const SUCCESS_PEAK_ERROR_DB: f32 = 2.0;

/// How one episode matched the reference ([`EpisodeSummary::judge`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Judgement {
    /// The episode's beat count equals the reference's.
    pub beat_count_ok: bool,
    /// Beat count right, onset error at most [`SUCCESS_ONSET_ERROR_MS`], peak error at most
    /// [`SUCCESS_PEAK_ERROR_DB`].
    pub success: bool,
}

impl EpisodeSummary {
    /// Judges the episode (a NaN onset error, nothing matched, is no success).
    pub fn judge(&self) -> Judgement {
        let beat_count_ok = self.beat_count == self.reference_beat_count;
        let success = beat_count_ok
            && self.onset_error_ms <= SUCCESS_ONSET_ERROR_MS
            && self.peak_error_db.abs() <= SUCCESS_PEAK_ERROR_DB;
        Judgement {
            beat_count_ok,
            success,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode(beats: u32, onset_error_ms: f32, peak_error_db: f32) -> EpisodeSummary {
        EpisodeSummary {
            beat_count: beats,
            reference_beat_count: 1,
            onset_error_ms,
            peak_error_db,
            ..EpisodeSummary::default()
        }
    }

    #[test]
    fn success_needs_the_beat_count_the_onset_and_the_peak() {
        assert!(episode(1, 5.0, -2.0).judge().success);
        assert!(!episode(2, 1.0, 0.0).judge().success);
        assert!(!episode(1, 5.1, 0.0).judge().success);
        assert!(!episode(1, 1.0, 2.1).judge().success);
        let unmatched = episode(1, f32::NAN, 0.0).judge();
        assert!(unmatched.beat_count_ok && !unmatched.success);
    }
}
