//! An Ability Hand firmware emulator on a pseudo-terminal: [`Emulator`] (a running emulator and
//! its controls), [`EmulatorConfig`], [`EmulatorStatus`], and the parts it is made of:
//! [`firmware`] (protocol state machine and watchdog), [`finger`] (joint dynamics), [`faults`]
//! (line faults) and [`wire`] (the hand's side of the serial protocol, written from the protocol
//! notes and sharing no code with the driver's `rt_controller::hand::protocol`).
//!
//! The emulator opens a pty pair; the controller opens the slave path like a real UART
//! (`SerialHand::open`). A thread reads the master, unstuffs, lets the firmware answer, applies
//! the fault plan and writes the reply. A pty transfers bytes instantly whatever the baud, so
//! the thread paces each reply itself: it goes out when the command's and the reply's bytes would
//! have crossed a real line at the configured baud, plus the firmware latency.
//!
//! The finger model here follows the simulator spec on its own; the simulator's shared finger
//! model can replace [`finger::FingerModel`] without changing anything else.

pub mod faults;
pub mod finger;
pub mod firmware;
pub mod wire;

use std::io::{self, Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use rt_controller::clock::{Clock, MonotonicClock};
use rt_controller::hand::serial::SerialHandSettings;
use serialport::{SerialPort, TTYPort};

use faults::{FaultInjector, FaultPlan, ReplyFate};
use finger::FingerParams;
use firmware::{Firmware, FirmwareStats};
use wire::{Command, Deframer, MOTORS, Reply};

/// How the emulated hand behaves.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorConfig {
    /// Line rate used to pace replies (baud, 8N1: 10 bits per byte).
    pub baud: u32,
    /// The hand's address.
    pub address: u8,
    /// Firmware processing time before a reply starts (ns).
    pub latency_ns: u64,
    /// Initial joint angles, index first (rad; the thumb rotator is negative).
    pub initial_pose_rad: [f32; MOTORS],
    /// Joint dynamics.
    pub finger: FingerParams,
    /// Faults from the start.
    pub faults: FaultPlan,
    /// Seed of the fault injector's random stream.
    pub seed: u64,
    /// Keep a log of accepted index targets and intact reply positions (tests).
    pub keep_log: bool,
}

impl Default for EmulatorConfig {
    fn default() -> Self {
        let idle = 15f32.to_radians();
        Self {
            baud: 460_800,
            address: wire::DEFAULT_ADDRESS,
            latency_ns: 100_000,
            initial_pose_rad: [0.2, idle, idle, idle, idle, -idle],
            finger: FingerParams::default(),
            faults: FaultPlan::default(),
            seed: 0,
            keep_log: true,
        }
    }
}

/// What the emulator has done so far.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EmulatorStatus {
    /// The firmware's counters.
    pub firmware: FirmwareStats,
    /// Replies put on the line (intact, flipped or truncated).
    pub replies_sent: u64,
    /// Replies dropped by the fault plan.
    pub replies_dropped: u64,
    /// Replies sent with a flipped bit.
    pub replies_flipped: u64,
    /// Replies sent cut short.
    pub replies_truncated: u64,
    /// Replies sent late.
    pub replies_delayed: u64,
    /// Noise bursts sent.
    pub noise_bursts: u64,
    /// True once the line was hung up.
    pub disconnected: bool,
    /// True while in API mode.
    pub api_mode: bool,
    /// Index angle (rad).
    pub index_angle_rad: f64,
    /// Index target (rad).
    pub index_target_rad: f64,
    /// Index targets of accepted position commands, oldest first (if logging).
    pub accepted_index_targets: Vec<i16>,
    /// Index positions of replies sent intact, oldest first (if logging).
    pub intact_index_positions: Vec<i16>,
}

/// Requests from the handle to the thread.
#[derive(Debug, Default)]
struct Requests {
    plan: Option<FaultPlan>,
    hang_up: bool,
}

