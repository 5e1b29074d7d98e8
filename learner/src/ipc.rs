//! The learner's side of the iceoryx2 services: [`LearnerIpc`], with [`IpcError`].
//!
//! | service | direction | port |
//! | --- | --- | --- |
//! | `{prefix}/transitions` | controller → learner | subscriber, buffer [`TRANSITIONS_BUFFER_DEFAULT`] |
//! | `{prefix}/transitions-ready` | controller → learner | listener: [`LearnerIpc::wait`] blocks on it with a timeout |
//! | `{prefix}/episodes` | controller → learner | subscriber |
//! | `{prefix}/weights` | learner → controller | publisher of `[f32]` slices under a [`WeightsHeader`] |
//! | `{prefix}/status` | both | heartbeat publisher |
//!
//! Every service comes from `shared::msg::services`, so both processes open them with identical
//! QoS. The node is created by `services::node`, with signal handling disabled (ctrlc owns SIGINT
//! and SIGTERM); with iceoryx2's default configuration, creating it also removes the resources of
//! dead nodes, so a learner or controller that was killed leaves nothing stale behind.

use std::time::Duration;

use iceoryx2::node::Node;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::service::Service;
use shared::msg::services::{self, ServiceError, TRANSITIONS_BUFFER_DEFAULT};
use shared::msg::{EpisodeSummary, Heartbeat, Transition, WeightsHeader, WeightsOrigin};
use shared::policy::PolicyWeights;
use thiserror::Error;

/// Name of the learner's iceoryx2 node.
pub const NODE_NAME: &str = "soundtap-learner";

/// A failure of the learner's transport.
#[derive(Debug, Error)]
pub enum IpcError {
    /// A node or service could not be set up.
    #[error(transparent)]
    Service(#[from] ServiceError),
    /// A port could not be created.
    #[error("cannot create the {port}: {reason}")]
    Port {
        /// Which port.
        port: &'static str,
        /// iceoryx2's reason.
        reason: String,
    },
    /// Receiving, waiting or sending failed.
    #[error("{action} failed: {reason}")]
    Transfer {
        /// What was being done.
        action: &'static str,
        /// iceoryx2's reason.
        reason: String,
    },
}

/// Builds an [`IpcError::Port`].
fn port_error(port: &'static str) -> impl FnOnce(&dyn std::fmt::Debug) -> IpcError {
    move |e| IpcError::Port {
        port,
        reason: format!("{e:?}"),
    }
}

/// Builds an [`IpcError::Transfer`].
fn transfer_error(action: &'static str) -> impl FnOnce(&dyn std::fmt::Debug) -> IpcError {
    move |e| IpcError::Transfer {
        action,
        reason: format!("{e:?}"),
    }
}

/// The learner's ports on every service, over the iceoryx2 transport `S`.
pub struct LearnerIpc<S: Service> {
    transitions: Subscriber<S, Transition, ()>,
    ready: Listener<S>,
    episodes: Subscriber<S, EpisodeSummary, ()>,
    weights: Publisher<S, [f32], WeightsHeader>,
    status: Publisher<S, Heartbeat, ()>,
    /// Kept for the ports' lifetime.
    _node: Node<S>,
}

impl<S: Service> LearnerIpc<S> {
    /// Opens (or creates) every service under `prefix`; the weights publisher can send `n_params`
    /// floats (`PolicyLayout::n_params()`).
    pub fn open(prefix: &str, n_params: usize) -> Result<Self, IpcError> {
        let node = services::node::<S>(NODE_NAME)?;
        let transitions = services::transitions(&node, prefix, TRANSITIONS_BUFFER_DEFAULT)?
            .subscriber_builder()
            .buffer_size(TRANSITIONS_BUFFER_DEFAULT)
            .create()
            .map_err(|e| port_error("transitions subscriber")(&e))?;
        let ready = services::transitions_ready(&node, prefix)?
            .listener_builder()
            .create()
            .map_err(|e| port_error("transitions-ready listener")(&e))?;
        let episodes = services::episodes(&node, prefix)?
            .subscriber_builder()
            .create()
            .map_err(|e| port_error("episodes subscriber")(&e))?;
        let weights = services::weights_publisher(&services::weights(&node, prefix)?, n_params)?;
        let status = services::status(&node, prefix)?
            .publisher_builder()
            .create()
            .map_err(|e| port_error("status publisher")(&e))?;
        Ok(Self {
            transitions,
            ready,
            episodes,
            weights,
            status,
            _node: node,
        })
    }

    /// Blocks until the controller signals waiting transitions, `timeout` passes or a signal
    /// (Ctrl-C) interrupts the wait; the caller then looks at its stop flag.
    pub fn wait(&self, timeout: Duration) -> Result<(), IpcError> {
        match self.ready.timed_wait(|_| {}, timeout) {
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(()),
            Err(e) => Err(transfer_error("waiting for transitions")(&e)),
        }
    }

    /// Hands every waiting transition to `sink`; returns how many there were.
    pub fn drain_transitions(&self, mut sink: impl FnMut(Transition)) -> Result<usize, IpcError> {
        let mut n = 0;
        while let Some(sample) = self
            .transitions
            .receive()
            .map_err(|e| transfer_error("receiving transitions")(&e))?
        {
            sink(*sample.payload());
            n += 1;
        }
        Ok(n)
    }

