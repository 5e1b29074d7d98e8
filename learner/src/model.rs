//! The actor-critic network: [`ActorCritic`], built by [`ActorCriticConfig`].
//!
//! Two separate MLPs (CleanRL's `Agent`): the actor maps a normalised observation to the mean of
//! a one-dimensional Gaussian, the critic maps it to a state value. The Gaussian's log standard
//! deviation is one trainable number that does not depend on the state.
//!
//! | part | layers | init (orthogonal mode) |
//! | --- | --- | --- |
//! | actor | `obs_dim → h0 → h1 → 1` | hidden gain sqrt(2), output gain 0.01, zero biases |
//! | critic | `obs_dim → h0 → h1 → 1` | hidden gain sqrt(2), output gain 1, zero biases |
//! | `log_std` | `[1]` | `log_std_init` |
//!
//! Without orthogonal init every layer takes PyTorch's default, `U(-1/sqrt(fan_in), 1/sqrt(fan_in))`
//! for weights and biases alike (what the paper's code used). With `zero_initial_actor_output`
//! the actor's output layer starts at zero in either mode, so the first mean action is exactly 0
//! (a `plan_offset` policy then plays its plan). burn's `Linear` keeps its weight as
//! `[d_input, d_output]` and computes `y = x·W + b`.

use std::sync::Mutex;

use burn::module::{Module, Param};
use burn::nn::{Initializer, Linear};
use burn::tensor::{Device, Tensor};
use shared::config::ppo::PpoSettings;
use shared::policy::Activation;

/// `0.5 * ln(2π)`, the constant of the Gaussian log-density.
const HALF_LN_2PI: f32 = 0.918_938_5;

/// Orthogonal gain of the actor's output layer (CleanRL's): the initial mean action is near 0.
const ACTOR_OUTPUT_GAIN: f64 = 0.01;

/// burn seeds its CPU backends through one process-wide generator; initialisations hold this lock
/// from seeding to the last draw so that concurrent ones (tests) cannot interleave their draws.
static INIT_RNG: Mutex<()> = Mutex::new(());

/// A multilayer perceptron: hidden layers with an activation, then a linear output layer.
#[derive(Module, Debug)]
pub struct Mlp {
    /// Hidden layers followed by the output layer.
    pub layers: Vec<Linear>,
    /// Nonlinearity after every hidden layer.
    #[module(skip)]
    pub activation: Activation,
}

impl Mlp {
    /// Forward pass.
    ///
    /// # Shapes
    /// - `x`: `[batch, d_input]`
    /// - output: `[batch, d_output]`
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let last = self.layers.len().saturating_sub(1);
        self.layers.iter().enumerate().fold(x, |h, (i, layer)| {
            let y = layer.forward(h);
            if i == last {
                y
            } else {
                activate(self.activation, y)
            }
        })
    }
}

/// Applies `activation` elementwise.
pub fn activate(activation: Activation, x: Tensor<2>) -> Tensor<2> {
    match activation {
        Activation::Relu => burn::tensor::activation::relu(x),
        Activation::Tanh => x.tanh(),
    }
}

/// Separate actor and critic MLPs plus a state-independent log standard deviation.
#[derive(Module, Debug)]
pub struct ActorCritic {
    /// Observation → action mean.
    pub actor: Mlp,
    /// Observation → state value.
    pub critic: Mlp,
    /// Log standard deviation of the action, shape `[1]`, before its floor.
    pub log_std: Param<Tensor<1>>,
    /// Floor of the log standard deviation (`ppo.log_std_min`).
    #[module(skip)]
    pub log_std_min: f32,
}

impl ActorCritic {
    /// Mean of the action distribution.
    ///
    /// # Shapes
    /// - `obs`: `[batch, obs_dim]` (normalised)
    /// - output: `[batch]`
    pub fn action_mean(&self, obs: Tensor<2>) -> Tensor<1> {
        self.actor.forward(obs).squeeze_dim::<1>(1)
    }

    /// State value.
    ///
    /// # Shapes
    /// - `obs`: `[batch, obs_dim]` (normalised)
    /// - output: `[batch]`
    pub fn value(&self, obs: Tensor<2>) -> Tensor<1> {
        self.critic.forward(obs).squeeze_dim::<1>(1)
    }

    /// The log standard deviation the policy acts with: the parameter, at least its floor (below
    /// the floor it gets no gradient).
    ///
    /// # Shapes
    /// - output: `[1]`
    pub fn effective_log_std(&self) -> Tensor<1> {
        self.log_std.val().clamp_min(self.log_std_min)
    }

    /// Log-density of `action` under `N(mean, exp(log_std)^2)`, with the floored log-std.
    ///
    /// # Shapes
    /// - `mean`, `action`: `[batch]`
    /// - output: `[batch]`
    pub fn log_prob(&self, mean: Tensor<1>, action: Tensor<1>) -> Tensor<1> {
        let log_std = self.effective_log_std();
        let z = (action - mean) * log_std.clone().neg().exp();
        z.square().mul_scalar(-0.5) - log_std - HALF_LN_2PI
    }

