//! The hand-over from the loop to the publisher thread: [`OutboundQueue`] of [`Outgoing`]
//! messages, preallocated and lock-free, and [`StatusBoard`], the counters the heartbeat
//! reports.
//!
//! The loop is the only producer and pushes whole episodes: all of an episode's transitions
//! and its summary go in, or (when the queue lacks room) none of them, and the drop is
//! counted. Pushing never blocks and never allocates.

use std::sync::atomic::{AtomicU8, AtomicU32, AtomicU64, Ordering};

use crossbeam::queue::ArrayQueue;
use shared::msg::{EpisodeSummary, Heartbeat, Phase, ProcessRole, Transition};

/// One message for the learner, in publication order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Outgoing {
    /// One step.
    Transition(Transition),
    /// The episode's summary, after its transitions.
    Summary(EpisodeSummary),
}

/// An episode did not fit in the queue and was dropped whole (counted).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the outbound queue is full: episode of {transitions} transitions dropped")]
pub struct QueueFull {
    /// Transitions of the dropped episode.
    pub transitions: usize,
}

/// What the queue had to drop, since it was built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DropCounts {
    /// Episodes dropped whole because the queue was full.
    pub episodes: u64,
    /// Transitions in those episodes.
    pub transitions: u64,
}

/// Preallocated single-producer queue of [`Outgoing`] messages.
#[derive(Debug)]
pub struct OutboundQueue {
    queue: ArrayQueue<Outgoing>,
    dropped_episodes: AtomicU64,
    dropped_transitions: AtomicU64,
}

impl OutboundQueue {
    /// A queue for `capacity` messages (at least 1); size it for one rollout of transitions
    /// plus its summaries and a margin.
    pub fn new(capacity: usize) -> Self {
        Self {
            queue: ArrayQueue::new(capacity.max(1)),
            dropped_episodes: AtomicU64::new(0),
            dropped_transitions: AtomicU64::new(0),
        }
    }

    /// Messages the queue holds at most.
    pub fn capacity(&self) -> usize {
        self.queue.capacity()
    }

    /// Messages waiting.
    pub fn len(&self) -> usize {
        self.queue.len()
    }

    /// True when nothing is waiting.
    pub fn is_empty(&self) -> bool {
        self.queue.is_empty()
    }

    /// Queues an episode's transitions then its summary, or drops the whole episode (counted)
    /// when they do not all fit. Never blocks, never allocates. Call from one thread only.
    pub fn push_episode(
        &self,
        transitions: &[Transition],
        summary: &EpisodeSummary,
    ) -> Result<(), QueueFull> {
        let needed = transitions.len() + 1;
        let free = self.queue.capacity() - self.queue.len();
        if needed > free {
            self.note_dropped(transitions.len());
            return Err(QueueFull {
                transitions: transitions.len(),
            });
        }
        // With one producer, room only grows while we push, so these cannot fail; a second
        // producer breaking that rule would at worst lose the messages counted here.
        for (i, t) in transitions.iter().enumerate() {
            if self.queue.push(Outgoing::Transition(*t)).is_err() {
                self.note_dropped(transitions.len() - i);
                return Err(QueueFull {
                    transitions: transitions.len(),
                });
            }
        }
        self.queue
            .push(Outgoing::Summary(*summary))
            .map_err(|_| QueueFull { transitions: 0 })
    }

    fn note_dropped(&self, transitions: usize) {
        self.dropped_episodes.fetch_add(1, Ordering::Relaxed);
        self.dropped_transitions
            .fetch_add(transitions as u64, Ordering::Relaxed);
    }

    /// The oldest waiting message.
    pub fn pop(&self) -> Option<Outgoing> {
        self.queue.pop()
    }

    /// Drops so far.
    pub fn dropped(&self) -> DropCounts {
        DropCounts {
            episodes: self.dropped_episodes.load(Ordering::Relaxed),
            transitions: self.dropped_transitions.load(Ordering::Relaxed),
        }
    }
}

/// The controller's state as its heartbeat reports it; the loop writes, the publisher thread
/// reads. Plain atomics: writing never blocks or allocates.
#[derive(Debug, Default)]
pub struct StatusBoard {
    phase: AtomicU8,
    policy_version: AtomicU64,
    episodes: AtomicU64,
    missed_deadlines: AtomicU64,
    rejected_weights: AtomicU32,
    last_error: AtomicU32,
}

