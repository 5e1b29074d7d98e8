//! Helpers for soundtap's whole-system tests: unique service prefixes, built binaries, temp dirs,
//! and the Ability Hand firmware [`emulator`] (also runnable as the `hand-emulator` binary).

pub mod emulator;

/// A service prefix no other test process uses: `test-<pid>-<name>`.
pub fn unique_prefix(name: &str) -> String {
    format!("test-{}-{name}", std::process::id())
}
