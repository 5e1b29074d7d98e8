//! [`PolicyWeights`]: a layout and its flat parameters, always of the right length and finite.

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{RngCore, SeedableRng};

use super::{ParamBlock, PolicyError, PolicyLayout, payload_checksum};
use crate::msg::{WeightsHeader, WeightsOrigin};

/// Scale of the output layer's initial weights relative to the hidden layers' (CleanRL
/// initialises the actor's last layer with gain 0.01), so that the initial mean action is near 0.
pub const OUTPUT_INIT_GAIN: f32 = 0.01;

/// Why a parameter vector cannot be used, found by [`first_value_fault`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum ValueFault {
    /// NaN or infinite value at this flat index.
    NonFinite(usize),
    /// Negative normaliser variance at this flat index.
    NegativeVariance(usize),
}

/// The first value of `params` that makes it unusable under `layout`, if any.
///
/// Shared by [`PolicyWeights`] and the weights-message check so both accept the same vectors.
pub(crate) fn first_value_fault(layout: &PolicyLayout, params: &[f32]) -> Option<ValueFault> {
    if let Some(index) = params.iter().position(|v| !v.is_finite()) {
        return Some(ValueFault::NonFinite(index));
    }
    let var_range = layout.range(ParamBlock::ObsVar);
    let start = var_range.start;
    params
        .get(var_range)
        .and_then(|var| var.iter().position(|v| *v < 0.0))
        .map(|offset| ValueFault::NegativeVariance(start + offset))
}

/// The actor's parameters in the flat order of [`crate::policy`], with the layout they follow.
///
/// Every constructor checks the layout, the length and that every value is finite with
/// non-negative variances, so the forward pass never meets a malformed vector.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyWeights {
    layout: PolicyLayout,
    params: Vec<f32>,
}

impl PolicyWeights {
    /// Weights from a flat vector in the documented order.
    pub fn new(layout: PolicyLayout, params: Vec<f32>) -> Result<Self, PolicyError> {
        check_params(&layout, &params)?;
        Ok(Self { layout, params })
    }

    /// Deterministic initial weights for `seed` (the policy of version 0).
    ///
    /// Normaliser: mean 0, variance 1 (the identity, up to the epsilon). Hidden layers: weights
    /// uniform in `±1/sqrt(fan_in)` (the bound of PyTorch's default `Linear` init, which the
    /// paper's code used), biases 0. Output layer: weights uniform in
    /// `±OUTPUT_INIT_GAIN/sqrt(fan_in)`, bias 0, so the initial mean action is near 0.
    /// `log_std` = 0 (standard deviation 1, as in the paper's code). The uniform draws come from
    /// `ChaCha8Rng::seed_from_u64(seed)`: the top 24 bits of each `next_u32`, so the result is
    /// identical on every machine.
    pub fn initial(layout: PolicyLayout, seed: u64) -> Result<Self, PolicyError> {
        layout.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let [h0, h1] = layout.hidden;
        let mut params = Vec::with_capacity(layout.n_params());
        for block in ParamBlock::ALL {
            let len = layout.block_len(block);
            let bound = match block {
                ParamBlock::L1Weight => fan_in_bound(layout.obs_dim),
                ParamBlock::L2Weight => fan_in_bound(h0),
                ParamBlock::L3Weight => OUTPUT_INIT_GAIN * fan_in_bound(h1),
                _ => 0.0,
            };
            match block {
                ParamBlock::ObsVar => params.extend(std::iter::repeat_n(1.0, len)),
                ParamBlock::L1Weight | ParamBlock::L2Weight | ParamBlock::L3Weight => {
                    params.extend((0..len).map(|_| uniform(&mut rng, bound)));
                }
                _ => params.extend(std::iter::repeat_n(0.0, len)),
            }
        }
        Self::new(layout, params)
    }

    /// These weights with the output layer zeroed, so every mean action is exactly 0: the
    /// untrained policy of offsets from a plan, which plays the plan itself.
    #[must_use]
    pub fn with_zero_output(mut self) -> Self {
        for block in [ParamBlock::L3Weight, ParamBlock::L3Bias] {
            let range = self.layout.range(block);
            if let Some(values) = self.params.get_mut(range) {
                values.fill(0.0);
            }
        }
        self
    }

