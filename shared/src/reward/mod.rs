//! The paper's reward, eq. 1-5, as pure functions of plain numbers.
//!
//! - [`RewardFunction`]: built from the `[reward]` settings; [`RewardFunction::step_reward`] scores
//!   eq. 1 every step, [`RewardFunction::score_episode`] scores eq. 2-4 once after the last step
//!   from an [`EpisodeInputs`] into an [`EpisodeScore`].
//! - [`RewardWeights`] and [`RewardParts`]: eq. 5, the weighted sum of the four terms.
//! - One file per term: [`amplitude`] (eq. 1), [`onset_strength`] (eq. 2), [`timing`] (eq. 3,
//!   with the [`OnsetMatcher`] and its [`TimingScore`]), [`hit`] (eq. 4).
//!
//! Inputs are levels, onset times, a peak and a DTW distance; the audio features behind them come
//! from `shared::features`. Nothing here allocates except [`OnsetMatcher`]'s scratch, sized once.
//!
//! # The two readings ([`RewardMode`])
//! | | soundtap (default) | paper (the paper's public code) |
//! | --- | --- | --- |
//! | step level | window RMS in dBFS (`features`) | `100 mean\|x\|`, reference samples / 20 ([`paper_level`], [`paper_reference_level`]) |
//! | eq. 1 | `exp(-\|g - r\| / amp_scale_db)` | `exp(-\|g - r\|)` |
//! | eq. 2 DTW input | normalised DTW of the raw envelopes | DTW cost of max-normalised envelopes of clips whose samples under the threshold were zeroed |
//! | eq. 3 | ordered matching, `exp(-(mean \|dt\| + penalty * unmatched) / timing_scale_s)` | `exp(-\|\|t_g - t_r\|\| / timing_scale_s)`; 0 when the counts differ |
//! | eq. 4 | 1 if counts equal and peak >= threshold, times `exp(-\|peak - reference peak\| / hit_level_scale_db)` when that scale is set | the beat count if the counts are equal |
//! | gate | none | peak below the threshold: eq. 2-4 all 0 ("did not touch") |
//!
//! The paper code gated on `peak > 0.0155`; here the gate is `peak_dbfs >= threshold` in both
//! modes, which differs only at exact equality.
//!
//! # Non-finite inputs
//! No reward is ever NaN or infinite. A non-finite level scores eq. 1 as 0; a NaN, negative or
//! huge DTW distance scores eq. 2 as `-ONSET_DTW_MAX`; a non-finite onset time scores eq. 3 as 0
//! with nothing matched; a NaN peak is below every threshold (no hit; in paper mode, no touch).

pub mod amplitude;
pub mod hit;
pub mod onset_strength;
pub mod timing;

pub use amplitude::{PAPER_AMP_SCALE, amplitude_reward, paper_level, paper_reference_level};
pub use hit::{hit_reward, paper_hit_reward};
pub use onset_strength::{ONSET_DTW_MAX, onset_strength_reward};
pub use timing::{OnsetMatcher, TimingScore, paper_timing_reward};

use crate::config::{RewardMode, RewardSettings};

/// Reference onsets a [`RewardFunction::new`] scores without allocating (a 1 s clip holds far
/// fewer).
const DEFAULT_ONSET_CAPACITY: usize = 32;

/// `exp(-distance / scale)`, with 0 (the worst value) whenever the quotient is NaN.
fn decay(distance: f64, scale: f64) -> f64 {
    let value = (-distance / scale).exp();
    if value.is_nan() { 0.0 } else { value }
}

/// How close the generated peak is to the reference's, for soundtap's graded hit:
/// `exp(-|generated - reference| / scale_db)`, or 1 with a scale of 0 (the binary hit).
fn level_match(generated_dbfs: f64, reference_dbfs: f64, scale_db: f64) -> f64 {
    if scale_db > 0.0 {
        decay((generated_dbfs - reference_dbfs).abs(), scale_db)
    } else {
        1.0
    }
}

