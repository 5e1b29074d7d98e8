//! The real Ability Hand over its UART: [`SerialHand`], its [`SerialHandSettings`], the
//! [`LinkStats`] counters and the [`HandPort`] it talks through.
//!
//! # Exchange
//!
//! Every call that needs the hand is one *exchange*: discard whatever bytes are waiting (late
//! replies, line noise; counted as stale), write one stuffed frame with a single `write`, then
//! read until one valid variant-3 reply arrives or the read timeout passes. Bad checksums,
//! malformed frames and fragments met on the way are counted and skipped; they never reach the
//! state. Buffers are fixed arrays, so an exchange does not allocate.
//!
//! | Call | Frame sent | Phase afterwards |
//! |---|---|---|
//! | `connect` | read-only probe `0xA2` (UNCONFIRMED on firmware before the "Q1" release) | connected |
//! | `read_state`, connected | read-only probe | connected |
//! | `activate` | position command holding the measured index angle | active (API mode) |
//! | `read_state`, active | position command repeating the last target | active |
//! | `command` | position command with the new target | active |
//! | `keep_alive` | repeats the last target if no frame went out for a keep-alive period | active |
//! | `deactivate` | position commands to the rest angle until there, then `0x7C` | connected |
//!
//! The five idle fingers always receive the configured idle pose.
//!
//! # Watchdog and link loss
//!
//! The hand leaves API mode 300 ms after its last valid frame. Any `read_state`, `command` or
//! `keep_alive` sends a frame, so a loop that calls one of them at least every
//! `keep_alive_period_ms` keeps the hand in API mode; phases of the loop that do not command
//! the finger call [`SerialHand::keep_alive`] (or `read_state`).
//! One missing reply is [`HandError::Timeout`]. `max_consecutive_timeouts` in a row, end of file
//! or an I/O error is [`HandError::LinkLost`]: the hand stays lost (every call but `connect` and
//! `deactivate` returns `LinkLost`) until `connect` succeeds again.
//!
//! A reply later than the read timeout is normally found waiting before the next frame and
//! discarded. If it arrives while the next exchange waits, it is taken as that exchange's reply:
//! replies carry no sequence number. It is still a real measurement, one exchange old, and the
//! extra reply behind it is discarded at the following exchange.

use std::io::{self, Read, Write};
use std::time::Duration;

use serde::{Deserialize, Serialize};
use shared::config::{SAFE_ANGLE_MAX_RAD, SAFE_ANGLE_MIN_RAD};
use thiserror::Error;

use super::protocol::{
    self, Discard, EXIT_API_HEADER, FrameError, MAX_STUFFED_COMMAND_LEN, POSITION_V3_HEADER,
    PositionCommand, READ_ONLY_V3_HEADER, ReplyV3, UnstuffEvent, Unstuffer,
};
use super::{FingerState, Hand, HandError, HandStatus};
use crate::clock::Clock;

/// The byte stream to the hand: a UART in production, a pipe in tests.
pub trait HandPort: Read + Write {
    /// Sets how long the next `read` may wait for a first byte.
    fn set_read_timeout(&mut self, timeout: Duration) -> io::Result<()>;
    /// Bytes received and not yet read.
    fn bytes_waiting(&mut self) -> io::Result<usize>;
}

impl HandPort for serialport::TTYPort {
    fn set_read_timeout(&mut self, timeout: Duration) -> io::Result<()> {
        serialport::SerialPort::set_timeout(self, timeout).map_err(io::Error::from)
    }

    fn bytes_waiting(&mut self) -> io::Result<usize> {
        serialport::SerialPort::bytes_to_read(self)
            .map(|n| n as usize)
            .map_err(io::Error::from)
    }
}

/// How to reach and drive the hand.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SerialHandSettings {
    /// Serial device, e.g. `/dev/ttyUSB0` or a udev alias such as `/dev/ability-hand`.
    pub port_path: String,
    /// Line rate (baud); 8N1, no flow control. 460800 is the hand's default and the only rate
    /// known to work on plain UART.
    pub baud: u32,
    /// The hand's slave address.
    pub address: u8,
    /// Longest wait for one reply (ms).
    pub read_timeout_ms: u64,
    /// Missing replies in a row that count as a lost link.
    pub max_consecutive_timeouts: u32,
    /// Longest gap between frames while active (ms); well inside the hand's 300 ms watchdog.
    pub keep_alive_period_ms: u64,
    /// Pose held by middle, ring, pinky, thumb flexor and thumb rotator (rad; the rotator
    /// flexes with negative values).
    pub idle_pose_rad: [f32; 5],
    /// Rotor-velocity counts per index-joint rad/s. The ICD gives 2596
    /// ([`protocol::ICD_VELOCITY_COUNTS_PER_RAD_S`]); the current wrappers imply about 2503
    /// ([`protocol::WRAPPER_VELOCITY_COUNTS_PER_RAD_S`]). UNCONFIRMED which is right.
    pub velocity_counts_per_rad_s: f32,
    /// Index targets are clamped to `[min, max]` before encoding (rad).
    pub target_range_rad: [f32; 2],
    /// Index angle `deactivate` returns to (rad).
    pub rest_angle_rad: f32,
    /// `deactivate` is done when the index is this close to rest (rad).
    pub rest_tolerance_rad: f32,
    /// Longest time `deactivate` waits for the finger to reach rest (ms).
    pub rest_timeout_ms: u64,
}

