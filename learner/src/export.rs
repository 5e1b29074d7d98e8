//! The deployable actor: [`export`] turns a [`Trainer`]'s actor and normaliser into
//! [`shared::policy::PolicyWeights`] (the flat layout the controller runs), and [`policy_layout`]
//! names that layout.
//!
//! burn's `Linear` stores its weight as `[d_input, d_output]` row-major, which is the policy
//! layout's `[in][out]` order, so every block is a straight copy: `obs_mean`, `obs_var`, then
//! `l1.weight, l1.bias, l2.weight, l2.bias, l3.weight, l3.bias` of the actor, then `log_std`. The
//! critic stays in the learner.
//!
//! Without observation normalisation (paper mode) the controller's forward pass still divides by
//! `sqrt(var + 1e-8)` and clamps to ±10, which would clip raw observations such as levels in dB.
//! The export then sets `mean = 0` and `var = S^2` with `S` = [`UNNORMALISED_SCALE`] (a power of
//! two) and multiplies the first layer's weights by `S`: `(x / S) · (S W) = x · W` bit for bit in
//! floating point, for every `|x| < 10 S`.

use shared::policy::{PolicyError, PolicyLayout, PolicyWeights};

use crate::model::ActorCritic;
use crate::trainer::Trainer;

/// Input scale folded into the first layer when observations are not normalised (2^10).
pub const UNNORMALISED_SCALE: f32 = 1024.0;

/// The policy layout of a trainer's actor.
pub fn policy_layout(trainer: &Trainer) -> PolicyLayout {
    let settings = trainer.settings();
    PolicyLayout {
        obs_dim: trainer.obs_dim(),
        hidden: settings.hidden,
        activation: settings.activation,
    }
}

/// The trainer's actor and normaliser as flat policy weights.
pub fn export(trainer: &Trainer) -> Result<PolicyWeights, PolicyError> {
    let layout = policy_layout(trainer);
    let normalizer = trainer.normalizer();
    let model = trainer.model();
    let mut params = Vec::with_capacity(layout.n_params());
    let first_layer_scale = if normalizer.is_enabled() {
        params.extend(normalizer.mean_f32());
        params.extend(normalizer.var_f32());
        1.0
    } else {
        params.extend(std::iter::repeat_n(0.0, layout.obs_dim));
        params.extend(std::iter::repeat_n(
            UNNORMALISED_SCALE * UNNORMALISED_SCALE,
            layout.obs_dim,
        ));
        UNNORMALISED_SCALE
    };
    append_actor(model, first_layer_scale, &mut params);
    PolicyWeights::new(layout, params)
}

/// Appends the actor's layers and the log-std in flat order, the first layer's weights times
/// `first_layer_scale`.
fn append_actor(model: &ActorCritic, first_layer_scale: f32, params: &mut Vec<f32>) {
    let values = |t: burn::tensor::Tensor<2>| t.into_data().try_to_vec::<f32>().unwrap_or_default();
    for (i, layer) in model.actor.layers.iter().enumerate() {
        let weight = values(layer.weight.val());
        if i == 0 {
            params.extend(weight.iter().map(|w| w * first_layer_scale));
        } else {
            params.extend(weight);
        }
        if let Some(bias) = &layer.bias {
            params.extend(
                bias.val()
                    .into_data()
                    .try_to_vec::<f32>()
                    .unwrap_or_default(),
            );
        }
    }
    params.extend(
        model
            .effective_log_std()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap_or_default(),
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rollout::Rollout;
    use crate::synthetic::TargetTask;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use shared::config::ppo::PpoSettings;
    use shared::policy::{Activation, PolicyScratch};

    /// A trainer after one update on synthetic data, so the normaliser and weights are not initial.
    fn trained(settings: PpoSettings) -> Trainer {
        let mut sut = Trainer::new(&settings, 6);
        let task = TargetTask {
            target: 0.7,
            n_steps: 50,
            obs_dim: 6,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let episodes: Vec<_> = (0..4)
            .map(|e| task.play(e, 1, &mut |_| 0.0, 0.0, &mut rng))
            .collect();
        sut.update(&Rollout::from_episodes(6, episodes).unwrap());
        sut
    }

    fn small(normalize_obs: bool, activation: Activation) -> PpoSettings {
        PpoSettings {
            n_steps: 200,
            minibatch_size: 50,
            update_epochs: 2,
            normalize_obs,
            activation,
            ..PpoSettings::default()
        }
    }

    /// Largest |burn − shared| over random raw observations spread over `±spread`.
    fn max_parity_error(sut: &Trainer, spread: f32) -> f32 {
        let weights = export(sut).unwrap();
        let mut scratch = PolicyScratch::new(weights.layout());
        let mut rng = ChaCha8Rng::seed_from_u64(17);
        let mut worst = 0.0f32;
        for _ in 0..256 {
            let obs: Vec<f32> = (0..6).map(|_| rng.random_range(-spread..spread)).collect();
            let burn = sut.action_mean(&obs);
            let shared = weights.mean_action(&obs, &mut scratch).unwrap();
            worst = worst.max((burn - shared).abs());
        }
        worst
    }

    #[test]
    fn exported_actor_has_the_layout_size_and_the_trainers_log_std() {
        let sut = trained(small(true, Activation::Tanh));
        let weights = export(&sut).unwrap();
        assert_eq!(weights.params().len(), 17_550);
        assert_eq!(weights.log_std(), sut.log_std());
        assert_eq!(weights.obs_mean(), sut.normalizer().mean_f32().as_slice());
    }

    #[test]
    fn burn_and_shared_forward_passes_agree_with_normalisation() {
        let sut = trained(small(true, Activation::Tanh));
        let worst = max_parity_error(&sut, 3.0);
        assert!(worst <= 1e-5, "max abs difference {worst}");
    }

    #[test]
    fn burn_and_shared_forward_passes_agree_with_relu_and_raw_observations() {
        let sut = trained(small(false, Activation::Relu));
        let worst = max_parity_error(&sut, 100.0);
        assert!(worst <= 1e-5, "max abs difference {worst}");
    }

    #[test]
    fn unnormalised_export_passes_large_raw_values_unclipped() {
        let sut = trained(small(false, Activation::Relu));
        let weights = export(&sut).unwrap();
        let mut scratch = PolicyScratch::new(weights.layout());
        let obs = [0.5, 0.2, -8.0, 8.0, 400.0, -60.0];
        let shared = weights.mean_action(&obs, &mut scratch).unwrap();
        assert!((sut.action_mean(&obs) - shared).abs() <= 1e-5);
    }
}
