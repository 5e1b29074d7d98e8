//! The last word before the hand: [`SafetyGuard`] turns any policy output into a safe joint
//! target, and trips to rest on a stalled loop or a dead hand link.
//!
//! - [`SafetyLimits`]: the joint range, velocity limit, control period and rest angle. The
//!   config section `control` provides them (`angle_min_rad`, `angle_max_rad`,
//!   `velocity_limit_rad_s`, `rest_angle_rad`, and the period from `control_hz`).
//! - [`WatchdogLimits`]: how long the hand link may go without a successful exchange
//!   (`control.hand_link_timeout_ms`) and how badly the loop may miss deadlines.
//! - [`TripReason`]: why the guard tripped; [`SafetyCounters`]: what it had to correct.
//!
//! Every target the guard returns lies in `[angle_min, angle_max]` and differs from the
//! previous one by at most `velocity_limit * period`, whatever the action was (NaN, infinite
//! or huge included). A non-finite action holds the last safe target. Once tripped, the guard
//! ignores the policy and walks the finger to the rest angle, still velocity-limited, until
//! the next episode begins.

use shared::config::{SAFE_ANGLE_MAX_RAD, SAFE_ANGLE_MIN_RAD, SAFE_VELOCITY_LIMIT_RAD_S};
use shared::msg::EpisodeFlags;
use thiserror::Error;

/// Limits that cannot be used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum SafetyError {
    /// The angle range is empty, reversed or not finite.
    #[error("the joint angle range must be finite with angle_min_rad < angle_max_rad")]
    AngleRange,
    /// The velocity limit is not a positive finite number.
    #[error("the velocity limit must be positive and finite")]
    VelocityLimit,
    /// The control period is not a positive finite number.
    #[error("the control period must be positive and finite")]
    Period,
    /// The rest angle lies outside the joint range.
    #[error("the rest angle must lie inside the joint angle range")]
    RestAngle,
}

/// The joint limits the guard enforces (config section `control`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyLimits {
    /// Lowest joint target (rad).
    pub angle_min_rad: f32,
    /// Highest joint target (rad).
    pub angle_max_rad: f32,
    /// Largest commanded joint speed (rad/s).
    pub velocity_limit_rad_s: f32,
    /// Control period (s); one target per period.
    pub period_s: f32,
    /// Where the finger goes when the guard trips (rad).
    pub rest_angle_rad: f32,
}

impl SafetyLimits {
    /// The paper's limits: [0.087, 1.047] rad, 8 rad/s, at `period_s`, resting at the minimum.
    pub fn paper(period_s: f32) -> Self {
        Self {
            angle_min_rad: SAFE_ANGLE_MIN_RAD as f32,
            angle_max_rad: SAFE_ANGLE_MAX_RAD as f32,
            velocity_limit_rad_s: SAFE_VELOCITY_LIMIT_RAD_S as f32,
            period_s,
            rest_angle_rad: SAFE_ANGLE_MIN_RAD as f32,
        }
    }

    /// Checks that the limits describe a usable guard.
    pub fn validate(&self) -> Result<(), SafetyError> {
        let (lo, hi) = (self.angle_min_rad, self.angle_max_rad);
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(SafetyError::AngleRange);
        }
        if !(self.velocity_limit_rad_s.is_finite() && self.velocity_limit_rad_s > 0.0) {
            return Err(SafetyError::VelocityLimit);
        }
        if !(self.period_s.is_finite() && self.period_s > 0.0) {
            return Err(SafetyError::Period);
        }
        if !(lo..=hi).contains(&self.rest_angle_rad) {
            return Err(SafetyError::RestAngle);
        }
        Ok(())
    }

    /// Largest change of the target in one period (rad).
    pub fn max_step_rad(&self) -> f32 {
        self.velocity_limit_rad_s * self.period_s
    }

    fn clamp_angle(&self, angle_rad: f32) -> f32 {
        angle_rad.clamp(self.angle_min_rad, self.angle_max_rad)
    }
}

/// When the guard's watchdogs trip.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WatchdogLimits {
    /// Longest time without a successful hand exchange (ns); config `control.hand_link_timeout_ms`.
    pub hand_link_timeout_ns: u64,
    /// Longest single loop stall, measured as the time of the deadlines it skipped (ns).
    pub max_stall_ns: u64,
    /// Most deadlines an episode may miss in total.
    pub max_missed_per_episode: u64,
}