impl Default for SerialHandSettings {
    fn default() -> Self {
        let idle_rad = 15f32.to_radians();
        Self {
            port_path: "/dev/ttyUSB0".to_owned(),
            baud: 460_800,
            address: protocol::DEFAULT_ADDRESS,
            read_timeout_ms: 20,
            max_consecutive_timeouts: 5,
            keep_alive_period_ms: 50,
            idle_pose_rad: [idle_rad, idle_rad, idle_rad, idle_rad, -idle_rad],
            velocity_counts_per_rad_s: protocol::ICD_VELOCITY_COUNTS_PER_RAD_S,
            target_range_rad: [SAFE_ANGLE_MIN_RAD as f32, SAFE_ANGLE_MAX_RAD as f32],
            rest_angle_rad: SAFE_ANGLE_MIN_RAD as f32,
            rest_tolerance_rad: 0.02,
            rest_timeout_ms: 1_000,
        }
    }
}

/// The hand's API-mode watchdog (ms): the keep-alive period must stay below it.
pub const API_WATCHDOG_MS: u64 = 300;

/// A setting outside what the hand or the protocol allows.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SerialSettingsError {
    /// A field is out of its allowed range.
    #[error("serial hand setting `{field}` is invalid: {reason}")]
    Invalid {
        /// Field name.
        field: &'static str,
        /// What is allowed.
        reason: &'static str,
    },
}

impl SerialHandSettings {
    /// Checks every field; the hand is only built from valid settings.
    pub fn validate(&self) -> Result<(), SerialSettingsError> {
        let invalid = |field, reason| Err(SerialSettingsError::Invalid { field, reason });
        let [min_rad, max_rad] = self.target_range_rad;
        if self.port_path.is_empty() {
            return invalid("port_path", "must name a device");
        }
        if self.baud == 0 {
            return invalid("baud", "must be positive");
        }
        if self.address == 0 {
            return invalid("address", "0x00 is not a valid hand address");
        }
        if self.read_timeout_ms == 0 || self.read_timeout_ms >= API_WATCHDOG_MS {
            return invalid("read_timeout_ms", "must lie in 1..300");
        }
        if self.max_consecutive_timeouts == 0 {
            return invalid("max_consecutive_timeouts", "must be at least 1");
        }
        if self.keep_alive_period_ms == 0 || self.keep_alive_period_ms >= API_WATCHDOG_MS / 2 {
            return invalid("keep_alive_period_ms", "must lie in 1..150");
        }
        if !self.idle_pose_rad.iter().all(|a| a.is_finite()) {
            return invalid("idle_pose_rad", "must be finite");
        }
        if !(self.velocity_counts_per_rad_s.is_finite() && self.velocity_counts_per_rad_s > 0.0) {
            return invalid("velocity_counts_per_rad_s", "must be finite and positive");
        }
        if !(min_rad.is_finite() && max_rad.is_finite() && min_rad < max_rad) {
            return invalid("target_range_rad", "must be finite with min < max");
        }
        if !(self.rest_angle_rad >= min_rad && self.rest_angle_rad <= max_rad) {
            return invalid("rest_angle_rad", "must lie inside target_range_rad");
        }
        if !(self.rest_tolerance_rad.is_finite() && self.rest_tolerance_rad > 0.0) {
            return invalid("rest_tolerance_rad", "must be finite and positive");
        }
        if self.rest_timeout_ms == 0 {
            return invalid("rest_timeout_ms", "must be positive");
        }
        Ok(())
    }
}

/// Counters of the link since construction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LinkStats {
    /// Frames sent that expected a reply.
    pub exchanges: u64,
    /// Valid replies accepted.
    pub replies: u64,
    /// Exchanges that ended without a valid reply.
    pub timeouts: u64,
    /// Received frames of a plausible length whose bytes do not sum to zero.
    pub bad_checksums: u64,
    /// Received frames of the wrong length for their header, unknown headers, other variants.
    pub malformed_frames: u64,
    /// Received bodies too short to be frames, too long for the buffer, or aborted by an escape.
    pub fragments: u64,
    /// Bytes that were waiting before a frame went out, or followed an accepted reply (late
    /// replies, noise); discarded unread.
    pub stale_bytes: u64,
    /// Non-finite targets refused (the last target was held instead).
    pub non_finite_targets: u64,
    /// Times the link was declared lost.
    pub link_losses: u64,
    /// Missing replies in a row right now.
    pub consecutive_timeouts: u32,
}

/// Where the hand is in its lifecycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Disconnected,
    Connected,
    Active,
    Lost,
}

