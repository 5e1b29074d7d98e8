//! Fixed-rate stepping on absolute deadlines: [`Schedule`] hands out [`Tick`]s.
//!
//! Step `k` is due at `t0 + k * period`. Deadlines are absolute, so the wake-up jitter of one
//! step never shifts the next. A deadline the loop reaches too late is *missed*: it is counted
//! and skipped, and the loop runs the next step at the first deadline that has not yet passed,
//! with `k` advanced to match. The loop never runs skipped steps in a burst to catch up.
//!
//! The rule at the boundary: when the loop comes to wait for step `k`'s deadline, the deadline
//! is kept if `now <= deadline` (a deadline reached exactly is on time) and missed if
//! `now > deadline`. So a stall that ends strictly inside period `[d_j, d_{j+1})` skips every
//! deadline up to and including `d_j`, and a stall that ends exactly on `d_j` keeps `d_j`.

use thiserror::Error;

use crate::clock::Clock;

/// A schedule that cannot be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum ScheduleError {
    /// The period must be at least 1 ns.
    #[error("the control period must be positive")]
    ZeroPeriod,
}

/// One step the loop is to run now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// Step index from the schedule's start (`deadline_ns = t0 + k * period`).
    pub k: u64,
    /// The step's absolute deadline on the loop's clock (ns).
    pub deadline_ns: u64,
    /// Deadlines skipped just before this step (0 when the loop kept up).
    pub skipped: u64,
}

/// Absolute deadlines `t0 + k * period_ns`, with missed deadlines counted and skipped.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Schedule {
    t0_ns: u64,
    period_ns: u64,
    next_k: u64,
    missed: u64,
}

impl Schedule {
    /// A schedule whose step 0 is due at `t0_ns`, one step every `period_ns`.
    pub fn new(t0_ns: u64, period_ns: u64) -> Result<Self, ScheduleError> {
        if period_ns == 0 {
            return Err(ScheduleError::ZeroPeriod);
        }
        Ok(Self {
            t0_ns,
            period_ns,
            next_k: 0,
            missed: 0,
        })
    }

    /// Starts the schedule again with step 0 due at `t0_ns` and no deadline missed.
    pub fn restart(&mut self, t0_ns: u64) {
        self.t0_ns = t0_ns;
        self.next_k = 0;
        self.missed = 0;
    }

    /// Time of step 0 (ns).
    pub fn t0_ns(&self) -> u64 {
        self.t0_ns
    }

    /// The step period (ns).
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Deadline of step `k` (ns), saturating at `u64::MAX`.
    pub fn deadline_ns(&self, k: u64) -> u64 {
        self.t0_ns.saturating_add(k.saturating_mul(self.period_ns))
    }

    /// Index of the step the next [`Schedule::wait`] will run unless it is late.
    pub fn next_k(&self) -> u64 {
        self.next_k
    }

    /// Deadlines missed (and skipped) since the schedule started.
    pub fn missed(&self) -> u64 {
        self.missed
    }

    /// The first step whose deadline has not passed at `now_ns` (`deadline >= now`), at or
    /// after the next step.
    fn first_kept_step(&self, now_ns: u64) -> u64 {
        let due = self.deadline_ns(self.next_k);
        if now_ns <= due {
            return self.next_k;
        }
        // now > due >= t0, so the subtraction cannot underflow; round up to the next deadline.
        let since_t0_ns = now_ns - self.t0_ns;
        since_t0_ns.div_ceil(self.period_ns)
    }

