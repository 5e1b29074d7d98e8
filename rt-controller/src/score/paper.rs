//! The paper code's preprocessing for eq. 2 and 3: [`PaperPreprocess`].
//!
//! Before its DTW and onset detection the paper's code zeroed every sample under the "did not
//! touch" threshold (`reward.hit_threshold_dbfs`, 0.0155 full scale), divided the clip by its
//! peak, computed librosa's onset envelope and divided that by its maximum. Eq. 2 is then the
//! DTW cost of the two normalised envelopes, eq. 3 uses the onsets detected in the processed
//! clips. The same processing serves the generated clip and the reference.

use shared::features::{ClipAnalyzer, ClipFeatures, FeatureError};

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

    /// A 400 Hz decaying burst of peak `amplitude` at `at_s` in 1 s of faint noise.
    fn tap(amplitude: f32, at_s: f64) -> Vec<f32> {
        let mut clip: Vec<f32> = (0..44_100)
            .map(|n| 1e-3 * (((n * 7919) % 17) as f32 / 8.0 - 1.0))
            .collect();
        let start = (at_s * 44_100.0) as usize;
        for (n, s) in clip[start..].iter_mut().take(4_000).enumerate() {
            let t = n as f32 / 44_100.0;
            *s += amplitude * (-t / 0.01).exp() * (2.0 * std::f32::consts::PI * 400.0 * t).sin();
        }
        clip
    }

    #[test]
    fn the_envelope_is_normalised_and_independent_of_the_level() {
        let mut analyzer = ClipAnalyzer::new(44_100, 44_100).unwrap();
        let mut quiet = PaperPreprocess::new(-36.2, 44_100);
        let mut loud = PaperPreprocess::new(-36.2, 44_100);
        quiet.process(&mut analyzer, &tap(0.2, 0.3)).unwrap();
        loud.process(&mut analyzer, &tap(0.8, 0.3)).unwrap();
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
        let faint: Vec<f32> = tap(0.0, 0.3);
        sut.process(&mut analyzer, &faint).unwrap();
        assert!(sut.envelope().iter().all(|&v| v == 0.0));
        assert!(sut.onset_times_s().is_empty());
    }

    #[test]
    fn a_non_finite_sample_is_an_error() {
        let mut analyzer = ClipAnalyzer::new(44_100, 44_100).unwrap();
        let mut sut = PaperPreprocess::new(-36.2, 44_100);
        let mut clip = tap(0.5, 0.3);
        clip[100] = f32::NAN;
        assert!(matches!(
            sut.process(&mut analyzer, &clip),
            Err(FeatureError::NonFinite { .. })
        ));
    }
}
