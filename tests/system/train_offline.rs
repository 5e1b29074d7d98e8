//! `learner offline` on the episode log of a real `rt-controller train` run (simulator, no
//! learner listening): updates happen, the metrics files get rows, flagged episodes are counted,
//! `policy.bin` loads with `shared`'s loader at a newer version and a resumed session raises it
//! further; the same log with a damaged tail still trains on its intact part; a missing log is an
//! error naming its path.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use integration_tests::{
    controller_binary, initial_policy_file, learner_binary, policy_only_config, unique_prefix,
};
use shared::episode_log::{EpisodeLogReader, LogRecord};
use shared::policy::PolicyFile;

/// Episodes the controller plays (50 steps each).
const EPISODES: &str = "8";
/// PPO settings small enough for quick updates: rollouts of two 50-step episodes. The
/// observation layout is the default, as the controller's.
const CONFIG: &str =
    "[ppo]\nn_steps = 100\nminibatch_size = 50\nupdate_epochs = 2\nhidden = [32, 32]\n";

/// Runs `rt-controller train` for [`EPISODES`] episodes into `dir`; returns its episode log.
fn controller_log(dir: &Path) -> PathBuf {
    let run_dir = dir.join("controller");
    let output = Command::new(controller_binary())
        .args(["train", "--episodes", EPISODES, "--prefix"])
        .arg(unique_prefix(&format!(
            "offline-{}",
            dir.file_name().unwrap_or_default().to_string_lossy()
        )))
        .arg("--config")
        .arg(policy_only_config(dir))
        .arg("--policy")
        .arg(initial_policy_file(dir))
        .arg("--run-dir")
        .arg(&run_dir)
        .output()
        .unwrap();
    assert!(
        output.status.success(),
        "stderr:\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    run_dir.join("episodes.log")
}

/// `learner offline --log LOG --run-dir RUN_DIR --config CONFIG` plus `extra`.
fn offline(log: &Path, run_dir: &Path, extra: &[&str]) -> Output {
    let config = run_dir.with_extension("toml");
    std::fs::write(&config, CONFIG).unwrap();
    Command::new(learner_binary())
        .arg("offline")
        .arg("--log")
        .arg(log)
        .arg("--run-dir")
        .arg(run_dir)
        .arg("--config")
        .arg(&config)
        .args(extra)
        .output()
        .unwrap()
}

fn stderr_of(output: &Output) -> String {
    String::from_utf8_lossy(&output.stderr).into_owned()
}

/// Data rows of a CSV file (lines after the header).
fn csv_rows(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines().skip(1).map(str::to_owned).collect()
}

/// The `policy_version` column of `updates.csv`.
fn update_versions(run_dir: &Path) -> Vec<u64> {
    csv_rows(&run_dir.join("updates.csv"))
        .iter()
        .map(|row| row.split(',').nth(1).unwrap().parse().unwrap())
        .collect()
}

#[test]
fn offline_training_on_a_controller_log_updates_and_writes_the_run_directory() {
    let dir = tempfile::tempdir().unwrap();
    let log = controller_log(dir.path());
    let contents = EpisodeLogReader::read(&log).unwrap();
    assert_eq!(contents.tail, None);
    let summaries: Vec<_> = contents
        .records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Summary(s) => Some(*s),
            LogRecord::Transition(_) => None,
        })
        .collect();
    assert_eq!(summaries.len(), 8);
    let flagged = summaries.iter().filter(|s| s.flags != 0).count();

    let run_dir = dir.path().join("offline");
    let output = offline(&log, &run_dir, &[]);
    let stderr = stderr_of(&output);
    assert!(output.status.success(), "stderr:\n{stderr}");
    assert!(
        stderr.contains(&format!("{flagged} flagged, 0 incomplete, 0 malformed")),
        "{stderr}"
    );
    let versions = update_versions(&run_dir);
    // (8 - flagged) clean 50-step episodes in rollouts of 100.
    assert_eq!(versions.len(), (8 - flagged) / 2, "{stderr}");
    assert!(!versions.is_empty());
    assert_eq!(versions, (2..2 + versions.len() as u64).collect::<Vec<_>>());
    assert_eq!(csv_rows(&run_dir.join("episodes.csv")).len(), 8);
    let policy = PolicyFile::load(run_dir.join("policy.bin")).unwrap();
    assert_eq!(policy.weights_version, *versions.last().unwrap());
    assert_eq!(policy.weights.layout().obs_dim, 20);
    assert!(run_dir.join("checkpoints").is_dir());

    // A second session resumes the first and raises the version further.
    let resumed = offline(
        &log,
        &run_dir,
        &["--resume", run_dir.to_str().unwrap(), "--passes", "2"],
    );
    assert!(resumed.status.success(), "stderr:\n{}", stderr_of(&resumed));
    let after = update_versions(&run_dir);
    // Two more passes over the clean episodes; rollouts may span the passes.
    assert_eq!(after.len(), versions.len() + (8 - flagged), "{after:?}");
    let resumed_policy = PolicyFile::load(run_dir.join("policy.bin")).unwrap();
    assert_eq!(resumed_policy.weights_version, *after.last().unwrap());
    assert!(resumed_policy.weights_version > policy.weights_version);
}

#[test]
fn a_log_with_a_damaged_tail_trains_on_its_intact_part() {
    let dir = tempfile::tempdir().unwrap();
    let log = controller_log(dir.path());
    let bytes = std::fs::read(&log).unwrap();
    let damaged = dir.path().join("damaged.log");
    // Cut inside the sixth episode: five whole episodes stay readable.
    std::fs::write(&damaged, &bytes[..bytes.len() * 5 / 8 + 200]).unwrap();
    let contents = EpisodeLogReader::read(&damaged).unwrap();
    assert!(contents.tail.is_some());
    let summaries = contents
        .records
        .iter()
        .filter(|r| matches!(r, LogRecord::Summary(_)))
        .count();
    assert!((1..8).contains(&summaries), "{summaries} summaries");

    let run_dir = dir.path().join("offline");
    let output = offline(&damaged, &run_dir, &[]);
    let stderr = stderr_of(&output);
    assert!(output.status.success(), "stderr:\n{stderr}");
    assert!(stderr.contains("damaged tail skipped"), "{stderr}");
    assert!(stderr.contains(&damaged.display().to_string()), "{stderr}");
    assert!(stderr.contains("1 incomplete"), "{stderr}");
    assert_eq!(csv_rows(&run_dir.join("episodes.csv")).len(), summaries);
    assert!(!update_versions(&run_dir).is_empty(), "{stderr}");
    assert!(
        PolicyFile::load(run_dir.join("policy.bin"))
            .unwrap()
            .weights_version
            > 1
    );
}

#[test]
fn a_missing_log_is_an_error_naming_its_path() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("no-such-run/episodes.log");
    let run_dir = dir.path().join("offline");
    let output = offline(&missing, &run_dir, &[]);
    let stderr = stderr_of(&output);
    assert!(!output.status.success());
    assert!(
        stderr.contains(&format!(
            "cannot read the episode log {}",
            missing.display()
        )),
        "{stderr}"
    );
    assert!(stderr.contains("No such file"), "{stderr}");
    assert!(!run_dir.exists());
}
