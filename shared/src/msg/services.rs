//! The iceoryx2 services both processes open, with their names and QoS in one place.
//!
//! Each function opens the service or creates it, always with the same settings, so that the
//! controller and the learner agree whichever starts first (the creator fixes the settings; an
//! opener that asks for more fails with a [`ServiceError`] naming the service). Every function is
//! generic over the transport `S` (`ipc::Service` in production, `local::Service` in tests).
//!
//! | [`ServiceKind`] | name | pattern | payload | QoS |
//! |---|---|---|---|---|
//! | `Transitions` | `{prefix}/transitions` | pub-sub | [`Transition`] | buffer ≥ one rollout ([`TRANSITIONS_BUFFER_DEFAULT`]), history 0, safe overflow, 1 publisher, 2 subscribers |
//! | `TransitionsReady` | `{prefix}/transitions-ready` | event | — | 1 notifier, 2 listeners; wakes the learner after a batch |
//! | `Episodes` | `{prefix}/episodes` | pub-sub | [`EpisodeSummary`] | buffer [`EPISODES_BUFFER`], history 0, safe overflow, 1 publisher, 4 subscribers |
//! | `Weights` | `{prefix}/weights` | pub-sub | `[f32]` + [`WeightsHeader`] | history 1 (a late controller gets the latest), buffer 1, 1 borrowed sample, safe overflow, 1 publisher, 2 subscribers |
//! | `Status` | `{prefix}/status` | pub-sub | [`Heartbeat`] | buffer [`STATUS_BUFFER`], history 1, safe overflow, 2 publishers (one per process), 4 subscribers |
//!
//! Safe overflow means a slow or absent subscriber never blocks a publisher: its oldest samples
//! are overwritten (the controller counts transitions it could not hand over itself).
//!
//! Nodes come from [`node`], with signal handling disabled (the binaries install `ctrlc`, which
//! owns SIGINT and SIGTERM). With iceoryx2's default configuration, creating a node or opening a
//! service first removes the resources of dead nodes, so a crashed peer leaves nothing stale.

use std::fmt;

use iceoryx2::node::NodeCreationFailure;
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::{
    Builder as PubSubBuilder, PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::{event, publish_subscribe};
use iceoryx2::service::service_name::ServiceNameError;
use thiserror::Error;

use super::{EpisodeSummary, Heartbeat, Transition, WeightsHeader};

/// Transitions the subscriber's buffer holds by default: two rollouts of the default 2048.
pub const TRANSITIONS_BUFFER_DEFAULT: usize = 4096;
/// Episode summaries a subscriber's buffer holds (a 4096-step rollout of 50-step episodes is 82).
pub const EPISODES_BUFFER: usize = 256;
/// Heartbeats a subscriber's buffer holds.
pub const STATUS_BUFFER: usize = 16;

/// A publish-subscribe service's port factory.
pub type PubSubService<S, Payload, Header = ()> =
    publish_subscribe::PortFactory<S, Payload, Header>;
/// An event service's port factory.
pub type EventService<S> = event::PortFactory<S>;

/// One of the services soundtap uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ServiceKind {
    /// Controller → learner: every step.
    Transitions,
    /// Controller → learner: "transitions are waiting" wake-up.
    TransitionsReady,
    /// Controller → learner: one summary per episode.
    Episodes,
    /// Learner → controller: new policy weights.
    Weights,
    /// Both ways: heartbeats.
    Status,
}

impl ServiceKind {
    /// Last component of the service name.
    pub fn suffix(self) -> &'static str {
        match self {
            Self::Transitions => "transitions",
            Self::TransitionsReady => "transitions-ready",
            Self::Episodes => "episodes",
            Self::Weights => "weights",
            Self::Status => "status",
        }
    }
}

impl fmt::Display for ServiceKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.suffix())
    }
}

