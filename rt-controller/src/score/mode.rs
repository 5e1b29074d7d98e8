//! [`ModeScorer`]: the episode scorer of the settings' reward mode (`reward.mode`), picked once
//! at construction, so the loop's hook calls into one of two fixed types and allocates
//! nothing (each scorer, over a kilobyte of analysis state, is boxed once there).

use shared::config::{RewardMode, RewardSettings};
use shared::features::FeatureError;
use shared::msg::SuccessCriterion;
use shared::reference::ReferenceTap;

use super::aim::ReferenceAim;
use super::paper::PaperScorer;
use super::soundtap::SoundtapScorer;
use crate::control::scoring::{EpisodeScore, EpisodeScorer, RewardParts};

/// The episode scorer of one reward mode.
#[derive(Debug)]
pub enum ModeScorer {
    /// `reward.mode = "soundtap"`.
    Soundtap(Box<SoundtapScorer>),
    /// `reward.mode = "paper"`.
    Paper(Box<PaperScorer>),
}

impl ModeScorer {
    /// The scorer of `settings.mode` for clips of about `reference`'s length, aiming eq. 3
    /// inside `criterion`'s attack bound.
    pub fn new(
        settings: &RewardSettings,
        criterion: &SuccessCriterion,
        reference: &ReferenceTap,
    ) -> Result<Self, FeatureError> {
        Ok(match settings.mode {
            RewardMode::Soundtap => Self::Soundtap(Box::new(SoundtapScorer::new(
                settings, criterion, reference,
            )?)),
            RewardMode::Paper => {
                Self::Paper(Box::new(PaperScorer::new(settings, criterion, reference)?))
            }
        })
    }

    /// The reference's strokes and where inside its onset frames they are aimed.
    pub fn reference_aim(&self) -> &ReferenceAim {
        match self {
            Self::Soundtap(scorer) => scorer.reference_aim(),
            Self::Paper(scorer) => scorer.reference_aim(),
        }
    }

    /// Aims eq. 3 at `attacks_s` ([`SoundtapScorer::aim_at`]); in paper mode eq. 3 compares
    /// the processed clips' onsets, which no aim moves, so nothing changes.
    pub fn aim_at(&mut self, attacks_s: &[f64]) {
        match self {
            Self::Soundtap(scorer) => scorer.aim_at(attacks_s),
            Self::Paper(_) => {}
        }
    }
}

impl EpisodeScorer for ModeScorer {
    fn score_episode(&mut self, clip: &[f32]) -> EpisodeScore {
        match self {
            Self::Soundtap(scorer) => scorer.score_episode(clip),
            Self::Paper(scorer) => scorer.score_episode(clip),
        }
    }

    fn total_reward(&self, parts: RewardParts) -> f32 {
        match self {
            Self::Soundtap(scorer) => scorer.total_reward(parts),
            Self::Paper(scorer) => scorer.total_reward(parts),
        }
    }
}

#[cfg(test)]
mod tests {
    use shared::msg::EpisodeFlags;
    use shared::reward::ONSET_DTW_MAX;

    use super::*;
    use crate::score::test_clips::{clip, reference};

    fn scorer(settings: &RewardSettings) -> ModeScorer {
        ModeScorer::new(settings, &SuccessCriterion::SOUNDTAP, &reference()).unwrap()
    }

    /// Each clip's score, as `{:?}` prints it (every f32 exactly), under `settings`; the last
    /// one after eq. 3 is aimed at 0.31 s.
    fn scores(settings: &RewardSettings) -> Vec<String> {
        let mut sut = scorer(settings);
        let mut dropout = clip(0.5, &[0.3]);
        dropout[30_000..30_512].fill(0.0);
        let clips = [
            clip(0.5, &[0.3]),
            clip(0.25, &[0.35]),
            clip(0.8, &[0.27]),
            clip(0.5, &[0.3, 0.6]),
            clip(0.0, &[]),
            dropout,
        ];
        let mut scores: Vec<String> = clips
            .iter()
            .map(|c| format!("{:?}", sut.score_episode(c)))
            .collect();
        sut.aim_at(&[0.31]);
        scores.push(format!("{:?}", sut.score_episode(&clip(0.5, &[0.31]))));
        scores
    }

    /// `{:?}` of an [`EpisodeScore`] from its fields in order.
    fn expected(fields: &str, flags: u8) -> String {
        format!("EpisodeScore {{ {fields}, flags: EpisodeFlags({flags}) }}")
    }

    /// Asserts that `settings` score the test clips as `pinned` says (the sixth clip is flagged).
    fn assert_scores_are(settings: &RewardSettings, pinned: &[&str]) {
        let flags = [0, 0, 0, 0, 0, 1, 0];
        let sut = scores(settings);
        for (i, (score, (fields, flag))) in sut.iter().zip(pinned.iter().zip(flags)).enumerate() {
            assert_eq!(*score, expected(fields, flag), "clip {i}");
        }
    }

