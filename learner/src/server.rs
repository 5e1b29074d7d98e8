//! The online training loop: [`serve`] receives transitions over iceoryx2, runs PPO updates and
//! publishes weights, with [`ServeOptions`] and [`ServeError`].
//!
//! Per wake-up (the controller's transitions-ready event, or a 100 ms timeout): drain transitions
//! into the [`RolloutCollector`], drain episode summaries into `episodes.csv`, publish a heartbeat
//! (at most once a second), clone the warm start's demonstrations once they have all arrived,
//! and for every full rollout: a [`TrainingSession::update`] (update, `policy.bin`,
//! `updates.csv`, due checkpoints), then publish the weights with their new version
//! ([`WeightsOrigin`] says whether they are the initial weights, a clone or an update).
//!
//! With [`ServeOptions::policy`] (`learner serve --policy FILE`, the file the controller was
//! started from) the learner starts from that policy instead of its initial weights: at the
//! file's version, so the controller's episodes are fresh to it and its first update is the
//! next version ([`TrainingSession::adopt_policy`]).
//!
//! A controller that plays a version newer than this learner's (a learner that restarted from
//! an older checkpoint) makes it carry on from past that version: it republishes its weights as
//! the next one and drops the older lineage's episodes
//! ([`RolloutCollector::start_lineage_at`]). A learner whose weights are still the untrained
//! initial ones cannot carry on from a trained policy it never saw: it stops with
//! [`ServeError::UntrainedBesideTrained`], which names the fix.
//! On a stop request (Ctrl-C) or after the requested number of updates it saves a final
//! checkpoint and returns. The run directory's files are those of [`crate::session`].

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use iceoryx2::service::Service;
use shared::config::WarmStartSettings;
use shared::msg::{Heartbeat, Phase, ProcessRole, WeightsOrigin};
use shared::policy::{PolicyFile, PolicyWeights};
use thiserror::Error;

use crate::clock::monotonic_ns;
use crate::export::policy_layout;
use crate::gaps::EpisodeGaps;
use crate::ipc::{IpcError, LearnerIpc};
use crate::rollout::{DropCounts, RolloutCollector};
use crate::session::{Progress, SessionError, SessionOptions, SessionSummary, TrainingSession};

/// How long one wait for transitions lasts before the loop looks at its stop flag again.
const WAIT: Duration = Duration::from_millis(100);
/// Minimum time between two heartbeats.
const HEARTBEAT_PERIOD_NS: u64 = 1_000_000_000;

/// What [`serve`] needs to know.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// Run directory, settings and checkpoint to resume from.
    pub session: SessionOptions,
    /// Prefix of the iceoryx2 service names.
    pub prefix: String,
    /// Stop after this many updates in this session (none: until stopped).
    pub max_updates: Option<u64>,
    /// The warm start to clone the demonstrations by, once `demo_episodes` have arrived;
    /// `None` when it is off.
    pub warm_start: Option<WarmStartSettings>,
    /// Clone the demonstrations but never run a PPO update (the `clone-only` ablation): full
    /// rollouts are dropped, counted as stale.
    pub clone_only: bool,
    /// The policy to start from instead of the initial weights (the controller's `--policy`
    /// file), for a fresh session.
    pub policy: Option<PolicyFile>,
    /// Which references the session trains on, in words, for its policy files
    /// (`PolicyFile::trained_on`); none: the start policy file's, if it names them.
    pub trained_on: Option<String>,
}

/// A failure of the training loop.
#[derive(Debug, Error)]
pub enum ServeError {
    /// The transport failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The session could not start, write its files or checkpoint.
    #[error(transparent)]
    Session(#[from] SessionError),
    /// The controller plays a trained policy while this learner holds untrained weights.
    #[error(
        "the controller plays policy version {controller_version}, which this learner never \
         trained: it started afresh (version {learner_version}, untrained weights), so every \
         episode would be stale to it and its weights would be refused. Start the learner from \
         the controller's policy with `learner serve --policy FILE` (the file given to \
         `rt-controller train --policy`, or the run's policy.bin), or resume the run that trained \
         it with `--resume DIR`"
    )]
    UntrainedBesideTrained {
        /// The newest version the controller's transitions carry.
        controller_version: u64,
        /// The version of this learner's weights.
        learner_version: u64,
    },
}

/// How a `serve` session ended.
#[derive(Debug, Clone, PartialEq)]
pub struct ServeSummary {
    /// Updates, last policy version and final checkpoint.
    pub session: SessionSummary,
    /// Episodes dropped in this session, by reason.
    pub dropped: DropCounts,
    /// Episodes whose summaries never arrived: holes in the controller's episode numbers (a
    /// link between hosts that was down, say).
    pub episodes_missing: u64,
}

