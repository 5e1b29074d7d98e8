//! The PSYONIC Ability Hand's serial ("Extended Mode API") protocol: a pure codec, no I/O.
//!
//! Principal types: [`PositionCommand`] (host → hand, 15 bytes), [`ReplyV3`] (hand → host,
//! variant 3, 39 bytes), [`HostFrame`] (what a hand makes of a host frame), [`Unstuffer`] (the
//! receive state machine) and [`FrameError`]. Everything works on fixed arrays: nothing here
//! allocates, so the real-time exchange can use it directly.
//!
//! # Framing (both directions)
//!
//! | Step | Rule |
//! |---|---|
//! | checksum | last byte = `-(sum of the other bytes) mod 256`, so a good frame sums to 0 |
//! | stuffing | `7E` + body + `7E`; inside the body `7E` → `7D 5E`, `7D` → `7D 5D` |
//! | receive | every `7E` ends a frame; `7D` XORs the next byte with `20`; bodies of 2 bytes or fewer are fragments |
//!
//! # Frames used
//!
//! | Frame | Bytes (unstuffed) |
//! |---|---|
//! | position command | `addr`, header `0x1V`, six int16 LE targets (index, middle, ring, pinky, thumb flexor, thumb rotator), checksum |
//! | read-only probe | `addr`, `0xA2`, checksum (a variant-3 reply without taking control) |
//! | leave API mode | `addr`, `0x7C`, checksum (no reply) |
//! | reply, variant 3 | header, six (position, current) int16 pairs, six rotor velocities, status, checksum |
//!
//! The reply variant is the low nibble of the header (0, 1, 2 = variants 1, 2, 3); replies carry
//! no address byte. Variants 1 and 2 (72 bytes, with touch data) are recognised by length but not
//! decoded: the driver only asks for variant 3.
//!
//! # Units
//!
//! | Quantity | Wire scale |
//! |---|---|
//! | position | `counts = degrees × 32767 / 150` ≈ `rad × 12516.07`; rounded to nearest here (the reference encoders truncate) |
//! | rotor velocity | `counts = rotor rad/s × 4`; the index joint turns 649 times slower, so `joint rad/s = counts / 2596` (ICD) |
//! | current | `counts = amps × 620.606079` (the wrappers' constant; hardware-dependent) |

use thiserror::Error;

/// The hand's default slave address.
pub const DEFAULT_ADDRESS: u8 = 0x50;
/// Frame delimiter.
pub const FLAG: u8 = 0x7E;
/// Escape byte: the next byte is XORed with [`ESCAPE_XOR`].
pub const ESCAPE: u8 = 0x7D;
/// Value XORed into an escaped byte.
pub const ESCAPE_XOR: u8 = 0x20;
/// Position control, reply variant 3 (positions, currents, rotor velocities).
pub const POSITION_V3_HEADER: u8 = 0x12;
/// Read-only request for a variant-3 reply; does not take control, resets the watchdog.
pub const READ_ONLY_V3_HEADER: u8 = 0xA2;
/// Leaves API mode at once (no reply).
pub const EXIT_API_HEADER: u8 = 0x7C;
/// Number of motors (index, middle, ring, pinky, thumb flexor, thumb rotator).
pub const FINGER_COUNT: usize = 6;
/// Length of a full position command, checksum included.
pub const COMMAND_LEN: usize = 15;
/// Length of a short command: address, header, checksum.
pub const SHORT_COMMAND_LEN: usize = 3;
/// Length of a variant-3 reply, checksum included.
pub const REPLY_V3_LEN: usize = 39;
/// Length of a variant-1 or variant-2 reply (with touch data), checksum included.
pub const REPLY_TOUCH_LEN: usize = 72;
/// Bodies of this many bytes or fewer are fragments (RS485 adapters pad frames with zeros).
pub const MAX_FRAGMENT_LEN: usize = 2;
/// Capacity of the unstuffing buffer: the longest valid body (72 bytes) with room to spare;
/// anything longer is garbage and is discarded at the next flag.
pub const MAX_FRAME_LEN: usize = 128;
/// Longest stuffed position command: two flags and every byte escaped.
pub const MAX_STUFFED_COMMAND_LEN: usize = 2 + 2 * COMMAND_LEN;
/// Longest stuffed variant-3 reply: two flags and every byte escaped.
pub const MAX_STUFFED_REPLY_V3_LEN: usize = 2 + 2 * REPLY_V3_LEN;
/// Position counts per degree (`32767 / 150`).
pub const COUNTS_PER_DEGREE: f64 = 32767.0 / 150.0;
/// Position counts per radian.
pub const COUNTS_PER_RAD: f64 = COUNTS_PER_DEGREE * 180.0 / std::f64::consts::PI;
/// Current counts per ampere (the wrappers' hard-coded constant; the ICD says it depends on the
/// hardware revision).
pub const CURRENT_COUNTS_PER_AMP: f32 = 620.606_1;
/// Rotor-velocity counts per index-joint rad/s by the ICD: rotor rad/s × 4, gear ratio 649.
///
/// UNCONFIRMED: the current PSYONIC wrappers compute `counts × (3000/32767) / 4` deg/s instead
/// ([`WRAPPER_VELOCITY_COUNTS_PER_RAD_S`]), which reads 3.7 % faster. Which one the firmware
/// means is not settled, so the serial hand takes the scale from its settings.
pub const ICD_VELOCITY_COUNTS_PER_RAD_S: f32 = 4.0 * 649.0;
/// Rotor-velocity counts per joint rad/s implied by the current wrappers' formula (≈ 2503.2).
pub const WRAPPER_VELOCITY_COUNTS_PER_RAD_S: f32 =
    (4.0 * 32767.0 / 3000.0 * 180.0 / std::f64::consts::PI) as f32;

