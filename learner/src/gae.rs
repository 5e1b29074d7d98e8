//! Generalised advantage estimation over one episode: [`compute_gae`].
//!
//! CleanRL's reversed loop, per episode:
//! `delta_t = r_t + gamma * V(s_{t+1}) - V(s_t)`, `A_t = delta_t + gamma * lambda * A_{t+1}`,
//! `R_t = A_t + V(s_t)`. The value after the last step is `last_value`: 0 when the episode end is
//! terminal (a 1 s clip has nothing after it), or a bootstrap value in paper mode.

/// Advantages and returns of one episode, written into `advantages` and `returns`.
///
/// `rewards`, `values`, `advantages` and `returns` have one entry per step and the same length.
pub fn compute_gae(
    rewards: &[f32],
    values: &[f32],
    last_value: f32,
    gamma: f32,
    lambda: f32,
    advantages: &mut [f32],
    returns: &mut [f32],
) {
    debug_assert_eq!(rewards.len(), values.len());
    debug_assert_eq!(rewards.len(), advantages.len());
    debug_assert_eq!(rewards.len(), returns.len());
    let mut next_value = last_value;
    let mut next_advantage = 0.0f32;
    for t in (0..rewards.len()).rev() {
        let delta = rewards[t] + gamma * next_value - values[t];
        next_advantage = delta + gamma * lambda * next_advantage;
        advantages[t] = next_advantage;
        returns[t] = next_advantage + values[t];
        next_value = values[t];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The textbook definition: `A_t = Σ_k (gamma lambda)^k delta_{t+k}`, computed forwards in f64.
    fn naive_gae(rewards: &[f32], values: &[f32], last: f32, gamma: f64, lambda: f64) -> Vec<f64> {
        let n = rewards.len();
        let v = |t: usize| {
            if t == n {
                f64::from(last)
            } else {
                f64::from(values[t])
            }
        };
        let delta: Vec<f64> = (0..n)
            .map(|t| f64::from(rewards[t]) + gamma * v(t + 1) - v(t))
            .collect();
        (0..n)
            .map(|t| {
                (t..n)
                    .map(|k| (gamma * lambda).powi((k - t) as i32) * delta[k])
                    .sum()
            })
            .collect()
    }

    fn run(rewards: &[f32], values: &[f32], last: f32, gamma: f32, lambda: f32) -> (Vec<f32>, Vec<f32>) {
        let mut adv = vec![0.0; rewards.len()];
        let mut ret = vec![0.0; rewards.len()];
        compute_gae(rewards, values, last, gamma, lambda, &mut adv, &mut ret);
        (adv, ret)
    }

    #[test]
    fn gae_matches_the_naive_sum_on_random_episodes() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..50 {
            let n = rng.random_range(1..80);
            let rewards: Vec<f32> = (0..n).map(|_| rng.random_range(-2.0..2.0)).collect();
            let values: Vec<f32> = (0..n).map(|_| rng.random_range(-5.0..5.0)).collect();
            let last = if rng.random_bool(0.5) { 0.0 } else { rng.random_range(-5.0..5.0) };
            let (adv, ret) = run(&rewards, &values, last, 0.99, 0.95);
            let expected = naive_gae(&rewards, &values, last, 0.99, 0.95);
            for t in 0..n {
                assert!((f64::from(adv[t]) - expected[t]).abs() < 1e-3, "t={t}");
                assert!((ret[t] - adv[t] - values[t]).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn terminal_end_uses_no_value_after_the_last_step() {
        let (adv, _) = run(&[1.0], &[0.25], 0.0, 0.99, 0.95);
        assert_eq!(adv, vec![0.75]);
    }

    #[test]
    fn bootstrap_adds_the_discounted_last_value_to_the_last_step() {
        let (terminal, _) = run(&[1.0, 2.0], &[0.5, 0.5], 0.0, 0.9, 1.0);
        let (boot, _) = run(&[1.0, 2.0], &[0.5, 0.5], 10.0, 0.9, 1.0);
        assert!((boot[1] - terminal[1] - 9.0).abs() < 1e-5);
        assert!((boot[0] - terminal[0] - 8.1).abs() < 1e-5);
    }

    #[test]
    fn lambda_one_gives_discounted_return_minus_value() {
        let (adv, ret) = run(&[1.0, 1.0, 1.0], &[0.0, 0.0, 0.0], 0.0, 0.5, 1.0);
        assert_eq!(ret, vec![1.75, 1.5, 1.0]);
        assert_eq!(adv, ret);
    }

    #[test]
    fn lambda_zero_gives_one_step_td_error() {
        let (adv, _) = run(&[1.0, 2.0], &[3.0, 4.0], 0.0, 0.5, 0.0);
        assert_eq!(adv, vec![1.0 + 0.5 * 4.0 - 3.0, 2.0 - 4.0]);
    }
}
