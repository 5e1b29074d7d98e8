//! The real `rt-controller train` process (simulator) and a learner's end of the services in
//! the test process, over iceoryx2 (`ipc` transport), each test under its own prefix:
//! every transition arrives intact, weights published by the learner are played from the next
//! episode, and a controller killed with SIGKILL leaves nothing that stops the next one.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use integration_tests::child::Running;
use integration_tests::learner::{Received, TestLearner};
use integration_tests::{
    controller_binary, initial_policy_file, policy_only_config, unique_prefix,
};
use rt_controller::clock::{Clock, MonotonicClock};
use rt_controller::training::setup::initial_layout;
use shared::config::Settings;
use shared::episode_log::{EpisodeLogReader, LogRecord};
use shared::msg::Transition;
use shared::policy::PolicyWeights;

const S: u64 = 1_000_000_000;
const N_STEPS: usize = 50;
const PERIOD_NS: u64 = 20_000_000;

fn train(prefix: &str, run_dir: &Path, extra: &[&str]) -> Command {
    let mut command = Command::new(controller_binary());
    command
        .args(["train", "--prefix", prefix, "--run-dir"])
        .arg(run_dir)
        .arg("--config")
        .arg(policy_only_config(run_dir))
        .arg("--policy")
        .arg(initial_policy_file(run_dir))
        .args(extra);
    command
}

/// Receives until `done` says so or `timeout_ns` passes.
fn receive_until(
    learner: &TestLearner,
    received: &mut Received,
    timeout_ns: u64,
    done: impl Fn(&Received) -> bool,
) -> bool {
    let mut clock = MonotonicClock;
    let give_up_ns = clock.now_ns() + timeout_ns;
    loop {
        learner.receive(received);
        if done(received) {
            return true;
        }
        let now_ns = clock.now_ns();
        if now_ns >= give_up_ns {
            return false;
        }
        clock.sleep_until_ns(now_ns + 1_000_000);
    }
}

/// Checks one episode's transitions: every step in order, consistent ids, finite values,
/// deadlines one period apart, done on the last step only.
fn check_episode(episode: u32, transitions: &[Transition]) {
    assert_eq!(transitions.len(), N_STEPS, "episode {episode}");
    let t0_ns = transitions[0].t_step_ns;
    let run_id = transitions[0].run_id;
    for (k, t) in transitions.iter().enumerate() {
        assert_eq!(
            (t.episode, t.step as usize, t.n_steps as usize),
            (episode, k, N_STEPS),
            "episode {episode} step {k}"
        );
        assert_eq!(t.run_id, run_id);
        assert_eq!(t.t_step_ns, t0_ns + k as u64 * PERIOD_NS);
        assert_eq!(t.obs_len, 20);
        assert!(t.observation().iter().all(|v| v.is_finite()), "step {k}");
        let values = [
            t.action,
            t.log_prob,
            t.commanded_rad,
            t.reward,
            t.reward_amp,
            t.reward_onset,
            t.reward_timing,
            t.reward_hit,
        ];
        assert!(values.iter().all(|v| v.is_finite()), "step {k}: {values:?}");
        assert!((0.087..=1.047).contains(&t.commanded_rad));
        assert_eq!(t.is_done(), k + 1 == N_STEPS, "step {k}");
    }
}

#[test]
fn train_publishes_every_transition_of_its_episodes_intact() {
    let prefix = unique_prefix("train-intact");
    let run_dir = tempfile::tempdir().unwrap();
    let learner = TestLearner::open(&prefix, initial_layout(&Settings::default()).n_params());
    let child = Running::spawn(&mut train(&prefix, run_dir.path(), &["--episodes", "2"]));
    let mut received = Received::default();
    let complete = receive_until(&learner, &mut received, 120 * S, |r| {
        r.transitions.len() >= 2 * N_STEPS && r.summaries.len() >= 2
    });
    let finished = child.finish(60 * S);
    assert!(finished.status.success(), "stderr:\n{}", finished.stderr);
    assert!(
        complete,
        "received {} transitions",
        received.transitions.len()
    );
    learner.receive(&mut received);

    assert_eq!(received.transitions.len(), 2 * N_STEPS);
    let (first, second) = received.transitions.split_at(N_STEPS);
    check_episode(0, first);
    check_episode(1, second);
    assert!(second[0].t_step_ns > first[N_STEPS - 1].t_step_ns);
    assert!(received.transitions.iter().all(|t| t.policy_version == 0));
    assert_eq!(received.summaries.len(), 2);
    for (summary, transitions) in received.summaries.iter().zip([first, second]) {
        assert_eq!(summary.episode, transitions[0].episode);
        assert_eq!(summary.n_steps as usize, N_STEPS);
        assert_eq!(summary.run_id, transitions[0].run_id);
        let total: f32 = transitions.iter().map(|t| t.reward).sum();
        assert!((summary.episode_return - total).abs() < 1e-3);
    }
    assert!(
        finished
            .stdout
            .iter()
            .any(|l| l.starts_with("played 2 episodes"))
    );

    // The run directory holds the settings, the reference and the same episodes in the log.
    let dir = run_dir.path();
    assert_eq!(
        Settings::load(dir.join("controller.toml"))
            .unwrap()
            .ipc
            .service_prefix,
        prefix
    );
    assert!(dir.join("reference.wav").exists());
    let log = EpisodeLogReader::read(&dir.join("episodes.log")).unwrap();
    assert_eq!(log.tail, None);
    let logged_steps: Vec<(u32, u32)> = log
        .records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Transition(t) => Some((t.episode, t.step)),
            LogRecord::Summary(_) => None,
        })
        .collect();
    let published_steps: Vec<(u32, u32)> = received
        .transitions
        .iter()
        .map(|t| (t.episode, t.step))
        .collect();
    assert_eq!(logged_steps, published_steps);
}

