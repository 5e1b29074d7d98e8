//! [`PolicyLayout`]: the actor's shape, the offset of each [`ParamBlock`] in the flat vector and
//! the layout hash that a weights message must carry.

use std::fmt;
use std::ops::Range;

use serde::{Deserialize, Serialize};

use super::PolicyError;
use crate::fnv::fnv1a_64;
use crate::msg::OBS_MAX;

/// Hidden layer widths of Table I (2 × 128).
pub const HIDDEN_DEFAULT: [usize; 2] = [128, 128];
/// Smallest observation: the paper's 6 numbers.
pub const OBS_DIM_MIN: usize = 6;
/// Widest hidden layer a layout may have (keeps the parameter count and the file small).
pub const HIDDEN_MAX: usize = 1024;
/// Added to the running variance before its square root (CleanRL/SB3 `VecNormalize` epsilon).
pub const OBS_NORM_EPS: f32 = 1e-8;
/// Normalised observations are clamped to `[-OBS_CLIP, OBS_CLIP]` (SB3 `clip_obs`).
pub const OBS_CLIP: f32 = 10.0;
/// Version of the canonical description hashed by [`PolicyLayout::layout_hash`]; bumped whenever
/// the parameter order or the forward pass's meaning changes.
pub const LAYOUT_HASH_VERSION: u32 = 1;

/// Domain tag that opens the hashed description.
const HASH_DOMAIN: &[u8] = b"soundtap.policy.layout";

/// The hidden layers' non-linearity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// `tanh(x)` (CleanRL's choice).
    Tanh,
    /// `max(x, 0)` (the paper's code).
    Relu,
}

impl Activation {
    /// The activation of one value.
    #[inline]
    pub fn apply(self, x: f32) -> f32 {
        match self {
            Self::Tanh => super::tanh::tanh(x),
            Self::Relu => x.max(0.0),
        }
    }

    /// Byte that stands for the activation in the hashed description.
    fn tag(self) -> u8 {
        match self {
            Self::Tanh => 1,
            Self::Relu => 2,
        }
    }

    /// Lower-case name, as written in config files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Tanh => "tanh",
            Self::Relu => "relu",
        }
    }
}

/// One block of the flat parameter vector (see the table in [`crate::policy`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ParamBlock {
    /// Observation normaliser mean, `[obs_dim]`.
    ObsMean,
    /// Observation normaliser variance, `[obs_dim]`.
    ObsVar,
    /// First layer weight, `[obs_dim][h0]`.
    L1Weight,
    /// First layer bias, `[h0]`.
    L1Bias,
    /// Second layer weight, `[h0][h1]`.
    L2Weight,
    /// Second layer bias, `[h1]`.
    L2Bias,
    /// Output layer weight, `[h1][1]`.
    L3Weight,
    /// Output layer bias, `[1]`.
    L3Bias,
    /// State-independent log standard deviation of the action, `[1]`.
    LogStd,
}

impl ParamBlock {
    /// Every block, in flat-vector order.
    pub const ALL: [Self; 9] = [
        Self::ObsMean,
        Self::ObsVar,
        Self::L1Weight,
        Self::L1Bias,
        Self::L2Weight,
        Self::L2Bias,
        Self::L3Weight,
        Self::L3Bias,
        Self::LogStd,
    ];

    /// The block's name, as in the layout table (`l1.weight`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Self::ObsMean => "obs_mean",
            Self::ObsVar => "obs_var",
            Self::L1Weight => "l1.weight",
            Self::L1Bias => "l1.bias",
            Self::L2Weight => "l2.weight",
            Self::L2Bias => "l2.bias",
            Self::L3Weight => "l3.weight",
            Self::L3Bias => "l3.bias",
            Self::LogStd => "log_std",
        }
    }
}

