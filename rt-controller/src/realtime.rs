//! Optional real-time mode: [`set_fifo_priority`] (`SCHED_FIFO` for the calling thread) and
//! [`lock_memory`] (`mlockall(MCL_CURRENT | MCL_FUTURE)`), each returning a
//! [`RealtimeWarning`] to log when the system refuses, with the way to raise the limit.
//!
//! Neither is required: without them the loop runs at normal priority and simply misses more
//! deadlines under load, which it counts and reports.

/// Why a real-time request was not granted; `Display` says how to fix it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RealtimeWarning {
    /// The requested priority lies outside what `SCHED_FIFO` accepts.
    PriorityOutOfRange {
        /// The priority asked for.
        requested: i32,
        /// Lowest `SCHED_FIFO` priority.
        min: i32,
        /// Highest `SCHED_FIFO` priority.
        max: i32,
    },
    /// `SCHED_FIFO` was refused.
    SchedFifoDenied {
        /// The priority asked for.
        priority: i32,
        /// The `errno` of the refusal.
        errno: i32,
    },
    /// `mlockall` was refused.
    MemoryLockDenied {
        /// The `errno` of the refusal.
        errno: i32,
    },
}

impl std::fmt::Display for RealtimeWarning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Self::PriorityOutOfRange {
                requested,
                min,
                max,
            } => write!(
                f,
                "SCHED_FIFO priority {requested} is outside [{min}, {max}]; running with normal scheduling"
            ),
            Self::SchedFifoDenied { priority, errno } if errno == libc::EPERM => write!(
                f,
                "SCHED_FIFO priority {priority} was refused (EPERM); running with normal scheduling. \
                 Raise the real-time priority limit: `ulimit -r {priority}` in the launching shell, or \
                 `@audio - rtprio 95` in /etc/security/limits.conf with the user in group audio \
                 (log in again), or grant CAP_SYS_NICE"
            ),
            Self::SchedFifoDenied { priority, errno } => write!(
                f,
                "SCHED_FIFO priority {priority} failed (errno {errno}); running with normal scheduling"
            ),
            Self::MemoryLockDenied { errno } if errno == libc::EPERM || errno == libc::ENOMEM => {
                write!(
                    f,
                    "mlockall was refused (errno {errno}: the locked-memory limit is too low); pages \
                     may fault during steps. Raise it: `ulimit -l unlimited` in the launching shell, \
                     or `@audio - memlock unlimited` in /etc/security/limits.conf (log in again), or \
                     grant CAP_IPC_LOCK"
                )
            }
            Self::MemoryLockDenied { errno } => write!(
                f,
                "mlockall failed (errno {errno}); pages may fault during steps"
            ),
        }
    }
}

fn last_errno() -> i32 {
    std::io::Error::last_os_error()
        .raw_os_error()
        .unwrap_or(libc::EINVAL)
}

/// Puts the calling thread under `SCHED_FIFO` at `priority` (1-99 on Linux).
pub fn set_fifo_priority(priority: i32) -> Result<(), RealtimeWarning> {
    // SAFETY: plain queries of constants for a valid policy.
    let (min, max) = unsafe {
        (
            libc::sched_get_priority_min(libc::SCHED_FIFO),
            libc::sched_get_priority_max(libc::SCHED_FIFO),
        )
    };
    if !(min..=max).contains(&priority) {
        return Err(RealtimeWarning::PriorityOutOfRange {
            requested: priority,
            min,
            max,
        });
    }
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` is a valid sched_param; pthread_self() is the calling thread.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Ok(())
    } else {
        // pthread_setschedparam returns the error number instead of setting errno.
        Err(RealtimeWarning::SchedFifoDenied {
            priority,
            errno: rc,
        })
    }
}

/// Locks the process's current and future pages in RAM, so steps never wait for a page fault.
pub fn lock_memory() -> Result<(), RealtimeWarning> {
    // SAFETY: mlockall takes flags only and has no memory-safety preconditions.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 {
        Ok(())
    } else {
        Err(RealtimeWarning::MemoryLockDenied {
            errno: last_errno(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_priority_outside_the_fifo_range_is_refused_without_a_syscall() {
        let warning = set_fifo_priority(1000).unwrap_err();
        assert!(matches!(
            warning,
            RealtimeWarning::PriorityOutOfRange {
                requested: 1000,
                ..
            }
        ));
        assert!(warning.to_string().contains("normal scheduling"));
    }

    #[test]
    fn fifo_on_a_thread_is_granted_or_explained() {
        let result = std::thread::spawn(|| set_fifo_priority(1)).join().unwrap();
        match result {
            Ok(()) => {}
            Err(RealtimeWarning::SchedFifoDenied { errno, .. }) => {
                assert_eq!(errno, libc::EPERM);
            }
            Err(other) => panic!("unexpected warning: {other}"),
        }
    }

    #[test]
    fn a_permission_refusal_says_how_to_raise_the_limits() {
        let fifo = RealtimeWarning::SchedFifoDenied {
            priority: 80,
            errno: libc::EPERM,
        };
        assert!(fifo.to_string().contains("rtprio"));
        assert!(fifo.to_string().contains("ulimit -r 80"));
        let mlock = RealtimeWarning::MemoryLockDenied {
            errno: libc::ENOMEM,
        };
        assert!(mlock.to_string().contains("memlock"));
        let other = RealtimeWarning::MemoryLockDenied {
            errno: libc::EAGAIN,
        };
        assert!(!other.to_string().contains("memlock"));
    }
}
