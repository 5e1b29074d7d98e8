//! One PPO update in the order of the paper's Algorithm 1 and CleanRL's `ppo_continuous_action.py`:
//! [`PpoBatch::prepare`] (normalise, value, GAE) then [`update`] (epochs × minibatches of clipped
//! surrogate + value loss − entropy bonus, then global gradient clipping and Adam in
//! [`FusedAdam`]), giving [`UpdateStats`].
//!
//! Conventions, where PPO implementations differ:
//! - The value loss is the plain mean squared error, weighted by `vf_coef` (SB3 and the paper's code;
//!   CleanRL halves it first). With `clip_vloss` it is CleanRL's clipped form.
//! - The entropy term is a bonus: `loss = pg_loss - ent_coef * entropy + vf_coef * v_loss`. (The
//!   paper's code added it with the opposite sign, which penalises exploration; that bug is not
//!   reproduced, even in paper mode.)
//! - Advantages are normalised per minibatch with the unbiased standard deviation + 1e-8 (CleanRL);
//!   a one-sample minibatch is left unnormalised.
//! - Logged losses are those of the last minibatch, `clipfrac` is the mean over all minibatches, and
//!   `approx_kl` is the `(ratio - 1) - log ratio` estimator (CleanRL).
//! - With a positive `target_kl`, the remaining epochs are skipped once the last minibatch's `approx_kl`
//!   exceeds it (CleanRL's check, once per epoch).

use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::{Device, Int, Tensor, TensorData};
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use shared::config::ppo::{LR_ADAPTIVE_MAX, LR_ADAPTIVE_MIN, LrSchedule, PpoSettings};

use crate::adam::FusedAdam;
use crate::gae::compute_gae;
use crate::model::ActorCritic;
use crate::normalizer::ObsNormalizer;
use crate::rollout::Rollout;

/// Added to the advantages' standard deviation before dividing.
const ADV_EPS: f32 = 1e-8;

/// A rollout flattened into tensors, with advantages and returns: everything the epochs read.
#[derive(Debug, Clone)]
pub struct PpoBatch {
    /// Normalised observations, `[n, obs_dim]`.
    pub obs: Tensor<2>,
    /// Behaviour actions, `[n]`.
    pub actions: Tensor<1>,
    /// Behaviour log-probabilities, `[n]`.
    pub log_probs: Tensor<1>,
    /// GAE advantages, `[n]`.
    pub advantages: Tensor<1>,
    /// Value targets `A + V`, `[n]`.
    pub returns: Tensor<1>,
    /// Values of the critic before the update, `[n]`.
    pub values: Tensor<1>,
    /// `values` on the host, for the explained variance.
    pub values_host: Vec<f32>,
    /// `returns` on the host, for the explained variance.
    pub returns_host: Vec<f32>,
    /// Mean undiscounted return of the rollout's episodes.
    pub mean_episode_return: f32,
    /// Number of transitions.
    pub len: usize,
    /// Number of episodes.
    pub n_episodes: usize,
}

impl PpoBatch {
    /// Flattens `rollout`, normalising observations with `normalizer` (already updated from it),
    /// evaluating the critic of `model` once on every observation and running GAE per episode.
    ///
    /// The episode end is terminal unless `settings.bootstrap_last_value`, where the critic's value
    /// of the episode's last observation stands in for the unobserved state after the last step.
    pub fn prepare(
        rollout: &Rollout,
        normalizer: &ObsNormalizer,
        model: &ActorCritic,
        settings: &PpoSettings,
        device: &Device,
    ) -> Self {
        let episodes = rollout.episodes();
        let steps = || episodes.iter().flatten();
        let len = rollout.n_transitions();
        let obs_dim = rollout.obs_dim();
        let obs_host = normalizer.normalize_rows(steps().map(|t| t.observation()));
        let obs = Tensor::<2>::from_data(TensorData::new(obs_host, [len, obs_dim]), device);

        let critic = model.valid();
        let values_host = critic
            .value(obs.clone().inner())
            .into_data()
            .try_to_vec::<f32>()
            .unwrap_or_default();

        let rewards: Vec<f32> = steps().map(|t| t.reward).collect();
        let mut advantages = vec![0.0f32; len];
        let mut returns = vec![0.0f32; len];
        let mut start = 0;
        let mut return_sum = 0.0f64;
        for ep in episodes {
            let end = start + ep.len();
            let values = &values_host[start..end];
            let last_value = if settings.bootstrap_last_value {
                values.last().copied().unwrap_or(0.0)
            } else {
                0.0
            };
            compute_gae(
                &rewards[start..end],
                values,
                last_value,
                settings.gamma as f32,
                settings.gae_lambda as f32,
                &mut advantages[start..end],
                &mut returns[start..end],
            );
            return_sum += rewards[start..end]
                .iter()
                .map(|r| f64::from(*r))
                .sum::<f64>();
            start = end;
        }

        let vector = |v: Vec<f32>| Tensor::<1>::from_data(TensorData::new(v, [len]), device);
        Self {
            obs,
            actions: vector(steps().map(|t| t.action).collect()),
            log_probs: vector(steps().map(|t| t.log_prob).collect()),
            advantages: vector(advantages),
            returns: vector(returns.clone()),
            values: vector(values_host.clone()),
            values_host,
            returns_host: returns,
            mean_episode_return: (return_sum / episodes.len().max(1) as f64) as f32,
            len,
            n_episodes: episodes.len(),
        }
    }
}

