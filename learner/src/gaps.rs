//! Episodes that never arrived: [`EpisodeGaps`] counts the holes in each controller run's
//! episode numbers as the summaries come in.
//!
//! The controller publishes a summary for every episode it plays, numbered from 0 within its
//! run, so a hole in the numbers is an episode lost on the way: a subscriber buffer that
//! overflowed, or a link between hosts that was down. Episodes before the first one seen are
//! not counted: the learner may simply have started later.

use shared::msg::EpisodeSummary;

/// Counts the episode numbers missing from each run's stream of summaries.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EpisodeGaps {
    /// The run and the newest episode number seen in it.
    newest: Option<(u64, u32)>,
    missing: u64,
}

impl EpisodeGaps {
    /// Takes note of one summary.
    pub fn observe(&mut self, summary: &EpisodeSummary) {
        match self.newest {
            Some((run, newest)) if run == summary.run_id => {
                if summary.episode > newest {
                    self.missing += u64::from(summary.episode - newest - 1);
                    self.newest = Some((run, summary.episode));
                }
            }
            _ => self.newest = Some((summary.run_id, summary.episode)),
        }
    }

    /// Episodes missing so far.
    pub fn missing(&self) -> u64 {
        self.missing
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn summary(run_id: u64, episode: u32) -> EpisodeSummary {
        EpisodeSummary {
            run_id,
            episode,
            ..EpisodeSummary::default()
        }
    }

    #[test]
    fn holes_within_a_run_are_counted_and_a_late_start_or_a_new_run_is_not() {
        let mut sut = EpisodeGaps::default();
        for episode in [5, 6, 9, 10, 10, 8, 14] {
            sut.observe(&summary(1, episode));
        }
        assert_eq!(sut.missing(), 2 + 3);
        sut.observe(&summary(2, 40));
        sut.observe(&summary(2, 41));
        assert_eq!(sut.missing(), 5);
    }
}