impl fmt::Display for ParamBlock {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The actor's shape: `obs_dim -> hidden[0] -> hidden[1] -> 1` with `activation` between layers.
///
/// The fields are public so a layout can be written as a literal; [`PolicyLayout::validate`]
/// (called by every [`super::PolicyWeights`] constructor) checks the ranges.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct PolicyLayout {
    /// Length of the observation, in `[OBS_DIM_MIN, msg::OBS_MAX]`.
    pub obs_dim: usize,
    /// Widths of the two hidden layers, each in `[1, HIDDEN_MAX]`.
    pub hidden: [usize; 2],
    /// Non-linearity after each hidden layer.
    pub activation: Activation,
}

impl PolicyLayout {
    /// A layout with Table I's hidden layers (2 × 128).
    pub const fn new(obs_dim: usize, activation: Activation) -> Self {
        Self {
            obs_dim,
            hidden: HIDDEN_DEFAULT,
            activation,
        }
    }

    /// Checks that the observation length and the hidden widths lie in their ranges.
    pub fn validate(&self) -> Result<(), PolicyError> {
        if !(OBS_DIM_MIN..=OBS_MAX).contains(&self.obs_dim) {
            return Err(PolicyError::ObsDimOutOfRange {
                obs_dim: self.obs_dim,
                min: OBS_DIM_MIN,
                max: OBS_MAX,
            });
        }
        if self.hidden.iter().any(|h| !(1..=HIDDEN_MAX).contains(h)) {
            return Err(PolicyError::HiddenOutOfRange {
                hidden: self.hidden,
                max: HIDDEN_MAX,
            });
        }
        Ok(())
    }

    /// Number of values in `block`.
    pub fn block_len(&self, block: ParamBlock) -> usize {
        let [h0, h1] = self.hidden;
        match block {
            ParamBlock::ObsMean | ParamBlock::ObsVar => self.obs_dim,
            ParamBlock::L1Weight => self.obs_dim.saturating_mul(h0),
            ParamBlock::L1Bias => h0,
            ParamBlock::L2Weight => h0.saturating_mul(h1),
            ParamBlock::L2Bias | ParamBlock::L3Weight => h1,
            ParamBlock::L3Bias | ParamBlock::LogStd => 1,
        }
    }

    /// Where `block` lies in the flat vector.
    pub fn range(&self, block: ParamBlock) -> Range<usize> {
        let start = ParamBlock::ALL
            .iter()
            .take_while(|b| **b != block)
            .fold(0usize, |acc, b| acc.saturating_add(self.block_len(*b)));
        start..start.saturating_add(self.block_len(block))
    }

    /// The block that holds flat index `index`, if any.
    pub fn block_of(&self, index: usize) -> Option<ParamBlock> {
        ParamBlock::ALL
            .into_iter()
            .find(|b| self.range(*b).contains(&index))
    }

    /// Length of the flat vector: the network's parameters plus the normaliser's statistics
    /// (17,550 for `obs_dim = 6` and 2 × 128). A weights message carries this many floats.
    pub fn n_params(&self) -> usize {
        ParamBlock::ALL
            .iter()
            .fold(0usize, |acc, b| acc.saturating_add(self.block_len(*b)))
    }

    /// Trainable parameters only, without the normaliser's `2 · obs_dim` statistics
    /// (17,538 for `obs_dim = 6` and 2 × 128: the burn actor's size).
    pub fn n_network_params(&self) -> usize {
        self.n_params()
            .saturating_sub(self.obs_dim.saturating_mul(2))
    }

    /// A 64-bit hash that identifies the layout, stable across runs, machines and builds.
    ///
    /// FNV-1a (64-bit) over this canonical byte description, integers little-endian:
    /// the ASCII tag `soundtap.policy.layout`, [`LAYOUT_HASH_VERSION`] (u32), `obs_dim`,
    /// `hidden[0]`, `hidden[1]` (u64 each), the activation (u8: tanh 1, relu 2), then the bit
    /// patterns of [`OBS_NORM_EPS`] and [`OBS_CLIP`] (u32 each), since they change what the
    /// weights mean.
    pub fn layout_hash(&self) -> u64 {
        let [h0, h1] = self.hidden;
        let parts: [&[u8]; 8] = [
            HASH_DOMAIN,
            &LAYOUT_HASH_VERSION.to_le_bytes(),
            &(self.obs_dim as u64).to_le_bytes(),
            &(h0 as u64).to_le_bytes(),
            &(h1 as u64).to_le_bytes(),
            &[self.activation.tag()],
            &OBS_NORM_EPS.to_bits().to_le_bytes(),
            &OBS_CLIP.to_bits().to_le_bytes(),
        ];
        fnv1a_64(&parts)
    }
}

