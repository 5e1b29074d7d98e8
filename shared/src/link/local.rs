//! The link's ports on the local iceoryx2 services, one set per [`LinkRole`].
//!
//! | role | reads locally (and sends) | publishes locally (what arrived) |
//! | --- | --- | --- |
//! | hand | transitions, episodes, the controller's heartbeats | weights, the learner's heartbeats |
//! | workstation | weights, the learner's heartbeats | transitions (and the ready event), episodes, the controller's heartbeats |
//!
//! Each end reads heartbeats of its own process's role only, so the ones it publishes for the
//! peer never travel back. Every port comes from `msg::services`, with the same QoS as the
//! controller's and the learner's.

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use thiserror::Error;

use super::LinkRole;
use super::wire::{Frame, TRANSITIONS_PER_FRAME, WeightsFrame};
use crate::msg::services::{self, PubSubService, ServiceError};
use crate::msg::{EpisodeSummary, Heartbeat, ProcessRole, Transition, WeightsHeader};

/// A local port failed.
#[derive(Debug, Error)]
pub enum LocalError {
    /// A node or service could not be set up.
    #[error(transparent)]
    Service(#[from] ServiceError),
    /// A port could not be created or used.
    #[error("the link's {port}: {reason}")]
    Port {
        /// Which port.
        port: &'static str,
        /// iceoryx2's reason.
        reason: String,
    },
}

fn port_error(port: &'static str) -> impl Fn(&dyn std::fmt::Debug) -> LocalError {
    move |e| LocalError::Port {
        port,
        reason: format!("{e:?}"),
    }
}

/// The hand's publisher of the weights that arrive.
type WeightsPublisher = Publisher<ipc::Service, [f32], WeightsHeader>;

/// The hand's ports.
struct HandPorts {
    transitions: Subscriber<ipc::Service, Transition, ()>,
    episodes: Subscriber<ipc::Service, EpisodeSummary, ()>,
    weights_service: PubSubService<ipc::Service, [f32], WeightsHeader>,
    /// Created at the first weights, for their length (and again for a longer policy).
    weights: Option<(usize, WeightsPublisher)>,
}

/// The workstation's ports.
struct WorkstationPorts {
    weights: Subscriber<ipc::Service, [f32], WeightsHeader>,
    transitions: Publisher<ipc::Service, Transition, ()>,
    ready: Notifier<ipc::Service>,
    episodes: Publisher<ipc::Service, EpisodeSummary, ()>,
}

enum RolePorts {
    Hand(HandPorts),
    Workstation(Box<WorkstationPorts>),
}

/// Every local port of one end, with its node.
pub struct LocalPorts {
    role: LinkRole,
    ports: RolePorts,
    status_in: Subscriber<ipc::Service, Heartbeat, ()>,
    status_out: Publisher<ipc::Service, Heartbeat, ()>,
    _node: Node<ipc::Service>,
}

impl LocalPorts {
    /// Opens `role`'s ports under `prefix`; the hand buffers `transitions_buffer_len` transitions.
    pub fn open(
        role: LinkRole,
        prefix: &str,
        transitions_buffer_len: usize,
    ) -> Result<Self, LocalError> {
        let node = services::node::<ipc::Service>(&format!("soundtap-link-{role}"))?;
        let ports = match role {
            LinkRole::Hand => RolePorts::Hand(HandPorts {
                transitions: services::transitions(&node, prefix, transitions_buffer_len)?
                    .subscriber_builder()
                    .buffer_size(transitions_buffer_len)
                    .create()
                    .map_err(|e| port_error("transitions subscriber")(&e))?,
                episodes: services::episodes(&node, prefix)?
                    .subscriber_builder()
                    .create()
                    .map_err(|e| port_error("episodes subscriber")(&e))?,
                weights_service: services::weights(&node, prefix)?,
                weights: None,
            }),
            LinkRole::Workstation => RolePorts::Workstation(Box::new(WorkstationPorts {
                weights: services::weights(&node, prefix)?
                    .subscriber_builder()
                    .create()
                    .map_err(|e| port_error("weights subscriber")(&e))?,
                transitions: services::transitions(&node, prefix, transitions_buffer_len)?
                    .publisher_builder()
                    .create()
                    .map_err(|e| port_error("transitions publisher")(&e))?,
                ready: services::transitions_ready(&node, prefix)?
                    .notifier_builder()
                    .create()
                    .map_err(|e| port_error("transitions-ready notifier")(&e))?,
                episodes: services::episodes(&node, prefix)?
                    .publisher_builder()
                    .create()
                    .map_err(|e| port_error("episodes publisher")(&e))?,
            })),
        };
        let status = services::status(&node, prefix)?;
        Ok(Self {
            role,
            ports,
            status_in: status
                .subscriber_builder()
                .create()
                .map_err(|e| port_error("status subscriber")(&e))?,
            status_out: status
                .publisher_builder()
                .create()
                .map_err(|e| port_error("status publisher")(&e))?,
            _node: node,
        })
    }

