//! The control loop end to end on test doubles (a first-order finger, a late microphone):
//! deadlines, windowing by capture time, safety, resets, weights, stop and publication.

mod support;

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use rt_controller::clock::{Clock, SimClock};
use rt_controller::control::{
    ControlLoop, Hooks, LoopConfig, LoopError, ReferenceTracks, ResetFailure, ResetSpec,
};
use rt_controller::ipc::publisher::Outbox;
use rt_controller::ipc::queue::Outgoing;
use rt_controller::policy_slot::PolicySlot;
use rt_controller::safety::{SafetyLimits, TripReason, WatchdogLimits};
use rt_controller::shutdown::StopFlag;
use shared::msg::{EpisodeFlags, EpisodeSummary, Transition};
use shared::obs::{AMP_DBFS, ObservationLayout};
use shared::policy::{ActionMode, Activation, ParamBlock, PolicyLayout, PolicyWeights};
use support::*;

const N_STEPS: u32 = 50;
const START_NS: u64 = 1_000_000_000;
const REST_RAD: f32 = 0.087;

type TestLoop = ControlLoop<TestHand, TestMic, SimClock>;

fn layout() -> PolicyLayout {
    PolicyLayout::new(6, Activation::Tanh)
}

fn weights_with_bias(bias: f32) -> Vec<f32> {
    let mut params = PolicyWeights::initial(layout(), 7).unwrap().into_params();
    params[layout().range(ParamBlock::L3Bias)].fill(bias);
    params
}

fn slot() -> PolicySlot {
    PolicySlot::new(
        PolicyWeights::new(layout(), weights_with_bias(0.5)).unwrap(),
        0,
    )
}

fn config() -> LoopConfig {
    LoopConfig {
        run_id: 42,
        period_ns: PERIOD_NS,
        n_steps: N_STEPS,
        safety: SafetyLimits::paper(0.02),
        watchdog: WatchdogLimits::derived(100 * MS, N_STEPS),
        reset: ResetSpec {
            still_velocity_rad_s: 0.05,
            still_angle_tol_rad: 0.01,
            quiet_level_dbfs: -60.0,
            settle_ns: 100 * MS,
            still_timeout_ns: 2_000 * MS,
            quiet_timeout_ns: 2_000 * MS,
        },
        clip_margin_ns: 0,
        jitter_tolerance_samples: 2,
        tail_timeout_ns: 100 * MS,
        observation: ObservationLayout::paper(),
        action_mode: ActionMode::Stochastic,
        seed: 3,
        reference: ReferenceTracks::default(),
    }
}

fn build(hand: TestHand, mic: TestMic, clock: SimClock) -> (TestLoop, Outbox) {
    let outbox = Outbox::detached(4 * 64);
    let mut sut = ControlLoop::new(hand, mic, clock, config(), slot(), outbox.clone()).unwrap();
    sut.start().unwrap();
    (sut, outbox)
}

fn quiet_loop(start_angle_rad: f32) -> (TestLoop, Outbox) {
    let clock = SimClock::new(START_NS);
    let hand = TestHand::new(clock.clone(), start_angle_rad);
    build(hand, TestMic::silent(3_141_593), clock)
}

fn published(outbox: &Outbox) -> (Vec<Transition>, Vec<EpisodeSummary>) {
    let (mut transitions, mut summaries) = (Vec::new(), Vec::new());
    while let Some(message) = outbox.queue().pop() {
        match message {
            Outgoing::Transition(t) => transitions.push(t),
            Outgoing::Summary(s) => summaries.push(s),
        }
    }
    (transitions, summaries)
}

/// Runs the steps of one episode without a reset phase and finishes it.
fn run_steps(sut: &mut TestLoop, scorer: &mut TestScorer) -> u64 {
    let t0_ns = sut.begin_episode();
    while sut.step(scorer).is_some() {}
    let mut episode_scorer = TestScorer::default();
    sut.finish_episode(scorer, &mut episode_scorer, false);
    t0_ns
}

