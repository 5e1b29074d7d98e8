//! From a stream of transitions to whole episodes: [`EpisodeAssembler`].
//!
//! The controller publishes the steps of an episode in order, `step = 0 .. n_steps - 1`, the last
//! with `done = 1`. An episode is complete when its `done` step arrives and every earlier step
//! arrived before it, in order, with the same run, episode number, step count and policy version.
//! Anything else (a gap, a repeat, a step of another episode in the middle, a `done` too early, a
//! stream that starts mid-episode) drops the episode once, counted in [`IncompleteCounts`], and its
//! remaining steps are skipped; nothing is lost without being counted.

use shared::msg::Transition;

/// Why partly assembled episodes were thrown away, counted per episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct IncompleteCounts {
    /// A step was missing, repeated or out of order, another episode's step came in between, the
    /// stream started mid-episode, or the `done` step came early or not at all.
    pub gap: u64,
    /// A step disagreed with the episode's first step on step count or policy version.
    pub inconsistent: u64,
}

impl IncompleteCounts {
    /// All dropped episodes.
    pub fn total(&self) -> u64 {
        self.gap + self.inconsistent
    }
}

/// Collects the steps of the episode being received.
#[derive(Debug, Default)]
pub struct EpisodeAssembler {
    current: Vec<Transition>,
    /// Run and episode whose remaining steps are skipped because it was already dropped.
    skipping: Option<(u64, u32)>,
    dropped: IncompleteCounts,
}

impl EpisodeAssembler {
    /// An assembler with nothing received.
    pub fn new() -> Self {
        Self::default()
    }

    /// Episodes dropped so far.
    pub fn dropped(&self) -> IncompleteCounts {
        self.dropped
    }

    /// Feeds the next transition of the stream; returns an episode when `t` completed one.
    pub fn push(&mut self, t: Transition) -> Option<Vec<Transition>> {
        let key = (t.run_id, t.episode);
        let Some(first) = self.current.first() else {
            return self.begin(t);
        };
        if (first.run_id, first.episode) != key {
            // The episode being assembled was cut off by the next one.
            self.drop_current(false);
            self.dropped.gap += 1;
            return self.begin(t);
        }
        if first.n_steps != t.n_steps || first.policy_version != t.policy_version {
            self.drop_current(true);
            self.dropped.inconsistent += 1;
            return None;
        }
        if t.step as usize != self.current.len() {
            self.drop_current(true);
            self.dropped.gap += 1;
            return None;
        }
        self.current.push(t);
        self.finish_if_done()
    }

    /// Ends the stream (the end of a log file): an episode still being assembled can no longer
    /// complete, so it is dropped and counted as a gap.
    pub fn end_stream(&mut self) {
        if !self.current.is_empty() {
            self.current.clear();
            self.dropped.gap += 1;
        }
        self.skipping = None;
    }

    /// Starts an episode with `t`, or drops it when `t` is not its first step.
    fn begin(&mut self, t: Transition) -> Option<Vec<Transition>> {
        let key = (t.run_id, t.episode);
        if self.skipping == Some(key) {
            return None;
        }
        self.skipping = None;
        if t.step != 0 {
            // Joined mid-episode: the earlier steps are gone.
            self.dropped.gap += 1;
            self.skipping = Some(key);
            return None;
        }
        self.current.push(t);
        self.finish_if_done()
    }

    /// Forgets the episode being assembled; with `skip_rest`, its later steps are ignored.
    fn drop_current(&mut self, skip_rest: bool) {
        let key = self.current.first().map(|f| (f.run_id, f.episode));
        self.current.clear();
        self.skipping = if skip_rest { key } else { None };
    }