/// What one update did, under CleanRL's metric names (see [`crate::metrics`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UpdateStats {
    /// `losses/policy_loss`: clipped surrogate loss of the last minibatch.
    pub policy_loss: f32,
    /// `losses/value_loss`: value loss of the last minibatch (mean squared error).
    pub value_loss: f32,
    /// `losses/entropy`: entropy of the action distribution at the last minibatch.
    pub entropy: f32,
    /// `losses/old_approx_kl`: `mean(-log ratio)` of the last minibatch.
    pub old_approx_kl: f32,
    /// `losses/approx_kl`: `mean((ratio - 1) - log ratio)` of the last minibatch.
    pub approx_kl: f32,
    /// `losses/clipfrac`: fraction of samples whose ratio left the clip range, over all minibatches.
    pub clipfrac: f32,
    /// `losses/explained_variance`: `1 - Var(returns - values) / Var(returns)` before the update.
    pub explained_variance: f32,
    /// `losses/grad_norm`: mean global gradient norm before clipping, over all minibatches.
    pub grad_norm: f32,
    /// `charts/learning_rate`: the step size at the update's end.
    pub learning_rate: f32,
    /// `charts/episodic_return`: mean undiscounted return of the rollout's episodes.
    pub mean_episode_return: f32,
    /// Transitions trained on.
    pub n_transitions: usize,
    /// Episodes trained on.
    pub n_episodes: usize,
    /// Epochs run (fewer than configured after a KL early stop).
    pub epochs: usize,
    /// Adam steps taken.
    pub optimizer_steps: usize,
}

/// The scalar losses of one minibatch, as tensors of shape `[1]`.
#[derive(Debug, Clone)]
pub struct MinibatchLosses {
    /// Total loss to differentiate.
    pub total: Tensor<1>,
    /// Clipped surrogate loss.
    pub policy: Tensor<1>,
    /// Value loss.
    pub value: Tensor<1>,
    /// Entropy of the action distribution.
    pub entropy: Tensor<1>,
    /// `mean(-log ratio)`.
    pub old_approx_kl: Tensor<1>,
    /// `mean((ratio - 1) - log ratio)`.
    pub approx_kl: Tensor<1>,
    /// Fraction of clipped ratios.
    pub clipfrac: Tensor<1>,
}

/// The clipped surrogate loss `mean(max(-A r, -A clip(r, 1 - c, 1 + c)))`.
///
/// # Shapes
/// - `ratio`, `advantages`: `[batch]`
/// - output: `[1]`
pub fn clipped_surrogate(ratio: Tensor<1>, advantages: Tensor<1>, clip_coef: f32) -> Tensor<1> {
    let unclipped = -advantages.clone() * ratio.clone();
    let clipped = -advantages * ratio.clamp(1.0 - clip_coef, 1.0 + clip_coef);
    unclipped.max_pair(clipped).mean()
}

