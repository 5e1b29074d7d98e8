//! CleanRL-style smoke run: PPO learns a tiny synthetic 1-D task in a few updates.
//!
//! The agent acts through the exported flat policy (`shared::policy`, what the controller runs),
//! the episodes travel as `Transition`s, and the learner trains on them: the whole data path
//! except iceoryx2. With a fixed seed the return must rise by a clear margin.

use learner::export::export;
use learner::rollout::Rollout;
use learner::synthetic::TargetTask;
use learner::trainer::Trainer;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use shared::config::ppo::{LrSchedule, PpoSettings};
use shared::policy::PolicyScratch;

const OBS_DIM: usize = 6;
const EPISODES_PER_UPDATE: u32 = 10;

/// Mean return of one rollout played by the trainer's exported policy.
fn play_rollout(
    trainer: &Trainer,
    task: &TargetTask,
    first_episode: u32,
    rng: &mut ChaCha8Rng,
) -> (Rollout, f32) {
    let weights = export(trainer).unwrap();
    let mut scratch = PolicyScratch::new(weights.layout());
    let version = trainer.counters().policy_version;
    let episodes: Vec<_> = (0..EPISODES_PER_UPDATE)
        .map(|e| {
            task.play(
                first_episode + e,
                version,
                &mut |obs| weights.mean_action(obs, &mut scratch).unwrap(),
                weights.log_std(),
                rng,
            )
        })
        .collect();
    let total: f32 = episodes.iter().flatten().map(|t| t.reward).sum();
    let rollout = Rollout::from_episodes(OBS_DIM, episodes).unwrap();
    (rollout, total / EPISODES_PER_UPDATE as f32)
}

/// Trains for eight updates of ten episodes; returns the mean return before each update and after
/// the last.
fn train(settings: &PpoSettings) -> (Vec<f32>, Trainer) {
    let task = TargetTask {
        target: 0.5,
        n_steps: 50,
        obs_dim: OBS_DIM,
    };
    let mut trainer = Trainer::new(settings, OBS_DIM);
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let mut returns = Vec::new();
    for update in 0..8 {
        let (rollout, mean_return) =
            play_rollout(&trainer, &task, update * EPISODES_PER_UPDATE, &mut rng);
        returns.push(mean_return);
        let stats = trainer.update(&rollout);
        assert!(stats.approx_kl.is_finite() && stats.value_loss.is_finite());
    }
    let (_, final_return) = play_rollout(&trainer, &task, 1000, &mut rng);
    returns.push(final_return);
    println!("mean episode return per update: {returns:?}");
    (returns, trainer)
}

/// A zero-mean, unit-std start earns about 50 × -(0.25 + 1) = -62.5 per episode; the return must
/// rise by at least 30 of that.
fn assert_learned(returns: &[f32]) {
    let (first, last) = (returns[0], returns[returns.len() - 1]);
    assert!(first < -40.0, "start {first}");
    assert!(
        last > first + 30.0,
        "return rose only from {first} to {last}"
    );
}

#[test]
fn ppo_raises_the_return_of_a_synthetic_target_task_within_a_few_updates() {
    // Every setting the bound depends on is pinned: a unit-std start at a constant step size.
    let (returns, trainer) = train(&PpoSettings {
        n_steps: 500,
        minibatch_size: 50,
        learning_rate: 3e-3,
        lr_schedule: LrSchedule::Constant,
        target_kl: 0.0,
        log_std_init: 0.0,
        log_std_anneal_transitions: 0,
        ..PpoSettings::default()
    });
    assert_learned(&returns);
    assert_eq!(trainer.counters().policy_version, 9);
}

#[test]
fn paper_mode_also_learns_the_synthetic_task() {
    // ReLU, PyTorch init, raw observations, bootstrapped episode ends, entropy bonus 0.01.
    let (returns, _) = train(&PpoSettings {
        n_steps: 500,
        minibatch_size: 50,
        learning_rate: 3e-3,
        ..PpoSettings::paper()
    });
    assert_learned(&returns);
}
