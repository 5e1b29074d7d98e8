//! soundtap's whole-system tests, compiled into one binary.

#[test]
fn unique_prefixes_differ_by_name() {
    assert_ne!(
        integration_tests::unique_prefix("a"),
        integration_tests::unique_prefix("b")
    );
}
