//! New policies from the learner: [`WeightsSubscriber`] takes the newest weights message,
//! validates it and offers it to the [`PolicySlot`]; it also watches the learner's heartbeat.
//!
//! Polled between episodes on the loop thread, never inside a step; receiving, validating
//! ([`validate_weights`]: layout hash, parameter count, checksum, finite values) and copying
//! into the slot's spare buffer allocate nothing. Any failure keeps the policy in use and is
//! counted by kind ([`RejectionCounts`]).
//!
//! A learner counts as alive while its heartbeats arrive: [`WeightsSubscriber::learner_alive`]
//! is true when one was received within the learner timeout. Without a learner the controller
//! simply keeps playing the policy it has.

use iceoryx2::port::subscriber::{Subscriber, SubscriberCreateError};
use iceoryx2::prelude::*;
use shared::msg::services::{self, ServiceError, ServiceKind};
use shared::msg::{Heartbeat, ProcessRole, WeightsHeader, WeightsOrigin};
use shared::policy::{WeightsRejection, validate_weights};
use thiserror::Error;

use crate::policy_slot::{PolicySlot, SlotError};

/// The weights subscriber could not be set up.
#[derive(Debug, Error)]
pub enum SubscriberError {
    /// A node or service could not be set up.
    #[error("weights subscriber set-up failed")]
    Service(#[from] ServiceError),
    /// A subscriber port could not be created.
    #[error("cannot subscribe to the {kind} service: {source:?}")]
    Subscriber {
        /// The service.
        kind: ServiceKind,
        /// iceoryx2's reason.
        source: SubscriberCreateError,
    },
}

/// Weights messages refused, by reason, since the subscriber was opened.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RejectionCounts {
    /// Layout hash of another policy layout.
    pub layout_hash: u32,
    /// Wrong parameter count in the header or payload.
    pub param_count: u32,
    /// Payload checksum mismatch.
    pub checksum: u32,
    /// NaN or infinite parameters.
    pub non_finite: u32,
    /// Negative normaliser variance.
    pub negative_variance: u32,
    /// Versions not newer than the slot's newest.
    pub stale: u32,
    /// Untrained initial weights offered while the slot plays trained ones.
    pub untrained: u32,
    /// Messages that passed validation but that the slot refused.
    pub slot_refused: u32,
    /// iceoryx2 receive failures.
    pub receive_errors: u32,
}

impl RejectionCounts {
    /// All rejections together.
    pub fn total(&self) -> u32 {
        self.layout_hash
            + self.param_count
            + self.checksum
            + self.non_finite
            + self.negative_variance
            + self.stale
            + self.untrained
            + self.slot_refused
            + self.receive_errors
    }

    fn count(&mut self, rejection: WeightsRejection) {
        let counter = match rejection {
            WeightsRejection::LayoutHashMismatch { .. } => &mut self.layout_hash,
            WeightsRejection::ParamCountMismatch { .. } => &mut self.param_count,
            WeightsRejection::ChecksumMismatch { .. } => &mut self.checksum,
            WeightsRejection::NonFinite { .. } => &mut self.non_finite,
            WeightsRejection::NegativeVariance { .. } => &mut self.negative_variance,
        };
        *counter = counter.saturating_add(1);
    }
}

/// What one poll found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WeightsPoll {
    /// No weights message was waiting.
    Nothing,
    /// This version is now pending in the slot.
    Accepted(u64),
    /// The newest message was refused for this reason; the policy in use stays.
    Rejected(WeightsRejection),
    /// The newest message carried a version the slot already has or passed.
    Stale(u64),
    /// The newest message carried untrained initial weights while the slot plays trained ones
    /// (a learner that started afresh beside a trained policy); the trained policy stays.
    Untrained(u64),
    /// The message passed validation but the slot refused it.
    SlotRefused(SlotError),
    /// iceoryx2 failed to deliver.
    ReceiveFailed,
}

/// The controller's subscriptions to the learner's weights and heartbeat.
#[derive(Debug)]
pub struct WeightsSubscriber<S: Service> {
    weights: Subscriber<S, [f32], WeightsHeader>,
    status: Subscriber<S, Heartbeat, ()>,
    learner_timeout_ns: u64,
    last_learner_seen_ns: Option<u64>,
    last_learner_beat: Option<Heartbeat>,
    rejections: RejectionCounts,
    // Declared last: ports are dropped before their node.
    _node: Node<S>,
}