/// A service, node or port that could not be set up.
#[derive(Debug, Clone, Error)]
pub enum ServiceError {
    /// `{prefix}/{suffix}` is not a valid iceoryx2 service name (1-255 printable ASCII bytes,
    /// not starting with `iox2://`).
    #[error("invalid name {name:?} for the {kind} service: {source}")]
    InvalidName {
        /// The service.
        kind: ServiceKind,
        /// The name that was built.
        name: String,
        /// iceoryx2's reason.
        source: ServiceNameError,
    },
    /// Not a valid iceoryx2 node name (at most 128 bytes).
    #[error("invalid node name {name:?}: {source}")]
    InvalidNodeName {
        /// The name given.
        name: String,
        /// iceoryx2's reason.
        source: SemanticStringError,
    },
    /// The node could not be created.
    #[error("cannot create iceoryx2 node {name:?}: {source}")]
    Node {
        /// The node's name.
        name: String,
        /// iceoryx2's reason.
        source: NodeCreationFailure,
    },
    /// A publish-subscribe service could not be opened or created.
    #[error("cannot open or create the {kind} service {name:?}: {source}{}", open_hint(.source))]
    PublishSubscribe {
        /// The service.
        kind: ServiceKind,
        /// Its full name.
        name: String,
        /// iceoryx2's reason.
        source: PublishSubscribeOpenOrCreateError,
    },
    /// An event service could not be opened or created.
    #[error("cannot open or create the {kind} event service {name:?}: {source}")]
    Event {
        /// The service.
        kind: ServiceKind,
        /// Its full name.
        name: String,
        /// iceoryx2's reason.
        source: EventOpenOrCreateError,
    },
    /// A publisher could not be created (for instance: another process already publishes).
    #[error("cannot create a publisher on the {kind} service: {source}")]
    Publisher {
        /// The service.
        kind: ServiceKind,
        /// iceoryx2's reason.
        source: PublisherCreateError,
    },
}

/// A few words on the likely cause of a failed open.
fn open_hint(err: &PublishSubscribeOpenOrCreateError) -> &'static str {
    use PublishSubscribeOpenError as E;
    match err {
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(E::IncompatibleTypes) => {
            " (the other process was built with another version of the message type)"
        }
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
            E::DoesNotSupportRequestedMinBufferSize
            | E::DoesNotSupportRequestedMinHistorySize
            | E::DoesNotSupportRequestedMinSubscriberBorrowedSamples
            | E::DoesNotSupportRequestedAmountOfPublishers
            | E::DoesNotSupportRequestedAmountOfSubscribers
            | E::IncompatibleOverflowBehavior,
        ) => " (the service exists with other QoS settings: both processes must use the same)",
        _ => "",
    }
}

/// An iceoryx2 node named `name`, with signal handling left to the process (`ctrlc`).
///
/// With the default iceoryx2 configuration, creating it cleans up the resources of dead nodes.
pub fn node<S: Service>(name: &str) -> Result<Node<S>, ServiceError> {
    let node_name = NodeName::new(name).map_err(|source| ServiceError::InvalidNodeName {
        name: name.to_owned(),
        source,
    })?;
    NodeBuilder::new()
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<S>()
        .map_err(|source| ServiceError::Node {
            name: name.to_owned(),
            source,
        })
}

/// The full name of `kind` under `prefix`: `{prefix}/{suffix}`.
pub fn service_name(prefix: &str, kind: ServiceKind) -> Result<ServiceName, ServiceError> {
    let name = format!("{prefix}/{}", kind.suffix());
    ServiceName::new(&name).map_err(|source| ServiceError::InvalidName { kind, name, source })
}

/// The transitions service; `buffer_size` must hold at least one rollout
/// ([`TRANSITIONS_BUFFER_DEFAULT`]).
pub fn transitions<S: Service>(
    node: &Node<S>,
    prefix: &str,
    buffer_size: usize,
) -> Result<PubSubService<S, Transition>, ServiceError> {
    let kind = ServiceKind::Transitions;
    let name = service_name(prefix, kind)?;
    transitions_builder(node, &name, buffer_size)
        .open_or_create()
        .map_err(|source| pub_sub_error(kind, &name, source))
}

