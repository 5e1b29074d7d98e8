//! Training end to end: the real `learner serve` and `rt-controller train --lockstep`
//! (simulator) as two processes under a unique prefix, with PPO settings small enough for an
//! update every two episodes, and this test as a third party on their services. Transitions
//! flow, every update publishes the next policy version, each episode is played by a single
//! policy and versions never go back, Ctrl-C stops both processes with status 0 (the learner
//! saving a checkpoint), and nothing of the run is left in iceoryx2 afterwards.

use std::path::Path;
use std::process::Command;

use integration_tests::child::Running;
use integration_tests::learner::Received;
use integration_tests::observer::{Observer, files_naming, nodes_still_listed, services_under};
use integration_tests::{controller_binary, learner_binary, unique_prefix};
use rt_controller::clock::{Clock, MonotonicClock};
use shared::episode_log::{EpisodeLogReader, LogRecord};
use shared::msg::Transition;
use shared::policy::PolicyFile;
use shared::provenance::{Provenance, settings_hash};

const S: u64 = 1_000_000_000;
/// Settings both processes read: no warm start, a rollout of two 50-step episodes, a small
/// network.
const CONFIG: &str = "[warm_start]\nenabled = false\n[ppo]\nn_steps = 100\nminibatch_size = 50\nupdate_epochs = 2\nhidden = [32, 32]\n";
/// The test stops both processes once an episode played by this version has arrived, so at
/// least `STOP_AT_VERSION - 1` updates have happened.
const STOP_AT_VERSION: u64 = 5;
/// Longest wait for anything; only a failing run comes near it.
const TIMEOUT_NS: u64 = 180 * S;

/// The rows of a CSV file with a header, split at commas; the header must start with `first`.
fn csv_rows(path: &Path, first: &str) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().expect("a header line");
    assert!(header.starts_with(first), "{}: {header}", path.display());
    lines
        .map(|l| l.split(',').map(str::to_owned).collect())
        .collect()
}

/// Receives until an episode played by `version` has been summarised (true), a child has
/// exited or [`TIMEOUT_NS`] has passed (false).
fn receive_until_version(
    observer: &Observer,
    received: &mut Received,
    version: u64,
    children: &mut [&mut Running],
) -> bool {
    let mut clock = MonotonicClock;
    let give_up_ns = clock.now_ns() + TIMEOUT_NS;
    loop {
        observer.receive(received);
        if received
            .summaries
            .iter()
            .any(|s| s.policy_version >= version)
        {
            return true;
        }
        let now_ns = clock.now_ns();
        if now_ns >= give_up_ns || children.iter_mut().any(|c| c.try_status().is_some()) {
            return false;
        }
        clock.sleep_until_ns(now_ns + 2_000_000);
    }
}

/// The transitions cut into episodes (consecutive runs of one episode number), each checked to
/// hold its steps in order and a single policy version; returns `(episode, version)` each.
fn episode_versions(transitions: &[Transition]) -> Vec<(u32, u64)> {
    transitions
        .chunk_by(|a, b| a.episode == b.episode)
        .map(|episode| {
            let first = episode[0];
            for (k, t) in episode.iter().enumerate() {
                assert_eq!(t.step as usize, k, "episode {}", first.episode);
                assert_eq!(
                    t.policy_version, first.policy_version,
                    "episode {} switched policies at step {k}",
                    first.episode
                );
            }
            (first.episode, first.policy_version)
        })
        .collect()
}