    /// The scores the single `ClipScorer` gave these clips before it was split by mode.
    #[test]
    fn soundtap_scores_are_pinned() {
        let pinned = [
            "reward_onset: -0.0, reward_timing: 0.63762814, reward_hit: 1.0, beat_count: 1, reference_beat_count: 1, onset_error_ms: 0.0, peak_error_db: 0.0, dtw_norm: 0.0, attack_error_ms: 0.0",
            "reward_onset: -0.11995155, reward_timing: 2.639023e-10, reward_hit: 0.049535345, beat_count: 1, reference_beat_count: 1, onset_error_ms: 58.049885, peak_error_db: -6.0101376, dtw_norm: 0.11995155, attack_error_ms: 49.977325",
            "reward_onset: -0.11505517, reward_timing: 3.739435e-5, reward_hit: 0.13062602, beat_count: 1, reference_beat_count: 1, onset_error_ms: 23.219955, peak_error_db: 4.0708337, dtw_norm: 0.11505517, attack_error_ms: 30.0",
            "reward_onset: -0.26156628, reward_timing: 1.3142496e-9, reward_hit: 0.0, beat_count: 2, reference_beat_count: 1, onset_error_ms: 0.0, peak_error_db: 0.0115383295, dtw_norm: 0.26156628, attack_error_ms: 0.0",
            "reward_onset: -0.18986447, reward_timing: 2.0611537e-9, reward_hit: 0.0, beat_count: 0, reference_beat_count: 1, onset_error_ms: NaN, peak_error_db: -53.445457, dtw_norm: 0.18986447, attack_error_ms: NaN",
            "reward_onset: -0.0042158635, reward_timing: 0.63762814, reward_hit: 1.0, beat_count: 1, reference_beat_count: 1, onset_error_ms: 0.0, peak_error_db: 0.0, dtw_norm: 0.0042158635, attack_error_ms: 0.0",
            "reward_onset: -0.12756836, reward_timing: 0.0941551, reward_hit: 0.99654365, beat_count: 1, reference_beat_count: 1, onset_error_ms: 11.609978, peak_error_db: 0.006924727, dtw_norm: 0.12756836, attack_error_ms: 10.0",
        ];
        assert_scores_are(&RewardSettings::default(), &pinned);
        assert!(matches!(
            scorer(&RewardSettings::default()),
            ModeScorer::Soundtap(_)
        ));
    }

    /// The scores the single `ClipScorer` gave these clips before it was split by mode.
    #[test]
    fn paper_scores_are_pinned() {
        let pinned = [
            "reward_onset: -0.0, reward_timing: 1.0, reward_hit: 1.0, beat_count: 1, reference_beat_count: 1, onset_error_ms: 0.0, peak_error_db: 0.0, dtw_norm: 0.0, attack_error_ms: 0.0",
            "reward_onset: -0.3937322, reward_timing: 0.94360286, reward_hit: 1.0, beat_count: 1, reference_beat_count: 1, onset_error_ms: 58.049885, peak_error_db: -6.0101376, dtw_norm: 0.11995155, attack_error_ms: 49.977325",
            "reward_onset: -0.56802565, reward_timing: 0.97704756, reward_hit: 1.0, beat_count: 1, reference_beat_count: 1, onset_error_ms: 23.219955, peak_error_db: 4.0708337, dtw_norm: 0.11505517, attack_error_ms: 30.0",
            "reward_onset: -1.6763442, reward_timing: 0.0, reward_hit: 0.0, beat_count: 2, reference_beat_count: 1, onset_error_ms: 0.0, peak_error_db: 0.0115383295, dtw_norm: 0.26156628, attack_error_ms: 0.0",
            "reward_onset: 0.0, reward_timing: 0.0, reward_hit: 0.0, beat_count: 0, reference_beat_count: 1, onset_error_ms: NaN, peak_error_db: -53.445457, dtw_norm: 0.18986447, attack_error_ms: NaN",
            "reward_onset: -0.0, reward_timing: 1.0, reward_hit: 1.0, beat_count: 1, reference_beat_count: 1, onset_error_ms: 0.0, peak_error_db: 0.0, dtw_norm: 0.0042158635, attack_error_ms: 0.0",
            "reward_onset: -0.42714393, reward_timing: 0.98845714, reward_hit: 1.0, beat_count: 1, reference_beat_count: 1, onset_error_ms: 11.609978, peak_error_db: 0.006924727, dtw_norm: 0.12756836, attack_error_ms: 10.0",
        ];
        assert_scores_are(&RewardSettings::paper(), &pinned);
        assert!(matches!(
            scorer(&RewardSettings::paper()),
            ModeScorer::Paper(_)
        ));
    }

    #[test]
    fn a_clip_with_a_dropout_is_flagged_in_either_mode() {
        for settings in [RewardSettings::default(), RewardSettings::paper()] {
            let mut sut = scorer(&settings);
            let mut samples = clip(0.5, &[0.3]);
            samples[30_000..30_512].fill(0.0);
            let score = sut.score_episode(&samples);
            assert!(score.flags.contains(EpisodeFlags::AUDIO_DROPOUT));
            assert_eq!(score.beat_count, 1);
        }
    }

    #[test]
    fn an_unanalysable_clip_scores_the_worst_and_is_flagged_in_either_mode() {
        for settings in [RewardSettings::default(), RewardSettings::paper()] {
            let mut sut = scorer(&settings);
            let mut samples = clip(0.5, &[0.3]);
            samples[10] = f32::INFINITY;
            let score = sut.score_episode(&samples);
            assert!(score.flags.contains(EpisodeFlags::AUDIO_DROPOUT));
            assert_eq!(score.reward_onset, -ONSET_DTW_MAX as f32);
            assert!(score.peak_error_db.is_nan() && score.dtw_norm.is_nan());
        }
    }

    #[test]
    fn the_total_is_the_weighted_sum_of_eq_5_in_either_mode() {
        let parts = RewardParts {
            amp: 0.5,
            onset: -0.25,
            timing: 0.5,
            hit: 1.0,
        };
        let paper = scorer(&RewardSettings::paper()).total_reward(parts);
        assert!((paper - (0.5 - 25.0 + 50.0 + 100.0)).abs() < 1e-4);
        assert_eq!(paper, 125.5);
        assert_eq!(
            scorer(&RewardSettings::default()).total_reward(parts),
            15.25
        );
    }
}
