//! [`EpisodePlayer`]: plays one episode at a time within a run's episode budget, counting
//! every episode the hand played in a [`TrainSummary`].

use shared::msg::EpisodeFlags;

use super::TrainingObserver;
use super::session::{Played, Session};
use crate::control::EpisodeReport;
use crate::control::scoring::WeightsSource;
use crate::warm_start::RigFit;

/// What a training run did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrainSummary {
    /// Episodes played (published or dropped by a full queue), probes and demonstrations
    /// included: the hand's time.
    pub episodes: u64,
    /// Of those, episodes the policy played (not the warm start's script).
    pub policy_episodes: u64,
    /// Episodes flagged as corrupted.
    pub flagged: u64,
    /// Resets that failed.
    pub reset_failures: u64,
    /// Times the warm start ran again because the policy stopped matching.
    pub refits: u64,
    /// Policy version in use at the end.
    pub policy_version: u64,
    /// Transitions the publisher handed to iceoryx2.
    pub transitions_sent: u64,
    /// Episodes the outbound queue dropped whole.
    pub episodes_dropped: u64,
    /// True when a stop request ended the run.
    pub stopped: bool,
    /// The rig's models as the run's last finished calibration measured them.
    pub rig_fit: Option<RigFit>,
}

/// Plays episodes within a budget, polling a weights source between them.
pub struct EpisodePlayer<'a> {
    weights: &'a mut dyn WeightsSource,
    episodes: Option<u64>,
    summary: TrainSummary,
}

impl<'a> EpisodePlayer<'a> {
    /// A player of at most `episodes` episodes (none: until stopped) that polls `weights`.
    pub fn new(weights: &'a mut dyn WeightsSource, episodes: Option<u64>) -> Self {
        Self {
            weights,
            episodes,
            summary: TrainSummary::default(),
        }
    }

    /// True while the budget has episodes left and no stop was requested.
    pub fn may_play(&self) -> bool {
        !self.summary.stopped && self.episodes.is_none_or(|n| self.summary.episodes < n)
    }

    /// Episodes left in the budget (none: no budget).
    pub fn remaining(&self) -> Option<u64> {
        self.episodes
            .map(|n| n.saturating_sub(self.summary.episodes))
    }

    /// The weights source, for waits between episodes.
    pub fn weights(&mut self) -> &mut dyn WeightsSource {
        &mut *self.weights
    }

    /// What was played so far.
    pub fn summary(&self) -> &TrainSummary {
        &self.summary
    }

    /// Counts one refit of the warm start.
    pub fn count_refit(&mut self) {
        self.summary.refits += 1;
    }

    /// Marks the run as stopped.
    pub fn note_stopped(&mut self) {
        self.summary.stopped = true;
    }

    /// The summary, once the run is over.
    pub fn into_summary(self) -> TrainSummary {
        self.summary
    }

    /// Plays one episode (swapping in newer weights after it) and reports it; `None` when no
    /// episode was played: the reset failed (counted, try again) or a stop was requested.
    pub fn play_one(
        &mut self,
        session: &mut Session,
        observer: &dyn TrainingObserver,
    ) -> anyhow::Result<Option<EpisodeReport>> {
        let scripted = session.control.script().is_some();
        match session.play(Some(&mut *self.weights))? {
            Played::Episode(report) => {
                self.summary.episodes += 1;
                if !scripted {
                    self.summary.policy_episodes += 1;
                }
                if !EpisodeFlags(report.summary.flags).faults().is_clean() {
                    self.summary.flagged += 1;
                }
                observer.episode(&report, session.criterion());
                self.summary.stopped |= report.stopped;
                Ok(Some(report))
            }
            Played::ResetFailed(failure) => {
                self.summary.reset_failures += 1;
                observer.note(&format!("reset failed: {failure}; trying again"));
                Ok(None)
            }
            Played::Stopped => {
                self.summary.stopped = true;
                Ok(None)
            }
        }
    }
}