impl WatchdogLimits {
    /// The limits the controller derives from its settings: a loop stall is tolerated as long
    /// as the hand link may be silent (the finger has had no fresh command for that long), and
    /// an episode may miss a tenth of its `n_steps` deadlines (at least one).
    pub fn derived(hand_link_timeout_ns: u64, n_steps: u32) -> Self {
        Self {
            hand_link_timeout_ns,
            max_stall_ns: hand_link_timeout_ns,
            max_missed_per_episode: u64::from(n_steps / 10).max(1),
        }
    }
}

/// Why the guard stopped following the policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TripReason {
    /// One stall of the loop skipped deadlines longer than [`WatchdogLimits::max_stall_ns`].
    LoopStall,
    /// The episode missed more than [`WatchdogLimits::max_missed_per_episode`] deadlines.
    TooManyMissedDeadlines,
    /// No successful hand exchange for longer than the hand link timeout.
    HandLinkTimeout,
    /// The caller asked the finger to rest (shutdown, failed reset).
    StopRequested,
}

impl TripReason {
    /// A stable non-zero code for heartbeats (`Heartbeat::last_error`).
    pub fn code(self) -> u32 {
        match self {
            Self::LoopStall => 1,
            Self::TooManyMissedDeadlines => 2,
            Self::HandLinkTimeout => 3,
            Self::StopRequested => 4,
        }
    }

    /// The episode flag this trip sets.
    pub fn flag(self) -> EpisodeFlags {
        match self {
            Self::LoopStall | Self::TooManyMissedDeadlines => {
                EpisodeFlags::SAFETY_TRIP.with(EpisodeFlags::DEADLINE_MISSED)
            }
            Self::HandLinkTimeout => EpisodeFlags::SAFETY_TRIP.with(EpisodeFlags::HAND_FAULT),
            Self::StopRequested => EpisodeFlags::SAFETY_TRIP.with(EpisodeFlags::TRUNCATED),
        }
    }
}

impl std::fmt::Display for TripReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::LoopStall => "the control loop stalled",
            Self::TooManyMissedDeadlines => "the episode missed too many deadlines",
            Self::HandLinkTimeout => "the hand link timed out",
            Self::StopRequested => "a stop was requested",
        })
    }
}

/// What the guard had to correct, counted since it was built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SafetyCounters {
    /// Actions that were NaN or infinite (the last safe target was held).
    pub non_finite_actions: u64,
    /// Actions outside the joint range (clamped).
    pub clamped_actions: u64,
    /// Targets shortened to the velocity limit.
    pub rate_limited_actions: u64,
    /// Times the guard tripped.
    pub trips: u64,
    /// Deadlines the loop reported missed.
    pub missed_deadlines: u64,
}

/// Clamps, rate-limits and, on a fault, rests the finger.
#[derive(Debug, Clone)]
pub struct SafetyGuard {
    limits: SafetyLimits,
    watchdog: WatchdogLimits,
    last_target_rad: f32,
    last_hand_ok_ns: u64,
    trip: Option<TripReason>,
    counters: SafetyCounters,
    episode_start: SafetyCounters,
}

impl SafetyGuard {
    /// A guard whose first target starts from the rest angle.
    pub fn new(limits: SafetyLimits, watchdog: WatchdogLimits) -> Result<Self, SafetyError> {
        limits.validate()?;
        Ok(Self {
            limits,
            watchdog,
            last_target_rad: limits.rest_angle_rad,
            last_hand_ok_ns: 0,
            trip: None,
            counters: SafetyCounters::default(),
            episode_start: SafetyCounters::default(),
        })
    }

    /// The limits in force.
    pub fn limits(&self) -> SafetyLimits {
        self.limits
    }

    /// Starts an episode (or a reset phase) from the measured joint angle: clears the trip
    /// and the episode's counts, and restarts the hand-link timer at `now_ns`. A non-finite
    /// measurement starts from the rest angle.
    pub fn begin_episode(&mut self, measured_angle_rad: f32, now_ns: u64) {
        self.last_target_rad = if measured_angle_rad.is_finite() {
            self.limits.clamp_angle(measured_angle_rad)
        } else {
            self.limits.rest_angle_rad
        };
        self.last_hand_ok_ns = now_ns;
        self.trip = None;
        self.episode_start = self.counters;
    }

