//! PPO hyperparameters of the learner: [`PpoSettings`].
//!
//! Two presets: [`PpoSettings::default`] (the project's defaults, CleanRL's `ppo_continuous_action.py`
//! where the paper leaves a choice open) and [`PpoSettings::paper`] (Table I of the paper plus what its
//! public code did: 40 episodes of 50 steps per update, minibatch 40, ReLU, PyTorch's default init
//! and Adam epsilon, bootstrap from the last value, no observation normalisation).

use serde::{Deserialize, Serialize};

use super::{ConfigError, check_range};
use crate::policy::{Activation, HIDDEN_MAX};

/// How the Adam step size moves during training.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LrSchedule {
    /// `learning_rate` throughout. The default.
    #[default]
    Constant,
    /// rl_games' adaptive schedule, after every epoch: divided by 1.5 when the epoch's mean
    /// approximate KL exceeds twice `kl_adaptive_target`, multiplied by 1.5 when it falls below
    /// half of it, within [`LR_ADAPTIVE_MIN`, `LR_ADAPTIVE_MAX`]; it starts at `learning_rate`
    /// and is checkpointed.
    KlAdaptive,
}

/// Smallest step size the adaptive schedule sets (rl_games' is 1e-6, too coarse for the clone's
/// 4 mrad of noise).
pub const LR_ADAPTIVE_MIN: f64 = 1e-8;
/// Largest step size the adaptive schedule sets (rl_games' bound).
pub const LR_ADAPTIVE_MAX: f64 = 1e-2;

/// PPO hyperparameters (the `[ppo]` section of the settings).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoSettings {
    /// Seed of the weight initialisation and of the minibatch shuffling.
    pub seed: u64,
    /// Adam step size: throughout, or where the adaptive schedule starts.
    pub learning_rate: f64,
    /// How the step size moves.
    pub lr_schedule: LrSchedule,
    /// Approximate KL per epoch the adaptive schedule keeps the updates near.
    pub kl_adaptive_target: f64,
    /// Adam epsilon, added to `sqrt(v_hat)` as in PyTorch (CleanRL and SB3 use 1e-5, PyTorch's default is 1e-8).
    pub adam_eps: f64,
    /// Widths of the two hidden layers of each of the actor and the critic (units; the policy
    /// layout the controller runs has two).
    pub hidden: [usize; 2],
    /// Nonlinearity after every hidden layer (`relu` or `tanh`).
    pub activation: Activation,
    /// Orthogonal initialisation (gain sqrt(2) hidden, 0.01 actor output, 1 critic output, zero biases)
    /// instead of PyTorch's default uniform init.
    pub orthogonal_init: bool,
    /// The actor's output layer starts at zero, so the initial mean action is exactly 0: a
    /// policy of offsets from a plan (`control.action_mode = "plan_offset"`) then starts by
    /// playing the plan itself.
    pub zero_initial_actor_output: bool,
    /// Initial value of the state-independent log standard deviation of the action (log rad).
    pub log_std_init: f64,
    /// Floor of the log standard deviation (log rad): the policy never explores less than
    /// `exp(log_std_min)`, and the controller samples with the floored value.
    pub log_std_min: f64,
    /// Exploration from random weights narrows towards this log standard deviation (log rad):
    /// after every update the log-std is held at most at a ceiling that moves from
    /// `log_std_init` to this value over `log_std_anneal_transitions`.
    pub log_std_anneal_to: f64,
    /// Transitions over which the ceiling moves (0: no ceiling, the log-std is PPO's alone).
    pub log_std_anneal_transitions: u64,
    /// Transitions per rollout: an update starts once whole episodes hold at least this many.
    pub n_steps: usize,
    /// Transitions per minibatch (one Adam step each).
    pub minibatch_size: usize,
    /// Passes over the rollout per update.
    pub update_epochs: usize,
    /// Discount factor per step.
    pub gamma: f64,
    /// GAE lambda.
    pub gae_lambda: f64,
    /// Surrogate clipping range epsilon: the ratio is clipped to `[1 - clip, 1 + clip]`.
    pub clip_coef: f64,
    /// Weight of the value loss (mean squared error) in the total loss.
    pub vf_coef: f64,
    /// Weight of the entropy bonus (subtracted from the loss, so it raises entropy).
    pub ent_coef: f64,
    /// Global L2 norm the gradient of all parameters is clipped to (PyTorch `clip_grad_norm_`).
    pub max_grad_norm: f64,
    /// Normalise advantages per minibatch to zero mean and unit standard deviation.
    pub norm_adv: bool,
    /// Clip the value loss around the rollout's values with `clip_coef` (CleanRL `clip_vloss`).
    pub clip_vloss: bool,
    /// Stop the epochs of an update early once the approximate KL exceeds this (0 = never).
    pub target_kl: f64,
    /// Bootstrap the last step of an episode from the critic instead of treating it as terminal
    /// (the paper's code); the value of the episode's last observation stands in for the next one.
    pub bootstrap_last_value: bool,
    /// Normalise observations by running mean and variance (updated from every rollout, exported
    /// with the actor; normalised values are clipped to `±policy::OBS_CLIP`).
    pub normalize_obs: bool,
    /// Keep the observation statistics of a clone, or of a policy file the learner starts from,
    /// as they are for the PPO after it: the actor was fitted under them, and statistics that
    /// moved would change what it plays without any step of PPO.
    pub freeze_obs_stats_after_clone: bool,
    /// Steps the controller holds one draw of the exploration noise for (1: a fresh draw every
    /// step, CleanRL's; the episode's step count or more: one draw per episode, as gSDE's
    /// `sde_sample_freq`). Each step's log-probability is still its own Gaussian's.
    pub noise_hold_steps: u32,
    /// Oldest usable data: an episode is kept when `current_version - policy_version <= max_policy_lag`.
    pub max_policy_lag: u64,
    /// Save a checkpoint every this many updates (and always on shutdown).
    pub checkpoint_every_updates: u64,
}

