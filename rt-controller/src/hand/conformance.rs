//! A conformance suite every [`Hand`] must pass, written once and generic over the hand and
//! its clock: [`ConformanceSpec`] (what to expect), one public function per rule returning
//! [`ConformanceFailure`] on a breach, and [`hand_conformance_tests!`](crate::hand_conformance_tests)
//! which turns a constructor into one `#[test]` per rule.
//!
//! # The rules
//!
//! | Rule | Check |
//! |---|---|
//! | [`calls_before_connect_are_refused`] | `read_state`, `command`, `activate`, `deactivate` → `NotConnected` |
//! | [`connect_gives_a_readable_state_and_no_motion`] | after `connect` the state reads and the finger stays put |
//! | [`commands_before_activate_are_refused`] | `command` → `NotActive` after `connect` and after `deactivate` |
//! | [`lifecycle_calls_are_idempotent`] | a second `connect`, `activate` or `deactivate` succeeds and changes nothing |
//! | [`finger_settles_on_a_commanded_target`] | the measured angle reaches and holds two targets |
//! | [`finger_stays_within_joint_limits`] | driven between the limits, no reading leaves them |
//! | [`deactivate_returns_the_finger_to_rest`] | after `deactivate` the finger ends at the rest angle |
//! | [`hand_can_be_activated_again`] | `activate` after `deactivate` accepts commands again |
//! | [`state_timestamps_follow_the_clock`] | `t_ns` never decreases and never runs ahead of the clock |
//!
//! The suite drives time only through the [`Clock`] it is given: a [`crate::clock::SimClock`]
//! for a simulated hand (time jumps), a [`crate::clock::MonotonicClock`] for a real link.

use shared::config::{SAFE_ANGLE_MAX_RAD, SAFE_ANGLE_MIN_RAD};
use thiserror::Error;

use super::{FingerState, Hand, HandError};
use crate::clock::Clock;

/// What a conforming hand is expected to do.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConformanceSpec {
    /// The angle `deactivate` returns to (rad).
    pub rest_angle_rad: f32,
    /// The commanded range `[min, max]` (rad).
    pub limits_rad: [f32; 2],
    /// How close a settled finger must be to its target (rad).
    pub tolerance_rad: f32,
    /// Control period used to drive the hand (ns).
    pub period_ns: u64,
    /// Longest time allowed to reach a target or rest (ns).
    pub settle_timeout_ns: u64,
}

impl Default for ConformanceSpec {
    /// The project's joint range and rest angle, a 10 ms period and 2 s to settle.
    fn default() -> Self {
        Self {
            rest_angle_rad: SAFE_ANGLE_MIN_RAD as f32,
            limits_rad: [SAFE_ANGLE_MIN_RAD as f32, SAFE_ANGLE_MAX_RAD as f32],
            tolerance_rad: 0.02,
            period_ns: 10_000_000,
            settle_timeout_ns: 2_000_000_000,
        }
    }
}

/// A broken rule: which one and what was seen.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("{rule}: {observed}")]
pub struct ConformanceFailure {
    /// The rule's function name.
    pub rule: &'static str,
    /// What happened instead.
    pub observed: String,
}

/// The outcome of one rule.
pub type RuleResult = Result<(), ConformanceFailure>;

/// Readings in a row within tolerance that count as settled.
const SETTLED_READINGS: u32 = 5;
/// How long `connect` alone must leave the finger still (ns).
const STILL_WINDOW_NS: u64 = 200_000_000;

fn fail(rule: &'static str, observed: String) -> ConformanceFailure {
    ConformanceFailure { rule, observed }
}

fn expect_ok<T>(
    rule: &'static str,
    what: &str,
    result: Result<T, HandError>,
) -> Result<T, ConformanceFailure> {
    result.map_err(|e| fail(rule, format!("{what} failed: {e}")))
}

fn expect_err<T: std::fmt::Debug>(
    rule: &'static str,
    what: &str,
    result: Result<T, HandError>,
    expected: HandError,
) -> RuleResult {
    match result {
        Err(e) if e == expected => Ok(()),
        other => Err(fail(
            rule,
            format!("{what}: expected Err({expected:?}), got {other:?}"),
        )),
    }
}