/// A port failed to open or the settings are invalid.
#[derive(Debug, Error)]
pub enum SerialOpenError {
    /// The settings did not validate.
    #[error(transparent)]
    Settings(#[from] SerialSettingsError),
    /// The operating system refused the port.
    #[error("cannot open serial port {path} at {baud} baud")]
    Open {
        /// Device path.
        path: String,
        /// Requested baud.
        baud: u32,
        /// The cause.
        #[source]
        source: serialport::Error,
    },
}

/// Pause between position commands while `deactivate` waits for the finger to reach rest (ns).
const REST_POLL_PERIOD_NS: u64 = 10_000_000;
/// Receive chunk size: a stuffed variant-3 reply is 41 bytes when nothing needs escaping.
const RX_CHUNK_LEN: usize = 64;
/// Most reads spent discarding stale input before one frame goes out (bounds a flooded line).
const MAX_STALE_READS: usize = 8;

/// The Ability Hand's index finger over its serial API, generic over the byte stream `P` and
/// the clock `C` used to wait (read deadlines, the walk to rest in `deactivate`).
///
/// `C` must be the clock the caller takes `now_ns` from.
pub struct SerialHand<P: HandPort, C: Clock> {
    port: P,
    clock: C,
    settings: SerialHandSettings,
    phase: Phase,
    stats: LinkStats,
    state: FingerState,
    target_rad: f32,
    last_frame_ns: Option<u64>,
    unstuffer: Unstuffer,
    rx: [u8; RX_CHUNK_LEN],
}

impl<C: Clock> SerialHand<serialport::TTYPort, C> {
    /// Opens `settings.port_path` at `settings.baud` 8N1 without flow control.
    pub fn open(settings: SerialHandSettings, clock: C) -> Result<Self, SerialOpenError> {
        settings.validate()?;
        let port = serialport::new(&settings.port_path, settings.baud)
            .data_bits(serialport::DataBits::Eight)
            .parity(serialport::Parity::None)
            .stop_bits(serialport::StopBits::One)
            .flow_control(serialport::FlowControl::None)
            .timeout(Duration::from_millis(settings.read_timeout_ms))
            .open_native()
            .map_err(|source| SerialOpenError::Open {
                path: settings.port_path.clone(),
                baud: settings.baud,
                source,
            })?;
        Ok(Self::new(port, settings, clock)?)
    }
}

impl<P: HandPort, C: Clock> SerialHand<P, C> {
    /// A hand on an already open port; nothing is sent until `connect`.
    pub fn new(
        port: P,
        settings: SerialHandSettings,
        clock: C,
    ) -> Result<Self, SerialSettingsError> {
        settings.validate()?;
        let rest_angle_rad = settings.rest_angle_rad;
        Ok(Self {
            port,
            clock,
            settings,
            phase: Phase::Disconnected,
            stats: LinkStats::default(),
            state: FingerState::default(),
            target_rad: rest_angle_rad,
            last_frame_ns: None,
            unstuffer: Unstuffer::new(),
            rx: [0; RX_CHUNK_LEN],
        })
    }

    /// The settings the hand was built with.
    pub fn settings(&self) -> &SerialHandSettings {
        &self.settings
    }

    /// Link counters so far.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    /// The last measured state (no I/O).
    pub fn last_state(&self) -> FingerState {
        self.state
    }

    /// While active, repeats the last target when no frame went out for a keep-alive period;
    /// returns whether a frame was sent. Does nothing when not active.
    pub fn keep_alive(&mut self, now_ns: u64) -> Result<bool, HandError> {
        match self.phase {
            Phase::Disconnected => Err(HandError::NotConnected),
            Phase::Lost => Err(HandError::LinkLost),
            Phase::Connected => Ok(false),
            Phase::Active => {
                let period_ns = self.settings.keep_alive_period_ms.saturating_mul(1_000_000);
                let due = self
                    .last_frame_ns
                    .is_none_or(|t| now_ns.saturating_sub(t) >= period_ns);
                if due {
                    self.exchange_position(now_ns, self.target_rad)?;
                }
                Ok(due)
            }
        }
    }

    fn clamp_target(&self, target_rad: f32) -> f32 {
        let [min_rad, max_rad] = self.settings.target_range_rad;
        target_rad.clamp(min_rad, max_rad)
    }

    fn position_frame(&self, target_rad: f32) -> [u8; protocol::COMMAND_LEN] {
        let [middle, ring, pinky, thumb_flexor, thumb_rotator] =
            self.settings.idle_pose_rad.map(protocol::angle_to_counts);
        let index = protocol::angle_to_counts(target_rad);
        PositionCommand {
            address: self.settings.address,
            header: POSITION_V3_HEADER,
            targets_counts: [index, middle, ring, pinky, thumb_flexor, thumb_rotator],
        }
        .encode()
    }

    fn exchange_position(
        &mut self,
        now_ns: u64,
        target_rad: f32,
    ) -> Result<FingerState, HandError> {
        let frame = self.position_frame(target_rad);
        self.exchange(now_ns, &frame)
    }

    fn exchange_probe(&mut self, now_ns: u64) -> Result<FingerState, HandError> {
        let frame = protocol::encode_short_command(self.settings.address, READ_ONLY_V3_HEADER);
        self.exchange(now_ns, &frame)
    }

    /// Sends `body` and waits for one valid reply.
    fn exchange(&mut self, now_ns: u64, body: &[u8]) -> Result<FingerState, HandError> {
        self.discard_stale()?;
        self.send(now_ns, body)?;
        self.stats.exchanges += 1;
        match self.receive_reply() {
            Ok(reply) => {
                self.stats.replies += 1;
                self.stats.consecutive_timeouts = 0;
                self.state = self.state_from(now_ns, &reply);
                Ok(self.state)
            }
            Err(HandError::Timeout) => {
                self.stats.timeouts += 1;
                self.stats.consecutive_timeouts = self.stats.consecutive_timeouts.saturating_add(1);
                if self.stats.consecutive_timeouts >= self.settings.max_consecutive_timeouts {
                    Err(self.lose_link())
                } else {
                    Err(HandError::Timeout)
                }
            }
            Err(e) => Err(e),
        }
    }

