//! The hand's firmware as a pure state machine: [`Firmware`] turns unstuffed host frames into
//! variant-3 replies, tracks API mode and its 300 ms watchdog, and moves six [`FingerModel`]s.
//! [`FirmwareStats`] counts what it saw. Frames are read and replies built by the emulator's own
//! codec ([`super::wire`]), not the driver's.
//!
//! | Host frame | Firmware |
//! |---|---|
//! | bad checksum, foreign address, wrong length | dropped silently, counted |
//! | position, variant 3 (`0x12`) | enters API mode, sets all six targets, replies |
//! | read-only, variant 3 (`0xA2`) | replies; API mode unchanged; resets the watchdog |
//! | `0x7C` | leaves API mode, fingers hold, no reply |
//! | variants 1/2, other headers | counted as unsupported, no reply (resets the watchdog) |
//!
//! Outside API mode the fingers hold where they are. Currents are synthetic (a holding current
//! plus a share proportional to the commanded speed); status bits are always 0.

use super::finger::{FingerModel, FingerParams};
use super::wire::{self, Command, MOTORS, Rejection, Reply};

/// The API-mode watchdog (ns).
pub const API_WATCHDOG_NS: u64 = 300_000_000;
/// Joint range of the four fingers and the thumb flexor: 0..100° (rad).
const FLEXOR_RANGE_RAD: [f64; 2] = [0.0, 1.745_329_251_994_329_5];
/// Joint range of the thumb rotator: -100°..0 (rad).
const ROTATOR_RANGE_RAD: [f64; 2] = [-1.745_329_251_994_329_5, 0.0];
/// Synthetic current: held (A) and added at full commanded speed (A).
const HOLD_CURRENT_A: f64 = 0.02;
const SPEED_CURRENT_A: f64 = 0.3;

/// What the firmware received and did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FirmwareStats {
    /// Unstuffed frames handed in.
    pub frames: u64,
    /// Variant-3 position commands accepted.
    pub position_commands: u64,
    /// Variant-3 read-only requests answered.
    pub read_only_requests: u64,
    /// `0x7C` frames.
    pub exits: u64,
    /// Frames with a bad checksum.
    pub bad_checksums: u64,
    /// Frames for another address.
    pub foreign_frames: u64,
    /// Frames too short or of the wrong length.
    pub malformed_frames: u64,
    /// Valid frames the emulator does not implement.
    pub unsupported_frames: u64,
    /// Times API mode was entered.
    pub api_entries: u64,
    /// Times the watchdog ended API mode.
    pub watchdog_expiries: u64,
}

/// The emulated firmware.
#[derive(Debug, Clone)]
pub struct Firmware {
    address: u8,
    fingers: [FingerModel; MOTORS],
    api_mode: bool,
    last_valid_ns: u64,
    stats: FirmwareStats,
}

impl Firmware {
    /// Firmware at `address` with the fingers at `pose_rad` (index first) at time `t_ns`.
    pub fn new(address: u8, pose_rad: [f32; MOTORS], params: FingerParams, t_ns: u64) -> Self {
        let mut index = 0;
        let fingers = pose_rad.map(|angle_rad| {
            let range = if index == MOTORS - 1 {
                ROTATOR_RANGE_RAD
            } else {
                FLEXOR_RANGE_RAD
            };
            index += 1;
            FingerModel::new(params, range, f64::from(angle_rad), t_ns)
        });
        Self {
            address,
            fingers,
            api_mode: false,
            last_valid_ns: t_ns,
            stats: FirmwareStats::default(),
        }
    }

    /// Moves the fingers to `now_ns` and applies the watchdog.
    pub fn tick(&mut self, now_ns: u64) {
        for finger in &mut self.fingers {
            finger.advance_to(now_ns);
        }
        if self.api_mode && now_ns.saturating_sub(self.last_valid_ns) > API_WATCHDOG_NS {
            self.api_mode = false;
            self.stats.watchdog_expiries += 1;
            self.hold_all();
        }
    }

