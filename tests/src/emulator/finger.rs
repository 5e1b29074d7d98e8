//! One emulated finger joint: [`FingerModel`] with its [`FingerParams`].
//!
//! The model follows the simulator spec (sim-spec §1, §4): a rate-limited proportional position
//! loop with a first-order motor lag, stepped exactly for a constant commanded speed.
//!
//! | Step | Formula |
//! |---|---|
//! | commanded speed | `ω_des = clamp((θ_cmd − θ)/τ_p, ±ω_max)`, 0 inside the deadband |
//! | motor lag | `ω' = ω_des + (ω − ω_des)·a`, `a = exp(−h/τ_m)` |
//! | angle | `θ' = θ + h·ω_des + (ω − ω_des)·τ_m·(1 − a)` |
//!
//! There is no pad and no stall here: the emulator checks the serial link, not the acoustics.

/// Dynamics of a finger joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FingerParams {
    /// Position-loop time constant (s).
    pub tau_p_s: f64,
    /// Motor lag time constant (s).
    pub tau_m_s: f64,
    /// Speed limit (rad/s).
    pub max_speed_rad_s: f64,
    /// No motion is commanded while the error is smaller than this (rad).
    pub deadband_rad: f64,
    /// Integration step (ns).
    pub substep_ns: u64,
}

impl Default for FingerParams {
    /// The spec's nominal values: τ_p 30 ms, τ_m 8 ms, 8.07 rad/s, 0.3° deadband, 4.41 kHz steps.
    fn default() -> Self {
        Self {
            tau_p_s: 0.030,
            tau_m_s: 0.008,
            max_speed_rad_s: 8.07,
            deadband_rad: 0.3f64.to_radians(),
            substep_ns: 1_000_000_000 / 4_410,
        }
    }
}

/// A joint that follows its target with the dynamics of [`FingerParams`].
#[derive(Debug, Clone, PartialEq)]
pub struct FingerModel {
    params: FingerParams,
    limits_rad: [f64; 2],
    angle_rad: f64,
    velocity_rad_s: f64,
    target_rad: f64,
    commanded_speed_rad_s: f64,
    t_ns: u64,
}

impl FingerModel {
    /// A joint at rest at `angle_rad` (clamped into `limits_rad`) at time `t_ns`.
    pub fn new(params: FingerParams, limits_rad: [f64; 2], angle_rad: f64, t_ns: u64) -> Self {
        let angle_rad = angle_rad.clamp(limits_rad[0], limits_rad[1]);
        Self {
            params,
            limits_rad,
            angle_rad,
            velocity_rad_s: 0.0,
            target_rad: angle_rad,
            commanded_speed_rad_s: 0.0,
            t_ns,
        }
    }

    /// Sets the target, clamped into the joint's limits.
    pub fn set_target(&mut self, target_rad: f64) {
        self.target_rad = target_rad.clamp(self.limits_rad[0], self.limits_rad[1]);
    }

    /// Holds the current angle.
    pub fn hold(&mut self) {
        self.target_rad = self.angle_rad;
    }

    /// Integrates up to `t_ns` in whole substeps (earlier times are ignored).
    pub fn advance_to(&mut self, t_ns: u64) {
        let step_ns = self.params.substep_ns.max(1);
        while self.t_ns.saturating_add(step_ns) <= t_ns {
            self.step(step_ns as f64 * 1e-9);
            self.t_ns += step_ns;
        }
    }

    fn step(&mut self, h_s: f64) {
        let p = self.params;
        let error_rad = self.target_rad - self.angle_rad;
        let speed = if error_rad.abs() < p.deadband_rad {
            0.0
        } else {
            (error_rad / p.tau_p_s).clamp(-p.max_speed_rad_s, p.max_speed_rad_s)
        };
        let a = (-h_s / p.tau_m_s).exp();
        let lag = self.velocity_rad_s - speed;
        self.angle_rad += h_s * speed + lag * p.tau_m_s * (1.0 - a);
        self.velocity_rad_s = speed + lag * a;
        self.commanded_speed_rad_s = speed;
        let [low, high] = self.limits_rad;
        if self.angle_rad <= low || self.angle_rad >= high {
            self.angle_rad = self.angle_rad.clamp(low, high);
            self.velocity_rad_s = 0.0;
        }
    }