/// The transitions service named `name` with all its attributes, not yet opened: what
/// [`transitions`] opens, and what a relay that needs more ports than soundtap's own raises them
/// on before creating it.
pub fn transitions_builder<S: Service>(
    node: &Node<S>,
    name: &ServiceName,
    buffer_size: usize,
) -> PubSubBuilder<Transition, (), S> {
    node.service_builder(name)
        .publish_subscribe::<Transition>()
        .subscriber_max_buffer_size(buffer_size)
        .history_size(0)
        .enable_safe_overflow(true)
        .max_publishers(1)
        .max_subscribers(2)
}

/// The event that wakes the learner when transitions are waiting.
pub fn transitions_ready<S: Service>(
    node: &Node<S>,
    prefix: &str,
) -> Result<EventService<S>, ServiceError> {
    let kind = ServiceKind::TransitionsReady;
    let name = service_name(prefix, kind)?;
    node.service_builder(&name)
        .event()
        .max_notifiers(1)
        .max_listeners(2)
        .open_or_create()
        .map_err(|source| ServiceError::Event {
            kind,
            name: name.to_string(),
            source,
        })
}

/// The episode-summary service.
pub fn episodes<S: Service>(
    node: &Node<S>,
    prefix: &str,
) -> Result<PubSubService<S, EpisodeSummary>, ServiceError> {
    let kind = ServiceKind::Episodes;
    let name = service_name(prefix, kind)?;
    node.service_builder(&name)
        .publish_subscribe::<EpisodeSummary>()
        .subscriber_max_buffer_size(EPISODES_BUFFER)
        .history_size(0)
        .enable_safe_overflow(true)
        .max_publishers(1)
        .max_subscribers(4)
        .open_or_create()
        .map_err(|source| pub_sub_error(kind, &name, source))
}

/// The weights service: an `[f32]` payload (the flat policy parameters) under a
/// [`WeightsHeader`]; history 1, so a subscriber that joins late gets the newest weights.
pub fn weights<S: Service>(
    node: &Node<S>,
    prefix: &str,
) -> Result<PubSubService<S, [f32], WeightsHeader>, ServiceError> {
    let kind = ServiceKind::Weights;
    let name = service_name(prefix, kind)?;
    weights_builder(node, &name)
        .open_or_create()
        .map_err(|source| pub_sub_error(kind, &name, source))
}

/// The weights service named `name` with all its attributes, not yet opened (see
/// [`transitions_builder`]).
pub fn weights_builder<S: Service>(
    node: &Node<S>,
    name: &ServiceName,
) -> PubSubBuilder<[f32], WeightsHeader, S> {
    node.service_builder(name)
        .publish_subscribe::<[f32]>()
        .user_header::<WeightsHeader>()
        .history_size(1)
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(1)
        .enable_safe_overflow(true)
        .max_publishers(1)
        .max_subscribers(2)
}

/// The learner's weights publisher, able to loan slices of `n_params` floats
/// (`PolicyLayout::n_params()`).
pub fn weights_publisher<S: Service>(
    service: &PubSubService<S, [f32], WeightsHeader>,
    n_params: usize,
) -> Result<Publisher<S, [f32], WeightsHeader>, ServiceError> {
    service
        .publisher_builder()
        .initial_max_slice_len(n_params)
        .create()
        .map_err(|source| ServiceError::Publisher {
            kind: ServiceKind::Weights,
            source,
        })
}

/// The heartbeat service both processes publish on.
pub fn status<S: Service>(
    node: &Node<S>,
    prefix: &str,
) -> Result<PubSubService<S, Heartbeat>, ServiceError> {
    let kind = ServiceKind::Status;
    let name = service_name(prefix, kind)?;
    node.service_builder(&name)
        .publish_subscribe::<Heartbeat>()
        .subscriber_max_buffer_size(STATUS_BUFFER)
        .history_size(1)
        .enable_safe_overflow(true)
        .max_publishers(2)
        .max_subscribers(4)
        .open_or_create()
        .map_err(|source| pub_sub_error(kind, &name, source))
}

