//! The learner's whole training state: [`Trainer`] (model, Adam state, observation normaliser,
//! shuffling RNG and counters) and its operations, [`Trainer::update`] on a [`Rollout`] and
//! [`Trainer::clone_demonstrations`] for the warm start.
//!
//! Everything a bit-exact resume needs lives here, so a checkpoint is this struct written out
//! ([`crate::checkpoint`]). Updates take plain rollouts, so training online (from iceoryx2) and
//! offline (from episode logs) run the same code.

use burn::module::{Module, Param};
use burn::tensor::{Device, Tensor, TensorData};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use shared::config::WarmStartSettings;
use shared::config::ppo::PpoSettings;
use shared::msg::Transition;

use crate::adam::{AdamConfig, FusedAdam};
use crate::bc::{self, BcBatch, BcConfig, BcStats};
use crate::import::ImportedActor;
use crate::model::{ActorCritic, ActorCriticConfig};
use crate::normalizer::ObsNormalizer;
use crate::ppo::{self, PpoBatch, UpdateStats};
use crate::rollout::Rollout;

/// Stream of the shuffling RNG (the weight init uses burn's generator, seeded separately).
const SHUFFLE_STREAM: u64 = 1;

/// Progress counters, saved with every checkpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct Counters {
    /// PPO updates done.
    pub updates: u64,
    /// Version of the current weights: 1 for the initial weights, +1 per update.
    pub policy_version: u64,
    /// Transitions trained on, over all updates (CleanRL's `global_step`).
    pub transitions: u64,
}

/// Model, optimiser, normaliser, RNG and counters of one training run.
pub struct Trainer {
    settings: PpoSettings,
    device: Device,
    model: ActorCritic,
    optimizer: FusedAdam,
    normalizer: ObsNormalizer,
    rng: ChaCha8Rng,
    counters: Counters,
    learning_rate: f64,
    /// An imported actor's statistics are frozen before the next PPO update (and a clone
    /// before it updates them from its demonstrations, then freezes them itself).
    freeze_stats_before_update: bool,
}

impl Trainer {
    /// A fresh run: initial weights from `settings.seed`, version 1, empty statistics.
    pub fn new(settings: &PpoSettings, obs_dim: usize) -> Self {
        let device = Device::flex().autodiff();
        let model = ActorCriticConfig::from_settings(settings, obs_dim).init(&device);
        let mut rng = ChaCha8Rng::seed_from_u64(settings.seed);
        rng.set_stream(SHUFFLE_STREAM);
        Self {
            settings: settings.clone(),
            device,
            model,
            optimizer: adam(settings),
            normalizer: ObsNormalizer::new(obs_dim, settings.normalize_obs),
            rng,
            counters: Counters {
                policy_version: 1,
                ..Counters::default()
            },
            learning_rate: settings.learning_rate,
            freeze_stats_before_update: false,
        }
    }

    /// Reassembles a trainer from saved parts (see [`crate::checkpoint`]).
    pub(crate) fn from_parts(parts: TrainerParts) -> Self {
        Self {
            settings: parts.settings,
            device: parts.device,
            model: parts.model,
            optimizer: parts.optimizer,
            normalizer: parts.normalizer,
            rng: parts.rng,
            counters: parts.counters,
            learning_rate: parts.learning_rate,
            freeze_stats_before_update: false,
        }
    }

    /// Runs one PPO update on `rollout`: normaliser update, GAE, epochs × minibatches; the policy
    /// version then advances by one.
    pub fn update(&mut self, rollout: &Rollout) -> UpdateStats {
        if std::mem::take(&mut self.freeze_stats_before_update) {
            self.normalizer.freeze();
        }
        self.normalizer
            .update(rollout.episodes().iter().flatten().map(|t| t.observation()));
        let batch = PpoBatch::prepare(
            rollout,
            &self.normalizer,
            &self.model,
            &self.settings,
            &self.device,
        );
        let model = self.model.clone();
        let (model, stats) = ppo::update(
            model,
            &mut self.optimizer,
            &batch,
            &self.settings,
            &mut self.rng,
            &mut self.learning_rate,
        );
        self.model = model;
        self.counters.updates += 1;
        self.counters.policy_version += 1;
        self.counters.transitions += batch.len as u64;
        self.hold_log_std_under_its_ceiling();
        stats
    }

    /// Clones the warm start's demonstrations into the actor and critic ([`bc::fit`]), after
    /// updating the normaliser from them, and sets the action's log standard deviation to
    /// `warm.log_std`; the policy version then advances by one. PPO's optimiser starts afresh
    /// on the clone, its step size at `warm.ppo_learning_rate`.
    pub fn clone_demonstrations(
        &mut self,
        demos: &[Vec<Transition>],
        warm: &WarmStartSettings,
    ) -> BcStats {
        self.normalizer
            .update(demos.iter().flatten().map(|t| t.observation()));
        let batch = BcBatch::prepare(
            demos,
            &self.normalizer,
            self.settings.gamma as f32,
            &self.device,
        );
        let config = BcConfig {
            epochs: warm.bc_epochs,
            learning_rate: warm.bc_learning_rate,
            minibatch_size: self.settings.minibatch_size,
            vf_coef: self.settings.vf_coef,
        };
        let (model, stats) = bc::fit(
            self.model.clone(),
            &mut adam(&self.settings),
            &batch,
            &config,
            &mut self.rng,
        );
        self.model = model;
        self.model.log_std =
            Param::from_tensor(Tensor::<1>::full([1], warm.log_std as f32, &self.device));
        if self.settings.freeze_obs_stats_after_clone {
            self.normalizer.freeze();
        }
        self.optimizer = adam(&self.settings);
        self.learning_rate = warm.ppo_learning_rate;
        self.counters.policy_version += 1;
        stats
    }

