//! The checks on a weights message: [`payload_checksum`] (the learner writes it into the
//! [`WeightsHeader`], the controller recomputes it) and [`validate_weights`].

use thiserror::Error;

use super::PolicyLayout;
use super::weights::{ValueFault, first_value_fault};
use crate::msg::WeightsHeader;

/// Floats converted to bytes per checksum update (a 1 KiB stack buffer).
const CHUNK_FLOATS: usize = 256;

/// CRC-32 (IEEE, as `crc32fast`) of the parameters' little-endian bytes, on any host byte order.
/// Allocates nothing.
pub fn payload_checksum(params: &[f32]) -> u32 {
    let mut hasher = crc32fast::Hasher::new();
    let mut bytes = [0u8; CHUNK_FLOATS * 4];
    for chunk in params.chunks(CHUNK_FLOATS) {
        for (dst, value) in bytes.chunks_exact_mut(4).zip(chunk) {
            dst.copy_from_slice(&value.to_le_bytes());
        }
        hasher.update(bytes.get(..chunk.len() * 4).unwrap_or_default());
    }
    hasher.finalize()
}

/// Why the controller refused a weights message; it keeps the policy it has. `Copy`, no heap.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum WeightsRejection {
    /// The header's layout hash is not the controller's layout's.
    #[error("weights rejected: layout hash {found:#018x}, expected {expected:#018x}")]
    LayoutHashMismatch {
        /// Hash of the controller's layout.
        expected: u64,
        /// Hash in the header.
        found: u64,
    },
    /// The header's parameter count or the payload's length is not the layout's.
    #[error(
        "weights rejected: layout needs {expected} parameters, header says {header}, payload has {payload}"
    )]
    ParamCountMismatch {
        /// `PolicyLayout::n_params()`.
        expected: usize,
        /// `WeightsHeader::n_params`.
        header: u32,
        /// Length of the payload slice.
        payload: usize,
    },
    /// The payload's CRC-32 is not the header's.
    #[error("weights rejected: payload checksum {computed:#010x}, header says {header:#010x}")]
    ChecksumMismatch {
        /// `WeightsHeader::checksum`.
        header: u32,
        /// CRC-32 of the payload received.
        computed: u32,
    },
    /// A parameter is NaN or infinite.
    #[error("weights rejected: non-finite value at index {index}")]
    NonFinite {
        /// Flat index of the first bad value.
        index: usize,
    },
    /// A normaliser variance is negative.
    #[error("weights rejected: negative observation variance at index {index}")]
    NegativeVariance {
        /// Flat index of the first bad variance.
        index: usize,
    },
}

/// Checks a received weights message against the controller's layout, in this order: layout
/// hash, parameter count (header and payload), checksum, then every value (finite, variances
/// non-negative). Allocates nothing, so the controller may call it on any thread.
pub fn validate_weights(
    header: &WeightsHeader,
    payload: &[f32],
    expected: &PolicyLayout,
) -> Result<(), WeightsRejection> {
    let expected_hash = expected.layout_hash();
    if header.layout_hash != expected_hash {
        return Err(WeightsRejection::LayoutHashMismatch {
            expected: expected_hash,
            found: header.layout_hash,
        });
    }
    let n_params = expected.n_params();
    if header.n_params as usize != n_params || payload.len() != n_params {
        return Err(WeightsRejection::ParamCountMismatch {
            expected: n_params,
            header: header.n_params,
            payload: payload.len(),
        });
    }
    let computed = payload_checksum(payload);
    if computed != header.checksum {
        return Err(WeightsRejection::ChecksumMismatch {
            header: header.checksum,
            computed,
        });
    }
    match first_value_fault(expected, payload) {
        None => Ok(()),
        Some(ValueFault::NonFinite(index)) => Err(WeightsRejection::NonFinite { index }),
        Some(ValueFault::NegativeVariance(index)) => {
            Err(WeightsRejection::NegativeVariance { index })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::{Activation, PolicyWeights};

    const PAPER: PolicyLayout = PolicyLayout::new(6, Activation::Relu);

    fn message() -> (WeightsHeader, Vec<f32>) {
        let weights = PolicyWeights::initial(PAPER, 11).unwrap();
        (weights.weights_header(1, 0), weights.into_params())
    }

    #[test]
    fn payload_checksum_is_the_crc32_of_the_little_endian_bytes() {
        // Reference: crc32 of the bytes 00 00 80 3f 00 00 00 c0 (1.0, -2.0 little-endian).
        let bytes = [0x00, 0x00, 0x80, 0x3f, 0x00, 0x00, 0x00, 0xc0];
        assert_eq!(payload_checksum(&[1.0, -2.0]), crc32fast::hash(&bytes));
    }

    #[test]
    fn payload_checksum_covers_lengths_that_are_not_a_chunk_multiple() {
        let params: Vec<f32> = (0..(CHUNK_FLOATS * 2 + 3))
            .map(|i| i as f32 * 0.5)
            .collect();
        let bytes: Vec<u8> = params.iter().flat_map(|v| v.to_le_bytes()).collect();
        assert_eq!(payload_checksum(&params), crc32fast::hash(&bytes));
        assert_eq!(payload_checksum(&[]), crc32fast::hash(&[]));
    }

    #[test]
    fn a_well_formed_message_is_accepted() {
        let (header, payload) = message();
        assert_eq!(validate_weights(&header, &payload, &PAPER), Ok(()));
    }

    #[test]
    fn a_message_for_another_layout_is_rejected() {
        let (header, payload) = message();
        let tanh = PolicyLayout::new(6, Activation::Tanh);
        assert!(matches!(
            validate_weights(&header, &payload, &tanh),
            Err(WeightsRejection::LayoutHashMismatch { .. })
        ));
    }

    #[test]
    fn a_header_with_the_wrong_count_is_rejected() {
        let (mut header, payload) = message();
        header.n_params -= 1;
        assert_eq!(
            validate_weights(&header, &payload, &PAPER),
            Err(WeightsRejection::ParamCountMismatch {
                expected: 17_550,
                header: 17_549,
                payload: 17_550
            })
        );
    }

    #[test]
    fn a_short_payload_is_rejected() {
        let (header, payload) = message();
        assert!(matches!(
            validate_weights(&header, &payload[..100], &PAPER),
            Err(WeightsRejection::ParamCountMismatch { payload: 100, .. })
        ));
    }

    #[test]
    fn a_payload_changed_in_transit_is_rejected() {
        let (header, mut payload) = message();
        payload[500] += 1.0;
        assert!(matches!(
            validate_weights(&header, &payload, &PAPER),
            Err(WeightsRejection::ChecksumMismatch { .. })
        ));
    }

    #[test]
    fn a_non_finite_value_is_rejected_even_with_a_matching_checksum() {
        let (mut header, mut payload) = message();
        payload[42] = f32::NAN;
        header.checksum = payload_checksum(&payload);
        assert_eq!(
            validate_weights(&header, &payload, &PAPER),
            Err(WeightsRejection::NonFinite { index: 42 })
        );
    }

    #[test]
    fn a_negative_variance_is_rejected() {
        let (mut header, mut payload) = message();
        payload[8] = -0.5;
        header.checksum = payload_checksum(&payload);
        assert_eq!(
            validate_weights(&header, &payload, &PAPER),
            Err(WeightsRejection::NegativeVariance { index: 8 })
        );
    }
}