/// The weights of eq. 5 (unitless).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RewardWeights {
    /// w_a, of the amplitude term (eq. 1).
    pub amp: f64,
    /// w_os, of the onset-strength term (eq. 2).
    pub onset: f64,
    /// w_ot, of the onset-timing term (eq. 3).
    pub timing: f64,
    /// w_h, of the hit term (eq. 4).
    pub hit: f64,
}

impl RewardWeights {
    /// Eq. 5: `w_a amp + w_os onset + w_ot timing + w_h hit`.
    pub fn combine(&self, parts: &RewardParts) -> f64 {
        self.amp * parts.amp
            + self.onset * parts.onset
            + self.timing * parts.timing
            + self.hit * parts.hit
    }
}

/// The four unweighted terms of one step's reward; the end terms are 0 except on the last step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RewardParts {
    /// Amplitude term, eq. 1.
    pub amp: f64,
    /// Onset-strength term, eq. 2.
    pub onset: f64,
    /// Onset-timing term, eq. 3.
    pub timing: f64,
    /// Hit term, eq. 4.
    pub hit: f64,
}

impl RewardParts {
    /// The parts of a step that is not the last: only the amplitude term.
    pub fn amplitude_only(amp: f64) -> Self {
        Self {
            amp,
            ..Self::default()
        }
    }
}

/// What the end-of-episode terms are computed from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeInputs<'a> {
    /// Onset times detected in the generated clip (s from the episode's start, ascending); the
    /// beat count is their number.
    pub generated_onsets_s: &'a [f64],
    /// Onset times of the reference (s from its start, ascending); the beat count is their number.
    pub reference_onsets_s: &'a [f64],
    /// Peak level of the generated clip (dBFS, `20 log10(max |x|)`).
    pub generated_peak_dbfs: f64,
    /// Peak level of the reference (dBFS); what soundtap's graded hit compares with.
    pub reference_peak_dbfs: f64,
    /// Soundtap mode: the mean absolute error of the librosa beats matched to the reference's
    /// (s; 0 when none matched), added to eq. 3's error, so the timing term also asks for the
    /// reference's onset frames; not read in paper mode.
    pub beat_error_s: f64,
    /// DTW distance between the generated and the reference onset-strength envelopes (eq. 2;
    /// which DTW depends on the mode, see the module docs).
    pub dtw_distance: f64,
}

/// The end-of-episode terms, unweighted, with their weighted sum.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeScore {
    /// Onset-strength term, eq. 2.
    pub onset: f64,
    /// Onset-timing term (eq. 3, in `timing.reward`) and the onset-matching metrics.
    pub timing: TimingScore,
    /// Hit term, eq. 4.
    pub hit: f64,
    /// The generated peak reached `hit_threshold_dbfs`.
    pub touched: bool,
    /// `w_os onset + w_ot timing + w_h hit`: what the last step adds to its eq. 1 reward.
    pub weighted_total: f64,
}

impl EpisodeScore {
    /// The last step's four parts: its own amplitude term and this episode's end terms.
    pub fn parts(&self, last_step_amp: f64) -> RewardParts {
        RewardParts {
            amp: last_step_amp,
            onset: self.onset,
            timing: self.timing.reward,
            hit: self.hit,
        }
    }
}

/// The reward of eq. 1-5 under one `[reward]` configuration.
#[derive(Debug, Clone)]
pub struct RewardFunction {
    settings: RewardSettings,
    matcher: OnsetMatcher,
}

impl RewardFunction {
    /// A reward function for validated `settings`, scoring references of up to 32 onsets
    /// without allocating.
    pub fn new(settings: &RewardSettings) -> Self {
        Self::with_onset_capacity(settings, DEFAULT_ONSET_CAPACITY)
    }

