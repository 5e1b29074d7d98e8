//! Training as on a real hand: the real `learner serve` and `rt-controller train` without
//! `--lockstep`, the simulated rig at real-time pace (`--pace real-time`), so episodes follow
//! each other at the wall clock's speed and the learner's weights are swapped in as they arrive.
//! The test watches the run's episode summaries as a third party.
//!
//! - The warm start's script plays until the learner's clone of its demonstrations arrives;
//!   no episode is played by untrained weights; then the clone and two PPO updates reach the
//!   controller.
//! - A learner killed with SIGKILL mid-run and restarted with `--resume` carries on: it
//!   publishes past the version the controller plays, and newer versions keep arriving.

use std::path::Path;
use std::process::Command;

use integration_tests::child::Running;
use integration_tests::learner::Received;
use integration_tests::observer::{
    Observer, distinct, policy_versions, receive_until, versions_newer_than,
};
use integration_tests::{
    controller_binary, learner_binary, real_time_config, real_time_train, serve, unique_prefix,
};
use shared::msg::EpisodeFlags;

const S: u64 = 1_000_000_000;
/// Longest wait for anything; only a failing run comes near it.
const TIMEOUT_NS: u64 = 240 * S;

fn learner(prefix: &str, config: &Path, run_dir: &Path, resume: bool) -> Running {
    let mut command = serve(Command::new(learner_binary()), prefix, config, run_dir);
    if resume {
        command.arg("--resume").arg(run_dir);
    }
    Running::spawn(&mut command)
}

fn controller(prefix: &str, config: &Path, run_dir: &Path) -> Running {
    Running::spawn(&mut real_time_train(
        Command::new(controller_binary()),
        prefix,
        config,
        run_dir,
    ))
}

/// Ctrl-C to both, as a terminal sends it; what each said, for the failure messages.
fn stop(children: Vec<Running>) -> Vec<String> {
    children
        .into_iter()
        .map(|child| child.interrupt(60 * S))
        .collect()
}

#[test]
fn without_lockstep_the_script_plays_until_the_clone_and_then_updates_arrive() {
    let prefix = unique_prefix("train-free");
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let config = real_time_config(dir.path());
    let (_, _) = (learner_binary(), controller_binary());
    let observer = Observer::open(&prefix);
    let mut learner = learner(&prefix, &config, &run_dir, false);
    let mut controller = controller(&prefix, &config, &run_dir);
    let mut received = Received::default();
    // The clone and two updates: three trained versions after the learner's initial one.
    let reached = receive_until(
        &observer,
        &mut received,
        &mut [&mut learner, &mut controller],
        TIMEOUT_NS,
        |summaries| distinct(&policy_versions(summaries)).len() >= 3,
    );
    let outcomes = stop(vec![controller, learner]);
    let versions = policy_versions(&received.summaries);
    assert!(
        reached,
        "policy episodes by version {versions:?}; controller {}; learner {}",
        outcomes[0], outcomes[1]
    );
    // The script played first; the policy's first episode was played by the clone (version 2,
    // after the learner's initial 1), never by untrained weights.
    assert!(
        EpisodeFlags(received.summaries[0].flags).contains(EpisodeFlags::SCRIPTED),
        "{:?}",
        received.summaries[0]
    );
    let trained = distinct(&versions);
    assert_eq!(trained[0], 2, "{versions:?}");
    assert!(
        trained.windows(2).all(|w| w[1] > w[0]),
        "versions went back: {versions:?}"
    );
    assert!(trained.len() >= 3, "{versions:?}");
}

#[test]
fn a_learner_killed_with_sigkill_and_resumed_keeps_training_the_controller() {
    let prefix = unique_prefix("train-resume");
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let config = real_time_config(dir.path());
    let (_, _) = (learner_binary(), controller_binary());
    let observer = Observer::open(&prefix);
    let mut first = learner(&prefix, &config, &run_dir, false);
    let mut controller = controller(&prefix, &config, &run_dir);
    let mut received = Received::default();
    // The clone and one update have reached the controller.
    let trained = receive_until(
        &observer,
        &mut received,
        &mut [&mut first, &mut controller],
        TIMEOUT_NS,
        |summaries| distinct(&policy_versions(summaries)).len() >= 2,
    );
    assert!(
        trained,
        "before the kill: {:?}",
        policy_versions(&received.summaries)
    );
    first.signal(libc::SIGKILL);
    let killed = first.finish(30 * S);
    assert!(!killed.status.success());
    let before = *policy_versions(&received.summaries).iter().max().unwrap();

    let mut resumed = learner(&prefix, &config, &run_dir, true);
    // Two versions newer than any played before the kill: the resumed learner's first (its
    // checkpoint carried on past the controller's version) and at least one more update.
    let went_on = receive_until(
        &observer,
        &mut received,
        &mut [&mut resumed, &mut controller],
        TIMEOUT_NS,
        |summaries| versions_newer_than(summaries, before) >= 2,
    );
    let outcomes = stop(vec![controller, resumed]);
    let versions = policy_versions(&received.summaries);
    assert!(
        went_on,
        "played up to v{before} before the kill, then {versions:?}; controller {}; learner {}",
        outcomes[0], outcomes[1]
    );
    // Training goes on by the policy: the last episodes were the newest policy's, not the
    // warm start's script fitted again and again.
    let last = received.summaries.last().unwrap();
    assert!(
        !EpisodeFlags(last.flags).contains(EpisodeFlags::SCRIPTED) && last.policy_version > before,
        "last episode {last:?}; controller {}",
        outcomes[0]
    );
}