    /// Joint angle (rad).
    pub fn angle_rad(&self) -> f64 {
        self.angle_rad
    }

    /// Joint velocity (rad/s).
    pub fn velocity_rad_s(&self) -> f64 {
        self.velocity_rad_s
    }

    /// Target (rad).
    pub fn target_rad(&self) -> f64 {
        self.target_rad
    }

    /// Speed the position loop asks for (rad/s).
    pub fn commanded_speed_rad_s(&self) -> f64 {
        self.commanded_speed_rad_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const RANGE: [f64; 2] = [0.0, 1.74];

    fn seconds(s: f64) -> u64 {
        (s * 1e9) as u64
    }

    #[test]
    fn finger_settles_on_its_target_within_the_deadband() {
        let mut sut = FingerModel::new(FingerParams::default(), RANGE, 0.1, 0);
        sut.set_target(0.9);
        sut.advance_to(seconds(0.5));
        assert!((sut.angle_rad() - 0.9).abs() < FingerParams::default().deadband_rad);
        assert!(sut.velocity_rad_s().abs() < 0.05);
    }

    #[test]
    fn speed_never_exceeds_the_limit() {
        let mut sut = FingerModel::new(FingerParams::default(), RANGE, 0.0, 0);
        sut.set_target(1.7);
        let mut peak = 0f64;
        for k in 1..=400 {
            sut.advance_to(seconds(k as f64 * 1e-3));
            peak = peak.max(sut.velocity_rad_s().abs());
        }
        assert!(peak <= 8.07 + 1e-9, "{peak}");
        assert!(
            peak > 7.5,
            "a 1.7 rad step reaches close to full speed: {peak}"
        );
    }

    #[test]
    fn a_full_close_takes_about_a_fifth_of_a_second() {
        let mut sut = FingerModel::new(FingerParams::default(), RANGE, 0.0, 0);
        sut.set_target(1.74);
        sut.advance_to(seconds(0.15));
        assert!(sut.angle_rad() < 1.6, "too fast: {}", sut.angle_rad());
        sut.advance_to(seconds(0.35));
        assert!(sut.angle_rad() > 1.7, "too slow: {}", sut.angle_rad());
    }

    #[test]
    fn targets_and_angles_stay_inside_the_limits() {
        let mut sut = FingerModel::new(FingerParams::default(), [0.0, 1.0], 2.0, 0);
        assert_eq!(sut.angle_rad(), 1.0);
        sut.set_target(-3.0);
        assert_eq!(sut.target_rad(), 0.0);
        sut.advance_to(seconds(1.0));
        assert!(sut.angle_rad() >= 0.0);
    }

    #[test]
    fn hold_stops_the_finger_where_it_is() {
        let mut sut = FingerModel::new(FingerParams::default(), RANGE, 0.2, 0);
        sut.set_target(1.5);
        sut.advance_to(seconds(0.05));
        sut.hold();
        let held = sut.angle_rad();
        sut.advance_to(seconds(0.5));
        // The motor lag carries it a little past the hold point, then the loop pulls it back.
        assert!(
            (sut.angle_rad() - held).abs() < 0.06,
            "{} vs {held}",
            sut.angle_rad()
        );
    }

    #[test]
    fn time_going_backwards_changes_nothing() {
        let mut sut = FingerModel::new(FingerParams::default(), RANGE, 0.2, seconds(1.0));
        sut.set_target(1.0);
        sut.advance_to(seconds(0.5));
        assert_eq!(sut.angle_rad(), 0.2);
    }
}