fn connect_and_activate<H: Hand, C: Clock>(
    rule: &'static str,
    hand: &mut H,
    clock: &C,
) -> RuleResult {
    expect_ok(rule, "connect", hand.connect(clock.now_ns()))?;
    expect_ok(rule, "activate", hand.activate(clock.now_ns()))
}

/// Commands `target_rad` every period until the finger has been within tolerance for
/// [`SETTLED_READINGS`] readings; every reading goes through `observe` first.
fn settle_on<H: Hand, C: Clock>(
    rule: &'static str,
    hand: &mut H,
    clock: &mut C,
    spec: &ConformanceSpec,
    target_rad: f32,
    observe: &mut dyn FnMut(&FingerState) -> RuleResult,
) -> RuleResult {
    let start_ns = clock.now_ns();
    let mut settled = 0u32;
    let mut last = None;
    while clock.now_ns().saturating_sub(start_ns) <= spec.settle_timeout_ns {
        let now_ns = clock.now_ns();
        let state = expect_ok(rule, "read_state", hand.read_state(now_ns))?;
        observe(&state)?;
        last = Some(state.angle_rad);
        if (state.angle_rad - target_rad).abs() <= spec.tolerance_rad {
            settled += 1;
            if settled >= SETTLED_READINGS {
                return Ok(());
            }
        } else {
            settled = 0;
        }
        expect_ok(rule, "command", hand.command(now_ns, target_rad))?;
        clock.sleep_until_ns(now_ns.saturating_add(spec.period_ns));
    }
    Err(fail(
        rule,
        format!("did not settle on {target_rad} rad in time; last angle {last:?} rad"),
    ))
}

/// `read_state`, `command`, `activate` and `deactivate` before `connect` give `NotConnected`.
pub fn calls_before_connect_are_refused<H: Hand, C: Clock>(
    hand: &mut H,
    clock: &mut C,
    _spec: &ConformanceSpec,
) -> RuleResult {
    const RULE: &str = "calls_before_connect_are_refused";
    let now_ns = clock.now_ns();
    expect_err(
        RULE,
        "read_state",
        hand.read_state(now_ns),
        HandError::NotConnected,
    )?;
    expect_err(
        RULE,
        "command",
        hand.command(now_ns, 0.5),
        HandError::NotConnected,
    )?;
    expect_err(
        RULE,
        "activate",
        hand.activate(now_ns),
        HandError::NotConnected,
    )?;
    expect_err(
        RULE,
        "deactivate",
        hand.deactivate(now_ns),
        HandError::NotConnected,
    )
}

/// After `connect` alone the state is readable and finite, and the finger does not move.
pub fn connect_gives_a_readable_state_and_no_motion<H: Hand, C: Clock>(
    hand: &mut H,
    clock: &mut C,
    spec: &ConformanceSpec,
) -> RuleResult {
    const RULE: &str = "connect_gives_a_readable_state_and_no_motion";
    expect_ok(RULE, "connect", hand.connect(clock.now_ns()))?;
    let first = expect_ok(RULE, "read_state", hand.read_state(clock.now_ns()))?;
    if !(first.angle_rad.is_finite() && first.velocity_rad_s.is_finite()) {
        return Err(fail(RULE, format!("non-finite state {first:?}")));
    }
    let start_ns = clock.now_ns();
    while clock.now_ns().saturating_sub(start_ns) < STILL_WINDOW_NS {
        let now_ns = clock.now_ns();
        clock.sleep_until_ns(now_ns.saturating_add(spec.period_ns));
        let state = expect_ok(RULE, "read_state", hand.read_state(clock.now_ns()))?;
        if (state.angle_rad - first.angle_rad).abs() > spec.tolerance_rad {
            return Err(fail(
                RULE,
                format!(
                    "moved from {} to {} rad without being activated",
                    first.angle_rad, state.angle_rad
                ),
            ));
        }
    }
    Ok(())
}

/// `command` gives `NotActive` after `connect` and again after `deactivate`.
pub fn commands_before_activate_are_refused<H: Hand, C: Clock>(
    hand: &mut H,
    clock: &mut C,
    _spec: &ConformanceSpec,
) -> RuleResult {
    const RULE: &str = "commands_before_activate_are_refused";
    expect_ok(RULE, "connect", hand.connect(clock.now_ns()))?;
    expect_err(
        RULE,
        "command after connect",
        hand.command(clock.now_ns(), 0.5),
        HandError::NotActive,
    )?;
    expect_ok(RULE, "activate", hand.activate(clock.now_ns()))?;
    expect_ok(RULE, "deactivate", hand.deactivate(clock.now_ns()))?;
    expect_err(
        RULE,
        "command after deactivate",
        hand.command(clock.now_ns(), 0.5),
        HandError::NotActive,
    )
}