#[test]
fn an_episode_runs_t_steps_on_absolute_deadlines_then_publishes_them_and_its_summary() {
    let (mut sut, outbox) = quiet_loop(0.3);
    let (mut scorer, mut episode_scorer) = (TestScorer::default(), TestScorer::default());
    let mut hooks = Hooks {
        step_scorer: &mut scorer,
        episode_scorer: &mut episode_scorer,
        weights: None,
    };
    let report = sut.run_episode(&mut hooks, &StopFlag::new()).unwrap();
    assert!(report.published);
    assert_eq!(report.recorded_steps, N_STEPS);
    assert_eq!(report.trip, None);

    let (transitions, summaries) = published(&outbox);
    assert_eq!(transitions.len(), N_STEPS as usize);
    assert_eq!(summaries, vec![report.summary]);
    let summary = report.summary;
    assert_eq!(summary.flags, 0);
    assert_eq!(
        (summary.episode, summary.n_steps, summary.run_id),
        (0, N_STEPS, 42)
    );
    let limits = SafetyLimits::paper(0.02);
    let mut previous_rad = None;
    for (k, t) in transitions.iter().enumerate() {
        assert_eq!(t.step as usize, k);
        assert_eq!(t.t_step_ns, summary.t_start_ns + k as u64 * PERIOD_NS);
        assert_eq!(
            (t.episode, t.n_steps, t.obs_len, t.policy_version),
            (0, N_STEPS, 6, 0)
        );
        assert_eq!(t.is_done(), k + 1 == N_STEPS as usize);
        assert!(t.log_prob.is_finite() && t.action.is_finite());
        assert!((limits.angle_min_rad..=limits.angle_max_rad).contains(&t.commanded_rad));
        if let Some(p) = previous_rad {
            let change: f32 = t.commanded_rad - p;
            assert!(change.abs() <= limits.max_step_rad() + 1e-6);
        }
        previous_rad = Some(t.commanded_rad);
        assert_eq!(t.reward_amp, FLOOR_DBFS);
    }
    let last = transitions.last().unwrap();
    assert_eq!(
        (last.reward_onset, last.reward_timing, last.reward_hit),
        (
            END_SCORE.reward_onset,
            END_SCORE.reward_timing,
            END_SCORE.reward_hit
        )
    );
    assert!((last.reward - (FLOOR_DBFS - 0.5 + 0.25 + 1.0)).abs() < 1e-4);
    let total: f32 = transitions.iter().map(|t| t.reward).sum();
    assert!((summary.episode_return - total).abs() < 1e-3);
    assert_eq!(summary.dtw_norm, END_SCORE.dtw_norm);
}

#[test]
fn each_step_is_scored_on_the_window_captured_while_its_command_was_in_force() {
    let burst_start_ns = Arc::new(AtomicU64::new(u64::MAX));
    let burst = Arc::clone(&burst_start_ns);
    let signal = Box::new(move |t_ns: u64| {
        let start = burst.load(Ordering::Relaxed);
        if t_ns >= start && t_ns < start.saturating_add(PERIOD_NS) {
            0.5
        } else {
            0.0
        }
    });
    let clock = SimClock::new(START_NS);
    let hand = TestHand::new(clock.clone(), REST_RAD);
    let mic = TestMic::new(3_141_593, 25 * MS, 256, signal);
    let (mut sut, outbox) = build(hand, mic, clock);
    let mut scorer = TestScorer::default();

    let t0_ns = sut.begin_episode();
    burst_start_ns.store(t0_ns + 10 * PERIOD_NS, Ordering::Relaxed);
    while sut.step(&mut scorer).is_some() {}
    let mut episode_scorer = TestScorer::default();
    sut.finish_episode(&mut scorer, &mut episode_scorer, false);
    let (transitions, _) = published(&outbox);

    // Eq. 1 uses step 10's own window: loud (-6 dBFS); its neighbours hold at most a sample
    // of the burst through rounding, every other window is silent.
    let loud_dbfs = 20.0 * 0.5f32.log10();
    assert!((transitions[10].reward_amp - loud_dbfs).abs() < 0.1);
    for (k, t) in transitions.iter().enumerate() {
        match k {
            10 => {}
            9 | 11 => assert!(t.reward_amp < -25.0, "step {k}: {}", t.reward_amp),
            _ => assert_eq!(t.reward_amp, FLOOR_DBFS, "step {k}"),
        }
    }
    // The observation sees window 10 only once it has fully arrived: 25 ms latency plus up to
    // one 5.8 ms block after its end at 220 ms, so first at step 13 (260 ms).
    assert!(transitions[12].obs[AMP_DBFS] < -25.0);
    assert!((transitions[13].obs[AMP_DBFS] - loud_dbfs).abs() < 0.1);
    assert!(transitions[14].obs[AMP_DBFS] < -25.0);
}