    /// Waits on `clock` for the next step's deadline and returns that step. When the loop is
    /// late, the passed deadlines are counted as missed and skipped, and the first deadline
    /// that has not passed is waited for instead.
    pub fn wait<C: Clock>(&mut self, clock: &mut C) -> Tick {
        let k = self.first_kept_step(clock.now_ns());
        let skipped = k - self.next_k;
        self.missed = self.missed.saturating_add(skipped);
        let deadline_ns = self.deadline_ns(k);
        clock.sleep_until_ns(deadline_ns);
        self.next_k = k.saturating_add(1);
        Tick {
            k,
            deadline_ns,
            skipped,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::SimClock;

    const PERIOD_NS: u64 = 20_000_000;

    #[test]
    fn zero_period_is_rejected() {
        assert_eq!(Schedule::new(0, 0), Err(ScheduleError::ZeroPeriod));
    }

    #[test]
    fn keeps_the_period_exactly_over_ten_thousand_steps() {
        let t0_ns = 1_000_000_007;
        let mut clock = SimClock::new(t0_ns - 5);
        let mut sut = Schedule::new(t0_ns, PERIOD_NS).unwrap();
        for expected_k in 0..10_000u64 {
            let tick = sut.wait(&mut clock);
            assert_eq!(tick.k, expected_k);
            assert_eq!(tick.deadline_ns, t0_ns + expected_k * PERIOD_NS);
            assert_eq!(clock.now_ns(), tick.deadline_ns);
            assert_eq!(tick.skipped, 0);
            // Some work inside the period must not shift later deadlines.
            clock.advance_ns(PERIOD_NS / 3);
        }
        assert_eq!(sut.missed(), 0);
    }

    #[test]
    fn a_stall_of_three_periods_and_a_bit_skips_three_deadlines() {
        let mut clock = SimClock::new(0);
        let mut sut = Schedule::new(0, PERIOD_NS).unwrap();
        for _ in 0..5 {
            sut.wait(&mut clock);
        }
        // Step 4 ran at 4 * period; it stalls past the deadlines of steps 5, 6 and 7.
        clock.advance_ns(3 * PERIOD_NS + PERIOD_NS / 2);
        let tick = sut.wait(&mut clock);
        assert_eq!(tick.k, 8);
        assert_eq!(tick.skipped, 3);
        assert_eq!(tick.deadline_ns, 8 * PERIOD_NS);
        assert_eq!(clock.now_ns(), 8 * PERIOD_NS);
        assert_eq!(sut.missed(), 3);
        // Then it keeps up again without a burst.
        let next = sut.wait(&mut clock);
        assert_eq!((next.k, next.skipped), (9, 0));
        assert_eq!(sut.missed(), 3);
    }

    #[test]
    fn a_stall_ending_exactly_on_a_deadline_keeps_that_deadline() {
        let mut clock = SimClock::new(0);
        let mut sut = Schedule::new(0, PERIOD_NS).unwrap();
        sut.wait(&mut clock);
        clock.advance_ns(3 * PERIOD_NS);
        let tick = sut.wait(&mut clock);
        assert_eq!((tick.k, tick.skipped), (3, 2));
        assert_eq!(sut.missed(), 2);
    }

    #[test]
    fn an_overrun_of_less_than_a_period_misses_one_deadline() {
        let mut clock = SimClock::new(0);
        let mut sut = Schedule::new(0, PERIOD_NS).unwrap();
        sut.wait(&mut clock);
        clock.advance_ns(PERIOD_NS + 1);
        let tick = sut.wait(&mut clock);
        assert_eq!((tick.k, tick.skipped), (2, 1));
    }

    #[test]
    fn restart_begins_again_at_step_zero_with_no_misses() {
        let mut clock = SimClock::new(0);
        let mut sut = Schedule::new(0, PERIOD_NS).unwrap();
        sut.wait(&mut clock);
        clock.advance_ns(5 * PERIOD_NS);
        sut.wait(&mut clock);
        sut.restart(10 * PERIOD_NS);
        assert_eq!(
            (sut.next_k(), sut.missed(), sut.t0_ns()),
            (0, 0, 10 * PERIOD_NS)
        );
        let tick = sut.wait(&mut clock);
        assert_eq!(
            (tick.k, tick.deadline_ns, tick.skipped),
            (0, 10 * PERIOD_NS, 0)
        );
    }

    #[test]
    fn a_start_in_the_future_waits_for_step_zero() {
        let mut clock = SimClock::new(10);
        let mut sut = Schedule::new(1_000, PERIOD_NS).unwrap();
        let tick = sut.wait(&mut clock);
        assert_eq!((tick.k, tick.deadline_ns, tick.skipped), (0, 1_000, 0));
        assert_eq!(clock.now_ns(), 1_000);
    }
}