/// Runs the learner until `stop` is set or `options.max_updates` updates are done; `on_update` is
/// called after every update.
pub fn serve<S: Service>(
    options: &ServeOptions,
    stop: &AtomicBool,
    on_update: &mut dyn FnMut(&Progress),
) -> Result<ServeSummary, ServeError> {
    let mut server = Server::<S>::start(options)?;
    while !stop.load(Ordering::Relaxed) && server.more_updates() {
        server.receive_transitions()?;
        server.follow_a_newer_controller()?;
        server.record_episodes()?;
        server.beat_if_due()?;
        server.clone_demonstrations_once_arrived()?;
        if options.clone_only {
            server.drop_a_full_rollout();
        } else {
            server.update_on_full_rollouts(on_update)?;
        }
    }
    server.finish()
}

/// A running `serve`: the session, its transport and the rollout being collected.
struct Server<'a, S: Service> {
    options: &'a ServeOptions,
    session: TrainingSession,
    ipc: LearnerIpc<S>,
    collector: RolloutCollector,
    /// Transitions per rollout (`ppo.n_steps`).
    n_steps: usize,
    /// Origin of the current weights.
    origin: WeightsOrigin,
    last_heartbeat_ns: u64,
    /// Holes in the episode numbers of the summaries received.
    gaps: EpisodeGaps,
}

impl<'a, S: Service> Server<'a, S> {
    /// Opens the session and the services and publishes the weights the session starts with.
    fn start(options: &'a ServeOptions) -> Result<Self, ServeError> {
        let mut session = TrainingSession::open(&options.session)?;
        if let Some(policy) = &options.policy {
            let learning_rate = options
                .warm_start
                .as_ref()
                .map_or(session.trainer().settings().learning_rate, |warm| {
                    warm.ppo_learning_rate
                });
            session.adopt_policy(&policy.weights, policy.weights_version, learning_rate)?;
            tracing::info!(
                policy_version = policy.weights_version,
                learning_rate,
                "starting from the controller's policy"
            );
        }
        let start_file_on = options.policy.as_ref().and_then(|p| p.trained_on.clone());
        if let Some(references) = options.trained_on.clone().or(start_file_on) {
            session.set_trained_on(references);
        }
        let layout = policy_layout(session.trainer());
        let ipc = LearnerIpc::<S>::open(&options.prefix, layout.n_params())?;
        tracing::info!(prefix = %options.prefix, %layout, "learner ready");
        let trained = session.trainer().counters().updates > 0
            || options.session.resume.is_some()
            || options.policy.is_some();
        let origin = if trained {
            WeightsOrigin::Update
        } else {
            WeightsOrigin::Initial
        };
        let settings = session.trainer().settings();
        let collector = RolloutCollector::new(session.trainer().obs_dim(), settings.max_policy_lag);
        let server = Self {
            options,
            n_steps: settings.n_steps,
            session,
            ipc,
            collector,
            origin,
            last_heartbeat_ns: 0,
            gaps: EpisodeGaps::default(),
        };
        server.publish(&server.session.save_policy()?, origin)?;
        Ok(server)
    }

    /// True while the session may run another update (`options.max_updates`).
    fn more_updates(&self) -> bool {
        self.options
            .max_updates
            .is_none_or(|n| self.session.session_updates() < n)
    }

    /// Waits for the controller's wake-up (or the timeout) and feeds the waiting transitions to
    /// the collector.
    fn receive_transitions(&mut self) -> Result<(), ServeError> {
        self.ipc.wait(WAIT)?;
        self.ipc.connect_late_subscribers()?;
        let version = self.session.trainer().counters().policy_version;
        let collector = &mut self.collector;
        self.ipc.drain_transitions(|t| collector.push(t, version))?;
        Ok(())
    }

    /// When the controller plays a version this learner never published (a lineage before a
    /// restart), carries on past it with the current weights, so they are newer to it; refuses
    /// to when they are untrained.
    fn follow_a_newer_controller(&mut self) -> Result<(), ServeError> {
        let version = self.session.trainer().counters().policy_version;
        let newest_seen = self.collector.newest_version_seen();
        if newest_seen <= version {
            return Ok(());
        }
        if self.origin == WeightsOrigin::Initial {
            return Err(ServeError::UntrainedBesideTrained {
                controller_version: newest_seen,
                learner_version: version,
            });
        }
        let adopted = newest_seen + 1;
        let discarded = self.collector.start_lineage_at(adopted);
        self.session.adopt_version(adopted);
        tracing::info!(
            controller_version = newest_seen,
            adopted,
            discarded_episodes = discarded,
            "the controller plays a newer version than this learner's; carrying on from it"
        );
        self.publish(&self.session.save_policy()?, self.origin)
    }