impl<S: Service> WeightsSubscriber<S> {
    /// Subscribes, on a node of its own named `node_name`, to `{prefix}/weights` and
    /// `{prefix}/status`; a learner is alive while its heartbeats are at most
    /// `learner_timeout_ns` old.
    pub fn open(
        node_name: &str,
        prefix: &str,
        learner_timeout_ns: u64,
    ) -> Result<Self, SubscriberError> {
        let node = services::node::<S>(node_name)?;
        let weights = services::weights(&node, prefix)?
            .subscriber_builder()
            .create()
            .map_err(|source| SubscriberError::Subscriber {
                kind: ServiceKind::Weights,
                source,
            })?;
        let status = services::status(&node, prefix)?
            .subscriber_builder()
            .create()
            .map_err(|source| SubscriberError::Subscriber {
                kind: ServiceKind::Status,
                source,
            })?;
        Ok(Self {
            weights,
            status,
            learner_timeout_ns,
            last_learner_seen_ns: None,
            last_learner_beat: None,
            rejections: RejectionCounts::default(),
            _node: node,
        })
    }

    /// Reads the learner's heartbeats and the waiting weights at `now_ns` (the controller's
    /// clock); a valid newer version becomes pending in `slot`. Call between episodes.
    pub fn poll(&mut self, now_ns: u64, slot: &mut PolicySlot) -> WeightsPoll {
        self.read_heartbeats(now_ns);
        let mut outcome = WeightsPoll::Nothing;
        loop {
            let sample = match self.weights.receive() {
                Ok(Some(sample)) => sample,
                Ok(None) => return outcome,
                Err(_) => {
                    self.rejections.receive_errors =
                        self.rejections.receive_errors.saturating_add(1);
                    return WeightsPoll::ReceiveFailed;
                }
            };
            let header = *sample.user_header();
            outcome = self.consider(&header, sample.payload(), slot);
        }
    }

    fn consider(
        &mut self,
        header: &WeightsHeader,
        payload: &[f32],
        slot: &mut PolicySlot,
    ) -> WeightsPoll {
        if header.version <= slot.newest_version() {
            self.rejections.stale = self.rejections.stale.saturating_add(1);
            return WeightsPoll::Stale(header.version);
        }
        if header.weights_origin() == WeightsOrigin::Initial && slot.origin().is_trained() {
            self.rejections.untrained = self.rejections.untrained.saturating_add(1);
            return WeightsPoll::Untrained(header.version);
        }
        if let Err(rejection) = validate_weights(header, payload, slot.layout()) {
            self.rejections.count(rejection);
            return WeightsPoll::Rejected(rejection);
        }
        match slot.offer(header.version, header.weights_origin(), payload) {
            Ok(()) => WeightsPoll::Accepted(header.version),
            Err(SlotError::Stale { offered, .. }) => {
                self.rejections.stale = self.rejections.stale.saturating_add(1);
                WeightsPoll::Stale(offered)
            }
            Err(refusal @ SlotError::Invalid(_)) => {
                self.rejections.slot_refused = self.rejections.slot_refused.saturating_add(1);
                WeightsPoll::SlotRefused(refusal)
            }
        }
    }

    fn read_heartbeats(&mut self, now_ns: u64) {
        loop {
            match self.status.receive() {
                Ok(Some(sample)) => {
                    let beat = *sample.payload();
                    if beat.role == ProcessRole::Learner as u8 {
                        self.last_learner_seen_ns = Some(now_ns);
                        self.last_learner_beat = Some(beat);
                    }
                }
                Ok(None) => return,
                Err(_) => {
                    self.rejections.receive_errors =
                        self.rejections.receive_errors.saturating_add(1);
                    return;
                }
            }
        }
    }

    /// True when a learner heartbeat was received within the learner timeout of `now_ns`.
    pub fn learner_alive(&self, now_ns: u64) -> bool {
        self.last_learner_seen_ns
            .is_some_and(|seen| now_ns.saturating_sub(seen) <= self.learner_timeout_ns)
    }

    /// The newest learner heartbeat received.
    pub fn last_learner_heartbeat(&self) -> Option<Heartbeat> {
        self.last_learner_beat
    }