/// Why a frame was rejected. `Copy`, no heap payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum FrameError {
    /// The body is shorter than the smallest frame of its kind.
    #[error("frame too short: {len} bytes")]
    TooShort {
        /// Body length (bytes).
        len: usize,
    },
    /// The body length does not match the variant its header names.
    #[error("frame length {actual} does not match the expected {expected}")]
    Length {
        /// Length the header implies (bytes).
        expected: usize,
        /// Length received (bytes).
        actual: usize,
    },
    /// The reply header names no known variant.
    #[error("unknown reply header {header:#04x}")]
    UnknownVariant {
        /// The header byte.
        header: u8,
    },
    /// A well-formed reply of a variant this decoder does not read.
    #[error("reply variant of header {header:#04x} is not variant 3")]
    UnexpectedVariant {
        /// The header byte.
        header: u8,
    },
    /// The bytes do not sum to 0 mod 256.
    #[error("bad checksum")]
    Checksum,
    /// A host frame addressed to another hand.
    #[error("frame for address {address:#04x}")]
    ForeignAddress {
        /// The address byte.
        address: u8,
    },
    /// The output buffer cannot hold the stuffed frame.
    #[error("output buffer too small")]
    BufferTooSmall,
}

/// The checksum byte for `bytes`: the two's-complement negation of their sum.
pub fn checksum(bytes: &[u8]) -> u8 {
    byte_sum(bytes.iter().copied()).wrapping_neg()
}

/// True when a whole frame, checksum included, sums to 0 mod 256.
pub fn sums_to_zero(frame: &[u8]) -> bool {
    byte_sum(frame.iter().copied()) == 0
}

fn byte_sum(bytes: impl Iterator<Item = u8>) -> u8 {
    bytes.fold(0u8, u8::wrapping_add)
}

/// Joint angle (rad) to wire counts, rounded to nearest and saturated to ±32767; NaN gives 0.
pub fn angle_to_counts(angle_rad: f32) -> i16 {
    // `as` saturates and maps NaN to 0; the clamp keeps -32768 out (the firmware's range is ±32767).
    (f64::from(angle_rad) * COUNTS_PER_RAD)
        .round()
        .clamp(-32767.0, 32767.0) as i16
}

/// Wire counts to joint angle (rad).
pub fn counts_to_angle(counts: i16) -> f32 {
    (f64::from(counts) / COUNTS_PER_RAD) as f32
}

/// Current counts to amperes.
pub fn counts_to_amps(counts: i16) -> f32 {
    f32::from(counts) / CURRENT_COUNTS_PER_AMP
}

/// Amperes to current counts, rounded and saturated.
pub fn amps_to_counts(current_a: f32) -> i16 {
    (current_a * CURRENT_COUNTS_PER_AMP)
        .round()
        .clamp(-32767.0, 32767.0) as i16
}

/// Rotor-velocity counts to joint velocity (rad/s) for a scale in counts per joint rad/s
/// (e.g. [`ICD_VELOCITY_COUNTS_PER_RAD_S`]).
pub fn counts_to_velocity(counts: i16, counts_per_rad_s: f32) -> f32 {
    f32::from(counts) / counts_per_rad_s
}

/// Joint velocity (rad/s) to rotor-velocity counts, rounded and saturated.
pub fn velocity_to_counts(velocity_rad_s: f32, counts_per_rad_s: f32) -> i16 {
    (velocity_rad_s * counts_per_rad_s)
        .round()
        .clamp(-32767.0, 32767.0) as i16
}