    /// Lowers the log-std to the annealing ceiling of the transitions trained on, if it is
    /// above it (`ppo.log_std_anneal_*`); keeps its `ParamId`, so Adam's state stays attached.
    fn hold_log_std_under_its_ceiling(&mut self) {
        let Some(ceiling) = self.settings.log_std_ceiling(self.counters.transitions) else {
            return;
        };
        let ceiling = ceiling as f32;
        if self.model.log_std.val().into_scalar::<f32>() > ceiling {
            self.model.log_std = self
                .model
                .log_std
                .clone()
                .map(|tensor| Tensor::<1>::full([1], ceiling, &tensor.device()).require_grad());
        }
    }

    /// Puts `actor` in place of the current actor, log-std and normaliser ([`crate::import`]) as
    /// policy `version`; the critic stays, Adam starts afresh at `learning_rate`. PPO keeps the
    /// actor's statistics as they are (`ppo.freeze_obs_stats_after_clone`): it was trained under
    /// them, and statistics that moved with the first rollout would change what it plays. A
    /// clone of demonstrations before that update still takes them into the statistics it is
    /// fitted under, as any clone does.
    pub(crate) fn replace_actor(&mut self, actor: ImportedActor, version: u64, learning_rate: f64) {
        for (layer, (weight, bias)) in self.model.actor.layers.iter_mut().zip(actor.layers) {
            let dims = layer.weight.val().dims();
            let d_output = dims[1];
            layer.weight = Param::from_tensor(Tensor::<2>::from_data(
                TensorData::new(weight, dims),
                &self.device,
            ));
            layer.bias = Some(Param::from_tensor(Tensor::<1>::from_data(
                TensorData::new(bias, [d_output]),
                &self.device,
            )));
        }
        self.model.log_std =
            Param::from_tensor(Tensor::<1>::full([1], actor.log_std, &self.device));
        self.normalizer = actor.normalizer;
        self.freeze_stats_before_update = self.settings.freeze_obs_stats_after_clone;
        self.optimizer = adam(&self.settings);
        self.learning_rate = learning_rate;
        self.counters.policy_version = version;
    }

    /// Carries on the version count from `version`: the current weights become that version
    /// (after a restart the controller may already play a newer one of an earlier lineage).
    pub fn adopt_version(&mut self, version: u64) {
        self.counters.policy_version = version;
    }

    /// Mean action of the current actor for one raw observation, normalised as the controller
    /// normalises it.
    pub fn action_mean(&self, raw_obs: &[f32]) -> f32 {
        let obs = self.normalizer.normalize_rows(std::iter::once(raw_obs));
        let inference = self.device.clone().without_autodiff();
        let obs = Tensor::<2>::from_data(TensorData::new(obs, [1, self.obs_dim()]), &inference);
        self.model.valid().action_mean(obs).into_scalar::<f32>()
    }

    /// Current log standard deviation of the action (at least its floor).
    pub fn log_std(&self) -> f32 {
        self.model.effective_log_std().into_scalar::<f32>()
    }

    /// The step size the next update starts with.
    pub fn learning_rate(&self) -> f64 {
        self.learning_rate
    }

    /// The PPO settings of this run.
    pub fn settings(&self) -> &PpoSettings {
        &self.settings
    }

    /// The current model (on the autodiff device).
    pub fn model(&self) -> &ActorCritic {
        &self.model
    }

    /// The observation statistics exported with the actor.
    pub fn normalizer(&self) -> &ObsNormalizer {
        &self.normalizer
    }

    /// Progress counters.
    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// Observation length of the model.
    pub fn obs_dim(&self) -> usize {
        self.normalizer.obs_dim()
    }

    pub(crate) fn optimizer(&self) -> &FusedAdam {
        &self.optimizer
    }

    pub(crate) fn rng(&self) -> &ChaCha8Rng {
        &self.rng
    }

    /// Forgets Adam's state (tests show that a resume depends on it).
    #[cfg(test)]
    pub(crate) fn restart_optimizer(&mut self) {
        self.optimizer = adam(&self.settings);
    }
}

/// The pieces of a [`Trainer`], as a checkpoint restores them.
pub(crate) struct TrainerParts {
    pub settings: PpoSettings,
    pub device: Device,
    pub model: ActorCritic,
    pub optimizer: FusedAdam,
    pub normalizer: ObsNormalizer,
    pub rng: ChaCha8Rng,
    pub counters: Counters,
    pub learning_rate: f64,
}

/// Adam with PyTorch's betas and the run's epsilon, which is added to `sqrt(v_hat)` as in PyTorch,
/// so `adam_eps` means what it means in CleanRL (1e-5) and in PyTorch's default (1e-8).
pub(crate) fn adam(settings: &PpoSettings) -> FusedAdam {
    FusedAdam::new(AdamConfig::with_eps(settings.adam_eps as f32))
}
