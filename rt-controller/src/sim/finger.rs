//! The index finger's joint: [`Finger`] stepped at 4.41 kHz under [`FingerParams`], reporting
//! impacts and contact in a [`FingerStep`].
//!
//! | Part | Model |
//! |---|---|
//! | Position controller | `ω_des = clamp(e/τ_p, ±ω_max)`, zero inside the deadband, zero towards a stalled direction |
//! | Motor lag | `τ_m·dω/dt = ω_des − ω`, stepped exactly for constant `ω_des` (unconditionally stable) |
//! | Limits | angle kept in [[`SAFE_ANGLE_MIN_RAD`], [`SAFE_ANGLE_MAX_RAD`]], speed never above [`SPEED_MAX_RAD_S`] |
//! | Pad contact | event at the sub-substep crossing; tip speed `ω·r_eff(θ_pad)·c_align`; rebound `−e_j·ω` inside the backlash |
//! | Pressing | held at the pad plus an indentation; a stall (error > e_stall for t_stall) blocks flexion until commanded back |

use shared::config::sim::FingerSim;
use shared::config::{SAFE_ANGLE_MAX_RAD, SAFE_ANGLE_MIN_RAD};

use super::stream::{Draw, uniform};
use super::timebase::SUBSTEP_S;
use rand_chacha::ChaCha8Rng;

/// The URDF's top joint speed (rad/s).
pub const SPEED_MAX_RAD_S: f64 = 8.07;

/// The fingertip lever |d tip / d q1| (m/rad) at the joint angle (piecewise linear in the spec's points).
pub(crate) fn lever_m_per_rad(angle_rad: f64) -> f64 {
    const POINTS: [(f64, f64); 3] = [(0.087, 0.122), (0.5, 0.115), (1.047, 0.099)];
    let (lo, hi) = if angle_rad < 0.5 {
        (POINTS[0], POINTS[1])
    } else {
        (POINTS[1], POINTS[2])
    };
    let t = ((angle_rad - lo.0) / (hi.0 - lo.0)).clamp(0.0, 1.0);
    lo.1 + (hi.1 - lo.1) * t
}

/// The joint's parameters for one episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct FingerParams {
    /// Pad surface angle (rad).
    pub pad_angle_rad: f64,
    /// Fingertip lever scale.
    pub lever_scale: f64,
    /// Normal share of the tip speed.
    pub align: f64,
    /// Position controller time constant (s).
    pub tau_p_s: f64,
    /// Motor lag (s).
    pub tau_m_s: f64,
    /// Deadband (rad).
    pub deadband_rad: f64,
    /// Top speed (rad/s).
    pub max_speed_rad_s: f64,
    /// Joint restitution at an impact.
    pub restitution: f64,
    /// Backlash bounding a rebound (rad).
    pub backlash_rad: f64,
    /// Error beyond which pressing counts towards a stall (rad).
    pub stall_error_rad: f64,
    /// Time pressing beyond the stall error before halting (s).
    pub stall_time_s: f64,
    /// Indentation of the pad under a full press (rad).
    pub indent_rad: f64,
    /// Normal tip speed below which a contact is silent (m/s).
    pub min_tip_speed_m_s: f64,
}

impl FingerParams {
    /// Session values of the joint (contact values come from the pad's settings).
    pub(crate) fn draw(
        finger: &FingerSim,
        restitution: f64,
        backlash_rad: f64,
        min_tip_speed_m_s: f64,
        draw: &mut Draw<'_>,
    ) -> Self {
        Self {
            pad_angle_rad: draw.span(finger.pad_angle_rad),
            lever_scale: draw.span(finger.lever_scale),
            align: draw.span(finger.align),
            tau_p_s: draw.span(finger.tau_p_ms) * 1e-3,
            tau_m_s: draw.span(finger.tau_m_ms) * 1e-3,
            deadband_rad: draw.span(finger.deadband_deg).to_radians(),
            max_speed_rad_s: draw.span(finger.max_speed_rad_s).min(SPEED_MAX_RAD_S),
            restitution,
            backlash_rad,
            stall_error_rad: draw.span(finger.stall_error_deg).to_radians(),
            stall_time_s: draw.span(finger.stall_time_ms) * 1e-3,
            indent_rad: finger.indent_rad,
            min_tip_speed_m_s,
        }
    }

    /// This session's values varied for one episode: dynamics by ±`frac`, the pad by `pad_angle_rad`.
    pub(crate) fn for_episode(&self, frac: f64, pad_angle_rad: f64, rng: &mut ChaCha8Rng) -> Self {
        let mut vary = |v: f64| v * uniform(rng, 1.0 - frac, 1.0 + frac);
        Self {
            tau_p_s: vary(self.tau_p_s),
            tau_m_s: vary(self.tau_m_s),
            deadband_rad: vary(self.deadband_rad),
            max_speed_rad_s: vary(self.max_speed_rad_s).min(SPEED_MAX_RAD_S),
            pad_angle_rad,
            ..*self
        }
    }
}

