//! Orderly stop on Ctrl-C and SIGTERM: [`StopFlag`] and [`install_signal_handler`].
//!
//! The handler only sets the flag. The loop checks it between steps, finishes the step in
//! progress, walks the finger to rest, deactivates the hand, flushes what it has to publish
//! and exits with status 0. SIGINT, SIGTERM and SIGHUP are caught (ctrlc's `termination`
//! feature). iceoryx2 nodes are created with signal handling disabled so that ctrlc owns
//! these signals.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use thiserror::Error;

/// The signal handler could not be installed.
#[derive(Debug, Error)]
pub enum ShutdownError {
    /// A handler is already installed in this process (it can be installed once).
    #[error("a termination signal handler is already installed")]
    AlreadyInstalled,
    /// The operating system refused to install the handler.
    #[error("could not install the termination signal handler")]
    System(#[source] ctrlc::Error),
}

/// A stop request shared between the signal handler and the loop; clones share the request.
#[derive(Debug, Clone, Default)]
pub struct StopFlag(Arc<AtomicBool>);

impl StopFlag {
    /// A flag with no stop requested.
    pub fn new() -> Self {
        Self::default()
    }

    /// Requests a stop (what the signal handler does; usable by tests and commands too).
    pub fn request_stop(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    /// True once a stop was requested.
    pub fn is_stop_requested(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}

/// Makes SIGINT, SIGTERM and SIGHUP set `flag`. Installable once per process; a second call
/// returns [`ShutdownError::AlreadyInstalled`].
pub fn install_signal_handler(flag: &StopFlag) -> Result<(), ShutdownError> {
    let flag = flag.clone();
    ctrlc::set_handler(move || flag.request_stop()).map_err(|e| match e {
        ctrlc::Error::MultipleHandlers => ShutdownError::AlreadyInstalled,
        other => ShutdownError::System(other),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::{Clock, MonotonicClock};
    use std::io::{BufRead, BufReader};
    use std::process::{Command, Stdio};

    const CHILD_ENV: &str = "SOUNDTAP_SIGNAL_CHILD";

    #[test]
    fn clones_share_the_stop_request() {
        let sut = StopFlag::new();
        let handler_side = sut.clone();
        assert!(!sut.is_stop_requested());
        handler_side.request_stop();
        assert!(sut.is_stop_requested());
    }

    /// Runs in a child process: installs the handler, checks that a second install fails,
    /// says READY and exits 0 once the flag is set (3 if it never is, 4 if installing twice
    /// succeeded).
    #[test]
    #[ignore = "child process of the signal tests"]
    fn signal_child() {
        if std::env::var_os(CHILD_ENV).is_none() {
            return;
        }
        let flag = StopFlag::new();
        install_signal_handler(&flag).unwrap();
        if !matches!(
            install_signal_handler(&flag),
            Err(ShutdownError::AlreadyInstalled)
        ) {
            std::process::exit(4);
        }
        println!("READY");
        let mut clock = MonotonicClock;
        let give_up_ns = clock.now_ns() + 20_000_000_000;
        while !flag.is_stop_requested() && clock.now_ns() < give_up_ns {
            let now = clock.now_ns();
            clock.sleep_until_ns(now + 1_000_000);
        }
        std::process::exit(if flag.is_stop_requested() { 0 } else { 3 });
    }

    fn child_exit_code_after(signal: libc::c_int) -> Option<i32> {
        let exe = std::env::current_exe().unwrap();
        let mut child = Command::new(exe)
            .args([
                "--ignored",
                "--exact",
                "shutdown::tests::signal_child",
                "--nocapture",
            ])
            .env(CHILD_ENV, "1")
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let stdout = child.stdout.take().unwrap();
        let ready = BufReader::new(stdout)
            .lines()
            .map_while(Result::ok)
            .any(|line| line.contains("READY"));
        assert!(ready, "the child never got ready");
        let pid = libc::pid_t::try_from(child.id()).unwrap();
        // SAFETY: `pid` is our own live child; kill has no memory effects.
        assert_eq!(unsafe { libc::kill(pid, signal) }, 0);
        child.wait().unwrap().code()
    }

    #[test]
    fn sigint_sets_the_stop_flag_and_a_second_install_is_refused() {
        assert_eq!(child_exit_code_after(libc::SIGINT), Some(0));
    }

    #[test]
    fn sigterm_sets_the_stop_flag() {
        assert_eq!(child_exit_code_after(libc::SIGTERM), Some(0));
    }
}
