//! The control loop end to end on the simulator (`SimRig`, on `SimClock`) with the real scorers
//! and the bundled single-tap reference: deadlines, stalls, windowing by capture time, safety,
//! resets, weights (arbitrary payloads among them, a property test), a learner that disappears,
//! stop and publication. A wrapper in front of the simulated hand injects the two faults the
//! simulator cannot produce (a NaN measurement, a dead link).

mod support;

use std::sync::atomic::{AtomicUsize, Ordering};

use iceoryx2::prelude::*;
use proptest::prelude::*;
use rt_controller::audio::AudioSource;
use rt_controller::clock::Clock;
use rt_controller::control::scoring::{EpisodeScorer, StepScorer, WeightsSource};
use rt_controller::control::{
    ControlLoop, EpisodeReport, Hooks, LoopError, ReferenceTracks, ResetFailure, ScriptRole,
    ScriptedEpisode,
};
use rt_controller::hand::Hand;
use rt_controller::ipc::publisher::{Outbox, PublisherConfig, TransitionPublisher};
use rt_controller::ipc::weights::{WeightsPoll, WeightsSubscriber};
use rt_controller::policy_slot::PolicySlot;
use rt_controller::safety::{SafetyLimits, TripReason, WatchdogLimits};
use rt_controller::score::{AmplitudeScorer, ModeScorer};
use rt_controller::script::{OpenLoopPolicy, ScriptedTap};
use rt_controller::shutdown::StopFlag;
use rt_controller::sim::{SimMicrophone, sample_at_or_after_ns};
use shared::config::ObservationSettings;
use shared::config::sim::Span;
use shared::msg::{
    EpisodeFlags, EpisodeSummary, Heartbeat, ProcessRole, Transition, WeightsHeader, WeightsOrigin,
    services,
};
use shared::obs::{LOOKAHEAD_START, ObservationLayout};
use shared::policy::{ActionMode, ParamBlock, PolicyWeights, payload_checksum, validate_weights};
use support::*;

/// Runs one whole episode (reset, steps, scoring, publication, weights poll).
fn run_episode<H: Hand>(
    sut: &mut SimLoop<H>,
    scorers: &mut (AmplitudeScorer, ModeScorer),
    weights: Option<&mut dyn WeightsSource>,
) -> EpisodeReport {
    let mut hooks = Hooks {
        step_scorer: &mut scorers.0,
        episode_scorer: &mut scorers.1,
        weights: match weights {
            Some(source) => Some(&mut *source),
            None => None,
        },
    };
    sut.run_episode(&mut hooks, &StopFlag::new()).unwrap()
}

/// Runs the steps of one episode without a reset and finishes it; returns `t0`.
fn run_steps<H: Hand>(sut: &mut SimLoop<H>, scorers: &mut (AmplitudeScorer, ModeScorer)) -> u64 {
    let t0_ns = sut.begin_episode();
    while sut.step(&mut scorers.0).is_some() {}
    sut.finish_episode(&mut scorers.0, &mut scorers.1, false);
    t0_ns
}

/// Whether `a` and `b` hold the same values, NaN matching NaN: `onset_error_ms` is NaN when no
/// beat matched the reference's.
fn same_summary(a: &EpisodeSummary, b: &EpisodeSummary) -> bool {
    format!("{a:?}") == format!("{b:?}")
}

fn deterministic() -> Fixture {
    Fixture {
        action_mode: ActionMode::Deterministic,
        ..Fixture::new()
    }
}

#[test]
fn an_episode_runs_t_steps_on_absolute_deadlines_then_publishes_them_scored_and_its_summary() {
    let fixture = Fixture::new();
    let outbox = Outbox::detached(4 * 64);
    let (mut sut, world) = fixture.started(fixture.initial_policy(), outbox.clone());
    let mut scorers = fixture.scorers();
    let report = run_episode(&mut sut, &mut scorers, None);
    assert!(report.published);
    assert_eq!(report.recorded_steps, N_STEPS);
    // The initial policy never reaches the pad: the clip holds only motor sounds, no beat.
    assert!(world.impacts().is_empty());
    assert_eq!(report.summary.beat_count, 0);
    assert_eq!(report.trip, None);

    let (transitions, summaries) = published(&outbox);
    assert_eq!(transitions.len(), N_STEPS as usize);
    assert!(
        matches!(summaries.as_slice(), [s] if same_summary(s, &report.summary)),
        "{summaries:?} published for {:?}",
        report.summary
    );
    let summary = report.summary;
    assert_eq!(summary.flags, 0);
    assert_eq!(
        (summary.episode, summary.n_steps, summary.run_id),
        (0, N_STEPS, 42)
    );
    assert_eq!(
        summary.reference_beat_count as usize,
        fixture.reference.beat_count()
    );
    assert!(summary.peak_error_db.is_finite() && summary.dtw_norm >= 0.0);
    let limits = SafetyLimits::paper(0.02);
    let mut previous_rad = None;
    for (k, t) in transitions.iter().enumerate() {
        assert_eq!(t.step as usize, k);
        assert_eq!(t.t_step_ns, summary.t_start_ns + k as u64 * PERIOD_NS);
        assert_eq!(
            (t.episode, t.n_steps, t.obs_len as usize, t.policy_version),
            (0, N_STEPS, fixture.obs_dim(), 0)
        );
        assert_eq!(t.is_done(), k + 1 == N_STEPS as usize);
        assert!(t.log_prob.is_finite() && t.action.is_finite());
        assert!((limits.angle_min_rad..=limits.angle_max_rad).contains(&t.commanded_rad));
        if let Some(p) = previous_rad {
            let change: f32 = t.commanded_rad - p;
            assert!(change.abs() <= limits.max_step_rad() + 1e-6);
        }
        previous_rad = Some(t.commanded_rad);
        assert!(
            (0.0..=1.0).contains(&t.reward_amp),
            "step {k}: {}",
            t.reward_amp
        );
        if !t.is_done() {
            assert_eq!(
                (t.reward_onset, t.reward_timing, t.reward_hit),
                (0.0, 0.0, 0.0)
            );
            assert_eq!(t.reward, t.reward_amp);
        }
    }
    let last = transitions.last().unwrap();
    assert_eq!(
        (last.reward_onset, last.reward_timing, last.reward_hit),
        (
            summary.reward_onset,
            summary.reward_timing,
            summary.reward_hit
        )
    );
    let weighted = last.reward_amp + last.reward_onset + last.reward_timing + last.reward_hit;
    assert!((last.reward - weighted).abs() < 1e-5);
    let total: f32 = transitions.iter().map(|t| t.reward).sum();
    assert!((summary.episode_return - total).abs() < 1e-3);
    let amp: f32 = transitions.iter().map(|t| t.reward_amp).sum();
    assert!((summary.reward_amp - amp).abs() < 1e-3);
}