    fn hold_all(&mut self) {
        for finger in &mut self.fingers {
            finger.hold();
        }
    }

    /// Handles one unstuffed frame received at `now_ns`; returns the reply to send, if any.
    pub fn handle(&mut self, now_ns: u64, body: &[u8]) -> Option<Reply> {
        self.tick(now_ns);
        self.stats.frames += 1;
        let frame = match wire::decode_command(body, self.address) {
            Ok(frame) => frame,
            Err(Rejection::Checksum) => {
                self.stats.bad_checksums += 1;
                return None;
            }
            Err(Rejection::ForeignAddress) => {
                self.stats.foreign_frames += 1;
                return None;
            }
            Err(Rejection::TooShort | Rejection::Length) => {
                self.stats.malformed_frames += 1;
                return None;
            }
        };
        self.last_valid_ns = now_ns;
        match frame {
            Command::Position {
                header,
                targets_counts,
            } if wire::asks_for_variant_3(header) => {
                self.stats.position_commands += 1;
                if !self.api_mode {
                    self.api_mode = true;
                    self.stats.api_entries += 1;
                }
                for (finger, counts) in self.fingers.iter_mut().zip(targets_counts) {
                    finger.set_target(wire::counts_to_angle(counts));
                }
                Some(self.reply(header))
            }
            Command::ReadOnly { header } if wire::asks_for_variant_3(header) => {
                self.stats.read_only_requests += 1;
                Some(self.reply(header))
            }
            Command::ExitApi => {
                self.stats.exits += 1;
                self.api_mode = false;
                self.hold_all();
                None
            }
            Command::Position { .. } | Command::ReadOnly { .. } | Command::Other { .. } => {
                self.stats.unsupported_frames += 1;
                None
            }
        }
    }

    fn reply(&self, header: u8) -> Reply {
        let mut reply = Reply {
            header,
            ..Reply::default()
        };
        for (i, finger) in self.fingers.iter().enumerate() {
            let share = finger.commanded_speed_rad_s().abs() / 8.07;
            let current_a = HOLD_CURRENT_A + SPEED_CURRENT_A * share;
            reply.positions_counts[i] = wire::angle_to_counts(finger.angle_rad());
            reply.currents_counts[i] = wire::amps_to_counts(current_a);
            reply.rotor_velocities_counts[i] =
                wire::joint_velocity_to_counts(i, finger.velocity_rad_s());
        }
        reply
    }

    /// True while in API mode.
    pub fn api_mode(&self) -> bool {
        self.api_mode
    }

    /// Index angle (rad).
    pub fn index_angle_rad(&self) -> f64 {
        self.fingers[0].angle_rad()
    }

    /// Index target (rad).
    pub fn index_target_rad(&self) -> f64 {
        self.fingers[0].target_rad()
    }

    /// Counters so far.
    pub fn stats(&self) -> FirmwareStats {
        self.stats
    }
}

#[cfg(test)]
mod tests {
    // Commands here are built by the driver's encoder (`rt_controller::hand::protocol`), so
    // these tests also check that the two independent codecs agree.
    use super::*;
    use rt_controller::hand::protocol::{
        self, ICD_VELOCITY_COUNTS_PER_RAD_S, PositionCommand, encode_short_command,
    };

    const MS: u64 = 1_000_000;

    fn sut() -> Firmware {
        Firmware::new(
            0x50,
            [0.2, 0.26, 0.26, 0.26, 0.26, -0.26],
            FingerParams::default(),
            0,
        )
    }

    fn position(index_rad: f32) -> [u8; 15] {
        let idle = protocol::angle_to_counts(0.26);
        PositionCommand {
            address: 0x50,
            header: 0x12,
            targets_counts: [
                protocol::angle_to_counts(index_rad),
                idle,
                idle,
                idle,
                idle,
                -idle,
            ],
        }
        .encode()
    }