#[derive(Debug, Default)]
struct Shared {
    status: Mutex<EmulatorStatus>,
    requests: Mutex<Requests>,
    stop: AtomicBool,
}

fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panicking emulator thread must not hide its last status from the test.
    mutex
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// A running emulator. Dropping it stops the thread and hangs up the line.
#[derive(Debug)]
pub struct Emulator {
    slave_path: String,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

/// How long one master read waits, which bounds how late a watchdog expiry or a stop is seen.
const POLL_TIMEOUT: Duration = Duration::from_millis(2);
/// Pause between the last reply and a planned hang-up (ns).
const HANG_UP_LINGER_NS: u64 = 50_000_000;

impl Emulator {
    /// Opens a pty pair and starts answering on it.
    pub fn spawn(config: EmulatorConfig) -> io::Result<Self> {
        let (mut master, slave) = TTYPort::pair().map_err(io::Error::from)?;
        master.set_timeout(POLL_TIMEOUT).map_err(io::Error::from)?;
        let slave_path = slave
            .name()
            .ok_or_else(|| io::Error::other("the pty slave has no path"))?;
        let shared = Arc::new(Shared::default());
        let worker = Worker::new(config, Arc::clone(&shared));
        let thread = std::thread::Builder::new()
            .name("hand-emulator".to_owned())
            .spawn(move || worker.run(master, slave))?;
        Ok(Self {
            slave_path,
            shared,
            thread: Some(thread),
        })
    }

    /// The device path the controller opens.
    pub fn slave_path(&self) -> &str {
        &self.slave_path
    }

    /// Serial-hand settings for this emulator: its slave path, and a 100 ms read timeout
    /// because a busy test machine can hold the emulator thread up for tens of milliseconds.
    pub fn hand_settings(&self) -> SerialHandSettings {
        SerialHandSettings {
            port_path: self.slave_path.clone(),
            read_timeout_ms: 100,
            ..SerialHandSettings::default()
        }
    }

    /// Replaces the fault plan; its reply count starts again at the next reply.
    pub fn set_faults(&self, plan: FaultPlan) {
        lock(&self.shared.requests).plan = Some(plan);
    }

    /// Empties the target and position logs.
    pub fn clear_log(&self) {
        let mut status = lock(&self.shared.status);
        status.accepted_index_targets.clear();
        status.intact_index_positions.clear();
    }

    /// Hangs up the line (the controller sees end of file or a broken pipe).
    pub fn hang_up(&self) {
        lock(&self.shared.requests).hang_up = true;
    }

    /// A snapshot of the emulator's status.
    pub fn status(&self) -> EmulatorStatus {
        lock(&self.shared.status).clone()
    }

    /// True while the emulator thread runs.
    pub fn is_running(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| !t.is_finished())
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// The thread's state.
struct Worker {
    config: EmulatorConfig,
    shared: Arc<Shared>,
    firmware: Firmware,
    injector: FaultInjector,
    deframer: Deframer,
    clock: MonotonicClock,
}

impl Worker {
    fn new(config: EmulatorConfig, shared: Arc<Shared>) -> Self {
        let clock = MonotonicClock;
        let firmware = Firmware::new(
            config.address,
            config.initial_pose_rad,
            config.finger,
            clock.now_ns(),
        );
        let injector = FaultInjector::new(config.faults, config.seed);
        Self {
            config,
            shared,
            firmware,
            injector,
            deframer: Deframer::new(),
            clock,
        }
    }

    fn wire_ns(&self, bytes: usize) -> u64 {
        (bytes as u64 * 10).saturating_mul(1_000_000_000) / u64::from(self.config.baud.max(1))
    }