#[test]
fn each_steps_amplitude_reward_is_eq_1_of_its_own_window_against_the_reference() {
    let fixture = deterministic();
    let outbox = Outbox::detached(4 * 64);
    let (mut sut, world) = fixture.started(fixture.constant_policy(0.9), outbox.clone());
    let mut scorers = fixture.scorers();
    run_steps(&mut sut, &mut scorers);
    assert!(
        !world.impacts().is_empty(),
        "the finger never reached the pad"
    );
    let (transitions, _) = published(&outbox);
    let (mut check, _) = fixture.scorers();
    for t in &transitions {
        let window = sut.clip().window(t.step).unwrap();
        assert_eq!(t.reward_amp, check.amplitude_reward(t.step, window));
    }
    // The tap lands where the reference is silent or not: the rewards differ across steps.
    assert!(
        transitions
            .windows(2)
            .any(|p| p[0].reward_amp != p[1].reward_amp)
    );
}

/// The steps a loop on absolute deadlines runs in an episode of `n_steps` when the clock jumps
/// forward by `jump_ns` right after step `step`, for each `(step, jump_ns)` of `jumps`, worked out
/// from the rule alone: a deadline the clock has passed is skipped, one it stands on is kept,
/// and no step is due after the last. Gives each step as `(step, deadline - t0, deadlines skipped
/// just before it)`, and the deadlines skipped in all (those past the end included).
fn expected_steps(n_steps: u32, jumps: &[(u32, u64)]) -> (Vec<(u32, u64, u64)>, u64) {
    let mut steps = Vec::new();
    let (mut k, mut skipped, mut total_skipped) = (0u32, 0u64, 0u64);
    while k < n_steps {
        steps.push((k, u64::from(k) * PERIOD_NS, skipped));
        if k + 1 == n_steps {
            break;
        }
        let jump_ns = jumps.iter().find(|(step, _)| *step == k).map_or(0, |j| j.1);
        // The clock stood on deadline k; the deadlines after it that now lie behind it are missed.
        skipped = jump_ns.div_ceil(PERIOD_NS).saturating_sub(1);
        total_skipped += skipped;
        k = k.saturating_add(1 + u32::try_from(skipped).unwrap());
    }
    (steps, total_skipped)
}

#[test]
fn the_loop_keeps_its_absolute_deadlines_through_injected_clock_jumps() {
    const STEPS: u32 = 120;
    let jumps = [
        // Jitter inside a period: nothing is missed.
        (3, PERIOD_NS / 3),
        // Exactly onto the next deadline: it is kept.
        (10, PERIOD_NS),
        // One nanosecond past it: it is missed.
        (20, PERIOD_NS + 1),
        // Exactly onto the deadline after next: the one between is missed.
        (30, 2 * PERIOD_NS),
        (40, 2 * PERIOD_NS - 1),
        // Three and a half periods: three missed, then one more stall straight after.
        (50, 3 * PERIOD_NS + PERIOD_NS / 2),
        (54, PERIOD_NS + 1),
        // Past the end of the episode: no step runs after it.
        (STEPS - 3, 3 * PERIOD_NS + PERIOD_NS / 2),
    ];
    // The extended observation needs the reference's tracks for `STEPS` steps; paper's does not.
    let mut settings = Fixture::new().settings;
    settings.observation = ObservationSettings::paper();
    let fixture = Fixture::with_settings(settings);
    let mut config = fixture.config();
    config.n_steps = STEPS;
    config.watchdog = WatchdogLimits::derived(100 * MS, STEPS);
    let (mut sut, _world) = fixture.started_with(
        fixture.initial_policy(),
        Outbox::detached(16),
        config,
        |hand| hand,
    );
    let (mut scorer, _) = fixture.scorers();
    let clock = sut.clock().clone();
    let t0_ns = sut.begin_episode();
    let mut steps = Vec::new();
    while let Some(report) = sut.step(&mut scorer) {
        steps.push((report.step, report.deadline_ns - t0_ns, report.skipped));
        if let Some(&(_, jump_ns)) = jumps.iter().find(|(step, _)| *step == report.step) {
            clock.advance_ns(jump_ns);
        }
    }
    let (want, total_skipped) = expected_steps(STEPS, &jumps);
    assert_eq!(steps, want);
    assert_eq!(sut.guard().counters().missed_deadlines, total_skipped);
    let recorded: Vec<(u32, u64)> = sut
        .transitions()
        .iter()
        .map(|t| (t.step, t.t_step_ns - t0_ns))
        .collect();
    let want_recorded: Vec<(u32, u64)> = want.iter().map(|&(k, at, _)| (k, at)).collect();
    assert_eq!(recorded, want_recorded);
    let flags = sut.guard().episode_flags();
    assert!(flags.contains(EpisodeFlags::DEADLINE_MISSED));
    assert!(!flags.contains(EpisodeFlags::SAFETY_TRIP), "{flags:?}");
}

