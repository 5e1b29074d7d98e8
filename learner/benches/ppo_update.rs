//! One PPO update of the paper-sized actor-critic (observation 6, separate 2 × 128 ReLU MLPs).
//!
//! - `update_2000x10x40`: the paper's update, 40 episodes × 50 steps, 10 epochs, minibatch 40
//!   (500 Adam steps).
//! - `update_2048x10x64`: CleanRL's and SB3's default, 2048 transitions, 10 epochs, minibatch 64
//!   (320 Adam steps), here 32 episodes × 64 steps.
//!
//! Each iteration is a whole `Trainer::update`: normaliser update, critic pass and GAE over the
//! rollout, then every minibatch's forward, backward, global gradient clipping and Adam step.
//! Every PPO setting is pinned here, none taken from a preset, so a changed default cannot
//! change what is timed; in particular `target_kl = 0` and a constant step size, so no update
//! stops early or changes its epochs. Before timing, one update is checked to take every Adam
//! step (500 and 320). Run with `cargo bench -p learner --bench ppo_update`.

use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use learner::rollout::Rollout;
use learner::synthetic::TargetTask;
use learner::trainer::Trainer;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use shared::config::ppo::{LrSchedule, PpoSettings};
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

/// The timed settings: the paper's network and update, every key written out.
fn settings(n_steps: usize, minibatch_size: usize) -> PpoSettings {
    PpoSettings {
        seed: 1,
        learning_rate: 3e-4,
        lr_schedule: LrSchedule::Constant,
        kl_adaptive_target: 0.01,
        adam_eps: 1e-5,
        hidden: [128, 128],
        activation: Activation::Relu,
        orthogonal_init: true,
        zero_initial_actor_output: false,
        log_std_init: 0.0,
        log_std_min: -20.0,
        log_std_anneal_to: 0.0,
        log_std_anneal_transitions: 0,
        n_steps,
        minibatch_size,
        update_epochs: 10,
        gamma: 0.99,
        gae_lambda: 0.95,
        clip_coef: 0.2,
        vf_coef: 0.5,
        ent_coef: 0.0,
        max_grad_norm: 0.5,
        norm_adv: true,
        clip_vloss: false,
        target_kl: 0.0,
        bootstrap_last_value: false,
        normalize_obs: true,
        freeze_obs_stats_after_clone: false,
        noise_hold_steps: 1,
        max_policy_lag: 1,
        checkpoint_every_updates: 10,
    }
}

fn bench_update(c: &mut Criterion, id: &str, episodes: u32, steps: u32, minibatch: usize) {
    let data = rollout(episodes, steps);
    let settings = settings(data.n_transitions(), minibatch);
    let mut trainer = Trainer::new(&settings, 6);
    let expected_steps = 10 * data.n_transitions().div_ceil(minibatch);
    let stats = trainer.update(&data);
    assert_eq!(
        (stats.epochs, stats.optimizer_steps),
        (10, expected_steps),
        "{id}: an update must run every epoch and minibatch"
    );
    c.bench_function(id, |b| {
        b.iter(|| trainer.update(&data));
    });
}

fn ppo_update(c: &mut Criterion) {
    // 2000 transitions, minibatch 40: 10 x 50 = 500 Adam steps.
    bench_update(c, "update_2000x10x40", 40, 50, 40);
    // 2048 transitions, minibatch 64: 10 x 32 = 320 Adam steps.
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
