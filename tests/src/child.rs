//! Child processes of the tests: [`Running`], a spawned process whose stdout lines arrive on a
//! channel and whose stderr is kept, with bounded waits and signals (and
//! [`Running::interrupt`], Ctrl-C and what it said), and [`Finished`], one that exited
//! ([`Finished::assert_exited_zero`]).

use std::io::{BufRead, BufReader, Read};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc::{self, Receiver};
use std::thread::JoinHandle;

use rt_controller::clock::{Clock, MonotonicClock};

/// How often the waits look again (ns).
const POLL_NS: u64 = 2_000_000;

/// A running child process.
#[derive(Debug)]
pub struct Running {
    child: Child,
    lines: Receiver<String>,
    stdout: Vec<String>,
    stdout_reader: Option<JoinHandle<()>>,
    stderr: Option<JoinHandle<String>>,
}

/// A child that has exited.
#[derive(Debug)]
pub struct Finished {
    /// Its exit status.
    pub status: ExitStatus,
    /// Every stdout line.
    pub stdout: Vec<String>,
    /// Everything it wrote to stderr.
    pub stderr: String,
}

impl Finished {
    /// Asserts that the child, called `name` in the message, exited with status 0; the
    /// message holds its status and stderr.
    pub fn assert_exited_zero(&self, name: &str) {
        assert!(
            self.status.success(),
            "the {name} exited with {}; stderr:\n{}",
            self.status,
            self.stderr
        );
    }
}

impl Running {
    /// Spawns `command` with stdout and stderr piped.
    pub fn spawn(command: &mut Command) -> Self {
        let mut child = command
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawning the child");
        let stdout = child.stdout.take().expect("piped stdout");
        let (tx, lines) = mpsc::channel();
        let stdout_reader = std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let mut stderr = child.stderr.take().expect("piped stderr");
        let stderr = std::thread::spawn(move || {
            let mut text = String::new();
            let _ = stderr.read_to_string(&mut text);
            text
        });
        Self {
            child,
            lines,
            stdout: Vec::new(),
            stdout_reader: Some(stdout_reader),
            stderr: Some(stderr),
        }
    }

    /// The child's process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Waits up to `timeout_ns` for a stdout line that satisfies `pred`; every line read is
    /// kept for [`Finished::stdout`].
    pub fn wait_for_line(
        &mut self,
        timeout_ns: u64,
        pred: impl Fn(&str) -> bool,
    ) -> Option<String> {
        let mut clock = MonotonicClock;
        let give_up_ns = clock.now_ns() + timeout_ns;
        while clock.now_ns() < give_up_ns {
            while let Ok(line) = self.lines.try_recv() {
                self.stdout.push(line.clone());
                if pred(&line) {
                    return Some(line);
                }
            }
            let now_ns = clock.now_ns();
            clock.sleep_until_ns(now_ns + POLL_NS);
        }
        None
    }

    /// Sends `signal` (e.g. `libc::SIGINT`).
    pub fn signal(&self, signal: i32) {
        let pid = libc::pid_t::try_from(self.child.id()).expect("a pid");
        // SAFETY: kill only sends a signal to our own child process.
        let rc = unsafe { libc::kill(pid, signal) };
        assert_eq!(rc, 0, "kill({pid}, {signal})");
    }

    /// The exit status, if the child has exited.
    pub fn try_status(&mut self) -> Option<ExitStatus> {
        self.child.try_wait().expect("waiting for the child")
    }

    /// Ctrl-C to the child if it still runs, as a terminal sends it; waits up to `timeout_ns`
    /// for it to exit, as [`Running::finish`] does. Returns its status, its stdout lines but
    /// the per-episode ones, and its stderr, as one text: for failure messages, and for the
    /// tests that look for a summary line in it.
    pub fn interrupt(mut self, timeout_ns: u64) -> String {
        if self.try_status().is_none() {
            self.signal(libc::SIGINT);
        }
        let finished = self.finish(timeout_ns);
        let notes: Vec<&String> = finished
            .stdout
            .iter()
            .filter(|l| !l.starts_with("episode "))
            .collect();
        format!(
            "{}; notes {notes:?}; stderr:\n{}",
            finished.status, finished.stderr
        )
    }

    /// Waits up to `timeout_ns` for the child to exit; kills it and panics (with its stderr)
    /// if it does not.
    pub fn finish(mut self, timeout_ns: u64) -> Finished {
        let mut clock = MonotonicClock;
        let give_up_ns = clock.now_ns() + timeout_ns;
        let status = loop {
            if let Some(status) = self.try_status() {
                break Some(status);
            }
            if clock.now_ns() >= give_up_ns {
                break None;
            }
            let now_ns = clock.now_ns();
            clock.sleep_until_ns(now_ns + POLL_NS);
        };
        let timed_out = status.is_none();
        if timed_out {
            let _ = self.child.kill();
        }
        let status = self.child.wait().expect("waiting for the child");
        let stderr = self
            .stderr
            .take()
            .and_then(|t| t.join().ok())
            .unwrap_or_default();
        if let Some(reader) = self.stdout_reader.take() {
            let _ = reader.join();
        }
        let mut stdout = std::mem::take(&mut self.stdout);
        stdout.extend(self.lines.try_iter());
        assert!(
            !timed_out,
            "the child did not exit in time; stderr:\n{stderr}"
        );
        Finished {
            status,
            stdout,
            stderr,
        }
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}