    /// The next safe target (rad) for a raw policy action (rad): the rest angle when tripped,
    /// the last target for a non-finite action, else the action clamped to the joint range;
    /// in every case at most one velocity-limited step from the previous target.
    pub fn filter(&mut self, action_rad: f32) -> f32 {
        let desired_rad = if self.trip.is_some() {
            self.limits.rest_angle_rad
        } else if !action_rad.is_finite() {
            self.counters.non_finite_actions += 1;
            self.last_target_rad
        } else {
            let clamped = self.limits.clamp_angle(action_rad);
            if clamped != action_rad {
                self.counters.clamped_actions += 1;
            }
            clamped
        };
        let step_rad = self.limits.max_step_rad();
        let last = self.last_target_rad;
        let target_rad = desired_rad.clamp(last - step_rad, last + step_rad);
        if target_rad != desired_rad && self.trip.is_none() {
            self.counters.rate_limited_actions += 1;
        }
        self.last_target_rad = target_rad;
        target_rad
    }

    /// The newest target the guard returned (rad).
    pub fn last_target_rad(&self) -> f32 {
        self.last_target_rad
    }

    /// True when the last target is the rest angle.
    pub fn is_at_rest(&self) -> bool {
        self.last_target_rad == self.limits.rest_angle_rad
    }

    /// Trips the guard (the first reason is kept until the next episode).
    pub fn trip(&mut self, reason: TripReason) {
        if self.trip.is_none() {
            self.trip = Some(reason);
            self.counters.trips += 1;
        }
    }

    /// Why the guard is tripped, if it is.
    pub fn trip_reason(&self) -> Option<TripReason> {
        self.trip
    }

    /// Records a successful hand exchange (read or command) at `now_ns`.
    pub fn note_hand_ok(&mut self, now_ns: u64) {
        self.last_hand_ok_ns = self.last_hand_ok_ns.max(now_ns);
    }

    /// Trips with [`TripReason::HandLinkTimeout`] when the last successful exchange is older
    /// than the hand link timeout at `now_ns`.
    pub fn check_hand_link(&mut self, now_ns: u64) -> Option<TripReason> {
        let silent_ns = now_ns.saturating_sub(self.last_hand_ok_ns);
        if silent_ns > self.watchdog.hand_link_timeout_ns {
            self.trip(TripReason::HandLinkTimeout);
        }
        self.trip
    }

    /// Records the deadlines skipped before a step; trips on one stall longer than
    /// [`WatchdogLimits::max_stall_ns`] or on too many misses in the episode.
    pub fn check_loop(&mut self, skipped: u64) -> Option<TripReason> {
        self.counters.missed_deadlines += skipped;
        let period_ns = f64::from(self.limits.period_s) * 1e9;
        let stall_ns = skipped as f64 * period_ns;
        if stall_ns > self.watchdog.max_stall_ns as f64 {
            self.trip(TripReason::LoopStall);
        }
        let episode_missed = self.counters.missed_deadlines - self.episode_start.missed_deadlines;
        if episode_missed > self.watchdog.max_missed_per_episode {
            self.trip(TripReason::TooManyMissedDeadlines);
        }
        self.trip
    }

    /// Counters since the guard was built.
    pub fn counters(&self) -> SafetyCounters {
        self.counters
    }