#[test]
fn an_injected_three_period_stall_is_counted_and_skipped() {
    let fixture = Fixture::new();
    let outbox = Outbox::detached(4 * 64);
    let (mut sut, _world) = fixture.started(fixture.initial_policy(), outbox.clone());
    let (mut step_scorer, mut clip_scorer) = fixture.scorers();
    let clock = sut.clock().clone();
    let t0_ns = sut.begin_episode();
    let mut skipped = Vec::new();
    while let Some(report) = sut.step(&mut step_scorer) {
        skipped.push((report.step, report.skipped));
        if report.step == 10 {
            clock.advance_ns(3 * PERIOD_NS + PERIOD_NS / 2);
        }
    }
    assert!(skipped.contains(&(14, 3)));
    assert!(skipped.iter().all(|&(step, n)| n == 0 || step == 14));
    sut.finish_episode(&mut step_scorer, &mut clip_scorer, false);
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

/// Plays one deterministic episode that taps the pad, with the microphone's input latency
/// fixed at `latency_ms`; returns the episode clip and every sample the same world captured,
/// recorded by replaying the loop's calls on a second rig and placed by the sample index its
/// capture stamp gives, with `t0`.
fn clip_and_capture(latency_ms: f64) -> (Vec<f32>, Vec<f32>, u64) {
    let mut fixture = deterministic();
    fixture.settings.sim.mic.latency_ms = Span::fixed(latency_ms);
    fixture.settings.sim.mic.latency_episode_ms = 0.0;
    let outbox = Outbox::detached(4 * 64);
    let (mut sut, world) = fixture.started(fixture.constant_policy(0.9), outbox.clone());
    assert_eq!(world.input_latency_ns(), (latency_ms * 1e6) as u64);
    let mut scorers = fixture.scorers();
    let t0_ns = run_steps(&mut sut, &mut scorers);
    assert!(
        !world.impacts().is_empty(),
        "the finger never reached the pad"
    );
    let clip = sut.clip().episode_samples().to_vec();
    let (transitions, _) = published(&outbox);

    let (mut hand, mut microphone, _, _) = fixture.rig().into_parts();
    let mut capture = vec![0.0f32; 4 * 44_100];
    hand.connect(0).unwrap();
    hand.activate(0).unwrap();
    microphone.start(0).unwrap();
    hand.read_state(0).unwrap();
    for t in &transitions {
        hand.read_state(t.t_step_ns).unwrap();
        drain_by_stamp(&mut microphone, t.t_step_ns, &mut capture);
        hand.command(t.t_step_ns, t.commanded_rad).unwrap();
    }
    drain_by_stamp(&mut microphone, t0_ns + 2_000 * MS, &mut capture);
    (clip, capture, t0_ns)
}

/// Places every block available at `now_ns` at the sample index its capture stamp gives.
fn drain_by_stamp(microphone: &mut SimMicrophone, now_ns: u64, capture: &mut [f32]) {
    microphone
        .drain(now_ns, &mut |block| {
            let first = sample_at_or_after_ns(block.t_first_ns) as usize;
            capture[first..first + block.samples.len()].copy_from_slice(block.samples);
        })
        .unwrap();
}

#[test]
fn each_window_starts_with_the_sample_captured_at_its_command_time_at_5_to_30_ms_latency() {
    let mut clips = Vec::new();
    for latency_ms in [5.0, 17.5, 30.0] {
        let (clip, capture, t0_ns) = clip_and_capture(latency_ms);
        let first = sample_at_or_after_ns(t0_ns) as usize;
        assert_eq!(clip.len(), N_STEPS as usize * 882);
        let mismatch = clip.iter().zip(&capture[first..]).position(|(a, b)| a != b);
        assert_eq!(mismatch, None, "at {latency_ms} ms latency");
        // Window k begins with the sample captured at step k's deadline.
        for k in [0usize, 17, 49] {
            let deadline_ns = t0_ns + k as u64 * PERIOD_NS;
            assert_eq!(sample_at_or_after_ns(deadline_ns) as usize - first, k * 882);
        }
        clips.push(clip);
    }
    assert!(clips.windows(2).all(|p| p[0] == p[1]));
    assert!(
        clips[0].iter().any(|x| x.abs() > 0.05),
        "no tap in the clip"
    );
}

#[test]
fn a_nan_measurement_holds_the_last_target_and_flags_the_episode() {
    let fixture = Fixture::new();
    let outbox = Outbox::detached(4 * 64);
    let (mut sut, _world) = fixture.started_with(
        fixture.initial_policy(),
        outbox.clone(),
        fixture.config(),
        |hand| WatchedHand::new(hand, Some(Fault::NanAngleAt(5))),
    );
    run_steps(&mut sut, &mut fixture.scorers());
    let (transitions, summaries) = published(&outbox);
    assert!(transitions[5].action.is_nan());
    assert_eq!(transitions[5].commanded_rad, transitions[4].commanded_rad);
    assert!(transitions[20].action.is_finite());
    assert!(EpisodeFlags(summaries[0].flags).contains(EpisodeFlags::SAFETY_TRIP));
    assert!(transitions.iter().all(|t| t.flags == summaries[0].flags));
    assert!(sut.guard().counters().non_finite_actions >= 1);
}

#[test]
fn a_dead_hand_link_walks_the_finger_to_rest_and_flags_the_episode() {
    let fixture = deterministic();
    let outbox = Outbox::detached(4 * 64);
    let (mut sut, _world) = fixture.started_with(
        fixture.constant_policy(0.9),
        outbox.clone(),
        fixture.config(),
        |hand| WatchedHand::new(hand, Some(Fault::LinkLostFrom(15))),
    );
    let mut scorers = fixture.scorers();
    sut.begin_episode();
    while sut.step(&mut scorers.0).is_some() {}
    let report = sut.finish_episode(&mut scorers.0, &mut scorers.1, false);
    assert_eq!(report.trip, Some(TripReason::HandLinkTimeout));
    let (transitions, _) = published(&outbox);
    let flags = EpisodeFlags(report.summary.flags);
    assert!(flags.contains(EpisodeFlags::HAND_FAULT));
    assert!(flags.contains(EpisodeFlags::SAFETY_TRIP));
    assert!(transitions[14].commanded_rad > 0.8);
    // The link went silent at step 15; 100 ms later the guard trips and walks to rest.
    assert!(
        transitions[40..]
            .iter()
            .all(|t| t.commanded_rad == REST_RAD)
    );
}

#[test]
fn reset_brings_the_finger_back_from_the_pad_and_waits_for_a_quiet_room() {
    let fixture = deterministic();
    let (mut sut, world) = fixture.started(fixture.constant_policy(0.9), Outbox::detached(256));
    let mut scorers = fixture.scorers();
    run_steps(&mut sut, &mut scorers);
    assert!(world.true_angle_rad() > 0.3, "{}", world.true_angle_rad());
    let start_ns = sut.clock().now_ns();
    let report = sut.reset(&mut scorers.0, &StopFlag::new()).unwrap();
    assert!((world.true_angle_rad() as f32 - REST_RAD).abs() <= 0.02);
    // Still for the settle time, then quiet for the settle time.
    assert!(report.duration_ns >= 400 * MS, "{}", report.duration_ns);
    assert!(report.level_dbfs < -45.0);
    assert_eq!(sut.clock().now_ns() - start_ns, report.duration_ns);
}

#[test]
fn reset_reports_a_room_that_stays_louder_than_the_quiet_level() {
    let mut settings = Fixture::new().settings;
    // The simulated room's floor lies near -59 dBFS: it never gets quieter than -90.
    settings.control.settle_quiet_dbfs = -90.0;
    let fixture = Fixture::with_settings(settings);
    let (mut sut, _world) = fixture.started(fixture.initial_policy(), Outbox::detached(256));
    let start_ns = sut.clock().now_ns();
    let err = sut
        .reset(&mut fixture.scorers().0, &StopFlag::new())
        .unwrap_err();
    assert_eq!(err, ResetFailure::RoomNotQuiet);
    let spent_ns = sut.clock().now_ns() - start_ns;
    assert!(
        spent_ns <= 3_000 * MS + 3_000 * MS + 2 * PERIOD_NS,
        "{spent_ns}"
    );
}

#[test]
fn reset_reports_a_finger_whose_measured_speed_never_settles() {
    let mut settings = Fixture::new().settings;
    // The simulated velocity sensor's noise (0.02 rad/s) never stays under 0.001 rad/s.
    settings.control.settle_still_rad_s = 0.001;
    let fixture = Fixture::with_settings(settings);
    let (mut sut, _world) = fixture.started(fixture.initial_policy(), Outbox::detached(256));
    let start_ns = sut.clock().now_ns();
    let err = sut
        .reset(&mut fixture.scorers().0, &StopFlag::new())
        .unwrap_err();
    assert_eq!(err, ResetFailure::FingerNotStill);
    assert!(sut.clock().now_ns() - start_ns <= 3_000 * MS + 2 * PERIOD_NS);
}

#[test]
fn a_stop_during_the_reset_is_reported() {
    let fixture = Fixture::new();
    let (mut sut, _world) = fixture.started(fixture.initial_policy(), Outbox::detached(256));
    let stop = StopFlag::new();
    stop.request_stop();
    assert_eq!(
        sut.reset(&mut fixture.scorers().0, &stop),
        Err(ResetFailure::Stopped)
    );
}

/// A learner on the `local` transport: weights and heartbeat publishers and a transitions
/// subscriber, on a node of its own.
struct Learner {
    weights:
        iceoryx2::port::publisher::Publisher<local::Service, [f32], shared::msg::WeightsHeader>,
    status: iceoryx2::port::publisher::Publisher<local::Service, Heartbeat, ()>,
    _transitions: iceoryx2::port::subscriber::Subscriber<local::Service, Transition, ()>,
    _node: Node<local::Service>,
}

impl Learner {
    fn open(prefix: &str, n_params: usize) -> Self {
        let node = services::node::<local::Service>("loop-test-learner").unwrap();
        let weights = services::weights(&node, prefix).unwrap();
        Self {
            weights: services::weights_publisher(&weights, n_params).unwrap(),
            status: services::status(&node, prefix)
                .unwrap()
                .publisher_builder()
                .create()
                .unwrap(),
            _transitions: services::transitions(&node, prefix, 4096)
                .unwrap()
                .subscriber_builder()
                .create()
                .unwrap(),
            _node: node,
        }
    }

    fn publish(&self, weights: &PolicyWeights, version: u64) {
        self.publish_raw(weights.params(), weights.weights_header(version, 0));
    }

    /// Publishes `params` under `header` as they are, valid or not, and a heartbeat naming the
    /// header's version.
    fn publish_raw(&self, params: &[f32], header: WeightsHeader) {
        let sample = self.weights.loan_slice_uninit(params.len()).unwrap();
        let mut sample = sample.write_from_slice(params);
        *sample.user_header_mut() = header;
        sample.send().unwrap();
        self.status
            .send_copy(Heartbeat {
                role: ProcessRole::Learner as u8,
                policy_version: header.version,
                ..Heartbeat::default()
            })
            .unwrap();
    }
}

fn test_prefix(name: &str) -> String {
    format!("test-{}-loop-{name}", std::process::id())
}

/// A learner and the loop's weights subscriber on the services under `prefix`.
fn learner_and_subscriber(
    prefix: &str,
    n_params: usize,
) -> (Learner, WeightsSubscriber<local::Service>) {
    let learner = Learner::open(prefix, n_params);
    let subscriber =
        WeightsSubscriber::<local::Service>::open("loop-test-weights", prefix, 1_000 * MS).unwrap();
    (learner, subscriber)
}

#[test]
fn weights_arriving_mid_episode_are_played_from_the_next_episode_and_not_before() {
    let fixture = deterministic();
    let (learner, mut subscriber) = learner_and_subscriber(
        &test_prefix("mid-episode-weights"),
        fixture.constant_policy(0.0).layout().n_params(),
    );
    let outbox = Outbox::detached(4 * 64);
    let (mut sut, _world) = fixture.started(fixture.constant_policy(0.3), outbox.clone());
    let mut scorers = fixture.scorers();
    sut.reset(&mut scorers.0, &StopFlag::new()).unwrap();
    sut.begin_episode();
    while let Some(report) = sut.step(&mut scorers.0) {
        if report.step == 25 {
            learner.publish(&constant_weights(fixture.obs_dim(), 0.6), 1);
        }
    }
    assert_eq!(sut.policy().version(), 0);
    assert_eq!(sut.policy().pending_version(), None);
    sut.finish_episode(&mut scorers.0, &mut scorers.1, false);
    let swap = sut.swap_weights(Some(&mut subscriber));
    assert_eq!(swap.poll, WeightsPoll::Accepted(1));
    assert_eq!(swap.swapped, Some(1));
    run_episode(&mut sut, &mut scorers, Some(&mut subscriber));

    let (transitions, summaries) = published(&outbox);
    let (first, second) = transitions.split_at(N_STEPS as usize);
    assert!(
        first
            .iter()
            .all(|t| (t.episode, t.policy_version, t.action) == (0, 0, 0.3))
    );
    assert!(
        second
            .iter()
            .all(|t| (t.episode, t.policy_version, t.action) == (1, 1, 0.6))
    );
    assert_eq!(summaries[1].policy_version, 1);
    assert_eq!(subscriber.rejections().total(), 0);
}

/// A weights payload of at most `n_params` values: plausible, huge but finite, any bits (NaN,
/// ±∞, subnormals) or too short.
fn any_payload(n_params: usize) -> impl Strategy<Value = Vec<f32>> {
    prop_oneof![
        prop::collection::vec(-2.0f32..2.0, n_params),
        prop::collection::vec(-1e30f32..1e30, n_params),
        prop::collection::vec(any::<f32>(), n_params),
        prop::collection::vec(any::<f32>(), 0..n_params),
    ]
}

/// Where the arbitrary-weights cases publish: a prefix per case.
static WEIGHTS_CASE: AtomicUsize = AtomicUsize::new(0);

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// Whatever a learner publishes, the loop swaps in only weights that pass every check, and
    /// whatever the policy then outputs (NaN, ±∞, 1e30), every commanded target stays within
    /// the joint limits and moves at most one step's velocity limit per step.
    #[test]
    fn arbitrary_weight_payloads_keep_every_target_in_range_and_within_the_velocity_limit(
        mut payload in any_payload(layout(Fixture::new().obs_dim()).n_params()),
        nonnegative_variances in any::<bool>(),
        honest_header in any::<bool>(),
        (layout_hash, checksum) in (any::<u64>(), any::<u32>()),
    ) {
        let fixture = Fixture::new();
        let layout = layout(fixture.obs_dim());
        if nonnegative_variances && payload.len() == layout.n_params() {
            payload[layout.range(ParamBlock::ObsVar)]
                .iter_mut()
                .for_each(|v| *v = v.abs());
        }
        let header = WeightsHeader {
            version: 1,
            layout_hash: if honest_header { layout.layout_hash() } else { layout_hash },
            t_send_ns: 0,
            n_params: u32::try_from(payload.len()).unwrap(),
            checksum: if honest_header { payload_checksum(&payload) } else { checksum },
            ..WeightsHeader::default()
        };
        let case = WEIGHTS_CASE.fetch_add(1, Ordering::Relaxed);
        let (learner, mut subscriber) = learner_and_subscriber(
            &test_prefix(&format!("arbitrary-weights-{case}")),
            layout.n_params(),
        );
        let outbox = Outbox::detached(4 * 64);
        let (mut sut, _world) = fixture.started(fixture.constant_policy(0.3), outbox.clone());
        let mut scorers = fixture.scorers();
        run_episode(&mut sut, &mut scorers, Some(&mut subscriber));
        learner.publish_raw(&payload, header);
        run_episode(&mut sut, &mut scorers, Some(&mut subscriber));
        run_episode(&mut sut, &mut scorers, Some(&mut subscriber));

        let valid = validate_weights(&header, &payload, &layout).is_ok();
        prop_assert_eq!(sut.policy().version(), u64::from(valid));
        prop_assert_eq!(subscriber.rejections().total(), u32::from(!valid));
        let limits = SafetyLimits::paper(0.02);
        let (transitions, _) = published(&outbox);
        prop_assert_eq!(transitions.len(), 3 * N_STEPS as usize);
        for episode in transitions.chunks(N_STEPS as usize) {
            for t in episode {
                prop_assert!(
                    (limits.angle_min_rad..=limits.angle_max_rad).contains(&t.commanded_rad),
                    "episode {} step {}: target {}", t.episode, t.step, t.commanded_rad
                );
            }
            for pair in episode.windows(2) {
                let change = pair[1].commanded_rad - pair[0].commanded_rad;
                prop_assert!(
                    change.abs() <= limits.max_step_rad() + 1e-6,
                    "episode {} step {}: change {change}", pair[1].episode, pair[1].step
                );
            }
        }
    }
}

