//! The data of one PPO update: [`Rollout`] (whole, clean episodes) and [`RolloutCollector`], which
//! fills it from the transition stream.
//!
//! The collector assembles episodes ([`EpisodeAssembler`]) and keeps one only when
//! - every step carries a clean flag word (`Transition::flags == 0`): flagged episodes (recorder
//!   dropout, hand fault, …) never enter an update;
//! - its observation length is the model's;
//! - online ([`RolloutCollector::new`]), its policy version is within `max_policy_lag` of the
//!   version the learner last published (`current - policy_version <= max_policy_lag`; a version
//!   newer than the current one comes from another learner's lineage and is stale too). Offline
//!   ([`RolloutCollector::keeping_every_version`]) every version is kept: logged episodes come
//!   from older policies by definition, and PPO's ratio is taken against the behaviour policy's
//!   logged log-probability either way.
//!
//! Each reason is counted in [`DropCounts`], per episode. An update starts once the rollout holds
//! at least `n_steps` transitions; episodes are never split.

use shared::msg::{EpisodeFlags, Transition};
use thiserror::Error;

use crate::episode::EpisodeAssembler;

/// An episode that cannot be trained on.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum EpisodeError {
    /// The episode has no steps.
    #[error("episode has no steps")]
    Empty,
    /// Steps are missing, out of order or not terminated by a `done` step.
    #[error("episode {episode} is incomplete: step {index} is {step} (of {n_steps})")]
    Incomplete {
        /// Episode number.
        episode: u32,
        /// Position in the episode's vector.
        index: usize,
        /// Step number found there.
        step: u32,
        /// Steps the episode announces.
        n_steps: u32,
    },
    /// A step is flagged (corrupted episode).
    #[error("episode {episode} is flagged 0x{flags:x}")]
    Flagged {
        /// Episode number.
        episode: u32,
        /// The flag bits.
        flags: u32,
    },
    /// The observation length is not the model's.
    #[error("episode {episode} has observations of length {got}, the model takes {expected}")]
    ObsLen {
        /// Episode number.
        episode: u32,
        /// The model's observation length.
        expected: usize,
        /// The episode's.
        got: usize,
    },
}

/// Whole, clean episodes of one observation length: what one PPO update trains on.
#[derive(Debug, Clone, PartialEq)]
pub struct Rollout {
    obs_dim: usize,
    episodes: Vec<Vec<Transition>>,
    n_transitions: usize,
}

impl Rollout {
    /// An empty rollout for observations of length `obs_dim`.
    pub fn new(obs_dim: usize) -> Self {
        Self {
            obs_dim,
            episodes: Vec::new(),
            n_transitions: 0,
        }
    }

    /// A rollout of `episodes`, each checked by [`Rollout::push_episode`].
    pub fn from_episodes(
        obs_dim: usize,
        episodes: impl IntoIterator<Item = Vec<Transition>>,
    ) -> Result<Self, EpisodeError> {
        let mut rollout = Self::new(obs_dim);
        for ep in episodes {
            rollout.push_episode(ep)?;
        }
        Ok(rollout)
    }

    /// Adds an episode after checking that it is complete, in order, clean and of the right
    /// observation length.
    pub fn push_episode(&mut self, episode: Vec<Transition>) -> Result<(), EpisodeError> {
        check_episode(&episode, self.obs_dim, EpisodeFlags::CLEAN)?;
        self.n_transitions += episode.len();
        self.episodes.push(episode);
        Ok(())
    }

    /// Observation length.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The episodes, in arrival order.
    pub fn episodes(&self) -> &[Vec<Transition>] {
        &self.episodes
    }

    /// Transitions over all episodes.
    pub fn n_transitions(&self) -> usize {
        self.n_transitions
    }

    /// True when the rollout holds no episode.
    pub fn is_empty(&self) -> bool {
        self.episodes.is_empty()
    }
}

/// True for a demonstration the policy played and the script labelled
/// ([`EpisodeFlags::LABELLED`]).
pub fn is_labelled(demo: &[Transition]) -> bool {
    demo.first()
        .is_some_and(|t| t.episode_flags().contains(EpisodeFlags::LABELLED))
}