impl Default for PpoSettings {
    /// The default preset's PPO: it refines the warm start's clone (its step size after the
    /// clone is `warm_start.ppo_learning_rate`), keeping each update near a small KL.
    fn default() -> Self {
        Self {
            seed: 1,
            learning_rate: 3e-4,
            lr_schedule: LrSchedule::KlAdaptive,
            kl_adaptive_target: 0.005,
            adam_eps: 1e-5,
            hidden: [128, 128],
            activation: Activation::Tanh,
            orthogonal_init: true,
            zero_initial_actor_output: false,
            log_std_init: -1.9,
            log_std_min: -6.0,
            log_std_anneal_to: -4.0,
            log_std_anneal_transitions: 10_000,
            n_steps: 250,
            minibatch_size: 50,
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
            freeze_obs_stats_after_clone: true,
            noise_hold_steps: 50,
            max_policy_lag: 1,
            checkpoint_every_updates: 10,
        }
    }
}

impl PpoSettings {
    /// PPO from random weights (the `from-scratch` preset): the default's small rollouts and
    /// narrowing exploration (0.15 rad to 18 mrad over 200 episodes), with the step size held
    /// near an approximate KL of 0.02 per epoch.
    pub fn from_scratch() -> Self {
        Self {
            kl_adaptive_target: 0.02,
            noise_hold_steps: 1,
            ..Self::default()
        }
    }

    /// The ceiling of the log standard deviation after `transitions` trained on, if the
    /// exploration anneals (`log_std_anneal_transitions` > 0).
    pub fn log_std_ceiling(&self, transitions: u64) -> Option<f64> {
        (self.log_std_anneal_transitions > 0).then(|| {
            let progress =
                (transitions as f64 / self.log_std_anneal_transitions as f64).clamp(0.0, 1.0);
            self.log_std_init + (self.log_std_anneal_to - self.log_std_init) * progress
        })
    }

