//! The header of a weights message; the payload is the policy's flat `[f32]` parameters.

use iceoryx2::prelude::*;

/// User header of a weights message.
///
/// The controller swaps the weights in only when `layout_hash` and `n_params` match its policy
/// layout, `checksum` matches the payload and every value is finite.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("soundtap::WeightsHeader.v1")]
pub struct WeightsHeader {
    /// Monotonic version of the weights, from 1 (0 is the controller's initial policy).
    pub version: u64,
    /// Hash of the policy layout the payload follows.
    pub layout_hash: u64,
    /// Learner-clock time of publication (ns, CLOCK_MONOTONIC).
    pub t_send_ns: u64,
    /// Number of f32 values in the payload.
    pub n_params: u32,
    /// CRC-32 of the payload's little-endian bytes.
    pub checksum: u32,
}