/// The three reply layouts, named by what they carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReplyVariant {
    /// Variant 1 (low nibble 0): positions, currents, touch.
    PositionCurrentTouch,
    /// Variant 2 (low nibble 1): positions, rotor velocities, touch.
    PositionVelocityTouch,
    /// Variant 3 (low nibble 2): positions, currents, rotor velocities.
    PositionCurrentVelocity,
}

impl ReplyVariant {
    /// The variant a header selects (its low nibble), if any.
    pub fn from_header(header: u8) -> Option<Self> {
        match header & 0x0F {
            0 => Some(Self::PositionCurrentTouch),
            1 => Some(Self::PositionVelocityTouch),
            2 => Some(Self::PositionCurrentVelocity),
            _ => None,
        }
    }

    /// Length of a reply of this variant, checksum included (bytes).
    pub fn reply_len(self) -> usize {
        match self {
            Self::PositionCurrentTouch | Self::PositionVelocityTouch => REPLY_TOUCH_LEN,
            Self::PositionCurrentVelocity => REPLY_V3_LEN,
        }
    }
}

/// A position command for all six motors, in wire counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PositionCommand {
    /// The hand's address.
    pub address: u8,
    /// Format header: `0x10 | reply variant nibble` ([`POSITION_V3_HEADER`] for variant 3).
    pub header: u8,
    /// Targets: index, middle, ring, pinky, thumb flexor, thumb rotator (counts).
    pub targets_counts: [i16; FINGER_COUNT],
}

impl PositionCommand {
    /// The 15 unstuffed bytes, checksum last.
    pub fn encode(&self) -> [u8; COMMAND_LEN] {
        let fields = [self.address, self.header]
            .into_iter()
            .chain(self.targets_counts.iter().flat_map(|t| t.to_le_bytes()));
        let chk = byte_sum(fields.clone()).wrapping_neg();
        let mut frame = [0u8; COMMAND_LEN];
        for (slot, byte) in frame.iter_mut().zip(fields.chain([chk])) {
            *slot = byte;
        }
        frame
    }
}

/// A short command `[address][header][checksum]` (read-only probe, leave API mode).
pub fn encode_short_command(address: u8, header: u8) -> [u8; SHORT_COMMAND_LEN] {
    [address, header, checksum(&[address, header])]
}

/// A host frame as the hand understands it (used by the firmware emulator).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HostFrame {
    /// Position targets (header `0x1V`), full 15-byte frame.
    Position {
        /// The header byte (its low nibble selects the reply variant).
        header: u8,
        /// Targets in counts, index first.
        targets_counts: [i16; FINGER_COUNT],
    },
    /// A read-only request (header `0xAV`): one reply, control unchanged.
    ReadOnly {
        /// The header byte.
        header: u8,
    },
    /// Leave API mode ([`EXIT_API_HEADER`]).
    ExitApi,
    /// Any other header (velocity, torque, grip, register access...).
    Other {
        /// The header byte.
        header: u8,
    },
}

/// Decodes an unstuffed host frame addressed to `address`: checks length, checksum and address.
pub fn decode_host_frame(body: &[u8], address: u8) -> Result<HostFrame, FrameError> {
    let len = body.len();
    if len < SHORT_COMMAND_LEN {
        return Err(FrameError::TooShort { len });
    }
    if !sums_to_zero(body) {
        return Err(FrameError::Checksum);
    }
    let (&frame_address, rest) = body.split_first().ok_or(FrameError::TooShort { len })?;
    if frame_address != address {
        return Err(FrameError::ForeignAddress {
            address: frame_address,
        });
    }
    let (&header, payload) = rest.split_first().ok_or(FrameError::TooShort { len })?;
    match header & 0xF0 {
        0x10 => {
            if len != COMMAND_LEN {
                return Err(FrameError::Length {
                    expected: COMMAND_LEN,
                    actual: len,
                });
            }
            let (pairs, _checksum) = payload.as_chunks::<2>();
            let mut targets_counts = [0i16; FINGER_COUNT];
            for (target, pair) in targets_counts.iter_mut().zip(pairs) {
                *target = i16::from_le_bytes(*pair);
            }
            Ok(HostFrame::Position {
                header,
                targets_counts,
            })
        }
        0xA0 => Ok(HostFrame::ReadOnly { header }),
        _ if header == EXIT_API_HEADER => Ok(HostFrame::ExitApi),
        _ => Ok(HostFrame::Other { header }),
    }
}

/// A variant-3 reply in wire counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ReplyV3 {
    /// The header the hand answers (`0x12` for a variant-3 position command).
    pub header: u8,
    /// Positions (counts), index first.
    pub positions_counts: [i16; FINGER_COUNT],
    /// Motor currents (counts), index first.
    pub currents_counts: [i16; FINGER_COUNT],
    /// Rotor velocities (counts), index first.
    pub rotor_velocities_counts: [i16; FINGER_COUNT],
    /// Bit i set: the hand is limiting motor i (stall hold, temperature...); bits 6, 7 unused.
    pub status: u8,
}

