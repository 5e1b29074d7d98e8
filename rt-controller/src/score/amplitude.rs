//! The per-step sound scoring: [`AmplitudeScorer`].
//!
//! The observation's level is always the window's RMS in dBFS ([`window_rms_dbfs`]); eq. 1
//! compares the mode's step level of the generated window with the reference's level of the
//! same step:
//!
//! | mode | generated level | reference level |
//! | --- | --- | --- |
//! | soundtap | [`window_rms_dbfs`] | [`ReferenceTap::step_level_dbfs`] |
//! | paper | [`paper_level`] (`100 mean\|x\|`) | [`paper_reference_level`] of the reference window, scaled by `reward.paper_reference_gain` |

use shared::config::{RewardMode, RewardSettings};
use shared::features::window_rms_dbfs;
use shared::reference::ReferenceTap;
use shared::reward::{RewardFunction, paper_level, paper_reference_level};

use crate::control::scoring::StepScorer;

/// Step level and eq. 1 against one reference; allocates nothing after construction.
#[derive(Debug, Clone)]
pub struct AmplitudeScorer {
    reward: RewardFunction,
    reference_levels: Vec<f64>,
}

impl AmplitudeScorer {
    /// A scorer for `reference` under `settings`' reading of eq. 1.
    pub fn new(settings: &RewardSettings, reference: &ReferenceTap) -> Self {
        let reference_levels = match settings.mode {
            RewardMode::Soundtap => reference
                .step_level_dbfs()
                .iter()
                .map(|&level| f64::from(level))
                .collect(),
            RewardMode::Paper => reference
                .samples()
                .chunks_exact(reference.samples_per_step())
                .map(|window| paper_reference_level(window, settings.paper_reference_gain))
                .collect(),
        };
        Self {
            reward: RewardFunction::new(settings),
            reference_levels,
        }
    }

    /// The reference's level of each step, in the mode's unit.
    pub fn reference_levels(&self) -> &[f64] {
        &self.reference_levels
    }

    /// The generated level of `window` in the mode's unit.
    fn generated_level(&self, window: &[f32]) -> f64 {
        match self.reward.mode() {
            RewardMode::Soundtap => f64::from(window_rms_dbfs(window)),
            RewardMode::Paper => paper_level(window),
        }
    }
}

impl StepScorer for AmplitudeScorer {
    fn level_dbfs(&mut self, window: &[f32]) -> f32 {
        window_rms_dbfs(window)
    }

    /// Eq. 1 of step `step`; a step beyond the reference scores 0, the worst value.
    fn amplitude_reward(&mut self, step: u32, window: &[f32]) -> f32 {
        let Some(&reference) = self.reference_levels.get(step as usize) else {
            return 0.0;
        };
        self.reward
            .step_reward(self.generated_level(window), reference) as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SPP: usize = 882;

    /// A reference whose step 10 holds a constant 0.25 and is silent elsewhere.
    fn reference() -> ReferenceTap {
        let mut samples = vec![0.0f32; 50 * SPP];
        samples[10 * SPP..11 * SPP].fill(0.25);
        ReferenceTap::from_samples(&samples, 50, 1.0).unwrap()
    }

    #[test]
    fn the_level_is_the_window_rms_in_dbfs_in_both_modes() {
        for settings in [RewardSettings::default(), RewardSettings::paper()] {
            let mut sut = AmplitudeScorer::new(&settings, &reference());
            let level = sut.level_dbfs(&[0.5; SPP]);
            assert!((level - 20.0 * 0.5f32.log10()).abs() < 1e-4, "{level}");
            assert_eq!(sut.level_dbfs(&[]), -100.0);
        }
    }

    #[test]
    fn soundtap_eq_1_compares_dbfs_levels_of_the_same_step() {
        let mut sut = AmplitudeScorer::new(&RewardSettings::default(), &reference());
        assert!((sut.amplitude_reward(10, &[0.25; SPP]) - 1.0).abs() < 1e-6);
        // Twice the amplitude, 6.02 dB louder: about one 6 dB scale away.
        let louder = sut.amplitude_reward(10, &[0.5; SPP]);
        let expected = (-20.0 * 2f32.log10() / 6.0).exp();
        assert!((louder - expected).abs() < 1e-5, "{louder}");
        // The same window where the reference is silent (-100 dBFS) scores almost nothing.
        assert!(sut.amplitude_reward(11, &[0.25; SPP]) < 1e-5);
    }

    #[test]
    fn paper_eq_1_compares_100_mean_abs_with_the_reference_at_its_own_level() {
        let mut sut = AmplitudeScorer::new(&RewardSettings::paper(), &reference());
        assert!((sut.reference_levels()[10] - 25.0).abs() < 1e-9);
        // 100 * 0.25 = 25: equal levels, highest at the reference's own loudness.
        assert!((sut.amplitude_reward(10, &[0.25; SPP]) - 1.0).abs() < 1e-6);
        let off = sut.amplitude_reward(10, &[0.26; SPP]);
        assert!((off - (-1.0f32).exp()).abs() < 1e-5, "{off}");
    }

    #[test]
    fn the_paper_codes_twentieth_is_a_setting() {
        let settings = RewardSettings {
            paper_reference_gain: shared::reward::amplitude::PAPER_CODE_REFERENCE_GAIN,
            ..RewardSettings::paper()
        };
        let mut sut = AmplitudeScorer::new(&settings, &reference());
        assert!((sut.reference_levels()[10] - 1.25).abs() < 1e-9);
        assert!((sut.amplitude_reward(10, &[0.0125; SPP]) - 1.0).abs() < 1e-6);
    }

    #[test]
    fn a_step_beyond_the_reference_scores_zero() {
        let mut sut = AmplitudeScorer::new(&RewardSettings::default(), &reference());
        assert_eq!(sut.amplitude_reward(50, &[0.25; SPP]), 0.0);
    }
}