    fn send(&mut self, now_ns: u64, body: &[u8]) -> Result<(), HandError> {
        let mut tx = [0u8; MAX_STUFFED_COMMAND_LEN];
        let len = protocol::stuff(body, &mut tx).map_err(|_| HandError::Protocol)?;
        let frame = tx.get(..len).ok_or(HandError::Protocol)?;
        // One write per frame: the hand may frame on idle gaps as well as on flags.
        if self
            .port
            .write_all(frame)
            .and_then(|()| self.port.flush())
            .is_err()
        {
            return Err(self.lose_link());
        }
        self.last_frame_ns = Some(now_ns);
        Ok(())
    }

    fn discard_stale(&mut self) -> Result<(), HandError> {
        for _ in 0..MAX_STALE_READS {
            let waiting = match self.port.bytes_waiting() {
                Ok(n) => n,
                Err(_) => return Err(self.lose_link()),
            };
            if waiting == 0 {
                break;
            }
            let want = waiting.min(RX_CHUNK_LEN);
            let Some(chunk) = self.rx.get_mut(..want) else {
                break;
            };
            match self.port.read(chunk) {
                Ok(0) => return Err(self.lose_link()),
                Ok(n) => self.stats.stale_bytes += n as u64,
                Err(e) if is_transient(&e) => break,
                Err(_) => return Err(self.lose_link()),
            }
        }
        self.unstuffer.reset();
        Ok(())
    }

    /// Reads until a valid variant-3 reply or the read deadline.
    fn receive_reply(&mut self) -> Result<ReplyV3, HandError> {
        let timeout_ns = self.settings.read_timeout_ms.saturating_mul(1_000_000);
        let deadline_ns = self.clock.now_ns().saturating_add(timeout_ns);
        loop {
            let remaining_ns = deadline_ns.saturating_sub(self.clock.now_ns());
            if remaining_ns == 0 {
                return Err(HandError::Timeout);
            }
            if self
                .port
                .set_read_timeout(Duration::from_nanos(remaining_ns))
                .is_err()
            {
                return Err(self.lose_link());
            }
            let n = match self.port.read(&mut self.rx) {
                Ok(0) => return Err(self.lose_link()),
                Ok(n) => n,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) if is_transient(&e) => return Err(HandError::Timeout),
                Err(_) => return Err(self.lose_link()),
            };
            let mut accepted = None;
            let mut after_reply = 0u64;
            for &byte in self.rx.get(..n).unwrap_or(&[]) {
                if accepted.is_some() {
                    after_reply += 1;
                    continue;
                }
                match self.unstuffer.push(byte) {
                    UnstuffEvent::Pending => {}
                    UnstuffEvent::Discarded(Discard::Fragment)
                    | UnstuffEvent::Discarded(Discard::Overflow)
                    | UnstuffEvent::Discarded(Discard::DanglingEscape) => {
                        self.stats.fragments += 1;
                    }
                    UnstuffEvent::Frame => match ReplyV3::decode(self.unstuffer.frame()) {
                        Ok(reply) => accepted = Some(reply),
                        Err(FrameError::Checksum) => self.stats.bad_checksums += 1,
                        Err(_) => self.stats.malformed_frames += 1,
                    },
                }
            }
            if let Some(reply) = accepted {
                // One reply per command: anything after it belongs to no request.
                self.stats.stale_bytes += after_reply;
                return Ok(reply);
            }
        }
    }

    fn state_from(&self, now_ns: u64, reply: &ReplyV3) -> FingerState {
        let [position, ..] = reply.positions_counts;
        let [current, ..] = reply.currents_counts;
        let [velocity, ..] = reply.rotor_velocities_counts;
        // The index's status bit means "limiting" without telling stall from temperature.
        let limiting = reply.status & 1 != 0;
        FingerState {
            t_ns: now_ns,
            angle_rad: protocol::counts_to_angle(position),
            velocity_rad_s: protocol::counts_to_velocity(
                velocity,
                self.settings.velocity_counts_per_rad_s,
            ),
            current_a: protocol::counts_to_amps(current),
            status: HandStatus(if limiting { HandStatus::LIMITING } else { 0 }),
        }
    }

    fn lose_link(&mut self) -> HandError {
        if self.phase != Phase::Lost {
            self.stats.link_losses += 1;
        }
        self.phase = Phase::Lost;
        HandError::LinkLost
    }