    /// Serves the line until stopped or hung up; the slave is held open so the line stays up
    /// while the controller reopens it.
    fn run(mut self, mut master: TTYPort, slave: TTYPort) {
        let mut buf = [0u8; 256];
        while !self.shared.stop.load(Ordering::SeqCst) {
            if self.take_requests() {
                break;
            }
            let n = match master.read(&mut buf) {
                Ok(n) => n,
                Err(e) if e.kind() == io::ErrorKind::TimedOut => 0,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => 0,
                Err(_) => break,
            };
            let arrival_ns = self.clock.now_ns();
            // A plan set before the controller wrote this frame applies to its reply.
            let mut hang_up = self.take_requests();
            for &byte in &buf[..n] {
                let Some(body) = self.deframer.push(byte) else {
                    continue;
                };
                let body = body.to_vec();
                let command_done_ns = arrival_ns + self.wire_ns(wire::stuff(&body).len());
                if let Some(reply) = self.firmware.handle(arrival_ns, &body) {
                    if let Some(target) = accepted_index_target(&body, self.config.address) {
                        self.log(|s| s.accepted_index_targets.push(target));
                    }
                    hang_up |= self.send(&mut master, command_done_ns, &reply);
                }
            }
            self.firmware.tick(self.clock.now_ns());
            self.publish();
            if hang_up {
                // A hang-up flushes what the slave has not read yet: let the last reply land.
                let now_ns = self.clock.now_ns();
                self.clock.sleep_until_ns(now_ns + HANG_UP_LINGER_NS);
                break;
            }
        }
        lock(&self.shared.status).disconnected = true;
        drop(master);
        drop(slave);
    }

    /// Applies pending requests; true when the line is to be hung up.
    fn take_requests(&mut self) -> bool {
        let mut requests = lock(&self.shared.requests);
        if let Some(plan) = requests.plan.take() {
            self.injector.set_plan(plan);
        }
        requests.hang_up
    }

    fn log(&self, record: impl FnOnce(&mut EmulatorStatus)) {
        if self.config.keep_log {
            record(&mut lock(&self.shared.status));
        }
    }

    /// Paces and writes one reply; true when the plan says to hang up after it.
    fn send(&mut self, master: &mut TTYPort, command_done_ns: u64, reply: &Reply) -> bool {
        let out = self.injector.shape(reply);
        {
            let mut status = lock(&self.shared.status);
            match out.fate {
                ReplyFate::Dropped => status.replies_dropped += 1,
                ReplyFate::Flipped => status.replies_flipped += 1,
                ReplyFate::Truncated => status.replies_truncated += 1,
                ReplyFate::Intact => {}
            }
            if out.noisy {
                status.noise_bursts += 1;
            }
            if out.extra_delay_ns > 0 {
                status.replies_delayed += 1;
            }
        }
        if out.fate == ReplyFate::Dropped && !out.noisy {
            return out.hang_up;
        }
        let due_ns = command_done_ns
            .saturating_add(self.config.latency_ns)
            .saturating_add(self.wire_ns(out.bytes.len()))
            .saturating_add(out.extra_delay_ns);
        self.clock.sleep_until_ns(due_ns);
        if master.write_all(&out.bytes).is_err() {
            return true;
        }
        if out.fate != ReplyFate::Dropped {
            lock(&self.shared.status).replies_sent += 1;
        }
        if out.fate == ReplyFate::Intact {
            let [index, ..] = reply.positions_counts;
            self.log(|s| s.intact_index_positions.push(index));
        }
        out.hang_up
    }

    fn publish(&self) {
        let mut status = lock(&self.shared.status);
        status.firmware = self.firmware.stats();
        status.api_mode = self.firmware.api_mode();
        status.index_angle_rad = self.firmware.index_angle_rad();
        status.index_target_rad = self.firmware.index_target_rad();
    }
}

/// The index target of a valid position command, for the log.
fn accepted_index_target(body: &[u8], address: u8) -> Option<i16> {
    match wire::decode_command(body, address) {
        Ok(Command::Position {
            targets_counts: [index, ..],
            ..
        }) => Some(index),
        _ => None,
    }
}
