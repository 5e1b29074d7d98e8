//! [`TimeShifted`]: a simulated device driven by a real clock.
//!
//! The simulated world counts time from 0 and runs every substep up to the `now_ns` it is
//! given. Next to real hardware the loop runs on `CLOCK_MONOTONIC`, whose `now_ns` is hours
//! past 0, so a simulated hand or microphone is wrapped: calls reach it with `now_ns - origin`,
//! and the times it reports (finger-state and capture stamps) come back with `origin` added.

use crate::audio::{AudioError, AudioSource, AudioStats, TimedBlock};
use crate::hand::{FingerState, Hand, HandError};

/// `inner`, whose time 0 is the loop clock's `origin_ns`.
#[derive(Debug)]
pub struct TimeShifted<T> {
    inner: T,
    origin_ns: u64,
}

impl<T> TimeShifted<T> {
    /// Wraps `inner` so that loop time `origin_ns` is its time 0.
    pub fn new(inner: T, origin_ns: u64) -> Self {
        Self { inner, origin_ns }
    }

    fn local_ns(&self, now_ns: u64) -> u64 {
        now_ns.saturating_sub(self.origin_ns)
    }
}

impl<H: Hand> Hand for TimeShifted<H> {
    fn connect(&mut self, now_ns: u64) -> Result<(), HandError> {
        let local = self.local_ns(now_ns);
        self.inner.connect(local)
    }

    fn activate(&mut self, now_ns: u64) -> Result<(), HandError> {
        let local = self.local_ns(now_ns);
        self.inner.activate(local)
    }

    fn read_state(&mut self, now_ns: u64) -> Result<FingerState, HandError> {
        let local = self.local_ns(now_ns);
        let state = self.inner.read_state(local)?;
        Ok(FingerState {
            t_ns: state.t_ns.saturating_add(self.origin_ns),
            ..state
        })
    }

    fn command(&mut self, now_ns: u64, target_rad: f32) -> Result<(), HandError> {
        let local = self.local_ns(now_ns);
        self.inner.command(local, target_rad)
    }

    fn deactivate(&mut self, now_ns: u64) -> Result<(), HandError> {
        let local = self.local_ns(now_ns);
        self.inner.deactivate(local)
    }
}

impl<A: AudioSource> AudioSource for TimeShifted<A> {
    fn sample_rate_hz(&self) -> u32 {
        self.inner.sample_rate_hz()
    }

    fn start(&mut self, now_ns: u64) -> Result<(), AudioError> {
        let local = self.local_ns(now_ns);
        self.inner.start(local)
    }

    fn drain(
        &mut self,
        now_ns: u64,
        sink: &mut dyn FnMut(TimedBlock<'_>),
    ) -> Result<usize, AudioError> {
        let local = self.local_ns(now_ns);
        let origin_ns = self.origin_ns;
        self.inner.drain(local, &mut |block| {
            sink(TimedBlock {
                t_first_ns: block.t_first_ns.saturating_add(origin_ns),
                samples: block.samples,
            });
        })
    }

    fn stop(&mut self) {
        self.inner.stop();
    }

    fn stats(&self) -> AudioStats {
        self.inner.stats()
    }
}

#[cfg(test)]
mod tests {
    use shared::config::sim::SimSettings;

    use super::*;
    use crate::sim::SimRig;

    const ORIGIN_NS: u64 = 7_000_000_000_000;

    #[test]
    fn a_shifted_microphone_stamps_blocks_on_the_loop_clock() {
        let rig = SimRig::new(&SimSettings::paper(), 1).unwrap();
        let latency_ns = rig.world.input_latency_ns();
        let mut sut = TimeShifted::new(rig.microphone, ORIGIN_NS);
        sut.start(ORIGIN_NS).unwrap();
        let now_ns = ORIGIN_NS + 200_000_000;
        let mut stamps = Vec::new();
        sut.drain(now_ns, &mut |b| {
            stamps.push((b.t_first_ns, b.samples.len()))
        })
        .unwrap();
        let (first, _) = stamps[0];
        let &(last, len) = stamps.last().unwrap();
        assert!(
            (ORIGIN_NS..ORIGIN_NS + 10_000_000).contains(&first),
            "{first}"
        );
        let last_sample_ns = last + (len as u64 - 1) * 1_000_000_000 / 44_100;
        assert!(last_sample_ns + latency_ns <= now_ns);
        assert!(last_sample_ns + latency_ns + 20_000_000 > now_ns);
    }

    #[test]
    fn a_shifted_hand_moves_in_loop_time_and_reports_loop_time() {
        let rig = SimRig::new(&SimSettings::paper(), 2).unwrap();
        let mut sut = TimeShifted::new(rig.hand, ORIGIN_NS);
        sut.connect(ORIGIN_NS).unwrap();
        sut.activate(ORIGIN_NS).unwrap();
        let mut t_ns = ORIGIN_NS;
        for _ in 0..25 {
            t_ns += 20_000_000;
            sut.command(t_ns, 0.3).unwrap();
        }
        let state = sut.read_state(t_ns).unwrap();
        assert!((state.angle_rad - 0.3).abs() < 0.02, "{}", state.angle_rad);
        assert!(state.t_ns > ORIGIN_NS && state.t_ns <= t_ns);
        assert!(rig.world.time_ns() <= t_ns - ORIGIN_NS);
    }
}
