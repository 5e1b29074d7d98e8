//! soundtap's PPO learner: a burn actor-critic trained on the controller's transitions.
//!
//! Brief overview, in the order data flows:
//! - [`episode::EpisodeAssembler`] turns the transition stream into whole episodes;
//!   [`rollout::RolloutCollector`] keeps the clean, fresh ones in a [`rollout::Rollout`].
//! - [`trainer::Trainer`] owns the training state and runs [`ppo::update`] on a rollout: the
//!   [`model::ActorCritic`] (burn, `flex` backend), the [`normalizer::ObsNormalizer`], GAE
//!   ([`gae::compute_gae`]) and [`adam::FusedAdam`] (global gradient clipping as in PyTorch's
//!   `clip_grad_norm_`, see [`grad_clip`], then Adam, in one pass).
//! - [`bc::fit`] clones the warm start's demonstrations into the actor and critic
//!   ([`trainer::Trainer::clone_demonstrations`]) before the first PPO update.
//! - [`export::export`] turns the actor and normaliser into `shared::policy::PolicyWeights`, the
//!   flat layout the controller runs; [`ipc::LearnerIpc`] moves transitions, episode summaries,
//!   weights and heartbeats over iceoryx2; [`server::serve`] is the online loop around all of it,
//!   and [`gaps::EpisodeGaps`] counts the episodes that never reached it.
//!   [`import::import`] is the reverse of the export: a policy file's actor into a trainer, for
//!   `learner serve --policy FILE`.
//! - [`offline::OfflineTraining`] trains on the controller's episode logs instead, replaying them
//!   through the same collector and update.
//! - [`session::TrainingSession`] is what both share: the run directory, the trainer, an update
//!   with its `policy.bin`, metrics row and checkpoints.
//! - [`checkpoint`] saves and restores a trainer bit-exactly; [`metrics`] writes `updates.csv`
//!   (CleanRL's metric names) and `episodes.csv`; [`clock`] is the one time source.
//! - [`report::generate`] turns a finished run directory into the paper's figures (learning
//!   curve, waveform and onset-strength overlays) and a markdown summary.
//! - [`synthetic::TargetTask`] is a tiny task in the controller's message type, for smoke tests
//!   and benchmarks.

pub mod adam;
pub mod bc;
pub mod checkpoint;
pub mod clock;
pub mod episode;
pub mod export;
pub mod gae;
pub mod gaps;
pub mod grad_clip;
pub mod import;
pub mod ipc;
pub mod metrics;
pub mod model;
pub mod normalizer;
pub mod offline;
pub mod ppo;
pub mod report;
pub mod rollout;
pub mod server;
pub mod session;
pub mod synthetic;
pub mod trainer;