    /// Entropy of the action distribution, `0.5 + 0.5 ln(2π) + log_std` (the same for every state).
    ///
    /// # Shapes
    /// - output: `[1]`
    pub fn entropy(&self) -> Tensor<1> {
        self.effective_log_std().add_scalar(0.5 + HALF_LN_2PI)
    }
}

/// Everything that fixes the shape and initial values of an [`ActorCritic`].
#[derive(Debug, Clone, PartialEq)]
pub struct ActorCriticConfig {
    /// Length of the observation vector.
    pub obs_dim: usize,
    /// Widths of the two hidden layers of each network.
    pub hidden: [usize; 2],
    /// Nonlinearity after every hidden layer.
    pub activation: Activation,
    /// CleanRL's orthogonal init instead of PyTorch's default.
    pub orthogonal_init: bool,
    /// The actor's output layer starts at zero (the initial mean action is exactly 0).
    pub zero_initial_actor_output: bool,
    /// Initial log standard deviation.
    pub log_std_init: f32,
    /// Floor of the log standard deviation.
    pub log_std_min: f32,
    /// Seed of the initial weights.
    pub seed: u64,
}

impl ActorCriticConfig {
    /// The network the PPO settings describe, for observations of length `obs_dim`.
    pub fn from_settings(settings: &PpoSettings, obs_dim: usize) -> Self {
        Self {
            obs_dim,
            hidden: settings.hidden,
            activation: settings.activation,
            orthogonal_init: settings.orthogonal_init,
            zero_initial_actor_output: settings.zero_initial_actor_output,
            log_std_init: settings.log_std_init as f32,
            log_std_min: settings.log_std_min as f32,
            seed: settings.seed,
        }
    }

    /// Builds the model on `device` with every parameter materialised, the same for the same seed.
    pub fn init(&self, device: &Device) -> ActorCritic {
        // A poisoned lock only means another initialisation panicked; the guard protects no data.
        let _guard = INIT_RNG.lock().unwrap_or_else(|e| e.into_inner());
        device.seed(self.seed);
        let actor_output_gain = if self.zero_initial_actor_output {
            0.0
        } else {
            ACTOR_OUTPUT_GAIN
        };
        let actor = self.mlp(actor_output_gain, device);
        let critic = self.mlp(1.0, device);
        let log_std = Param::from_tensor(Tensor::<1>::full([1], self.log_std_init, device));
        ActorCritic {
            actor,
            critic,
            log_std,
            log_std_min: self.log_std_min,
        }
    }

    fn mlp(&self, output_gain: f64, device: &Device) -> Mlp {
        let sizes = [self.obs_dim, self.hidden[0], self.hidden[1], 1];
        let n_layers = sizes.len() - 1;
        let layers = sizes
            .windows(2)
            .enumerate()
            .map(|(i, io)| {
                let gain = if i + 1 == n_layers {
                    output_gain
                } else {
                    std::f64::consts::SQRT_2
                };
                self.linear(io[0], io[1], gain, device)
            })
            .collect();
        Mlp {
            layers,
            activation: self.activation,
        }
    }

