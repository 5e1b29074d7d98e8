//! The episode scorer of the paper reward mode, [`PaperScorer`], and the paper code's
//! preprocessing for eq. 2 and 3, [`PaperPreprocess`].
//!
//! Before its DTW and onset detection the paper's code zeroed every sample under the "did not
//! touch" threshold (`reward.hit_threshold_dbfs`, 0.0155 full scale), divided the clip by its
//! peak, computed librosa's onset envelope and divided that by its maximum. Eq. 2 is then the
//! DTW cost of the two normalised envelopes, eq. 3 uses the onsets detected in the processed
//! clips. The same processing serves the generated clip and the reference. The analysis and
//! the metrics are [`ClipScoring`]'s, as in soundtap mode.

use shared::config::RewardSettings;
use shared::features::{ClipAnalyzer, ClipFeatures, FeatureError};
use shared::msg::SuccessCriterion;
use shared::reference::ReferenceTap;

use super::aim::ReferenceAim;
use super::clip::{
    ClipAnalysis, ClipMetrics, ClipScoring, Comparison, ModeComparison, clip_capacity_samples,
};
use crate::control::scoring::{EpisodeScore, EpisodeScorer, RewardParts};

/// The reference after the paper's preprocessing, and scratch for the clip's.
#[derive(Debug, Clone)]
struct PaperReference {
    generated: PaperPreprocess,
    envelope: Vec<f64>,
    onsets_s: Vec<f64>,
}

impl ModeComparison for PaperReference {
    fn compare<'a>(
        &'a mut self,
        analysis: &'a mut ClipAnalysis,
        clip: &[f32],
        _metrics: &ClipMetrics,
    ) -> Result<Comparison<'a>, FeatureError> {
        self.generated.process(analysis.analyzer_mut(), clip)?;
        let cost = analysis
            .dtw_mut()
            .align(self.generated.envelope(), &self.envelope)?
            .cost_end;
        Ok(Comparison {
            generated_onsets_s: self.generated.onset_times_s(),
            reference_onsets_s: &self.onsets_s,
            dtw_distance: cost,
        })
    }
}

/// Eq. 2-5 and the episode metrics of the paper mode against one reference; allocates nothing
/// after construction for clips up to the reference's length plus one step.
#[derive(Debug)]
pub struct PaperScorer {
    scoring: ClipScoring,
    reference: PaperReference,
}

impl PaperScorer {
    /// A scorer for clips of about `reference`'s length under `settings`, with the metrics'
    /// attacks aimed inside `criterion`'s attack bound.
    pub fn new(
        settings: &RewardSettings,
        criterion: &SuccessCriterion,
        reference: &ReferenceTap,
    ) -> Result<Self, FeatureError> {
        let mut scoring = ClipScoring::new(settings, criterion, reference)?;
        let mut processed = PaperPreprocess::new(
            settings.hit_threshold_dbfs,
            clip_capacity_samples(reference),
        );
        processed.process(scoring.analysis_mut().analyzer_mut(), reference.samples())?;
        Ok(Self {
            scoring,
            reference: PaperReference {
                envelope: processed.envelope().to_vec(),
                onsets_s: processed.onset_times_s().to_vec(),
                generated: processed,
            },
        })
    }

    /// The reference's strokes and where inside its onset frames they are aimed.
    pub fn reference_aim(&self) -> &ReferenceAim {
        self.scoring.analysis().reference_aim()
    }
}

impl EpisodeScorer for PaperScorer {
    fn score_episode(&mut self, clip: &[f32]) -> EpisodeScore {
        self.scoring.score(clip, &mut self.reference)
    }

    fn total_reward(&self, parts: RewardParts) -> f32 {
        self.scoring.total_reward(parts)
    }
}

/// Scratch for the paper preprocessing of clips up to a fixed length; allocates nothing after
/// construction.
#[derive(Debug, Clone)]
pub struct PaperPreprocess {
    threshold: f32,
    samples: Vec<f32>,
    features: ClipFeatures,
    envelope: Vec<f64>,
}

impl PaperPreprocess {
    /// Scratch for clips of up to `max_len_samples`, zeroing samples under
    /// `threshold_dbfs` (a peak level, `20 log10 |x|`).
    pub fn new(threshold_dbfs: f64, max_len_samples: usize) -> Self {
        let features = ClipFeatures::with_capacity(max_len_samples);
        Self {
            threshold: 10f64.powf(threshold_dbfs / 20.0) as f32,
            samples: Vec::with_capacity(max_len_samples),
            envelope: Vec::with_capacity(features.onset_env.capacity()),
            features,
        }
    }