#[test]
fn a_learner_that_disappears_does_not_stop_the_loop() {
    let fixture = deterministic();
    let prefix = test_prefix("learner-gone");
    let publisher = TransitionPublisher::spawn::<local::Service, _>(
        PublisherConfig {
            prefix: prefix.clone(),
            node_name: "loop-test-publisher".to_owned(),
            queue_capacity: 4 * 64,
            transitions_buffer: 4096,
            heartbeat_period_ns: 100 * MS,
            episode_log: None,
        },
        rt_controller::clock::SimClock::new(0),
    )
    .unwrap();
    let (learner, mut subscriber) =
        learner_and_subscriber(&prefix, fixture.constant_policy(0.0).layout().n_params());
    let (mut sut, _world) = fixture.started(fixture.constant_policy(0.3), publisher.outbox());
    let mut scorers = fixture.scorers();
    learner.publish(&constant_weights(fixture.obs_dim(), 0.6), 1);
    let first = run_episode(&mut sut, &mut scorers, Some(&mut subscriber));
    assert!(first.published);
    assert_eq!(sut.policy().version(), 1);
    assert!(subscriber.learner_alive(sut.clock().now_ns()));
    drop(learner);

    for _ in 0..3 {
        let report = run_episode(&mut sut, &mut scorers, Some(&mut subscriber));
        assert!(report.published);
        assert_eq!(report.summary.policy_version, 1);
    }
    assert_eq!(
        sut.swap_weights(Some(&mut subscriber)).poll,
        WeightsPoll::Nothing
    );
    assert!(!subscriber.learner_alive(sut.clock().now_ns()));
    let stats = publisher.finish().unwrap();
    assert_eq!(stats.transitions_sent, 4 * u64::from(N_STEPS));
    assert_eq!(stats.summaries_sent, 4);
}

