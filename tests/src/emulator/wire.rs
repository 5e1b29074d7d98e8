//! The emulated hand's side of the serial protocol, written from the protocol notes
//! (`../shared/docs/ability-hand-protocol.md`) and sharing no code with the driver's
//! `rt_controller::hand::protocol`, so a framing bug in the driver cannot hide behind the same
//! bug in the emulator: [`Deframer`] (bytes in, unstuffed bodies out), [`decode_command`]
//! (what the hand makes of a body, as a [`Command`] or a [`Rejection`]), [`Reply`] (a variant-3
//! reply and its encoding), [`stuff`], and the wire scales.
//!
//! | Notes § | Rule, as the hand applies it |
//! |---|---|
//! | 2 | every `7E` ends a body; `7D` XORs the next byte with `20`; the escape flag is reset at `7E`; bodies of 2 bytes or fewer are dropped; a body over 512 bytes resets the buffer |
//! | 3 | a frame is good when all its bytes, checksum included, sum to 0 mod 256; commands start with the address |
//! | 4.1 | position command: address, `0x1V`, six int16 LE targets (index first), checksum: 15 bytes |
//! | 4.2 | short commands: address, header, checksum; `0xAV` read-only, `0x7C` leave API mode |
//! | 5 | variant-3 reply: header, six (position, current) int16 LE pairs, six rotor velocities, status, checksum: 39 bytes, no address |
//! | 6 | `counts = rad × (180/π) × 32767/150`; rotor velocity `counts = rotor rad/s × 4`; current `counts = A × 620.606079` |
//!
//! The ICD lets a position command stop early at a valid checksum; the driver always sends all
//! 15 bytes (notes §4.1), so this hand takes a short one for a framing fault and drops it.

/// Frame delimiter (§2).
const FLAG: u8 = 0x7E;
/// Escape byte (§2).
const ESCAPE: u8 = 0x7D;
/// What an escaped byte is XORed with (§2).
const ESCAPE_XOR: u8 = 0x20;
/// Bodies this long or shorter are adapter padding or noise (§2, the Python reference).
const FRAGMENT_MAX_LEN: usize = 2;
/// The reference receive buffer (§2); an overflow empties it.
const BUFFER_LEN: usize = 512;
/// Length of a full position command (§4.1).
const POSITION_COMMAND_LEN: usize = 15;
/// Length of a short command (§4.2).
const SHORT_COMMAND_LEN: usize = 3;
/// The hand's default address (§1).
pub const DEFAULT_ADDRESS: u8 = 0x50;
/// Leave API mode (§4.2).
pub const EXIT_API_HEADER: u8 = 0x7C;
/// Length of a variant-3 reply (§5).
pub const REPLY_LEN: usize = 39;
/// Motors, index first (§4.1).
pub const MOTORS: usize = 6;
/// Position counts per radian (§6).
const POSITION_COUNTS_PER_RAD: f64 = 180.0 / std::f64::consts::PI * 32767.0 / 150.0;
/// Rotor-velocity counts per rotor rad/s (§6).
const VELOCITY_COUNTS_PER_ROTOR_RAD_S: f64 = 4.0;
/// Rotor turns per joint turn: index, middle, ring, pinky, thumb flexor; thumb rotator (§6).
const GEAR_RATIOS: [f64; MOTORS] = [649.0, 649.0, 649.0, 649.0, 649.0, 162.45];
/// Current counts per ampere (§6, the wrappers' constant).
const CURRENT_COUNTS_PER_A: f64 = 620.606079;

/// The receive side of the byte stuffing (§2).
#[derive(Debug, Clone)]
pub struct Deframer {
    buf: [u8; BUFFER_LEN],
    len: usize,
    escaped: bool,
}

impl Default for Deframer {
    fn default() -> Self {
        Self::new()
    }
}

impl Deframer {
    /// Waiting for the first body.
    pub fn new() -> Self {
        Self {
            buf: [0; BUFFER_LEN],
            len: 0,
            escaped: false,
        }
    }

