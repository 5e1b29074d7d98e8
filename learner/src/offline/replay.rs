//! Logged messages replayed as the live stream: [`Replay`] feeds one or more passes over them
//! through the same [`RolloutCollector`] as `serve` and yields [`ReplayEvent`]s; [`ReplayPlan`]
//! counts in advance what a replay will yield.
//!
//! The collector keeps episodes of every policy version (see [`crate::rollout`]): the log's
//! episodes were all played by older policies. Flagged, incomplete and malformed episodes are
//! dropped and counted as online, once per pass; an episode still open at the end of a file (a
//! damaged tail, a controller that was killed) is incomplete, since a controller never continues
//! an episode in another log. Each episode summary is yielded on the first pass
//! only, so `episodes.csv` lists every logged episode once. A rollout is released as soon as it
//! holds `n_steps` transitions, so rollouts can span two logs or two passes; what is left at the
//! end (fewer than `n_steps` transitions) is not trained on.

use std::num::NonZeroU32;

use shared::episode_log::LogRecord;
use shared::msg::{EpisodeSummary, Transition};

use super::logs::LogFile;
use crate::rollout::{DropCounts, Rollout, RolloutCollector};

/// What a replay hands on, in stream order.
#[derive(Debug, Clone, PartialEq)]
pub enum ReplayEvent<'a> {
    /// A logged episode summary (first pass only).
    Summary(&'a EpisodeSummary),
    /// A rollout of at least `n_steps` transitions in whole, clean episodes.
    Rollout(Rollout),
}

/// `passes` passes over log files, grouped into rollouts.
#[derive(Debug)]
pub struct Replay<'a> {
    files: &'a [LogFile],
    passes: u32,
    pass: u32,
    /// Index of the file being read.
    file: usize,
    /// Index of the next message in that file.
    next: usize,
    collector: RolloutCollector,
    n_steps: usize,
}

impl<'a> Replay<'a> {
    /// A replay of `files`, `passes` times over, into rollouts of at least `n_steps`
    /// transitions of observation length `obs_dim`.
    pub fn new(files: &'a [LogFile], passes: NonZeroU32, obs_dim: usize, n_steps: usize) -> Self {
        Self {
            files,
            passes: passes.get(),
            pass: 0,
            file: 0,
            next: 0,
            collector: RolloutCollector::keeping_every_version(obs_dim),
            n_steps,
        }
    }

    /// Episodes dropped so far, by reason (summed over passes).
    pub fn dropped(&self) -> DropCounts {
        self.collector.dropped()
    }

    /// Episodes accepted or dropped so far (summed over passes).
    pub fn episodes_seen(&self) -> u64 {
        self.collector.episodes_seen()
    }

    /// Transitions collected but not yet released in a rollout.
    pub fn pending_transitions(&self) -> usize {
        self.collector.n_transitions()
    }

    /// Every clean warm-start demonstration read so far, taken out of the collector.
    pub fn take_demonstrations(&mut self) -> Vec<Vec<Transition>> {
        self.collector.take_demonstrations_if(1).unwrap_or_default()
    }
}

impl<'a> Iterator for Replay<'a> {
    type Item = ReplayEvent<'a>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(rollout) = self.collector.take_if_ready(self.n_steps) {
                return Some(ReplayEvent::Rollout(rollout));
            }
            if self.pass >= self.passes {
                return None;
            }
            let Some(file) = self.files.get(self.file) else {
                self.pass += 1;
                self.file = 0;
                continue;
            };
            let Some(message) = file.records.get(self.next) else {
                self.collector.end_stream();
                self.file += 1;
                self.next = 0;
                continue;
            };
            self.next += 1;
            match message {
                // The version argument is unused: this collector keeps every version.
                LogRecord::Transition(t) => self.collector.push(*t, t.policy_version),
                LogRecord::Summary(s) if self.pass == 0 => {
                    return Some(ReplayEvent::Summary(s));
                }
                LogRecord::Summary(_) => {}
            }
        }
    }
}

/// What a whole replay yields, counted by running it without training.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ReplayPlan {
    /// Rollouts, i.e. PPO updates.
    pub updates: u64,
    /// Episode summaries (of one pass).
    pub summaries: u64,
    /// Episodes dropped, by reason, over all passes.
    pub dropped: DropCounts,
    /// Transitions left at the end, too few for another rollout.
    pub left_over_transitions: usize,
}