/// The value loss: mean squared error, or with `clip` CleanRL's
/// `mean(max((v - R)^2, (v_old + clip(v - v_old, -c, c) - R)^2))`.
///
/// # Shapes
/// - `values`, `old_values`, `returns`: `[batch]`
/// - output: `[1]`
pub fn value_loss(
    values: Tensor<1>,
    old_values: Tensor<1>,
    returns: Tensor<1>,
    clip: Option<f32>,
) -> Tensor<1> {
    let unclipped = (values.clone() - returns.clone()).square();
    match clip {
        None => unclipped.mean(),
        Some(c) => {
            let clipped_values = old_values.clone() + (values - old_values).clamp(-c, c);
            let clipped = (clipped_values - returns).square();
            unclipped.max_pair(clipped).mean()
        }
    }
}

/// Advantages scaled to zero mean and unit (unbiased) standard deviation.
///
/// # Shapes
/// - `advantages`: `[batch]`, batch > 1
/// - output: `[batch]`
pub fn normalize_advantages(advantages: Tensor<1>) -> Tensor<1> {
    let (var, mean) = advantages.clone().var_mean(0);
    (advantages - mean) / var.sqrt().add_scalar(ADV_EPS)
}

/// Forward pass and losses of one minibatch.
pub fn minibatch_losses(
    model: &ActorCritic,
    batch: &PpoBatch,
    indices: Tensor<1, Int>,
    settings: &PpoSettings,
) -> MinibatchLosses {
    let clip = settings.clip_coef as f32;
    let take = |t: &Tensor<1>| t.clone().select(0, indices.clone());
    let obs = batch.obs.clone().select(0, indices.clone());
    let n = indices.dims()[0];

    let mean = model.action_mean(obs.clone());
    let new_log_prob = model.log_prob(mean, take(&batch.actions));
    let log_ratio = new_log_prob - take(&batch.log_probs);
    let ratio = log_ratio.clone().exp();

    let ratio_d = ratio.clone().detach();
    let log_ratio_d = log_ratio.detach();
    let old_approx_kl = log_ratio_d.clone().neg().mean();
    let approx_kl = ((ratio_d.clone().sub_scalar(1.0)) - log_ratio_d).mean();
    let clipfrac = ratio_d
        .sub_scalar(1.0)
        .abs()
        .greater_elem(clip)
        .float()
        .mean();

    let mut advantages = take(&batch.advantages);
    if settings.norm_adv && n > 1 {
        advantages = normalize_advantages(advantages);
    }
    let policy = clipped_surrogate(ratio, advantages, clip);
    let values = model.value(obs);
    let value = value_loss(
        values,
        take(&batch.values),
        take(&batch.returns),
        settings.clip_vloss.then_some(clip),
    );
    let entropy = model.entropy();
    let total = policy.clone() - entropy.clone().mul_scalar(settings.ent_coef)
        + value.clone().mul_scalar(settings.vf_coef);
    MinibatchLosses {
        total,
        policy,
        value,
        entropy,
        old_approx_kl,
        approx_kl,
        clipfrac,
    }
}

