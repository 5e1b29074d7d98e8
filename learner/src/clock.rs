//! The learner's one time source: [`monotonic_ns`], CLOCK_MONOTONIC in nanoseconds.
//!
//! It is the clock the controller stamps its messages with on the same machine, so heartbeat and
//! weights timestamps of both processes compare directly. Nothing in the learner sleeps: waiting
//! is done by iceoryx2's listener with a timeout.

/// Nanoseconds of CLOCK_MONOTONIC (0 if the clock cannot be read, which POSIX rules out).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC is always available on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    if rc != 0 {
        return 0;
    }
    (ts.tv_sec as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(ts.tv_nsec as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_time_never_goes_back() {
        let a = monotonic_ns();
        let b = monotonic_ns();
        assert!(a > 0 && b >= a);
    }
}