#[test]
fn a_stop_request_truncates_the_episode_and_shutdown_rests_the_finger() {
    let fixture = deterministic();
    let outbox = Outbox::detached(4 * 64);
    let (mut sut, world) = fixture.started_with(
        fixture.constant_policy(0.9),
        outbox.clone(),
        fixture.config(),
        |hand| WatchedHand::new(hand, None),
    );
    let mut scorers = fixture.scorers();
    let stop = StopFlag::new();
    sut.reset(&mut scorers.0, &stop).unwrap();
    sut.begin_episode();
    let mut stopped = false;
    while let Some(report) = sut.step(&mut scorers.0) {
        if report.step == 10 {
            stop.request_stop();
        }
        if stop.is_stop_requested() {
            stopped = true;
            break;
        }
    }
    assert!(stopped);
    let report = sut.finish_episode(&mut scorers.0, &mut scorers.1, true);
    assert!(report.stopped);
    assert_eq!(report.recorded_steps, 11);
    assert!(EpisodeFlags(report.summary.flags).contains(EpisodeFlags::TRUNCATED));
    let (transitions, _) = published(&outbox);
    assert!(transitions.last().unwrap().is_done());
    assert!(world.true_angle_rad() > 0.5);
    sut.shutdown().unwrap();
    assert!(sut.guard().is_at_rest());
    // The last commands reach the joint after the command latency.
    world.advance_to(sut.clock().now_ns() + 10 * MS);
    assert_eq!(world.applied_target_rad() as f32, REST_RAD);
    assert!(sut.hand().deactivated);
}

