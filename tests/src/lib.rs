//! Helpers for soundtap's whole-system tests: unique service prefixes, the built
//! `rt-controller` binary ([`controller_binary`]), a learner's end of the services
//! ([`learner::TestLearner`]), child processes ([`child`]), and the Ability Hand firmware
//! [`emulator`] (also runnable as the `hand-emulator` binary).

pub mod child;
pub mod emulator;
pub mod learner;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// A service prefix no other test process uses: `test-<pid>-<name>`.
pub fn unique_prefix(name: &str) -> String {
    format!("test-{}-{name}", std::process::id())
}

/// The `rt-controller` binary of the profile these tests were built with.
///
/// Cargo builds the binaries of the package under test only, so on the first call this runs
/// `cargo build -p rt-controller --bin rt-controller` (same profile, same target directory, the
/// features this package enables) and returns `<target>/<profile>/rt-controller`. A build that
/// is up to date takes a moment; a failing one panics with cargo's output.
pub fn controller_binary() -> &'static Path {
    static BINARY: OnceLock<PathBuf> = OnceLock::new();
    BINARY.get_or_init(|| {
        let exe = std::env::current_exe().expect("the test binary's path");
        // <target>/<profile>/deps/<test binary>
        let profile_dir = exe
            .parent()
            .and_then(Path::parent)
            .expect("the test binary lies in <target>/<profile>/deps");
        let target_dir = profile_dir.parent().expect("the target directory");
        let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("../Cargo.toml");
        let mut build = Command::new(env!("CARGO"));
        build
            .args(["build", "-p", "rt-controller", "--bin", "rt-controller"])
            .args(["--features", "rt-controller/conformance"])
            .arg("--manifest-path")
            .arg(&manifest)
            .arg("--target-dir")
            .arg(target_dir);
        if profile_dir
            .file_name()
            .is_some_and(|name| name == "release")
        {
            build.arg("--release");
        }
        let output = build.output().expect("running cargo");
        assert!(
            output.status.success(),
            "building rt-controller failed:\n{}",
            String::from_utf8_lossy(&output.stderr)
        );
        profile_dir.join("rt-controller")
    })
}