    fn linear(&self, d_input: usize, d_output: usize, gain: f64, device: &Device) -> Linear {
        let (weight_init, bias_init) = if gain == 0.0 {
            (Initializer::Zeros, Initializer::Zeros)
        } else if self.orthogonal_init {
            (Initializer::Orthogonal { gain }, Initializer::Zeros)
        } else {
            let bound = 1.0 / (d_input as f64).sqrt();
            let uniform = Initializer::Uniform {
                min: -bound,
                max: bound,
            };
            (uniform.clone(), uniform)
        };
        // `into_value` draws now, in layer order, while the seed lock is held.
        let weight = weight_init
            .init::<2, _>([d_input, d_output], device)
            .into_value();
        let bias = bias_init.init::<1, _>([d_output], device).into_value();
        Linear {
            weight: Param::from_tensor(weight),
            bias: Some(Param::from_tensor(bias)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::TensorData;

    fn config(orthogonal_init: bool) -> ActorCriticConfig {
        ActorCriticConfig {
            obs_dim: 6,
            hidden: [128, 128],
            activation: Activation::Relu,
            orthogonal_init,
            zero_initial_actor_output: false,
            log_std_init: -0.5,
            log_std_min: -20.0,
            seed: 7,
        }
    }

    fn weights(layer: &Linear) -> Vec<f32> {
        layer.weight.val().into_data().try_to_vec::<f32>().unwrap()
    }

    fn biases(layer: &Linear) -> Vec<f32> {
        let bias = layer.bias.as_ref().unwrap().val();
        bias.into_data().try_to_vec::<f32>().unwrap()
    }

    #[test]
    fn model_has_two_hidden_layers_of_128_and_one_output_per_network() {
        let sut = config(true).init(&Device::flex());
        assert_eq!(sut.actor.layers.len(), 3);
        assert_eq!(sut.critic.layers.len(), 3);
        assert_eq!(sut.actor.layers[0].weight.val().dims(), [6, 128]);
        assert_eq!(sut.actor.layers[1].weight.val().dims(), [128, 128]);
        assert_eq!(sut.critic.layers[2].weight.val().dims(), [128, 1]);
        // 2 × (6·128 + 128 + 128·128 + 128 + 128 + 1) + 1
        assert_eq!(sut.num_params(), 35_075);
    }

    #[test]
    fn orthogonal_hidden_layer_has_orthogonal_columns_scaled_by_gain() {
        let sut = config(true).init(&Device::flex());
        let w = sut.actor.layers[1].weight.val();
        let gram = w
            .clone()
            .transpose()
            .matmul(w)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        for i in 0..128 {
            for j in 0..128 {
                let expected = if i == j { 2.0 } else { 0.0 };
                assert!((gram[i * 128 + j] - expected).abs() < 1e-3, "gram[{i},{j}]");
            }
        }
    }

    #[test]
    fn orthogonal_output_layers_use_cleanrl_gains_and_zero_biases() {
        let sut = config(true).init(&Device::flex());
        let norm = |l: &Linear| weights(l).iter().map(|x| x * x).sum::<f32>().sqrt();
        assert!((norm(&sut.actor.layers[2]) - 0.01).abs() < 1e-4);
        assert!((norm(&sut.critic.layers[2]) - 1.0).abs() < 1e-4);
        assert!(biases(&sut.actor.layers[0]).iter().all(|b| *b == 0.0));
    }

    #[test]
    fn a_zero_initial_actor_output_starts_the_mean_action_at_exactly_zero_in_either_init() {
        for orthogonal_init in [true, false] {
            let sut = ActorCriticConfig {
                zero_initial_actor_output: true,
                ..config(orthogonal_init)
            }
            .init(&Device::flex());
            let output = &sut.actor.layers[2];
            assert!(weights(output).iter().all(|w| *w == 0.0));
            assert!(biases(output).iter().all(|b| *b == 0.0));
            // Only the actor's output starts at zero: the hidden layers and the critic keep their init.
            assert!(weights(&sut.actor.layers[1]).iter().any(|w| *w != 0.0));
            assert!(weights(&sut.critic.layers[2]).iter().any(|w| *w != 0.0));
        }
    }

    #[test]
    fn default_init_is_uniform_within_inverse_sqrt_fan_in() {
        let sut = config(false).init(&Device::flex());
        let w = weights(&sut.actor.layers[1]);
        let bound = 1.0 / 128f32.sqrt();
        assert!(w.iter().all(|x| x.abs() <= bound));
        assert!(w.iter().any(|x| x.abs() > 0.9 * bound));
    }

    #[test]
    fn same_seed_gives_identical_weights_and_another_seed_differs() {
        let a = config(true).init(&Device::flex());
        let b = config(true).init(&Device::flex());
        let c = ActorCriticConfig {
            seed: 8,
            ..config(true)
        }
        .init(&Device::flex());
        assert_eq!(weights(&a.critic.layers[0]), weights(&b.critic.layers[0]));
        assert_ne!(weights(&a.critic.layers[0]), weights(&c.critic.layers[0]));
    }

    #[test]
    fn log_prob_matches_the_controllers_gaussian_density() {
        let d = Device::flex();
        let sut = config(true).init(&d);
        let mean = Tensor::<1>::from_data(TensorData::new(vec![0.0f32, 1.0], [2]), &d);
        let action = Tensor::<1>::from_data(TensorData::new(vec![0.3f32, 0.0], [2]), &d);
        let got = sut
            .log_prob(mean, action)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        for (g, (m, a)) in got.iter().zip([(0.0f32, 0.3f32), (1.0, 0.0)]) {
            let expected = shared::policy::log_prob(a, m, -0.5);
            assert!((g - expected).abs() < 1e-6, "{g} vs {expected}");
        }
    }

    #[test]
    fn the_log_std_never_acts_below_its_floor() {
        let sut = ActorCriticConfig {
            log_std_init: -6.0,
            log_std_min: -4.0,
            ..config(true)
        }
        .init(&Device::flex());
        assert_eq!(sut.effective_log_std().into_scalar::<f32>(), -4.0);
        let expected = 0.5 + 0.5 * (2.0 * std::f32::consts::PI).ln() - 4.0;
        assert!((sut.entropy().into_scalar::<f32>() - expected).abs() < 1e-6);
    }

    #[test]
    fn entropy_matches_the_gaussian_formula() {
        let sut = config(true).init(&Device::flex());
        let got = sut.entropy().into_scalar::<f32>();
        let expected = 0.5 + 0.5 * (2.0 * std::f32::consts::PI).ln() - 0.5;
        assert!((got - expected).abs() < 1e-6);
    }

    #[test]
    fn tanh_network_outputs_bounded_hidden_activations() {
        let d = Device::flex();
        let x = Tensor::<2>::from_data(TensorData::new(vec![100.0f32, -100.0], [1, 2]), &d);
        let y = activate(Activation::Tanh, x)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert_eq!(y, vec![1.0, -1.0]);
    }
}