/// A second `connect`, `activate` or `deactivate` in a row succeeds.
pub fn lifecycle_calls_are_idempotent<H: Hand, C: Clock>(
    hand: &mut H,
    clock: &mut C,
    _spec: &ConformanceSpec,
) -> RuleResult {
    const RULE: &str = "lifecycle_calls_are_idempotent";
    expect_ok(RULE, "connect", hand.connect(clock.now_ns()))?;
    expect_ok(RULE, "second connect", hand.connect(clock.now_ns()))?;
    expect_ok(RULE, "activate", hand.activate(clock.now_ns()))?;
    expect_ok(RULE, "second activate", hand.activate(clock.now_ns()))?;
    expect_ok(
        RULE,
        "command after second activate",
        hand.command(clock.now_ns(), 0.3),
    )?;
    expect_ok(RULE, "deactivate", hand.deactivate(clock.now_ns()))?;
    expect_ok(RULE, "second deactivate", hand.deactivate(clock.now_ns()))
}

/// The measured angle reaches and holds a target in the upper and then the lower half of the range.
pub fn finger_settles_on_a_commanded_target<H: Hand, C: Clock>(
    hand: &mut H,
    clock: &mut C,
    spec: &ConformanceSpec,
) -> RuleResult {
    const RULE: &str = "finger_settles_on_a_commanded_target";
    let [min_rad, max_rad] = spec.limits_rad;
    connect_and_activate(RULE, hand, clock)?;
    for fraction in [0.75f32, 0.25] {
        let target_rad = min_rad + fraction * (max_rad - min_rad);
        settle_on(RULE, hand, clock, spec, target_rad, &mut |_| Ok(()))?;
    }
    expect_ok(RULE, "deactivate", hand.deactivate(clock.now_ns()))
}

/// Driven to each limit and back, no reading leaves the limits (widened by the tolerance and by
/// wherever the finger started).
pub fn finger_stays_within_joint_limits<H: Hand, C: Clock>(
    hand: &mut H,
    clock: &mut C,
    spec: &ConformanceSpec,
) -> RuleResult {
    const RULE: &str = "finger_stays_within_joint_limits";
    let [min_rad, max_rad] = spec.limits_rad;
    connect_and_activate(RULE, hand, clock)?;
    let start = expect_ok(RULE, "read_state", hand.read_state(clock.now_ns()))?;
    let low_rad = min_rad.min(start.angle_rad) - spec.tolerance_rad;
    let high_rad = max_rad.max(start.angle_rad) + spec.tolerance_rad;
    let mut within = |state: &FingerState| {
        if state.angle_rad >= low_rad && state.angle_rad <= high_rad {
            Ok(())
        } else {
            Err(fail(
                RULE,
                format!(
                    "angle {} rad outside [{low_rad}, {high_rad}]",
                    state.angle_rad
                ),
            ))
        }
    };
    for target_rad in [max_rad, min_rad, max_rad] {
        settle_on(RULE, hand, clock, spec, target_rad, &mut within)?;
    }
    expect_ok(RULE, "deactivate", hand.deactivate(clock.now_ns()))
}

/// After `deactivate` from the upper limit the finger ends within tolerance of rest.
pub fn deactivate_returns_the_finger_to_rest<H: Hand, C: Clock>(
    hand: &mut H,
    clock: &mut C,
    spec: &ConformanceSpec,
) -> RuleResult {
    const RULE: &str = "deactivate_returns_the_finger_to_rest";
    let [_, max_rad] = spec.limits_rad;
    connect_and_activate(RULE, hand, clock)?;
    settle_on(RULE, hand, clock, spec, max_rad, &mut |_| Ok(()))?;
    expect_ok(RULE, "deactivate", hand.deactivate(clock.now_ns()))?;
    let start_ns = clock.now_ns();
    loop {
        let state = expect_ok(RULE, "read_state", hand.read_state(clock.now_ns()))?;
        if (state.angle_rad - spec.rest_angle_rad).abs() <= spec.tolerance_rad {
            return Ok(());
        }
        let now_ns = clock.now_ns();
        if now_ns.saturating_sub(start_ns) > spec.settle_timeout_ns {
            return Err(fail(
                RULE,
                format!(
                    "finger at {} rad, rest is {} rad",
                    state.angle_rad, spec.rest_angle_rad
                ),
            ));
        }
        clock.sleep_until_ns(now_ns.saturating_add(spec.period_ns));
    }
}

