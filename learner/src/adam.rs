//! Adam with global gradient-norm clipping, fused into one pass over all parameters: [`FusedAdam`].
//!
//! What `torch.nn.utils.clip_grad_norm_` followed by `torch.optim.Adam.step` compute (the update of
//! CleanRL, SB3 and the paper's code), on the host in one loop:
//!
//! ```text
//! norm = ||concat(all gradients)||_2           coef = min(1, max_norm / (norm + 1e-6))
//! g = coef * grad
//! m = b1 m + (1 - b1) g        v = b2 v + (1 - b2) g^2          (per parameter, t = its step count)
//! p = p - (lr / (1 - b1^t)) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)
//! ```
//!
//! burn's `ModuleOptimizer` with Adam does the same with about a dozen tensor operations per
//! parameter tensor (13 of them here), and a global clip on tensors adds three per tensor; on the
//! CPU backend each operation's fixed cost, not its arithmetic, dominated the update. Here each step copies the
//! gradients and parameters to the host once, updates 35k floats in one loop and writes the
//! parameters back, keeping their `ParamId`s.
//!
//! Moments that decay below `f32::MIN_POSITIVE` (a parameter whose gradient has died) are set to
//! zero: subnormal arithmetic is tens of times slower and made this loop the update's bottleneck;
//! such a moment moves its parameter by less than 1e-30.
//!
//! The state (`m`, `v`, step counts) is plain `f32`/`u64` vectors, saved exactly by the checkpoint.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::{Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::grad_clip::{clip_coefficient, global_norm};

/// Adam's coefficients.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AdamConfig {
    /// Decay of the first moment.
    pub beta1: f32,
    /// Decay of the second moment.
    pub beta2: f32,
    /// Added to `sqrt(v_hat)` (PyTorch's placement; CleanRL and SB3 use 1e-5, PyTorch's default is 1e-8).
    pub eps: f32,
}

impl AdamConfig {
    /// PyTorch's betas (0.9, 0.999) with the given epsilon.
    pub fn with_eps(eps: f32) -> Self {
        Self {
            beta1: 0.9,
            beta2: 0.999,
            eps,
        }
    }
}

/// The state of one parameter tensor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Slot {
    /// Steps taken (PyTorch's per-parameter `step`).
    step: u64,
    /// First moment.
    m: Vec<f32>,
    /// Second moment.
    v: Vec<f32>,
}

/// Adam plus global-norm gradient clipping over every parameter of a module.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FusedAdam {
    config: AdamConfig,
    /// One slot per float parameter, in the module's visiting order (empty before the first step).
    slots: Vec<Slot>,
}

/// What one [`FusedAdam::step`] saw.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepInfo {
    /// Global L2 norm of the gradients before clipping.
    pub grad_norm: f32,
}

impl FusedAdam {
    /// A fresh optimiser.
    pub fn new(config: AdamConfig) -> Self {
        Self {
            config,
            slots: Vec::new(),
        }
    }

    /// True when the state fits `module`: no state yet, or one slot per float parameter with the
    /// parameter's number of values (a check for restored checkpoints).
    pub fn fits<M: Module>(&self, module: &M) -> bool {
        struct Sizes(Vec<usize>);
        impl ModuleVisitor for Sizes {
            fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
                self.0.push(param.val().shape().num_elements());
            }
        }
        let mut sizes = Sizes(Vec::new());
        module.visit(&mut sizes);
        self.slots.is_empty()
            || (self.slots.len() == sizes.0.len()
                && self
                    .slots
                    .iter()
                    .zip(&sizes.0)
                    .all(|(slot, n)| slot.m.len() == *n && slot.v.len() == *n))
    }

    /// Clips the gradients of `module` in `grads` to the global norm `max_norm` and takes one Adam
    /// step with learning rate `lr`, returning the updated module.
    ///
    /// A parameter without a gradient is left as it is, and so is its state (PyTorch skips it).
    pub fn step<M: Module>(
        &mut self,
        module: M,
        grads: &GradientsParams,
        lr: f64,
        max_norm: f64,
    ) -> (M, StepInfo) {
        let mut gather = Gather {
            grads,
            params: Vec::new(),
        };
        module.visit(&mut gather);
        let mut params = gather.params;
        if self.slots.len() != params.len() {
            self.slots = params
                .iter()
                .map(|p| Slot {
                    step: 0,
                    m: vec![0.0; p.value.len()],
                    v: vec![0.0; p.value.len()],
                })
                .collect();
        }

        let norm = global_norm(params.iter().filter_map(|p| p.grad.as_deref()));
        let coef = clip_coefficient(norm, max_norm);

        let AdamConfig { beta1, beta2, eps } = self.config;
        for (p, slot) in params.iter_mut().zip(&mut self.slots) {
            let Some(grad) = &p.grad else { continue };
            slot.step += 1;
            let t = slot.step as i32;
            let bias1 = 1.0 - f64::from(beta1).powi(t);
            let inv_bias2_sqrt = (1.0 / (1.0 - f64::from(beta2).powi(t)).sqrt()) as f32;
            let step_size = (lr / bias1) as f32;
            for (((w, g), m), v) in p
                .value
                .iter_mut()
                .zip(grad)
                .zip(&mut slot.m)
                .zip(&mut slot.v)
            {
                let g = g * coef;
                *m = flush(beta1 * *m + (1.0 - beta1) * g);
                *v = flush(beta2 * *v + (1.0 - beta2) * g * g);
                // One square root and one division per value: they bound the loop's speed.
                let denom = v.sqrt() * inv_bias2_sqrt + eps;
                *w -= step_size * *m / denom;
            }
        }

        let mut scatter = Scatter {
            params: params.into_iter(),
        };
        let module = module.map(&mut scatter);
        (
            module,
            StepInfo {
                grad_norm: norm as f32,
            },
        )
    }
}

