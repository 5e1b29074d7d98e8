//! The allocation-free forward pass: [`PolicyScratch`] and [`PolicyWeights::mean_action`].
//!
//! Everything is written with iterators over slices whose lengths the constructors fixed, so the
//! pass neither allocates nor can panic on an index; a wrong observation length is an error.

use super::{
    Activation, OBS_CLIP, OBS_NORM_EPS, ParamBlock, PolicyError, PolicyLayout, PolicyWeights,
};

/// The buffers of one forward pass, sized once from a layout.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyScratch {
    /// Normalised observation, `[obs_dim]`.
    normalised: Vec<f32>,
    /// First hidden layer's output, `[hidden[0]]`.
    hidden1: Vec<f32>,
    /// Second hidden layer's output, `[hidden[1]]`.
    hidden2: Vec<f32>,
}

impl PolicyScratch {
    /// Scratch space for weights of `layout`.
    pub fn new(layout: &PolicyLayout) -> Self {
        let [h0, h1] = layout.hidden;
        Self {
            normalised: vec![0.0; layout.obs_dim],
            hidden1: vec![0.0; h0],
            hidden2: vec![0.0; h1],
        }
    }

    /// True when the buffers have the sizes `layout` needs.
    fn fits(&self, layout: &PolicyLayout) -> bool {
        self.normalised.len() == layout.obs_dim
            && self.hidden1.len() == layout.hidden[0]
            && self.hidden2.len() == layout.hidden[1]
    }
}

/// One normalised observation entry: `clamp((x - mean) / sqrt(var + OBS_NORM_EPS), ±OBS_CLIP)`.
#[inline]
pub fn normalise_obs(x: f32, mean: f32, var: f32) -> f32 {
    ((x - mean) / (var + OBS_NORM_EPS).sqrt()).clamp(-OBS_CLIP, OBS_CLIP)
}

impl PolicyWeights {
    /// The mean action for a raw (unnormalised) observation.
    ///
    /// # Shapes
    /// `obs [obs_dim]` → normalised `[obs_dim]` → `[h0]` → `[h1]` → scalar.
    ///
    /// A NaN or infinite entry in `obs` is an error rather than a silent action (ReLU would turn
    /// a NaN into 0 and hide the fault).
    pub fn mean_action(
        &self,
        obs: &[f32],
        scratch: &mut PolicyScratch,
    ) -> Result<f32, PolicyError> {
        let layout = self.layout();
        if obs.len() != layout.obs_dim {
            return Err(PolicyError::ObsLength {
                expected: layout.obs_dim,
                found: obs.len(),
            });
        }
        if let Some(index) = obs.iter().position(|x| !x.is_finite()) {
            return Err(PolicyError::NonFiniteObservation { index });
        }
        if !scratch.fits(layout) {
            return Err(PolicyError::ScratchMismatch);
        }
        let PolicyScratch {
            normalised,
            hidden1,
            hidden2,
        } = scratch;
        for (((out, x), mean), var) in normalised
            .iter_mut()
            .zip(obs)
            .zip(self.obs_mean())
            .zip(self.obs_var())
        {
            *out = normalise_obs(*x, *mean, *var);
        }
        let activation = layout.activation;
        dense(
            normalised,
            self.block(ParamBlock::L1Weight),
            self.block(ParamBlock::L1Bias),
            hidden1,
            activation,
        );
        dense(
            hidden1,
            self.block(ParamBlock::L2Weight),
            self.block(ParamBlock::L2Bias),
            hidden2,
            activation,
        );
        let bias = self
            .block(ParamBlock::L3Bias)
            .first()
            .copied()
            .unwrap_or_default();
        let dot: f32 = hidden2
            .iter()
            .zip(self.block(ParamBlock::L3Weight))
            .map(|(h, w)| h * w)
            .sum();
        Ok(bias + dot)
    }
}

/// `y = act(x·W + b)` with `W` row-major `[x.len()][y.len()]` (burn's `Linear` layout).
///
/// Accumulates rows into `y` (`y += x[i] · W[i]`), four rows per pass, so the inner loop runs
/// over contiguous memory, vectorises, and reads and writes `y` a quarter as often.
fn dense(x: &[f32], weight: &[f32], bias: &[f32], y: &mut [f32], activation: Activation) {
    if y.is_empty() {
        return;
    }
    y.iter_mut().zip(bias).for_each(|(yj, bj)| *yj = *bj);
    let mut rows = weight.chunks_exact(y.len());
    let mut inputs = x.chunks_exact(4);
    for quad in inputs.by_ref() {
        let (&[x0, x1, x2, x3], Some(r0), Some(r1), Some(r2), Some(r3)) =
            (quad, rows.next(), rows.next(), rows.next(), rows.next())
        else {
            break;
        };
        for ((((yj, w0), w1), w2), w3) in y.iter_mut().zip(r0).zip(r1).zip(r2).zip(r3) {
            *yj += x0 * w0 + x1 * w1 + x2 * w2 + x3 * w3;
        }
    }
    for (xi, row) in inputs.remainder().iter().zip(rows) {
        y.iter_mut().zip(row).for_each(|(yj, wij)| *yj += xi * wij);
    }
    y.iter_mut().for_each(|yj| *yj = activation.apply(*yj));
}