/// Checks one episode for [`Rollout::push_episode`] (`flags` = `CLEAN`) or for the
/// demonstrations (`flags` = `CLEAN_DEMONSTRATION` or `LABELLED_DEMONSTRATION`): complete, in
/// order, carrying exactly `flags` and of the right observation length.
fn check_episode(
    episode: &[Transition],
    obs_dim: usize,
    flags: EpisodeFlags,
) -> Result<(), EpisodeError> {
    let first = episode.first().ok_or(EpisodeError::Empty)?;
    for (index, t) in episode.iter().enumerate() {
        let last = index + 1 == episode.len();
        if t.step as usize != index || t.n_steps as usize != episode.len() || t.is_done() != last {
            return Err(EpisodeError::Incomplete {
                episode: first.episode,
                index,
                step: t.step,
                n_steps: t.n_steps,
            });
        }
        if t.flags != flags.0 {
            return Err(EpisodeError::Flagged {
                episode: t.episode,
                flags: t.flags,
            });
        }
        if t.obs_len as usize != obs_dim {
            return Err(EpisodeError::ObsLen {
                episode: t.episode,
                expected: obs_dim,
                got: t.obs_len as usize,
            });
        }
    }
    Ok(())
}

/// Episodes the collector did not keep, by reason.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DropCounts {
    /// Played by a policy older than `max_policy_lag` versions (or not of this learner's
    /// lineage), or by one a clone of the warm start's demonstrations replaced.
    pub stale: u64,
    /// Flagged as corrupted by the controller.
    pub flagged: u64,
    /// Missing, repeated or out-of-order steps, or inconsistent headers.
    pub incomplete: u64,
    /// Observation length different from the model's.
    pub malformed: u64,
}

impl DropCounts {
    /// All dropped episodes.
    pub fn total(&self) -> u64 {
        self.stale + self.flagged + self.incomplete + self.malformed
    }
}

/// Fills a [`Rollout`] from the transition stream, dropping and counting what it cannot use.
#[derive(Debug)]
pub struct RolloutCollector {
    assembler: EpisodeAssembler,
    rollout: Rollout,
    /// `None`: every policy version is kept.
    max_policy_lag: Option<u64>,
    /// Versions below this one belong to an earlier lineage (see
    /// [`RolloutCollector::start_lineage_at`]) and are stale.
    min_version: u64,
    /// Newest policy version any transition carried.
    newest_version_seen: u64,
    dropped: DropCounts,
    accepted_episodes: u64,
    demonstrations: Vec<Vec<Transition>>,
}

impl RolloutCollector {
    /// A collector for observations of length `obs_dim` that drops episodes played more than
    /// `max_policy_lag` versions ago (online training).
    pub fn new(obs_dim: usize, max_policy_lag: u64) -> Self {
        Self::with_lag_limit(obs_dim, Some(max_policy_lag))
    }

    /// A collector for observations of length `obs_dim` that keeps episodes of every policy
    /// version (offline training from logs).
    pub fn keeping_every_version(obs_dim: usize) -> Self {
        Self::with_lag_limit(obs_dim, None)
    }

    fn with_lag_limit(obs_dim: usize, max_policy_lag: Option<u64>) -> Self {
        Self {
            assembler: EpisodeAssembler::new(),
            rollout: Rollout::new(obs_dim),
            max_policy_lag,
            min_version: 0,
            newest_version_seen: 0,
            dropped: DropCounts::default(),
            accepted_episodes: 0,
            demonstrations: Vec::new(),
        }
    }

    /// Newest policy version any transition carried so far.
    pub fn newest_version_seen(&self) -> u64 {
        self.newest_version_seen
    }

    /// Starts a new lineage at `version`: the rollout so far is discarded (counted stale, see
    /// [`RolloutCollector::discard_rollout`]) and episodes of older versions are stale from now
    /// on. For a learner that restarted and carries on from a version past the controller's.
    pub fn start_lineage_at(&mut self, version: u64) -> u64 {
        self.min_version = version;
        self.discard_rollout()
    }

