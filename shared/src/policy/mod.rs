//! The actor the controller runs: its flat parameter layout, an allocation-free forward pass,
//! Gaussian sampling, the policy file and the checks on a weights message.
//!
//! - [`PolicyLayout`]: the network's shape and where each [`ParamBlock`] lives in the flat vector.
//! - [`PolicyWeights`]: a layout plus its flat `f32` parameters (finite, checked on construction).
//! - [`PolicyScratch`]: the buffers of one forward pass, sized once from the layout.
//! - [`PolicyFile`]: the deployable file (magic, version, layout, weights version, params, CRC-32).
//! - [`validate_weights`] and [`payload_checksum`]: what the controller checks before it accepts
//!   a weights message, and the checksum the learner puts in its [`crate::msg::WeightsHeader`].
//!
//! # The network
//! ```text
//! obs[obs_dim] ─▶ normalise ─▶ Linear(obs_dim, h0) ─▶ act ─▶ Linear(h0, h1) ─▶ act ─▶ Linear(h1, 1) ─▶ mean
//! action ~ Normal(mean, exp(log_std))          (log_std is one learned number, not a function of obs)
//! ```
//! `act` is [`Activation::Relu`] (the paper's code) or [`Activation::Tanh`] (CleanRL; computed
//! here by a rational approximation within 5e-7 of `tanh` that vectorises); `h0 = h1 = 128`
//! by default ([`HIDDEN_DEFAULT`], Table I). The normaliser follows CleanRL/SB3 `VecNormalize`:
//! `clamp((x - mean) / sqrt(var + OBS_NORM_EPS), -OBS_CLIP, OBS_CLIP)` with
//! [`OBS_NORM_EPS`] = 1e-8 and [`OBS_CLIP`] = 10. Its statistics travel with the weights.
//!
//! # Flat parameter order
//! One `f32` vector, blocks back to back in this order ([`ParamBlock::ALL`]); matrices are row-major
//! `[in][out]`, which is burn's `Linear` layout (`y = x·W + b`, weight shape `[d_input, d_output]`):
//!
//! | block | name | length | meaning |
//! |---|---|---|---|
//! | [`ParamBlock::ObsMean`] | `obs_mean` | `obs_dim` | running mean of each observation entry |
//! | [`ParamBlock::ObsVar`] | `obs_var` | `obs_dim` | running variance of each entry (≥ 0) |
//! | [`ParamBlock::L1Weight`] | `l1.weight` | `obs_dim × h0` | `W1[i][j]` at `i·h0 + j` |
//! | [`ParamBlock::L1Bias`] | `l1.bias` | `h0` | |
//! | [`ParamBlock::L2Weight`] | `l2.weight` | `h0 × h1` | `W2[i][j]` at `i·h1 + j` |
//! | [`ParamBlock::L2Bias`] | `l2.bias` | `h1` | |
//! | [`ParamBlock::L3Weight`] | `l3.weight` | `h1 × 1` | |
//! | [`ParamBlock::L3Bias`] | `l3.bias` | `1` | |
//! | [`ParamBlock::LogStd`] | `log_std` | `1` | natural log of the action's standard deviation |
//!
//! For `obs_dim = 6` and 128 × 128 that is 17,550 values: the burn actor's 17,538 parameters
//! ([`PolicyLayout::n_network_params`]) and the normaliser's 12 statistics.

mod error;
mod file;
mod forward;
mod gaussian;
mod layout;
mod message;
mod tanh;
mod weights;

pub use error::PolicyError;
pub use file::{POLICY_FILE_MAGIC, POLICY_FILE_VERSION, PolicyFile, PolicyFileError};
pub use forward::{PolicyScratch, normalise_obs};
pub use gaussian::{ActionMode, ActionSample, log_prob};
pub use layout::{
    Activation, HIDDEN_DEFAULT, HIDDEN_MAX, LAYOUT_HASH_VERSION, OBS_CLIP, OBS_DIM_MIN,
    OBS_NORM_EPS, ParamBlock, PolicyLayout,
};
pub use message::{WeightsRejection, payload_checksum, validate_weights};
pub use weights::{OUTPUT_INIT_GAIN, PolicyWeights};