impl ReplyV3 {
    /// Decodes an unstuffed reply: length from the header's variant first, then the checksum.
    ///
    /// A well-formed reply of variant 1 or 2 gives [`FrameError::UnexpectedVariant`].
    pub fn decode(body: &[u8]) -> Result<Self, FrameError> {
        let len = body.len();
        let (&header, rest) = body.split_first().ok_or(FrameError::TooShort { len })?;
        let variant =
            ReplyVariant::from_header(header).ok_or(FrameError::UnknownVariant { header })?;
        let expected = variant.reply_len();
        if len != expected {
            return Err(FrameError::Length {
                expected,
                actual: len,
            });
        }
        if !sums_to_zero(body) {
            return Err(FrameError::Checksum);
        }
        if variant != ReplyVariant::PositionCurrentVelocity {
            return Err(FrameError::UnexpectedVariant { header });
        }
        let short = FrameError::TooShort { len };
        // After the header: 18 int16 words (36 bytes), the status byte, the checksum.
        let status = *rest.get(36).ok_or(short)?;
        let (pairs, _) = rest.get(..36).ok_or(short)?.as_chunks::<2>();
        let mut words = pairs.iter().map(|pair| i16::from_le_bytes(*pair));
        let mut reply = Self {
            header,
            ..Self::default()
        };
        for (position, current) in reply
            .positions_counts
            .iter_mut()
            .zip(reply.currents_counts.iter_mut())
        {
            *position = words.next().ok_or(short)?;
            *current = words.next().ok_or(short)?;
        }
        for velocity in reply.rotor_velocities_counts.iter_mut() {
            *velocity = words.next().ok_or(short)?;
        }
        reply.status = status;
        Ok(reply)
    }

    /// The 39 unstuffed bytes, checksum last.
    pub fn encode(&self) -> [u8; REPLY_V3_LEN] {
        let pairs = self
            .positions_counts
            .iter()
            .zip(self.currents_counts.iter())
            .flat_map(|(p, c)| p.to_le_bytes().into_iter().chain(c.to_le_bytes()));
        let fields = [self.header]
            .into_iter()
            .chain(pairs)
            .chain(
                self.rotor_velocities_counts
                    .iter()
                    .flat_map(|v| v.to_le_bytes()),
            )
            .chain([self.status]);
        let chk = byte_sum(fields.clone()).wrapping_neg();
        let mut frame = [0u8; REPLY_V3_LEN];
        for (slot, byte) in frame.iter_mut().zip(fields.chain([chk])) {
            *slot = byte;
        }
        frame
    }
}

/// Writes `body` stuffed and flagged into `out`; returns the number of bytes written.
pub fn stuff(body: &[u8], out: &mut [u8]) -> Result<usize, FrameError> {
    let mut slots = out.iter_mut();
    let mut written = 0usize;
    let mut put = |byte: u8| -> Result<(), FrameError> {
        let slot = slots.next().ok_or(FrameError::BufferTooSmall)?;
        *slot = byte;
        written += 1;
        Ok(())
    };
    put(FLAG)?;
    for &byte in body {
        if byte == FLAG || byte == ESCAPE {
            put(ESCAPE)?;
            put(byte ^ ESCAPE_XOR)?;
        } else {
            put(byte)?;
        }
    }
    put(FLAG)?;
    Ok(written)
}

/// Why the unstuffer threw a body away.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Discard {
    /// A body of [`MAX_FRAGMENT_LEN`] bytes or fewer (adapter padding, line noise).
    Fragment,
    /// A body longer than [`MAX_FRAME_LEN`] bytes.
    Overflow,
    /// An escape byte directly before a flag (an aborted frame).
    DanglingEscape,
}

/// What one received byte completed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UnstuffEvent {
    /// Nothing yet (inside a body, or an empty body between two flags).
    Pending,
    /// A body is complete: read it with [`Unstuffer::frame`] before the next push.
    Frame,
    /// A body was thrown away.
    Discarded(Discard),
}

/// The receive state machine: bytes in, unstuffed bodies out.
///
/// Every flag ends the current body, so a receiver that starts in the middle of a frame or
/// after garbage is back in step at the next flag.
#[derive(Debug, Clone)]
pub struct Unstuffer {
    buf: [u8; MAX_FRAME_LEN],
    len: usize,
    frame_len: usize,
    escaped: bool,
    overflowed: bool,
}

impl Default for Unstuffer {
    fn default() -> Self {
        Self::new()
    }
}

