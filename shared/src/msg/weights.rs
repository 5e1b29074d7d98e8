//! The header of a weights message; the payload is the policy's flat `[f32]` parameters.

use iceoryx2::prelude::*;
use serde::{Deserialize, Serialize};

/// Where a learner's weights come from ([`WeightsHeader::origin`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u32)]
pub enum WeightsOrigin {
    /// Untrained initial weights (random, from a seed).
    Initial = 0,
    /// Weights a PPO update trained, or a checkpoint of trained weights. The default.
    #[default]
    Update = 1,
    /// The clone of the warm start's demonstrations.
    Clone = 2,
}

impl WeightsOrigin {
    /// The origin a header's `origin` field names; an unknown code reads as `Initial`, which
    /// a controller never mistakes for trained weights.
    pub fn from_code(code: u32) -> Self {
        match code {
            1 => Self::Update,
            2 => Self::Clone,
            _ => Self::Initial,
        }
    }

    /// True for weights the learner trained (a clone or an update).
    pub fn is_trained(self) -> bool {
        self != Self::Initial
    }
}

/// User header of a weights message.
///
/// The controller swaps the weights in only when `layout_hash` and `n_params` match its policy
/// layout, `checksum` matches the payload and every value is finite.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend, Serialize, Deserialize)]
#[type_name("soundtap::WeightsHeader.v2")]
pub struct WeightsHeader {
    /// Monotonic version of the weights, from 1 (0 is a policy the controller started with).
    pub version: u64,
    /// Hash of the policy layout the payload follows.
    pub layout_hash: u64,
    /// Learner-clock time of publication (ns, CLOCK_MONOTONIC).
    pub t_send_ns: u64,
    /// Number of f32 values in the payload.
    pub n_params: u32,
    /// CRC-32 of the payload's little-endian bytes.
    pub checksum: u32,
    /// [`WeightsOrigin`] as u32: initial weights, an update or a clone.
    pub origin: u32,
    /// Explicit padding so the layout has no hidden bytes (not serialised).
    #[serde(skip)]
    pub pad: u32,
}

impl WeightsHeader {
    /// Where the weights come from.
    pub fn weights_origin(&self) -> WeightsOrigin {
        WeightsOrigin::from_code(self.origin)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn origins_round_trip_and_unknown_codes_read_as_initial() {
        for origin in [
            WeightsOrigin::Initial,
            WeightsOrigin::Update,
            WeightsOrigin::Clone,
        ] {
            assert_eq!(WeightsOrigin::from_code(origin as u32), origin);
        }
        assert_eq!(WeightsOrigin::from_code(7), WeightsOrigin::Initial);
    }
}