    /// The layout the parameters follow.
    pub fn layout(&self) -> &PolicyLayout {
        &self.layout
    }

    /// All parameters, in flat order.
    pub fn params(&self) -> &[f32] {
        &self.params
    }

    /// The flat parameter vector, consuming the weights.
    pub fn into_params(self) -> Vec<f32> {
        self.params
    }

    /// The values of one block.
    pub fn block(&self, block: ParamBlock) -> &[f32] {
        self.params
            .get(self.layout.range(block))
            .unwrap_or_default()
    }

    /// Normaliser mean, one value per observation entry.
    pub fn obs_mean(&self) -> &[f32] {
        self.block(ParamBlock::ObsMean)
    }

    /// Normaliser variance, one value per observation entry.
    pub fn obs_var(&self) -> &[f32] {
        self.block(ParamBlock::ObsVar)
    }

    /// Natural log of the action's standard deviation.
    pub fn log_std(&self) -> f32 {
        self.block(ParamBlock::LogStd)
            .first()
            .copied()
            .unwrap_or_default()
    }

    /// Replaces every parameter with `params` (same layout) without allocating: the controller's
    /// way to fill its spare slot from a validated weights message.
    ///
    /// On error the weights are left unchanged.
    pub fn copy_from_slice(&mut self, params: &[f32]) -> Result<(), PolicyError> {
        check_params(&self.layout, params)?;
        self.params
            .iter_mut()
            .zip(params)
            .for_each(|(dst, src)| *dst = *src);
        Ok(())
    }

    /// The header of a weights message that carries these parameters as its payload, as the
    /// weights of an update ([`WeightsOrigin::Update`]; set `origin` for another).
    pub fn weights_header(&self, version: u64, t_send_ns: u64) -> WeightsHeader {
        WeightsHeader {
            version,
            layout_hash: self.layout.layout_hash(),
            t_send_ns,
            n_params: u32::try_from(self.params.len()).unwrap_or(u32::MAX),
            checksum: payload_checksum(&self.params),
            origin: WeightsOrigin::Update as u32,
            pad: 0,
        }
    }
}

/// Checks the layout, the length and the values of a parameter vector.
fn check_params(layout: &PolicyLayout, params: &[f32]) -> Result<(), PolicyError> {
    layout.validate()?;
    let expected = layout.n_params();
    if params.len() != expected {
        return Err(PolicyError::ParamCount {
            expected,
            found: params.len(),
        });
    }
    match first_value_fault(layout, params) {
        None => Ok(()),
        Some(ValueFault::NonFinite(index)) => Err(PolicyError::NonFinite {
            index,
            block: layout.block_of(index).unwrap_or(ParamBlock::LogStd),
        }),
        Some(ValueFault::NegativeVariance(index)) => Err(PolicyError::NegativeVariance { index }),
    }
}

/// `1/sqrt(fan_in)`.
fn fan_in_bound(fan_in: usize) -> f32 {
    1.0 / (fan_in as f32).sqrt()
}