    /// PPO on a policy of offsets from a plan (the `plan-offset` preset): the default's, with
    /// the actor's output starting at zero so the first policy plays the plan itself, and an
    /// exploration of exp(-4.6) = 10 mrad held for the episode, about 2 ms of a stroke's
    /// timing at 5 rad/s: a correction of the plan, not a new stroke.
    pub fn plan_offset() -> Self {
        Self {
            zero_initial_actor_output: true,
            log_std_init: -4.6,
            log_std_anneal_transitions: 0,
            ..Self::default()
        }
    }

    /// The paper's Table I and what its public code did where the table is silent.
    pub fn paper() -> Self {
        Self {
            seed: 111,
            learning_rate: 3e-4,
            lr_schedule: LrSchedule::Constant,
            kl_adaptive_target: 0.01,
            adam_eps: 1e-8,
            hidden: [128, 128],
            activation: Activation::Relu,
            orthogonal_init: false,
            zero_initial_actor_output: false,
            log_std_init: 0.0,
            log_std_min: -20.0,
            log_std_anneal_to: 0.0,
            log_std_anneal_transitions: 0,
            n_steps: 2000,
            minibatch_size: 40,
            update_epochs: 10,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip_coef: 0.2,
            vf_coef: 0.5,
            ent_coef: 0.01,
            max_grad_norm: 0.5,
            norm_adv: true,
            clip_vloss: false,
            target_kl: 0.0,
            bootstrap_last_value: true,
            normalize_obs: false,
            freeze_obs_stats_after_clone: false,
            noise_hold_steps: 1,
            max_policy_lag: 0,
            checkpoint_every_updates: 5,
        }
    }