impl Unstuffer {
    /// An empty unstuffer, waiting for a flag or the first body byte.
    pub fn new() -> Self {
        Self {
            buf: [0; MAX_FRAME_LEN],
            len: 0,
            frame_len: 0,
            escaped: false,
            overflowed: false,
        }
    }

    /// Forgets any partial body.
    pub fn reset(&mut self) {
        self.len = 0;
        self.frame_len = 0;
        self.escaped = false;
        self.overflowed = false;
    }

    /// Feeds one received byte.
    pub fn push(&mut self, byte: u8) -> UnstuffEvent {
        self.frame_len = 0;
        if byte == FLAG {
            return self.end_body();
        }
        let value = if self.escaped {
            self.escaped = false;
            byte ^ ESCAPE_XOR
        } else if byte == ESCAPE {
            self.escaped = true;
            return UnstuffEvent::Pending;
        } else {
            byte
        };
        match self.buf.get_mut(self.len) {
            Some(slot) => {
                *slot = value;
                self.len += 1;
            }
            None => self.overflowed = true,
        }
        UnstuffEvent::Pending
    }

    /// The body completed by the last [`UnstuffEvent::Frame`]; empty otherwise.
    pub fn frame(&self) -> &[u8] {
        self.buf.get(..self.frame_len).unwrap_or(&[])
    }

