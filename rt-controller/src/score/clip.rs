//! What the episode scorers of both reward modes share: [`ClipScoring`], the whole-clip
//! analysis against the reference ([`ClipAnalysis`]), the episode metrics and eq. 2-5 from what
//! the mode compares ([`ModeComparison`]).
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
//! The end terms' inputs depend on the mode: [`super::SoundtapScorer`] compares the beats'
//! attacks with the reference's aimed ones and scores `dtw_norm`, [`super::PaperScorer`] the
//! onsets and the DTW cost of the clips after the paper's preprocessing.
//!
//! A clip that cannot be analysed (a non-finite sample) scores the worst end terms, NaN
//! metrics and [`EpisodeFlags::AUDIO_DROPOUT`]; so does a clip with a dropout
//! ([`has_dropout`]), which is scored normally but flagged.

use shared::config::RewardSettings;
use shared::features::{ClipAnalyzer, ClipFeatures, Dtw, FeatureError, SAMPLE_RATE_HZ};
use shared::msg::{EpisodeFlags, SuccessCriterion};
use shared::reference::ReferenceTap;
use shared::reward::{EpisodeInputs, ONSET_DTW_MAX, OnsetMatcher, RewardFunction, RewardWeights};

use super::aim::ReferenceAim;
use super::attack::measure_stroke;
use super::dropout::has_dropout;
use crate::control::scoring::{EpisodeScore, RewardParts};

/// The longest clip (samples) a scorer for `reference` takes without allocating: its length
/// plus one step.
pub fn clip_capacity_samples(reference: &ReferenceTap) -> usize {
    reference.samples().len() + reference.samples_per_step()
}

/// What the analysis keeps of the reference.
#[derive(Debug, Clone)]
struct ReferenceFeatures {
    envelope: Vec<f64>,
    beats_s: Vec<f64>,
    /// The strokes and their frame-centre offsets.
    aim: ReferenceAim,
    /// Each beat's own attack (s, to the sample).
    attacks_s: Vec<f64>,
    peak_dbfs: f64,
}

/// The whole-clip analysis against one reference and the metrics both modes report, with the
/// analyser and DTW a mode may use again; allocates nothing after construction for clips up to
/// [`clip_capacity_samples`].
#[derive(Debug)]
pub struct ClipAnalysis {
    analyzer: ClipAnalyzer,
    features: ClipFeatures,
    dtw: Dtw,
    matcher: OnsetMatcher,
    onset_miss_penalty_s: f64,
    timing_scale_s: f64,
    reference: ReferenceFeatures,
    generated_attacks_s: Vec<f64>,
}

/// The metrics of one analysed clip.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClipMetrics {
    /// DTW of the raw onset envelopes, cost over path length.
    pub dtw_norm: f64,
    /// Mean absolute error of the beats matched to the reference's (s); none when none matched.
    pub beat_error_s: Option<f64>,
    /// Mean absolute error of the beats' attacks matched to the reference's own (s); none when
    /// none matched.
    pub attack_error_s: Option<f64>,
    /// Peak level of the clip (dBFS).
    pub peak_dbfs: f64,
}

impl ClipAnalysis {
    fn new(
        settings: &RewardSettings,
        criterion: &SuccessCriterion,
        reference: &ReferenceTap,
    ) -> Result<Self, FeatureError> {
        let max_len = clip_capacity_samples(reference);
        let mut analyzer = ClipAnalyzer::new(SAMPLE_RATE_HZ, max_len)?;
        let mut features = ClipFeatures::with_capacity(max_len);
        let frames = features.onset_env.capacity();
        let attack_bound_s = criterion.attack_error_ms_max.map(|ms| f64::from(ms) * 1e-3);
        let aim = ReferenceAim::measure(reference, &mut analyzer, &mut features, attack_bound_s)?;
        let attacks_s = aim.strokes().iter().map(|s| s.attack_s).collect();
        Ok(Self {
            analyzer,
            features,
            dtw: Dtw::new(frames, frames),
            matcher: OnsetMatcher::with_capacity(reference.beat_times_s().len()),
            onset_miss_penalty_s: settings.onset_miss_penalty_s,
            timing_scale_s: settings.timing_scale_s,
            reference: ReferenceFeatures {
                envelope: reference.onset_env().to_vec(),
                beats_s: reference.beat_times_s().to_vec(),
                aim,
                attacks_s,
                peak_dbfs: reference.peak_dbfs(),
            },
            generated_attacks_s: Vec::with_capacity(frames),
        })
    }

