//! Training on from a policy file: `rt-controller train --lockstep --policy FILE` and the real
//! `learner serve` as two processes under a unique prefix.
//!
//! - Started with the same `--policy FILE`, the learner continues PPO from the file's policy:
//!   the controller's episodes at the file's version are trained on, and the versions it swaps
//!   in rise above the file's, one per update.
//! - A learner started afresh beside it refuses the run at the first episode, naming
//!   `--policy`, instead of dropping every episode as stale.
//! - With `warm_start.labelled_episodes`, the warm start runs beside the file's policy: the
//!   probes, the policy's labelled episodes, the script's demonstrations, then the clone of
//!   both.

use std::path::{Path, PathBuf};
use std::process::Command;

use integration_tests::child::Running;
use integration_tests::{controller_binary, learner_binary, unique_prefix};
use rt_controller::clock::{Clock, MonotonicClock};
use rt_controller::training::setup::initial_layout;
use shared::config::Settings;
use shared::episode_log::{EpisodeLogReader, LogRecord};
use shared::msg::EpisodeFlags;
use shared::policy::{PolicyFile, PolicyWeights};

const S: u64 = 1_000_000_000;
/// Settings both processes read: no warm start, a rollout of two 50-step episodes, a small
/// network.
const CONFIG: &str = "[warm_start]\nenabled = false\n[ppo]\nn_steps = 100\nminibatch_size = 50\n\
                      update_epochs = 2\nhidden = [32, 32]\n";
/// Version of the policy file: a policy trained elsewhere, far past a fresh learner's 1.
const FILE_VERSION: u64 = 9;
/// Episodes the controller plays: the pad probe, then policy episodes over three updates.
const EPISODES: &str = "8";
/// Longest wait for anything; only a failing run comes near it.
const TIMEOUT_NS: u64 = 180 * S;

/// The settings file and a policy file of its layout at [`FILE_VERSION`], written into `dir`.
fn config_and_policy(dir: &Path) -> (PathBuf, PathBuf) {
    let config = dir.join("policy-file.toml");
    std::fs::write(&config, CONFIG).unwrap();
    let layout = initial_layout(&Settings::load(&config).unwrap());
    let policy = dir.join("trained.bin");
    PolicyFile {
        weights_version: FILE_VERSION,
        weights: PolicyWeights::initial(layout, 7).unwrap(),
        training_rig_seed: None,
        provenance: None,
        trained_on: None,
    }
    .save(&policy)
    .unwrap();
    (config, policy)
}

/// Starts `learner serve` with `extra` and waits until it listens (its first `policy.bin` is
/// written once its services are open).
fn learner(prefix: &str, config: &Path, run_dir: &Path, extra: &[&str]) -> Running {
    let mut learner = Running::spawn(
        Command::new(learner_binary())
            .args(["serve", "--prefix", prefix, "--config"])
            .arg(config)
            .arg("--run-dir")
            .arg(run_dir)
            .args(extra)
            .env("RAYON_NUM_THREADS", "1"),
    );
    let mut clock = MonotonicClock;
    let give_up_ns = clock.now_ns() + TIMEOUT_NS;
    while !run_dir.join("policy.bin").is_file() {
        let now_ns = clock.now_ns();
        assert!(
            now_ns < give_up_ns && learner.try_status().is_none(),
            "the learner never started listening"
        );
        clock.sleep_until_ns(now_ns + 10_000_000);
    }
    learner
}

fn controller(prefix: &str, config: &Path, policy: &Path, run_dir: &Path) -> Running {
    Running::spawn(
        Command::new(controller_binary())
            .args(["train", "--lockstep", "--seed", "3", "--prefix", prefix])
            .args(["--episodes", EPISODES, "--config"])
            .arg(config)
            .arg("--policy")
            .arg(policy)
            .arg("--run-dir")
            .arg(run_dir),
    )
}

/// The policy version of every episode the controller logged, in order.
fn played_versions(run_dir: &Path) -> Vec<u64> {
    EpisodeLogReader::read(&run_dir.join("episodes.log"))
        .unwrap()
        .records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Summary(s) => Some(s.policy_version),
            LogRecord::Transition(_) => None,
        })
        .collect()
}

#[test]
fn a_learner_given_the_controllers_policy_file_trains_on_from_its_version() {
    let prefix = unique_prefix("policy-file");
    let dir = tempfile::tempdir().unwrap();
    let (config, policy) = config_and_policy(dir.path());
    let (learner_dir, controller_dir) = (dir.path().join("learner"), dir.path().join("train"));
    // Built before anything starts, so no timeout below includes a build.
    let _ = (learner_binary(), controller_binary());
    let policy_arg = policy.display().to_string();

    let learner = learner(&prefix, &config, &learner_dir, &["--policy", &policy_arg]);
    let controller = controller(&prefix, &config, &policy, &controller_dir).finish(TIMEOUT_NS);
    learner.signal(libc::SIGINT);
    let learner = learner.finish(60 * S);
    controller.assert_exited_zero("controller");
    learner.assert_exited_zero("learner");

    // Episodes were played at the file's version, then at each newer one the learner sent.
    let played = played_versions(&controller_dir);
    assert_eq!(played.first(), Some(&FILE_VERSION), "{played:?}");
    let last = *played.last().unwrap();
    assert!(last >= FILE_VERSION + 2, "played {played:?}");
    for pair in played.windows(2) {
        assert!(
            pair[1] == pair[0] || pair[1] == pair[0] + 1,
            "played {played:?}"
        );
    }
    // The learner's updates count on from the file's version.
    let updates = std::fs::read_to_string(learner_dir.join("updates.csv")).unwrap();
    let versions: Vec<u64> = updates
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
        .collect();
    assert_eq!(versions.first(), Some(&(FILE_VERSION + 1)), "{updates}");
}