/// An impact of the fingertip on the pad inside a substep.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Impact {
    /// Where in the substep it happened (0 at its start, 1 at its end).
    pub frac: f64,
    /// Normal tip speed at contact (m/s).
    pub tip_speed_m_s: f64,
}

/// What one substep did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct FingerStep {
    /// Joint velocity at the substep's start (rad/s).
    pub velocity_start_rad_s: f64,
    /// Joint velocity at its end (rad/s).
    pub velocity_end_rad_s: f64,
    /// The controller's desired velocity this substep (rad/s).
    pub desired_rad_s: f64,
    /// An audible impact, if one happened.
    pub impact: Option<Impact>,
    /// The fingertip rests on the pad at the end of the substep.
    pub in_contact: bool,
    /// The finger is pressing on the pad with the motor pushing.
    pub pressing: bool,
}

/// The joint state and its position controller.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Finger {
    angle_rad: f64,
    velocity_rad_s: f64,
    target_rad: f64,
    blocked: bool,
    in_contact: bool,
    rebounding: bool,
    press_s: f64,
    desired_rad_s: f64,
    lag: (f64, f64),
}

impl Finger {
    /// A finger at rest at `angle_rad`, targeting it.
    pub(crate) fn at_rest(angle_rad: f64) -> Self {
        let angle_rad = angle_rad.clamp(SAFE_ANGLE_MIN_RAD, SAFE_ANGLE_MAX_RAD);
        Self {
            angle_rad,
            velocity_rad_s: 0.0,
            target_rad: angle_rad,
            blocked: false,
            in_contact: false,
            rebounding: false,
            press_s: 0.0,
            desired_rad_s: 0.0,
            lag: (f64::NAN, 0.0),
        }
    }

    /// Joint angle (rad).
    pub(crate) fn angle_rad(&self) -> f64 {
        self.angle_rad
    }

    /// Joint velocity (rad/s).
    pub(crate) fn velocity_rad_s(&self) -> f64 {
        self.velocity_rad_s
    }

    /// The target the controller follows (rad).
    pub(crate) fn target_rad(&self) -> f64 {
        self.target_rad
    }

    /// Halt-on-collision is active: flexion is refused.
    pub(crate) fn is_blocked(&self) -> bool {
        self.blocked
    }

    /// The fingertip rests on the pad.
    pub(crate) fn in_contact(&self) -> bool {
        self.in_contact
    }

    /// Sets the joint target (clamped to the joint range); a target behind the finger clears a stall.
    pub(crate) fn set_target(&mut self, target_rad: f64) {
        if !target_rad.is_finite() {
            return;
        }
        self.target_rad = target_rad.clamp(SAFE_ANGLE_MIN_RAD, SAFE_ANGLE_MAX_RAD);
        if self.target_rad < self.angle_rad {
            self.blocked = false;
        }
    }

    fn desired(&self, p: &FingerParams) -> f64 {
        let error = self.target_rad - self.angle_rad;
        if error.abs() <= p.deadband_rad || (self.blocked && error > 0.0) {
            0.0
        } else {
            (error / p.tau_p_s).clamp(-p.max_speed_rad_s, p.max_speed_rad_s)
        }
    }

    /// Advances one substep.
    pub(crate) fn step(&mut self, p: &FingerParams) -> FingerStep {
        let h = SUBSTEP_S;
        let start = self.velocity_rad_s;
        let desired = self.desired(p);
        self.desired_rad_s = desired;
        let mut impact = None;
        if self.in_contact && desired >= 0.0 {
            self.press(p, desired);
        } else {
            if self.lag.0 != p.tau_m_s {
                self.lag = (p.tau_m_s, libm::exp(-h / p.tau_m_s));
            }
            let a = self.lag.1;
            let next_v = desired + (self.velocity_rad_s - desired) * a;
            let next_angle = self.angle_rad
                + h * desired
                + (self.velocity_rad_s - desired) * p.tau_m_s * (1.0 - a);
            impact = self.move_to(p, next_angle, next_v);
        }
        if self.angle_rad <= SAFE_ANGLE_MIN_RAD && self.velocity_rad_s < 0.0
            || self.angle_rad >= SAFE_ANGLE_MAX_RAD && self.velocity_rad_s > 0.0
        {
            self.velocity_rad_s = 0.0;
        }
        self.angle_rad = self.angle_rad.clamp(SAFE_ANGLE_MIN_RAD, SAFE_ANGLE_MAX_RAD);
        FingerStep {
            velocity_start_rad_s: start,
            velocity_end_rad_s: self.velocity_rad_s,
            desired_rad_s: desired,
            impact,
            in_contact: self.in_contact,
            pressing: self.in_contact && desired > 0.0,
        }
    }

