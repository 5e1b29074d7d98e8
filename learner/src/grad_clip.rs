//! Gradient clipping to one global L2 norm over all parameters: [`global_norm`] and
//! [`clip_coefficient`].
//!
//! PyTorch's `clip_grad_norm_` (what CleanRL, SB3 and the paper's code call): the norm of the
//! concatenation of every parameter's gradient is computed, and when it exceeds `max_norm` every
//! gradient is scaled by `max_norm / (norm + 1e-6)`. burn's `GradientClippingConfig::Norm` instead
//! clips each parameter tensor on its own, a different (weaker) constraint. [`crate::adam`] gathers
//! the gradients of every parameter (a `ModuleVisitor` over `GradientsParams`) and applies the
//! coefficient inside its update loop.

/// Added to the norm before dividing, as in PyTorch.
pub const NORM_EPS: f64 = 1e-6;

/// L2 norm of the concatenation of `grads`, accumulated in f64.
pub fn global_norm<'a>(grads: impl IntoIterator<Item = &'a [f32]>) -> f64 {
    /// Independent partial sums, so the additions pipeline instead of waiting on each other.
    const LANES: usize = 8;
    let mut lanes = [0.0f64; LANES];
    for g in grads {
        let chunks = g.chunks_exact(LANES);
        let rest = chunks.remainder();
        for chunk in chunks {
            for (acc, x) in lanes.iter_mut().zip(chunk) {
                *acc += f64::from(*x) * f64::from(*x);
            }
        }
        for (acc, x) in lanes.iter_mut().zip(rest) {
            *acc += f64::from(*x) * f64::from(*x);
        }
    }
    lanes.iter().sum::<f64>().sqrt()
}

/// The factor every gradient is multiplied by: `min(1, max_norm / (norm + 1e-6))`.
pub fn clip_coefficient(norm: f64, max_norm: f64) -> f32 {
    (max_norm / (norm + NORM_EPS)).min(1.0) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Gradients of several tensors of different sizes, some large.
    fn grads(seed: u64, scale: f32) -> Vec<Vec<f32>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        [768, 128, 16384, 128, 128, 1, 1]
            .iter()
            .map(|n| {
                (0..*n)
                    .map(|_| scale * rng.random_range(-1.0f32..1.0))
                    .collect()
            })
            .collect()
    }

    fn clipped(grads: &[Vec<f32>], max_norm: f64) -> Vec<Vec<f32>> {
        let coef = clip_coefficient(global_norm(grads.iter().map(Vec::as_slice)), max_norm);
        grads
            .iter()
            .map(|g| g.iter().map(|x| x * coef).collect())
            .collect()
    }

    #[test]
    fn clipping_bounds_the_global_norm_of_all_parameters() {
        for seed in 0..5 {
            let g = grads(seed, 3.0);
            let before = global_norm(g.iter().map(Vec::as_slice));
            assert!(before > 50.0);
            let after = global_norm(clipped(&g, 0.5).iter().map(Vec::as_slice));
            assert!(
                after <= 0.5 + 1e-6 && after > 0.4999,
                "norm after clipping {after}"
            );
        }
    }

    #[test]
    fn clipping_is_global_not_per_tensor() {
        // Every tensor alone is below the bound, all together are above it: a per-tensor clip
        // (burn's GradientClippingConfig::Norm) would leave them unchanged.
        let g = vec![vec![0.4f32; 1], vec![0.4f32; 1], vec![0.4f32; 1]];
        let after = clipped(&g, 0.5);
        assert!((after[0][0] - 0.4 * 0.5 / (0.48f64.sqrt() as f32)).abs() < 1e-5);
    }

    #[test]
    fn gradients_below_the_bound_are_unchanged() {
        let g = grads(7, 1e-4);
        assert_eq!(clipped(&g, 0.5), g);
    }

    #[test]
    fn norm_of_known_vectors() {
        let a = [3.0f32, 0.0];
        let b = [4.0f32];
        assert_eq!(global_norm([&a[..], &b[..]]), 5.0);
        assert_eq!(global_norm(std::iter::empty::<&[f32]>()), 0.0);
    }
}
