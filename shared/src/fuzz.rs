//! Inputs for the parsers' fuzz tests: arbitrary bytes, and a valid input damaged (bytes
//! overwritten, the tail cut or extended), so that a parser is driven past its first checks.
//! `cargo fuzz` needs a nightly toolchain; these run under proptest in every test run.

use proptest::prelude::*;

/// Cases per parser: at least 10,000.
pub const FUZZ_CASES: u32 = 10_000;

/// Arbitrary bytes (up to `max_len`) half the time, `valid` damaged the other half: up to eight
/// bytes overwritten, then cut to a random length or extended by arbitrary bytes.
pub fn bytes_near(valid: Vec<u8>, max_len: usize) -> impl Strategy<Value = Vec<u8>> {
    let len = valid.len().max(1);
    let damaged = (
        proptest::collection::vec((0..len, any::<u8>()), 0..8),
        0..=len,
        proptest::collection::vec(any::<u8>(), 0..64),
        any::<bool>(),
    )
        .prop_map(move |(writes, cut, tail, extend)| {
            let mut bytes = valid.clone();
            for (at, byte) in writes {
                if let Some(b) = bytes.get_mut(at) {
                    *b = byte;
                }
            }
            if extend {
                bytes.extend(tail);
            } else {
                bytes.truncate(cut);
            }
            bytes
        });
    prop_oneof![proptest::collection::vec(any::<u8>(), 0..max_len), damaged]
}

/// Runs `parse` on [`FUZZ_CASES`] inputs from `strategy`; a panic fails the test with the
/// smallest input proptest finds.
pub fn never_panics(strategy: impl Strategy<Value = Vec<u8>>, parse: impl Fn(&[u8])) {
    let mut runner = proptest::test_runner::TestRunner::new(ProptestConfig {
        cases: FUZZ_CASES,
        failure_persistence: None,
        ..ProptestConfig::default()
    });
    let result = runner.run(&strategy, |bytes| {
        parse(&bytes);
        Ok(())
    });
    if let Err(e) = result {
        panic!("{e}");
    }
}