    /// Hands every waiting episode summary to `sink`; returns how many there were.
    pub fn drain_episodes(&self, mut sink: impl FnMut(EpisodeSummary)) -> Result<usize, IpcError> {
        let mut n = 0;
        while let Some(sample) = self
            .episodes
            .receive()
            .map_err(|e| transfer_error("receiving episode summaries")(&e))?
        {
            sink(*sample.payload());
            n += 1;
        }
        Ok(n)
    }

    /// Publishes `weights` as `version` of `origin`, with the layout hash, parameter count and
    /// checksum in the header; `t_send_ns` is the learner's CLOCK_MONOTONIC.
    pub fn publish_weights(
        &self,
        weights: &PolicyWeights,
        version: u64,
        origin: WeightsOrigin,
        t_send_ns: u64,
    ) -> Result<(), IpcError> {
        let params = weights.params();
        let mut sample = self
            .weights
            .loan_slice_uninit(params.len())
            .map_err(|e| transfer_error("loaning a weights sample")(&e))?;
        *sample.user_header_mut() = WeightsHeader {
            origin: origin as u32,
            ..weights.weights_header(version, t_send_ns)
        };
        sample
            .write_from_slice(params)
            .send()
            .map(|_| ())
            .map_err(|e| transfer_error("sending weights")(&e))
    }

    /// Connects subscribers that joined since the last send and hands them the newest weights
    /// (the service's history), so a controller started after the learner's last publish still
    /// gets the current policy.
    pub fn connect_late_subscribers(&self) -> Result<(), IpcError> {
        self.weights
            .update_connections()
            .map_err(|e| transfer_error("connecting weights subscribers")(&e))?;
        self.status
            .update_connections()
            .map_err(|e| transfer_error("connecting status subscribers")(&e))
    }

    /// Publishes one heartbeat.
    pub fn publish_heartbeat(&self, heartbeat: Heartbeat) -> Result<(), IpcError> {
        self.status
            .send_copy(heartbeat)
            .map(|_| ())
            .map_err(|e| transfer_error("sending a heartbeat")(&e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::prelude::ipc;
    use shared::policy::{Activation, PolicyLayout, validate_weights};

    fn prefix(test: &str) -> String {
        format!("test-{}-learner-{test}", std::process::id())
    }

    #[test]
    fn transitions_published_by_a_controller_are_drained_after_a_wake_up() {
        let prefix = prefix("drain");
        let layout = PolicyLayout::new(6, Activation::Tanh);
        let sut = LearnerIpc::<ipc::Service>::open(&prefix, layout.n_params()).unwrap();
        let node = services::node::<ipc::Service>("test-controller").unwrap();
        let publisher = services::transitions(&node, &prefix, TRANSITIONS_BUFFER_DEFAULT)
            .unwrap()
            .publisher_builder()
            .create()
            .unwrap();
        let notifier = services::transitions_ready(&node, &prefix)
            .unwrap()
            .notifier_builder()
            .create()
            .unwrap();
        for step in 0..3 {
            publisher
                .send_copy(Transition {
                    step,
                    ..Transition::default()
                })
                .unwrap();
        }
        notifier.notify().unwrap();
        sut.wait(Duration::from_secs(5)).unwrap();
        let mut steps = Vec::new();
        assert_eq!(sut.drain_transitions(|t| steps.push(t.step)).unwrap(), 3);
        assert_eq!(steps, vec![0, 1, 2]);
    }

    #[test]
    fn published_weights_pass_the_controllers_checks() {
        let prefix = prefix("weights");
        let layout = PolicyLayout::new(6, Activation::Relu);
        let weights = PolicyWeights::initial(layout, 3).unwrap();
        let node = services::node::<ipc::Service>("test-controller").unwrap();
        let subscriber = services::weights(&node, &prefix)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let sut = LearnerIpc::<ipc::Service>::open(&prefix, layout.n_params()).unwrap();
        sut.publish_weights(&weights, 4, WeightsOrigin::Update, 123)
            .unwrap();
        let sample = subscriber.receive().unwrap().expect("a weights sample");
        let header = *sample.user_header();
        assert_eq!(header.version, 4);
        assert_eq!(header.weights_origin(), WeightsOrigin::Update);
        validate_weights(&header, sample.payload(), &layout).unwrap();
        assert_eq!(sample.payload(), weights.params());
    }

    #[test]
    fn a_controller_that_joins_after_the_publish_gets_the_newest_weights() {
        let prefix = prefix("late");
        let layout = PolicyLayout::new(6, Activation::Relu);
        let weights = PolicyWeights::initial(layout, 3).unwrap();
        let sut = LearnerIpc::<ipc::Service>::open(&prefix, layout.n_params()).unwrap();
        sut.publish_weights(&weights, 1, WeightsOrigin::Initial, 5)
            .unwrap();
        let node = services::node::<ipc::Service>("test-controller").unwrap();
        let subscriber = services::weights(&node, &prefix)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        assert!(subscriber.receive().unwrap().is_none());
        sut.connect_late_subscribers().unwrap();
        let sample = subscriber.receive().unwrap().expect("the history sample");
        assert_eq!(sample.user_header().version, 1);
        assert_eq!(sample.payload(), weights.params());
    }

    #[test]
    fn an_invalid_prefix_is_reported() {
        let err = LearnerIpc::<ipc::Service>::open("bad\u{fc}prefix", 10)
            .err()
            .unwrap();
        assert!(matches!(err, IpcError::Service(_)), "{err}");
    }
}