#[test]
fn held_exploration_noise_shifts_a_block_of_steps_alike_and_fresh_noise_each_step() {
    let noise_of = |hold_steps: u32| {
        let mut fixture = Fixture::new();
        fixture.settings.ppo.noise_hold_steps = hold_steps;
        let outbox = Outbox::detached(4 * 64);
        let (mut sut, _world) = fixture.started(fixture.constant_policy(0.3), outbox.clone());
        run_steps(&mut sut, &mut fixture.scorers());
        let (transitions, _) = published(&outbox);
        assert_eq!(transitions.len(), N_STEPS as usize);
        transitions
            .iter()
            .map(|t| t.action - 0.3)
            .collect::<Vec<f32>>()
    };
    let held = noise_of(10);
    for block in held.chunks(10) {
        assert!(
            block.iter().all(|n| (n - block[0]).abs() < 1e-6),
            "{block:?}"
        );
    }
    assert!((held[0] - held[10]).abs() > 1e-6, "{held:?}");
    let fresh = noise_of(1);
    assert!((fresh[0] - fresh[1]).abs() > 1e-6, "{fresh:?}");
    assert_eq!(
        fresh[0], held[0],
        "the first draw is the stream's first either way"
    );
}

#[test]
fn delta_actions_move_the_target_by_the_action_each_step() {
    let mut fixture = deterministic();
    fixture.settings.control.action_mode = shared::config::ActionMode::Delta;
    let outbox = Outbox::detached(4 * 64);
    let (mut sut, _world) = fixture.started(fixture.constant_policy(0.01), outbox.clone());
    run_steps(&mut sut, &mut fixture.scorers());
    let (transitions, _) = published(&outbox);
    for (k, t) in transitions.iter().enumerate().take(40) {
        let expected = REST_RAD + 0.01 * (k + 1) as f32;
        assert!((t.commanded_rad - expected).abs() < 1e-5, "step {k}");
    }
}

#[test]
fn the_extended_observation_looks_ahead_into_the_references_tracks() {
    let fixture = deterministic();
    let tracks = ReferenceTracks::from_reference(&fixture.reference);
    let lookahead = fixture.settings.observation.lookahead_steps as usize;
    let outbox = Outbox::detached(4 * 64);
    let (mut sut, _world) = fixture.started(fixture.constant_policy(0.3), outbox.clone());
    run_steps(&mut sut, &mut fixture.scorers());
    let (transitions, _) = published(&outbox);
    let layout = ObservationLayout::extended(lookahead);
    assert!(layout.amp_lookahead().start >= LOOKAHEAD_START);
    for t in &transitions[..N_STEPS as usize - lookahead] {
        let k = t.step as usize;
        let amp = &t.obs[layout.amp_lookahead()];
        let onset = &t.obs[layout.onset_lookahead()];
        assert_eq!(amp, &tracks.amp_dbfs[k + 1..k + 1 + lookahead], "step {k}");
        assert_eq!(onset, &tracks.onset[k + 1..k + 1 + lookahead], "step {k}");
    }
}