/// A [`ServiceError::PublishSubscribe`] for `kind`.
fn pub_sub_error(
    kind: ServiceKind,
    name: &ServiceName,
    source: PublishSubscribeOpenOrCreateError,
) -> ServiceError {
    ServiceError::PublishSubscribe {
        kind,
        name: name.to_string(),
        source,
    }
}

#[cfg(test)]
mod tests {
    use iceoryx2::port::update_connections::UpdateConnections;

    use super::*;
    use crate::policy::{Activation, PolicyLayout, PolicyWeights, validate_weights};

    /// A prefix no other test (or test process) uses.
    fn prefix(test: &str) -> String {
        format!("test-{}-services-{test}", std::process::id())
    }

    fn test_node() -> Node<ipc::Service> {
        node::<ipc::Service>("").unwrap()
    }

    #[test]
    fn service_names_sit_under_the_prefix() {
        let name = service_name("run7", ServiceKind::TransitionsReady).unwrap();
        assert_eq!(name.as_str(), "run7/transitions-ready");
    }

    #[test]
    fn an_invalid_prefix_is_a_name_error_naming_the_service() {
        let err = transitions(&test_node(), "bad-ü", 16).unwrap_err();
        assert!(
            matches!(
                err,
                ServiceError::InvalidName {
                    kind: ServiceKind::Transitions,
                    ..
                }
            ),
            "{err}"
        );
        assert!(err.to_string().contains("transitions service"), "{err}");
        let long = "x".repeat(300);
        assert!(matches!(
            weights(&test_node(), &long),
            Err(ServiceError::InvalidName {
                kind: ServiceKind::Weights,
                ..
            })
        ));
    }

    #[test]
    fn an_invalid_node_name_is_rejected() {
        let err = node::<ipc::Service>(&"n".repeat(200)).unwrap_err();
        assert!(matches!(err, ServiceError::InvalidNodeName { .. }), "{err}");
    }

    #[test]
    fn every_service_opens_twice_with_the_same_settings() {
        let prefix = prefix("all");
        let a = test_node();
        let b = test_node();
        for node in [&a, &b] {
            transitions(node, &prefix, TRANSITIONS_BUFFER_DEFAULT).unwrap();
            transitions_ready(node, &prefix).unwrap();
            episodes(node, &prefix).unwrap();
            weights(node, &prefix).unwrap();
            status(node, &prefix).unwrap();
        }
    }

    #[test]
    fn a_transition_goes_through() {
        let prefix = prefix("transition");
        let node = test_node();
        let service = transitions(&node, &prefix, TRANSITIONS_BUFFER_DEFAULT).unwrap();
        let subscriber = service.subscriber_builder().create().unwrap();
        let publisher = service.publisher_builder().create().unwrap();
        let sent = Transition {
            episode: 3,
            step: 17,
            obs_len: 6,
            action: 0.25,
            log_prob: -1.5,
            ..Transition::default()
        };
        assert_eq!(publisher.send_copy(sent).unwrap(), 1);
        let got = subscriber.receive().unwrap().expect("one sample");
        assert_eq!(*got.payload(), sent);
        assert!(subscriber.receive().unwrap().is_none());
    }

    #[test]
    fn the_ready_event_wakes_a_listener() {
        let prefix = prefix("ready");
        let node = test_node();
        let service = transitions_ready(&node, &prefix).unwrap();
        let listener = service.listener_builder().create().unwrap();
        let notifier = service.notifier_builder().create().unwrap();
        notifier.notify().unwrap();
        let mut events = 0;
        listener.try_wait(|_| events += 1).unwrap();
        assert_eq!(events, 1);
    }