#[cfg(test)]
mod tests {
    use super::*;

    /// obs 6 → 1 → 1 → 1: small enough to compute by hand.
    fn tiny(activation: Activation) -> PolicyLayout {
        PolicyLayout {
            obs_dim: 6,
            hidden: [1, 1],
            activation,
        }
    }

    /// Weights of [`tiny`]: mean 1, var 4 for every entry; W1 = [1, 0, 0, 0, 0, -1], b1 = 0.5;
    /// W2 = 2, b2 = -1; W3 = 3, b3 = 0.25; log_std 0.
    fn tiny_weights(activation: Activation) -> PolicyWeights {
        let mut params = vec![1.0; 6];
        params.extend([4.0; 6]);
        params.extend([1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.5]);
        params.extend([2.0, -1.0, 3.0, 0.25, 0.0]);
        PolicyWeights::new(tiny(activation), params).unwrap()
    }

    #[test]
    fn normalise_obs_follows_vec_normalize() {
        assert!((normalise_obs(3.0, 1.0, 4.0) - 1.0).abs() < 1e-6);
        assert_eq!(normalise_obs(1e6, 0.0, 1.0), OBS_CLIP);
        assert_eq!(normalise_obs(-1e6, 0.0, 1.0), -OBS_CLIP);
        // Zero variance: the epsilon keeps the division finite, the clamp bounds it.
        assert_eq!(normalise_obs(1.0, 0.0, 0.0), OBS_CLIP);
    }

    #[test]
    fn mean_action_matches_a_hand_computation_with_relu() {
        let sut = tiny_weights(Activation::Relu);
        let mut scratch = PolicyScratch::new(sut.layout());
        // normalised = [(5-1)/2, 0, 0, 0, 0, (-3-1)/2] = [2, 0, 0, 0, 0, -2]
        // h1 = relu(2 + 2 + 0.5) = 4.5; h2 = relu(2*4.5 - 1) = 8; mean = 3*8 + 0.25 = 24.25
        let obs = [5.0, 1.0, 1.0, 1.0, 1.0, -3.0];
        let mean = sut.mean_action(&obs, &mut scratch).unwrap();
        assert!((mean - 24.25).abs() < 1e-4, "{mean}");
    }

    #[test]
    fn mean_action_matches_a_hand_computation_with_tanh() {
        let sut = tiny_weights(Activation::Tanh);
        let mut scratch = PolicyScratch::new(sut.layout());
        // h1 = tanh(4.5); h2 = tanh(2 h1 - 1); mean = 3 h2 + 0.25
        let obs = [5.0, 1.0, 1.0, 1.0, 1.0, -3.0];
        let h1 = 4.5f64.tanh();
        let expected = 3.0 * (2.0 * h1 - 1.0).tanh() + 0.25;
        let mean = sut.mean_action(&obs, &mut scratch).unwrap();
        assert!(
            (f64::from(mean) - expected).abs() < 1e-5,
            "{mean} vs {expected}"
        );
    }

    #[test]
    fn relu_cuts_negative_hidden_values() {
        let sut = tiny_weights(Activation::Relu);
        let mut scratch = PolicyScratch::new(sut.layout());
        // normalised[0] = -2, normalised[5] = 2: h1 = relu(-2 - 2 + 0.5) = 0; h2 = relu(-1) = 0.
        let obs = [-3.0, 1.0, 1.0, 1.0, 1.0, 5.0];
        let mean = sut.mean_action(&obs, &mut scratch).unwrap();
        assert!((mean - 0.25).abs() < 1e-6, "{mean}");
    }

    /// Weights with every block filled from a fixed pseudo-random sequence (variances in
    /// [0.5, 1.5]), so that normaliser, layers and activation all matter.
    fn scrambled(layout: PolicyLayout) -> PolicyWeights {
        let var = layout.range(ParamBlock::ObsVar);
        let params = (0..layout.n_params())
            .map(|i| {
                let u = ((i as u64 * 2_654_435_761) % 1000) as f32 / 1000.0;
                if var.contains(&i) {
                    0.5 + u
                } else {
                    2.0 * u - 1.0
                }
            })
            .collect();
        PolicyWeights::new(layout, params).unwrap()
    }