/// Runs the epochs and minibatches of one PPO update on `batch`, returning the updated model.
///
/// `rng` shuffles the transitions at the start of every epoch. `learning_rate` is the step size
/// to start from; with `lr_schedule = kl_adaptive` it is moved after every epoch by the epoch's
/// mean approximate KL and left where the update ended, for the next one.
pub fn update(
    mut model: ActorCritic,
    optimizer: &mut FusedAdam,
    batch: &PpoBatch,
    settings: &PpoSettings,
    rng: &mut ChaCha8Rng,
    learning_rate: &mut f64,
) -> (ActorCritic, UpdateStats) {
    let device = batch.obs.device();
    let mut order: Vec<i64> = (0..batch.len as i64).collect();
    let mut last: Option<MinibatchLosses> = None;
    let mut clipfrac_sum: Option<Tensor<1>> = None;
    let mut grad_norm_sum = 0.0f64;
    let mut stats = UpdateStats {
        mean_episode_return: batch.mean_episode_return,
        n_transitions: batch.len,
        n_episodes: batch.n_episodes,
        explained_variance: explained_variance(&batch.values_host, &batch.returns_host),
        ..UpdateStats::default()
    };

    for _ in 0..settings.update_epochs {
        order.shuffle(rng);
        let mut epoch_kl_sum: Option<Tensor<1>> = None;
        let mut epoch_minibatches = 0usize;
        for chunk in order.chunks(settings.minibatch_size) {
            let indices = Tensor::<1, Int>::from_data(
                TensorData::new(chunk.to_vec(), [chunk.len()]),
                &device,
            );
            let losses = minibatch_losses(&model, batch, indices, settings);
            let grads = GradientsParams::from_grads(losses.total.backward(), &model);
            let (updated, step) =
                optimizer.step(model, &grads, *learning_rate, settings.max_grad_norm);
            model = updated;
            grad_norm_sum += f64::from(step.grad_norm);
            stats.optimizer_steps += 1;
            epoch_minibatches += 1;
            clipfrac_sum = Some(add(clipfrac_sum.take(), losses.clipfrac.clone()));
            epoch_kl_sum = Some(add(epoch_kl_sum.take(), losses.approx_kl.clone()));
            last = Some(losses);
        }
        stats.epochs += 1;
        if settings.lr_schedule == LrSchedule::KlAdaptive
            && let Some(sum) = &epoch_kl_sum
        {
            let epoch_kl = f64::from(scalar(sum)) / epoch_minibatches.max(1) as f64;
            *learning_rate =
                adapt_learning_rate(*learning_rate, epoch_kl, settings.kl_adaptive_target);
        }
        if let Some(l) = last.as_ref()
            && settings.target_kl > 0.0
            && f64::from(scalar(&l.approx_kl)) > settings.target_kl
        {
            break;
        }
    }

    stats.learning_rate = *learning_rate as f32;
    if let Some(l) = last {
        stats.policy_loss = scalar(&l.policy);
        stats.value_loss = scalar(&l.value);
        stats.entropy = scalar(&l.entropy);
        stats.old_approx_kl = scalar(&l.old_approx_kl);
        stats.approx_kl = scalar(&l.approx_kl);
    }
    if let Some(sum) = clipfrac_sum {
        stats.clipfrac = scalar(&sum) / stats.optimizer_steps.max(1) as f32;
    }
    stats.grad_norm = (grad_norm_sum / stats.optimizer_steps.max(1) as f64) as f32;
    (model, stats)
}

/// rl_games' adaptive step: `lr / 1.5` when `kl` exceeds twice `target`, `lr * 1.5` when it
/// falls below half of it, within [`LR_ADAPTIVE_MIN`, `LR_ADAPTIVE_MAX`].
pub fn adapt_learning_rate(lr: f64, kl: f64, target: f64) -> f64 {
    let next = if kl > 2.0 * target {
        lr / 1.5
    } else if kl < 0.5 * target {
        lr * 1.5
    } else {
        lr
    };
    next.clamp(LR_ADAPTIVE_MIN, LR_ADAPTIVE_MAX)
}

/// `sum + value`, or `value` when there is no sum yet.
fn add(sum: Option<Tensor<1>>, value: Tensor<1>) -> Tensor<1> {
    match sum {
        Some(sum) => sum + value,
        None => value,
    }
}

/// The single value of a `[1]` tensor.
fn scalar(t: &Tensor<1>) -> f32 {
    t.clone().into_scalar::<f32>()
}

