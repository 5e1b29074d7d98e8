//! PPO from random weights on the tapping task, CI-sized: the real `learner serve` and
//! `rt-controller train --lockstep`, both with the `from-scratch` preset (no warm start), for
//! 100 episodes on the bundled single tap. The learner's `episodes.csv` must show the return of
//! the policy's episodes rising: the mean of the last 20 at least [`MIN_RISE`] above the mean of
//! the first 20.
//!
//! The bound: the untrained policy earns about 15 per episode (the amplitude term of fifty
//! mostly silent steps). This run (seed 1) measured 15.1 for its first 20 policy episodes and
//! 34.2 for its last 20. A rise of 5 is well inside those and well outside the spread of an
//! unchanged policy's 20-episode means (about 1).

use std::path::Path;
use std::process::Command;

use integration_tests::child::Running;
use integration_tests::{controller_binary, learner_binary, unique_prefix};

const S: u64 = 1_000_000_000;
/// Training episodes.
const EPISODES: u32 = 100;
/// Episodes averaged at each end of the run.
const WINDOW: usize = 20;
/// Smallest rise of the mean return from the first to the last [`WINDOW`] policy episodes.
const MIN_RISE: f64 = 5.0;

/// The policy's episodes' returns, in order, from the learner's `episodes.csv`.
fn policy_returns(run_dir: &Path) -> Vec<f64> {
    let text = std::fs::read_to_string(run_dir.join("episodes.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let column = |name: &str| header.iter().position(|&h| h == name).unwrap();
    let (returns, played_by) = (column("return"), column("played_by"));
    lines
        .map(|line| line.split(',').collect::<Vec<_>>())
        .filter(|row| row[played_by] == "policy")
        .map(|row| row[returns].parse().unwrap())
        .collect()
}

#[test]
fn ppo_from_random_weights_raises_the_return_on_the_tapping_task() {
    let run_dir = tempfile::tempdir().unwrap();
    let prefix = unique_prefix("from-scratch");
    let reference = Path::new(env!("CARGO_MANIFEST_DIR")).join("../references/single_tap.wav");
    let learner = Running::spawn(
        Command::new(learner_binary())
            .args(["serve", "--preset", "from-scratch", "--prefix", &prefix])
            .arg("--run-dir")
            .arg(run_dir.path()),
    );
    let controller = Running::spawn(
        Command::new(controller_binary())
            .args([
                "train",
                "--preset",
                "from-scratch",
                "--lockstep",
                "--seed",
                "1",
            ])
            .args(["--episodes", &EPISODES.to_string(), "--prefix", &prefix])
            .arg("--reference")
            .arg(&reference)
            .arg("--run-dir")
            .arg(run_dir.path()),
    );
    let trained = controller.finish(300 * S);
    assert!(
        trained.status.success(),
        "rt-controller train: {}\n{}",
        trained.status,
        trained.stderr
    );
    learner.signal(libc::SIGINT);
    let served = learner.finish(60 * S);
    assert!(served.status.success(), "learner: {}", served.stderr);

    let returns = policy_returns(run_dir.path());
    assert!(
        returns.len() >= 2 * WINDOW,
        "{} policy episodes",
        returns.len()
    );
    let mean = |r: &[f64]| r.iter().sum::<f64>() / r.len() as f64;
    let first = mean(&returns[..WINDOW]);
    let last = mean(&returns[returns.len() - WINDOW..]);
    println!("mean return: first {WINDOW} policy episodes {first:.1}, last {WINDOW} {last:.1}");
    assert!(
        last >= first + MIN_RISE,
        "the return rose only from {first:.1} to {last:.1} (at least {MIN_RISE} asked)"
    );
}