    /// Feeds one byte; returns the body it completed, if any (valid until the next push).
    pub fn push(&mut self, byte: u8) -> Option<&[u8]> {
        if byte == FLAG {
            let len = std::mem::take(&mut self.len);
            self.escaped = false;
            return (len > FRAGMENT_MAX_LEN).then(|| &self.buf[..len]);
        }
        let value = if std::mem::take(&mut self.escaped) {
            byte ^ ESCAPE_XOR
        } else if byte == ESCAPE {
            self.escaped = true;
            return None;
        } else {
            byte
        };
        if self.len == BUFFER_LEN {
            self.len = 0;
        }
        self.buf[self.len] = value;
        self.len += 1;
        None
    }
}

/// A host frame the hand accepted (§4).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    /// Position targets (header `0x1V`), index first (counts).
    Position {
        /// The header byte; its low nibble names the reply variant.
        header: u8,
        /// Targets: index, middle, ring, pinky, thumb flexor, thumb rotator (counts).
        targets_counts: [i16; MOTORS],
    },
    /// A read-only request (header `0xAV`).
    ReadOnly {
        /// The header byte.
        header: u8,
    },
    /// Leave API mode ([`EXIT_API_HEADER`]).
    ExitApi,
    /// Any other header.
    Other {
        /// The header byte.
        header: u8,
    },
}

/// Why the hand dropped a host frame (silently, §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// Shorter than a short command.
    TooShort,
    /// The bytes do not sum to 0 mod 256.
    Checksum,
    /// Addressed to another hand.
    ForeignAddress,
    /// A position command that is not 15 bytes long.
    Length,
}

/// What the hand at `address` makes of one unstuffed host frame (§3, §4).
pub fn decode_command(body: &[u8], address: u8) -> Result<Command, Rejection> {
    if body.len() < SHORT_COMMAND_LEN {
        return Err(Rejection::TooShort);
    }
    if body.iter().fold(0u8, |sum, &b| sum.wrapping_add(b)) != 0 {
        return Err(Rejection::Checksum);
    }
    if body[0] != address {
        return Err(Rejection::ForeignAddress);
    }
    let header = body[1];
    match header >> 4 {
        0x1 if body.len() != POSITION_COMMAND_LEN => Err(Rejection::Length),
        0x1 => {
            let mut targets_counts = [0i16; MOTORS];
            for (motor, target) in targets_counts.iter_mut().enumerate() {
                let at = 2 + 2 * motor;
                *target = i16::from_le_bytes([body[at], body[at + 1]]);
            }
            Ok(Command::Position {
                header,
                targets_counts,
            })
        }
        0xA => Ok(Command::ReadOnly { header }),
        _ if header == EXIT_API_HEADER => Ok(Command::ExitApi),
        _ => Ok(Command::Other { header }),
    }
}

/// True when `header` asks for a variant-3 reply (low nibble 2, §4.1).
pub fn asks_for_variant_3(header: u8) -> bool {
    header & 0x0F == 2
}

/// A variant-3 reply (§5), in wire counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Reply {
    /// The header answered.
    pub header: u8,
    /// Positions (counts), index first.
    pub positions_counts: [i16; MOTORS],
    /// Currents (counts), index first.
    pub currents_counts: [i16; MOTORS],
    /// Rotor velocities (counts), index first.
    pub rotor_velocities_counts: [i16; MOTORS],
    /// Bit i: the hand is limiting motor i.
    pub status: u8,
}

impl Reply {
    /// The 39 unstuffed bytes, laid out as §5's table says.
    pub fn encode(&self) -> [u8; REPLY_LEN] {
        let mut frame = [0u8; REPLY_LEN];
        frame[0] = self.header;
        for motor in 0..MOTORS {
            let pair = 1 + 4 * motor;
            frame[pair..pair + 2].copy_from_slice(&self.positions_counts[motor].to_le_bytes());
            frame[pair + 2..pair + 4].copy_from_slice(&self.currents_counts[motor].to_le_bytes());
            let velocity = 25 + 2 * motor;
            frame[velocity..velocity + 2]
                .copy_from_slice(&self.rotor_velocities_counts[motor].to_le_bytes());
        }
        frame[37] = self.status;
        let sum = frame[..38].iter().fold(0u8, |sum, &b| sum.wrapping_add(b));
        frame[38] = sum.wrapping_neg();
        frame
    }
}