    /// The process role whose heartbeats this end reads and sends.
    fn local_process(&self) -> ProcessRole {
        match self.role {
            LinkRole::Hand => ProcessRole::Controller,
            LinkRole::Workstation => ProcessRole::Learner,
        }
    }

    /// Hands every frame waiting on the local services to `sink`: transitions in batches of at
    /// most [`TRANSITIONS_PER_FRAME`], the rest one per frame.
    pub fn drain(&mut self, sink: &mut dyn FnMut(Frame)) -> Result<(), LocalError> {
        let own = self.local_process() as u8;
        while let Some(sample) = self
            .status_in
            .receive()
            .map_err(|e| port_error("status subscriber")(&e))?
        {
            if sample.payload().role == own {
                sink(Frame::Heartbeat(*sample.payload()));
            }
        }
        match &mut self.ports {
            RolePorts::Hand(hand) => {
                let mut batch = Vec::with_capacity(TRANSITIONS_PER_FRAME);
                while let Some(sample) = hand
                    .transitions
                    .receive()
                    .map_err(|e| port_error("transitions subscriber")(&e))?
                {
                    batch.push(*sample.payload());
                    if batch.len() == TRANSITIONS_PER_FRAME {
                        sink(Frame::Transitions(std::mem::take(&mut batch)));
                    }
                }
                if !batch.is_empty() {
                    sink(Frame::Transitions(batch));
                }
                while let Some(sample) = hand
                    .episodes
                    .receive()
                    .map_err(|e| port_error("episodes subscriber")(&e))?
                {
                    sink(Frame::Episode(*sample.payload()));
                }
            }
            RolePorts::Workstation(ws) => {
                while let Some(sample) = ws
                    .weights
                    .receive()
                    .map_err(|e| port_error("weights subscriber")(&e))?
                {
                    sink(Frame::Weights(WeightsFrame {
                        header: *sample.user_header(),
                        params: sample.payload().to_vec(),
                    }));
                }
            }
        }
        Ok(())
    }

    /// Publishes a frame that arrived from the peer on the local service it belongs to; returns
    /// false for a frame this end does not take (the peer's role's own kinds).
    pub fn publish(&mut self, frame: &Frame) -> Result<bool, LocalError> {
        let own = self.local_process() as u8;
        match (&mut self.ports, frame) {
            (_, Frame::Heartbeat(beat)) if beat.role != own => {
                self.status_out
                    .send_copy(*beat)
                    .map_err(|e| port_error("status publisher")(&e))?;
            }
            (RolePorts::Hand(hand), Frame::Weights(weights)) => publish_weights(hand, weights)?,
            (RolePorts::Workstation(ws), Frame::Transitions(batch)) => {
                for transition in batch {
                    ws.transitions
                        .send_copy(*transition)
                        .map_err(|e| port_error("transitions publisher")(&e))?;
                }
                ws.ready
                    .notify()
                    .map_err(|e| port_error("transitions-ready notifier")(&e))?;
            }
            (RolePorts::Workstation(ws), Frame::Episode(summary)) => {
                ws.episodes
                    .send_copy(*summary)
                    .map_err(|e| port_error("episodes publisher")(&e))?;
            }
            _ => return Ok(false),
        }
        Ok(true)
    }

    /// Connects subscribers that joined late to the publishers' history (the newest weights and
    /// heartbeat).
    pub fn connect_late_subscribers(&self) -> Result<(), LocalError> {
        if let RolePorts::Hand(HandPorts {
            weights: Some((_, publisher)),
            ..
        }) = &self.ports
        {
            publisher
                .update_connections()
                .map_err(|e| port_error("weights publisher")(&e))?;
        }
        self.status_out
            .update_connections()
            .map_err(|e| port_error("status publisher")(&e))
    }
}

/// Publishes a weights frame on the hand, as it arrived: the controller validates it (layout
/// hash, parameter count, checksum, finite values) as it validates a local learner's.
fn publish_weights(hand: &mut HandPorts, weights: &WeightsFrame) -> Result<(), LocalError> {
    let len = weights.params.len();
    let fits = hand.weights.as_ref().is_some_and(|(max, _)| *max >= len);
    if !fits {
        hand.weights = None;
        let publisher = services::weights_publisher(&hand.weights_service, len.max(1))?;
        hand.weights = Some((len.max(1), publisher));
    }
    let Some((_, publisher)) = &hand.weights else {
        return Ok(());
    };
    let mut sample = publisher
        .loan_slice_uninit(len)
        .map_err(|e| port_error("weights publisher")(&e))?;
    *sample.user_header_mut() = weights.header;
    sample
        .write_from_slice(&weights.params)
        .send()
        .map(|_| ())
        .map_err(|e| port_error("weights publisher")(&e))
}