    /// Processes `clip` with `analyzer`: zero under the threshold, divide by the peak, onset
    /// envelope and onsets of the result, envelope divided by its maximum.
    pub fn process(
        &mut self,
        analyzer: &mut ClipAnalyzer,
        clip: &[f32],
    ) -> Result<(), FeatureError> {
        let threshold = self.threshold;
        self.samples.clear();
        self.samples.extend(
            clip.iter()
                .map(|&x| if x.abs() < threshold { 0.0 } else { x }),
        );
        normalise_peak(&mut self.samples);
        analyzer.analyze_into(&self.samples, &mut self.features)?;
        self.envelope.clear();
        self.envelope.extend_from_slice(&self.features.onset_env);
        normalise_max(&mut self.envelope);
        Ok(())
    }

    /// The processed clip's onset envelope, divided by its maximum (all zero when flat).
    pub fn envelope(&self) -> &[f64] {
        &self.envelope
    }

    /// librosa's onsets of the processed clip (s).
    pub fn onset_times_s(&self) -> &[f64] {
        &self.features.onset_times_s
    }
}

/// Divides `samples` by their largest magnitude; a silent clip stays silent.
fn normalise_peak(samples: &mut [f32]) {
    let peak = samples.iter().fold(0.0f32, |m, s| m.max(s.abs()));
    if peak > 0.0 {
        samples.iter_mut().for_each(|s| *s /= peak);
    }
}

/// Divides `values` by their maximum when it is positive.
fn normalise_max(values: &mut [f64]) {
    let max = values.iter().copied().fold(0.0f64, f64::max);
    if max > 0.0 {
        values.iter_mut().for_each(|v| *v /= max);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::score::test_clips::{clip, reference};

    #[test]
    fn paper_mode_scores_the_normalised_clips_and_keeps_the_metrics() {
        let mut sut = PaperScorer::new(
            &RewardSettings::paper(),
            &SuccessCriterion::SOUNDTAP,
            &reference(),
        )
        .unwrap();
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
    fn the_envelope_is_normalised_and_independent_of_the_level() {
        let mut analyzer = ClipAnalyzer::new(44_100, 44_100).unwrap();
        let mut quiet = PaperPreprocess::new(-36.2, 44_100);
        let mut loud = PaperPreprocess::new(-36.2, 44_100);
        quiet.process(&mut analyzer, &clip(0.2, &[0.3])).unwrap();
        loud.process(&mut analyzer, &clip(0.8, &[0.3])).unwrap();
        let max = quiet.envelope().iter().copied().fold(0.0, f64::max);
        assert!((max - 1.0).abs() < 1e-12);
        assert_eq!(quiet.envelope().len(), 87);
        // Above the threshold the shapes differ only where the threshold cuts the decay.
        let apart = quiet
            .envelope()
            .iter()
            .zip(loud.envelope())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(apart < 0.5, "{apart}");
        assert_eq!(quiet.onset_times_s().len(), loud.onset_times_s().len());
        assert!((quiet.onset_times_s()[0] - 0.3).abs() < 0.03);
    }

    #[test]
    fn noise_under_the_threshold_is_zeroed_to_silence() {
        let mut analyzer = ClipAnalyzer::new(44_100, 44_100).unwrap();
        let mut sut = PaperPreprocess::new(-36.2, 44_100);
        let faint: Vec<f32> = clip(0.0, &[0.3]);
        sut.process(&mut analyzer, &faint).unwrap();
        assert!(sut.envelope().iter().all(|&v| v == 0.0));
        assert!(sut.onset_times_s().is_empty());
    }

    #[test]
    fn a_non_finite_sample_is_an_error() {
        let mut analyzer = ClipAnalyzer::new(44_100, 44_100).unwrap();
        let mut sut = PaperPreprocess::new(-36.2, 44_100);
        let mut clip = clip(0.5, &[0.3]);
        clip[100] = f32::NAN;
        assert!(matches!(
            sut.process(&mut analyzer, &clip),
            Err(FeatureError::NonFinite { .. })
        ));
    }
}