    /// Feeds one transition; `current_version` is the version the learner last published.
    pub fn push(&mut self, t: Transition, current_version: u64) {
        self.newest_version_seen = self.newest_version_seen.max(t.policy_version);
        let Some(episode) = self.assembler.push(t) else {
            self.dropped.incomplete = self.assembler.dropped().total();
            return;
        };
        let version = t.policy_version;
        let lag_ok = self.max_policy_lag.is_none_or(|max_lag| {
            version >= self.min_version
                && version <= current_version
                && current_version - version <= max_lag
        });
        let demonstration = episode
            .first()
            .map(Transition::episode_flags)
            .filter(|f| f.is_clean_demonstration());
        if let Some(flags) = demonstration {
            match check_episode(&episode, self.rollout.obs_dim(), flags) {
                Ok(()) => self.demonstrations.push(episode),
                Err(EpisodeError::ObsLen { .. }) => self.dropped.malformed += 1,
                Err(EpisodeError::Flagged { .. }) => self.dropped.flagged += 1,
                Err(_) => self.dropped.incomplete += 1,
            }
        } else if episode.iter().any(|s| s.flags != 0) {
            self.dropped.flagged += 1;
        } else if !lag_ok {
            self.dropped.stale += 1;
        } else {
            match self.rollout.push_episode(episode) {
                Ok(()) => self.accepted_episodes += 1,
                Err(EpisodeError::ObsLen { .. }) => self.dropped.malformed += 1,
                Err(_) => self.dropped.incomplete += 1,
            }
        }
    }

    /// Ends the transition stream (the end of a log file): an episode still being assembled is
    /// dropped and counted as incomplete.
    pub fn end_stream(&mut self) {
        self.assembler.end_stream();
        self.dropped.incomplete = self.assembler.dropped().total();
    }

    /// Episodes dropped so far, by reason.
    pub fn dropped(&self) -> DropCounts {
        self.dropped
    }

    /// Episodes accepted into rollouts so far.
    pub fn accepted_episodes(&self) -> u64 {
        self.accepted_episodes
    }

    /// Episodes accepted or dropped so far.
    pub fn episodes_seen(&self) -> u64 {
        self.accepted_episodes + self.dropped.total()
    }

    /// Transitions waiting in the current rollout.
    pub fn n_transitions(&self) -> usize {
        self.rollout.n_transitions()
    }

    /// Drops the rollout collected so far, counting its episodes as stale: they were played
    /// by a policy that a clone of the warm start's demonstrations has replaced, and their
    /// log-probabilities say nothing about the clone. Returns the episodes dropped.
    pub fn discard_rollout(&mut self) -> u64 {
        let episodes = self.rollout.episodes().len() as u64;
        let obs_dim = self.rollout.obs_dim();
        self.rollout = Rollout::new(obs_dim);
        self.accepted_episodes -= episodes;
        self.dropped.stale += episodes;
        episodes
    }

    /// The warm start's demonstrations once `n` played by the script have arrived, taken out
    /// of the collector with the labelled ones before them (the controller plays those first).
    pub fn take_demonstrations_if(&mut self, n: usize) -> Option<Vec<Vec<Transition>>> {
        let scripted = self
            .demonstrations
            .iter()
            .filter(|demo| !is_labelled(demo))
            .count();
        (n > 0 && scripted >= n).then(|| std::mem::take(&mut self.demonstrations))
    }

