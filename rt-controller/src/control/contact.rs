//! Where the finger meets the pad, as the loop measures it: [`PadContact`].
//!
//! A real rig does not know where its pad is; it finds out each time the finger stops against
//! it. During an episode's steps the loop reports each measured state with the target it had
//! commanded ([`PadContact::observe`]). A state counts as stopped against the pad when the hand
//! reports a stall (halt-on-collision), or when the finger is still, well away from rest,
//! while its target lies beyond it. Between episodes ([`PadContact::end_episode`]) the mean
//! angle of those states becomes the estimate; an episode without contact keeps the previous
//! one. The pad-relative action and observation (`control.action_mode = "pad_relative"`) are
//! measured from [`PadContact::origin_rad`]: the estimate, or the upper joint limit before the
//! first contact.

use crate::hand::FingerState;

/// A still finger moves slower than this (rad/s).
const STILL_RAD_S: f32 = 0.2;
/// A finger held back by the pad lies at least this far short of its target (rad).
const HELD_BACK_RAD: f32 = 0.05;
/// The pad lies at least this far from rest (rad): a finger still nearer rest is not on it.
const AWAY_FROM_REST_RAD: f32 = 0.1;

/// The pad's contact angle as the loop measured it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PadContact {
    estimate_rad: Option<f32>,
    sum_rad: f64,
    count: u32,
}

impl PadContact {
    /// No contact seen yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Counts `state` (measured while `commanded_rad` was the target) if the finger is stopped
    /// against the pad; `rest_rad` is the rest angle. Allocates nothing.
    pub fn observe(&mut self, state: &FingerState, commanded_rad: f32, rest_rad: f32) {
        let angle = state.angle_rad;
        let held_back = state.velocity_rad_s.abs() < STILL_RAD_S
            && commanded_rad - angle > HELD_BACK_RAD
            && angle - rest_rad > AWAY_FROM_REST_RAD;
        if (state.status.is_stalled() || held_back) && angle.is_finite() {
            self.sum_rad += f64::from(angle);
            self.count += 1;
        }
    }

    /// Ends an episode: the mean angle of its contacts becomes the estimate, if it had any.
    pub fn end_episode(&mut self) {
        if self.count > 0 {
            self.estimate_rad = Some((self.sum_rad / f64::from(self.count)) as f32);
        }
        self.sum_rad = 0.0;
        self.count = 0;
    }

    /// The latest estimate (rad), if the finger has touched the pad.
    pub fn estimate_rad(&self) -> Option<f32> {
        self.estimate_rad
    }

    /// Where pad-relative angles are measured from (rad): the estimate, or `before_contact_rad`
    /// before the first contact.
    pub fn origin_rad(&self, before_contact_rad: f32) -> f32 {
        self.estimate_rad.unwrap_or(before_contact_rad)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hand::HandStatus;

    fn state(angle_rad: f32, velocity_rad_s: f32, stalled: bool) -> FingerState {
        FingerState {
            angle_rad,
            velocity_rad_s,
            status: HandStatus(if stalled { HandStatus::STALLED } else { 0 }),
            ..FingerState::default()
        }
    }

    #[test]
    fn a_stall_or_a_finger_held_back_short_of_its_target_is_a_contact() {
        let mut sut = PadContact::new();
        assert_eq!(sut.origin_rad(1.047), 1.047);
        sut.observe(&state(0.70, 0.0, true), 0.70, 0.087);
        sut.observe(&state(0.68, 0.01, false), 1.0, 0.087);
        sut.end_episode();
        assert!((sut.estimate_rad().unwrap() - 0.69).abs() < 1e-6);
        assert!((sut.origin_rad(1.047) - 0.69).abs() < 1e-6);
    }

    #[test]
    fn moving_resting_or_reaching_the_target_is_no_contact_and_keeps_the_estimate() {
        let mut sut = PadContact::new();
        sut.observe(&state(0.6, 0.0, true), 1.0, 0.087);
        sut.end_episode();
        sut.observe(&state(0.5, 4.0, false), 1.0, 0.087);
        sut.observe(&state(0.1, 0.0, false), 1.0, 0.087);
        sut.observe(&state(0.5, 0.0, false), 0.52, 0.087);
        sut.end_episode();
        assert_eq!(sut.estimate_rad(), Some(0.6));
    }
}
