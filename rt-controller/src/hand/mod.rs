//! The finger as the control loop sees it: [`Hand`], its measured [`FingerState`] and [`HandError`].
//!
//! The lifecycle follows ros2_control in small: `connect` (link up, state readable, no motion)
//! → `activate` (commands accepted) → `deactivate` (finger at rest, commands refused).
//! Reads and commands take `now_ns` from the caller's clock.

use thiserror::Error;

#[cfg(any(test, feature = "conformance"))]
pub mod conformance;
pub mod protocol;
pub mod serial;

/// Status bits reported with a finger state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct HandStatus(pub u8);

impl HandStatus {
    /// The finger is stalled against an obstacle (halt-on-collision is active).
    pub const STALLED: u8 = 1 << 0;
    /// The firmware is limiting current or temperature.
    pub const LIMITING: u8 = 1 << 1;

    /// True when the stall bit is set.
    pub fn is_stalled(self) -> bool {
        self.0 & Self::STALLED != 0
    }
}

/// The index finger's measured state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FingerState {
    /// Controller-clock time the measurement refers to (ns).
    pub t_ns: u64,
    /// Joint angle `index_q1` (rad): 0 extended, positive towards the palm.
    pub angle_rad: f32,
    /// Joint velocity (rad/s).
    pub velocity_rad_s: f32,
    /// Motor current (A).
    pub current_a: f32,
    /// Status bits.
    pub status: HandStatus,
}

/// A failure of the hand or its link. `Copy`, with no heap payload, so failing never allocates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum HandError {
    /// The link is not connected (call `connect` first).
    #[error("hand not connected")]
    NotConnected,
    /// Commands were sent before `activate` or after `deactivate`.
    #[error("hand not active")]
    NotActive,
    /// No valid reply arrived within the read timeout.
    #[error("hand reply timed out")]
    Timeout,
    /// The link is gone (device unplugged, port closed).
    #[error("hand link lost")]
    LinkLost,
    /// Replies were malformed too often to trust the state.
    #[error("hand protocol error")]
    Protocol,
    /// The operating system refused an I/O operation.
    #[error("hand I/O error")]
    Io,
}

/// The index finger of a hand, real or simulated.
pub trait Hand {
    /// Opens the link; the state becomes readable, nothing moves.
    fn connect(&mut self, now_ns: u64) -> Result<(), HandError>;
    /// Enables position commands.
    fn activate(&mut self, now_ns: u64) -> Result<(), HandError>;
    /// The newest measured state at `now_ns`.
    fn read_state(&mut self, now_ns: u64) -> Result<FingerState, HandError>;
    /// Commands the joint target (rad); the caller has already applied the safety limits.
    fn command(&mut self, now_ns: u64, target_rad: f32) -> Result<(), HandError>;
    /// Moves the finger to rest and disables commands (leaves API mode on the real hand).
    fn deactivate(&mut self, now_ns: u64) -> Result<(), HandError>;
}

/// A boxed hand is a hand, so a command can choose the hardware at run time.
impl<H: Hand + ?Sized> Hand for Box<H> {
    fn connect(&mut self, now_ns: u64) -> Result<(), HandError> {
        (**self).connect(now_ns)
    }

    fn activate(&mut self, now_ns: u64) -> Result<(), HandError> {
        (**self).activate(now_ns)
    }

    fn read_state(&mut self, now_ns: u64) -> Result<FingerState, HandError> {
        (**self).read_state(now_ns)
    }

    fn command(&mut self, now_ns: u64, target_rad: f32) -> Result<(), HandError> {
        (**self).command(now_ns, target_rad)
    }

    fn deactivate(&mut self, now_ns: u64) -> Result<(), HandError> {
        (**self).deactivate(now_ns)
    }
}