#[test]
fn a_nan_measurement_holds_the_last_target_and_flags_the_episode() {
    let clock = SimClock::new(START_NS);
    let mut hand = TestHand::new(clock.clone(), REST_RAD);
    hand.nan_state_at = Some(5);
    let (mut sut, outbox) = build(hand, TestMic::silent(0), clock);
    run_steps(&mut sut, &mut TestScorer::default());
    let (transitions, summaries) = published(&outbox);
    assert!(transitions[5].action.is_nan());
    assert_eq!(transitions[5].commanded_rad, transitions[4].commanded_rad);
    assert!(transitions[20].action.is_finite());
    assert!(EpisodeFlags(summaries[0].flags).contains(EpisodeFlags::SAFETY_TRIP));
    assert!(transitions.iter().all(|t| t.flags == summaries[0].flags));
    assert!(sut.guard().counters().non_finite_actions >= 1);
}

#[test]
fn a_stall_skips_the_missed_deadlines_and_flags_the_episode() {
    let clock = SimClock::new(START_NS);
    let hand = TestHand::new(clock.clone(), REST_RAD).with_script(Box::new(|count, clock| {
        if count == 10 {
            clock.advance_ns(3 * PERIOD_NS + PERIOD_NS / 2);
        }
        None
    }));
    let (mut sut, outbox) = build(hand, TestMic::silent(0), clock);
    let t0_ns = run_steps(&mut sut, &mut TestScorer::default());
    let (transitions, summaries) = published(&outbox);
    let steps: Vec<u32> = transitions.iter().map(|t| t.step).collect();
    let expected: Vec<u32> = (0..=10).chain(14..N_STEPS).collect();
    assert_eq!(steps, expected);
    for t in &transitions {
        assert_eq!(t.t_step_ns, t0_ns + u64::from(t.step) * PERIOD_NS);
    }
    assert!(transitions.last().unwrap().is_done());
    let flags = EpisodeFlags(summaries[0].flags);
    assert!(flags.contains(EpisodeFlags::DEADLINE_MISSED));
    assert!(!flags.contains(EpisodeFlags::SAFETY_TRIP));
    assert_eq!(sut.guard().counters().missed_deadlines, 3);
}

#[test]
fn a_dead_hand_link_walks_the_finger_to_rest_and_flags_the_episode() {
    let clock = SimClock::new(START_NS);
    let hand = TestHand::new(clock.clone(), REST_RAD).with_script(Box::new(|count, _| {
        (count == 15).then_some(rt_controller::hand::HandError::LinkLost)
    }));
    let (mut sut, outbox) = build(hand, TestMic::silent(0), clock);
    let (mut scorer, mut episode_scorer) = (TestScorer::default(), TestScorer::default());
    sut.begin_episode();
    while sut.step(&mut scorer).is_some() {}
    let report = sut.finish_episode(&mut scorer, &mut episode_scorer, false);
    assert_eq!(report.trip, Some(TripReason::HandLinkTimeout));
    let (transitions, _) = published(&outbox);
    let flags = EpisodeFlags(report.summary.flags);
    assert!(flags.contains(EpisodeFlags::HAND_FAULT));
    assert!(flags.contains(EpisodeFlags::SAFETY_TRIP));
    // The link went silent at step 15; 100 ms later the guard trips and walks to rest.
    assert!(
        transitions[40..]
            .iter()
            .all(|t| t.commanded_rad == REST_RAD)
    );
}

#[test]
fn reset_brings_the_finger_to_rest_and_waits_for_a_quiet_room() {
    let (mut sut, _) = quiet_loop(0.6);
    let start_ns = sut.clock().now_ns();
    let report = sut
        .reset(&mut TestScorer::default(), &StopFlag::new())
        .unwrap();
    assert!((sut.hand().angle_rad() - REST_RAD).abs() <= 0.01);
    assert!(report.duration_ns >= 200 * MS);
    assert_eq!(report.level_dbfs, FLOOR_DBFS);
    assert_eq!(sut.clock().now_ns() - start_ns, report.duration_ns);
}

