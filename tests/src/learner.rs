//! A learner's end of the services, for tests that talk to a real controller process:
//! [`TestLearner`] subscribes to transitions and episode summaries, publishes weights and a
//! learner heartbeat, and gathers what arrives into [`Received`].

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use shared::msg::services::{self, TRANSITIONS_BUFFER_DEFAULT};
use shared::msg::{EpisodeSummary, Heartbeat, ProcessRole, Transition, WeightsHeader};
use shared::policy::PolicyWeights;

/// Everything received so far, in arrival order.
#[derive(Debug, Clone, Default)]
pub struct Received {
    /// Transitions.
    pub transitions: Vec<Transition>,
    /// Episode summaries.
    pub summaries: Vec<EpisodeSummary>,
}

/// The learner's ports under one service prefix, on a node of their own (`ipc` transport).
#[derive(Debug)]
pub struct TestLearner {
    transitions: Subscriber<ipc::Service, Transition, ()>,
    episodes: Subscriber<ipc::Service, EpisodeSummary, ()>,
    weights: Publisher<ipc::Service, [f32], WeightsHeader>,
    status: Publisher<ipc::Service, Heartbeat, ()>,
    // Declared last: ports are dropped before their node.
    _node: Node<ipc::Service>,
}

impl TestLearner {
    /// Opens the services under `prefix` with the controller's default QoS, for weights of up
    /// to `n_params` values.
    pub fn open(prefix: &str, n_params: usize) -> Self {
        set_log_level(LogLevel::Error);
        let node = services::node::<ipc::Service>(&format!("{prefix}-learner")).unwrap();
        let transitions = services::transitions(&node, prefix, TRANSITIONS_BUFFER_DEFAULT)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let episodes = services::episodes(&node, prefix)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let weights_service = services::weights(&node, prefix).unwrap();
        let weights = services::weights_publisher(&weights_service, n_params).unwrap();
        let status = services::status(&node, prefix)
            .unwrap()
            .publisher_builder()
            .create()
            .unwrap();
        Self {
            transitions,
            episodes,
            weights,
            status,
            _node: node,
        }
    }

    /// Moves everything waiting into `into`; returns how many messages arrived.
    pub fn receive(&self, into: &mut Received) -> usize {
        let mut n = 0;
        while let Some(sample) = self.transitions.receive().unwrap() {
            into.transitions.push(*sample.payload());
            n += 1;
        }
        while let Some(sample) = self.episodes.receive().unwrap() {
            into.summaries.push(*sample.payload());
            n += 1;
        }
        n
    }

    /// Publishes `weights` as `version` with a valid header (layout hash, count, checksum),
    /// and a learner heartbeat.
    pub fn publish_weights(&self, weights: &PolicyWeights, version: u64) {
        let sample = self
            .weights
            .loan_slice_uninit(weights.params().len())
            .unwrap();
        let mut sample = sample.write_from_slice(weights.params());
        *sample.user_header_mut() = weights.weights_header(version, 0);
        sample.send().unwrap();
        self.status
            .send_copy(Heartbeat {
                role: ProcessRole::Learner as u8,
                policy_version: version,
                ..Heartbeat::default()
            })
            .unwrap();
    }
}