    /// Holds the finger on the pad, indented by how hard it pushes, and counts towards a stall.
    fn press(&mut self, p: &FingerParams, desired: f64) {
        self.velocity_rad_s = 0.0;
        let push = ((self.target_rad - p.pad_angle_rad) / p.stall_error_rad).clamp(0.0, 1.0);
        let depth = if desired > 0.0 { push } else { 0.0 };
        self.angle_rad = self.angle_rad.max(p.pad_angle_rad + p.indent_rad * depth);
        if desired > 0.0 && self.target_rad - self.angle_rad > p.stall_error_rad {
            self.press_s += SUBSTEP_S;
            if self.press_s >= p.stall_time_s {
                self.blocked = true;
            }
        } else {
            self.press_s = 0.0;
        }
    }

    /// Moves freely to the candidate state, handling a crossing of the pad surface.
    fn move_to(&mut self, p: &FingerParams, next_angle: f64, next_v: f64) -> Option<Impact> {
        let pad = p.pad_angle_rad;
        if self.in_contact {
            // Leaving the pad: the finger lifts off once it is back behind the surface.
            self.angle_rad = next_angle;
            self.velocity_rad_s = next_v;
            if next_angle < pad {
                self.in_contact = false;
                self.press_s = 0.0;
            }
            return None;
        }
        if self.rebounding && next_angle < pad - p.backlash_rad {
            // The rebound stays inside the gear backlash: the motor side does not follow it.
            self.angle_rad = pad - p.backlash_rad;
            self.velocity_rad_s = next_v.max(0.0);
            self.rebounding = false;
            return None;
        }
        if self.angle_rad < pad && next_angle >= pad {
            let frac = ((pad - self.angle_rad) / (next_angle - self.angle_rad)).clamp(0.0, 1.0);
            let v_cross = self.velocity_rad_s + (next_v - self.velocity_rad_s) * frac;
            let tip = v_cross.max(0.0) * lever_m_per_rad(pad) * p.lever_scale * p.align;
            self.angle_rad = pad;
            let rebound = p.restitution * v_cross.max(0.0);
            let rebound_tip = rebound * lever_m_per_rad(pad) * p.lever_scale * p.align;
            if rebound_tip >= p.min_tip_speed_m_s {
                self.velocity_rad_s = -rebound;
                self.angle_rad = pad - 1e-9;
                self.rebounding = true;
            } else {
                self.velocity_rad_s = 0.0;
                self.in_contact = true;
                self.rebounding = false;
            }
            return (tip >= p.min_tip_speed_m_s).then_some(Impact {
                frac,
                tip_speed_m_s: tip,
            });
        }
        self.angle_rad = next_angle;
        self.velocity_rad_s = next_v;
        if self.rebounding && next_v < 0.0 && self.target_rad < pad {
            self.rebounding = false;
        }
        None
    }

