//! The Gaussian action: [`log_prob`], [`PolicyWeights::sample`], [`PolicyWeights::act`] and
//! [`PolicyWeights::act_with_noise`].
//!
//! `action ~ Normal(mean, std)` with `std = exp(log_std)`. The controller computes the behaviour
//! log-probability here and sends it with the transition; the learner's PPO ratio uses the same
//! formula, so both sides agree to rounding.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

use super::{PolicyError, PolicyScratch, PolicyWeights};

/// `ln(sqrt(2π))`, the Gaussian density's constant term.
const LN_SQRT_2PI: f32 = 0.918_938_5;

/// Log density of `action` under `Normal(mean, exp(log_std))`:
/// `-(action - mean)² / (2 std²) - log_std - ln(sqrt(2π))`.
#[inline]
pub fn log_prob(action: f32, mean: f32, log_std: f32) -> f32 {
    let z = (action - mean) / log_std.exp();
    -0.5 * z * z - log_std - LN_SQRT_2PI
}

/// How the controller turns the policy's output into an action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActionMode {
    /// Training: sample from the Gaussian.
    Stochastic,
    /// Deploying: take the mean.
    Deterministic,
}

/// One action with the numbers a transition records.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActionSample {
    /// The raw action (before the safety guard).
    pub action: f32,
    /// The policy's mean for this observation.
    pub mean: f32,
    /// Log-probability of `action` under the policy.
    pub log_prob: f32,
}

impl PolicyWeights {
    /// Draws `mean + exp(log_std) · z`, `z ~ N(0, 1)`, and returns `(action, log_prob)`.
    ///
    /// With a seeded generator (`rand_chacha::ChaCha8Rng`) the stream is reproducible.
    pub fn sample<R: Rng + ?Sized>(&self, mean: f32, rng: &mut R) -> (f32, f32) {
        let log_std = self.log_std();
        let z: f32 = StandardNormal.sample(rng);
        let action = mean + log_std.exp() * z;
        (action, log_prob(action, mean, log_std))
    }

    /// Forward pass plus action choice: sampled in [`ActionMode::Stochastic`], the mean in
    /// [`ActionMode::Deterministic`] (the rng is then left untouched).
    pub fn act<R: Rng + ?Sized>(
        &self,
        obs: &[f32],
        scratch: &mut PolicyScratch,
        mode: ActionMode,
        rng: &mut R,
    ) -> Result<ActionSample, PolicyError> {
        let noise_z = match mode {
            ActionMode::Stochastic => StandardNormal.sample(rng),
            ActionMode::Deterministic => 0.0,
        };
        self.act_with_noise(obs, scratch, noise_z)
    }

    /// Forward pass plus the action `mean + exp(log_std) · noise_z` for a standard normal draw
    /// `noise_z` the caller holds (the same draw over several steps explores a whole stroke a
    /// little earlier or harder; 0 is the mean), with its log-probability under the policy.
    pub fn act_with_noise(
        &self,
        obs: &[f32],
        scratch: &mut PolicyScratch,
        noise_z: f32,
    ) -> Result<ActionSample, PolicyError> {
        let mean = self.mean_action(obs, scratch)?;
        let log_std = self.log_std();
        let action = mean + log_std.exp() * noise_z;
        Ok(ActionSample {
            action,
            mean,
            log_prob: log_prob(action, mean, log_std),
        })
    }
}

#[cfg(test)]
mod tests {
    use rand_chacha::ChaCha8Rng;
    use rand_chacha::rand_core::SeedableRng;

    use super::*;
    use crate::policy::{Activation, ParamBlock, PolicyLayout};

    fn weights_with_log_std(log_std: f32) -> PolicyWeights {
        let layout = PolicyLayout::new(6, Activation::Relu);
        let mut params = PolicyWeights::initial(layout, 1).unwrap().into_params();
        params[layout.range(ParamBlock::LogStd).start] = log_std;
        PolicyWeights::new(layout, params).unwrap()
    }

    fn close(a: f32, b: f32) -> bool {
        (a - b).abs() < 1e-5
    }

    #[test]
    fn log_prob_of_the_mean_under_unit_std_is_the_normalising_constant() {
        // -ln(sqrt(2π)) = -0.9189385
        assert!(close(log_prob(0.0, 0.0, 0.0), -0.918_938_5));
    }