    /// Rejections so far.
    pub fn rejections(&self) -> RejectionCounts {
        self.rejections
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::port::publisher::Publisher;
    use iceoryx2::port::update_connections::UpdateConnections;
    use shared::policy::{Activation, ParamBlock, PolicyLayout, PolicyWeights, payload_checksum};

    type Local = local::Service;

    const LAYOUT: PolicyLayout = PolicyLayout::new(6, Activation::Tanh);
    const TIMEOUT_NS: u64 = 2_000_000_000;

    fn prefix(test: &str) -> String {
        format!("test-{}-weights-{test}", std::process::id())
    }

    struct FakeLearner {
        weights: Publisher<Local, [f32], WeightsHeader>,
        status: Publisher<Local, Heartbeat, ()>,
        _node: Node<Local>,
    }

    fn learner(prefix: &str) -> FakeLearner {
        let node = services::node::<Local>("learner").unwrap();
        let service = services::weights(&node, prefix).unwrap();
        FakeLearner {
            weights: services::weights_publisher(&service, LAYOUT.n_params() + 1).unwrap(),
            status: services::status(&node, prefix)
                .unwrap()
                .publisher_builder()
                .create()
                .unwrap(),
            _node: node,
        }
    }

    impl FakeLearner {
        fn send(&self, header: WeightsHeader, params: &[f32]) {
            let sample = self.weights.loan_slice_uninit(params.len()).unwrap();
            let mut sample = sample.write_from_slice(params);
            *sample.user_header_mut() = header;
            sample.send().unwrap();
        }

        fn send_valid(&self, version: u64, bias: f32) {
            let weights = weights_with_bias(bias);
            self.send(weights.weights_header(version, 0), weights.params());
        }
    }

    fn weights_with_bias(bias: f32) -> PolicyWeights {
        let mut params = PolicyWeights::initial(LAYOUT, 2).unwrap().into_params();
        if let Some(b) = params.get_mut(LAYOUT.range(ParamBlock::L3Bias)) {
            b.fill(bias);
        }
        PolicyWeights::new(LAYOUT, params).unwrap()
    }

    fn slot() -> PolicySlot {
        PolicySlot::new(weights_with_bias(0.0), 0, WeightsOrigin::Initial)
    }

    fn subscriber(prefix: &str) -> WeightsSubscriber<Local> {
        WeightsSubscriber::open("controller-weights", prefix, TIMEOUT_NS).unwrap()
    }

    #[test]
    fn valid_weights_become_pending_and_nothing_else_arrives_twice() {
        let prefix = prefix("valid");
        let mut sut = subscriber(&prefix);
        let learner = learner(&prefix);
        let mut slot = slot();
        assert_eq!(sut.poll(0, &mut slot), WeightsPoll::Nothing);
        learner.send_valid(1, 0.25);
        assert_eq!(sut.poll(0, &mut slot), WeightsPoll::Accepted(1));
        assert_eq!(slot.pending_version(), Some(1));
        assert_eq!(slot.version(), 0);
        assert_eq!(sut.poll(0, &mut slot), WeightsPoll::Nothing);
        assert_eq!(slot.swap_if_pending(), Some(1));
        assert_eq!(slot.current().block(ParamBlock::L3Bias), &[0.25]);
        assert_eq!(sut.rejections().total(), 0);
    }

    #[test]
    fn untrained_weights_never_replace_trained_ones() {
        let prefix = prefix("untrained");
        let mut sut = subscriber(&prefix);
        let learner = learner(&prefix);
        let mut slot = PolicySlot::new(weights_with_bias(0.5), 4, WeightsOrigin::Update);
        let initial = weights_with_bias(0.0);
        let header = WeightsHeader {
            origin: WeightsOrigin::Initial as u32,
            ..initial.weights_header(9, 0)
        };
        learner.send(header, initial.params());
        assert_eq!(sut.poll(0, &mut slot), WeightsPoll::Untrained(9));
        assert_eq!(slot.swap_if_pending(), None);
        assert_eq!(sut.rejections().untrained, 1);
        learner.send_valid(10, 0.25);
        assert_eq!(sut.poll(0, &mut slot), WeightsPoll::Accepted(10));
        assert_eq!(slot.swap_if_pending(), Some(10));
        assert_eq!(slot.origin(), WeightsOrigin::Update);
    }

    #[test]
    fn each_bad_message_is_rejected_by_kind_and_the_policy_stays() {
        let prefix = prefix("bad");
        let mut sut = subscriber(&prefix);
        let learner = learner(&prefix);
        let mut slot = slot();
        let good = weights_with_bias(0.5);
        let header = good.weights_header(1, 0);
        let params = good.params().to_vec();

        let other_layout = WeightsHeader {
            layout_hash: header.layout_hash ^ 1,
            ..header
        };
        learner.send(other_layout, &params);
        assert!(matches!(
            sut.poll(0, &mut slot),
            WeightsPoll::Rejected(WeightsRejection::LayoutHashMismatch { .. })
        ));

        let mut long = params.clone();
        long.push(0.0);
        learner.send(header, &long);
        assert!(matches!(
            sut.poll(0, &mut slot),
            WeightsPoll::Rejected(WeightsRejection::ParamCountMismatch { .. })
        ));

        let bad_sum = WeightsHeader {
            checksum: header.checksum ^ 0xff,
            ..header
        };
        learner.send(bad_sum, &params);
        assert!(matches!(
            sut.poll(0, &mut slot),
            WeightsPoll::Rejected(WeightsRejection::ChecksumMismatch { .. })
        ));

        let mut nan = params.clone();
        nan[500] = f32::NAN;
        let nan_header = WeightsHeader {
            checksum: payload_checksum(&nan),
            ..header
        };
        learner.send(nan_header, &nan);
        assert_eq!(
            sut.poll(0, &mut slot),
            WeightsPoll::Rejected(WeightsRejection::NonFinite { index: 500 })
        );

        let mut negative = params.clone();
        let var_index = LAYOUT.range(ParamBlock::ObsVar).start;
        negative[var_index] = -1.0;
        let negative_header = WeightsHeader {
            checksum: payload_checksum(&negative),
            ..header
        };
        learner.send(negative_header, &negative);
        assert!(matches!(
            sut.poll(0, &mut slot),
            WeightsPoll::Rejected(WeightsRejection::NegativeVariance { .. })
        ));

        let counts = sut.rejections();
        assert_eq!(
            (
                counts.layout_hash,
                counts.param_count,
                counts.checksum,
                counts.non_finite,
                counts.negative_variance
            ),
            (1, 1, 1, 1, 1)
        );
        assert_eq!(slot.pending_version(), None);
        assert_eq!(slot.swap_if_pending(), None);
        assert_eq!(slot.current().block(ParamBlock::L3Bias), &[0.0]);
    }

    #[test]
    fn a_version_the_slot_already_has_is_stale() {
        let prefix = prefix("stale");
        let mut sut = subscriber(&prefix);
        let learner = learner(&prefix);
        let mut slot = slot();
        learner.send_valid(2, 0.1);
        assert_eq!(sut.poll(0, &mut slot), WeightsPoll::Accepted(2));
        learner.send_valid(2, 0.2);
        assert_eq!(sut.poll(0, &mut slot), WeightsPoll::Stale(2));
        learner.send_valid(1, 0.3);
        assert_eq!(sut.poll(0, &mut slot), WeightsPoll::Stale(1));
        assert_eq!(sut.rejections().stale, 2);
    }

    #[test]
    fn a_controller_that_starts_late_gets_the_newest_weights() {
        let prefix = prefix("late");
        let learner = learner(&prefix);
        learner.send_valid(1, 0.1);
        learner.send_valid(2, 0.2);
        let mut sut = subscriber(&prefix);
        learner.weights.update_connections().unwrap();
        let mut slot = slot();
        assert_eq!(sut.poll(0, &mut slot), WeightsPoll::Accepted(2));
    }

    #[test]
    fn the_learner_is_alive_while_its_heartbeats_arrive() {
        let prefix = prefix("alive");
        let mut sut = subscriber(&prefix);
        let learner = learner(&prefix);
        let mut slot = slot();
        assert!(!sut.learner_alive(0));
        let controller_beat = Heartbeat {
            role: ProcessRole::Controller as u8,
            ..Heartbeat::default()
        };
        learner.status.send_copy(controller_beat).unwrap();
        sut.poll(1_000, &mut slot);
        assert!(!sut.learner_alive(1_000));
        let learner_beat = Heartbeat {
            role: ProcessRole::Learner as u8,
            counter: 4,
            ..Heartbeat::default()
        };
        learner.status.send_copy(learner_beat).unwrap();
        sut.poll(1_000, &mut slot);
        assert!(sut.learner_alive(1_000 + TIMEOUT_NS));
        assert!(!sut.learner_alive(1_001 + TIMEOUT_NS));
        assert_eq!(sut.last_learner_heartbeat().map(|b| b.counter), Some(4));
    }

    #[test]
    fn an_invalid_prefix_is_a_set_up_error() {
        let err = WeightsSubscriber::<Local>::open("c", "bad-ü", TIMEOUT_NS).unwrap_err();
        assert!(matches!(err, SubscriberError::Service(_)));
    }
}