    /// Appends the waiting episode summaries to `episodes.csv`.
    fn record_episodes(&mut self) -> Result<(), ServeError> {
        let mut episode_error: Option<SessionError> = None;
        let session = &mut self.session;
        let gaps = &mut self.gaps;
        self.ipc.drain_episodes(|e| {
            gaps.observe(&e);
            if let Err(err) = session.record_episode(&e) {
                episode_error.get_or_insert(err);
            }
        })?;
        match episode_error {
            Some(err) => Err(err.into()),
            None => Ok(()),
        }
    }

    /// Publishes a heartbeat when the last one is [`HEARTBEAT_PERIOD_NS`] old.
    fn beat_if_due(&mut self) -> Result<(), ServeError> {
        let now = monotonic_ns();
        if now.saturating_sub(self.last_heartbeat_ns) >= HEARTBEAT_PERIOD_NS {
            self.ipc
                .publish_heartbeat(self.heartbeat(Phase::Collecting))?;
            self.last_heartbeat_ns = now;
        }
        Ok(())
    }

    /// With a warm start, clones its demonstrations once all of them have arrived and publishes
    /// the clone.
    fn clone_demonstrations_once_arrived(&mut self) -> Result<(), ServeError> {
        let Some(warm) = &self.options.warm_start else {
            return Ok(());
        };
        let Some(demos) = self
            .collector
            .take_demonstrations_if(warm.demo_episodes as usize)
        else {
            return Ok(());
        };
        self.ipc
            .publish_heartbeat(self.heartbeat(Phase::Updating))?;
        let (stats, weights) = self.session.clone_demonstrations(&demos, warm)?;
        let discarded = self.collector.discard_rollout();
        tracing::info!(
            demonstrations = demos.len(),
            discarded_episodes = discarded,
            transitions = stats.transitions,
            epochs = stats.epochs,
            action_rmse_rad = stats.action_rmse_rad,
            value_rmse = stats.value_rmse,
            policy_version = self.session.trainer().counters().policy_version,
            "cloned the warm start's demonstrations"
        );
        self.origin = WeightsOrigin::Clone;
        self.publish(&weights, WeightsOrigin::Clone)
    }

    /// Drops one full rollout, if there is one (the clone-only ablation trains on none).
    fn drop_a_full_rollout(&mut self) {
        self.collector.take_if_ready(self.n_steps);
    }

    /// Runs a PPO update on every full rollout (within `options.max_updates`), publishing the
    /// weights of each and calling `on_update`.
    fn update_on_full_rollouts(
        &mut self,
        on_update: &mut dyn FnMut(&Progress),
    ) -> Result<(), ServeError> {
        while self.more_updates()
            && let Some(rollout) = self.collector.take_if_ready(self.n_steps)
        {
            self.ipc
                .publish_heartbeat(self.heartbeat(Phase::Updating))?;
            let updated = self.session.update(&rollout, self.collector.dropped())?;
            self.origin = WeightsOrigin::Update;
            self.publish(&updated.weights, WeightsOrigin::Update)?;
            on_update(&Progress {
                row: updated.row,
                session_updates: self.session.session_updates(),
                episodes_received: self.collector.episodes_seen(),
            });
        }
        Ok(())
    }

    /// Says it stops and saves the final checkpoint.
    fn finish(self) -> Result<ServeSummary, ServeError> {
        self.ipc
            .publish_heartbeat(self.heartbeat(Phase::Stopping))?;
        Ok(ServeSummary {
            session: self.session.finish()?,
            dropped: self.collector.dropped(),
            episodes_missing: self.gaps.missing(),
        })
    }

    /// The learner's heartbeat in `phase`.
    fn heartbeat(&self, phase: Phase) -> Heartbeat {
        let counters = self.session.trainer().counters();
        Heartbeat {
            t_ns: monotonic_ns(),
            policy_version: counters.policy_version,
            episodes: self.collector.episodes_seen(),
            dropped: self.collector.dropped().total(),
            counter: counters.updates,
            role: ProcessRole::Learner as u8,
            phase: phase as u8,
            ..Heartbeat::default()
        }
    }

    /// Publishes `weights`, the trainer's current actor, under its version as weights of
    /// `origin`.
    fn publish(&self, weights: &PolicyWeights, origin: WeightsOrigin) -> Result<(), ServeError> {
        let version = self.session.trainer().counters().policy_version;
        self.ipc
            .publish_weights(weights, version, origin, monotonic_ns())?;
        Ok(())
    }
}
