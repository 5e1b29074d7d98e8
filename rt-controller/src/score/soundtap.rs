//! The episode scorer of the soundtap reward mode: [`SoundtapScorer`].
//!
//! Eq. 2 scores `dtw_norm`, the DTW of the raw onset envelopes. Eq. 3 compares each beat's
//! attack timed to the sample against the reference beat's aimed attack ([`ReferenceAim`]: its
//! own attack, moved inside its onset frame's window when it sits near an edge), plus the
//! librosa beats' own error: librosa's beats come in 11.6 ms frames, which alone would give the
//! timing term no slope inside a frame, while the attack alone would not see a beat that
//! librosa places in another frame (a motor sound just before the attack, say). The analysis
//! and the metrics are [`ClipScoring`]'s.

use shared::config::RewardSettings;
use shared::features::FeatureError;
use shared::msg::SuccessCriterion;
use shared::reference::ReferenceTap;

use super::aim::ReferenceAim;
use super::clip::{ClipAnalysis, ClipMetrics, ClipScoring, Comparison, ModeComparison};
use crate::control::scoring::{EpisodeScore, EpisodeScorer, RewardParts};

/// Where eq. 3 aims each reference beat's attack (s, to the sample).
#[derive(Debug, Clone)]
struct AttackTargets {
    targets_s: Vec<f64>,
}

impl ModeComparison for AttackTargets {
    fn compare<'a>(
        &'a mut self,
        analysis: &'a mut ClipAnalysis,
        _clip: &[f32],
        metrics: &ClipMetrics,
    ) -> Result<Comparison<'a>, FeatureError> {
        Ok(Comparison {
            generated_onsets_s: analysis.generated_attacks_s(),
            reference_onsets_s: &self.targets_s,
            dtw_distance: metrics.dtw_norm,
        })
    }
}

/// Eq. 2-5 and the episode metrics of the soundtap mode against one reference; allocates
/// nothing after construction for clips up to the reference's length plus one step.
#[derive(Debug)]
pub struct SoundtapScorer {
    scoring: ClipScoring,
    aim: AttackTargets,
}

impl SoundtapScorer {
    /// A scorer for clips of about `reference`'s length under `settings`, aiming eq. 3 inside
    /// `criterion`'s attack bound.
    pub fn new(
        settings: &RewardSettings,
        criterion: &SuccessCriterion,
        reference: &ReferenceTap,
    ) -> Result<Self, FeatureError> {
        let scoring = ClipScoring::new(settings, criterion, reference)?;
        let targets_s = scoring
            .analysis()
            .reference_aim()
            .attack_targets_s()
            .collect();
        Ok(Self {
            scoring,
            aim: AttackTargets { targets_s },
        })
    }

    /// The reference's strokes and where inside its onset frames they are aimed.
    pub fn reference_aim(&self) -> &ReferenceAim {
        self.scoring.analysis().reference_aim()
    }

    /// Aims eq. 3 at `attacks_s` (s, one per reference beat, in order) instead of the
    /// reference's aim: where the warm start found the rig's own tap keeps the reference's
    /// frames. Beats past `attacks_s` keep their aim; allocates nothing.
    pub fn aim_at(&mut self, attacks_s: &[f64]) {
        self.aim
            .targets_s
            .iter_mut()
            .zip(attacks_s)
            .for_each(|(target, &attack)| *target = attack);
    }

    /// Where eq. 3 aims each beat's attack now (s).
    pub fn attack_targets_s(&self) -> &[f64] {
        &self.aim.targets_s
    }
}

impl EpisodeScorer for SoundtapScorer {
    fn score_episode(&mut self, clip: &[f32]) -> EpisodeScore {
        self.scoring.score(clip, &mut self.aim)
    }

    fn total_reward(&self, parts: RewardParts) -> f32 {
        self.scoring.total_reward(parts)
    }
}

#[cfg(test)]
mod tests {
    use shared::msg::EpisodeFlags;