    #[test]
    fn log_prob_matches_hand_computed_values() {
        // z = 1: -0.5 - 0.9189385
        assert!(close(log_prob(1.0, 0.0, 0.0), -1.418_938_5));
        // std 2, z = 0.5: -0.125 - ln 2 - 0.9189385 = -1.7370857
        assert!(close(log_prob(2.0, 1.0, 2f32.ln()), -1.737_085_7));
        // std 0.5, z = -8: -32 + ln 2 - 0.9189385 = -32.2257913
        assert!(close(log_prob(-3.0, 1.0, 0.5f32.ln()), -32.225_79));
    }

    #[test]
    fn sample_is_reproducible_for_a_seed() {
        let sut = weights_with_log_std(0.0);
        let mut a = ChaCha8Rng::seed_from_u64(9);
        let mut b = ChaCha8Rng::seed_from_u64(9);
        for _ in 0..10 {
            assert_eq!(sut.sample(0.3, &mut a), sut.sample(0.3, &mut b));
        }
    }

    #[test]
    fn sample_has_the_policy_mean_and_std() {
        let sut = weights_with_log_std(0.5f32.ln());
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let n = 20_000;
        let draws: Vec<f32> = (0..n).map(|_| sut.sample(0.4, &mut rng).0).collect();
        let mean = draws.iter().sum::<f32>() / n as f32;
        let var = draws.iter().map(|a| (a - mean).powi(2)).sum::<f32>() / n as f32;
        assert!((mean - 0.4).abs() < 0.02, "mean {mean}");
        assert!((var.sqrt() - 0.5).abs() < 0.02, "std {}", var.sqrt());
    }

    #[test]
    fn sample_returns_the_log_prob_of_its_action() {
        let sut = weights_with_log_std(-1.2);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for _ in 0..100 {
            let (action, lp) = sut.sample(0.1, &mut rng);
            assert_eq!(lp, log_prob(action, 0.1, -1.2));
        }
    }

    #[test]
    fn deterministic_mode_returns_the_mean() {
        let sut = weights_with_log_std(0.0);
        let mut scratch = PolicyScratch::new(sut.layout());
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let obs = [0.5, 0.5, 1.0, 1.0, 0.0, -40.0];
        let got = sut
            .act(&obs, &mut scratch, ActionMode::Deterministic, &mut rng)
            .unwrap();
        assert_eq!(got.action, got.mean);
        assert_eq!(got.mean, sut.mean_action(&obs, &mut scratch).unwrap());
        assert!(close(got.log_prob, -0.918_938_5));
    }

    #[test]
    fn stochastic_mode_samples_around_the_mean() {
        let sut = weights_with_log_std(0.0);
        let mut scratch = PolicyScratch::new(sut.layout());
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let obs = [0.5, 0.5, 1.0, 1.0, 0.0, -40.0];
        let got = sut
            .act(&obs, &mut scratch, ActionMode::Stochastic, &mut rng)
            .unwrap();
        assert_ne!(got.action, got.mean);
        assert_eq!(got.log_prob, log_prob(got.action, got.mean, 0.0));
    }

    #[test]
    fn held_noise_moves_the_action_by_that_many_standard_deviations() {
        let sut = weights_with_log_std(-2.0);
        let mut scratch = PolicyScratch::new(sut.layout());
        let obs = [0.5, 0.5, 1.0, 1.0, 0.0, -40.0];
        let mean = sut.mean_action(&obs, &mut scratch).unwrap();
        let got = sut.act_with_noise(&obs, &mut scratch, 1.5).unwrap();
        assert!(close(got.action, mean + 1.5 * (-2.0f32).exp()));
        assert_eq!(got.log_prob, log_prob(got.action, mean, -2.0));
        let at_mean = sut.act_with_noise(&obs, &mut scratch, 0.0).unwrap();
        assert_eq!(at_mean.action, mean);
    }

    #[test]
    fn act_passes_on_a_forward_error() {
        let sut = weights_with_log_std(0.0);
        let mut scratch = PolicyScratch::new(sut.layout());
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let err = sut
            .act(&[0.0; 3], &mut scratch, ActionMode::Stochastic, &mut rng)
            .unwrap_err();
        assert!(matches!(err, PolicyError::ObsLength { .. }));
    }
}
