//! The scored episode.

use iceoryx2::prelude::*;
use serde::{Deserialize, Serialize};

/// What an episode sounded like against its reference; published after the episode's transitions.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize)]
#[type_name("soundtap::EpisodeSummary.v2")]
pub struct EpisodeSummary {
    /// Identifies the controller run (see `Transition::run_id`).
    pub run_id: u64,
    /// Version of the policy that played the episode.
    pub policy_version: u64,
    /// Controller-clock time of the episode's first step (ns).
    pub t_start_ns: u64,
    /// Seed of the simulated rig it was played on; [`NO_RIG_SEED`] on hardware.
    pub rig_seed: u64,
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
    /// Mean absolute error of the matched beats' attacks, each timed to the sample, against
    /// the reference's own attacks timed the same way (ms); NaN when nothing matched.
    pub attack_error_ms: f32,
}

/// [`EpisodeSummary::rig_seed`] of an episode played on hardware, with no simulated part.
pub const NO_RIG_SEED: u64 = u64::MAX;

impl EpisodeSummary {
    /// Seed of the simulated rig the episode was played on, if any.
    pub fn simulated_rig_seed(&self) -> Option<u64> {
        (self.rig_seed != NO_RIG_SEED).then_some(self.rig_seed)
    }
}

/// When an episode matches its reference: the bounds of [`EpisodeSummary::judge`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SuccessCriterion {
    /// Largest mean absolute librosa onset error (ms); librosa's onset frames are 11.6 ms, so
    /// 5 ms means "the same frame".
    pub onset_error_ms_max: f32,
    /// Largest peak level error, either way (dB).
    pub peak_error_db_max: f32,
    /// Largest mean absolute attack error, timed to the sample (ms); `None`: not judged (the
    /// paper's own measure).
    pub attack_error_ms_max: Option<f32>,
}

impl SuccessCriterion {
    /// soundtap's measure: beat count, librosa onsets within 5 ms, peak within 2 dB and
    /// attacks within 5 ms.
    pub const SOUNDTAP: Self = Self {
        onset_error_ms_max: 5.0,
        peak_error_db_max: 2.0,
        attack_error_ms_max: Some(5.0),
    };

    /// The paper's measure: beat count, librosa onsets and peak; attacks are reported, not judged.
    pub const PAPER: Self = Self {
        attack_error_ms_max: None,
        ..Self::SOUNDTAP
    };
}

/// How one episode matched the reference ([`EpisodeSummary::judge`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Judgement {
    /// The episode's beat count equals the reference's.
    pub beat_count_ok: bool,
    /// Beat count right and every error the criterion judges within its bound.
    pub success: bool,
}

impl EpisodeSummary {
    /// Judges the episode by `criterion`; a NaN error (nothing matched) is no success.
    pub fn judge(&self, criterion: &SuccessCriterion) -> Judgement {
        let beat_count_ok = self.beat_count == self.reference_beat_count;
        let attack_ok = criterion
            .attack_error_ms_max
            .is_none_or(|max| self.attack_error_ms <= max);
        let success = beat_count_ok
            && self.onset_error_ms <= criterion.onset_error_ms_max
            && self.peak_error_db.abs() <= criterion.peak_error_db_max
            && attack_ok;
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
            attack_error_ms: 1.0,
            ..EpisodeSummary::default()
        }
    }

    #[test]
    fn success_needs_the_beat_count_the_onset_and_the_peak() {
        let judge = |e: EpisodeSummary| e.judge(&SuccessCriterion::SOUNDTAP);
        assert!(judge(episode(1, 5.0, -2.0)).success);
        assert!(!judge(episode(2, 1.0, 0.0)).success);
        assert!(!judge(episode(1, 5.1, 0.0)).success);
        assert!(!judge(episode(1, 1.0, 2.1)).success);
        let unmatched = judge(episode(1, f32::NAN, 0.0));
        assert!(unmatched.beat_count_ok && !unmatched.success);
    }

    #[test]
    fn soundtap_success_also_needs_the_attack_and_the_paper_only_reports_it() {
        let late = EpisodeSummary {
            attack_error_ms: 5.5,
            ..episode(1, 0.0, 0.0)
        };
        assert!(!late.judge(&SuccessCriterion::SOUNDTAP).success);
        assert!(late.judge(&SuccessCriterion::PAPER).success);
        let unmatched = EpisodeSummary {
            attack_error_ms: f32::NAN,
            ..episode(1, 0.0, 0.0)
        };
        assert!(!unmatched.judge(&SuccessCriterion::SOUNDTAP).success);
    }
}