    /// Walks the finger to rest, then leaves API mode (whatever the walk's outcome).
    fn return_to_rest(&mut self) -> Result<(), HandError> {
        let rest_rad = self.settings.rest_angle_rad;
        let start_ns = self.clock.now_ns();
        let deadline_ns =
            start_ns.saturating_add(self.settings.rest_timeout_ms.saturating_mul(1_000_000));
        let mut outcome = Err(HandError::Timeout);
        loop {
            let now_ns = self.clock.now_ns();
            match self.exchange_position(now_ns, rest_rad) {
                Ok(state)
                    if (state.angle_rad - rest_rad).abs() <= self.settings.rest_tolerance_rad =>
                {
                    outcome = Ok(());
                    break;
                }
                Err(HandError::LinkLost) => {
                    outcome = Err(HandError::LinkLost);
                    break;
                }
                Ok(_) | Err(_) => {}
            }
            if now_ns >= deadline_ns {
                break;
            }
            self.clock
                .sleep_until_ns(now_ns.saturating_add(REST_POLL_PERIOD_NS));
        }
        self.target_rad = rest_rad;
        let exit = protocol::encode_short_command(self.settings.address, EXIT_API_HEADER);
        let now_ns = self.clock.now_ns();
        self.send(now_ns, &exit)?;
        outcome
    }
}

/// Errors that mean "nothing arrived in time" rather than "the link is broken".
fn is_transient(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
    )
}

impl<P: HandPort, C: Clock> Hand for SerialHand<P, C> {
    /// Probes the hand with a read-only frame; idempotent while connected or active.
    fn connect(&mut self, now_ns: u64) -> Result<(), HandError> {
        match self.phase {
            Phase::Connected | Phase::Active => Ok(()),
            Phase::Disconnected | Phase::Lost => {
                self.stats.consecutive_timeouts = 0;
                let state = self.exchange_probe(now_ns)?;
                self.target_rad = self.clamp_target(state.angle_rad);
                self.phase = Phase::Connected;
                Ok(())
            }
        }
    }

    /// Enters API mode holding the measured index angle (clamped to the target range).
    fn activate(&mut self, now_ns: u64) -> Result<(), HandError> {
        match self.phase {
            Phase::Disconnected => Err(HandError::NotConnected),
            Phase::Lost => Err(HandError::LinkLost),
            Phase::Active => Ok(()),
            Phase::Connected => {
                let hold_rad = self.clamp_target(self.state.angle_rad);
                self.exchange_position(now_ns, hold_rad)?;
                self.target_rad = hold_rad;
                self.phase = Phase::Active;
                Ok(())
            }
        }
    }

    /// One exchange: a read-only probe when connected, the last target again when active.
    fn read_state(&mut self, now_ns: u64) -> Result<FingerState, HandError> {
        match self.phase {
            Phase::Disconnected => Err(HandError::NotConnected),
            Phase::Lost => Err(HandError::LinkLost),
            Phase::Connected => self.exchange_probe(now_ns),
            Phase::Active => self.exchange_position(now_ns, self.target_rad),
        }
    }

    /// One exchange with the new target, clamped to `target_range_rad`; a non-finite target
    /// holds the last one and is counted.
    fn command(&mut self, now_ns: u64, target_rad: f32) -> Result<(), HandError> {
        match self.phase {
            Phase::Disconnected => Err(HandError::NotConnected),
            Phase::Connected => Err(HandError::NotActive),
            Phase::Lost => Err(HandError::LinkLost),
            Phase::Active => {
                if target_rad.is_finite() {
                    self.target_rad = self.clamp_target(target_rad);
                } else {
                    self.stats.non_finite_targets += 1;
                }
                self.exchange_position(now_ns, self.target_rad).map(|_| ())
            }
        }
    }

