//! Helpers for soundtap's whole-system tests: unique service prefixes, the built
//! `rt-controller` and `learner` binaries ([`controller_binary`], [`learner_binary`]), a
//! one-episode `train` run ([`train_one_episode`]), a learner's end of the services
//! ([`learner::TestLearner`]), a third party on a run's services that also lists their
//! iceoryx2 resources ([`observer::Observer`]), child processes and their exit checks
//! ([`child`]), two hosts on one machine for the link between them ([`hosts`]), and the Ability
//! Hand firmware [`emulator`] (also runnable as the
//! `hand-emulator` binary).

pub mod child;
pub mod emulator;
pub mod hosts;
pub mod learner;
pub mod observer;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

/// Writes `dir/policy-only.toml`, the default settings with the warm start off, and returns
/// its path: for tests of the transport and the logs, where the policy plays from the first
/// episode (with [`initial_policy_file`], since the controller plays no weights nobody gave it).
pub fn policy_only_config(dir: &Path) -> PathBuf {
    let path = dir.join("policy-only.toml");
    std::fs::write(&path, "[warm_start]\nenabled = false\n").expect("writing policy-only.toml");
    path
}

/// Writes `dir/real-time.toml` and returns its path: the settings of the tests that train at
/// real-time pace without lockstep, as on a hand: the default warm start with a quick clone, a
/// rollout of five 50-step episodes, a small network, a checkpoint after every update.
pub fn real_time_config(dir: &Path) -> PathBuf {
    let path = dir.join("real-time.toml");
    std::fs::write(
        &path,
        "[warm_start]\nbc_epochs = 30\n[ppo]\nn_steps = 250\nminibatch_size = 50\n\
         update_epochs = 2\nhidden = [32, 32]\ncheckpoint_every_updates = 1\n",
    )
    .expect("writing real-time.toml");
    path
}

/// `command` (the `rt-controller` binary, run here or on a host of [`hosts`]) set up to train
/// at real-time pace without lockstep, seed 2, on the services under `prefix`, with `config`'s
/// settings and `run_dir` for its logs: the training of [`real_time_config`]'s tests.
pub fn real_time_train(
    mut command: Command,
    prefix: &str,
    config: &Path,
    run_dir: &Path,
) -> Command {
    command
        .args([
            "train",
            "--pace",
            "real-time",
            "--seed",
            "2",
            "--prefix",
            prefix,
        ])
        .arg("--config")
        .arg(config)
        .arg("--run-dir")
        .arg(run_dir);
    command
}

/// `command` (the `learner` binary, run here or on a host of [`hosts`]) set up to serve the
/// services under `prefix` with `config`'s settings, its run in `run_dir`, on one rayon thread
/// (the machine's other core is the controller's).
pub fn serve(mut command: Command, prefix: &str, config: &Path, run_dir: &Path) -> Command {
    command
        .args(["serve", "--prefix", prefix, "--config"])
        .arg(config)
        .arg("--run-dir")
        .arg(run_dir)
        .env("RAYON_NUM_THREADS", "1");
    command
}

/// Writes `dir/initial-policy.bin`, untrained weights of the default settings' layout at
/// version 0, and returns its path: what `train --policy` plays from the first episode in the
/// tests of the transport and the logs.
pub fn initial_policy_file(dir: &Path) -> PathBuf {
    let path = dir.join("initial-policy.bin");
    let layout =
        rt_controller::training::setup::initial_layout(&shared::config::Settings::default());
    shared::policy::PolicyFile {
        weights_version: 0,
        weights: shared::policy::PolicyWeights::initial(layout, 1).expect("initial weights"),
        training_rig_seed: None,
        provenance: None,
        trained_on: None,
    }
    .save(&path)
    .expect("writing initial-policy.bin");
    path
}

/// Runs `rt-controller train --config CONFIG --run-dir RUN_DIR --episodes 1` with `extra` to
/// its end: one episode, for the tests of what `train` makes of its files and flags.
pub fn train_one_episode(config: &Path, run_dir: &Path, extra: &[&str]) -> Output {
    Command::new(controller_binary())
        .arg("train")
        .arg("--config")
        .arg(config)
        .arg("--run-dir")
        .arg(run_dir)
        .args(["--episodes", "1"])
        .args(extra)
        .output()
        .expect("running rt-controller train")
}

/// A service prefix no other test process uses: `test-<pid>-<name>`.
pub fn unique_prefix(name: &str) -> String {
    format!("test-{}-{name}", std::process::id())
}

/// The `rt-controller` binary of the profile these tests were built with (see [`learner_binary`]
/// for how it is built).
pub fn controller_binary() -> &'static Path {
    static BINARY: OnceLock<PathBuf> = OnceLock::new();
    BINARY.get_or_init(|| build_binary("rt-controller", &["rt-controller/conformance"]))
}

/// The `learner` binary of the profile these tests were built with.
///
/// Cargo builds the binaries of the package under test only, so on the first call this (like
/// [`controller_binary`]) runs `cargo build -p learner --bin learner` (same profile, same target
/// directory) and returns `<target>/<profile>/learner`. A build that is up to date takes a
/// moment; a failing one panics with cargo's output.
pub fn learner_binary() -> &'static Path {
    static BINARY: OnceLock<PathBuf> = OnceLock::new();
    BINARY.get_or_init(|| build_binary("learner", &[]))
}

/// Builds the binary `package` of this workspace with `features` (those this package enables,
/// so that the shared libraries are not rebuilt with other features) in the profile and target
/// directory of the running test binary; returns its path.
fn build_binary(package: &str, features: &[&str]) -> PathBuf {
    let exe = std::env::current_exe().expect("the test binary's path");
    // <target>/<profile>/deps/<test binary>
    let profile_dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("the test binary lies in <target>/<profile>/deps");
    let target_dir = profile_dir.parent().expect("the target directory");
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("../Cargo.toml");
    let mut build = Command::new(env!("CARGO"));
    // The variables cargo set for this test process (CARGO_PKG_NAME, CARGO_MANIFEST_DIR, ...)
    // would reach the build scripts that read them (ring's) and rebuild them, and all that
    // depends on them, at every switch between this build and the workspace's.
    for (name, _) in std::env::vars_os() {
        let name = name.to_string_lossy();
        let set_by_cargo = [
            "CARGO_PKG_",
            "CARGO_MANIFEST_",
            "CARGO_CRATE_",
            "CARGO_BIN_",
        ]
        .iter()
        .any(|prefix| name.starts_with(prefix))
            || name == "CARGO_PRIMARY_PACKAGE"
            || name == "CARGO_TARGET_TMPDIR";
        if set_by_cargo {
            build.env_remove(name.as_ref());
        }
    }
    build.args(["build", "-p", package, "--bin", package]);
    if !features.is_empty() {
        build.arg("--features").arg(features.join(","));
    }
    build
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
        "building {package} failed:\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    profile_dir.join(package)
}
