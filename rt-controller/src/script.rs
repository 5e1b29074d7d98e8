//! The hand-written open-loop baseline: [`ScriptedTap`] moves the finger at a chosen speed
//! towards the pad at fixed times, then back, through any [`OpenLoopPolicy`] consumer.
//!
//! A stroke starting at `t_k` ramps the target from rest (or from its `ramp_from_rad`, nearer
//! the pad, for a short one) at `speed_rad_s` up to `reach_rad` (beyond any pad angle), holds it
//! for `dwell_s`, then steps back to rest; the joint's own controller sets the return speed.
//! Being open loop, it can miss the pad when the randomised world is at its slow, far extreme
//! (τ_p near 60 ms with the pad near 0.95 rad), and it presses (muting the ring) until the
//! return; a learner has to do better. The finger tracks the
//! ramp with a lag of about `speed·τ_p`, so it meets the pad at roughly `speed`. Times are
//! chosen so the first tap sounds near 0.25 s and a double's second one about 0.35 s later,
//! like the human references.

use shared::config::{ControlSettings, SAFE_ANGLE_MAX_RAD, SAFE_ANGLE_MIN_RAD};

/// Something that maps episode time to a joint target: the open-loop shape of a policy.
pub trait OpenLoopPolicy {
    /// Joint target (rad) at `t_s` seconds into the episode.
    fn target_rad(&self, t_s: f64) -> f64;
}

/// Single or double tap.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TapKind {
    /// One tap.
    Single,
    /// Two taps.
    Double,
}

impl std::str::FromStr for TapKind {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "single" => Ok(Self::Single),
            "double" => Ok(Self::Double),
            other => Err(format!("unknown tap kind `{other}` (single, double)")),
        }
    }
}

/// Most strokes a script holds.
pub const MAX_STROKES: usize = 4;

/// The scripted tap: stroke start times, speeds and geometry.
///
/// It is also the warm start's plan (`crate::warm_start`), which moves each stroke's start and
/// speed until the rig's tap sounds like the reference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScriptedTap {
    /// Stroke start times (s), increasing; only the first `strokes` are used.
    pub starts_s: [f64; MAX_STROKES],
    /// Ramp speed of each stroke's target towards the pad (rad/s); only the first `strokes`.
    pub speeds_rad_s: [f64; MAX_STROKES],
    /// Where each stroke's ramp starts (rad): the rest angle for a stroke from rest, nearer the
    /// pad for a short one, whose target first steps there (at the safety guard's velocity
    /// limit); only the first `strokes`.
    pub ramp_from_rad: [f64; MAX_STROKES],
    /// Number of strokes (1 to [`MAX_STROKES`]).
    pub strokes: usize,
    /// Rest angle (rad).
    pub rest_rad: f64,
    /// Where the ramp stops (rad).
    pub reach_rad: f64,
    /// How long the target holds at `reach_rad` before stepping back (s).
    pub dwell_s: f64,
}

impl ScriptedTap {
    /// Default start of the first stroke (s).
    pub const FIRST_START_S: f64 = 0.17;
    /// Default spacing of a double's strokes (s).
    pub const DOUBLE_SPACING_S: f64 = 0.35;
    /// Default hold at the end of the ramp (s): long enough for the slowest randomised joint
    /// (τ_p up to 60 ms plus motor lag and command latency) to reach any pad angle.
    pub const DEFAULT_DWELL_S: f64 = 0.06;
    /// Default speed (rad/s).
    pub const DEFAULT_SPEED_RAD_S: f64 = 7.0;
    /// Slowest ramp a stroke may have (rad/s).
    pub const MIN_SPEED_RAD_S: f64 = 0.1;

    /// The default script of `kind` at `speed_rad_s`.
    pub fn new(kind: TapKind, speed_rad_s: f64) -> Self {
        let first = Self::FIRST_START_S;
        let mut starts_s = [first; MAX_STROKES];
        for (k, start) in starts_s.iter_mut().enumerate() {
            *start = first + k as f64 * Self::DOUBLE_SPACING_S;
        }
        Self {
            starts_s,
            speeds_rad_s: [speed_rad_s.max(Self::MIN_SPEED_RAD_S); MAX_STROKES],
            ramp_from_rad: [SAFE_ANGLE_MIN_RAD; MAX_STROKES],
            strokes: match kind {
                TapKind::Single => 1,
                TapKind::Double => 2,
            },
            rest_rad: SAFE_ANGLE_MIN_RAD,
            reach_rad: SAFE_ANGLE_MAX_RAD,
            dwell_s: Self::DEFAULT_DWELL_S,
        }
    }
}

impl ScriptedTap {
    /// One stroke from `control`'s rest angle to its upper joint limit at `speed_rad_s`,
    /// starting at `start_s`: a probe that reaches the pad wherever it is.
    pub fn single_stroke(control: &ControlSettings, start_s: f64, speed_rad_s: f64) -> Self {
        Self::single_stroke_between(
            control.rest_angle_rad,
            control.angle_max_rad,
            start_s,
            speed_rad_s,
        )
    }

