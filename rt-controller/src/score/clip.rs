//! The episode-end scoring: [`ClipScorer`].
//!
//! After the last step the whole episode clip is analysed once ([`ClipAnalyzer`]: onset
//! envelope, librosa onsets, the beats among them, peak level) and compared with the
//! reference, giving the end terms (eq. 2-4, by [`RewardFunction::score_episode`]) and the
//! metrics of the episode summary. The metrics are the same in both reward modes:
//!
//! | metric | from |
//! | --- | --- |
//! | `beat_count`, `reference_beat_count` | the beats of the clip and of the reference |
//! | `onset_error_ms` | mean absolute time error of the beats matched in order to the reference's ([`OnsetMatcher`], `reward.onset_miss_penalty_s`); NaN when none matched |
//! | `peak_error_db` | clip peak minus reference peak (dBFS) |
//! | `dtw_norm` | DTW of the raw onset envelopes, cost over path length |
//! | `attack_error_ms` | mean absolute error of the beats' attacks, each timed to the sample ([`measure_stroke`]), matched in order to the reference's own attacks timed the same way; NaN when none matched |
//!
//! The end terms' inputs depend on the mode. Soundtap scores `dtw_norm` and, for eq. 3, each
//! beat's attack timed to the sample against the reference beat's aimed attack
//! ([`ReferenceAim`]: its own attack, moved inside its onset frame's window when it sits near an
//! edge), plus the librosa beats' own error: librosa's beats come in 11.6 ms frames, which
//! alone would give the timing term no slope inside a frame, while the attack alone would not
//! see a beat that librosa places in another frame (a motor sound just before the attack, say).
//! Paper scores the onsets and the DTW cost of the clips after
//! [`PaperPreprocess`].
//!
//! A clip that cannot be analysed (a non-finite sample) scores the worst end terms, NaN
//! metrics and [`EpisodeFlags::AUDIO_DROPOUT`]; so does a clip with a dropout
//! ([`has_dropout`]), which is scored normally but flagged.

use shared::config::{RewardMode, RewardSettings};
use shared::features::{ClipAnalyzer, ClipFeatures, Dtw, FeatureError, SAMPLE_RATE_HZ};
use shared::msg::{EpisodeFlags, SuccessCriterion};
use shared::reference::ReferenceTap;
use shared::reward::{EpisodeInputs, ONSET_DTW_MAX, OnsetMatcher, RewardFunction, RewardWeights};

use super::aim::ReferenceAim;
use super::attack::measure_stroke;
use super::dropout::has_dropout;
use super::paper::PaperPreprocess;
use crate::control::scoring::{EpisodeScore, EpisodeScorer, RewardParts};

/// The paper mode's processed reference and scratch for the processed clip.
#[derive(Debug, Clone)]
struct PaperScoring {
    generated: PaperPreprocess,
    reference_envelope: Vec<f64>,
    reference_onsets_s: Vec<f64>,
}

/// What the episode-end scoring keeps of the reference.
#[derive(Debug, Clone)]
struct ReferenceFeatures {
    envelope: Vec<f64>,
    beats_s: Vec<f64>,
    /// The strokes and their frame-centre offsets.
    aim: ReferenceAim,
    /// Each beat's aimed attack (s, to the sample).
    attack_targets_s: Vec<f64>,
    /// Each beat's own attack (s, to the sample).
    attacks_s: Vec<f64>,
    peak_dbfs: f64,
}

/// Eq. 2-5 and the episode metrics against one reference; allocates nothing after
/// construction for clips up to the reference's length plus one step.
#[derive(Debug)]
pub struct ClipScorer {
    reward: RewardFunction,
    weights: RewardWeights,
    metrics: OnsetMatcher,
    onset_miss_penalty_s: f64,
    timing_scale_s: f64,
    analyzer: ClipAnalyzer,
    features: ClipFeatures,
    dtw: Dtw,
    reference: ReferenceFeatures,
    generated_attacks_s: Vec<f64>,
    paper: Option<PaperScoring>,
}