    #[test]
    fn a_weights_message_of_the_paper_actor_goes_through_and_validates() {
        let layout = PolicyLayout::new(6, Activation::Relu);
        assert_eq!(layout.n_network_params(), 17_538);
        assert_eq!(layout.n_params(), 17_550);
        let weights_sent = PolicyWeights::initial(layout, 111).unwrap();
        let prefix = prefix("weights");
        let node = test_node();
        let service = weights(&node, &prefix).unwrap();
        let subscriber = service.subscriber_builder().create().unwrap();
        let publisher = weights_publisher(&service, layout.n_params()).unwrap();

        let mut sample = publisher.loan_slice_uninit(layout.n_params()).unwrap();
        *sample.user_header_mut() = weights_sent.weights_header(1, 123);
        sample
            .write_from_slice(weights_sent.params())
            .send()
            .unwrap();

        let got = subscriber.receive().unwrap().expect("one sample");
        assert_eq!(got.user_header().version, 1);
        assert_eq!(got.payload(), weights_sent.params());
        assert_eq!(
            validate_weights(got.user_header(), got.payload(), &layout),
            Ok(())
        );
    }

    #[test]
    fn a_late_weights_subscriber_gets_the_latest_version() {
        let prefix = prefix("late");
        let node = test_node();
        let service = weights(&node, &prefix).unwrap();
        let publisher = weights_publisher(&service, 4).unwrap();
        for version in 1..=2u64 {
            let mut sample = publisher.loan_slice_uninit(4).unwrap();
            sample.user_header_mut().version = version;
            sample
                .write_from_slice(&[version as f32; 4])
                .send()
                .unwrap();
        }
        let subscriber = service.subscriber_builder().create().unwrap();
        publisher.update_connections().unwrap();
        let got = subscriber.receive().unwrap().expect("the history sample");
        assert_eq!(got.user_header().version, 2);
        assert_eq!(got.payload(), &[2.0; 4]);
    }

    #[test]
    fn a_second_weights_publisher_is_refused() {
        let prefix = prefix("two-learners");
        let node = test_node();
        let service = weights(&node, &prefix).unwrap();
        let _first = weights_publisher(&service, 4).unwrap();
        let err = weights_publisher(&service, 4).unwrap_err();
        assert!(
            matches!(
                err,
                ServiceError::Publisher {
                    kind: ServiceKind::Weights,
                    ..
                }
            ),
            "{err}"
        );
    }

    #[test]
    fn opening_with_a_larger_buffer_than_the_creator_fails_with_a_hint() {
        let prefix = prefix("qos");
        let node = test_node();
        let _created = transitions(&node, &prefix, 64).unwrap();
        let err = transitions(&node, &prefix, 128).unwrap_err();
        assert!(
            matches!(
                err,
                ServiceError::PublishSubscribe {
                    kind: ServiceKind::Transitions,
                    ..
                }
            ),
            "{err}"
        );
        assert!(err.to_string().contains("QoS"), "{err}");
    }

    #[test]
    fn a_service_of_another_type_under_the_same_name_is_incompatible() {
        let prefix = prefix("types");
        let node = test_node();
        let name = service_name(&prefix, ServiceKind::Episodes).unwrap();
        let _other = node
            .service_builder(&name)
            .publish_subscribe::<u64>()
            .open_or_create()
            .unwrap();
        let err = episodes(&node, &prefix).unwrap_err();
        assert!(
            err.to_string()
                .contains("another version of the message type"),
            "{err}"
        );
    }

    #[test]
    fn services_work_on_the_local_transport_too() {
        let node = node::<local::Service>("local").unwrap();
        let service = status(&node, &prefix("local")).unwrap();
        let subscriber = service.subscriber_builder().create().unwrap();
        let publisher = service.publisher_builder().create().unwrap();
        let beat = Heartbeat {
            episodes: 5,
            ..Heartbeat::default()
        };
        publisher.send_copy(beat).unwrap();
        assert_eq!(
            subscriber.receive().unwrap().expect("one sample").episodes,
            5
        );
    }
}