/// `1 - Var(returns - values) / Var(returns)`; NaN when the returns have no variance (CleanRL).
pub fn explained_variance(values: &[f32], returns: &[f32]) -> f32 {
    let var = |x: &mut dyn Iterator<Item = f64>| {
        let v: Vec<f64> = x.collect();
        let n = v.len().max(1) as f64;
        let mean = v.iter().sum::<f64>() / n;
        v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n
    };
    let var_y = var(&mut returns.iter().map(|r| f64::from(*r)));
    if var_y == 0.0 {
        return f32::NAN;
    }
    let var_res = var(&mut returns
        .iter()
        .zip(values)
        .map(|(r, v)| f64::from(*r) - f64::from(*v)));
    (1.0 - var_res / var_y) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ActorCriticConfig;
    use crate::synthetic::TargetTask;
    use rand::SeedableRng;

    fn t(v: &[f32]) -> Tensor<1> {
        Tensor::<1>::from_data(TensorData::new(v.to_vec(), [v.len()]), &Device::flex())
    }

    #[test]
    fn clipped_surrogate_matches_hand_computed_values() {
        // ratio 1.5, A = +1: min(1.5, 1.2) = 1.2 → loss -1.2
        // ratio 0.5, A = +1: min(0.5, 0.8) = 0.5 → loss -0.5
        // ratio 1.5, A = -2: min(-3.0, -2.4) = -3.0 → loss 3.0
        // ratio 0.5, A = -2: min(-1.0, -1.6) = -1.6 → loss 1.6
        // ratio 1.1, A = +3: inside the range → loss -3.3
        let got = clipped_surrogate(
            t(&[1.5, 0.5, 1.5, 0.5, 1.1]),
            t(&[1.0, 1.0, -2.0, -2.0, 3.0]),
            0.2,
        )
        .into_scalar::<f32>();
        let expected = (-1.2 - 0.5 + 3.0 + 1.6 - 3.3) / 5.0;
        assert!((got - expected).abs() < 1e-6, "{got} vs {expected}");
    }

    #[test]
    fn value_loss_is_mse_and_clipped_form_takes_the_worse_of_both() {
        let plain = value_loss(t(&[1.0, 3.0]), t(&[0.0, 0.0]), t(&[0.0, 1.0]), None);
        assert!((plain.into_scalar::<f32>() - (1.0 + 4.0) / 2.0).abs() < 1e-6);
        // v = 1.0, v_old = 0, R = 2: clipped v = 0.2 → (0.2-2)^2 = 3.24 > (1-2)^2 = 1
        let clipped = value_loss(t(&[1.0]), t(&[0.0]), t(&[2.0]), Some(0.2));
        assert!((clipped.into_scalar::<f32>() - 3.24).abs() < 1e-5);
    }

    #[test]
    fn normalized_advantages_have_zero_mean_and_unit_unbiased_std() {
        let got = normalize_advantages(t(&[1.0, 2.0, 3.0, 10.0]))
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let mean = got.iter().sum::<f32>() / 4.0;
        let var = got.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / 3.0;
        assert!(mean.abs() < 1e-6);
        assert!((var - 1.0).abs() < 1e-5);
    }

    #[test]
    fn explained_variance_is_one_for_perfect_values_and_nan_for_constant_returns() {
        assert_eq!(explained_variance(&[1.0, 2.0, 3.0], &[1.0, 2.0, 3.0]), 1.0);
        assert!((explained_variance(&[0.0, 0.0], &[1.0, -1.0])).abs() < 1e-6);
        assert!(explained_variance(&[1.0, 2.0], &[3.0, 3.0]).is_nan());
    }

    fn settings() -> PpoSettings {
        PpoSettings {
            n_steps: 100,
            minibatch_size: 50,
            hidden: [16, 16],
            ..PpoSettings::default()
        }
    }

    /// Two synthetic episodes played by a zero-mean policy, prepared for `settings`, with the model.
    fn batch(settings: &PpoSettings) -> (ActorCritic, PpoBatch) {
        let (model, batch, _) = batch_and_rollout(settings);
        (model, batch)
    }

    fn batch_and_rollout(settings: &PpoSettings) -> (ActorCritic, PpoBatch, Rollout) {
        let device = Device::flex().autodiff();
        let model = ActorCriticConfig::from_settings(settings, 2).init(&device);
        let task = TargetTask {
            target: 1.0,
            n_steps: 50,
            obs_dim: 2,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let episodes = (0..2).map(|e| task.play(e, 1, &mut |_| 0.0, 0.0, &mut rng));
        let rollout = Rollout::from_episodes(2, episodes).unwrap();
        let normalizer = ObsNormalizer::new(2, false);
        let batch = PpoBatch::prepare(&rollout, &normalizer, &model, settings, &device);
        (model, batch, rollout)
    }

    /// Entropy after one Adam step on the total loss of a batch whose advantages are all zero, so
    /// that only the entropy term can move the log-std.
    fn entropy_after_step(ent_coef: f64) -> (f32, f32) {
        let settings = PpoSettings {
            ent_coef,
            vf_coef: 0.0,
            norm_adv: false,
            learning_rate: 0.01,
            ..settings()
        };
        let (model, mut batch) = batch(&settings);
        batch.advantages = batch.advantages.zeros_like();
        let before = model.entropy().into_scalar::<f32>();
        let indices = Tensor::<1, Int>::arange(0..batch.len as i64, &batch.obs.device());
        let losses = minibatch_losses(&model, &batch, indices, &settings);
        let grads = GradientsParams::from_grads(losses.total.backward(), &model);
        let (model, _) = trainer_adam(&settings).step(model, &grads, settings.learning_rate, 1e9);
        (before, model.entropy().into_scalar::<f32>())
    }

    fn trainer_adam(settings: &PpoSettings) -> FusedAdam {
        crate::trainer::adam(settings)
    }

    #[test]
    fn a_step_on_the_entropy_bonus_alone_raises_entropy() {
        let (before, after) = entropy_after_step(0.5);
        assert!(after > before + 1e-3, "entropy {before} -> {after}");
    }

    #[test]
    fn without_the_entropy_bonus_and_advantages_entropy_stays() {
        let (before, after) = entropy_after_step(0.0);
        assert!((after - before).abs() < 1e-6, "entropy {before} -> {after}");
    }

    #[test]
    fn terminal_episodes_end_with_the_last_reward_as_return() {
        let (_, batch, rollout) = batch_and_rollout(&settings());
        // Last step of each episode: A = r - V, so the value target R = A + V is the reward alone.
        for (end, episode) in [(49, 0), (99, 1)] {
            let reward = rollout.episodes()[episode][49].reward;
            assert!(
                (batch.returns_host[end] - reward).abs() < 1e-5,
                "episode {episode}"
            );
        }
        let adv = batch
            .advantages
            .clone()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert!((adv[49] - (batch.returns_host[49] - batch.values_host[49])).abs() < 1e-5);
    }

    #[test]
    fn bootstrap_mode_adds_the_discounted_last_value() {
        let terminal = batch(&settings()).1;
        let boot = batch(&PpoSettings {
            bootstrap_last_value: true,
            ..settings()
        })
        .1;
        let v_last = terminal.values_host[49];
        let diff = boot.returns_host[49] - terminal.returns_host[49];
        assert!(
            (diff - 0.99 * v_last).abs() < 1e-5,
            "{diff} vs {}",
            0.99 * v_last
        );
    }

    #[test]
    fn update_runs_every_epoch_and_minibatch() {
        let settings = settings();
        let (model, batch) = batch(&settings);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (_, stats) = update(
            model,
            &mut trainer_adam(&settings),
            &batch,
            &settings,
            &mut rng,
            &mut settings.learning_rate.clone(),
        );
        assert_eq!(stats.epochs, 10);
        assert_eq!(stats.optimizer_steps, 20);
        assert_eq!(stats.n_transitions, 100);
        assert!(stats.policy_loss.is_finite() && stats.value_loss > 0.0);
        assert!((0.0..=1.0).contains(&stats.clipfrac));
        assert!(stats.grad_norm > 0.0);
    }

    #[test]
    fn the_adaptive_step_follows_the_kl_within_its_bounds() {
        assert!((adapt_learning_rate(3e-4, 0.05, 0.01) - 2e-4).abs() < 1e-12);
        assert!((adapt_learning_rate(3e-4, 0.001, 0.01) - 4.5e-4).abs() < 1e-12);
        assert_eq!(adapt_learning_rate(3e-4, 0.01, 0.01), 3e-4);
        assert_eq!(
            adapt_learning_rate(LR_ADAPTIVE_MAX, 0.0, 0.01),
            LR_ADAPTIVE_MAX
        );
        assert_eq!(
            adapt_learning_rate(LR_ADAPTIVE_MIN, 1.0, 0.01),
            LR_ADAPTIVE_MIN
        );
    }

    #[test]
    fn an_adaptive_update_moves_its_step_size_and_reports_it() {
        let settings = PpoSettings {
            lr_schedule: LrSchedule::KlAdaptive,
            kl_adaptive_target: 1e3,
            ..settings()
        };
        let (model, batch) = batch(&settings);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut lr = settings.learning_rate;
        let (_, stats) = update(
            model,
            &mut trainer_adam(&settings),
            &batch,
            &settings,
            &mut rng,
            &mut lr,
        );
        let expected = (settings.learning_rate * 1.5f64.powi(10)).min(LR_ADAPTIVE_MAX);
        assert!((lr - expected).abs() < 1e-12, "{lr} vs {expected}");
        assert_eq!(stats.learning_rate, lr as f32);
    }

    #[test]
    fn kl_early_stop_ends_the_update_after_the_first_epoch() {
        let settings = PpoSettings {
            target_kl: 1e-9,
            learning_rate: 0.01,
            ..settings()
        };
        let (model, batch) = batch(&settings);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (_, stats) = update(
            model,
            &mut trainer_adam(&settings),
            &batch,
            &settings,
            &mut rng,
            &mut settings.learning_rate.clone(),
        );
        assert_eq!(stats.epochs, 1);
        assert_eq!(stats.optimizer_steps, 2);
    }
}