    /// The forward pass written out index by index, in f64.
    fn naive_mean_action(sut: &PolicyWeights, obs: &[f32]) -> f64 {
        let layout = *sut.layout();
        let [h0, h1] = layout.hidden;
        let w = |b: ParamBlock, i: usize| f64::from(sut.params()[layout.range(b).start + i]);
        let act = |v: f64| match layout.activation {
            Activation::Tanh => v.tanh(),
            Activation::Relu => v.max(0.0),
        };
        let x: Vec<f64> = (0..layout.obs_dim)
            .map(|i| {
                let z = (f64::from(obs[i]) - w(ParamBlock::ObsMean, i))
                    / (w(ParamBlock::ObsVar, i) + 1e-8).sqrt();
                z.clamp(-10.0, 10.0)
            })
            .collect();
        let layer = |input: &[f64], weight, bias, n_out: usize| -> Vec<f64> {
            (0..n_out)
                .map(|j| {
                    let s: f64 = (0..input.len())
                        .map(|i| input[i] * w(weight, i * n_out + j))
                        .sum();
                    act(s + w(bias, j))
                })
                .collect()
        };
        let y1 = layer(&x, ParamBlock::L1Weight, ParamBlock::L1Bias, h0);
        let y2 = layer(&y1, ParamBlock::L2Weight, ParamBlock::L2Bias, h1);
        (0..h1)
            .map(|i| y2[i] * w(ParamBlock::L3Weight, i))
            .sum::<f64>()
            + w(ParamBlock::L3Bias, 0)
    }

    fn assert_matches_naive(layout: PolicyLayout) {
        let sut = scrambled(layout);
        let mut scratch = PolicyScratch::new(&layout);
        for k in 0..20 {
            let obs: Vec<f32> = (0..layout.obs_dim)
                .map(|i| ((k * 5 + i * 3) % 13) as f32 * 0.4 - 2.5)
                .collect();
            let expected = naive_mean_action(&sut, &obs);
            let mean = f64::from(sut.mean_action(&obs, &mut scratch).unwrap());
            let tolerance = 1e-5 * expected.abs().max(1.0);
            assert!(
                (mean - expected).abs() < tolerance,
                "{layout}: {mean} vs {expected}"
            );
        }
    }

    #[test]
    fn mean_action_equals_a_naive_forward_pass_on_the_full_layouts() {
        assert_matches_naive(PolicyLayout::new(9, Activation::Tanh));
        assert_matches_naive(PolicyLayout::new(6, Activation::Relu));
    }

    #[test]
    fn mean_action_equals_a_naive_forward_pass_on_widths_not_a_multiple_of_four() {
        for activation in [Activation::Relu, Activation::Tanh] {
            assert_matches_naive(PolicyLayout {
                obs_dim: 7,
                hidden: [5, 3],
                activation,
            });
        }
    }

    #[test]
    fn initial_policy_has_a_mean_action_near_zero() {
        let layout = PolicyLayout::new(6, Activation::Relu);
        let sut = PolicyWeights::initial(layout, 111).unwrap();
        let mut scratch = PolicyScratch::new(&layout);
        for k in 0..50 {
            let obs: Vec<f32> = (0..6)
                .map(|i| ((k * 7 + i * 3) % 11) as f32 - 5.0)
                .collect();
            let mean = sut.mean_action(&obs, &mut scratch).unwrap();
            assert!(mean.abs() < 0.05, "{mean}");
        }
    }

    #[test]
    fn mean_action_rejects_an_observation_of_the_wrong_length() {
        let sut = tiny_weights(Activation::Relu);
        let mut scratch = PolicyScratch::new(sut.layout());
        let err = sut.mean_action(&[0.0; 5], &mut scratch).unwrap_err();
        assert_eq!(
            err,
            PolicyError::ObsLength {
                expected: 6,
                found: 5
            }
        );
    }

    #[test]
    fn mean_action_rejects_scratch_of_another_layout() {
        let sut = tiny_weights(Activation::Relu);
        let mut scratch = PolicyScratch::new(&PolicyLayout::new(6, Activation::Relu));
        let err = sut.mean_action(&[0.0; 6], &mut scratch).unwrap_err();
        assert_eq!(err, PolicyError::ScratchMismatch);
    }

    #[test]
    fn mean_action_rejects_a_non_finite_observation() {
        let sut = tiny_weights(Activation::Relu);
        let mut scratch = PolicyScratch::new(sut.layout());
        for bad in [f32::NAN, f32::INFINITY] {
            let obs = [1.0, 1.0, bad, 1.0, 1.0, 1.0];
            let err = sut.mean_action(&obs, &mut scratch).unwrap_err();
            assert_eq!(err, PolicyError::NonFiniteObservation { index: 2 });
        }
    }
}