/// `body` as it goes on the wire (§2): a flag, the body with `7E`/`7D` escaped, a flag.
pub fn stuff(body: &[u8]) -> Vec<u8> {
    let mut wire = Vec::with_capacity(2 + 2 * body.len());
    wire.push(FLAG);
    for &byte in body {
        if byte == FLAG || byte == ESCAPE {
            wire.extend([ESCAPE, byte ^ ESCAPE_XOR]);
        } else {
            wire.push(byte);
        }
    }
    wire.push(FLAG);
    wire
}

fn saturate(counts: f64) -> i16 {
    counts.round().clamp(-32767.0, 32767.0) as i16
}

/// Joint angle (rad) to position counts, rounded (§6).
pub fn angle_to_counts(angle_rad: f64) -> i16 {
    saturate(angle_rad * POSITION_COUNTS_PER_RAD)
}

/// Position counts to joint angle (rad) (§6).
pub fn counts_to_angle(counts: i16) -> f64 {
    f64::from(counts) / POSITION_COUNTS_PER_RAD
}

/// Joint velocity of `motor` (rad/s) to rotor-velocity counts (§6).
pub fn joint_velocity_to_counts(motor: usize, velocity_rad_s: f64) -> i16 {
    saturate(velocity_rad_s * GEAR_RATIOS[motor] * VELOCITY_COUNTS_PER_ROTOR_RAD_S)
}