/// `activate` after `deactivate` accepts commands again and the finger follows them.
pub fn hand_can_be_activated_again<H: Hand, C: Clock>(
    hand: &mut H,
    clock: &mut C,
    spec: &ConformanceSpec,
) -> RuleResult {
    const RULE: &str = "hand_can_be_activated_again";
    let [min_rad, max_rad] = spec.limits_rad;
    connect_and_activate(RULE, hand, clock)?;
    expect_ok(RULE, "deactivate", hand.deactivate(clock.now_ns()))?;
    expect_ok(RULE, "activate again", hand.activate(clock.now_ns()))?;
    settle_on(
        RULE,
        hand,
        clock,
        spec,
        0.5 * (min_rad + max_rad),
        &mut |_| Ok(()),
    )?;
    expect_ok(RULE, "deactivate", hand.deactivate(clock.now_ns()))
}

/// State timestamps never decrease and never lie ahead of the clock.
pub fn state_timestamps_follow_the_clock<H: Hand, C: Clock>(
    hand: &mut H,
    clock: &mut C,
    spec: &ConformanceSpec,
) -> RuleResult {
    const RULE: &str = "state_timestamps_follow_the_clock";
    const READINGS: u32 = 50;
    let [_, max_rad] = spec.limits_rad;
    connect_and_activate(RULE, hand, clock)?;
    let mut previous_ns = 0u64;
    for _ in 0..READINGS {
        let now_ns = clock.now_ns();
        let state = expect_ok(RULE, "read_state", hand.read_state(now_ns))?;
        let after_ns = clock.now_ns();
        if state.t_ns < previous_ns || state.t_ns > after_ns {
            return Err(fail(
                RULE,
                format!(
                    "t_ns {} after {previous_ns}, clock {after_ns} when read_state returned",
                    state.t_ns
                ),
            ));
        }
        previous_ns = state.t_ns;
        expect_ok(RULE, "command", hand.command(now_ns, max_rad))?;
        clock.sleep_until_ns(now_ns.saturating_add(spec.period_ns));
    }
    expect_ok(RULE, "deactivate", hand.deactivate(clock.now_ns()))
}