    /// A reward function that scores references of up to `reference_onsets` onsets without
    /// allocating.
    pub fn with_onset_capacity(settings: &RewardSettings, reference_onsets: usize) -> Self {
        Self {
            settings: settings.clone(),
            matcher: OnsetMatcher::with_capacity(reference_onsets),
        }
    }

    /// Which reading of the reward this computes.
    pub fn mode(&self) -> RewardMode {
        self.settings.mode
    }

    /// The weights of eq. 5.
    pub fn weights(&self) -> RewardWeights {
        self.settings.weights()
    }

    /// Eq. 1 for one step, unweighted, in [0, 1]. The levels are the mode's step levels: dBFS
    /// RMS in soundtap mode, [`paper_level`] / [`paper_reference_level`] in paper mode.
    pub fn step_reward(&self, generated_level: f64, reference_level: f64) -> f64 {
        let scale = match self.settings.mode {
            RewardMode::Soundtap => self.settings.amp_scale_db,
            RewardMode::Paper => PAPER_AMP_SCALE,
        };
        amplitude_reward(generated_level, reference_level, scale)
    }

    /// Eq. 2-4 after the last step, and their weighted sum.
    pub fn score_episode(&mut self, inputs: &EpisodeInputs<'_>) -> EpisodeScore {
        let s = &self.settings;
        let generated_beats = inputs.generated_onsets_s.len();
        let reference_beats = inputs.reference_onsets_s.len();
        let touched = inputs.generated_peak_dbfs >= s.hit_threshold_dbfs;
        let matched = self.matcher.score(
            inputs.generated_onsets_s,
            inputs.reference_onsets_s,
            s.onset_miss_penalty_s,
            s.timing_scale_s,
        );
        let (onset, timing, hit) = match s.mode {
            RewardMode::Soundtap => (
                onset_strength_reward(inputs.dtw_distance),
                TimingScore {
                    reward: matched.reward * decay(inputs.beat_error_s.abs(), s.timing_scale_s),
                    ..matched
                },
                hit_reward(
                    generated_beats,
                    reference_beats,
                    inputs.generated_peak_dbfs,
                    s.hit_threshold_dbfs,
                ) * level_match(
                    inputs.generated_peak_dbfs,
                    inputs.reference_peak_dbfs,
                    s.hit_level_scale_db,
                ),
            ),
            RewardMode::Paper if !touched => (
                0.0,
                TimingScore {
                    reward: 0.0,
                    ..matched
                },
                0.0,
            ),
            RewardMode::Paper => (
                onset_strength_reward(inputs.dtw_distance),
                TimingScore {
                    reward: paper_timing_reward(
                        inputs.generated_onsets_s,
                        inputs.reference_onsets_s,
                        s.timing_scale_s,
                    ),
                    ..matched
                },
                paper_hit_reward(generated_beats, reference_beats),
            ),
        };
        let weights = s.weights();
        EpisodeScore {
            onset,
            timing,
            hit,
            touched,
            weighted_total: weights.onset * onset
                + weights.timing * timing.reward
                + weights.hit * hit,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn assert_close(actual: f64, expected: f64) {
        assert!((actual - expected).abs() < 1e-9, "{actual} != {expected}");
    }

    /// Soundtap's reading with unit weights, a 20 ms timing scale and a binary hit: the values
    /// the hand-computed terms below are worked out for.
    fn soundtap_settings() -> RewardSettings {
        RewardSettings {
            w_timing: 1.0,
            w_hit: 1.0,
            timing_scale_s: 0.02,
            hit_level_scale_db: 0.0,
            ..RewardSettings::default()
        }
    }

    fn soundtap() -> RewardFunction {
        RewardFunction::new(&soundtap_settings())
    }

    fn paper() -> RewardFunction {
        RewardFunction::new(&RewardSettings::paper())
    }

    #[test]
    fn a_graded_hit_shrinks_with_the_peak_error_and_a_zero_scale_keeps_it_binary() {
        let inputs = EpisodeInputs {
            generated_onsets_s: &[0.25],
            reference_onsets_s: &[0.25],
            generated_peak_dbfs: -9.0,
            reference_peak_dbfs: -6.0,
            beat_error_s: 0.0,
            dtw_distance: 0.0,
        };
        assert_eq!(soundtap().score_episode(&inputs).hit, 1.0);
        let mut graded = RewardFunction::new(&RewardSettings {
            hit_level_scale_db: 3.0,
            ..soundtap_settings()
        });
        assert_close(graded.score_episode(&inputs).hit, (-1.0f64).exp());
    }

    #[test]
    fn a_beat_in_another_onset_frame_costs_timing_in_soundtap_mode_only() {
        let inputs = EpisodeInputs {
            generated_onsets_s: &[0.25],
            reference_onsets_s: &[0.25],
            generated_peak_dbfs: -6.0,
            reference_peak_dbfs: -6.0,
            beat_error_s: 0.0232,
            dtw_distance: 0.0,
        };
        let timing = soundtap().score_episode(&inputs).timing;
        assert_close(timing.reward, (-0.0232f64 / 0.02).exp());
        assert_eq!(timing.mean_abs_error_s, Some(0.0));
        assert_eq!(paper().score_episode(&inputs).timing.reward, 1.0);
    }

    #[test]
    fn weights_combine_the_parts_as_eq_5() {
        let sut = RewardWeights {
            amp: 1.0,
            onset: 100.0,
            timing: 100.0,
            hit: 100.0,
        };
        let parts = RewardParts {
            amp: 0.5,
            onset: -2.0,
            timing: 0.25,
            hit: 1.0,
        };
        assert_eq!(sut.combine(&parts), -74.5);
    }

    #[test]
    fn amplitude_only_parts_combine_to_the_weighted_amplitude() {
        let sut = RewardSettings {
            w_amp: 2.0,
            ..RewardSettings::default()
        }
        .weights();
        assert_eq!(sut.combine(&RewardParts::amplitude_only(0.25)), 0.5);
    }

    #[test]
    fn soundtap_step_reward_uses_the_configured_db_scale() {
        assert_close(soundtap().step_reward(-30.0, -24.0), (-1.0f64).exp());
    }

    #[test]
    fn paper_step_reward_uses_the_paper_codes_unit_scale() {
        assert_close(paper().step_reward(2.0, 1.5), (-0.5f64).exp());
    }

    #[test]
    fn soundtap_episode_is_scored_from_hand_computed_terms() {
        let mut sut = soundtap();
        let score = sut.score_episode(&EpisodeInputs {
            generated_onsets_s: &[0.26],
            reference_onsets_s: &[0.255],
            generated_peak_dbfs: -10.0,
            reference_peak_dbfs: -6.0,
            beat_error_s: 0.0,
            dtw_distance: 0.5,
        });
        assert_eq!(score.onset, -0.5);
        assert_close(score.timing.reward, 0.778_800_783_071_404_9);
        assert_eq!(score.hit, 1.0);
        assert!(score.touched);
        assert_close(score.weighted_total, 1.278_800_783_071_405);
    }

    #[test]
    fn last_step_parts_combine_to_its_amplitude_plus_the_episode_total() {
        let mut sut = soundtap();
        let score = sut.score_episode(&EpisodeInputs {
            generated_onsets_s: &[0.3, 0.6],
            reference_onsets_s: &[0.255, 0.65],
            generated_peak_dbfs: -3.0,
            reference_peak_dbfs: -6.0,
            beat_error_s: 0.0,
            dtw_distance: 1.25,
        });
        let total = sut.weights().combine(&score.parts(0.4));
        assert_close(total, 0.4 + score.weighted_total);
    }

    #[test]
    fn soundtap_silent_episode_scores_finite_terms() {
        let mut sut = soundtap();
        let score = sut.score_episode(&EpisodeInputs {
            generated_onsets_s: &[],
            reference_onsets_s: &[0.255, 0.65],
            generated_peak_dbfs: -60.0,
            reference_peak_dbfs: -6.0,
            beat_error_s: 0.0,
            dtw_distance: 2.0,
        });
        assert!(!score.touched);
        assert_eq!(score.hit, 0.0);
        assert_eq!(score.timing.missing, 2);
        assert_close(score.timing.reward, (-10.0f64).exp());
        assert!(score.weighted_total.is_finite());
    }

    #[test]
    fn paper_episode_is_scored_as_the_paper_code_did() {
        let mut sut = paper();
        let score = sut.score_episode(&EpisodeInputs {
            generated_onsets_s: &[0.30, 0.62],
            reference_onsets_s: &[0.255, 0.65],
            generated_peak_dbfs: -10.0,
            reference_peak_dbfs: -6.0,
            beat_error_s: 0.0,
            dtw_distance: 3.0,
        });
        assert_eq!(score.onset, -3.0);
        assert_close(score.timing.reward, 0.947_353_217_937_235_7);
        assert_eq!(score.hit, 2.0);
        assert_close(score.weighted_total, -5.264_678_206_276_415);
        // The metrics still come from the ordered matching.
        assert_eq!(score.timing.matched_pairs, 2);
        assert_close(score.timing.mean_abs_error_s.unwrap(), 0.0375);
    }

    #[test]
    fn paper_episode_below_the_threshold_earns_no_end_terms() {
        let mut sut = paper();
        let score = sut.score_episode(&EpisodeInputs {
            generated_onsets_s: &[0.255],
            reference_onsets_s: &[0.255],
            generated_peak_dbfs: -40.0,
            reference_peak_dbfs: -6.0,
            beat_error_s: 0.0,
            dtw_distance: 3.0,
        });
        assert!(!score.touched);
        assert_eq!(
            (score.onset, score.timing.reward, score.hit),
            (0.0, 0.0, 0.0)
        );
        assert_eq!(score.weighted_total, 0.0);
        assert_eq!(score.timing.matched_pairs, 1);
    }

    #[test]
    fn paper_episode_with_a_wrong_count_earns_no_timing_or_hit() {
        let mut sut = paper();
        let score = sut.score_episode(&EpisodeInputs {
            generated_onsets_s: &[0.255],
            reference_onsets_s: &[0.255, 0.65],
            generated_peak_dbfs: -10.0,
            reference_peak_dbfs: -6.0,
            beat_error_s: 0.0,
            dtw_distance: 1.0,
        });
        assert_eq!(
            (score.onset, score.timing.reward, score.hit),
            (-1.0, 0.0, 0.0)
        );
        assert_eq!(score.weighted_total, -100.0);
    }

    #[test]
    fn nan_inputs_give_finite_worst_case_scores_in_both_modes() {
        for mut sut in [soundtap(), paper()] {
            assert_eq!(sut.step_reward(f64::NAN, -20.0), 0.0);
            let score = sut.score_episode(&EpisodeInputs {
                generated_onsets_s: &[f64::NAN],
                reference_onsets_s: &[0.255],
                generated_peak_dbfs: f64::NAN,
                reference_peak_dbfs: -6.0,
                beat_error_s: 0.0,
                dtw_distance: f64::NAN,
            });
            assert!(!score.touched);
            assert_eq!(score.hit, 0.0);
            assert_eq!(score.timing.reward, 0.0);
            assert!(score.onset.is_finite() && score.weighted_total.is_finite());
        }
    }

    #[test]
    fn nan_dtw_with_a_loud_peak_scores_the_worst_onset_term() {
        let mut sut = soundtap();
        let score = sut.score_episode(&EpisodeInputs {
            generated_onsets_s: &[0.255],
            reference_onsets_s: &[0.255],
            generated_peak_dbfs: -6.0,
            reference_peak_dbfs: -6.0,
            beat_error_s: 0.0,
            dtw_distance: f64::NAN,
        });
        assert_eq!(score.onset, -ONSET_DTW_MAX);
    }
}
