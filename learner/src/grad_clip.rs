//! Gradient clipping to one global L2 norm over all parameters: [`clip_grad_norm`].
//!
//! PyTorch's `clip_grad_norm_` (what CleanRL, SB3 and the paper's code call): the norm of the
//! concatenation of every parameter's gradient is computed, and when it exceeds `max_norm` every
//! gradient is scaled by `max_norm / (norm + 1e-6)`. burn's `GradientClippingConfig::Norm` instead
//! clips each parameter tensor on its own, which is a different (weaker) constraint.
//!
//! Two [`ModuleVisitor`] passes over the module: one sums the squares of all gradients, one scales
//! them. The norm stays a tensor, so clipping costs no device-to-host copy.

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::Tensor;

/// Added to the norm before dividing, as in PyTorch.
const NORM_EPS: f32 = 1e-6;

/// Scales the gradients of `module`'s parameters in `grads` so that their global L2 norm is at most
/// `max_norm`; returns the norm before clipping, shape `[1]`.
///
/// Returns `None` when `grads` holds no gradient of `module`.
pub fn clip_grad_norm<M: Module>(
    module: &M,
    grads: &mut GradientsParams,
    max_norm: f32,
) -> Option<Tensor<1>> {
    let mut squares = SumOfSquares {
        grads,
        total: None,
    };
    module.visit(&mut squares);
    let norm = squares.total?.sqrt();
    let coef = (norm.clone().add_scalar(NORM_EPS).recip() * max_norm).clamp_max(1.0);
    module.visit(&mut Scale { grads, coef });
    Some(norm)
}

/// Sums the squares of all gradients of a module.
struct SumOfSquares<'a> {
    grads: &'a GradientsParams,
    total: Option<Tensor<1>>,
}

impl ModuleVisitor for SumOfSquares<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(grad) = self.grads.get::<D>(param.id) {
            let sum = grad.square().sum();
            self.total = Some(match self.total.take() {
                Some(total) => total + sum,
                None => sum,
            });
        }
    }
}

/// Multiplies every gradient of a module by one factor of shape `[1]`.
struct Scale<'a> {
    grads: &'a mut GradientsParams,
    coef: Tensor<1>,
}

impl ModuleVisitor for Scale<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(grad) = self.grads.remove::<D>(param.id) {
            let coef = self.coef.clone().reshape([1usize; D]);
            self.grads.register::<D>(param.id, grad * coef);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{ActorCritic, ActorCriticConfig};
    use burn::tensor::{Device, TensorData};
    use shared::policy::Activation;

    fn model(device: &Device) -> ActorCritic {
        ActorCriticConfig {
            obs_dim: 3,
            hidden: [16, 16],
            activation: Activation::Tanh,
            orthogonal_init: true,
            log_std_init: 0.0,
            seed: 5,
        }
        .init(device)
    }

    /// Gradients of a loss large enough that their global norm is far above 0.5.
    fn grads(model: &ActorCritic, device: &Device) -> GradientsParams {
        let obs = Tensor::<2>::from_data(
            TensorData::new(vec![1.0f32, -2.0, 3.0, 0.5, 0.5, -1.0], [2, 3]),
            device,
        );
        let loss = (model.value(obs.clone()).mul_scalar(100.0) + model.action_mean(obs))
            .square()
            .sum()
            + model.entropy().mul_scalar(50.0).sum();
        GradientsParams::from_grads(loss.backward(), model)
    }

    /// Global norm of the gradients, computed on the host.
    fn host_norm(model: &ActorCritic, grads: &GradientsParams) -> f64 {
        struct Collect<'a>(&'a GradientsParams, f64);
        impl ModuleVisitor for Collect<'_> {
            fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
                if let Some(g) = self.0.get::<D>(p.id) {
                    let v = g.into_data().try_to_vec::<f32>().unwrap();
                    self.1 += v.iter().map(|x| f64::from(*x).powi(2)).sum::<f64>();
                }
            }
        }
        let mut c = Collect(grads, 0.0);
        model.visit(&mut c);
        c.1.sqrt()
    }

    #[test]
    fn clipping_bounds_the_global_norm_of_all_parameters() {
        let d = Device::flex().autodiff();
        let sut = model(&d);
        let mut g = grads(&sut, &d);
        let before = host_norm(&sut, &g);
        assert!(before > 10.0, "the test needs a large gradient, got {before}");
        let reported = clip_grad_norm(&sut, &mut g, 0.5).unwrap().into_scalar::<f32>();
        let after = host_norm(&sut, &g);
        assert!((f64::from(reported) - before).abs() < 1e-3 * before);
        assert!((after - 0.5).abs() < 1e-4, "global norm after clipping: {after}");
    }

    #[test]
    fn clipping_keeps_the_direction_of_the_gradient() {
        let d = Device::flex().autodiff();
        let sut = model(&d);
        let mut g = grads(&sut, &d);
        let id = sut.log_std.id;
        let log_std_before = g.get::<1>(id).unwrap().into_scalar::<f32>();
        let norm = clip_grad_norm(&sut, &mut g, 0.5).unwrap().into_scalar::<f32>();
        let log_std_after = g.get::<1>(id).unwrap().into_scalar::<f32>();
        let expected = log_std_before * 0.5 / (norm + NORM_EPS);
        assert!((log_std_after - expected).abs() < 1e-5 * expected.abs());
    }

    #[test]
    fn gradients_below_the_bound_are_unchanged() {
        let d = Device::flex().autodiff();
        let sut = model(&d);
        let mut g = grads(&sut, &d);
        let before = host_norm(&sut, &g);
        clip_grad_norm(&sut, &mut g, 1e9).unwrap();
        assert!((host_norm(&sut, &g) - before).abs() < 1e-6 * before);
    }

    #[test]
    fn no_gradients_gives_no_norm() {
        let d = Device::flex().autodiff();
        let sut = model(&d);
        assert!(clip_grad_norm(&sut, &mut GradientsParams::new(), 0.5).is_none());
    }
}