#[test]
fn a_fresh_learner_beside_a_policy_file_refuses_naming_the_fix() {
    let prefix = unique_prefix("policy-file-fresh");
    let dir = tempfile::tempdir().unwrap();
    let (config, policy) = config_and_policy(dir.path());
    let (learner_dir, controller_dir) = (dir.path().join("learner"), dir.path().join("train"));
    let _ = (learner_binary(), controller_binary());

    let learner = learner(&prefix, &config, &learner_dir, &[]);
    let controller = controller(&prefix, &config, &policy, &controller_dir);
    let learner = learner.finish(60 * S);
    controller.signal(libc::SIGINT);
    let controller = controller.finish(60 * S);
    assert!(!learner.status.success(), "{}", learner.stderr);
    let message = &learner.stderr;
    assert!(
        message.contains(&format!(
            "the controller plays policy version {FILE_VERSION}"
        )),
        "{message}"
    );
    assert!(message.contains("learner serve --policy FILE"), "{message}");
    controller.assert_exited_zero("controller");
}

/// Settings of the labelled run: the warm start on, two labelled episodes and two
/// demonstrations, a short clone, the same small network.
const LABELLED_CONFIG: &str = "[warm_start]\nlabelled_episodes = 2\ndemo_episodes = 2\nbc_epochs = 20\n\
                               [ppo]\nn_steps = 100\nminibatch_size = 50\nupdate_epochs = 2\n\
                               hidden = [32, 32]\n";

#[test]
fn a_policy_file_with_labelled_episodes_plays_them_before_the_demonstrations_and_is_cloned() {
    let prefix = unique_prefix("policy-file-labelled");
    let dir = tempfile::tempdir().unwrap();
    let (_, policy) = config_and_policy(dir.path());
    let config = dir.path().join("labelled.toml");
    std::fs::write(&config, LABELLED_CONFIG).unwrap();
    let (learner_dir, controller_dir) = (dir.path().join("learner"), dir.path().join("train"));
    let _ = (learner_binary(), controller_binary());
    let policy_arg = policy.display().to_string();

    let learner = learner(
        &prefix,
        &config,
        &learner_dir,
        &["--policy", &policy_arg, "--clone-only"],
    );
    let controller = Running::spawn(
        Command::new(controller_binary())
            .args(["train", "--seed", "3", "--prefix", &prefix])
            .args(["--episodes", "18", "--config"])
            .arg(&config)
            .arg("--policy")
            .arg(&policy)
            .arg("--run-dir")
            .arg(&controller_dir),
    )
    .finish(TIMEOUT_NS);
    learner.signal(libc::SIGINT);
    let learner = learner.finish(60 * S);
    controller.assert_exited_zero("controller");
    learner.assert_exited_zero("learner");

    let summaries: Vec<_> = EpisodeLogReader::read(&controller_dir.join("episodes.log"))
        .unwrap()
        .records
        .into_iter()
        .filter_map(|r| match r {
            LogRecord::Summary(s) => Some(s),
            LogRecord::Transition(_) => None,
        })
        .collect();
    let kinds: Vec<EpisodeFlags> = summaries.iter().map(|s| EpisodeFlags(s.flags)).collect();
    let labelled: Vec<usize> = (0..kinds.len())
        .filter(|&k| kinds[k] == EpisodeFlags::LABELLED_DEMONSTRATION)
        .collect();
    assert_eq!(labelled.len(), 2, "{kinds:?}");
    assert!(
        labelled
            .iter()
            .all(|&k| summaries[k].policy_version == FILE_VERSION),
        "the file's policy plays the labelled episodes"
    );
    let first_demo = kinds
        .iter()
        .position(|f| f.contains(EpisodeFlags::CLEAN_DEMONSTRATION))
        .expect("the script's demonstrations");
    assert!(labelled[1] < first_demo, "{kinds:?}");
    assert!(
        kinds[..labelled[0]]
            .iter()
            .all(|f| f.contains(EpisodeFlags::SCRIPTED)),
        "probes first: {kinds:?}"
    );
    let last = summaries.last().unwrap();
    assert!(
        EpisodeFlags(last.flags).faults().is_clean()
            && !EpisodeFlags(last.flags).contains(EpisodeFlags::SCRIPTED)
            && last.policy_version > FILE_VERSION,
        "the clone plays last: {last:?}"
    );
    let csv = std::fs::read_to_string(learner_dir.join("episodes.csv")).unwrap();
    assert_eq!(csv.matches(",labelled,").count(), 2, "{csv}");
}