impl ReplayPlan {
    /// Runs the replay [`Replay::new`] would make and counts what it yields.
    pub fn of(files: &[LogFile], passes: NonZeroU32, obs_dim: usize, n_steps: usize) -> Self {
        let mut replay = Replay::new(files, passes, obs_dim, n_steps);
        let mut plan = Self::default();
        for event in replay.by_ref() {
            match event {
                ReplayEvent::Summary(_) => plan.summaries += 1,
                ReplayEvent::Rollout(_) => plan.updates += 1,
            }
        }
        plan.dropped = replay.dropped();
        plan.left_over_transitions = replay.pending_transitions();
        plan
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::offline::logs::LogReport;
    use shared::msg::EpisodeFlags;

    const ONE: NonZeroU32 = NonZeroU32::MIN;

    /// Episode `episode` of `n` steps and its summary, as logged.
    fn logged(episode: u32, n: u32, version: u64) -> Vec<LogRecord> {
        let steps = crate::episode::tests::episode(episode, n, version);
        let summary = EpisodeSummary {
            episode,
            ..EpisodeSummary::default()
        };
        steps
            .into_iter()
            .map(LogRecord::Transition)
            .chain([LogRecord::Summary(summary)])
            .collect()
    }

    /// One log file of `episodes`.
    fn file(episodes: &[Vec<LogRecord>]) -> LogFile {
        LogFile {
            records: episodes.concat(),
            report: LogReport {
                path: "episodes.log".into(),
                transitions: 0,
                summaries: 0,
                skipped_bytes: 0,
                tail: None,
            },
        }
    }

    fn flag(messages: &mut [LogRecord]) {
        for m in messages {
            if let LogRecord::Transition(t) = m {
                t.flags = EpisodeFlags::AUDIO_DROPOUT.0;
            }
        }
    }

    fn rollouts(replay: &mut Replay<'_>) -> Vec<Rollout> {
        replay
            .filter_map(|e| match e {
                ReplayEvent::Rollout(r) => Some(r),
                ReplayEvent::Summary(_) => None,
            })
            .collect()
    }

    #[test]
    fn episodes_of_any_version_fill_rollouts_and_summaries_come_in_stream_order() {
        let files = [file(&[logged(0, 4, 0), logged(1, 4, 7), logged(2, 4, 3)])];
        let events: Vec<_> = Replay::new(&files, ONE, 2, 8).collect();
        assert!(matches!(events[0], ReplayEvent::Summary(s) if s.episode == 0));
        assert!(matches!(&events[1], ReplayEvent::Rollout(r) if r.n_transitions() == 8));
        assert!(matches!(events[2], ReplayEvent::Summary(s) if s.episode == 1));
        assert!(matches!(events[3], ReplayEvent::Summary(s) if s.episode == 2));
        assert_eq!(events.len(), 4);
    }

    #[test]
    fn flagged_and_incomplete_episodes_are_dropped_and_counted() {
        let mut flagged = logged(1, 4, 0);
        flag(&mut flagged);
        let mut cut = logged(2, 4, 0);
        cut.remove(1);
        let files = [file(&[logged(0, 4, 0), flagged, cut, logged(3, 4, 0)])];
        let mut sut = Replay::new(&files, ONE, 2, 8);
        let rollouts = rollouts(&mut sut);
        assert_eq!(rollouts.len(), 1);
        let episodes: Vec<u32> = rollouts[0]
            .episodes()
            .iter()
            .map(|e| e[0].episode)
            .collect();
        assert_eq!(episodes, vec![0, 3]);
        assert_eq!((sut.dropped().flagged, sut.dropped().incomplete), (1, 1));
        assert_eq!(sut.episodes_seen(), 4);
    }

    #[test]
    fn later_passes_train_again_without_repeating_the_summaries() {
        let files = [file(&[logged(0, 4, 0), logged(1, 4, 0), logged(2, 4, 0)])];
        let three = NonZeroU32::new(3).unwrap();
        let summaries = Replay::new(&files, three, 2, 8)
            .filter(|e| matches!(e, ReplayEvent::Summary(_)))
            .count();
        assert_eq!(summaries, 3);
        // 9 episodes of 4 steps: rollouts of 8 span the passes, 4 steps are left over.
        let sizes: Vec<usize> = rollouts(&mut Replay::new(&files, three, 2, 8))
            .iter()
            .map(Rollout::n_transitions)
            .collect();
        assert_eq!(sizes, vec![8, 8, 8, 8]);
        let plan = ReplayPlan::of(&files, three, 2, 8);
        assert_eq!((plan.updates, plan.summaries), (4, 3));
        assert_eq!(plan.left_over_transitions, 4);
    }

    #[test]
    fn rollouts_span_files_and_an_episode_open_at_the_end_of_a_file_is_incomplete() {
        let mut cut = logged(1, 4, 0);
        cut.truncate(2);
        let files = [file(&[logged(0, 4, 0), cut]), file(&[logged(0, 4, 0)])];
        let plan = ReplayPlan::of(&files, NonZeroU32::new(2).unwrap(), 2, 8);
        assert_eq!(plan.updates, 2);
        assert_eq!(plan.dropped.incomplete, 2);
        assert_eq!(plan.summaries, 2);
        assert_eq!(plan.left_over_transitions, 0);
    }

    #[test]
    fn a_replay_ends_and_stays_ended() {
        let files = [file(&[logged(0, 4, 0)])];
        let mut sut = Replay::new(&files, ONE, 2, 100);
        assert!(matches!(sut.next(), Some(ReplayEvent::Summary(_))));
        assert_eq!(sut.next(), None);
        assert_eq!(sut.next(), None);
        assert_eq!(sut.pending_transitions(), 4);
        assert_eq!(ReplayPlan::of(&[], ONE, 2, 1), ReplayPlan::default());
    }
}