#[test]
fn weights_from_the_learner_are_played_from_the_next_episode() {
    let prefix = unique_prefix("train-weights");
    let run_dir = tempfile::tempdir().unwrap();
    let layout = initial_layout(&Settings::default());
    let learner = TestLearner::open(&prefix, layout.n_params());
    let child = Running::spawn(&mut train(&prefix, run_dir.path(), &[]));
    let mut received = Received::default();
    let first_done = receive_until(&learner, &mut received, 120 * S, |r| {
        r.transitions.iter().any(Transition::is_done)
    });
    assert!(first_done, "no episode arrived");
    learner.publish_weights(&PolicyWeights::initial(layout, 99).unwrap(), 7);
    let swapped = receive_until(&learner, &mut received, 60 * S, |r| {
        r.summaries.iter().any(|s| s.policy_version == 7)
    });
    child.signal(libc::SIGINT);
    let finished = child.finish(60 * S);
    assert!(finished.status.success(), "stderr:\n{}", finished.stderr);
    assert!(swapped, "version 7 never appeared");

    // Every episode was played by one policy: 0 up to some episode, 7 from the next one on.
    let mut versions: BTreeMap<u32, Vec<u64>> = BTreeMap::new();
    for t in &received.transitions {
        versions
            .entry(t.episode)
            .or_default()
            .push(t.policy_version);
    }
    let per_episode: Vec<u64> = versions
        .values()
        .map(|v| {
            assert!(
                v.iter().all(|x| *x == v[0]),
                "an episode mixed policies: {v:?}"
            );
            v[0]
        })
        .collect();
    let first_new = per_episode.iter().position(|&v| v == 7).unwrap();
    assert!(first_new >= 1);
    assert!(per_episode[..first_new].iter().all(|&v| v == 0));
    assert!(per_episode[first_new..].iter().all(|&v| v == 7));
    assert!(
        finished
            .stdout
            .iter()
            .any(|l| l.contains("policy version 7 swapped in"))
    );
}

#[test]
fn a_controller_killed_with_sigkill_is_followed_by_one_that_cleans_up_and_runs() {
    let prefix = unique_prefix("train-restart");
    let learner = TestLearner::open(&prefix, initial_layout(&Settings::default()).n_params());
    let first_dir = tempfile::tempdir().unwrap();
    let first = Running::spawn(&mut train(&prefix, first_dir.path(), &[]));
    let mut received = Received::default();
    let publishing = receive_until(&learner, &mut received, 120 * S, |r| {
        !r.transitions.is_empty()
    });
    assert!(publishing, "the first controller never published");
    let killed_run = received.transitions[0].run_id;
    first.signal(libc::SIGKILL);
    let killed = first.finish(30 * S);
    assert!(!killed.status.success());

    let second_dir = tempfile::tempdir().unwrap();
    let second = Running::spawn(&mut train(&prefix, second_dir.path(), &["--episodes", "2"]));
    let mut after = Received::default();
    let complete = receive_until(&learner, &mut after, 120 * S, |r| {
        r.transitions
            .iter()
            .filter(|t| t.run_id != killed_run)
            .count()
            >= 2 * N_STEPS
    });
    let finished = second.finish(60 * S);
    assert!(finished.status.success(), "stderr:\n{}", finished.stderr);
    assert!(complete, "the second controller's episodes did not arrive");
    let fresh: Vec<Transition> = after
        .transitions
        .into_iter()
        .filter(|t| t.run_id != killed_run)
        .collect();
    check_episode(0, &fresh[..N_STEPS]);
    check_episode(1, &fresh[N_STEPS..]);
}
