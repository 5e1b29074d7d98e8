//! Delay and loss injected inside the link, for tests and figures on a machine whose kernel has
//! no netem: [`InjectedFaults`] says how much, [`DelayLine`] holds each outgoing sample until
//! its time and drops the share asked for.
//!
//! The loss is drawn from a seeded generator, so a run's losses repeat. Dropped samples are
//! numbered like sent ones: the receiving end counts them as gaps, as it would count a network's.

use std::collections::VecDeque;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What the link does to its own outgoing samples.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct InjectedFaults {
    /// Added one-way delay of every sample (ms).
    pub delay_ms: f64,
    /// Share of samples dropped, in [0, 1).
    pub loss: f64,
    /// Seed of the loss draws.
    pub seed: u64,
}

impl InjectedFaults {
    /// True when nothing is injected.
    pub fn is_none(&self) -> bool {
        self.delay_ms <= 0.0 && self.loss <= 0.0
    }
}

/// Outgoing samples on their way: `(due time, channel index, bytes)`.
pub struct DelayLine {
    faults: InjectedFaults,
    rng: ChaCha8Rng,
    waiting: VecDeque<(u64, usize, Vec<u8>)>,
}

impl DelayLine {
    /// An empty line for `faults`.
    pub fn new(faults: InjectedFaults) -> Self {
        Self {
            faults,
            rng: ChaCha8Rng::seed_from_u64(faults.seed),
            waiting: VecDeque::new(),
        }
    }

    /// Takes a sample put at `now_ns`; returns false when the injected loss drops it.
    pub fn push(&mut self, now_ns: u64, channel: usize, bytes: Vec<u8>) -> bool {
        if self.faults.loss > 0.0 && self.rng.random::<f64>() < self.faults.loss {
            return false;
        }
        let delay_ns = (self.faults.delay_ms.max(0.0) * 1e6) as u64;
        self.waiting
            .push_back((now_ns.saturating_add(delay_ns), channel, bytes));
        true
    }

    /// Hands every sample due by `now_ns` to `send`, oldest first.
    pub fn release(&mut self, now_ns: u64, send: &mut dyn FnMut(usize, &[u8])) {
        while self
            .waiting
            .front()
            .is_some_and(|(due, _, _)| *due <= now_ns)
        {
            if let Some((_, channel, bytes)) = self.waiting.pop_front() {
                send(channel, &bytes);
            }
        }
    }

    /// Samples still held.
    pub fn backlog(&self) -> usize {
        self.waiting.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_wait_their_delay_and_keep_their_order() {
        let mut sut = DelayLine::new(InjectedFaults {
            delay_ms: 5.0,
            ..InjectedFaults::default()
        });
        assert!(sut.push(0, 1, vec![1]));
        assert!(sut.push(1_000_000, 2, vec![2]));
        let mut sent = Vec::new();
        sut.release(4_999_999, &mut |c, b| sent.push((c, b.to_vec())));
        assert!(sent.is_empty());
        assert_eq!(sut.backlog(), 2);
        sut.release(6_000_000, &mut |c, b| sent.push((c, b.to_vec())));
        assert_eq!(sent, vec![(1, vec![1]), (2, vec![2])]);
        assert_eq!(sut.backlog(), 0);
    }

    #[test]
    fn the_loss_drops_about_its_share_and_repeats_by_seed() {
        let faults = InjectedFaults {
            loss: 0.2,
            seed: 7,
            ..InjectedFaults::default()
        };
        let kept = |faults| {
            let mut sut = DelayLine::new(faults);
            (0..10_000).filter(|i| sut.push(*i, 0, Vec::new())).count()
        };
        let first = kept(faults);
        assert_eq!(first, kept(faults));
        assert!((7_800..8_200).contains(&first), "{first}");
    }
}
