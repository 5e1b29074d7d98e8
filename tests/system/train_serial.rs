//! `rt-controller train --hand serial:<pty>` against the firmware emulator: the real binary
//! drives the emulated Ability Hand in real time (the microphone is the simulator's) through
//! whole episodes, and at the end, or on SIGINT, leaves the finger at rest and API mode left.

use std::process::Command;

use integration_tests::child::{Finished, Running};
use integration_tests::emulator::{Emulator, EmulatorConfig, EmulatorStatus};
use integration_tests::{controller_binary, unique_prefix};

const S: u64 = 1_000_000_000;
/// The rest angle of the default settings (rad).
const REST_RAD: f64 = 0.087;

fn train_on(
    emulator: &Emulator,
    prefix: &str,
    run_dir: &std::path::Path,
    extra: &[&str],
) -> Running {
    let hand = format!("serial:{}", emulator.slave_path());
    Running::spawn(
        Command::new(controller_binary())
            .args(["train", "--hand", &hand, "--prefix", prefix, "--run-dir"])
            .arg(run_dir)
            .args(extra),
    )
}

/// The finger rests, API mode was left and the hand never timed out its watchdog.
fn assert_left_at_rest(status: &EmulatorStatus, finished: &Finished) {
    assert!(finished.status.success(), "stderr:\n{}", finished.stderr);
    assert!(!status.api_mode, "{status:?}");
    assert!(status.firmware.exits >= 1, "{status:?}");
    assert_eq!(status.firmware.watchdog_expiries, 0, "{status:?}");
    assert!(
        (status.index_angle_rad - REST_RAD).abs() < 0.02,
        "index at {} rad",
        status.index_angle_rad
    );
}

#[test]
fn train_on_the_emulated_hand_runs_three_episodes_and_leaves_the_finger_at_rest() {
    let emulator = Emulator::spawn(EmulatorConfig {
        keep_log: false,
        ..EmulatorConfig::default()
    })
    .unwrap();
    let run_dir = tempfile::tempdir().unwrap();
    let prefix = unique_prefix("train-serial");
    let child = train_on(&emulator, &prefix, run_dir.path(), &["--episodes", "3"]);
    let finished = child.finish(120 * S);
    let status = emulator.status();
    assert_left_at_rest(&status, &finished);
    let episodes: Vec<&String> = finished
        .stdout
        .iter()
        .filter(|l| l.starts_with("episode "))
        .collect();
    assert_eq!(episodes.len(), 3, "{:?}", finished.stdout);
    assert!(
        finished
            .stdout
            .iter()
            .any(|l| l.contains("Ability Hand on") && l.contains("simulated microphone"))
    );
    assert!(
        finished
            .stdout
            .iter()
            .any(|l| l.starts_with("played 3 episodes"))
    );
    // Every step commanded the hand: 3 episodes of 50 steps at least.
    assert!(status.firmware.position_commands >= 150, "{status:?}");
}

#[test]
fn sigint_during_training_on_the_emulated_hand_exits_0_with_the_finger_at_rest() {
    let emulator = Emulator::spawn(EmulatorConfig {
        keep_log: false,
        ..EmulatorConfig::default()
    })
    .unwrap();
    let run_dir = tempfile::tempdir().unwrap();
    let prefix = unique_prefix("train-serial-sigint");
    let mut child = train_on(&emulator, &prefix, run_dir.path(), &[]);
    let first = child.wait_for_line(120 * S, |l| l.starts_with("episode 0:"));
    assert!(first.is_some(), "no episode finished");
    assert!(emulator.status().api_mode);
    child.signal(libc::SIGINT);
    let finished = child.finish(60 * S);
    assert_left_at_rest(&emulator.status(), &finished);
    assert!(
        finished
            .stdout
            .iter()
            .any(|l| l.starts_with("played ") && l.contains("stopped")),
        "{:?}",
        finished.stdout
    );
}
