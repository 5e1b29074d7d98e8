//! The `learner` command line refuses bad input with a clear message and a non-zero exit, before
//! it opens any service or touches a run directory.

use std::path::Path;
use std::process::{Command, Output};

use learner::checkpoint;
use learner::rollout::Rollout;
use learner::synthetic::TargetTask;
use learner::trainer::Trainer;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use shared::config::ppo::PpoSettings;

fn serve(run_dir: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_learner"))
        .args(["serve", "--run-dir"])
        .arg(run_dir)
        .args(["--prefix", &format!("test-{}-cli", std::process::id())])
        .args(extra)
        .output()
        .unwrap()
}

fn offline(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_learner"))
        .arg("offline")
        .args(args)
        .output()
        .unwrap()
}

fn stderr_of(output: &Output) -> String {
    assert!(!output.status.success(), "expected a failure");
    String::from_utf8_lossy(&output.stderr).into_owned()
}

#[test]
fn an_unknown_settings_key_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("bad.toml");
    std::fs::write(&config, "[ppo]\nlearning_rat = 0.1\n").unwrap();
    let err = stderr_of(&serve(
        &dir.path().join("run"),
        &["--config", config.to_str().unwrap()],
    ));
    assert!(err.contains("learning_rat"), "{err}");
}

#[test]
fn an_out_of_range_setting_is_named_with_its_range() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("bad.toml");
    std::fs::write(&config, "[ppo]\ngamma = 1.5\n").unwrap();
    let err = stderr_of(&serve(
        &dir.path().join("run"),
        &["--config", config.to_str().unwrap()],
    ));
    assert!(err.contains("`ppo.gamma` = 1.5 is out of range"), "{err}");
}

#[test]
fn a_missing_settings_file_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let err = stderr_of(&serve(
        &dir.path().join("run"),
        &["--config", "/nonexistent/x.toml"],
    ));
    assert!(
        err.contains("cannot read settings file `/nonexistent/x.toml`"),
        "{err}"
    );
}

#[test]
fn resuming_from_a_directory_without_checkpoint_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let err = stderr_of(&serve(
        &dir.path().join("run"),
        &["--resume", dir.path().to_str().unwrap()],
    ));
    assert!(err.contains("no checkpoint found"), "{err}");
}

#[test]
fn resuming_with_other_settings_names_the_first_difference() {
    let dir = tempfile::tempdir().unwrap();
    let settings = PpoSettings {
        n_steps: 100,
        minibatch_size: 50,
        update_epochs: 1,
        hidden: [16, 16],
        ..PpoSettings::default()
    };
    let mut trainer = Trainer::new(&settings, 6);
    let task = TargetTask {
        target: 0.5,
        n_steps: 50,
        obs_dim: 6,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let episodes: Vec<_> = (0..2)
        .map(|e| task.play(e, 1, &mut |_| 0.0, 0.0, &mut rng))
        .collect();
    trainer.update(&Rollout::from_episodes(6, episodes).unwrap());
    let saved = checkpoint::save(&trainer, dir.path()).unwrap();

    let err = stderr_of(&serve(
        &dir.path().join("run"),
        &["--resume", saved.to_str().unwrap(), "--preset", "paper"],
    ));
    assert!(err.contains("does not match"), "{err}");
    assert!(err.contains("ppo.activation"), "{err}");
}

#[test]
fn offline_needs_a_log_and_a_positive_number_of_passes() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let run_dir = run_dir.to_str().unwrap();
    let err = stderr_of(&offline(&["--run-dir", run_dir]));
    assert!(err.contains("--log <FILE>"), "{err}");
    let err = stderr_of(&offline(&[
        "--log",
        "episodes.log",
        "--run-dir",
        run_dir,
        "--passes",
        "0",
    ]));
    assert!(err.contains("--passes"), "{err}");
    assert!(!Path::new(run_dir).exists());
}

#[test]
fn offline_help_explains_damaged_tails_and_the_use_of_old_episodes() {
    let output = offline(&["--help"]);
    assert!(output.status.success());
    let help = String::from_utf8_lossy(&output.stdout);
    for phrase in [
        "damaged tail",
        "max_policy_lag",
        "behaviour log-probability",
        "Examples:",
    ] {
        assert!(help.contains(phrase), "{phrase} missing from:\n{help}");
    }
}