    /// The rollout once it holds at least `n_steps` transitions; a new empty one takes its place.
    pub fn take_if_ready(&mut self, n_steps: usize) -> Option<Rollout> {
        if self.rollout.n_transitions() < n_steps {
            return None;
        }
        let obs_dim = self.rollout.obs_dim();
        Some(std::mem::replace(&mut self.rollout, Rollout::new(obs_dim)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::episode::tests::episode;

    fn feed(sut: &mut RolloutCollector, ep: &[Transition], current: u64) {
        ep.iter().for_each(|t| sut.push(*t, current));
    }

    #[test]
    fn demonstrations_are_kept_apart_and_released_once_all_arrived() {
        let mut sut = RolloutCollector::new(2, 1);
        for e in 0..2 {
            let mut ep = episode(e, 5, 1);
            ep.iter_mut()
                .for_each(|t| t.flags = EpisodeFlags::CLEAN_DEMONSTRATION.0);
            feed(&mut sut, &ep, 1);
        }
        let mut probe = episode(2, 5, 1);
        probe
            .iter_mut()
            .for_each(|t| t.flags = EpisodeFlags::SCRIPTED.0);
        feed(&mut sut, &probe, 1);
        assert_eq!(sut.n_transitions(), 0);
        assert_eq!(sut.dropped().flagged, 1);
        assert!(sut.take_demonstrations_if(3).is_none());
        let demos = sut.take_demonstrations_if(2).expect("both demonstrations");
        assert_eq!(demos.len(), 2);
        assert!(sut.take_demonstrations_if(2).is_none());
    }

    #[test]
    fn labelled_demonstrations_are_kept_and_released_with_the_scripts_own() {
        let mut sut = RolloutCollector::new(2, 1);
        let flags = [
            EpisodeFlags::LABELLED_DEMONSTRATION,
            EpisodeFlags::LABELLED_DEMONSTRATION,
            EpisodeFlags::CLEAN_DEMONSTRATION,
        ];
        for (e, flags) in (0..).zip(flags) {
            let mut ep = episode(e, 5, 1);
            ep.iter_mut().for_each(|t| t.flags = flags.0);
            feed(&mut sut, &ep, 1);
            if e == 1 {
                assert!(
                    sut.take_demonstrations_if(1).is_none(),
                    "labelled episodes alone release nothing"
                );
            }
        }
        let mut mixed = episode(3, 5, 1);
        mixed
            .iter_mut()
            .for_each(|t| t.flags = EpisodeFlags::LABELLED_DEMONSTRATION.0);
        mixed[4].flags = EpisodeFlags::LABELLED_DEMONSTRATION
            .with(EpisodeFlags::SAFETY_TRIP)
            .0;
        feed(&mut sut, &mixed, 1);
        assert_eq!(sut.dropped().flagged, 1);
        assert_eq!(sut.n_transitions(), 0);
        let demos = sut.take_demonstrations_if(1).expect("all three");
        assert_eq!(demos.len(), 3);
        assert_eq!(demos.iter().filter(|d| is_labelled(d)).count(), 2);
    }

    #[test]
    fn a_discarded_rollout_counts_its_episodes_as_stale() {
        let mut sut = RolloutCollector::new(2, 1);
        feed(&mut sut, &episode(0, 5, 1), 1);
        feed(&mut sut, &episode(1, 5, 1), 1);
        assert_eq!(sut.n_transitions(), 10);
        assert_eq!(sut.discard_rollout(), 2);
        assert_eq!(sut.n_transitions(), 0);
        assert_eq!(sut.dropped().stale, 2);
        assert_eq!(sut.accepted_episodes(), 0);
        assert_eq!(sut.episodes_seen(), 2);
    }

    #[test]
    fn episodes_within_the_lag_are_kept_and_older_ones_dropped_and_counted() {
        let mut sut = RolloutCollector::new(2, 1);
        feed(&mut sut, &episode(0, 5, 7), 7);
        feed(&mut sut, &episode(1, 5, 6), 7);
        feed(&mut sut, &episode(2, 5, 5), 7);
        feed(&mut sut, &episode(3, 5, 8), 7);
        assert_eq!(sut.n_transitions(), 10);
        assert_eq!(sut.dropped().stale, 2);
        assert_eq!(sut.accepted_episodes(), 2);
    }

    #[test]
    fn a_new_lineage_drops_the_rollout_and_every_older_version() {
        let mut sut = RolloutCollector::new(2, 1);
        feed(&mut sut, &episode(0, 5, 7), 7);
        assert_eq!(sut.newest_version_seen(), 7);
        assert_eq!(sut.start_lineage_at(8), 1);
        feed(&mut sut, &episode(1, 5, 7), 8);
        assert_eq!(sut.n_transitions(), 0);
        feed(&mut sut, &episode(2, 5, 8), 8);
        assert_eq!(sut.n_transitions(), 5);
        assert_eq!(sut.dropped().stale, 2);
    }

    #[test]
    fn zero_lag_keeps_only_the_current_version() {
        let mut sut = RolloutCollector::new(2, 0);
        feed(&mut sut, &episode(0, 5, 3), 4);
        feed(&mut sut, &episode(1, 5, 4), 4);
        assert_eq!(sut.n_transitions(), 5);
        assert_eq!(sut.dropped().stale, 1);
    }

    #[test]
    fn an_offline_collector_keeps_every_version_and_still_drops_flagged_episodes() {
        let mut sut = RolloutCollector::keeping_every_version(2);
        feed(&mut sut, &episode(0, 5, 0), 9);
        feed(&mut sut, &episode(1, 5, 30), 9);
        let mut flagged = episode(2, 5, 1);
        flagged[0].flags = shared::msg::EpisodeFlags::HAND_FAULT.0;
        feed(&mut sut, &flagged, 9);
        assert_eq!(sut.n_transitions(), 10);
        assert_eq!(sut.dropped().stale, 0);
        assert_eq!(sut.dropped().flagged, 1);
        assert_eq!((sut.accepted_episodes(), sut.episodes_seen()), (2, 3));
    }

    #[test]
    fn a_flagged_episode_never_enters_the_rollout() {
        let mut sut = RolloutCollector::new(2, 1);
        let mut ep = episode(0, 5, 1);
        ep[4].flags = shared::msg::EpisodeFlags::AUDIO_DROPOUT.0;
        feed(&mut sut, &ep, 1);
        assert_eq!(sut.n_transitions(), 0);
        assert_eq!(sut.dropped().flagged, 1);
        assert!(sut.take_if_ready(1).is_none());
    }

    #[test]
    fn wrong_observation_length_is_counted_as_malformed() {
        let mut sut = RolloutCollector::new(3, 1);
        feed(&mut sut, &episode(0, 5, 1), 1);
        assert_eq!(sut.dropped().malformed, 1);
    }

    #[test]
    fn incomplete_episodes_are_counted() {
        let mut sut = RolloutCollector::new(2, 1);
        let mut ep = episode(0, 5, 1);
        ep.remove(1);
        feed(&mut sut, &ep, 1);
        feed(&mut sut, &episode(1, 5, 1), 1);
        assert_eq!(sut.dropped().incomplete, 1);
        assert_eq!(sut.n_transitions(), 5);
    }

    #[test]
    fn rollout_is_released_once_it_holds_n_steps_and_whole_episodes() {
        let mut sut = RolloutCollector::new(2, 1);
        feed(&mut sut, &episode(0, 5, 1), 1);
        assert!(sut.take_if_ready(8).is_none());
        feed(&mut sut, &episode(1, 5, 1), 1);
        let rollout = sut.take_if_ready(8).unwrap();
        assert_eq!(rollout.n_transitions(), 10);
        assert_eq!(rollout.episodes().len(), 2);
        assert_eq!(sut.n_transitions(), 0);
    }

    #[test]
    fn push_episode_rejects_flagged_out_of_order_and_empty_episodes() {
        let mut sut = Rollout::new(2);
        let mut flagged = episode(0, 3, 1);
        flagged[0].flags = 1;
        assert!(matches!(
            sut.push_episode(flagged),
            Err(EpisodeError::Flagged { .. })
        ));
        let mut swapped = episode(0, 3, 1);
        swapped.swap(0, 1);
        assert!(matches!(
            sut.push_episode(swapped),
            Err(EpisodeError::Incomplete { .. })
        ));
        let mut no_done = episode(0, 3, 1);
        no_done[2].done = 0;
        assert!(matches!(
            sut.push_episode(no_done),
            Err(EpisodeError::Incomplete { .. })
        ));
        assert_eq!(sut.push_episode(Vec::new()), Err(EpisodeError::Empty));
        assert!(matches!(
            Rollout::from_episodes(3, [episode(0, 3, 1)]),
            Err(EpisodeError::ObsLen {
                expected: 3,
                got: 2,
                ..
            })
        ));
        assert!(sut.is_empty());
    }
}