impl StatusBoard {
    /// Sets the phase.
    pub fn set_phase(&self, phase: Phase) {
        self.phase.store(phase as u8, Ordering::Relaxed);
    }

    /// Sets the version of the policy in use.
    pub fn set_policy_version(&self, version: u64) {
        self.policy_version.store(version, Ordering::Relaxed);
    }

    /// Sets the number of episodes played.
    pub fn set_episodes(&self, episodes: u64) {
        self.episodes.store(episodes, Ordering::Relaxed);
    }

    /// Sets the number of deadlines missed in the run.
    pub fn set_missed_deadlines(&self, missed: u64) {
        self.missed_deadlines.store(missed, Ordering::Relaxed);
    }

    /// Sets the number of weights messages rejected.
    pub fn set_rejected_weights(&self, rejected: u32) {
        self.rejected_weights.store(rejected, Ordering::Relaxed);
    }

    /// Sets the code of the last error (0 = none).
    pub fn set_last_error(&self, code: u32) {
        self.last_error.store(code, Ordering::Relaxed);
    }

    /// The controller's heartbeat at `t_ns`, with `dropped` transitions reported.
    pub fn heartbeat(&self, t_ns: u64, dropped: u64) -> Heartbeat {
        Heartbeat {
            t_ns,
            policy_version: self.policy_version.load(Ordering::Relaxed),
            episodes: self.episodes.load(Ordering::Relaxed),
            dropped,
            counter: self.missed_deadlines.load(Ordering::Relaxed),
            rejected_weights: self.rejected_weights.load(Ordering::Relaxed),
            last_error: self.last_error.load(Ordering::Relaxed),
            role: ProcessRole::Controller as u8,
            phase: self.phase.load(Ordering::Relaxed),
            pad: [0; 6],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode(n: u32) -> Vec<Transition> {
        (0..n)
            .map(|step| Transition {
                step,
                ..Transition::default()
            })
            .collect()
    }

    #[test]
    fn an_episode_comes_out_in_order_with_its_summary_last() {
        let sut = OutboundQueue::new(16);
        let summary = EpisodeSummary {
            episode: 4,
            ..EpisodeSummary::default()
        };
        sut.push_episode(&episode(3), &summary).unwrap();
        for step in 0..3 {
            assert!(matches!(sut.pop(), Some(Outgoing::Transition(t)) if t.step == step));
        }
        assert_eq!(sut.pop(), Some(Outgoing::Summary(summary)));
        assert_eq!(sut.pop(), None);
    }

    #[test]
    fn an_episode_that_does_not_fit_is_dropped_whole_and_counted() {
        let sut = OutboundQueue::new(8);
        sut.push_episode(&episode(4), &EpisodeSummary::default())
            .unwrap();
        let err = sut
            .push_episode(&episode(4), &EpisodeSummary::default())
            .unwrap_err();
        assert_eq!(err, QueueFull { transitions: 4 });
        assert_eq!(sut.len(), 5);
        assert_eq!(
            sut.dropped(),
            DropCounts {
                episodes: 1,
                transitions: 4
            }
        );
        // Room freed by the consumer is usable again.
        while sut.pop().is_some() {}
        sut.push_episode(&episode(7), &EpisodeSummary::default())
            .unwrap();
        assert_eq!(sut.len(), 8);
    }

    #[test]
    fn the_heartbeat_reports_the_board() {
        let sut = StatusBoard::default();
        sut.set_phase(Phase::Running);
        sut.set_policy_version(3);
        sut.set_episodes(12);
        sut.set_missed_deadlines(2);
        sut.set_rejected_weights(1);
        sut.set_last_error(4);
        let beat = sut.heartbeat(99, 7);
        assert_eq!(beat.t_ns, 99);
        assert_eq!(beat.dropped, 7);
        assert_eq!(beat.phase, Phase::Running as u8);
        assert_eq!(beat.role, ProcessRole::Controller as u8);
        assert_eq!(
            (beat.policy_version, beat.episodes, beat.counter),
            (3, 12, 2)
        );
        assert_eq!((beat.rejected_weights, beat.last_error), (1, 4));
    }
}