    /// The episode flags the guard raised since [`SafetyGuard::begin_episode`]: those of the
    /// trip reason, [`EpisodeFlags::SAFETY_TRIP`] for a replaced non-finite action, and
    /// [`EpisodeFlags::DEADLINE_MISSED`] for any missed deadline.
    pub fn episode_flags(&self) -> EpisodeFlags {
        let mut flags = self.trip.map_or(EpisodeFlags::CLEAN, TripReason::flag);
        if self.counters.non_finite_actions > self.episode_start.non_finite_actions {
            flags = flags.with(EpisodeFlags::SAFETY_TRIP);
        }
        if self.counters.missed_deadlines > self.episode_start.missed_deadlines {
            flags = flags.with(EpisodeFlags::DEADLINE_MISSED);
        }
        flags
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const PERIOD_S: f32 = 0.02;
    const STEP_RAD: f32 = 0.16;
    /// f32 rounding of `last ± step` may exceed the exact step by a few ulps.
    const ROUNDING_RAD: f32 = 1e-6;
    const MS: u64 = 1_000_000;

    fn watchdog() -> WatchdogLimits {
        WatchdogLimits {
            hand_link_timeout_ns: 100 * MS,
            max_stall_ns: 60 * MS,
            max_missed_per_episode: 5,
        }
    }

    fn guard() -> SafetyGuard {
        let mut sut = SafetyGuard::new(SafetyLimits::paper(PERIOD_S), watchdog()).unwrap();
        sut.begin_episode(0.5, 0);
        sut
    }

    #[test]
    fn each_bad_limit_is_rejected_with_its_error() {
        let ok = SafetyLimits::paper(PERIOD_S);
        let cases = [
            (
                SafetyLimits {
                    angle_max_rad: 0.0,
                    ..ok
                },
                SafetyError::AngleRange,
            ),
            (
                SafetyLimits {
                    angle_min_rad: f32::NAN,
                    ..ok
                },
                SafetyError::AngleRange,
            ),
            (
                SafetyLimits {
                    velocity_limit_rad_s: 0.0,
                    ..ok
                },
                SafetyError::VelocityLimit,
            ),
            (
                SafetyLimits {
                    velocity_limit_rad_s: f32::INFINITY,
                    ..ok
                },
                SafetyError::VelocityLimit,
            ),
            (
                SafetyLimits {
                    period_s: -0.02,
                    ..ok
                },
                SafetyError::Period,
            ),
            (
                SafetyLimits {
                    rest_angle_rad: 2.0,
                    ..ok
                },
                SafetyError::RestAngle,
            ),
        ];
        for (limits, expected) in cases {
            assert_eq!(SafetyGuard::new(limits, watchdog()).unwrap_err(), expected);
        }
    }

    #[test]
    fn the_paper_limits_allow_0_16_rad_per_50_hz_step() {
        assert!((SafetyLimits::paper(PERIOD_S).max_step_rad() - STEP_RAD).abs() < 1e-7);
    }

    #[test]
    fn an_action_in_reach_is_commanded_unchanged() {
        let mut sut = guard();
        assert_eq!(sut.filter(0.55), 0.55);
        assert_eq!(sut.counters(), SafetyCounters::default());
    }

    #[test]
    fn a_far_action_is_approached_at_the_velocity_limit() {
        let mut sut = guard();
        let first = sut.filter(1.0);
        assert!((first - 0.66).abs() < ROUNDING_RAD);
        let second = sut.filter(1.0);
        assert!((second - 0.82).abs() < ROUNDING_RAD);
        assert_eq!(sut.counters().rate_limited_actions, 2);
    }

    #[test]
    fn a_non_finite_action_holds_the_last_safe_target_and_is_counted() {
        let mut sut = guard();
        sut.filter(0.6);
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            assert_eq!(sut.filter(bad), 0.6);
        }
        assert_eq!(sut.counters().non_finite_actions, 3);
        assert!(sut.episode_flags().contains(EpisodeFlags::SAFETY_TRIP));
    }

    #[test]
    fn a_huge_action_is_clamped_to_the_range_and_counted() {
        let mut sut = guard();
        for _ in 0..10 {
            sut.filter(1e30);
        }
        assert_eq!(sut.last_target_rad(), 1.047);
        for _ in 0..10 {
            sut.filter(-f32::MAX);
        }
        assert_eq!(sut.last_target_rad(), 0.087);
        assert_eq!(sut.counters().clamped_actions, 20);
    }

    #[test]
    fn a_tripped_guard_walks_to_rest_at_the_velocity_limit_and_stays() {
        let mut sut = guard();
        sut.filter(1.0);
        sut.trip(TripReason::StopRequested);
        let mut previous = sut.last_target_rad();
        let mut steps = 0;
        while !sut.is_at_rest() {
            let target = sut.filter(1.0);
            assert!(previous - target <= STEP_RAD + ROUNDING_RAD);
            assert!(target < previous);
            previous = target;
            steps += 1;
            assert!(steps < 100);
        }
        assert_eq!(steps, 4);
        assert_eq!(sut.filter(1.0), 0.087);
        assert_eq!(sut.trip_reason(), Some(TripReason::StopRequested));
    }