impl ClipScorer {
    /// A scorer for clips of about `reference`'s length under `settings`, aiming eq. 3 inside
    /// `criterion`'s attack bound.
    pub fn new(
        settings: &RewardSettings,
        criterion: &SuccessCriterion,
        reference: &ReferenceTap,
    ) -> Result<Self, FeatureError> {
        let max_len = reference.samples().len() + reference.samples_per_step();
        let mut analyzer = ClipAnalyzer::new(SAMPLE_RATE_HZ, max_len)?;
        let mut features = ClipFeatures::with_capacity(max_len);
        let frames = features.onset_env.capacity();
        let attack_bound_s = criterion.attack_error_ms_max.map(|ms| f64::from(ms) * 1e-3);
        let aim = ReferenceAim::measure(reference, &mut analyzer, &mut features, attack_bound_s)?;
        let attack_targets_s = aim.attack_targets_s().collect();
        let attacks_s = aim.strokes().iter().map(|s| s.attack_s).collect();
        let paper = match settings.mode {
            RewardMode::Soundtap => None,
            RewardMode::Paper => {
                let mut processed = PaperPreprocess::new(settings.hit_threshold_dbfs, max_len);
                processed.process(&mut analyzer, reference.samples())?;
                Some(PaperScoring {
                    reference_envelope: processed.envelope().to_vec(),
                    reference_onsets_s: processed.onset_times_s().to_vec(),
                    generated: processed,
                })
            }
        };
        let onsets = reference.onset_times_s().len() + reference.beat_times_s().len();
        Ok(Self {
            reward: RewardFunction::with_onset_capacity(settings, onsets),
            weights: settings.weights(),
            metrics: OnsetMatcher::with_capacity(reference.beat_times_s().len()),
            onset_miss_penalty_s: settings.onset_miss_penalty_s,
            timing_scale_s: settings.timing_scale_s,
            analyzer,
            features,
            dtw: Dtw::new(frames, frames),
            reference: ReferenceFeatures {
                envelope: reference.onset_env().to_vec(),
                beats_s: reference.beat_times_s().to_vec(),
                aim,
                attack_targets_s,
                attacks_s,
                peak_dbfs: reference.peak_dbfs(),
            },
            generated_attacks_s: Vec::with_capacity(frames),
            paper,
        })
    }

    /// The reference's strokes and where inside its onset frames they are aimed.
    pub fn reference_aim(&self) -> &ReferenceAim {
        &self.reference.aim
    }

    /// Aims eq. 3 at `attacks_s` (s, one per reference beat, in order) instead of the
    /// reference's aim: where the warm start found the rig's own tap keeps the reference's
    /// frames. Beats past `attacks_s` keep their aim; allocates nothing.
    pub fn aim_at(&mut self, attacks_s: &[f64]) {
        self.reference
            .attack_targets_s
            .iter_mut()
            .zip(attacks_s)
            .for_each(|(target, &attack)| *target = attack);
    }

    /// Where eq. 3 aims each beat's attack now (s).
    pub fn attack_targets_s(&self) -> &[f64] {
        &self.reference.attack_targets_s
    }

