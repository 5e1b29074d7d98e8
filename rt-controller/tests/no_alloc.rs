//! The control step allocates nothing: a counting global allocator watches the loop thread
//! through 1000 steps after a warm-up episode, and through whole episodes (reset, steps,
//! scoring, publication into the outbox, weights poll) with the test doubles' hooks, and
//! with the real publisher thread and weights subscriber (iceoryx2 `local` transport; only
//! the loop thread is counted, the publisher thread allocates once per sample it sends).

mod support;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

use iceoryx2::prelude::*;
use rt_controller::clock::SimClock;
use rt_controller::control::{ControlLoop, Hooks, LoopConfig, ReferenceTracks, ResetSpec};
use rt_controller::ipc::publisher::{Outbox, PublisherConfig, TransitionPublisher};
use rt_controller::ipc::weights::{WeightsPoll, WeightsSubscriber};
use rt_controller::policy_slot::PolicySlot;
use rt_controller::safety::{SafetyLimits, WatchdogLimits};
use rt_controller::shutdown::StopFlag;
use shared::msg::services;
use shared::obs::ObservationLayout;
use shared::policy::{ActionMode, Activation, PolicyLayout, PolicyWeights};
use support::*;

struct CountingAllocator;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

fn note_allocation() {
    if COUNTING.try_with(Cell::get).unwrap_or(false) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: every call forwards to the system allocator unchanged; counting touches only a
// const-initialised thread-local Cell and an atomic, neither of which allocates.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note_allocation();
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note_allocation();
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// Allocations made on this thread while `f` runs.
fn allocations_in<T>(f: impl FnOnce() -> T) -> (T, u64) {
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    COUNTING.with(|c| c.set(true));
    let out = f();
    COUNTING.with(|c| c.set(false));
    (out, ALLOCATIONS.load(Ordering::Relaxed) - before)
}

const N_STEPS: u32 = 50;

fn config() -> LoopConfig {
    LoopConfig {
        run_id: 1,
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
        clip_margin_ns: 100 * MS,
        jitter_tolerance_samples: 2,
        tail_timeout_ns: 100 * MS,
        observation: ObservationLayout::paper(),
        action_mode: ActionMode::Stochastic,
        seed: 9,
        reference: ReferenceTracks::default(),
    }
}

#[test]
fn a_thousand_steps_and_whole_episodes_allocate_nothing_on_the_loop_thread() {
    let clock = SimClock::new(1_000_000_000);
    let hand = TestHand::new(clock.clone(), 0.5);
    let mic = TestMic::new(
        12_345,
        20 * MS,
        441,
        Box::new(|t_ns| ((t_ns / 1_000) % 7) as f32 * 1e-4),
    );
    let layout = PolicyLayout::new(6, Activation::Tanh);
    let slot = PolicySlot::new(PolicyWeights::initial(layout, 5).unwrap(), 0);
    let outbox = Outbox::detached(2 * 64);
    let mut sut = ControlLoop::new(hand, mic, clock, config(), slot, outbox.clone()).unwrap();
    sut.start().unwrap();
    let (mut scorer, mut episode_scorer) = (TestScorer::default(), TestScorer::default());
    let mut weights = QueuedWeights::new(Vec::new());
    let stop = StopFlag::new();
    let mut run_episode = |sut: &mut ControlLoop<_, _, _>| {
        let mut hooks = Hooks {
            step_scorer: &mut scorer,
            episode_scorer: &mut episode_scorer,
            weights: Some(&mut weights),
        };
        sut.run_episode(&mut hooks, &stop).unwrap()
    };

    // Warm-up: one whole episode.
    run_episode(&mut sut);
    while outbox.queue().pop().is_some() {}

    let mut step_allocations = 0;
    let mut steps = 0;
    let mut scorer = TestScorer::default();
    let mut episode_scorer = TestScorer::default();
    while steps < 1000 {
        sut.reset(&mut scorer, &stop).unwrap();
        sut.begin_episode();
        loop {
            let (report, allocations) = allocations_in(|| sut.step(&mut scorer));
            if report.is_none() {
                break;
            }
            step_allocations += allocations;
            steps += 1;
        }
        sut.finish_episode(&mut scorer, &mut episode_scorer, false);
        while outbox.queue().pop().is_some() {}
    }
    assert_eq!(step_allocations, 0, "allocations in {steps} steps");

    for _ in 0..5 {
        let (report, allocations) = allocations_in(|| run_episode(&mut sut));
        assert!(report.published);
        assert_eq!(allocations, 0, "allocations in a whole episode");
        while outbox.queue().pop().is_some() {}
    }
}

#[test]
fn whole_episodes_with_the_real_publisher_and_weights_subscriber_allocate_nothing_on_the_loop_thread()
 {
    let prefix = format!("test-{}-no-alloc", std::process::id());
    let publisher = TransitionPublisher::spawn::<local::Service, _>(
        PublisherConfig {
            prefix: prefix.clone(),
            node_name: "no-alloc-publisher".to_owned(),
            queue_capacity: 4 * 64,
            transitions_buffer: 256,
            heartbeat_period_ns: 100 * MS,
            episode_log: None,
        },
        SimClock::new(0),
    )
    .unwrap();
    let mut subscriber =
        WeightsSubscriber::<local::Service>::open("no-alloc-weights", &prefix, 1_000 * MS).unwrap();
    let learner = services::node::<local::Service>("no-alloc-learner").unwrap();
    let layout = PolicyLayout::new(6, Activation::Tanh);
    let weights_service = services::weights(&learner, &prefix).unwrap();
    let weights_publisher =
        services::weights_publisher(&weights_service, layout.n_params()).unwrap();

    let clock = SimClock::new(1_000_000_000);
    let hand = TestHand::new(clock.clone(), 0.5);
    let mic = TestMic::new(
        12_345,
        20 * MS,
        441,
        Box::new(|t_ns| ((t_ns / 1_000) % 7) as f32 * 1e-4),
    );
    let slot = PolicySlot::new(PolicyWeights::initial(layout, 5).unwrap(), 0);
    let mut sut = ControlLoop::new(hand, mic, clock, config(), slot, publisher.outbox()).unwrap();
    sut.start().unwrap();
    let (mut scorer, mut episode_scorer) = (TestScorer::default(), TestScorer::default());
    let stop = StopFlag::new();
    let mut run_episode = |sut: &mut ControlLoop<_, _, _>,
                           subscriber: &mut WeightsSubscriber<_>| {
        let mut hooks = Hooks {
            step_scorer: &mut scorer,
            episode_scorer: &mut episode_scorer,
            weights: Some(subscriber),
        };
        sut.run_episode(&mut hooks, &stop).unwrap()
    };
    run_episode(&mut sut, &mut subscriber);

    for version in 1..=4u64 {
        let weights = PolicyWeights::initial(layout, version).unwrap();
        let mut sample = weights_publisher
            .loan_slice_uninit(layout.n_params())
            .unwrap();
        *sample.user_header_mut() = weights.weights_header(version, 0);
        sample.write_from_slice(weights.params()).send().unwrap();
        let (report, allocations) = allocations_in(|| run_episode(&mut sut, &mut subscriber));
        assert!(report.published);
        assert_eq!(allocations, 0, "allocations in episode {version}");
        assert_eq!(sut.policy().version(), version);
    }
    assert_eq!(subscriber.rejections().total(), 0);
    assert_eq!(
        sut.swap_weights(Some(&mut subscriber)).poll,
        WeightsPoll::Nothing
    );
    let stats = publisher.finish().unwrap();
    assert_eq!(stats.transitions_sent, 5 * u64::from(N_STEPS));
}