    /// One stroke from `rest_rad` to `reach_rad` at `speed_rad_s`, starting at `start_s`.
    pub fn single_stroke_between(
        rest_rad: impl Into<f64>,
        reach_rad: impl Into<f64>,
        start_s: f64,
        speed_rad_s: impl Into<f64>,
    ) -> Self {
        let rest_rad = rest_rad.into();
        Self {
            starts_s: [start_s; MAX_STROKES],
            speeds_rad_s: [speed_rad_s.into().max(Self::MIN_SPEED_RAD_S); MAX_STROKES],
            ramp_from_rad: [rest_rad; MAX_STROKES],
            strokes: 1,
            rest_rad,
            reach_rad: reach_rad.into(),
            dwell_s: Self::DEFAULT_DWELL_S,
        }
    }
}

impl OpenLoopPolicy for ScriptedTap {
    fn target_rad(&self, t_s: f64) -> f64 {
        let current = self
            .starts_s
            .iter()
            .zip(&self.speeds_rad_s)
            .zip(&self.ramp_from_rad)
            .take(self.strokes)
            .rfind(|&((&start, _), _)| start <= t_s);
        let Some(((&start, &speed), &from)) = current else {
            return self.rest_rad;
        };
        let speed = speed.max(Self::MIN_SPEED_RAD_S);
        let from = from.min(self.reach_rad).max(self.rest_rad);
        let go_s = (self.reach_rad - from).max(0.0) / speed;
        let t = t_s - start;
        if t < go_s {
            from + speed * t
        } else if t < go_s + self.dwell_s {
            self.reach_rad
        } else {
            self.rest_rad
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stroke_ramps_at_its_speed_then_returns_to_rest() {
        let sut = ScriptedTap::new(TapKind::Single, 4.0);
        assert_eq!(sut.target_rad(0.0), sut.rest_rad);
        let t = ScriptedTap::FIRST_START_S + 0.05;
        assert!((sut.target_rad(t) - (sut.rest_rad + 0.2)).abs() < 1e-9);
        assert_eq!(sut.target_rad(0.9), sut.rest_rad);
    }

    #[test]
    fn a_double_strikes_twice_and_a_single_once() {
        let count = |kind| {
            let sut = ScriptedTap::new(kind, 7.0);
            (0..1000)
                .map(|i| sut.target_rad(i as f64 / 1000.0) > 0.6)
                .collect::<Vec<_>>()
                .windows(2)
                .filter(|w| !w[0] && w[1])
                .count()
        };
        assert_eq!(count(TapKind::Single), 1);
        assert_eq!(count(TapKind::Double), 2);
    }

    #[test]
    fn each_stroke_ramps_at_its_own_speed() {
        let mut sut = ScriptedTap::new(TapKind::Double, 4.0);
        sut.speeds_rad_s[1] = 2.0;
        let second = sut.starts_s[1];
        assert!((sut.target_rad(second + 0.05) - (sut.rest_rad + 0.1)).abs() < 1e-9);
        assert!(
            (sut.target_rad(ScriptedTap::FIRST_START_S + 0.05) - (sut.rest_rad + 0.2)).abs() < 1e-9
        );
    }

    #[test]
    fn a_stroke_ramps_from_where_its_ramp_starts() {
        let mut sut = ScriptedTap::new(TapKind::Double, 4.0);
        sut.ramp_from_rad[1] = 0.5;
        let second = sut.starts_s[1];
        assert!((sut.target_rad(second) - 0.5).abs() < 1e-9);
        assert!((sut.target_rad(second + 0.05) - 0.7).abs() < 1e-9);
        let first = ScriptedTap::FIRST_START_S;
        assert!((sut.target_rad(first + 0.05) - (sut.rest_rad + 0.2)).abs() < 1e-9);
        // It holds at the reach for the dwell once there, and returns to rest.
        let there_s = second + (sut.reach_rad - 0.5) / 4.0;
        assert_eq!(sut.target_rad(there_s + sut.dwell_s / 2.0), sut.reach_rad);
        assert_eq!(sut.target_rad(there_s + sut.dwell_s * 1.5), sut.rest_rad);
    }

    #[test]
    fn a_single_stroke_runs_from_rest_to_the_upper_limit_at_its_speed() {
        let control = ControlSettings::default();
        let sut = ScriptedTap::single_stroke(&control, 0.2, 8.0);
        assert_eq!(sut.strokes, 1);
        assert_eq!(sut.target_rad(0.1), control.rest_angle_rad);
        assert!((sut.target_rad(0.21) - (control.rest_angle_rad + 0.08)).abs() < 1e-9);
        assert_eq!(
            sut.target_rad(0.2 + 0.9 / 8.0 + 0.01),
            control.angle_max_rad
        );
    }

    #[test]
    fn tap_kinds_parse_and_unknown_ones_are_rejected() {
        assert_eq!("double".parse::<TapKind>(), Ok(TapKind::Double));
        assert!("triple".parse::<TapKind>().is_err());
    }
}
