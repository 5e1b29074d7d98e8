//! How a soundtap test that cannot run on this machine says so: [`skip`] (used by the tests of
//! every crate; no dependency).
//!
//! Some tests need what only some machines have: the golden and reference clips of
//! `../shared` beside the clone, or ALSA's configuration. Elsewhere they skip, and a skipped
//! test still reports `ok`, so the skip must be seen and must never happen in CI:
//!
//! | Where | `CI` | [`skip`] |
//! |---|---|---|
//! | a developer's machine | unset, or anything but `true`/`1` | writes `SKIPPED <test>: <reason>` to stderr and returns; the test returns and passes |
//! | CI | `true` or `1` | panics with the same message; the test fails |
//!
//! CI always has what these tests need (`../shared` beside its clone; the ALSA `file` plugin
//! needs no sound card), so a skip there is a defect, not a missing device. `CI` is the
//! variable CI services set; `.ci/run` sets it too.
//!
//! The message goes straight to the process's stderr handle: the test harness captures
//! `println!` and `eprintln!` of passing tests and never shows them.

use std::fmt::Display;
use std::io::Write;

/// The environment variable that marks a CI run.
pub const CI_VAR: &str = "CI";

/// What a skip becomes.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Verdict {
    /// Report the message and let the test pass.
    Skip(String),
    /// Fail the test with the message.
    Fail(String),
}

/// True when the value of [`CI_VAR`] marks a CI run.
fn is_ci(value: Option<&str>) -> bool {
    value.is_some_and(|v| v.eq_ignore_ascii_case("true") || v == "1")
}

fn verdict(ci: Option<&str>, test: &str, reason: &str) -> Verdict {
    if is_ci(ci) {
        Verdict::Fail(format!(
            "{test} cannot run here, and under {CI_VAR}=true a skip is a failure: {reason}"
        ))
    } else {
        Verdict::Skip(format!("SKIPPED {test}: {reason}"))
    }
}

/// Reports that the calling test cannot run on this machine because of `reason`; the caller
/// returns right after.
///
/// Outside CI this writes `SKIPPED <test>: <reason>` to stderr, past the harness's capture.
/// Under `CI=true` (or `CI=1`) it panics instead, failing the test. `<test>` is the name of the
/// test's thread, which the harness names after the test.
pub fn skip(reason: impl Display) {
    let ci = std::env::var(CI_VAR).ok();
    let thread = std::thread::current();
    let test = thread.name().unwrap_or("a test");
    match verdict(ci.as_deref(), test, &reason.to_string()) {
        Verdict::Skip(message) => {
            // Nothing better to do when stderr itself is gone.
            let _ = writeln!(std::io::stderr(), "{message}");
        }
        Verdict::Fail(message) => panic!("{message}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outside_ci_a_skip_is_reported_and_the_test_passes() {
        for ci in [None, Some(""), Some("false"), Some("0")] {
            assert_eq!(
                verdict(ci, "t", "no data"),
                Verdict::Skip("SKIPPED t: no data".to_owned()),
                "CI={ci:?}"
            );
        }
    }

    #[test]
    fn under_ci_a_skip_is_a_failure_naming_the_test_and_the_reason() {
        for ci in ["true", "TRUE", "1"] {
            let Verdict::Fail(message) = verdict(Some(ci), "t", "no data") else {
                panic!("CI={ci} must fail");
            };
            assert!(message.starts_with("t cannot run here"), "{message}");
            assert!(message.ends_with("no data"), "{message}");
        }
    }
}