/// A draw uniform in `[-bound, bound)` from the top 24 bits of one `u32`.
fn uniform(rng: &mut ChaCha8Rng, bound: f32) -> f32 {
    let unit = (rng.next_u32() >> 8) as f32 / (1u32 << 24) as f32;
    bound * (2.0 * unit - 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::Activation;

    const PAPER: PolicyLayout = PolicyLayout::new(6, Activation::Relu);

    #[test]
    fn weights_with_a_zero_output_act_0_on_any_observation() {
        let layout = PolicyLayout::new(6, Activation::Tanh);
        let sut = PolicyWeights::initial(layout, 3)
            .unwrap()
            .with_zero_output();
        let mut scratch = crate::policy::PolicyScratch::new(&layout);
        for obs in [[0.0f32; 6], [1.0, -2.0, 3.0, 0.5, -0.5, 9.0]] {
            let sample = sut.act_with_noise(&obs, &mut scratch, 0.0).unwrap();
            assert_eq!(sample.action, 0.0);
        }
        assert!(sut.block(ParamBlock::L2Weight).iter().any(|w| *w != 0.0));
    }

    #[test]
    fn new_accepts_a_vector_of_the_right_length() {
        let sut = PolicyWeights::new(PAPER, vec![0.5; PAPER.n_params()]).unwrap();
        assert_eq!(sut.params().len(), 17_550);
        assert_eq!(sut.log_std(), 0.5);
    }

    #[test]
    fn new_rejects_a_vector_of_the_wrong_length() {
        let err = PolicyWeights::new(PAPER, vec![0.0; 10]).unwrap_err();
        assert_eq!(
            err,
            PolicyError::ParamCount {
                expected: 17_550,
                found: 10
            }
        );
    }

    #[test]
    fn new_rejects_a_non_finite_value_and_names_its_block() {
        let mut params = vec![0.0; PAPER.n_params()];
        params[20] = f32::NAN;
        let err = PolicyWeights::new(PAPER, params).unwrap_err();
        assert_eq!(
            err,
            PolicyError::NonFinite {
                index: 20,
                block: ParamBlock::L1Weight
            }
        );
        assert!(err.to_string().contains("l1.weight"));
    }

    #[test]
    fn new_rejects_a_negative_variance() {
        let mut params = vec![0.0; PAPER.n_params()];
        params[7] = -1.0;
        let err = PolicyWeights::new(PAPER, params).unwrap_err();
        assert_eq!(err, PolicyError::NegativeVariance { index: 7 });
    }

    #[test]
    fn new_rejects_an_invalid_layout() {
        let layout = PolicyLayout {
            obs_dim: 2,
            ..PAPER
        };
        let err = PolicyWeights::new(layout, vec![0.0; layout.n_params()]).unwrap_err();
        assert!(matches!(err, PolicyError::ObsDimOutOfRange { .. }));
    }

    #[test]
    fn initial_is_deterministic_for_a_seed() {
        let a = PolicyWeights::initial(PAPER, 111).unwrap();
        let b = PolicyWeights::initial(PAPER, 111).unwrap();
        let c = PolicyWeights::initial(PAPER, 112).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn initial_starts_with_an_identity_normaliser_and_unit_std() {
        let sut = PolicyWeights::initial(PAPER, 1).unwrap();
        assert!(sut.obs_mean().iter().all(|m| *m == 0.0));
        assert!(sut.obs_var().iter().all(|v| *v == 1.0));
        assert!(sut.block(ParamBlock::L1Bias).iter().all(|b| *b == 0.0));
        assert_eq!(sut.log_std(), 0.0);
    }

    #[test]
    fn initial_weights_respect_their_fan_in_bounds() {
        let sut = PolicyWeights::initial(PAPER, 3).unwrap();
        let max_abs = |b| {
            sut.block(b)
                .iter()
                .fold(0.0f32, |m, v: &f32| m.max(v.abs()))
        };
        let l1 = max_abs(ParamBlock::L1Weight);
        assert!(l1 <= 1.0 / 6f32.sqrt() && l1 > 0.3, "l1 max {l1}");
        let l3 = max_abs(ParamBlock::L3Weight);
        assert!(l3 <= 0.01 / 128f32.sqrt() && l3 > 0.0, "l3 max {l3}");
    }

    #[test]
    fn copy_from_slice_replaces_every_value() {
        let mut sut = PolicyWeights::initial(PAPER, 1).unwrap();
        let other = PolicyWeights::initial(PAPER, 2).unwrap();
        sut.copy_from_slice(other.params()).unwrap();
        assert_eq!(sut, other);
    }

    #[test]
    fn copy_from_slice_rejects_a_bad_payload_and_keeps_the_old_values() {
        let mut sut = PolicyWeights::initial(PAPER, 1).unwrap();
        let before = sut.clone();
        let mut bad = before.params().to_vec();
        bad[100] = f32::INFINITY;
        assert!(matches!(
            sut.copy_from_slice(&bad),
            Err(PolicyError::NonFinite { index: 100, .. })
        ));
        assert!(matches!(
            sut.copy_from_slice(&bad[..10]),
            Err(PolicyError::ParamCount { .. })
        ));
        assert_eq!(sut, before);
    }

    #[test]
    fn weights_header_describes_the_payload() {
        let sut = PolicyWeights::initial(PAPER, 1).unwrap();
        let header = sut.weights_header(7, 99);
        assert_eq!(header.version, 7);
        assert_eq!(header.t_send_ns, 99);
        assert_eq!(header.n_params, 17_550);
        assert_eq!(header.layout_hash, PAPER.layout_hash());
        assert_eq!(header.checksum, payload_checksum(sut.params()));
    }
}
