//! Time for the control loop: [`MonotonicClock`] in production, [`SimClock`] in simulation.
//!
//! All times are nanoseconds on the controller's clock. The simulated clock never sleeps: asked
//! to wait for a deadline, it jumps there, so a simulated second costs no wall time.
//! [`unix_time_s`] reads the calendar clock, for naming run directories only.
#![allow(clippy::disallowed_methods)]

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// A source of monotonic time that can wait for an absolute deadline.
pub trait Clock {
    /// Current time (ns).
    fn now_ns(&self) -> u64;
    /// Returns once `now_ns() >= deadline_ns`; returns at once when the deadline has passed.
    fn sleep_until_ns(&mut self, deadline_ns: u64);
}

/// The host's `CLOCK_MONOTONIC`, the same time base in every process on the machine.
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

impl MonotonicClock {
    /// Reads `CLOCK_MONOTONIC` (ns); the time base shared across processes.
    pub fn read_ns() -> u64 {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `ts` is a valid, writable timespec and CLOCK_MONOTONIC always exists on Linux.
        unsafe {
            libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
        }
        (ts.tv_sec as u64)
            .saturating_mul(1_000_000_000)
            .saturating_add(ts.tv_nsec as u64)
    }
}

impl Clock for MonotonicClock {
    fn now_ns(&self) -> u64 {
        Self::read_ns()
    }

    fn sleep_until_ns(&mut self, deadline_ns: u64) {
        // Absolute sleeps do not drift: an early wake-up simply sleeps again.
        loop {
            let now = Self::read_ns();
            if now >= deadline_ns {
                return;
            }
            let remaining = deadline_ns - now;
            std::thread::sleep(std::time::Duration::from_nanos(remaining));
        }
    }
}

/// Simulated time: a shared counter that jumps to each deadline instead of sleeping.
///
/// Clones share the same time, so the simulated world and the loop agree on "now".
#[derive(Debug, Clone, Default)]
pub struct SimClock {
    now_ns: Arc<AtomicU64>,
}

impl SimClock {
    /// A simulated clock starting at `start_ns`.
    pub fn new(start_ns: u64) -> Self {
        Self {
            now_ns: Arc::new(AtomicU64::new(start_ns)),
        }
    }

    /// Moves time forward by `delta_ns` (a test's way to inject a stall).
    pub fn advance_ns(&self, delta_ns: u64) {
        self.now_ns.fetch_add(delta_ns, Ordering::SeqCst);
    }
}

impl Clock for SimClock {
    fn now_ns(&self) -> u64 {
        self.now_ns.load(Ordering::SeqCst)
    }

    fn sleep_until_ns(&mut self, deadline_ns: u64) {
        self.now_ns.fetch_max(deadline_ns, Ordering::SeqCst);
    }
}

/// Seconds since the Unix epoch (UTC) on the host's calendar clock; 0 if it reads before the
/// epoch. For names and records only: it may jump, so the loop never uses it.
pub fn unix_time_s() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sim_clock_jumps_to_deadline_and_never_goes_back() {
        let mut sut = SimClock::new(100);
        sut.sleep_until_ns(1_000);
        assert_eq!(sut.now_ns(), 1_000);
        sut.sleep_until_ns(500);
        assert_eq!(sut.now_ns(), 1_000);
    }

    #[test]
    fn sim_clock_clones_share_time() {
        let sut = SimClock::new(0);
        let other = sut.clone();
        other.advance_ns(42);
        assert_eq!(sut.now_ns(), 42);
    }

    #[test]
    fn the_calendar_clock_reads_after_2024() {
        assert!(unix_time_s() > 1_704_067_200);
    }

    #[test]
    fn monotonic_clock_does_not_go_back() {
        let mut sut = MonotonicClock;
        let a = sut.now_ns();
        sut.sleep_until_ns(a + 1_000);
        assert!(sut.now_ns() >= a + 1_000);
    }
}