#[test]
fn reset_reports_a_room_that_stays_loud_within_its_timeouts() {
    let clock = SimClock::new(START_NS);
    let hand = TestHand::new(clock.clone(), REST_RAD);
    let mic = TestMic::new(0, 20 * MS, 256, Box::new(|_| 0.1));
    let (mut sut, _) = build(hand, mic, clock);
    let start_ns = sut.clock().now_ns();
    let err = sut
        .reset(&mut TestScorer::default(), &StopFlag::new())
        .unwrap_err();
    assert_eq!(err, ResetFailure::RoomNotQuiet);
    let spent_ns = sut.clock().now_ns() - start_ns;
    assert!(spent_ns <= 200 * MS + 2_000 * MS + 2 * PERIOD_NS);
}

#[test]
fn reset_reports_a_finger_that_never_settles() {
    let clock = SimClock::new(START_NS);
    // A jammed joint: it follows its target with a 100 s lag, so it stays far from rest.
    let hand = TestHand::new(clock.clone(), 0.9).with_time_constant(100.0);
    let (mut sut, _) = build(hand, TestMic::silent(0), clock);
    let start_ns = sut.clock().now_ns();
    let err = sut
        .reset(&mut TestScorer::default(), &StopFlag::new())
        .unwrap_err();
    assert_eq!(err, ResetFailure::FingerNotStill);
    assert!(sut.clock().now_ns() - start_ns <= 2_000 * MS + 2 * PERIOD_NS);
}

#[test]
fn a_stop_during_the_reset_is_reported() {
    let (mut sut, _) = quiet_loop(0.6);
    let stop = StopFlag::new();
    stop.request_stop();
    assert_eq!(
        sut.reset(&mut TestScorer::default(), &stop),
        Err(ResetFailure::Stopped)
    );
}

#[test]
fn weights_are_polled_only_between_episodes_and_played_from_the_next_one() {
    let (mut sut, outbox) = quiet_loop(REST_RAD);
    let mut weights = QueuedWeights::new(vec![(0, 1, weights_with_bias(-0.5))]);
    let (mut scorer, mut episode_scorer) = (TestScorer::default(), TestScorer::default());
    let mut reports = Vec::new();
    for _ in 0..2 {
        let mut hooks = Hooks {
            step_scorer: &mut scorer,
            episode_scorer: &mut episode_scorer,
            weights: Some(&mut weights),
        };
        reports.push(sut.run_episode(&mut hooks, &StopFlag::new()).unwrap());
    }
    let (transitions, _) = published(&outbox);
    let (first, second) = transitions.split_at(N_STEPS as usize);
    assert!(
        first
            .iter()
            .all(|t| t.policy_version == 0 && t.episode == 0)
    );
    assert!(
        second
            .iter()
            .all(|t| t.policy_version == 1 && t.episode == 1)
    );
    assert_eq!(reports[1].summary.policy_version, 1);
    // Every poll happened after an episode's last step and before the next one's first.
    assert_eq!(weights.poll_times_ns.len(), 2);
    let first_poll_ns = weights.poll_times_ns[0];
    assert!(first_poll_ns > first.last().unwrap().t_step_ns);
    assert!(first_poll_ns < second[0].t_step_ns);
    assert_eq!(sut.policy().version(), 1);
}

