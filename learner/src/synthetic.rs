//! A tiny synthetic task that speaks the controller's message type: [`TargetTask`].
//!
//! Each step the agent sees `[phase, previous action, 0, …]` and is paid `-(action - target)^2`;
//! an episode is `n_steps` steps. The optimum is to output `target` at every step, so a working PPO
//! raises the return within a few updates (CleanRL's smoke-test idea). The episodes are real
//! [`Transition`]s, so the same code paths (rollout, update, IPC) run on them as on the hand's data.
//! Used by the smoke test, the benchmark and the two-process test.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use shared::msg::{OBS_MAX, Transition};
use shared::policy::log_prob;

/// Reward `-(action - target)^2` per step, episodes of `n_steps`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetTask {
    /// The action that earns the most (0 reward).
    pub target: f32,
    /// Steps per episode.
    pub n_steps: u32,
    /// Observation length (at least 2, at most `OBS_MAX`).
    pub obs_dim: usize,
}

impl TargetTask {
    /// Plays one episode with a Gaussian policy of mean `mean(obs)` and log-std `log_std`,
    /// drawing the noise from `rng`; the transitions carry `policy_version` and the behaviour
    /// log-probabilities.
    pub fn play(
        &self,
        episode: u32,
        policy_version: u64,
        mean: &mut dyn FnMut(&[f32]) -> f32,
        log_std: f32,
        rng: &mut ChaCha8Rng,
    ) -> Vec<Transition> {
        let std = log_std.exp();
        let mut previous_action = 0.0f32;
        (0..self.n_steps)
            .map(|step| {
                let mut obs = [0.0f32; OBS_MAX];
                obs[0] = step as f32 / self.n_steps as f32;
                obs[1] = previous_action;
                let mu = mean(&obs[..self.obs_dim]);
                let z: f32 = rng.sample(StandardNormal);
                let action = mu + std * z;
                previous_action = action;
                Transition {
                    run_id: 1,
                    policy_version,
                    episode,
                    step,
                    n_steps: self.n_steps,
                    obs_len: self.obs_dim as u32,
                    obs,
                    action,
                    log_prob: log_prob(action, mu, log_std),
                    commanded_rad: action,
                    reward: -(action - self.target).powi(2),
                    reward_amp: -(action - self.target).powi(2),
                    done: u8::from(step + 1 == self.n_steps),
                    ..Transition::default()
                }
            })
            .collect()
    }
}

/// Two episodes of a 50-step task of 6 observations aiming at `target`, played at policy version
/// 1 by a zero-mean, unit-std policy with noise seeded by `seed`: a rollout for the learner's tests.
#[cfg(test)]
pub(crate) fn zero_policy_rollout(target: f32, seed: u64) -> crate::rollout::Rollout {
    use rand::SeedableRng;
    let task = TargetTask {
        target,
        n_steps: 50,
        obs_dim: 6,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let episodes: Vec<_> = (0..2)
        .map(|e| task.play(e, 1, &mut |_| 0.0, 0.0, &mut rng))
        .collect();
    crate::rollout::Rollout::from_episodes(6, episodes).expect("two complete episodes")
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn episode_is_complete_and_rewards_are_negative_squared_errors() {
        let sut = TargetTask {
            target: 0.5,
            n_steps: 50,
            obs_dim: 6,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let ep = sut.play(3, 2, &mut |_| 0.5, -20.0, &mut rng);
        assert_eq!(ep.len(), 50);
        assert!(ep[49].is_done() && !ep[48].is_done());
        assert!(
            ep.iter()
                .all(|t| t.episode == 3 && t.policy_version == 2 && t.obs_len == 6)
        );
        assert!(ep.iter().all(|t| t.reward.abs() < 1e-12));
        assert_eq!(ep[10].obs[1], ep[9].action);
    }

    #[test]
    fn log_prob_is_that_of_the_gaussian_sample() {
        let sut = TargetTask {
            target: 0.0,
            n_steps: 3,
            obs_dim: 2,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let log_std = -0.3f32;
        for t in sut.play(0, 1, &mut |_| 0.2, log_std, &mut rng) {
            let z = (t.action - 0.2) / log_std.exp();
            let expected = -0.5 * z * z - log_std - 0.5 * (2.0 * std::f32::consts::PI).ln();
            assert!((t.log_prob - expected).abs() < 1e-5);
        }
    }
}