    use super::*;
    use crate::score::test_clips::{clip, reference};

    fn scorer() -> SoundtapScorer {
        SoundtapScorer::new(
            &RewardSettings::default(),
            &SuccessCriterion::SOUNDTAP,
            &reference(),
        )
        .unwrap()
    }

    #[test]
    fn the_reference_itself_scores_perfectly() {
        let settings = RewardSettings::default();
        let mut sut = scorer();
        let score = sut.score_episode(&clip(0.5, &[0.3]));
        assert_eq!((score.beat_count, score.reference_beat_count), (1, 1));
        assert_eq!(score.onset_error_ms, 0.0);
        assert_eq!(score.peak_error_db, 0.0);
        assert_eq!(score.dtw_norm, 0.0);
        assert_eq!(score.attack_error_ms, 0.0);
        assert_eq!(score.reward_onset, 0.0);
        assert_eq!(score.reward_hit, 1.0);
        assert_eq!(score.flags, EpisodeFlags::CLEAN);
        // Eq. 3 aims inside the attack bound of the reference's own attack.
        let floor = (-0.005 / settings.timing_scale_s).exp() as f32;
        assert!(score.reward_timing >= floor, "{}", score.reward_timing);
    }

    #[test]
    fn the_timing_term_rises_as_the_attack_nears_the_middle_of_its_frame_window() {
        let mut sut = scorer();
        let target_s = sut.attack_targets_s()[0];
        let rewards: Vec<f32> = [-0.004, -0.002, 0.0]
            .iter()
            .map(|shift_s| {
                let attack_s = target_s + shift_s;
                sut.score_episode(&clip(0.5, &[attack_s])).reward_timing
            })
            .collect();
        assert!(rewards.windows(2).all(|w| w[1] > w[0]), "{rewards:?}");
    }

    #[test]
    fn eq_3_aimed_at_other_attacks_takes_one_per_reference_beat() {
        let mut sut = scorer();
        sut.aim_at(&[0.31, 0.9]);
        assert_eq!(sut.attack_targets_s(), &[0.31]);
    }

    #[test]
    fn a_late_quiet_tap_shows_in_every_metric() {
        let mut sut = scorer();
        let score = sut.score_episode(&clip(0.25, &[0.35]));
        assert_eq!(score.beat_count, 1);
        assert!(
            (score.attack_error_ms - 50.0).abs() < 0.1,
            "{}",
            score.attack_error_ms
        );
        assert!(
            (score.onset_error_ms - 50.0).abs() < 12.0,
            "{}",
            score.onset_error_ms
        );
        assert!(
            (score.peak_error_db + 6.0).abs() < 0.5,
            "{}",
            score.peak_error_db
        );
        assert!(score.dtw_norm > 0.0);
        assert_eq!(score.reward_onset, -score.dtw_norm);
        assert!(score.reward_timing < 0.2);
        // The right beat count, graded by the 6 dB level error over the default 2 dB scale.
        let graded = (-score.peak_error_db.abs() / 2.0).exp();
        assert!(
            (score.reward_hit - graded).abs() < 1e-4,
            "{}",
            score.reward_hit
        );
    }

    #[test]
    fn silence_matches_nothing_and_earns_no_hit() {
        let mut sut = scorer();
        let score = sut.score_episode(&clip(0.0, &[]));
        assert_eq!(score.beat_count, 0);
        assert!(score.onset_error_ms.is_nan());
        assert_eq!(score.reward_hit, 0.0);
        assert!(score.reward_onset.is_finite() && score.reward_timing.is_finite());
    }

    #[test]
    fn a_double_tap_against_a_single_reference_has_the_wrong_beat_count() {
        let mut sut = scorer();
        let score = sut.score_episode(&clip(0.5, &[0.3, 0.6]));
        assert_eq!((score.beat_count, score.reference_beat_count), (2, 1));
        assert_eq!(score.reward_hit, 0.0);
        assert!(score.onset_error_ms.abs() < 12.0);
    }
}