#[test]
fn a_stop_request_truncates_the_episode_and_shutdown_rests_the_finger() {
    let stop = StopFlag::new();
    let stopper = stop.clone();
    let clock = SimClock::new(START_NS);
    let commands_at_start = Arc::new(AtomicU64::new(u64::MAX));
    let armed = Arc::clone(&commands_at_start);
    let hand = TestHand::new(clock.clone(), REST_RAD).with_script(Box::new(move |count, _| {
        if count >= armed.load(Ordering::Relaxed).saturating_add(10) {
            stopper.request_stop();
        }
        None
    }));
    let (mut sut, outbox) = build(hand, TestMic::silent(0), clock);
    let (mut scorer, mut episode_scorer) = (TestScorer::default(), TestScorer::default());
    sut.reset(&mut scorer, &StopFlag::new()).unwrap();
    commands_at_start.store(sut.hand().commands(), Ordering::Relaxed);
    sut.begin_episode();
    let mut stopped = false;
    while sut.step(&mut scorer).is_some() {
        if stop.is_stop_requested() {
            stopped = true;
            break;
        }
    }
    assert!(stopped);
    let report = sut.finish_episode(&mut scorer, &mut episode_scorer, true);
    assert!(report.stopped);
    assert_eq!(report.recorded_steps, 11);
    assert!(EpisodeFlags(report.summary.flags).contains(EpisodeFlags::TRUNCATED));
    let (transitions, _) = published(&outbox);
    assert!(transitions.last().unwrap().is_done());
    sut.shutdown().unwrap();
    assert!(!sut.hand().active);
    assert_eq!(sut.hand().last_command_rad, REST_RAD);
}

#[test]
fn a_full_outbox_drops_the_episode_whole_and_says_so() {
    let clock = SimClock::new(START_NS);
    let hand = TestHand::new(clock.clone(), REST_RAD);
    let outbox = Outbox::detached(10);
    let mut sut = ControlLoop::new(
        hand,
        TestMic::silent(0),
        clock,
        config(),
        slot(),
        outbox.clone(),
    )
    .unwrap();
    sut.start().unwrap();
    let (mut scorer, mut episode_scorer) = (TestScorer::default(), TestScorer::default());
    sut.begin_episode();
    while sut.step(&mut scorer).is_some() {}
    let report = sut.finish_episode(&mut scorer, &mut episode_scorer, false);
    assert!(!report.published);
    assert_eq!(outbox.queue().dropped().episodes, 1);
    assert!(outbox.queue().is_empty());
    assert_eq!(sut.episode_number(), 1);
}

#[test]
fn a_policy_for_another_observation_size_is_refused() {
    let clock = SimClock::new(START_NS);
    let other = PolicyLayout::new(8, Activation::Tanh);
    let slot = PolicySlot::new(PolicyWeights::initial(other, 1).unwrap(), 0);
    let Err(err) = ControlLoop::new(
        TestHand::new(clock.clone(), REST_RAD),
        TestMic::silent(0),
        clock,
        config(),
        slot,
        Outbox::detached(8),
    ) else {
        panic!("the loop was built");
    };
    assert_eq!(
        err,
        LoopError::ObsDimMismatch {
            policy: 8,
            observation: 6
        }
    );
}

#[test]
fn the_extended_observation_needs_one_reference_value_per_step() {
    let clock = SimClock::new(START_NS);
    let mut config = config();
    config.observation = ObservationLayout::extended(4);
    let dim = config.observation.dim();
    let slot = PolicySlot::new(
        PolicyWeights::initial(PolicyLayout::new(dim, Activation::Tanh), 1).unwrap(),
        0,
    );
    config.reference = ReferenceTracks {
        amp_dbfs: vec![0.0; 3],
        onset: vec![0.0; N_STEPS as usize],
    };
    let Err(err) = ControlLoop::new(
        TestHand::new(clock.clone(), REST_RAD),
        TestMic::silent(0),
        clock,
        config,
        slot,
        Outbox::detached(8),
    ) else {
        panic!("the loop was built");
    };
    assert!(matches!(err, LoopError::ReferenceLength { amp: 3, .. }));
}

#[test]
fn two_loops_with_the_same_seed_play_identical_episodes() {
    let run = || {
        let (mut sut, outbox) = quiet_loop(0.3);
        let (mut scorer, mut episode_scorer) = (TestScorer::default(), TestScorer::default());
        let mut hooks = Hooks {
            step_scorer: &mut scorer,
            episode_scorer: &mut episode_scorer,
            weights: None,
        };
        sut.run_episode(&mut hooks, &StopFlag::new()).unwrap();
        published(&outbox).0
    };
    let (a, b) = (run(), run());
    assert_eq!(a, b);
    assert!(a.windows(2).any(|p| p[0].action != p[1].action));
}