    fn score(&mut self, clip: &[f32]) -> Result<EpisodeScore, FeatureError> {
        self.analyzer.analyze_into(clip, &mut self.features)?;
        let reference = &self.reference;
        let dtw_norm = self
            .dtw
            .align(&self.features.onset_env, &reference.envelope)?
            .dtw_norm;
        let beats_s = &self.features.beat_times_s;
        let matched = self.metrics.score(
            beats_s,
            &reference.beats_s,
            self.onset_miss_penalty_s,
            self.timing_scale_s,
        );
        self.generated_attacks_s.clear();
        let room = self.generated_attacks_s.capacity();
        self.generated_attacks_s.extend(
            beats_s
                .iter()
                .take(room)
                .map(|&beat_s| measure_stroke(clip, SAMPLE_RATE_HZ, beat_s).attack_s),
        );
        let attacks = self.metrics.score(
            &self.generated_attacks_s,
            &reference.attacks_s,
            self.onset_miss_penalty_s,
            self.timing_scale_s,
        );
        let (generated_onsets_s, reference_onsets_s, dtw_distance) = match &mut self.paper {
            None => (
                self.generated_attacks_s.as_slice(),
                reference.attack_targets_s.as_slice(),
                dtw_norm,
            ),
            Some(paper) => {
                paper.generated.process(&mut self.analyzer, clip)?;
                let cost = self
                    .dtw
                    .align(paper.generated.envelope(), &paper.reference_envelope)?
                    .cost_end;
                (
                    paper.generated.onset_times_s(),
                    paper.reference_onsets_s.as_slice(),
                    cost,
                )
            }
        };
        let end = self.reward.score_episode(&EpisodeInputs {
            generated_onsets_s,
            reference_onsets_s,
            generated_peak_dbfs: self.features.peak_dbfs,
            reference_peak_dbfs: reference.peak_dbfs,
            beat_error_s: matched.mean_abs_error_s.unwrap_or(0.0),
            dtw_distance,
        });
        Ok(EpisodeScore {
            reward_onset: end.onset as f32,
            reward_timing: end.timing.reward as f32,
            reward_hit: end.hit as f32,
            beat_count: count(self.features.beat_count()),
            reference_beat_count: count(reference.beats_s.len()),
            onset_error_ms: matched
                .mean_abs_error_s
                .map_or(f32::NAN, |e| (e * 1000.0) as f32),
            peak_error_db: (self.features.peak_dbfs - reference.peak_dbfs) as f32,
            dtw_norm: dtw_norm as f32,
            attack_error_ms: attacks
                .mean_abs_error_s
                .map_or(f32::NAN, |e| (e * 1000.0) as f32),
            flags: EpisodeFlags::CLEAN,
        })
    }
}

/// A count as the summary's `u32`.
fn count(n: usize) -> u32 {
    u32::try_from(n).unwrap_or(u32::MAX)
}

impl EpisodeScorer for ClipScorer {
    fn score_episode(&mut self, clip: &[f32]) -> EpisodeScore {
        let scored = self.score(clip).unwrap_or(EpisodeScore {
            reward_onset: -ONSET_DTW_MAX as f32,
            reward_timing: 0.0,
            reward_hit: 0.0,
            beat_count: 0,
            reference_beat_count: count(self.reference.beats_s.len()),
            onset_error_ms: f32::NAN,
            peak_error_db: f32::NAN,
            dtw_norm: f32::NAN,
            attack_error_ms: f32::NAN,
            flags: EpisodeFlags::AUDIO_DROPOUT,
        });
        if has_dropout(clip) {
            EpisodeScore {
                flags: scored.flags.with(EpisodeFlags::AUDIO_DROPOUT),
                ..scored
            }
        } else {
            scored
        }
    }

