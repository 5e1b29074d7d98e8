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
//! A controller that plays a version newer than this learner's (a learner that restarted from
//! an older checkpoint) makes it carry on from past that version: it republishes its weights as
//! the next one and drops the older lineage's episodes
//! ([`RolloutCollector::start_lineage_at`]).
//! On a stop request (Ctrl-C) or after the requested number of updates it saves a final
//! checkpoint and returns. The run directory's files are those of [`crate::session`].

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use iceoryx2::service::Service;
use shared::config::WarmStartSettings;
use shared::msg::{Heartbeat, Phase, ProcessRole, WeightsOrigin};
use shared::policy::PolicyWeights;
use thiserror::Error;

use crate::clock::monotonic_ns;
use crate::export::policy_layout;
use crate::ipc::{IpcError, LearnerIpc};
use crate::rollout::{DropCounts, RolloutCollector};
use crate::session::{Progress, SessionError, SessionOptions, SessionSummary, TrainingSession};
use crate::trainer::Trainer;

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
}

/// How a `serve` session ended.
#[derive(Debug, Clone, PartialEq)]
pub struct ServeSummary {
    /// Updates, last policy version and final checkpoint.
    pub session: SessionSummary,
    /// Episodes dropped in this session, by reason.
    pub dropped: DropCounts,
}

/// Runs the learner until `stop` is set or `options.max_updates` updates are done; `on_update` is
/// called after every update.
pub fn serve<S: Service>(
    options: &ServeOptions,
    stop: &AtomicBool,
    on_update: &mut dyn FnMut(&Progress),
) -> Result<ServeSummary, ServeError> {
    let mut session = TrainingSession::open(&options.session)?;
    let layout = policy_layout(session.trainer());
    let ipc = LearnerIpc::<S>::open(&options.prefix, layout.n_params())?;
    tracing::info!(prefix = %options.prefix, %layout, "learner ready");
    let start_origin =
        if session.trainer().counters().updates > 0 || options.session.resume.is_some() {
            WeightsOrigin::Update
        } else {
            WeightsOrigin::Initial
        };
    publish(
        &ipc,
        session.trainer(),
        &session.save_policy()?,
        start_origin,
    )?;

    let settings = session.trainer().settings().clone();
    let mut collector = RolloutCollector::new(session.trainer().obs_dim(), settings.max_policy_lag);
    let mut last_heartbeat_ns = 0u64;
    let heartbeat = |trainer: &Trainer, collector: &RolloutCollector, phase: Phase| Heartbeat {
        t_ns: monotonic_ns(),
        policy_version: trainer.counters().policy_version,
        episodes: collector.episodes_seen(),
        dropped: collector.dropped().total(),
        counter: trainer.counters().updates,
        role: ProcessRole::Learner as u8,
        phase: phase as u8,
        ..Heartbeat::default()
    };
    let more_updates = |session: &TrainingSession| {
        options
            .max_updates
            .is_none_or(|n| session.session_updates() < n)
    };

    while !stop.load(Ordering::Relaxed) && more_updates(&session) {
        ipc.wait(WAIT)?;
        ipc.connect_late_subscribers()?;
        let version = session.trainer().counters().policy_version;
        ipc.drain_transitions(|t| collector.push(t, version))?;
        let newest_seen = collector.newest_version_seen();
        if newest_seen > version {
            // The controller plays a version this learner never published: a lineage before a
            // restart. Carry on past it with the current weights, so they are newer to it.
            let adopted = newest_seen + 1;
            let discarded = collector.start_lineage_at(adopted);
            session.adopt_version(adopted);
            tracing::info!(
                controller_version = newest_seen,
                adopted,
                discarded_episodes = discarded,
                "the controller plays a newer version than this learner's; carrying on from it"
            );
            publish(
                &ipc,
                session.trainer(),
                &session.save_policy()?,
                start_origin,
            )?;
        }
        let mut episode_error: Option<SessionError> = None;
        ipc.drain_episodes(|e| {
            if let Err(err) = session.record_episode(&e) {
                episode_error.get_or_insert(err);
            }
        })?;
        if let Some(err) = episode_error {
            return Err(err.into());
        }
        let now = monotonic_ns();
        if now.saturating_sub(last_heartbeat_ns) >= HEARTBEAT_PERIOD_NS {
            ipc.publish_heartbeat(heartbeat(session.trainer(), &collector, Phase::Collecting))?;
            last_heartbeat_ns = now;
        }

        if let Some(warm) = &options.warm_start
            && let Some(demos) = collector.take_demonstrations_if(warm.demo_episodes as usize)
        {
            ipc.publish_heartbeat(heartbeat(session.trainer(), &collector, Phase::Updating))?;
            let (stats, weights) = session.clone_demonstrations(&demos, warm)?;
            let discarded = collector.discard_rollout();
            tracing::info!(
                demonstrations = demos.len(),
                discarded_episodes = discarded,
                transitions = stats.transitions,
                epochs = stats.epochs,
                action_rmse_rad = stats.action_rmse_rad,
                value_rmse = stats.value_rmse,
                policy_version = session.trainer().counters().policy_version,
                "cloned the warm start's demonstrations"
            );
            publish(&ipc, session.trainer(), &weights, WeightsOrigin::Clone)?;
        }
        if options.clone_only {
            collector.take_if_ready(settings.n_steps);
            continue;
        }
        while more_updates(&session)
            && let Some(rollout) = collector.take_if_ready(settings.n_steps)
        {
            ipc.publish_heartbeat(heartbeat(session.trainer(), &collector, Phase::Updating))?;
            let updated = session.update(&rollout, collector.dropped())?;
            publish(
                &ipc,
                session.trainer(),
                &updated.weights,
                WeightsOrigin::Update,
            )?;
            on_update(&Progress {
                row: updated.row,
                session_updates: session.session_updates(),
                episodes_received: collector.episodes_seen(),
            });
        }
    }

    ipc.publish_heartbeat(heartbeat(session.trainer(), &collector, Phase::Stopping))?;
    Ok(ServeSummary {
        session: session.finish()?,
        dropped: collector.dropped(),
    })
}

/// Publishes `weights`, the trainer's current actor, under its version as weights of `origin`.
fn publish<S: Service>(
    ipc: &LearnerIpc<S>,
    trainer: &Trainer,
    weights: &PolicyWeights,
    origin: WeightsOrigin,
) -> Result<(), ServeError> {
    let version = trainer.counters().policy_version;
    ipc.publish_weights(weights, version, origin, monotonic_ns())?;
    Ok(())
}
