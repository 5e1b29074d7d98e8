//! The controller's policy double buffer: [`PolicySlot`] holds the weights the loop plays and
//! a spare filled from a validated weights message; [`PolicySlot::swap_if_pending`] exchanges
//! them, and the loop calls it only between episodes, so an episode is played by one policy.
//!
//! Both buffers are allocated once at construction; offering new weights copies them into the
//! spare and swapping exchanges the two buffers, so neither allocates.

use shared::msg::WeightsOrigin;
use shared::policy::{PolicyError, PolicyLayout, PolicyWeights};
use thiserror::Error;

/// Weights the slot refused; the policy in use is unchanged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum SlotError {
    /// The version is not newer than the one in use or already pending.
    #[error("weights version {offered} is not newer than {newest}")]
    Stale {
        /// Version offered.
        offered: u64,
        /// Newest version the slot holds.
        newest: u64,
    },
    /// The parameters do not fit the slot's layout or are not finite.
    #[error("weights do not fit the policy layout")]
    Invalid(#[source] PolicyError),
}

/// The weights in use and, once a newer version arrives, the weights to use next.
#[derive(Debug, Clone)]
pub struct PolicySlot {
    current: PolicyWeights,
    current_version: u64,
    current_origin: WeightsOrigin,
    spare: PolicyWeights,
    pending: Option<(u64, WeightsOrigin)>,
}

impl PolicySlot {
    /// A slot playing `initial` as `version`, weights of `origin`; allocates the spare.
    pub fn new(initial: PolicyWeights, version: u64, origin: WeightsOrigin) -> Self {
        Self {
            spare: initial.clone(),
            current: initial,
            current_version: version,
            current_origin: origin,
            pending: None,
        }
    }

    /// The weights the loop plays.
    pub fn current(&self) -> &PolicyWeights {
        &self.current
    }

    /// Version of the weights in use.
    pub fn version(&self) -> u64 {
        self.current_version
    }

    /// The layout both buffers follow.
    pub fn layout(&self) -> &PolicyLayout {
        self.current.layout()
    }

    /// Where the weights in use come from.
    pub fn origin(&self) -> WeightsOrigin {
        self.current_origin
    }

    /// Version waiting to be swapped in, if any.
    pub fn pending_version(&self) -> Option<u64> {
        self.pending.map(|(version, _)| version)
    }

    /// Newest version the slot holds, in use or pending.
    pub fn newest_version(&self) -> u64 {
        self.pending_version().unwrap_or(self.current_version)
    }

    /// Copies `params` into the spare buffer as `version`, weights of `origin`; a newer offer
    /// replaces an older pending one. The weights in use do not change.
    pub fn offer(
        &mut self,
        version: u64,
        origin: WeightsOrigin,
        params: &[f32],
    ) -> Result<(), SlotError> {
        let newest = self.newest_version();
        if version <= newest {
            return Err(SlotError::Stale {
                offered: version,
                newest,
            });
        }
        self.spare
            .copy_from_slice(params)
            .map_err(SlotError::Invalid)?;
        self.pending = Some((version, origin));
        Ok(())
    }

    /// Puts the pending weights in use and returns their version; `None` when nothing is
    /// pending. Call only between episodes.
    pub fn swap_if_pending(&mut self) -> Option<u64> {
        let (version, origin) = self.pending.take()?;
        std::mem::swap(&mut self.current, &mut self.spare);
        self.current_version = version;
        self.current_origin = origin;
        Some(version)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::policy::{Activation, ParamBlock, PolicyScratch};

    const LAYOUT: PolicyLayout = PolicyLayout::new(6, Activation::Tanh);

    fn params_with_bias(bias: f32) -> Vec<f32> {
        let mut params = PolicyWeights::initial(LAYOUT, 1).unwrap().into_params();
        if let Some(b) = params.get_mut(LAYOUT.range(ParamBlock::L3Bias)) {
            b.fill(bias);
        }
        params
    }

    fn slot() -> PolicySlot {
        PolicySlot::new(
            PolicyWeights::new(LAYOUT, params_with_bias(0.0)).unwrap(),
            0,
            WeightsOrigin::Initial,
        )
    }

    fn mean_action(sut: &PolicySlot) -> f32 {
        let mut scratch = PolicyScratch::new(sut.layout());
        sut.current().mean_action(&[0.0; 6], &mut scratch).unwrap()
    }

    #[test]
    fn an_update_arriving_mid_episode_is_played_from_the_next_episode_on() {
        let mut sut = slot();
        let steps = 50;
        let mut played = Vec::new();
        for episode in 0..3u32 {
            for step in 0..steps {
                if episode == 0 && step == 20 {
                    sut.offer(1, WeightsOrigin::Update, &params_with_bias(0.5))
                        .unwrap();
                }
                played.push((episode, sut.version(), mean_action(&sut)));
            }
            // Between episodes.
            sut.swap_if_pending();
        }
        let first = played[0].2;
        for &(episode, version, mean) in &played {
            if episode == 0 {
                assert_eq!((version, mean), (0, first));
            } else {
                assert_eq!(version, 1);
                assert!((mean - (first + 0.5)).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn swapping_with_nothing_pending_keeps_the_policy() {
        let mut sut = slot();
        assert_eq!(sut.swap_if_pending(), None);
        assert_eq!(sut.version(), 0);
    }

    #[test]
    fn a_newer_offer_replaces_an_older_pending_one() {
        let mut sut = slot();
        sut.offer(1, WeightsOrigin::Update, &params_with_bias(0.1))
            .unwrap();
        sut.offer(2, WeightsOrigin::Update, &params_with_bias(0.2))
            .unwrap();
        assert_eq!(sut.swap_if_pending(), Some(2));
        assert_eq!(sut.current().block(ParamBlock::L3Bias), &[0.2]);
        assert_eq!(sut.pending_version(), None);
    }

    #[test]
    fn a_stale_version_is_refused() {
        let mut sut = slot();
        sut.offer(3, WeightsOrigin::Update, &params_with_bias(0.1))
            .unwrap();
        assert_eq!(
            sut.offer(3, WeightsOrigin::Update, &params_with_bias(0.2)),
            Err(SlotError::Stale {
                offered: 3,
                newest: 3
            })
        );
        sut.swap_if_pending();
        assert!(matches!(
            sut.offer(2, WeightsOrigin::Update, &params_with_bias(0.2)),
            Err(SlotError::Stale { .. })
        ));
    }

    #[test]
    fn invalid_parameters_are_refused_and_nothing_becomes_pending() {
        let mut sut = slot();
        let mut bad = params_with_bias(0.0);
        bad[100] = f32::NAN;
        assert!(matches!(
            sut.offer(1, WeightsOrigin::Update, &bad),
            Err(SlotError::Invalid(_))
        ));
        assert!(matches!(
            sut.offer(1, WeightsOrigin::Update, &bad[..10]),
            Err(SlotError::Invalid(_))
        ));
        assert_eq!(sut.pending_version(), None);
        assert_eq!(sut.swap_if_pending(), None);
    }
}
