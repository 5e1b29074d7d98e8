//! The learner binary in its own process, driven over iceoryx2 by this test acting as the controller.
//!
//! The test opens the services with `shared::msg::services` (as the controller does), starts
//! `learner serve` with a unique service prefix, and plays synthetic episodes with whatever weights
//! the learner publishes. It checks that the weights pass the controller's checks, load into
//! `PolicyWeights`, and that the version grows by exactly one per update; and that Ctrl-C makes the
//! learner save a checkpoint and exit 0.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::time::Duration;

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use learner::clock::monotonic_ns;
use learner::synthetic::TargetTask;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use shared::msg::services::{self, TRANSITIONS_BUFFER_DEFAULT};
use shared::msg::{EpisodeSummary, WeightsHeader};
use shared::policy::{Activation, PolicyLayout, PolicyScratch, PolicyWeights, validate_weights};

/// How long the test waits for the learner before it fails.
const TIMEOUT_NS: u64 = 120_000_000_000;
/// PPO settings small enough for a quick update: 2 episodes of 50 steps per rollout.
const CONFIG: &str = "[ppo]\nn_steps = 100\nminibatch_size = 50\nupdate_epochs = 2\nhidden = [32, 32]\n";
/// The layout those settings give for the paper's 6-number observation.
const LAYOUT: PolicyLayout = PolicyLayout {
    obs_dim: 6,
    hidden: [32, 32],
    activation: Activation::Tanh,
};

/// Kills the learner if the test fails before it exits.
struct ChildGuard(Option<Child>);

impl ChildGuard {
    fn wait(&mut self) -> ExitStatus {
        let child = self.0.as_mut().expect("the learner was started");
        let deadline = monotonic_ns() + TIMEOUT_NS;
        loop {
            if let Some(status) = child.try_wait().unwrap() {
                self.0 = None;
                return status;
            }
            assert!(monotonic_ns() < deadline, "the learner did not exit");
            std::thread::yield_now();
        }
    }

    fn pid(&self) -> i32 {
        self.0.as_ref().map_or(0, |c| c.id() as i32)
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if let Some(child) = self.0.as_mut() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// The controller's side of the services.
struct Controller {
    node: Node<ipc::Service>,
    weights: Subscriber<ipc::Service, [f32], WeightsHeader>,
    transitions: iceoryx2::port::publisher::Publisher<ipc::Service, shared::msg::Transition, ()>,
    episodes: iceoryx2::port::publisher::Publisher<ipc::Service, EpisodeSummary, ()>,
    ready: iceoryx2::port::notifier::Notifier<ipc::Service>,
}

impl Controller {
    fn open(prefix: &str) -> Self {
        let node = services::node::<ipc::Service>("test-controller").unwrap();
        let weights = services::weights(&node, prefix)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let transitions = services::transitions(&node, prefix, TRANSITIONS_BUFFER_DEFAULT)
            .unwrap()
            .publisher_builder()
            .create()
            .unwrap();
        let episodes = services::episodes(&node, prefix)
            .unwrap()
            .publisher_builder()
            .create()
            .unwrap();
        let ready = services::transitions_ready(&node, prefix)
            .unwrap()
            .notifier_builder()
            .create()
            .unwrap();
        Self {
            node,
            weights,
            transitions,
            episodes,
            ready,
        }
    }

    /// The next weights message, checked as the controller checks it.
    fn next_weights(&self) -> (u64, PolicyWeights) {
        let deadline = monotonic_ns() + TIMEOUT_NS;
        loop {
            if let Some(sample) = self.weights.receive().unwrap() {
                let header = *sample.user_header();
                validate_weights(&header, sample.payload(), &LAYOUT).unwrap();
                let weights = PolicyWeights::new(LAYOUT, sample.payload().to_vec()).unwrap();
                return (header.version, weights);
            }
            assert!(monotonic_ns() < deadline, "no weights arrived");
            self.node.wait(Duration::from_millis(5)).unwrap();
        }
    }

    /// Plays `n` episodes with `weights` and publishes them with their summaries.
    fn play(&self, weights: &PolicyWeights, version: u64, first_episode: u32, n: u32) {
        let task = TargetTask {
            target: 0.5,
            n_steps: 50,
            obs_dim: LAYOUT.obs_dim,
        };
        let mut scratch = PolicyScratch::new(&LAYOUT);
        let mut rng = ChaCha8Rng::seed_from_u64(u64::from(first_episode));
        for e in first_episode..first_episode + n {
            let episode = task.play(
                e,
                version,
                &mut |obs| weights.mean_action(obs, &mut scratch).unwrap(),
                weights.log_std(),
                &mut rng,
            );
            for t in &episode {
                self.transitions.send_copy(*t).unwrap();
            }
            self.episodes
                .send_copy(EpisodeSummary {
                    run_id: 1,
                    policy_version: version,
                    episode: e,
                    n_steps: 50,
                    episode_return: episode.iter().map(|t| t.reward).sum(),
                    ..EpisodeSummary::default()
                })
                .unwrap();
            self.ready.notify().unwrap();
        }
    }
}

fn start_learner(prefix: &str, run_dir: &Path, extra: &[&str]) -> ChildGuard {
    let config = run_dir.with_extension("toml");
    std::fs::write(&config, CONFIG).unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_learner"))
        .args(["serve", "--run-dir"])
        .arg(run_dir)
        .arg("--config")
        .arg(&config)
        .args(["--prefix", prefix])
        .args(extra)
        .env("RAYON_NUM_THREADS", "1")
        .spawn()
        .unwrap();
    ChildGuard(Some(child))
}

fn data_rows(path: &PathBuf) -> usize {
    std::fs::read_to_string(path).unwrap().lines().count() - 1
}

#[test]
fn learner_process_trains_on_published_episodes_and_publishes_one_version_per_update() {
    let prefix = format!("test-{}-x", std::process::id());
    let controller = Controller::open(&prefix);
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let mut learner = start_learner(&prefix, &run_dir, &["--updates", "2"]);

    let (v1, w1) = controller.next_weights();
    assert_eq!(v1, 1, "the initial weights come first");
    controller.play(&w1, v1, 0, 2);
    let (v2, w2) = controller.next_weights();
    assert_eq!(v2, 2);
    assert_ne!(w2.params(), w1.params(), "an update changes the weights");
    controller.play(&w2, v2, 2, 2);
    let (v3, _) = controller.next_weights();
    assert_eq!(v3, 3);

    let status = learner.wait();
    assert!(status.success(), "learner exited with {status}");
    assert_eq!(data_rows(&run_dir.join("updates.csv")), 2);
    assert_eq!(data_rows(&run_dir.join("episodes.csv")), 4);
    assert!(run_dir.join("checkpoints/update-000002/manifest.json").is_file());
    assert!(run_dir.join("policy.bin").is_file());
}

#[test]
fn ctrl_c_saves_a_checkpoint_and_exits_zero() {
    let prefix = format!("test-{}-ctrlc", std::process::id());
    let controller = Controller::open(&prefix);
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let mut learner = start_learner(&prefix, &run_dir, &[]);

    let (version, _) = controller.next_weights();
    assert_eq!(version, 1);
    // SAFETY: kill(2) with a valid pid of our own child and a standard signal.
    assert_eq!(unsafe { libc::kill(learner.pid(), libc::SIGINT) }, 0);
    let status = learner.wait();
    assert!(status.success(), "learner exited with {status}");
    assert!(run_dir.join("checkpoints/update-000000/manifest.json").is_file());
}