/// Expands to one `#[test]` per conformance rule.
///
/// `$make` is called once per test and returns `(hand, clock, guard)`; the guard (an emulator,
/// a temp dir, `()`) lives until the test ends. `$spec` is a [`ConformanceSpec`].
///
/// ```ignore
/// mod serial_hand_on_the_emulator {
///     rt_controller::hand_conformance_tests!(make_hand, ConformanceSpec::default());
/// }
/// ```
#[macro_export]
macro_rules! hand_conformance_tests {
    ($make:expr, $spec:expr) => {
        $crate::hand_conformance_tests!(@rules $make, $spec;
            calls_before_connect_are_refused,
            connect_gives_a_readable_state_and_no_motion,
            commands_before_activate_are_refused,
            lifecycle_calls_are_idempotent,
            finger_settles_on_a_commanded_target,
            finger_stays_within_joint_limits,
            deactivate_returns_the_finger_to_rest,
            hand_can_be_activated_again,
            state_timestamps_follow_the_clock,
        );
    };
    (@rules $make:expr, $spec:expr; $($rule:ident,)+) => {
        $(
            #[test]
            fn $rule() -> Result<(), $crate::hand::conformance::ConformanceFailure> {
                let (mut hand, mut clock, _guard) = ($make)();
                $crate::hand::conformance::$rule(&mut hand, &mut clock, &$spec)
            }
        )+
    };
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::SimClock;

    /// A minimal conforming hand on simulated time: the finger slews at 5 rad/s towards the
    /// target while active and towards rest on `deactivate`.
    struct SlewHand {
        clock: SimClock,
        connected: bool,
        active: bool,
        /// Accepts commands before `activate` (a deliberate breach).
        lax: bool,
        /// Added to every commanded target (a deliberate miscalibration).
        offset_rad: f32,
        angle_rad: f32,
        target_rad: f32,
        t_ns: u64,
    }

    impl SlewHand {
        fn new(clock: SimClock, lax: bool) -> Self {
            let t_ns = clock.now_ns();
            Self {
                clock,
                connected: false,
                active: false,
                lax,
                offset_rad: 0.0,
                angle_rad: 0.3,
                target_rad: 0.3,
                t_ns,
            }
        }

        fn advance(&mut self) {
            let now_ns = self.clock.now_ns();
            let dt_s = now_ns.saturating_sub(self.t_ns) as f32 * 1e-9;
            let step_rad = 5.0 * dt_s;
            let error_rad = self.target_rad - self.angle_rad;
            self.angle_rad += error_rad.clamp(-step_rad, step_rad);
            self.t_ns = now_ns;
        }
    }

    impl Hand for SlewHand {
        fn connect(&mut self, _now_ns: u64) -> Result<(), HandError> {
            self.connected = true;
            Ok(())
        }

        fn activate(&mut self, _now_ns: u64) -> Result<(), HandError> {
            if !self.connected {
                return Err(HandError::NotConnected);
            }
            self.active = true;
            Ok(())
        }

        fn read_state(&mut self, now_ns: u64) -> Result<FingerState, HandError> {
            if !self.connected {
                return Err(HandError::NotConnected);
            }
            self.advance();
            Ok(FingerState {
                t_ns: now_ns,
                angle_rad: self.angle_rad,
                ..FingerState::default()
            })
        }

        fn command(&mut self, _now_ns: u64, target_rad: f32) -> Result<(), HandError> {
            if !self.connected {
                return Err(HandError::NotConnected);
            }
            if !self.active && !self.lax {
                return Err(HandError::NotActive);
            }
            self.advance();
            self.target_rad = target_rad + self.offset_rad;
            Ok(())
        }

        fn deactivate(&mut self, _now_ns: u64) -> Result<(), HandError> {
            if !self.connected {
                return Err(HandError::NotConnected);
            }
            self.advance();
            self.target_rad = 0.087;
            self.active = false;
            Ok(())
        }
    }

    fn make_slew_hand() -> (SlewHand, SimClock, ()) {
        let clock = SimClock::new(1_000);
        (SlewHand::new(clock.clone(), false), clock, ())
    }

    mod slew_hand {
        use super::super::ConformanceSpec;
        use super::make_slew_hand;

        crate::hand_conformance_tests!(make_slew_hand, ConformanceSpec::default());
    }

    #[test]
    fn a_hand_that_accepts_commands_before_activate_breaks_that_rule() {
        let mut clock = SimClock::new(0);
        let mut sut = SlewHand::new(clock.clone(), true);
        let failure =
            commands_before_activate_are_refused(&mut sut, &mut clock, &ConformanceSpec::default())
                .unwrap_err();
        assert_eq!(failure.rule, "commands_before_activate_are_refused");
        assert!(failure.observed.contains("NotActive"), "{failure}");
    }

    #[test]
    fn a_target_beyond_reach_in_time_fails_to_settle() {
        let mut clock = SimClock::new(0);
        let mut sut = SlewHand::new(clock.clone(), false);
        // 5 rad/s cannot cover the range in 10 ms.
        let spec = ConformanceSpec {
            settle_timeout_ns: 10_000_000,
            ..ConformanceSpec::default()
        };
        let failure =
            finger_settles_on_a_commanded_target(&mut sut, &mut clock, &spec).unwrap_err();
        assert!(failure.observed.contains("did not settle"), "{failure}");
    }

    #[test]
    fn a_finger_that_overshoots_its_targets_breaks_the_limits() {
        let mut clock = SimClock::new(0);
        let mut sut = SlewHand::new(clock.clone(), false);
        sut.offset_rad = 0.1;
        let failure =
            finger_stays_within_joint_limits(&mut sut, &mut clock, &ConformanceSpec::default())
                .unwrap_err();
        assert!(failure.observed.contains("outside"), "{failure}");
    }
}
