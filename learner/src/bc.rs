//! Behaviour cloning of the warm start's demonstrations ([`fit`]): the actor's mean learns the
//! script's clean targets and the critic the demonstrations' discounted returns, so PPO starts
//! from a policy that already taps like the reference and a critic that already knows what
//! that is worth.
//!
//! The loss of a minibatch is `mean((mu(s) - a)^2) + vf_coef * mean((V(s) - R)^2)`, with `R`
//! the discounted return to the episode's end (terminal, as PPO treats it); Adam with
//! `warm_start.bc_learning_rate`, minibatches of `ppo.minibatch_size`, no gradient clipping
//! (the regression's gradients are small and clipping would only slow it).

use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::{Device, Int, Tensor, TensorData};
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use shared::msg::Transition;

use crate::adam::FusedAdam;
use crate::model::ActorCritic;
use crate::normalizer::ObsNormalizer;

/// Demonstrations flattened into tensors.
#[derive(Debug, Clone)]
pub struct BcBatch {
    /// Normalised observations, `[n, obs_dim]`.
    pub obs: Tensor<2>,
    /// The script's clean targets, `[n]` (rad).
    pub actions: Tensor<1>,
    /// Discounted returns to the episode's end, `[n]`.
    pub returns: Tensor<1>,
    /// Number of transitions.
    pub len: usize,
}

impl BcBatch {
    /// Flattens `demos`, normalising observations with `normalizer` (already updated from them).
    pub fn prepare(
        demos: &[Vec<Transition>],
        normalizer: &ObsNormalizer,
        gamma: f32,
        device: &Device,
    ) -> Self {
        let steps = || demos.iter().flatten();
        let len = steps().count();
        let obs_dim = normalizer.obs_dim();
        let obs = normalizer.normalize_rows(steps().map(|t| t.observation()));
        let actions: Vec<f32> = steps().map(|t| t.action).collect();
        let mut returns = Vec::with_capacity(len);
        for episode in demos {
            let start = returns.len();
            let mut to_go = 0.0f32;
            returns.extend(episode.iter().rev().map(|t| {
                to_go = t.reward + gamma * to_go;
                to_go
            }));
            if let Some(slice) = returns.get_mut(start..) {
                slice.reverse();
            }
        }
        let vector = |v: Vec<f32>| Tensor::<1>::from_data(TensorData::new(v, [len]), device);
        Self {
            obs: Tensor::<2>::from_data(TensorData::new(obs, [len, obs_dim]), device),
            actions: vector(actions),
            returns: vector(returns),
            len,
        }
    }
}

/// What cloning achieved.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BcStats {
    /// Demonstration transitions cloned.
    pub transitions: usize,
    /// Passes over them.
    pub epochs: u32,
    /// Root mean square error of the actor's mean against the targets after cloning (rad).
    pub action_rmse_rad: f32,
    /// Root mean square error of the critic against the returns after cloning.
    pub value_rmse: f32,
}

/// Hyperparameters of one cloning run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BcConfig {
    /// Passes over the demonstrations.
    pub epochs: u32,
    /// Adam step size.
    pub learning_rate: f64,
    /// Transitions per minibatch.
    pub minibatch_size: usize,
    /// Weight of the critic's loss.
    pub vf_coef: f64,
}

/// Runs `config.epochs` of behaviour cloning on `batch`, returning the fitted model.
pub fn fit(
    mut model: ActorCritic,
    optimizer: &mut FusedAdam,
    batch: &BcBatch,
    config: &BcConfig,
    rng: &mut ChaCha8Rng,
) -> (ActorCritic, BcStats) {
    let device = batch.obs.device();
    let mut order: Vec<i64> = (0..batch.len as i64).collect();
    for _ in 0..config.epochs {
        order.shuffle(rng);
        for chunk in order.chunks(config.minibatch_size.max(1)) {
            let indices = Tensor::<1, Int>::from_data(
                TensorData::new(chunk.to_vec(), [chunk.len()]),
                &device,
            );
            let obs = batch.obs.clone().select(0, indices.clone());
            let action_loss = (model.action_mean(obs.clone())
                - batch.actions.clone().select(0, indices.clone()))
            .square()
            .mean();
            let value_loss = (model.value(obs) - batch.returns.clone().select(0, indices))
                .square()
                .mean();
            let loss = action_loss + value_loss.mul_scalar(config.vf_coef);
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = optimizer
                .step(model, &grads, config.learning_rate, f64::INFINITY)
                .0;
        }
    }
    let rmse = |t: Tensor<1>| t.square().mean().sqrt().into_scalar::<f32>();
    let valid = model.valid();
    let obs = batch.obs.clone().inner();
    let stats = BcStats {
        transitions: batch.len,
        epochs: config.epochs,
        action_rmse_rad: rmse(valid.action_mean(obs.clone()) - batch.actions.clone().inner()),
        value_rmse: rmse(valid.value(obs) - batch.returns.clone().inner()),
    };
    (model, stats)
}

#[cfg(test)]
mod tests {
    use shared::config::WarmStartSettings;
    use shared::config::ppo::PpoSettings;
    use shared::msg::EpisodeFlags;

    use crate::episode::tests::episode;
    use crate::trainer::Trainer;

    /// Demonstrations of a ramp target over the episode phase (obs = [phase, 1]).
    fn demos(n: u32) -> Vec<Vec<shared::msg::Transition>> {
        (0..n)
            .map(|e| {
                let mut ep = episode(e, 50, 1);
                for t in &mut ep {
                    let phase = t.step as f32 / 50.0;
                    t.obs[0] = phase;
                    t.obs[1] = 1.0;
                    t.action = 0.087 + (phase - 0.2).clamp(0.0, 0.2) * 4.8;
                    t.reward = 0.5;
                    t.flags = EpisodeFlags::CLEAN_DEMONSTRATION.0;
                }
                ep
            })
            .collect()
    }

    #[test]
    fn cloning_fits_the_targets_sets_the_log_std_and_advances_the_version() {
        let settings = PpoSettings {
            minibatch_size: 50,
            ..PpoSettings::default()
        };
        let warm = WarmStartSettings {
            bc_epochs: 500,
            log_std: -3.0,
            ..WarmStartSettings::default()
        };
        let mut sut = Trainer::new(&settings, 2);
        let demos = demos(4);
        let stats = sut.clone_demonstrations(&demos, &warm);
        assert_eq!(stats.transitions, 200);
        assert!(stats.action_rmse_rad < 0.02, "{stats:?}");
        assert!(stats.value_rmse < 2.0, "{stats:?}");
        assert_eq!(sut.counters().policy_version, 2);
        assert_eq!(sut.counters().updates, 0);
        assert!((sut.log_std() + 3.0).abs() < 1e-6);
        let mid = &demos[0][25];
        assert!((sut.action_mean(mid.observation()) - mid.action).abs() < 0.03);
    }
}