#[test]
fn a_full_outbox_drops_the_episode_whole_and_says_so() {
    let fixture = Fixture::new();
    let outbox = Outbox::detached(10);
    let (mut sut, _world) = fixture.started(fixture.initial_policy(), outbox.clone());
    let mut scorers = fixture.scorers();
    sut.begin_episode();
    while sut.step(&mut scorers.0).is_some() {}
    let report = sut.finish_episode(&mut scorers.0, &mut scorers.1, false);
    assert!(!report.published);
    assert_eq!(outbox.queue().dropped().episodes, 1);
    assert!(outbox.queue().is_empty());
    assert_eq!(sut.episode_number(), 1);
}

#[test]
fn a_policy_for_another_observation_size_is_refused() {
    let fixture = Fixture::new();
    let (hand, microphone, clock, _) = fixture.rig().into_parts();
    let slot = PolicySlot::new(
        PolicyWeights::initial(layout(8), 1).unwrap(),
        0,
        WeightsOrigin::Initial,
    );
    let Err(err) = ControlLoop::new(
        hand,
        microphone,
        clock,
        fixture.config(),
        slot,
        Outbox::detached(8),
    ) else {
        panic!("the loop was built");
    };
    assert_eq!(
        err,
        LoopError::ObsDimMismatch {
            policy: 8,
            observation: fixture.obs_dim()
        }
    );
}

#[test]
fn the_extended_observation_needs_one_reference_value_per_step() {
    let fixture = Fixture::new();
    let mut config = fixture.config();
    config.reference.amp_dbfs.truncate(3);
    let (hand, microphone, clock, _) = fixture.rig().into_parts();
    let Err(err) = ControlLoop::new(
        hand,
        microphone,
        clock,
        config,
        fixture.initial_policy(),
        Outbox::detached(8),
    ) else {
        panic!("the loop was built");
    };
    assert!(matches!(err, LoopError::ReferenceLength { amp: 3, .. }));
}

#[test]
fn two_loops_with_the_same_seed_play_identical_episodes() {
    let run = || {
        let fixture = Fixture::new();
        let outbox = Outbox::detached(4 * 64);
        let (mut sut, _world) = fixture.started(fixture.initial_policy(), outbox.clone());
        run_episode(&mut sut, &mut fixture.scorers(), None);
        published(&outbox).0
    };
    let (a, b) = (run(), run());
    assert_eq!(a, b);
    assert!(a.windows(2).any(|p| p[0].action != p[1].action));
}

#[test]
fn the_clip_scorer_scores_the_episode_clip_the_loop_recorded() {
    let fixture = deterministic();
    let outbox = Outbox::detached(4 * 64);
    let (mut sut, _world) = fixture.started(fixture.constant_policy(0.9), outbox.clone());
    let mut scorers = fixture.scorers();
    run_steps(&mut sut, &mut scorers);
    let (_, summaries) = published(&outbox);
    let (_, mut check) = fixture.scorers();
    let score = check.score_episode(sut.clip().episode_samples());
    let summary = summaries[0];
    assert_eq!(summary.beat_count, score.beat_count);
    assert!(summary.beat_count >= 1);
    assert_eq!(summary.peak_error_db, score.peak_error_db);
    assert_eq!(summary.dtw_norm, score.dtw_norm);
    assert_eq!(summary.reward_hit, score.reward_hit);
}

#[test]
fn pad_relative_targets_are_measured_from_the_pad_the_loop_found() {
    let mut fixture = deterministic();
    fixture.settings.control.action_mode = shared::config::ActionMode::PadRelative;
    let outbox = Outbox::detached(4 * 64);
    let (mut sut, world) = fixture.started(fixture.constant_policy(-0.2), outbox.clone());
    let mut scorers = fixture.scorers();
    let angle_max_rad = fixture.settings.control.angle_max_rad as f32;
    // Before any contact the origin is the upper joint limit: the target lies past the pad, so
    // the finger stops against it and the loop learns where it is.
    assert!(sut.needs_pad());
    run_episode(&mut sut, &mut scorers, None);
    let (first, _) = published(&outbox);
    let settled = &first[N_STEPS as usize - 5..];
    for t in settled {
        assert!((t.commanded_rad - (angle_max_rad - 0.2)).abs() < 1e-5);
    }
    assert!(!sut.needs_pad());
    let pad_rad = sut.pad_contact().estimate_rad().unwrap();
    let true_pad_rad = world.pad_angle_rad() as f32;
    assert!(
        (pad_rad - true_pad_rad).abs() < 0.02,
        "found the pad at {pad_rad} rad, it is at {true_pad_rad} rad"
    );
    // From then on the same action holds the finger 0.2 rad short of the pad found.
    run_episode(&mut sut, &mut scorers, None);
    let (second, _) = published(&outbox);
    for t in &second[N_STEPS as usize - 5..] {
        assert!(
            (t.commanded_rad - (pad_rad - 0.2)).abs() < 1e-5,
            "{}",
            t.commanded_rad
        );
    }
    assert_eq!(sut.pad_contact().estimate_rad(), Some(pad_rad));
}

