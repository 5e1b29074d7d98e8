//! One PPO update of the paper-sized actor-critic (observation 6, separate 2 × 128 ReLU MLPs).
//!
//! - `update_2000x10x40`: the paper's update, 40 episodes × 50 steps, 10 epochs, minibatch 40
//!   (500 Adam steps).
//! - `update_2048x10x64`: CleanRL's and SB3's default, 2048 transitions, 10 epochs, minibatch 64
//!   (320 Adam steps), here 32 episodes × 64 steps.
//!
//! Each iteration is a whole `Trainer::update`: normaliser update, critic pass and GAE over the
//! rollout, then every minibatch's forward, backward, global gradient clipping and Adam step.
//! Run with `cargo bench -p learner --bench ppo_update`.

use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use learner::rollout::Rollout;
use learner::synthetic::TargetTask;
use learner::trainer::Trainer;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use shared::config::ppo::PpoSettings;
use shared::policy::Activation;

/// A rollout of `episodes` × `steps` transitions from a fixed Gaussian policy.
fn rollout(episodes: u32, steps: u32) -> Rollout {
    let task = TargetTask {
        target: 0.5,
        n_steps: steps,
        obs_dim: 6,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let data: Vec<_> = (0..episodes)
        .map(|e| task.play(e, 1, &mut |obs| 0.2 * obs[0], 0.0, &mut rng))
        .collect();
    Rollout::from_episodes(6, data).expect("synthetic episodes are complete")
}

fn bench_update(c: &mut Criterion, id: &str, episodes: u32, steps: u32, minibatch: usize) {
    let data = rollout(episodes, steps);
    let settings = PpoSettings {
        n_steps: data.n_transitions(),
        minibatch_size: minibatch,
        update_epochs: 10,
        hidden: [128, 128],
        activation: Activation::Relu,
        ..PpoSettings::default()
    };
    let mut trainer = Trainer::new(&settings, 6);
    c.bench_function(id, |b| {
        b.iter(|| trainer.update(&data));
    });
}

fn ppo_update(c: &mut Criterion) {
    bench_update(c, "update_2000x10x40", 40, 50, 40);
    bench_update(c, "update_2048x10x64", 32, 64, 64);
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_secs(2))
        .measurement_time(Duration::from_secs(12));
    targets = ppo_update
}
criterion_main!(benches);