/// Current (A) to counts (§6).
pub fn amps_to_counts(current_a: f64) -> i16 {
    saturate(current_a * CURRENT_COUNTS_PER_A)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Parses the notes' hex dumps.
    fn hex(text: &str) -> Vec<u8> {
        text.split_whitespace()
            .map(|b| u8::from_str_radix(b, 16).unwrap())
            .collect()
    }

    fn bodies(wire: &[u8]) -> Vec<Vec<u8>> {
        let mut sut = Deframer::new();
        wire.iter()
            .filter_map(|&b| sut.push(b).map(<[u8]>::to_vec))
            .collect()
    }

    /// §8.1: index 0.5 rad, the others at 15° / -15° truncated.
    const FRAME_8_1: &str = "7E 50 12 72 18 CC 0C CC 0C CC 0C CC 0C 34 F3 8D 7E";
    /// §8.2: index 0.276 rad, whose low byte 0x7E is escaped.
    const FRAME_8_2: &str = "7E 50 12 7D 5E 0D CC 0C CC 0C CC 0C CC 0C 34 F3 8C 7E";
    /// §8.3: a real reply captured from a hand.
    const REPLY_8_3: &str = "7E 12 E7 27 11 00 62 2F 2B 00 D5 32 26 00 A1 31 E1 FF 8C 2B AC FF \
                             B2 DC FB FF 65 0C EE 08 A7 01 24 FA 10 F6 C6 03 00 4E 7E";
    /// §8.4: the emulator's reply after §8.1, unstuffed.
    const REPLY_8_4: &str = "12 72 18 3E 00 CC 0C 00 00 CC 0C 00 00 CC 0C 00 00 CC 0C 00 00 \
                             34 F3 00 00 24 0A 00 00 00 00 00 00 00 00 00 00 00 71";

    #[test]
    fn the_position_commands_of_8_1_and_8_2_decode_to_their_targets() {
        for (wire, index) in [(FRAME_8_1, 6258), (FRAME_8_2, 3454)] {
            let bodies = bodies(&hex(wire));
            assert_eq!(bodies.len(), 1);
            assert_eq!(
                decode_command(&bodies[0], 0x50),
                Ok(Command::Position {
                    header: 0x12,
                    targets_counts: [index, 3276, 3276, 3276, 3276, -3276],
                })
            );
        }
    }

    #[test]
    fn the_notes_angles_give_their_counts() {
        assert_eq!(angle_to_counts(0.5), 6258);
        assert_eq!(angle_to_counts(0.276), 3454);
        assert_eq!(angle_to_counts(0.087), 1089);
        assert_eq!(angle_to_counts(1.047), 13104);
        assert!((counts_to_angle(10215) - 0.81615).abs() < 1e-5);
    }

    #[test]
    fn the_reply_of_8_4_encodes_byte_for_byte() {
        let sut = Reply {
            header: 0x12,
            positions_counts: [6258, 3276, 3276, 3276, 3276, -3276],
            currents_counts: [amps_to_counts(0.1), 0, 0, 0, 0, 0],
            rotor_velocities_counts: [joint_velocity_to_counts(0, 1.0), 0, 0, 0, 0, 0],
            status: 0,
        };
        assert_eq!(sut.encode().to_vec(), hex(REPLY_8_4));
        let mut wire = vec![FLAG];
        wire.extend(hex(REPLY_8_4));
        wire.push(FLAG);
        assert_eq!(stuff(&sut.encode()), wire);
    }

    #[test]
    fn the_real_reply_of_8_3_is_what_this_encoder_sends_for_its_fields() {
        let sut = Reply {
            header: 0x12,
            positions_counts: [10215, 12130, 13013, 12705, 11148, -9038],
            currents_counts: [17, 43, 38, -31, -84, -5],
            rotor_velocities_counts: [3173, 2286, 423, -1500, -2544, 966],
            status: 0,
        };
        assert_eq!(stuff(&sut.encode()), hex(REPLY_8_3));
    }

    #[test]
    fn stuffing_escapes_flags_and_escapes_and_the_deframer_undoes_it() {
        let body = [0x12, 0x7E, 0x7D, 0x00, 0x7E];
        let wire = stuff(&body);
        assert_eq!(wire, hex("7E 12 7D 5E 7D 5D 00 7D 5E 7E"));
        assert_eq!(bodies(&wire), vec![body.to_vec()]);
    }

    #[test]
    fn fragments_are_dropped_and_an_escape_ends_at_the_flag() {
        // Padding between frames, then a body whose escape is cut off by a flag: the escape
        // flag is reset, so the next frame decodes clean.
        let mut wire = hex("7E 00 7E 00 00 7E 01 02 03 7D 7E");
        wire.extend(hex(FRAME_8_1));
        let got = bodies(&wire);
        assert_eq!(got.len(), 2, "{got:?}");
        assert_eq!(got[0], vec![1, 2, 3]);
        assert!(decode_command(&got[1], 0x50).is_ok());
    }

    #[test]
    fn an_overlong_body_resets_the_buffer() {
        let mut wire = vec![FLAG];
        wire.extend(std::iter::repeat_n(0x11, BUFFER_LEN + 4));
        wire.push(FLAG);
        assert_eq!(bodies(&wire), vec![vec![0x11; 4]]);
    }

    #[test]
    fn bad_foreign_short_and_cut_commands_are_rejected() {
        let body = bodies(&hex(FRAME_8_1)).remove(0);
        let mut flipped = body.clone();
        flipped[5] ^= 0x04;
        assert_eq!(decode_command(&flipped, 0x50), Err(Rejection::Checksum));
        assert_eq!(decode_command(&body, 0x51), Err(Rejection::ForeignAddress));
        assert_eq!(
            decode_command(&[0x50, 0xB0], 0x50),
            Err(Rejection::TooShort)
        );
        // `50 12 9E`: a position header with a valid checksum, cut to 3 bytes.
        assert_eq!(
            decode_command(&hex("50 12 9E"), 0x50),
            Err(Rejection::Length)
        );
    }

    #[test]
    fn short_commands_decode_by_their_header() {
        // The notes' probe `50 A2 0E`, and `50 7C 34`.
        assert_eq!(
            decode_command(&hex("50 A2 0E"), 0x50),
            Ok(Command::ReadOnly { header: 0xA2 })
        );
        assert_eq!(decode_command(&hex("50 7C 34"), 0x50), Ok(Command::ExitApi));
        assert_eq!(
            decode_command(&hex("50 22 8E"), 0x50),
            Ok(Command::Other { header: 0x22 })
        );
        assert!(asks_for_variant_3(0x12) && asks_for_variant_3(0xA2));
        assert!(!asks_for_variant_3(0x10) && !asks_for_variant_3(0x11));
    }
}
