//! [`PolicyError`]: what can go wrong building weights or running the forward pass.

use thiserror::Error;

use super::ParamBlock;

/// A bad layout, parameter vector or observation. `Copy`, with no heap payload: the forward pass
/// runs on the controller's real-time path, where failing must not allocate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum PolicyError {
    /// The layout's observation length is outside the supported range.
    #[error("policy layout: obs_dim {obs_dim} is outside [{min}, {max}]")]
    ObsDimOutOfRange {
        /// The layout's `obs_dim`.
        obs_dim: usize,
        /// Smallest supported length.
        min: usize,
        /// Largest supported length (`msg::OBS_MAX`).
        max: usize,
    },
    /// A hidden layer is empty or wider than supported.
    #[error("policy layout: hidden widths {hidden:?} must each lie in [1, {max}]")]
    HiddenOutOfRange {
        /// The layout's hidden widths.
        hidden: [usize; 2],
        /// Widest supported layer.
        max: usize,
    },
    /// The parameter vector's length does not match the layout.
    #[error("policy weights: expected {expected} parameters for the layout, found {found}")]
    ParamCount {
        /// `PolicyLayout::n_params()`.
        expected: usize,
        /// Length given.
        found: usize,
    },
    /// A parameter is NaN or infinite.
    #[error("policy weights: non-finite value at index {index} (in {block})")]
    NonFinite {
        /// Flat index of the first bad value.
        index: usize,
        /// Block that holds it.
        block: ParamBlock,
    },
    /// A normaliser variance is negative (its square root would be NaN).
    #[error("policy weights: negative observation variance at index {index}")]
    NegativeVariance {
        /// Flat index of the first bad variance.
        index: usize,
    },
    /// The observation's length is not the layout's `obs_dim`.
    #[error("policy forward: expected an observation of {expected} values, got {found}")]
    ObsLength {
        /// The layout's `obs_dim`.
        expected: usize,
        /// Length given.
        found: usize,
    },
    /// An observation entry is NaN or infinite.
    #[error("policy forward: observation entry {index} is not finite")]
    NonFiniteObservation {
        /// Index of the first bad entry.
        index: usize,
    },
    /// The scratch space was sized for another layout.
    #[error("policy forward: scratch space was sized for another layout")]
    ScratchMismatch,
}
