//! soundtap's whole-system tests, compiled into one binary.

mod commands;
mod cpal_capture;
mod hand_conformance;
mod hand_faults;
mod link;
mod no_alloc;
mod train_e2e;
mod train_free;
mod train_from_scratch;
mod train_ipc;
mod train_offline;
mod train_policy_file;
mod train_serial;

#[test]
fn unique_prefixes_differ_by_name() {
    assert_ne!(
        integration_tests::unique_prefix("a"),
        integration_tests::unique_prefix("b")
    );
}