    /// Checks every value against its allowed range; the error names the key (`ppo.<field>`).
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_range("ppo.learning_rate", self.learning_rate, 1e-8, 1.0)?;
        check_range("ppo.adam_eps", self.adam_eps, 1e-12, 1e-2)?;
        check_range("ppo.noise_hold_steps", self.noise_hold_steps, 1, 10_000)?;
        check_range("ppo.hidden[0]", self.hidden[0], 1, HIDDEN_MAX)?;
        check_range("ppo.hidden[1]", self.hidden[1], 1, HIDDEN_MAX)?;
        check_range("ppo.log_std_init", self.log_std_init, -10.0, 5.0)?;
        check_range("ppo.log_std_min", self.log_std_min, -20.0, 5.0)?;
        check_range("ppo.log_std_anneal_to", self.log_std_anneal_to, -20.0, 5.0)?;
        check_range(
            "ppo.kl_adaptive_target",
            self.kl_adaptive_target,
            1e-6,
            10.0,
        )?;
        check_range("ppo.n_steps", self.n_steps, 1, 1_000_000)?;
        check_range("ppo.minibatch_size", self.minibatch_size, 1, self.n_steps)?;
        check_range("ppo.update_epochs", self.update_epochs, 1, 1000)?;
        check_range("ppo.gamma", self.gamma, 0.0, 1.0)?;
        check_range("ppo.gae_lambda", self.gae_lambda, 0.0, 1.0)?;
        check_range("ppo.clip_coef", self.clip_coef, 1e-6, 10.0)?;
        check_range("ppo.vf_coef", self.vf_coef, 0.0, 100.0)?;
        check_range("ppo.ent_coef", self.ent_coef, 0.0, 100.0)?;
        check_range("ppo.max_grad_norm", self.max_grad_norm, 1e-6, 1e6)?;
        check_range("ppo.target_kl", self.target_kl, 0.0, 100.0)?;
        check_range("ppo.max_policy_lag", self.max_policy_lag, 0, 1_000_000)?;
        check_range(
            "ppo.checkpoint_every_updates",
            self.checkpoint_every_updates,
            1,
            1_000_000,
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_presets_validate() {
        PpoSettings::default().validate().unwrap();
        PpoSettings::paper().validate().unwrap();
    }

    #[test]
    fn paper_preset_follows_table_one() {
        let sut = PpoSettings::paper();
        assert_eq!(sut.seed, 111);
        assert_eq!(sut.learning_rate, 3e-4);
        assert_eq!(sut.hidden, [128, 128]);
        assert_eq!(sut.clip_coef, 0.2);
        assert_eq!((sut.gamma, sut.gae_lambda), (0.99, 0.95));
        assert_eq!(
            (sut.vf_coef, sut.ent_coef, sut.max_grad_norm),
            (0.5, 0.01, 0.5)
        );
        assert_eq!(
            (sut.n_steps, sut.minibatch_size, sut.update_epochs),
            (2000, 40, 10)
        );
        assert_eq!(sut.activation, Activation::Relu);
        assert_eq!(sut.log_std_init, 0.0);
    }

    #[test]
    fn the_log_std_ceiling_moves_from_the_initial_value_to_its_target() {
        let sut = PpoSettings {
            log_std_init: -2.0,
            log_std_anneal_to: -4.0,
            log_std_anneal_transitions: 1000,
            ..PpoSettings::default()
        };
        assert_eq!(sut.log_std_ceiling(0), Some(-2.0));
        assert_eq!(sut.log_std_ceiling(500), Some(-3.0));
        assert_eq!(sut.log_std_ceiling(5000), Some(-4.0));
        let off = PpoSettings {
            log_std_anneal_transitions: 0,
            ..PpoSettings::default()
        };
        assert_eq!(off.log_std_ceiling(500), None);
    }

    #[test]
    fn out_of_range_value_names_its_key() {
        let sut = PpoSettings {
            gamma: 1.5,
            ..PpoSettings::default()
        };
        let err = sut.validate().unwrap_err();
        assert!(err.to_string().contains("`ppo.gamma` = 1.5"), "{err}");
    }

    #[test]
    fn minibatch_larger_than_rollout_is_rejected() {
        let sut = PpoSettings {
            n_steps: 32,
            minibatch_size: 64,
            ..PpoSettings::default()
        };
        let err = sut.validate().unwrap_err();
        assert!(err.to_string().contains("ppo.minibatch_size"), "{err}");
    }

    #[test]
    fn empty_hidden_layer_is_rejected() {
        let sut = PpoSettings {
            hidden: [128, 0],
            ..PpoSettings::default()
        };
        let err = sut.validate().unwrap_err();
        assert!(err.to_string().contains("ppo.hidden[1]"), "{err}");
    }

    #[test]
    fn nan_learning_rate_is_rejected() {
        let sut = PpoSettings {
            learning_rate: f64::NAN,
            ..PpoSettings::default()
        };
        assert!(sut.validate().is_err());
    }

    #[test]
    fn negative_target_kl_is_rejected() {
        let sut = PpoSettings {
            target_kl: -0.01,
            ..PpoSettings::default()
        };
        let err = sut.validate().unwrap_err();
        assert!(err.to_string().contains("ppo.target_kl"), "{err}");
    }

    #[test]
    fn toml_round_trip_keeps_every_field() {
        let sut = PpoSettings::paper();
        let text = toml::to_string(&sut).unwrap();
        let back: PpoSettings = toml::from_str(&text).unwrap();
        assert_eq!(back, sut);
    }

    #[test]
    fn missing_keys_take_project_defaults() {
        let sut: PpoSettings = toml::from_str("learning_rate = 0.001\n").unwrap();
        assert_eq!(sut.learning_rate, 0.001);
        assert_eq!(sut.n_steps, PpoSettings::default().n_steps);
    }

    #[test]
    fn unknown_key_is_rejected() {
        let err = toml::from_str::<PpoSettings>("learning_rat = 0.001\n").unwrap_err();
        assert!(err.to_string().contains("learning_rat"), "{err}");
    }

    #[test]
    fn activation_is_written_in_lowercase() {
        let sut: PpoSettings = toml::from_str("activation = \"relu\"\n").unwrap();
        assert_eq!(sut.activation, Activation::Relu);
    }
}