impl fmt::Display for PolicyLayout {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let [h0, h1] = self.hidden;
        write!(
            f,
            "obs {} -> {h0} -> {h1} -> 1 ({})",
            self.obs_dim,
            self.activation.name()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PAPER: PolicyLayout = PolicyLayout::new(6, Activation::Relu);

    #[test]
    fn paper_actor_has_17538_network_parameters_and_12_statistics() {
        assert_eq!(PAPER.n_network_params(), 17_538);
        assert_eq!(PAPER.n_params(), 17_550);
    }

    #[test]
    fn blocks_tile_the_flat_vector_in_table_order() {
        let mut next = 0;
        for block in ParamBlock::ALL {
            let range = PAPER.range(block);
            assert_eq!(range.start, next, "{block} starts where the previous ended");
            next = range.end;
        }
        assert_eq!(next, PAPER.n_params());
        assert_eq!(PAPER.range(ParamBlock::L1Weight), 12..12 + 6 * 128);
        assert_eq!(PAPER.range(ParamBlock::LogStd), 17_549..17_550);
    }

    #[test]
    fn block_of_finds_the_block_of_an_index() {
        assert_eq!(PAPER.block_of(0), Some(ParamBlock::ObsMean));
        assert_eq!(PAPER.block_of(6), Some(ParamBlock::ObsVar));
        assert_eq!(PAPER.block_of(12), Some(ParamBlock::L1Weight));
        assert_eq!(PAPER.block_of(17_549), Some(ParamBlock::LogStd));
        assert_eq!(PAPER.block_of(17_550), None);
    }

    #[test]
    fn layout_hash_is_pinned() {
        // The value is part of the wire format (checked against an independent FNV-1a of the
        // documented description): a change here breaks every deployed controller.
        assert_eq!(PAPER.layout_hash(), 0x89d5_bfdf_7aba_536d);
    }

    #[test]
    fn layout_hash_changes_with_every_field() {
        let base = PAPER.layout_hash();
        let others = [
            PolicyLayout {
                obs_dim: 7,
                ..PAPER
            },
            PolicyLayout {
                hidden: [128, 64],
                ..PAPER
            },
            PolicyLayout {
                hidden: [64, 128],
                ..PAPER
            },
            PolicyLayout {
                activation: Activation::Tanh,
                ..PAPER
            },
        ];
        for other in others {
            assert_ne!(other.layout_hash(), base, "{other}");
        }
    }

    #[test]
    fn validate_accepts_the_paper_layout() {
        assert_eq!(PAPER.validate(), Ok(()));
    }

    #[test]
    fn validate_rejects_a_too_short_observation() {
        let sut = PolicyLayout {
            obs_dim: 5,
            ..PAPER
        };
        assert!(matches!(
            sut.validate(),
            Err(PolicyError::ObsDimOutOfRange { obs_dim: 5, .. })
        ));
    }

    #[test]
    fn validate_rejects_an_observation_longer_than_a_transition_holds() {
        let sut = PolicyLayout {
            obs_dim: OBS_MAX + 1,
            ..PAPER
        };
        assert!(matches!(
            sut.validate(),
            Err(PolicyError::ObsDimOutOfRange { .. })
        ));
    }

    #[test]
    fn validate_rejects_an_empty_or_huge_hidden_layer() {
        for hidden in [[0, 128], [128, HIDDEN_MAX + 1]] {
            let sut = PolicyLayout { hidden, ..PAPER };
            assert!(matches!(
                sut.validate(),
                Err(PolicyError::HiddenOutOfRange { .. })
            ));
        }
    }

    #[test]
    fn layout_displays_its_shape() {
        assert_eq!(PAPER.to_string(), "obs 6 -> 128 -> 128 -> 1 (relu)");
    }
}