    fn finish_if_done(&mut self) -> Option<Vec<Transition>> {
        let last = self.current.last()?;
        let expected_len = last.n_steps as usize;
        let done = last.is_done();
        if done && self.current.len() == expected_len {
            return Some(std::mem::take(&mut self.current));
        }
        if done || self.current.len() >= expected_len {
            // `done` came early, or every step arrived and the last was not marked done.
            self.drop_current(true);
            self.dropped.gap += 1;
        }
        None
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A clean episode `episode` of `n` steps played by `version`.
    pub(crate) fn episode(episode: u32, n: u32, version: u64) -> Vec<Transition> {
        (0..n)
            .map(|step| Transition {
                run_id: 9,
                episode,
                step,
                n_steps: n,
                policy_version: version,
                obs_len: 2,
                done: u8::from(step + 1 == n),
                ..Transition::default()
            })
            .collect()
    }

    fn feed(sut: &mut EpisodeAssembler, ts: &[Transition]) -> Vec<Vec<Transition>> {
        ts.iter().filter_map(|t| sut.push(*t)).collect()
    }

    fn gaps(n: u64) -> IncompleteCounts {
        IncompleteCounts {
            gap: n,
            inconsistent: 0,
        }
    }

    #[test]
    fn in_order_steps_complete_an_episode() {
        let mut sut = EpisodeAssembler::new();
        let ep = episode(0, 5, 1);
        assert_eq!(feed(&mut sut, &ep), vec![ep]);
        assert_eq!(sut.dropped(), gaps(0));
    }

    #[test]
    fn a_missing_step_drops_the_episode_and_the_next_one_still_completes() {
        let mut sut = EpisodeAssembler::new();
        let mut stream = episode(0, 5, 1);
        stream.remove(2);
        let second = episode(1, 5, 1);
        stream.extend(second.iter().copied());
        assert_eq!(feed(&mut sut, &stream), vec![second]);
        assert_eq!(sut.dropped(), gaps(1));
    }

    #[test]
    fn an_episode_cut_off_by_the_next_one_is_dropped() {
        let mut sut = EpisodeAssembler::new();
        let mut stream = episode(0, 5, 1)[..3].to_vec();
        let second = episode(1, 5, 1);
        stream.extend(second.iter().copied());
        assert_eq!(feed(&mut sut, &stream), vec![second]);
        assert_eq!(sut.dropped(), gaps(1));
    }

    #[test]
    fn swapped_steps_drop_the_episode_once() {
        let mut sut = EpisodeAssembler::new();
        let mut ep = episode(0, 5, 1);
        ep.swap(1, 2);
        assert!(feed(&mut sut, &ep).is_empty());
        assert_eq!(sut.dropped(), gaps(1));
    }

    #[test]
    fn joining_mid_episode_drops_it_once() {
        let mut sut = EpisodeAssembler::new();
        let ep = episode(0, 5, 1);
        assert!(feed(&mut sut, &ep[2..]).is_empty());
        assert_eq!(sut.dropped(), gaps(1));
    }

    #[test]
    fn a_policy_version_change_inside_an_episode_is_inconsistent() {
        let mut sut = EpisodeAssembler::new();
        let mut ep = episode(0, 5, 1);
        ep[3].policy_version = 2;
        assert!(feed(&mut sut, &ep).is_empty());
        assert_eq!(
            sut.dropped(),
            IncompleteCounts {
                gap: 0,
                inconsistent: 1
            }
        );
    }

    #[test]
    fn a_last_step_without_done_drops_the_episode() {
        let mut sut = EpisodeAssembler::new();
        let mut ep = episode(0, 5, 1);
        ep[4].done = 0;
        assert!(feed(&mut sut, &ep).is_empty());
        assert_eq!(sut.dropped(), gaps(1));
    }

    #[test]
    fn an_episode_open_at_the_end_of_the_stream_is_dropped_once() {
        let mut sut = EpisodeAssembler::new();
        let ep = episode(0, 5, 1);
        assert!(feed(&mut sut, &ep[..3]).is_empty());
        sut.end_stream();
        sut.end_stream();
        assert_eq!(sut.dropped(), gaps(1));
        assert_eq!(feed(&mut sut, &ep), vec![ep]);
    }

    #[test]
    fn a_stream_that_ends_between_episodes_drops_nothing() {
        let mut sut = EpisodeAssembler::new();
        feed(&mut sut, &episode(0, 5, 1));
        sut.end_stream();
        assert_eq!(sut.dropped(), gaps(0));
    }

    #[test]
    fn an_early_done_drops_the_episode_once() {
        let mut sut = EpisodeAssembler::new();
        let mut ep = episode(0, 5, 1);
        ep[2].done = 1;
        assert!(feed(&mut sut, &ep).is_empty());
        assert_eq!(sut.dropped(), gaps(1));
    }
}