/// `x`, or 0 when it is subnormal: moments of parameters whose gradient has died decay into the
/// subnormal range, where every operation on them costs tens of times more.
#[inline]
fn flush(x: f32) -> f32 {
    if x.abs() < f32::MIN_POSITIVE { 0.0 } else { x }
}

/// One parameter tensor on the host.
struct HostParam {
    value: Vec<f32>,
    grad: Option<Vec<f32>>,
}

/// Copies every float parameter and its gradient to the host, in visiting order.
struct Gather<'a> {
    grads: &'a GradientsParams,
    params: Vec<HostParam>,
}

impl ModuleVisitor for Gather<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let host = |t: Tensor<D>| t.into_data().try_into_vec::<f32>().unwrap_or_default();
        self.params.push(HostParam {
            value: host(param.val()),
            grad: self.grads.get::<D>(param.id).map(host),
        });
    }
}

/// Writes the updated values back, in the same visiting order, keeping each `ParamId`.
struct Scatter {
    params: std::vec::IntoIter<HostParam>,
}

impl ModuleMapper for Scatter {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let Some(host) = self.params.next() else {
            return param;
        };
        if host.grad.is_none() {
            return param;
        }
        param.map(|tensor| {
            let device = tensor.device();
            let shape = tensor.shape();
            let require_grad = tensor.is_require_grad();
            let updated = Tensor::<D>::from_data(TensorData::new(host.value, shape), &device);
            if require_grad {
                updated.require_grad()
            } else {
                updated
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{ActorCritic, ActorCriticConfig};
    use burn::module::list_param_ids;
    use burn::optim::{AdamConfig as BurnAdamConfig, ModuleOptimizer};
    use burn::tensor::Device;
    use shared::policy::Activation;

    fn model(device: &Device) -> ActorCritic {
        ActorCriticConfig {
            obs_dim: 3,
            hidden: [8, 8],
            activation: Activation::Tanh,
            orthogonal_init: true,
            zero_initial_actor_output: false,
            log_std_init: 0.0,
            log_std_min: -20.0,
            seed: 2,
        }
        .init(device)
    }

    fn loss_grads(model: &ActorCritic, device: &Device, scale: f32) -> GradientsParams {
        let obs = Tensor::<2>::from_data(
            TensorData::new(vec![1.0f32, -2.0, 3.0, 0.5, 0.5, -1.0], [2, 3]),
            device,
        );
        let loss = (model.value(obs.clone()).mul_scalar(scale) + model.action_mean(obs))
            .square()
            .sum()
            + model.entropy().sum();
        GradientsParams::from_grads(loss.backward(), model)
    }

    fn values(model: &ActorCritic) -> Vec<f32> {
        struct All(Vec<f32>);
        impl ModuleVisitor for All {
            fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
                self.0
                    .extend(p.val().into_data().try_into_vec::<f32>().unwrap());
            }
        }
        let mut all = All(Vec::new());
        model.visit(&mut all);
        all.0
    }

    /// Global clipping done with tensors: sum of squares over a visitor, then every gradient
    /// scaled by the coefficient.
    fn clip_with_tensors(model: &ActorCritic, grads: &mut GradientsParams, max_norm: f32) -> f32 {
        struct Squares<'a>(&'a GradientsParams, f32);
        impl ModuleVisitor for Squares<'_> {
            fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
                if let Some(g) = self.0.get::<D>(p.id) {
                    self.1 += g.square().sum().into_scalar::<f32>();
                }
            }
        }
        struct Scale<'a>(&'a mut GradientsParams, f32);
        impl ModuleVisitor for Scale<'_> {
            fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
                if let Some(g) = self.0.remove::<D>(p.id) {
                    self.0.register::<D>(p.id, g.mul_scalar(self.1));
                }
            }
        }
        let mut squares = Squares(grads, 0.0);
        model.visit(&mut squares);
        let norm = squares.1.sqrt();
        let coef = (max_norm / (norm + 1e-6)).min(1.0);
        model.visit(&mut Scale(grads, coef));
        norm
    }

    /// Three steps of burn's Adam after a global clip done with tensors: the reference.
    fn burn_reference(scale: f32, max_norm: f32) -> Vec<f32> {
        let d = Device::flex().autodiff();
        let mut m = model(&d);
        let mut opt: ModuleOptimizer = BurnAdamConfig::new().with_epsilon(1e-5).init();
        for _ in 0..3 {
            let mut g = loss_grads(&m, &d, scale);
            clip_with_tensors(&m, &mut g, max_norm);
            m = opt.step(1e-2, m, g);
        }
        values(&m)
    }

    fn fused(scale: f32, max_norm: f64) -> Vec<f32> {
        let d = Device::flex().autodiff();
        let mut m = model(&d);
        let mut sut = FusedAdam::new(AdamConfig::with_eps(1e-5));
        for _ in 0..3 {
            let g = loss_grads(&m, &d, scale);
            m = sut.step(m, &g, 1e-2, max_norm).0;
        }
        values(&m)
    }

    fn assert_close(a: &[f32], b: &[f32]) {
        assert_eq!(a.len(), b.len());
        let worst = a
            .iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-5, "max difference {worst}");
    }

    #[test]
    fn fused_step_matches_burns_adam_after_global_clipping() {
        assert_close(&fused(100.0, 0.5), &burn_reference(100.0, 0.5));
    }

    #[test]
    fn fused_step_matches_burns_adam_without_clipping() {
        assert_close(&fused(0.01, 1e9), &burn_reference(0.01, 1e9));
    }

    #[test]
    fn step_reports_the_norm_before_clipping_and_keeps_parameter_ids() {
        let d = Device::flex().autodiff();
        let m = model(&d);
        let ids = list_param_ids(&m);
        let g = loss_grads(&m, &d, 100.0);
        let mut reference = loss_grads(&m, &d, 100.0);
        let expected = clip_with_tensors(&m, &mut reference, 0.5);
        let (m, info) = FusedAdam::new(AdamConfig::with_eps(1e-5)).step(m, &g, 1e-3, 0.5);
        assert!((info.grad_norm - expected).abs() < 1e-3 * expected);
        assert_eq!(list_param_ids(&m), ids);
        assert!(m.log_std.val().is_require_grad());
    }

    #[test]
    fn state_fits_only_the_module_it_was_built_on() {
        let d = Device::flex().autodiff();
        let m = model(&d);
        let mut sut = FusedAdam::new(AdamConfig::with_eps(1e-5));
        assert!(sut.fits(&m));
        let g = loss_grads(&m, &d, 1.0);
        let m = sut.step(m, &g, 1e-3, 0.5).0;
        assert!(sut.fits(&m));
        let wider = ActorCriticConfig {
            obs_dim: 3,
            hidden: [9, 8],
            activation: Activation::Tanh,
            orthogonal_init: true,
            zero_initial_actor_output: false,
            log_std_init: 0.0,
            log_std_min: -20.0,
            seed: 2,
        }
        .init(&d);
        assert!(!sut.fits(&wider));
    }

    #[test]
    fn subnormal_moments_are_flushed_to_zero() {
        assert_eq!(flush(1e-39), 0.0);
        assert_eq!(flush(-1e-40), 0.0);
        assert_eq!(flush(f32::MIN_POSITIVE), f32::MIN_POSITIVE);
        assert_eq!(flush(-0.5), -0.5);
    }

    #[test]
    fn a_parameter_without_gradient_is_left_alone() {
        let d = Device::flex().autodiff();
        let m = model(&d);
        let before = m.critic.layers[0].weight.val().into_data();
        let obs = Tensor::<2>::from_data(TensorData::new(vec![1.0f32, 2.0, 3.0], [1, 3]), &d);
        let actor_only = m.action_mean(obs).sum();
        let g = GradientsParams::from_grads(actor_only.backward(), &m);
        let (m, _) = FusedAdam::new(AdamConfig::with_eps(1e-5)).step(m, &g, 1e-2, 0.5);
        assert_eq!(m.critic.layers[0].weight.val().into_data(), before);
    }
}
