//! The simulator's master clock: integer audio samples at [`SAMPLE_RATE_HZ`], the joint stepped
//! every [`SUBSTEP_SAMPLES`] samples, and conversions to controller-clock nanoseconds.
//!
//! Sample `n` (counted from the world's origin) is captured at `floor(n * 1e9 / fs)` ns after
//! the origin; [`sample_at_or_after_ns`] inverts that exactly.

/// Audio sample rate (Hz).
pub const SAMPLE_RATE_HZ: u32 = 44_100;
/// Audio samples per joint substep (the joint runs at 4.41 kHz).
pub const SUBSTEP_SAMPLES: usize = 10;
/// Sample rate as a float (Hz).
pub(crate) const FS: f64 = SAMPLE_RATE_HZ as f64;
/// Joint substep length (s).
pub(crate) const SUBSTEP_S: f64 = SUBSTEP_SAMPLES as f64 / FS;

const NS_PER_S: u128 = 1_000_000_000;

/// Capture time of sample `n` after the origin (ns).
pub fn sample_offset_ns(n: u64) -> u64 {
    u64::try_from(u128::from(n) * NS_PER_S / u128::from(SAMPLE_RATE_HZ)).unwrap_or(u64::MAX)
}

/// The first sample whose capture time is at or after `dt_ns` past the origin.
pub fn sample_at_or_after_ns(dt_ns: u64) -> u64 {
    let scaled = u128::from(dt_ns) * u128::from(SAMPLE_RATE_HZ);
    u64::try_from(scaled.div_ceil(NS_PER_S)).unwrap_or(u64::MAX)
}

/// The number of whole substeps that end at or before `dt_ns` past the origin.
pub(crate) fn substeps_until_ns(dt_ns: u64) -> u64 {
    let samples = u128::from(dt_ns) * u128::from(SAMPLE_RATE_HZ) / NS_PER_S;
    u64::try_from(samples / SUBSTEP_SAMPLES as u128).unwrap_or(u64::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sample_index_round_trips_through_its_capture_time() {
        for n in [0u64, 1, 9, 44_099, 44_100, 1_234_567, 10_000_000_000] {
            assert_eq!(sample_at_or_after_ns(sample_offset_ns(n)), n);
        }
    }

    #[test]
    fn one_second_holds_four_thousand_four_hundred_ten_substeps() {
        assert_eq!(substeps_until_ns(1_000_000_000), 4_410);
        assert_eq!(substeps_until_ns(226_000), 0);
        assert_eq!(substeps_until_ns(226_758), 1);
    }
}