    /// The reference's strokes and where inside its onset frames they are aimed.
    pub fn reference_aim(&self) -> &ReferenceAim {
        &self.reference.aim
    }

    /// The last analysed clip's beats' attacks (s, to the sample).
    pub fn generated_attacks_s(&self) -> &[f64] {
        &self.generated_attacks_s
    }

    /// The analyser, for a mode's own analysis of a clip.
    pub fn analyzer_mut(&mut self) -> &mut ClipAnalyzer {
        &mut self.analyzer
    }

    /// The DTW scratch, for a mode's own alignment.
    pub fn dtw_mut(&mut self) -> &mut Dtw {
        &mut self.dtw
    }

    /// Analyses `clip` and measures it against the reference.
    fn analyse(&mut self, clip: &[f32]) -> Result<ClipMetrics, FeatureError> {
        self.analyzer.analyze_into(clip, &mut self.features)?;
        let reference = &self.reference;
        let dtw_norm = self
            .dtw
            .align(&self.features.onset_env, &reference.envelope)?
            .dtw_norm;
        let beats_s = &self.features.beat_times_s;
        let beats = self.matcher.score(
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
        let attacks = self.matcher.score(
            &self.generated_attacks_s,
            &reference.attacks_s,
            self.onset_miss_penalty_s,
            self.timing_scale_s,
        );
        Ok(ClipMetrics {
            dtw_norm,
            beat_error_s: beats.mean_abs_error_s,
            attack_error_s: attacks.mean_abs_error_s,
            peak_dbfs: self.features.peak_dbfs,
        })
    }
}

/// What eq. 2 and 3 compare in one reward mode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Comparison<'a> {
    /// Eq. 3's onsets of the clip (s, ascending).
    pub generated_onsets_s: &'a [f64],
    /// Eq. 3's onsets of the reference (s, ascending).
    pub reference_onsets_s: &'a [f64],
    /// Eq. 2's distance of the clip from the reference.
    pub dtw_distance: f64,
}

/// What one reward mode compares for eq. 2 and 3.
pub trait ModeComparison {
    /// The comparison for `clip`, which `analysis` has just analysed into `metrics`. Must not
    /// allocate.
    fn compare<'a>(
        &'a mut self,
        analysis: &'a mut ClipAnalysis,
        clip: &[f32],
        metrics: &ClipMetrics,
    ) -> Result<Comparison<'a>, FeatureError>;
}

/// The episode-end scoring of both modes: the analysis, eq. 2-4 from a mode's comparison, the
/// summary's metrics and flags, and eq. 5; allocates nothing after construction.
#[derive(Debug)]
pub struct ClipScoring {
    analysis: ClipAnalysis,
    reward: RewardFunction,
    weights: RewardWeights,
}

impl ClipScoring {
    /// Scoring of clips of about `reference`'s length under `settings`, aiming eq. 3 inside
    /// `criterion`'s attack bound.
    pub fn new(
        settings: &RewardSettings,
        criterion: &SuccessCriterion,
        reference: &ReferenceTap,
    ) -> Result<Self, FeatureError> {
        let onsets = reference.onset_times_s().len() + reference.beat_times_s().len();
        Ok(Self {
            analysis: ClipAnalysis::new(settings, criterion, reference)?,
            reward: RewardFunction::with_onset_capacity(settings, onsets),
            weights: settings.weights(),
        })
    }