#[test]
fn learner_and_controller_train_in_lockstep_stop_on_ctrl_c_and_leave_nothing_behind() {
    let prefix = unique_prefix("train-e2e");
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let config = dir.path().join("e2e.toml");
    std::fs::write(&config, CONFIG).unwrap();
    // Built before anything starts, so no timeout below includes a build.
    let (learner_exe, controller_exe) = (learner_binary(), controller_binary());

    // Subscribed before the controller starts: every transition reaches the observer too.
    let observer = Observer::open(&prefix);
    let mut learner = Running::spawn(
        Command::new(learner_exe)
            .args(["serve", "--prefix", &prefix, "--config"])
            .arg(&config)
            .arg("--run-dir")
            .arg(&run_dir)
            .env("RAYON_NUM_THREADS", "1"),
    );
    let mut controller = Running::spawn(
        Command::new(controller_exe)
            .args(["train", "--lockstep", "--seed", "3", "--prefix", &prefix])
            .arg("--config")
            .arg(&config)
            .arg("--run-dir")
            .arg(&run_dir),
    );
    let mut received = Received::default();
    let reached = receive_until_version(
        &observer,
        &mut received,
        STOP_AT_VERSION,
        &mut [&mut learner, &mut controller],
    );
    let resources = observer.resources();

    // Ctrl-C in a terminal signals both processes at once (a process that already exited, a
    // failure reported below with its stderr, is left alone).
    for child in [&mut controller, &mut learner] {
        if child.try_status().is_none() {
            child.signal(libc::SIGINT);
        }
    }
    let controller = controller.finish(60 * S);
    let learner = learner.finish(60 * S);
    controller.assert_exited_zero("controller");
    learner.assert_exited_zero("learner");
    assert!(
        reached,
        "no episode of policy version {STOP_AT_VERSION} arrived; episodes and versions {:?}",
        episode_versions(&received.transitions)
    );
    assert_eq!(resources.services.len(), 5, "{resources:?}");
    assert!(resources.nodes.len() >= 2, "{resources:?}");
    assert!(!resources.ports.is_empty(), "{resources:?}");
    observer.receive(&mut received);

    // Every update published the next version: 2, 3, ... (the initial policy is 1); the last
    // one is in the checkpoint the learner saved on its way out.
    let updates = csv_rows(&run_dir.join("updates.csv"), "update,policy_version");
    assert!(updates.len() as u64 >= STOP_AT_VERSION - 1, "{updates:?}");
    for (k, row) in updates.iter().enumerate() {
        let k = k as u64;
        assert_eq!(row[0].parse::<u64>().unwrap(), k + 1, "{row:?}");
        assert_eq!(row[1].parse::<u64>().unwrap(), k + 2, "{row:?}");
    }
    let last_update = updates.len();
    assert!(
        run_dir
            .join(format!("checkpoints/update-{last_update:06}/manifest.json"))
            .is_file(),
        "no final checkpoint; learner stderr:\n{}",
        learner.stderr
    );
    let final_version = last_update as u64 + 1;

    // Each episode was played by one policy, from the learner's first on; versions only ever
    // step up by one, since in lockstep the controller waits for each new one.
    let episodes = episode_versions(&received.transitions);
    assert_eq!(episodes[0], (0, 1));
    for pair in episodes.windows(2) {
        let ((e0, v0), (e1, v1)) = (pair[0], pair[1]);
        assert_eq!(e1, e0 + 1, "episodes {e0} then {e1}");
        assert!(v1 == v0 || v1 == v0 + 1, "episode {e0}: v{v0}, {e1}: v{v1}");
    }
    let last_played = episodes[episodes.len() - 1].1;
    assert!((STOP_AT_VERSION..=final_version).contains(&last_played));
    // The controller swaps after every episode, the last one too, so it may end holding a
    // version it never played.
    let held = controller
        .stdout
        .iter()
        .find_map(|l| l.split_once("stopped; policy version "))
        .and_then(|(_, rest)| rest.split(';').next()?.parse::<u64>().ok());
    assert!(
        held.is_some_and(|v| v == last_played || (v == last_played + 1 && v <= final_version)),
        "held {held:?} after playing {last_played}; stdout {:?}",
        controller.stdout.last()
    );
    let summarised: Vec<(u32, u64)> = received
        .summaries
        .iter()
        .map(|s| (s.episode, s.policy_version))
        .collect();
    assert_eq!(summarised, episodes);

    // The observer received exactly what the controller published (its episode log), and the
    // learner logged the same episodes, up to those still in flight when it stopped.
    let log = EpisodeLogReader::read(&run_dir.join("episodes.log")).unwrap();
    let logged: Vec<(u32, u32, u64)> = log
        .records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Transition(t) => Some((t.episode, t.step, t.policy_version)),
            LogRecord::Summary(_) => None,
        })
        .collect();
    let observed: Vec<(u32, u32, u64)> = received
        .transitions
        .iter()
        .map(|t| (t.episode, t.step, t.policy_version))
        .collect();
    assert_eq!(logged, observed);
    let learned: Vec<(u32, u64)> = csv_rows(&run_dir.join("episodes.csv"), "run_id,episode")
        .iter()
        .map(|row| (row[1].parse().unwrap(), row[2].parse().unwrap()))
        .collect();
    assert!(learned.len() >= 2 * (STOP_AT_VERSION as usize - 1));
    assert_eq!(learned[..], summarised[..learned.len()]);

    // The directory names the code, settings and seed that made it: one record per program,
    // and the policy file carries the learner's.
    let records = Provenance::read_dir_records(&run_dir).unwrap();
    let record = |program: &str| {
        let mine: Vec<&Provenance> = records.iter().filter(|r| r.program == program).collect();
        assert_eq!(mine.len(), 1, "{records:?}");
        mine[0].clone()
    };
    let this_build = Provenance::of_this_build("learner", "", 0);
    for (program, settings_file) in [
        ("rt-controller", "controller.toml"),
        ("learner", "settings.toml"),
    ] {
        let text = std::fs::read_to_string(run_dir.join(settings_file)).unwrap();
        let found = record(program);
        assert_eq!(found.settings_hash, settings_hash(&text), "{program}");
        assert_eq!(found.git_commit, this_build.git_commit, "{program}");
        assert_eq!(found.code_version, this_build.code_version, "{program}");
    }
    assert_eq!(record("rt-controller").seed, 3);
    let policy = PolicyFile::load(run_dir.join("policy.bin")).unwrap();
    assert_eq!(policy.provenance, Some(record("learner")));

    // Both processes removed their nodes and ports; once the observer has gone too, the
    // services and every file named after the run's ids are gone.
    assert_eq!(nodes_still_listed(&resources.nodes), Vec::<u128>::new());
    let attached = observer.resources();
    assert!(
        attached.nodes.is_empty() && attached.ports.is_empty(),
        "{attached:?}"
    );
    drop(observer);
    assert_eq!(services_under(&prefix), Vec::<String>::new());
    assert_eq!(
        files_naming(&resources.ids()),
        Vec::<std::path::PathBuf>::new()
    );
}