#[test]
fn plan_offset_actions_are_added_to_the_references_plan_and_demonstrations_label_the_difference() {
    let mut fixture = deterministic();
    fixture.settings.control.action_mode = shared::config::ActionMode::PlanOffset;
    let plan = ScriptedTap::new(rt_controller::script::TapKind::Single, 5.0);
    let mut config = fixture.config();
    config.reference.plan = Some(plan);
    let outbox = Outbox::detached(4 * 64);
    let (mut sut, _world) =
        fixture.started_with(fixture.constant_policy(0.05), outbox.clone(), config, |h| h);
    let mut scorers = fixture.scorers();
    run_episode(&mut sut, &mut scorers, None);
    let (played, _) = published(&outbox);
    let period_s = 1.0 / f64::from(fixture.settings.control.control_hz);
    let before_stroke = (plan.starts_s[0] / period_s) as u32;
    // At rest before the stroke the plan holds the rest angle, so the target is 0.05 rad above
    // it; every step's action is the policy's own 0.05.
    for t in played
        .iter()
        .filter(|t| (2..before_stroke).contains(&t.step))
    {
        assert!(
            (t.commanded_rad - (plan.rest_rad as f32 + 0.05)).abs() < 1e-5,
            "step {}: {} rad",
            t.step,
            t.commanded_rad
        );
    }
    assert!(played.iter().all(|t| t.action == 0.05));
    // Half-way up the ramp the target is the plan's there plus the offset.
    let ramp_step = before_stroke + 3;
    let ramp = played.iter().find(|t| t.step == ramp_step).unwrap();
    let planned = plan.target_rad(f64::from(ramp_step) * period_s) as f32;
    assert!(
        (ramp.commanded_rad - (planned + 0.05)).abs() < 1e-5,
        "{} rad against the plan's {planned} rad",
        ramp.commanded_rad
    );
    // The plan itself, demonstrated: each action is its offset from the plan, 0.
    sut.set_script(Some(ScriptedEpisode {
        script: plan,
        noise_rad: 0.0,
        role: ScriptRole::Demonstration,
    }));
    run_episode(&mut sut, &mut scorers, None);
    let (demonstrated, _) = published(&outbox);
    assert!(demonstrated.iter().all(|t| t.action.abs() < 1e-6));
}

/// The published transitions and summary of one episode of a constant 0.8 rad target, with
/// eq. 3 and 4 paid as `end_terms_at` says and the reference's attacks at `attacks_s`.
fn end_terms_of(
    end_terms_at: shared::config::EndTermsAt,
    attacks_s: &[f32],
) -> (Vec<Transition>, EpisodeSummary) {
    let mut fixture = deterministic();
    fixture.settings.reward.end_terms_at = end_terms_at;
    let mut config = fixture.config();
    config.reference.attacks_s = attacks_s.to_vec();
    let outbox = Outbox::detached(4 * 64);
    let (mut sut, _world) =
        fixture.started_with(fixture.constant_policy(0.8), outbox.clone(), config, |h| h);
    run_steps(&mut sut, &mut fixture.scorers());
    let (transitions, mut summaries) = published(&outbox);
    (transitions, summaries.remove(0))
}

#[test]
fn eq_3_and_4_are_paid_at_the_steps_of_the_references_attacks_or_at_the_last_step() {
    use shared::config::EndTermsAt;
    let paid_at = |transitions: &[Transition], part: fn(&Transition) -> f32| -> Vec<(u32, f32)> {
        transitions
            .iter()
            .filter(|t| part(t) != 0.0)
            .map(|t| (t.step, part(t)))
            .collect()
    };
    let (transitions, summary) = end_terms_of(EndTermsAt::Beats, &[0.31, 0.62]);
    assert!(summary.reward_hit > 0.0, "the tap is heard");
    let half_hit = summary.reward_hit / 2.0;
    assert_eq!(
        paid_at(&transitions, |t| t.reward_hit),
        [(15, half_hit), (31, half_hit)]
    );
    let timing_steps: Vec<u32> = paid_at(&transitions, |t| t.reward_timing)
        .iter()
        .map(|&(step, _)| step)
        .collect();
    assert!(timing_steps.iter().all(|step| [15, 31].contains(step)));
    let timing_paid: f32 = transitions.iter().map(|t| t.reward_timing).sum();
    assert!((timing_paid - summary.reward_timing).abs() < 1e-6);

    let (transitions, summary) = end_terms_of(EndTermsAt::LastStep, &[0.31, 0.62]);
    assert_eq!(
        paid_at(&transitions, |t| t.reward_hit),
        [(N_STEPS - 1, summary.reward_hit)]
    );
}

#[test]
fn a_labelled_episode_plays_the_policy_and_records_the_scripts_clean_targets() {
    let mut fixture = deterministic();
    fixture.settings.control.action_mode = shared::config::ActionMode::Absolute;
    let outbox = Outbox::detached(4 * 64);
    let (mut sut, _world) = fixture.started(fixture.constant_policy(0.3), outbox.clone());
    let script = ScriptedTap::single_stroke_between(REST_RAD, 0.8, 0.2, 6.0);
    sut.set_script(Some(ScriptedEpisode {
        script,
        noise_rad: 0.05,
        role: ScriptRole::Labels,
    }));
    run_steps(&mut sut, &mut fixture.scorers());
    let (transitions, summaries) = published(&outbox);
    assert_eq!(transitions.len(), N_STEPS as usize);
    let settled = &transitions[10..];
    for t in &transitions {
        let t_s = f64::from(t.step) * f64::from(PERIOD_NS as u32) * 1e-9;
        assert!(
            (t.action - script.target_rad(t_s) as f32).abs() < 1e-6,
            "step {}: the label is the script's clean target",
            t.step
        );
        assert_eq!(t.log_prob, 0.0);
        assert_eq!(t.episode_flags(), EpisodeFlags::LABELLED_DEMONSTRATION);
    }
    for t in settled {
        assert!(
            (t.commanded_rad - 0.3).abs() < 1e-5,
            "step {}: the policy's target is played, not the script's ({})",
            t.step,
            t.commanded_rad
        );
    }
    assert!(
        transitions.iter().any(|t| (t.action - 0.3).abs() > 0.1),
        "the script's stroke differs from the policy's constant target"
    );
    assert_eq!(summaries[0].flags, EpisodeFlags::LABELLED_DEMONSTRATION.0);
}