    fn total_reward(&self, parts: RewardParts) -> f32 {
        self.weights.combine(&shared::reward::RewardParts {
            amp: f64::from(parts.amp),
            onset: f64::from(parts.onset),
            timing: f64::from(parts.timing),
            hit: f64::from(parts.hit),
        }) as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A decaying 400 Hz burst of peak `amplitude` at each of `at_s`, in faint noise.
    fn clip(amplitude: f32, at_s: &[f64]) -> Vec<f32> {
        let mut clip: Vec<f32> = (0..44_100)
            .map(|n| 1e-3 * (((n * 7919) % 17) as f32 / 8.0 - 1.0))
            .collect();
        for &t0 in at_s {
            let start = (t0 * 44_100.0) as usize;
            for (n, s) in clip[start..].iter_mut().take(4_000).enumerate() {
                let t = n as f32 / 44_100.0;
                *s +=
                    amplitude * (-t / 0.01).exp() * (2.0 * std::f32::consts::PI * 400.0 * t).sin();
            }
        }
        clip
    }

    fn reference() -> ReferenceTap {
        ReferenceTap::from_samples(&clip(0.5, &[0.3]), 50, 1.0).unwrap()
    }

    fn scorer(settings: &RewardSettings) -> ClipScorer {
        ClipScorer::new(settings, &SuccessCriterion::SOUNDTAP, &reference()).unwrap()
    }

    #[test]
    fn the_reference_itself_scores_perfectly_in_soundtap_mode() {
        let settings = RewardSettings::default();
        let mut sut = scorer(&settings);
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
        let mut sut = scorer(&RewardSettings::default());
        let target_s = sut.reference.attack_targets_s[0];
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
    fn a_late_quiet_tap_shows_in_every_metric() {
        let mut sut = scorer(&RewardSettings::default());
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
        let mut sut = scorer(&RewardSettings::default());
        let score = sut.score_episode(&clip(0.0, &[]));
        assert_eq!(score.beat_count, 0);
        assert!(score.onset_error_ms.is_nan());
        assert_eq!(score.reward_hit, 0.0);
        assert!(score.reward_onset.is_finite() && score.reward_timing.is_finite());
    }

    #[test]
    fn a_double_tap_against_a_single_reference_has_the_wrong_beat_count() {
        let mut sut = scorer(&RewardSettings::default());
        let score = sut.score_episode(&clip(0.5, &[0.3, 0.6]));
        assert_eq!((score.beat_count, score.reference_beat_count), (2, 1));
        assert_eq!(score.reward_hit, 0.0);
        assert!(score.onset_error_ms.abs() < 12.0);
    }

    #[test]
    fn paper_mode_scores_the_normalised_clips_and_keeps_the_metrics() {
        let mut sut = scorer(&RewardSettings::paper());
        let same = sut.score_episode(&clip(0.5, &[0.3]));
        assert_eq!(same.reward_onset, 0.0);
        assert_eq!(same.reward_hit, 1.0);
        assert_eq!(same.reward_timing, 1.0);
        // Half as loud: the normalised envelope barely changes, the peak metric does.
        let quieter = sut.score_episode(&clip(0.25, &[0.3]));
        assert!(quieter.reward_onset > -2.0, "{}", quieter.reward_onset);
        assert!((quieter.peak_error_db + 6.0).abs() < 0.5);
        // Under the 0.0155 threshold the paper earns no end terms at all.
        let untouched = sut.score_episode(&clip(0.01, &[0.3]));
        assert_eq!(
            (
                untouched.reward_onset,
                untouched.reward_timing,
                untouched.reward_hit
            ),
            (0.0, 0.0, 0.0)
        );
    }

    #[test]
    fn a_clip_with_a_dropout_is_flagged() {
        let mut sut = scorer(&RewardSettings::default());
        let mut samples = clip(0.5, &[0.3]);
        samples[30_000..30_512].fill(0.0);
        let score = sut.score_episode(&samples);
        assert!(score.flags.contains(EpisodeFlags::AUDIO_DROPOUT));
        assert_eq!(score.beat_count, 1);
    }

    #[test]
    fn an_unanalysable_clip_scores_the_worst_and_is_flagged() {
        let mut sut = scorer(&RewardSettings::default());
        let mut samples = clip(0.5, &[0.3]);
        samples[10] = f32::INFINITY;
        let score = sut.score_episode(&samples);
        assert!(score.flags.contains(EpisodeFlags::AUDIO_DROPOUT));
        assert_eq!(score.reward_onset, -ONSET_DTW_MAX as f32);
        assert!(score.peak_error_db.is_nan() && score.dtw_norm.is_nan());
    }

    #[test]
    fn the_total_is_the_weighted_sum_of_eq_5() {
        let settings = RewardSettings::paper();
        let sut = scorer(&settings);
        let total = sut.total_reward(RewardParts {
            amp: 0.5,
            onset: -0.25,
            timing: 0.5,
            hit: 1.0,
        });
        assert!((total - (0.5 - 25.0 + 50.0 + 100.0)).abs() < 1e-4);
    }
}