    fn end_body(&mut self) -> UnstuffEvent {
        let len = self.len;
        let escaped = self.escaped;
        let overflowed = self.overflowed;
        self.len = 0;
        self.escaped = false;
        self.overflowed = false;
        if overflowed {
            UnstuffEvent::Discarded(Discard::Overflow)
        } else if escaped {
            UnstuffEvent::Discarded(Discard::DanglingEscape)
        } else if len == 0 {
            UnstuffEvent::Pending
        } else if len <= MAX_FRAGMENT_LEN {
            UnstuffEvent::Discarded(Discard::Fragment)
        } else {
            self.frame_len = len;
            UnstuffEvent::Frame
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Spec §8.1: index 0.5 rad, the others at the reference's truncated 15° / -15°.
    const FRAME_8_1: [u8; 15] = [
        0x50, 0x12, 0x72, 0x18, 0xCC, 0x0C, 0xCC, 0x0C, 0xCC, 0x0C, 0xCC, 0x0C, 0x34, 0xF3, 0x8D,
    ];
    const WIRE_8_1: [u8; 17] = [
        0x7E, 0x50, 0x12, 0x72, 0x18, 0xCC, 0x0C, 0xCC, 0x0C, 0xCC, 0x0C, 0xCC, 0x0C, 0x34, 0xF3,
        0x8D, 0x7E,
    ];
    /// Spec §8.2: index 0.276 rad, whose low byte is 0x7E.
    const WIRE_8_2: [u8; 18] = [
        0x7E, 0x50, 0x12, 0x7D, 0x5E, 0x0D, 0xCC, 0x0C, 0xCC, 0x0C, 0xCC, 0x0C, 0xCC, 0x0C, 0x34,
        0xF3, 0x8C, 0x7E,
    ];
    /// Spec §8.3: a real variant-3 reply captured from a hand.
    const WIRE_8_3: [u8; 41] = [
        0x7E, 0x12, 0xE7, 0x27, 0x11, 0x00, 0x62, 0x2F, 0x2B, 0x00, 0xD5, 0x32, 0x26, 0x00, 0xA1,
        0x31, 0xE1, 0xFF, 0x8C, 0x2B, 0xAC, 0xFF, 0xB2, 0xDC, 0xFB, 0xFF, 0x65, 0x0C, 0xEE, 0x08,
        0xA7, 0x01, 0x24, 0xFA, 0x10, 0xF6, 0xC6, 0x03, 0x00, 0x4E, 0x7E,
    ];
    /// Spec §8.4: the emulator's reply after §8.1 (39 bytes unstuffed).
    const FRAME_8_4: [u8; 39] = [
        0x12, 0x72, 0x18, 0x3E, 0x00, 0xCC, 0x0C, 0x00, 0x00, 0xCC, 0x0C, 0x00, 0x00, 0xCC, 0x0C,
        0x00, 0x00, 0xCC, 0x0C, 0x00, 0x00, 0x34, 0xF3, 0x00, 0x00, 0x24, 0x0A, 0x00, 0x00, 0x00,
        0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x71,
    ];
    const IDLE_TRUNCATED: [i16; 5] = [3276, 3276, 3276, 3276, -3276];

    fn command_with_index(index_counts: i16) -> PositionCommand {
        let mut targets_counts = [0; FINGER_COUNT];
        targets_counts[0] = index_counts;
        targets_counts[1..].copy_from_slice(&IDLE_TRUNCATED);
        PositionCommand {
            address: DEFAULT_ADDRESS,
            header: POSITION_V3_HEADER,
            targets_counts,
        }
    }

    fn unstuff_all(sut: &mut Unstuffer, bytes: &[u8]) -> Vec<Result<Vec<u8>, Discard>> {
        let mut out = Vec::new();
        for &b in bytes {
            match sut.push(b) {
                UnstuffEvent::Pending => {}
                UnstuffEvent::Frame => out.push(Ok(sut.frame().to_vec())),
                UnstuffEvent::Discarded(d) => out.push(Err(d)),
            }
        }
        out
    }

    fn stuffed(body: &[u8]) -> Vec<u8> {
        let mut out = vec![0u8; 2 + 2 * body.len()];
        let n = stuff(body, &mut out).unwrap();
        out.truncate(n);
        out
    }

    #[test]
    fn half_a_radian_encodes_to_the_spec_counts() {
        assert_eq!(angle_to_counts(0.5), 6258);
        assert_eq!(angle_to_counts(0.276), 3454);
    }

    #[test]
    fn angles_round_to_nearest_count_not_towards_zero() {
        // The project's lower limit: truncation would give 1088, below 0.087 rad.
        assert_eq!(angle_to_counts(0.087), 1089);
        assert!(counts_to_angle(1089) >= 0.087);
        assert_eq!(angle_to_counts(1.047), 13104);
        assert_eq!(angle_to_counts(-15f32.to_radians()), -3277);
    }

    #[test]
    fn angles_beyond_the_wire_range_saturate_and_nan_gives_zero() {
        assert_eq!(angle_to_counts(10.0), 32767);
        assert_eq!(angle_to_counts(-10.0), -32767);
        assert_eq!(angle_to_counts(f32::NAN), 0);
    }

    #[test]
    fn counts_decode_to_radians_within_half_a_count() {
        assert!((counts_to_angle(6258) - 0.499_997).abs() < 1e-6);
        assert!((counts_to_angle(10215) - 0.816_15).abs() < 1e-5);
    }

    #[test]
    fn checksum_of_the_spec_probe_is_0x0e() {
        assert_eq!(checksum(&[0x50, 0xA2]), 0x0E);
        assert_eq!(encode_short_command(0x50, 0xA2), [0x50, 0xA2, 0x0E]);
    }

    #[test]
    fn position_command_reproduces_spec_frame_8_1() {
        let sut = command_with_index(angle_to_counts(0.5));
        assert_eq!(sut.encode(), FRAME_8_1);
        assert_eq!(stuffed(&sut.encode()), WIRE_8_1);
    }

    #[test]
    fn position_command_with_an_escape_reproduces_spec_frame_8_2() {
        let sut = command_with_index(angle_to_counts(0.276));
        assert_eq!(sut.encode()[14], 0x8C);
        assert_eq!(stuffed(&sut.encode()), WIRE_8_2);
    }

    #[test]
    fn real_reply_8_3_unstuffs_and_decodes() {
        let mut unstuffer = Unstuffer::new();
        let frames = unstuff_all(&mut unstuffer, &WIRE_8_3);
        assert_eq!(frames.len(), 1);
        let body = frames[0].clone().unwrap();
        assert_eq!(body.len(), REPLY_V3_LEN);
        let sut = ReplyV3::decode(&body).unwrap();
        assert_eq!(sut.header, 0x12);
        assert_eq!(
            sut.positions_counts,
            [10215, 12130, 13013, 12705, 11148, -9038]
        );
        assert_eq!(sut.currents_counts[0], 17);
        assert_eq!(sut.currents_counts[5], -5);
        assert_eq!(
            sut.rotor_velocities_counts,
            [3173, 2286, 423, -1500, -2544, 966]
        );
        assert_eq!(sut.status, 0);
        let index_velocity = counts_to_velocity(3173, ICD_VELOCITY_COUNTS_PER_RAD_S);
        assert!((index_velocity - 1.2223).abs() < 1e-4);
        let wrapper_velocity = counts_to_velocity(3173, WRAPPER_VELOCITY_COUNTS_PER_RAD_S);
        assert!((wrapper_velocity - 1.268).abs() < 1e-3);
    }

    #[test]
    fn synthetic_reply_8_4_encodes_byte_for_byte_and_decodes_back() {
        let sut = ReplyV3 {
            header: 0x12,
            positions_counts: [6258, 3276, 3276, 3276, 3276, -3276],
            currents_counts: [amps_to_counts(0.1), 0, 0, 0, 0, 0],
            rotor_velocities_counts: [
                velocity_to_counts(1.0, ICD_VELOCITY_COUNTS_PER_RAD_S),
                0,
                0,
                0,
                0,
                0,
            ],
            status: 0,
        };
        assert_eq!(sut.encode(), FRAME_8_4);
        let back = ReplyV3::decode(&FRAME_8_4).unwrap();
        assert_eq!(back, sut);
        assert!((counts_to_amps(back.currents_counts[0]) - 0.0999).abs() < 1e-4);
        assert!((counts_to_velocity(2596, ICD_VELOCITY_COUNTS_PER_RAD_S) - 1.0).abs() < 1e-6);
    }

    #[test]
    fn reply_with_a_flipped_bit_fails_the_checksum() {
        let mut body = FRAME_8_4;
        body[10] ^= 0x04;
        assert_eq!(ReplyV3::decode(&body), Err(FrameError::Checksum));
    }

    #[test]
    fn truncated_reply_is_a_length_error() {
        assert_eq!(
            ReplyV3::decode(&FRAME_8_4[..20]),
            Err(FrameError::Length {
                expected: REPLY_V3_LEN,
                actual: 20
            })
        );
        assert_eq!(ReplyV3::decode(&[]), Err(FrameError::TooShort { len: 0 }));
    }

    #[test]
    fn reply_with_an_unknown_header_nibble_is_rejected() {
        let mut body = FRAME_8_4;
        body[0] = 0x15;
        assert_eq!(
            ReplyV3::decode(&body),
            Err(FrameError::UnknownVariant { header: 0x15 })
        );
    }

    #[test]
    fn well_formed_touch_reply_is_an_unexpected_variant() {
        let mut body = [0u8; REPLY_TOUCH_LEN];
        body[0] = 0x10;
        body[REPLY_TOUCH_LEN - 1] = checksum(&body[..REPLY_TOUCH_LEN - 1]);
        assert_eq!(
            ReplyV3::decode(&body),
            Err(FrameError::UnexpectedVariant { header: 0x10 })
        );
    }

    #[test]
    fn host_frame_decoder_reads_position_probe_and_exit() {
        assert_eq!(
            decode_host_frame(&FRAME_8_1, DEFAULT_ADDRESS),
            Ok(HostFrame::Position {
                header: 0x12,
                targets_counts: [6258, 3276, 3276, 3276, 3276, -3276]
            })
        );
        assert_eq!(
            decode_host_frame(&encode_short_command(0x50, 0xA2), 0x50),
            Ok(HostFrame::ReadOnly { header: 0xA2 })
        );
        assert_eq!(
            decode_host_frame(&encode_short_command(0x50, EXIT_API_HEADER), 0x50),
            Ok(HostFrame::ExitApi)
        );
        assert_eq!(
            decode_host_frame(&encode_short_command(0x50, 0xC2), 0x50),
            Ok(HostFrame::Other { header: 0xC2 })
        );
    }

    #[test]
    fn host_frame_decoder_rejects_bad_frames() {
        assert_eq!(
            decode_host_frame(&[0x50, 0x12], 0x50),
            Err(FrameError::TooShort { len: 2 })
        );
        let mut bad = FRAME_8_1;
        bad[3] ^= 1;
        assert_eq!(decode_host_frame(&bad, 0x50), Err(FrameError::Checksum));
        assert_eq!(
            decode_host_frame(&encode_short_command(0x51, 0xA2), 0x50),
            Err(FrameError::ForeignAddress { address: 0x51 })
        );
        assert_eq!(
            decode_host_frame(&encode_short_command(0x50, 0x12), 0x50),
            Err(FrameError::Length {
                expected: COMMAND_LEN,
                actual: 3
            })
        );
    }

    #[test]
    fn stuffing_into_a_small_buffer_fails() {
        let mut out = [0u8; 10];
        assert_eq!(stuff(&FRAME_8_1, &mut out), Err(FrameError::BufferTooSmall));
    }

    #[test]
    fn unstuffer_resynchronises_after_garbage() {
        let mut sut = Unstuffer::new();
        let mut wire = vec![0x13, 0x37, 0x42, 0x99, 0x01];
        wire.extend_from_slice(&WIRE_8_1);
        let frames = unstuff_all(&mut sut, &wire);
        // The garbage ends at the opening flag and comes out as a (bad) frame first.
        assert_eq!(frames.len(), 2);
        assert_eq!(frames[0], Ok(vec![0x13, 0x37, 0x42, 0x99, 0x01]));
        assert_eq!(frames[1], Ok(FRAME_8_1.to_vec()));
    }

    #[test]
    fn unstuffer_discards_fragments_overflows_and_dangling_escapes() {
        let mut sut = Unstuffer::new();
        assert_eq!(
            unstuff_all(&mut sut, &[0x7E, 0x00, 0x00, 0x7E]),
            vec![Err(Discard::Fragment)]
        );
        let mut long = vec![0x7E];
        long.extend(std::iter::repeat_n(0x11, MAX_FRAME_LEN + 1));
        long.push(0x7E);
        assert_eq!(unstuff_all(&mut sut, &long), vec![Err(Discard::Overflow)]);
        assert_eq!(
            unstuff_all(&mut sut, &[0x7E, 0x01, 0x02, 0x03, 0x7D, 0x7E]),
            vec![Err(Discard::DanglingEscape)]
        );
        // The escape flag is reset by the flag: the next frame decodes cleanly.
        assert_eq!(unstuff_all(&mut sut, &WIRE_8_2[1..]).len(), 1);
    }

    #[test]
    fn back_to_back_replies_share_no_state() {
        let mut sut = Unstuffer::new();
        let mut wire = WIRE_8_3.to_vec();
        wire.extend_from_slice(&WIRE_8_3);
        let frames = unstuff_all(&mut sut, &wire);
        assert_eq!(frames.len(), 2);
        assert_eq!(frames[0], frames[1]);
    }

    #[test]
    fn wrapper_velocity_scale_is_about_2503_counts_per_rad_s() {
        assert!((WRAPPER_VELOCITY_COUNTS_PER_RAD_S - 2503.2).abs() < 0.1);
    }

    proptest! {
        #[test]
        fn frames_survive_stuffing_with_garbage_between_them(
            bodies in proptest::collection::vec(
                proptest::collection::vec(any::<u8>(), (MAX_FRAGMENT_LEN + 1)..=REPLY_TOUCH_LEN),
                1..8,
            ),
            garbage in proptest::collection::vec(
                proptest::collection::vec(any::<u8>(), 0..40),
                8,
            ),
        ) {
            // Garbage sits between a closing flag and the next opening flag, as on a real line.
            let mut wire = Vec::new();
            for (body, junk) in bodies.iter().zip(garbage.iter()) {
                wire.extend_from_slice(junk);
                wire.extend(stuffed(body));
            }
            let mut sut = Unstuffer::new();
            let frames: Vec<Vec<u8>> = unstuff_all(&mut sut, &wire)
                .into_iter()
                .filter_map(Result::ok)
                .collect();
            // Every body comes out intact and in order; garbage can only add frames between them.
            let mut found = frames.iter();
            for body in &bodies {
                prop_assert!(found.any(|f| f == body), "body lost: {:02x?}", body);
            }
        }

        #[test]
        fn position_commands_round_trip_through_the_host_decoder(
            targets in proptest::array::uniform6(-32767i16..=32767),
        ) {
            let sut = PositionCommand { address: 0x50, header: 0x12, targets_counts: targets };
            let mut unstuffer = Unstuffer::new();
            let frames = unstuff_all(&mut unstuffer, &stuffed(&sut.encode()));
            prop_assert_eq!(frames.len(), 1);
            let body = frames[0].clone().unwrap();
            prop_assert_eq!(
                decode_host_frame(&body, 0x50),
                Ok(HostFrame::Position { header: 0x12, targets_counts: targets })
            );
        }

        #[test]
        fn replies_round_trip_through_encode_and_decode(
            positions in proptest::array::uniform6(any::<i16>()),
            currents in proptest::array::uniform6(any::<i16>()),
            velocities in proptest::array::uniform6(any::<i16>()),
            status in any::<u8>(),
        ) {
            let sut = ReplyV3 {
                header: 0x12,
                positions_counts: positions,
                currents_counts: currents,
                rotor_velocities_counts: velocities,
                status,
            };
            prop_assert_eq!(ReplyV3::decode(&sut.encode()), Ok(sut));
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig {
            cases: 10_000,
            failure_persistence: None,
            ..ProptestConfig::default()
        })]

        /// Fuzz of the reply path (`cargo fuzz` needs a nightly toolchain): arbitrary line
        /// bytes, with a stuffed reply among them half the time, through the receiver and the
        /// decoder; nothing may panic.
        #[test]
        fn arbitrary_line_bytes_never_panic_the_reply_parser(
            garbage in proptest::collection::vec(any::<u8>(), 0..200),
            damage in proptest::collection::vec((0..REPLY_V3_LEN, any::<u8>()), 0..4),
            with_reply in any::<bool>(),
        ) {
            let mut wire = garbage;
            if with_reply {
                let mut body = FRAME_8_4;
                for (at, byte) in damage {
                    body[at] = byte;
                }
                wire.extend(stuffed(&body));
            }
            let mut sut = Unstuffer::new();
            for frame in unstuff_all(&mut sut, &wire).into_iter().flatten() {
                let _ = ReplyV3::decode(&frame);
                let _ = decode_host_frame(&frame, 0x50);
            }
            let _ = ReplyV3::decode(&wire);
        }
    }
}