    /// The analysis.
    pub fn analysis(&self) -> &ClipAnalysis {
        &self.analysis
    }

    /// The analysis, for a mode's own analysis of the reference.
    pub fn analysis_mut(&mut self) -> &mut ClipAnalysis {
        &mut self.analysis
    }

    /// Scores `clip` with `mode`'s comparison: the end terms and metrics, the worst end terms
    /// if it cannot be analysed, flagged when it cannot or holds a dropout.
    pub fn score(&mut self, clip: &[f32], mode: &mut impl ModeComparison) -> EpisodeScore {
        let scored = self
            .try_score(clip, mode)
            .unwrap_or_else(|_| self.unscorable());
        if has_dropout(clip) {
            EpisodeScore {
                flags: scored.flags.with(EpisodeFlags::AUDIO_DROPOUT),
                ..scored
            }
        } else {
            scored
        }
    }

    fn try_score(
        &mut self,
        clip: &[f32],
        mode: &mut impl ModeComparison,
    ) -> Result<EpisodeScore, FeatureError> {
        let metrics = self.analysis.analyse(clip)?;
        let reference_peak_dbfs = self.analysis.reference.peak_dbfs;
        let compared = mode.compare(&mut self.analysis, clip, &metrics)?;
        let end = self.reward.score_episode(&EpisodeInputs {
            generated_onsets_s: compared.generated_onsets_s,
            reference_onsets_s: compared.reference_onsets_s,
            generated_peak_dbfs: metrics.peak_dbfs,
            reference_peak_dbfs,
            beat_error_s: metrics.beat_error_s.unwrap_or(0.0),
            dtw_distance: compared.dtw_distance,
        });
        Ok(EpisodeScore {
            reward_onset: end.onset as f32,
            reward_timing: end.timing.reward as f32,
            reward_hit: end.hit as f32,
            beat_count: count(self.analysis.features.beat_count()),
            reference_beat_count: self.reference_beat_count(),
            onset_error_ms: milliseconds(metrics.beat_error_s),
            peak_error_db: (metrics.peak_dbfs - reference_peak_dbfs) as f32,
            dtw_norm: metrics.dtw_norm as f32,
            attack_error_ms: milliseconds(metrics.attack_error_s),
            flags: EpisodeFlags::CLEAN,
        })
    }

    /// The score of a clip that cannot be analysed.
    fn unscorable(&self) -> EpisodeScore {
        EpisodeScore {
            reward_onset: -ONSET_DTW_MAX as f32,
            reward_timing: 0.0,
            reward_hit: 0.0,
            beat_count: 0,
            reference_beat_count: self.reference_beat_count(),
            onset_error_ms: f32::NAN,
            peak_error_db: f32::NAN,
            dtw_norm: f32::NAN,
            attack_error_ms: f32::NAN,
            flags: EpisodeFlags::AUDIO_DROPOUT,
        }
    }

    fn reference_beat_count(&self) -> u32 {
        count(self.analysis.reference.beats_s.len())
    }

    /// The step's total reward from its terms (eq. 5: the weighted sum).
    pub fn total_reward(&self, parts: RewardParts) -> f32 {
        self.weights.combine(&shared::reward::RewardParts {
            amp: f64::from(parts.amp),
            onset: f64::from(parts.onset),
            timing: f64::from(parts.timing),
            hit: f64::from(parts.hit),
        }) as f32
    }
}

/// A count as the summary's `u32`.
fn count(n: usize) -> u32 {
    u32::try_from(n).unwrap_or(u32::MAX)
}

/// An error in s as the summary's ms; NaN when there is none.
fn milliseconds(error_s: Option<f64>) -> f32 {
    error_s.map_or(f32::NAN, |e| (e * 1000.0) as f32)
}