    #[test]
    fn the_first_trip_reason_is_kept_and_counted_once() {
        let mut sut = guard();
        sut.trip(TripReason::HandLinkTimeout);
        sut.trip(TripReason::LoopStall);
        assert_eq!(sut.trip_reason(), Some(TripReason::HandLinkTimeout));
        assert_eq!(sut.counters().trips, 1);
        assert!(sut.episode_flags().contains(EpisodeFlags::HAND_FAULT));
    }

    #[test]
    fn the_hand_link_trips_only_after_the_timeout_has_passed() {
        let mut sut = guard();
        sut.note_hand_ok(10 * MS);
        assert_eq!(sut.check_hand_link(110 * MS), None);
        assert_eq!(
            sut.check_hand_link(110 * MS + 1),
            Some(TripReason::HandLinkTimeout)
        );
    }

    #[test]
    fn a_successful_exchange_keeps_the_hand_link_alive() {
        let mut sut = guard();
        for k in 1..=100 {
            sut.note_hand_ok(k * 20 * MS);
            assert_eq!(sut.check_hand_link(k * 20 * MS + 50 * MS), None);
        }
    }

    #[test]
    fn a_long_stall_trips_the_loop_watchdog() {
        let mut sut = guard();
        assert_eq!(sut.check_loop(3), None);
        assert_eq!(sut.check_loop(4), Some(TripReason::LoopStall));
        assert!(sut.episode_flags().contains(EpisodeFlags::DEADLINE_MISSED));
    }

    #[test]
    fn too_many_missed_deadlines_in_an_episode_trip() {
        let mut sut = guard();
        for _ in 0..5 {
            assert_eq!(sut.check_loop(1), None);
        }
        assert_eq!(sut.check_loop(1), Some(TripReason::TooManyMissedDeadlines));
        assert_eq!(sut.counters().missed_deadlines, 6);
    }

    #[test]
    fn a_new_episode_clears_the_trip_and_the_episode_counts() {
        let mut sut = guard();
        for _ in 0..6 {
            sut.check_loop(1);
        }
        sut.filter(f32::NAN);
        sut.begin_episode(f32::NAN, 0);
        assert_eq!(sut.trip_reason(), None);
        assert_eq!(sut.episode_flags(), EpisodeFlags::CLEAN);
        assert_eq!(sut.last_target_rad(), 0.087);
        assert_eq!(sut.check_loop(1), None);
        assert_eq!(sut.counters().missed_deadlines, 7);
    }

    #[test]
    fn derived_watchdog_limits_follow_the_link_timeout_and_episode_length() {
        let sut = WatchdogLimits::derived(300 * MS, 50);
        assert_eq!(sut.max_stall_ns, 300 * MS);
        assert_eq!(sut.max_missed_per_episode, 5);
        assert_eq!(WatchdogLimits::derived(1, 3).max_missed_per_episode, 1);
    }

    fn any_action() -> impl Strategy<Value = f32> {
        prop_oneof![
            any::<f32>(),
            -1e30f32..1e30,
            -2.0f32..3.0,
            Just(f32::NAN),
            Just(f32::INFINITY),
            Just(f32::NEG_INFINITY),
        ]
    }

    proptest! {
        #[test]
        fn targets_stay_in_range_and_within_the_velocity_limit(
            start in any::<f32>(),
            actions in prop::collection::vec(any_action(), 1..300),
            trip_at in prop::option::of(0usize..300),
        ) {
            let limits = SafetyLimits::paper(PERIOD_S);
            let mut sut = SafetyGuard::new(limits, watchdog()).unwrap();
            sut.begin_episode(start, 0);
            let mut previous = sut.last_target_rad();
            prop_assert!((limits.angle_min_rad..=limits.angle_max_rad).contains(&previous));
            for (i, action) in actions.into_iter().enumerate() {
                if trip_at == Some(i) {
                    sut.trip(TripReason::LoopStall);
                }
                let target = sut.filter(action);
                prop_assert!(target.is_finite());
                prop_assert!((limits.angle_min_rad..=limits.angle_max_rad).contains(&target));
                prop_assert!((target - previous).abs() <= limits.max_step_rad() + ROUNDING_RAD);
                previous = target;
            }
        }
    }
}