    /// Walks the finger to rest and leaves API mode; a no-op when connected but not active.
    /// Also tried after a lost link. Returns `Timeout` when rest was not reached in time.
    fn deactivate(&mut self, _now_ns: u64) -> Result<(), HandError> {
        match self.phase {
            Phase::Disconnected => Err(HandError::NotConnected),
            Phase::Connected => Ok(()),
            Phase::Active | Phase::Lost => {
                let outcome = self.return_to_rest();
                if self.phase == Phase::Active {
                    self.phase = Phase::Connected;
                }
                if self.phase == Phase::Lost && outcome.is_ok() {
                    self.phase = Phase::Connected;
                }
                outcome
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::SimClock;
    use crate::hand::protocol::{HostFrame, decode_host_frame};
    use std::collections::VecDeque;

    /// What the fake hand does with the next frame it receives.
    type Responder = Box<dyn FnMut(&HostFrame) -> Vec<u8>>;

    /// An in-memory port: every write is decoded as a host frame and answered by `responder`.
    struct FakePort {
        responder: Responder,
        inbox: VecDeque<u8>,
        sent: Vec<HostFrame>,
        unstuffer: Unstuffer,
        eof: bool,
        broken: bool,
    }

    impl FakePort {
        fn new(responder: Responder) -> Self {
            Self {
                responder,
                inbox: VecDeque::new(),
                sent: Vec::new(),
                unstuffer: Unstuffer::new(),
                eof: false,
                broken: false,
            }
        }
    }

    impl Read for FakePort {
        fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
            if self.inbox.is_empty() {
                if self.eof {
                    return Ok(0);
                }
                return Err(io::ErrorKind::TimedOut.into());
            }
            let n = buf.len().min(self.inbox.len());
            for slot in buf.iter_mut().take(n) {
                *slot = self.inbox.pop_front().unwrap();
            }
            Ok(n)
        }
    }

    impl Write for FakePort {
        fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
            if self.broken {
                return Err(io::ErrorKind::BrokenPipe.into());
            }
            for &b in buf {
                if self.unstuffer.push(b) == UnstuffEvent::Frame {
                    let frame = decode_host_frame(self.unstuffer.frame(), 0x50).unwrap();
                    self.sent.push(frame);
                    let reply = (self.responder)(&frame);
                    self.inbox.extend(reply);
                }
            }
            Ok(buf.len())
        }

        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    impl HandPort for FakePort {
        fn set_read_timeout(&mut self, _timeout: Duration) -> io::Result<()> {
            Ok(())
        }

        fn bytes_waiting(&mut self) -> io::Result<usize> {
            Ok(self.inbox.len())
        }
    }

    fn stuffed(body: &[u8]) -> Vec<u8> {
        let mut out = vec![0u8; 2 + 2 * body.len()];
        let n = protocol::stuff(body, &mut out).unwrap();
        out.truncate(n);
        out
    }

    fn reply_at(header: u8, index_counts: i16) -> ReplyV3 {
        ReplyV3 {
            header,
            positions_counts: [index_counts, 3277, 3277, 3277, 3277, -3277],
            currents_counts: [62, 0, 0, 0, 0, 0],
            rotor_velocities_counts: [2596, 0, 0, 0, 0, 0],
            status: 0,
        }
    }

    /// A perfect hand whose index is always exactly at the last position target.
    fn obedient_hand() -> Responder {
        let mut index_counts = protocol::angle_to_counts(0.3);
        Box::new(move |frame| match *frame {
            HostFrame::Position {
                header,
                targets_counts,
            } => {
                index_counts = targets_counts[0];
                stuffed(&reply_at(header, index_counts).encode())
            }
            HostFrame::ReadOnly { header } => stuffed(&reply_at(header, index_counts).encode()),
            HostFrame::ExitApi | HostFrame::Other { .. } => Vec::new(),
        })
    }

    /// A hand that answers each frame with the next scripted byte string, then goes quiet.
    fn scripted(script: Vec<Vec<u8>>) -> Responder {
        let mut script = VecDeque::from(script);
        Box::new(move |_| script.pop_front().unwrap_or_default())
    }

    fn good_reply(index_counts: i16) -> Vec<u8> {
        stuffed(&reply_at(0x12, index_counts).encode())
    }

    fn sut_with(responder: Responder) -> SerialHand<FakePort, SimClock> {
        SerialHand::new(
            FakePort::new(responder),
            SerialHandSettings::default(),
            SimClock::new(0),
        )
        .unwrap()
    }

    fn active_sut(mut script: Vec<Vec<u8>>) -> SerialHand<FakePort, SimClock> {
        script.insert(0, good_reply(3000));
        script.insert(0, good_reply(3000));
        let mut sut = sut_with(scripted(script));
        sut.connect(0).unwrap();
        sut.activate(0).unwrap();
        sut
    }

    #[test]
    fn default_settings_are_valid() {
        assert_eq!(SerialHandSettings::default().validate(), Ok(()));
    }

    #[test]
    fn settings_with_a_bad_field_are_rejected_naming_the_field() {
        type Breaker = Box<dyn Fn(&mut SerialHandSettings)>;
        let cases: Vec<(&str, Breaker)> = vec![
            ("port_path", Box::new(|s| s.port_path.clear())),
            ("baud", Box::new(|s| s.baud = 0)),
            ("address", Box::new(|s| s.address = 0)),
            ("read_timeout_ms", Box::new(|s| s.read_timeout_ms = 0)),
            ("read_timeout_ms", Box::new(|s| s.read_timeout_ms = 300)),
            (
                "max_consecutive_timeouts",
                Box::new(|s| s.max_consecutive_timeouts = 0),
            ),
            (
                "keep_alive_period_ms",
                Box::new(|s| s.keep_alive_period_ms = 200),
            ),
            ("idle_pose_rad", Box::new(|s| s.idle_pose_rad[2] = f32::NAN)),
            (
                "velocity_counts_per_rad_s",
                Box::new(|s| s.velocity_counts_per_rad_s = 0.0),
            ),
            (
                "target_range_rad",
                Box::new(|s| s.target_range_rad = [1.0, 0.5]),
            ),
            ("rest_angle_rad", Box::new(|s| s.rest_angle_rad = 1.5)),
            (
                "rest_tolerance_rad",
                Box::new(|s| s.rest_tolerance_rad = -1.0),
            ),
            ("rest_timeout_ms", Box::new(|s| s.rest_timeout_ms = 0)),
        ];
        for (field, break_it) in cases {
            let mut settings = SerialHandSettings::default();
            break_it(&mut settings);
            match settings.validate() {
                Err(SerialSettingsError::Invalid { field: f, .. }) => assert_eq!(f, field),
                Ok(()) => panic!("{field}: accepted"),
            }
        }
    }

    #[test]
    fn calls_before_connect_are_refused_without_sending() {
        let mut sut = sut_with(obedient_hand());
        assert_eq!(sut.read_state(0), Err(HandError::NotConnected));
        assert_eq!(sut.command(0, 0.5), Err(HandError::NotConnected));
        assert_eq!(sut.activate(0), Err(HandError::NotConnected));
        assert_eq!(sut.deactivate(0), Err(HandError::NotConnected));
        assert_eq!(sut.keep_alive(0), Err(HandError::NotConnected));
        assert!(sut.port.sent.is_empty());
    }

    #[test]
    fn connect_probes_read_only_and_commands_wait_for_activate() {
        let mut sut = sut_with(obedient_hand());
        sut.connect(5).unwrap();
        assert_eq!(sut.port.sent, vec![HostFrame::ReadOnly { header: 0xA2 }]);
        assert_eq!(sut.command(6, 0.5), Err(HandError::NotActive));
        let state = sut.read_state(7).unwrap();
        assert_eq!(state.t_ns, 7);
        assert!((state.angle_rad - 0.3).abs() < 1e-4);
        assert_eq!(sut.port.sent.len(), 2);
    }

    #[test]
    fn activate_holds_the_measured_angle_and_the_idle_pose() {
        let mut sut = sut_with(obedient_hand());
        sut.connect(0).unwrap();
        sut.activate(1).unwrap();
        let idle = protocol::angle_to_counts(15f32.to_radians());
        assert_eq!(
            sut.port.sent[1],
            HostFrame::Position {
                header: 0x12,
                targets_counts: [
                    protocol::angle_to_counts(0.3),
                    idle,
                    idle,
                    idle,
                    idle,
                    -idle
                ]
            }
        );
    }

    #[test]
    fn command_sends_the_target_and_reply_becomes_the_state() {
        let mut sut = sut_with(obedient_hand());
        sut.connect(0).unwrap();
        sut.activate(0).unwrap();
        sut.command(10, 0.5).unwrap();
        let state = sut.last_state();
        assert!((state.angle_rad - 0.5).abs() < 1e-4);
        assert!((state.velocity_rad_s - 1.0).abs() < 1e-6);
        assert!((state.current_a - 0.0999).abs() < 1e-4);
        assert_eq!(state.t_ns, 10);
        let stats = sut.stats();
        assert_eq!((stats.exchanges, stats.replies, stats.timeouts), (3, 3, 0));
    }

    #[test]
    fn targets_are_clamped_to_the_configured_range() {
        let mut sut = sut_with(obedient_hand());
        sut.connect(0).unwrap();
        sut.activate(0).unwrap();
        sut.command(0, 3.0).unwrap();
        assert!((sut.last_state().angle_rad - 1.047).abs() < 1e-4);
        sut.command(0, -1.0).unwrap();
        assert!((sut.last_state().angle_rad - 0.087).abs() < 1e-4);
    }

    #[test]
    fn non_finite_target_holds_the_last_one_and_is_counted() {
        let mut sut = sut_with(obedient_hand());
        sut.connect(0).unwrap();
        sut.activate(0).unwrap();
        sut.command(0, 0.6).unwrap();
        sut.command(0, f32::NAN).unwrap();
        sut.command(0, f32::INFINITY).unwrap();
        assert!((sut.last_state().angle_rad - 0.6).abs() < 1e-4);
        assert_eq!(sut.stats().non_finite_targets, 2);
    }

    #[test]
    fn velocity_scale_follows_the_settings_knob() {
        let settings = SerialHandSettings {
            velocity_counts_per_rad_s: protocol::WRAPPER_VELOCITY_COUNTS_PER_RAD_S,
            ..SerialHandSettings::default()
        };
        let mut sut =
            SerialHand::new(FakePort::new(obedient_hand()), settings, SimClock::new(0)).unwrap();
        sut.connect(0).unwrap();
        let expected = 2596.0 / protocol::WRAPPER_VELOCITY_COUNTS_PER_RAD_S;
        assert!((sut.last_state().velocity_rad_s - expected).abs() < 1e-6);
    }

    #[test]
    fn bad_checksum_is_counted_and_the_good_reply_after_it_is_used() {
        let mut corrupt = reply_at(0x12, 9999).encode();
        corrupt[5] ^= 0x10;
        let mut bytes = stuffed(&corrupt);
        bytes.extend(good_reply(5000));
        let mut sut = active_sut(vec![bytes]);
        sut.command(1, 0.4).unwrap();
        assert_eq!(sut.stats().bad_checksums, 1);
        assert!((sut.last_state().angle_rad - protocol::counts_to_angle(5000)).abs() < 1e-6);
    }

    #[test]
    fn truncated_reply_is_counted_malformed_and_times_out_without_changing_state() {
        let before = protocol::counts_to_angle(3000);
        let truncated = stuffed(&reply_at(0x12, 9999).encode()[..20]);
        let mut sut = active_sut(vec![truncated]);
        assert_eq!(sut.command(1, 0.4), Err(HandError::Timeout));
        let stats = sut.stats();
        assert_eq!((stats.malformed_frames, stats.timeouts), (1, 1));
        assert!((sut.last_state().angle_rad - before).abs() < 1e-6);
    }

    #[test]
    fn garbage_and_fragments_before_a_reply_are_counted_and_skipped() {
        let mut bytes = vec![0x00, 0x7E, 0x00, 0x7E, 0x55, 0x66, 0x77, 0x88];
        bytes.extend(good_reply(4000));
        let mut sut = active_sut(vec![bytes]);
        sut.command(1, 0.4).unwrap();
        let stats = sut.stats();
        // "00" before the first flag and "00" between flags are fragments; 55..88 is malformed.
        assert_eq!(stats.fragments, 2);
        assert_eq!(stats.malformed_frames, 1);
        assert!((sut.last_state().angle_rad - protocol::counts_to_angle(4000)).abs() < 1e-6);
    }

    #[test]
    fn a_second_reply_is_not_taken_for_the_next_command() {
        let mut two = good_reply(4000);
        two.extend(good_reply(4100));
        let mut sut = active_sut(vec![two, Vec::new()]);
        sut.command(1, 0.4).unwrap();
        assert_eq!(sut.command(2, 0.4), Err(HandError::Timeout));
        assert!((sut.last_state().angle_rad - protocol::counts_to_angle(4000)).abs() < 1e-6);
        assert_eq!(sut.stats().stale_bytes, 41);
    }

    #[test]
    fn consecutive_timeouts_become_link_lost_and_stay_lost() {
        let mut sut = active_sut(Vec::new());
        for _ in 0..4 {
            assert_eq!(sut.command(1, 0.4), Err(HandError::Timeout));
        }
        assert_eq!(sut.command(1, 0.4), Err(HandError::LinkLost));
        assert_eq!(sut.read_state(1), Err(HandError::LinkLost));
        assert_eq!(sut.keep_alive(1), Err(HandError::LinkLost));
        let stats = sut.stats();
        assert_eq!((stats.timeouts, stats.link_losses), (5, 1));
    }

    #[test]
    fn a_reply_resets_the_consecutive_timeout_count() {
        let mut sut = active_sut(vec![Vec::new(), Vec::new(), good_reply(3000), Vec::new()]);
        let _ = sut.command(1, 0.4);
        let _ = sut.command(1, 0.4);
        sut.command(1, 0.4).unwrap();
        assert_eq!(sut.stats().consecutive_timeouts, 0);
        assert_eq!(sut.command(1, 0.4), Err(HandError::Timeout));
        assert_eq!(sut.stats().consecutive_timeouts, 1);
    }

    #[test]
    fn end_of_file_is_link_lost() {
        let mut sut = active_sut(Vec::new());
        sut.port.eof = true;
        assert_eq!(sut.command(1, 0.4), Err(HandError::LinkLost));
        assert_eq!(sut.stats().link_losses, 1);
    }

    #[test]
    fn write_error_is_link_lost_and_connect_recovers() {
        let mut sut = sut_with(obedient_hand());
        sut.connect(0).unwrap();
        sut.activate(0).unwrap();
        sut.port.broken = true;
        assert_eq!(sut.command(1, 0.4), Err(HandError::LinkLost));
        sut.port.broken = false;
        sut.connect(2).unwrap();
        assert_eq!(sut.command(3, 0.4), Err(HandError::NotActive));
        sut.activate(4).unwrap();
        sut.command(5, 0.4).unwrap();
    }

    #[test]
    fn keep_alive_repeats_the_last_target_only_when_due() {
        let mut sut = sut_with(obedient_hand());
        sut.connect(0).unwrap();
        assert_eq!(sut.keep_alive(0), Ok(false));
        sut.activate(0).unwrap();
        sut.command(0, 0.5).unwrap();
        let sent = sut.port.sent.len();
        assert_eq!(sut.keep_alive(49_000_000), Ok(false));
        assert_eq!(sut.keep_alive(50_000_000), Ok(true));
        assert_eq!(sut.port.sent.len(), sent + 1);
        assert!(matches!(
            sut.port.sent[sent],
            HostFrame::Position {
                targets_counts: [6258, ..],
                ..
            }
        ));
    }

    #[test]
    fn deactivate_walks_to_rest_then_leaves_api_mode() {
        let mut sut = sut_with(obedient_hand());
        sut.connect(0).unwrap();
        sut.activate(0).unwrap();
        sut.command(0, 0.9).unwrap();
        sut.deactivate(1).unwrap();
        assert_eq!(sut.port.sent.last(), Some(&HostFrame::ExitApi));
        assert!((sut.last_state().angle_rad - 0.087).abs() < 1e-3);
        assert_eq!(sut.command(2, 0.5), Err(HandError::NotActive));
        assert_eq!(sut.deactivate(3), Ok(()));
    }

    #[test]
    fn deactivate_reports_timeout_when_rest_is_not_reached_but_still_exits() {
        // A hand that never moves: every reply reports 0.9 rad.
        let stuck = Box::new(|frame: &HostFrame| match *frame {
            HostFrame::Position { header, .. } | HostFrame::ReadOnly { header } => {
                stuffed(&reply_at(header, protocol::angle_to_counts(0.9)).encode())
            }
            HostFrame::ExitApi | HostFrame::Other { .. } => Vec::new(),
        });
        let mut sut = sut_with(stuck);
        sut.connect(0).unwrap();
        sut.activate(0).unwrap();
        assert_eq!(sut.deactivate(1), Err(HandError::Timeout));
        assert_eq!(sut.port.sent.last(), Some(&HostFrame::ExitApi));
        // 1 s of rest walk at 10 ms per command on the simulated clock.
        assert!(sut.port.sent.len() > 100);
    }

    #[test]
    fn status_bit_of_the_index_maps_to_limiting() {
        let mut reply = reply_at(0x12, 3000);
        reply.status = 0b10_0001;
        let mut sut = active_sut(vec![stuffed(&reply.encode())]);
        sut.command(0, 0.3).unwrap();
        assert_eq!(sut.last_state().status, HandStatus(HandStatus::LIMITING));
    }
}