    /// A motor current estimate (A): acceleration and friction while moving, push while pressing.
    pub(crate) fn current_a(&self, p: &FingerParams) -> f64 {
        const STALL_A: f64 = 0.6;
        const FRICTION_A: f64 = 0.08;
        if self.blocked {
            return 0.0;
        }
        if self.in_contact {
            let push = ((self.target_rad - self.angle_rad) / p.stall_error_rad).clamp(0.0, 1.0);
            return STALL_A * push;
        }
        let accel = (self.desired_rad_s - self.velocity_rad_s) / p.max_speed_rad_s;
        let friction = if self.velocity_rad_s.abs() > 1e-3 {
            self.velocity_rad_s.signum() * FRICTION_A
        } else {
            0.0
        };
        (STALL_A * accel + friction).clamp(-STALL_A, STALL_A)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    pub(crate) fn nominal() -> FingerParams {
        FingerParams {
            pad_angle_rad: 0.675,
            lever_scale: 1.0,
            align: 0.85,
            tau_p_s: 0.03,
            tau_m_s: 0.008,
            deadband_rad: 0.3f64.to_radians(),
            max_speed_rad_s: 8.07,
            restitution: 0.1,
            backlash_rad: 1f64.to_radians(),
            stall_error_rad: 3.5f64.to_radians(),
            stall_time_s: 0.01,
            indent_rad: 0.015,
            min_tip_speed_m_s: 0.02,
        }
    }

    fn run(sut: &mut Finger, p: &FingerParams, seconds: f64) -> Vec<FingerStep> {
        let n = (seconds / SUBSTEP_S).round() as usize;
        (0..n).map(|_| sut.step(p)).collect()
    }

    #[test]
    fn lever_matches_the_spec_points() {
        assert!((lever_m_per_rad(0.087) - 0.122).abs() < 1e-9);
        assert!((lever_m_per_rad(0.5) - 0.115).abs() < 1e-9);
        assert!((lever_m_per_rad(1.047) - 0.099).abs() < 1e-9);
    }

    #[test]
    fn a_free_move_settles_on_the_target_within_the_deadband() {
        let mut p = nominal();
        p.pad_angle_rad = 0.95;
        let mut sut = Finger::at_rest(0.087);
        sut.set_target(0.6);
        run(&mut sut, &p, 0.5);
        assert!(
            (sut.angle_rad() - 0.6).abs() <= p.deadband_rad + 1e-6,
            "{}",
            sut.angle_rad()
        );
    }

    #[test]
    fn a_full_close_takes_about_two_hundred_milliseconds() {
        let mut p = nominal();
        p.pad_angle_rad = 0.99;
        let mut probe = Finger::at_rest(0.087);
        probe.set_target(1.047);
        let n = (0..2000)
            .position(|_| {
                probe.step(&p);
                probe.angle_rad() > 0.95
            })
            .unwrap();
        let t = n as f64 * SUBSTEP_S;
        assert!((0.1..0.3).contains(&t), "{t}");
    }

    #[test]
    fn contact_stops_the_finger_at_the_pad_with_one_audible_impact() {
        let p = nominal();
        let mut sut = Finger::at_rest(0.087);
        sut.set_target(0.8);
        let steps = run(&mut sut, &p, 0.3);
        assert!(sut.in_contact());
        assert!(sut.angle_rad() <= p.pad_angle_rad + p.indent_rad + 1e-9);
        assert!(sut.angle_rad() >= p.pad_angle_rad);
        let impacts: Vec<_> = steps.iter().filter_map(|s| s.impact).collect();
        assert!(!impacts.is_empty());
        let first = impacts[0].tip_speed_m_s;
        assert!(first > 0.3, "{first}");
        assert!(
            impacts
                .iter()
                .skip(1)
                .all(|i| i.tip_speed_m_s < first * 0.5)
        );
    }

    #[test]
    fn a_stall_blocks_flexion_then_clears_when_commanded_back() {
        let p = nominal();
        let mut sut = Finger::at_rest(0.087);
        sut.set_target(1.047);
        run(&mut sut, &p, 0.3);
        assert!(sut.is_blocked());
        let held = sut.angle_rad();
        run(&mut sut, &p, 0.1);
        assert_eq!(sut.angle_rad(), held);
        assert_eq!(sut.current_a(&p), 0.0);
        sut.set_target(0.3);
        assert!(!sut.is_blocked());
        run(&mut sut, &p, 0.3);
        assert!(!sut.in_contact());
        assert!((sut.angle_rad() - 0.3).abs() < 0.01, "{}", sut.angle_rad());
    }

    #[test]
    fn a_light_press_below_the_stall_error_does_not_stall() {
        let p = nominal();
        let mut sut = Finger::at_rest(0.087);
        sut.set_target(p.pad_angle_rad + 0.02);
        run(&mut sut, &p, 0.5);
        assert!(sut.in_contact());
        assert!(!sut.is_blocked());
    }

    #[test]
    fn faster_approach_gives_a_faster_impact() {
        let p = nominal();
        let speed = |target: f64| {
            let mut sut = Finger::at_rest(0.087);
            sut.set_target(target);
            run(&mut sut, &p, 0.4)
                .iter()
                .find_map(|s| s.impact)
                .map(|i| i.tip_speed_m_s)
                .unwrap_or(0.0)
        };
        assert!(speed(0.75) < speed(1.0));
    }

    #[test]
    fn non_finite_targets_are_ignored() {
        let mut sut = Finger::at_rest(0.3);
        sut.set_target(f64::NAN);
        assert_eq!(sut.target_rad(), 0.3);
    }

    proptest! {
        #[test]
        fn the_finger_never_leaves_its_range_nor_exceeds_its_speed(
            targets in proptest::collection::vec(-1.0f64..3.0, 1..40),
            pad in 0.4f64..0.95,
            hold in 1usize..200,
        ) {
            let mut p = nominal();
            p.pad_angle_rad = pad;
            p.restitution = 0.3;
            let mut sut = Finger::at_rest(0.087);
            for t in targets {
                sut.set_target(t);
                for _ in 0..hold {
                    sut.step(&p);
                    prop_assert!(sut.angle_rad() >= SAFE_ANGLE_MIN_RAD);
                    prop_assert!(sut.angle_rad() <= SAFE_ANGLE_MAX_RAD);
                    prop_assert!(sut.velocity_rad_s().abs() <= SPEED_MAX_RAD_S);
                    prop_assert!(sut.angle_rad() <= pad + p.indent_rad + 1e-9);
                }
            }
        }
    }
}