    #[test]
    fn a_position_command_enters_api_mode_and_gets_a_variant_3_reply() {
        let mut sut = sut();
        let reply = sut.handle(MS, &position(0.8)).unwrap();
        assert!(sut.api_mode());
        assert_eq!(reply.header, 0x12);
        assert_eq!(reply.positions_counts[0], protocol::angle_to_counts(0.2));
        assert_eq!(sut.stats().api_entries, 1);
    }

    #[test]
    fn the_finger_moves_towards_the_commanded_target() {
        let mut sut = sut();
        sut.handle(0, &position(0.8));
        let reply = sut.handle(500 * MS, &position(0.8)).unwrap();
        let angle = protocol::counts_to_angle(reply.positions_counts[0]);
        assert!((angle - 0.8).abs() < 0.01, "{angle}");
    }

    #[test]
    fn read_only_replies_without_entering_api_mode() {
        let mut sut = sut();
        let reply = sut.handle(0, &encode_short_command(0x50, 0xA2)).unwrap();
        assert_eq!(reply.header, 0xA2);
        assert!(!sut.api_mode());
    }

    #[test]
    fn bad_foreign_and_short_frames_are_dropped_and_counted() {
        let mut sut = sut();
        let mut bad = position(0.5);
        bad[4] ^= 0x01;
        assert!(sut.handle(0, &bad).is_none());
        assert!(sut.handle(0, &encode_short_command(0x51, 0xA2)).is_none());
        assert!(sut.handle(0, &encode_short_command(0x50, 0x12)).is_none());
        let stats = sut.stats();
        assert_eq!(
            (
                stats.bad_checksums,
                stats.foreign_frames,
                stats.malformed_frames
            ),
            (1, 1, 1)
        );
        assert!(!sut.api_mode());
    }

    #[test]
    fn exit_leaves_api_mode_and_holds_the_fingers() {
        let mut sut = sut();
        sut.handle(0, &position(1.2));
        sut.handle(
            30 * MS,
            &encode_short_command(0x50, protocol::EXIT_API_HEADER),
        );
        assert!(!sut.api_mode());
        let held = sut.index_angle_rad();
        sut.tick(500 * MS);
        assert!((sut.index_angle_rad() - held).abs() < 0.1);
        assert!(sut.index_angle_rad() < 1.0);
    }

    #[test]
    fn the_watchdog_ends_api_mode_300_ms_after_the_last_frame() {
        let mut sut = sut();
        sut.handle(0, &position(0.5));
        sut.tick(300 * MS);
        assert!(sut.api_mode());
        sut.handle(300 * MS, &encode_short_command(0x50, 0xA2));
        sut.tick(600 * MS);
        assert!(sut.api_mode(), "read-only frames reset the watchdog");
        sut.tick(601 * MS);
        assert!(!sut.api_mode());
        assert_eq!(sut.stats().watchdog_expiries, 1);
    }

    #[test]
    fn touch_variants_are_unsupported() {
        let mut sut = sut();
        let mut frame = position(0.5);
        frame[1] = 0x10;
        frame[14] = protocol::checksum(&frame[..14]);
        assert!(sut.handle(0, &frame).is_none());
        assert_eq!(sut.stats().unsupported_frames, 1);
    }

    #[test]
    fn velocity_is_reported_as_rotor_counts() {
        let mut sut = sut();
        sut.handle(0, &position(1.5));
        let reply = sut.handle(60 * MS, &position(1.5)).unwrap();
        let joint = protocol::counts_to_velocity(
            reply.rotor_velocities_counts[0],
            ICD_VELOCITY_COUNTS_PER_RAD_S,
        );
        assert!((joint as f64 - sut.fingers[0].velocity_rad_s()).abs() < 1e-3);
        assert!(joint > 1.0);
    }
}
