//! The control loop allocates nothing on its thread: a counting global allocator watches the
//! loop thread while it runs on the simulator (`SimRig`) with the real scorers
//! (`AmplitudeScorer`, `ModeScorer`) against the bundled reference:
//!
//! - 1000 control steps after a warm-up episode, counted one step at a time;
//! - whole episodes (the simulated world's next episode, reset, steps, the tail wait, episode
//!   scoring with the clip analysis, DTW and onset matching, publication into the outbox,
//!   weights poll), in both reward modes;
//! - whole episodes with the real publisher thread and weights subscriber (iceoryx2 `local`
//!   transport) while new weights arrive. Only the loop thread is counted: the publisher
//!   thread allocates once per sample it sends (iceoryx2 wraps each loan's state in an `Arc`);
//! - whole episodes of a training session across two references (`train --references`), the
//!   switch between them included.

mod support;

use iceoryx2::prelude::*;
use rt_controller::clock::SimClock;
use rt_controller::control::Hooks;
use rt_controller::control::scoring::WeightsSource;
use rt_controller::ipc::publisher::{Outbox, PublisherConfig, TransitionPublisher};
use rt_controller::ipc::weights::{WeightsPoll, WeightsSubscriber};
use rt_controller::rig::{AudioSpec, HandSpec, Pace, Rig};
use rt_controller::score::{AmplitudeScorer, ModeScorer};
use rt_controller::shutdown::StopFlag;
use rt_controller::training::{Played, ScoredReference, Session};
use rt_controller::warm_start::RigFit;
use shared::alloc_count::{CountingAllocator, allocations_in};
use shared::config::sim::SimSettings;
use shared::config::{ActionMode, Settings};
use shared::msg::services;
use shared::reference::ReferenceTap;
use support::*;

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// One whole episode through `run_episode`.
fn episode(
    sut: &mut SimLoop,
    scorers: &mut (AmplitudeScorer, ModeScorer),
    weights: Option<&mut dyn WeightsSource>,
    stop: &StopFlag,
) -> rt_controller::control::EpisodeReport {
    let mut hooks = Hooks {
        step_scorer: &mut scorers.0,
        episode_scorer: &mut scorers.1,
        weights: match weights {
            Some(source) => Some(&mut *source),
            None => None,
        },
    };
    sut.run_episode(&mut hooks, stop).unwrap()
}

/// The default world (randomised, with its noise and faults) in `settings`.
fn fixture(settings: Settings) -> Fixture {
    Fixture::with_settings(Settings {
        sim: SimSettings::default(),
        ..settings
    })
}

/// Without this, a binary whose counter counted nothing would pass every test below.
#[test]
fn the_counter_sees_an_allocation() {
    let ((), allocations) = allocations_in(|| drop(std::hint::black_box(vec![1u8; 64])));
    assert_eq!(allocations, 1);
}

#[test]
fn a_thousand_steps_on_the_simulator_allocate_nothing_on_the_loop_thread() {
    let fixture = fixture(Settings::default());
    let outbox = Outbox::detached(2 * 64);
    let (mut sut, world) = fixture.started(fixture.initial_policy(), outbox.clone());
    let mut scorers = fixture.scorers();
    let stop = StopFlag::new();

    // Warm-up: one whole episode.
    episode(&mut sut, &mut scorers, None, &stop);
    while outbox.queue().pop().is_some() {}

    let mut step_allocations = 0;
    let mut steps = 0;
    while steps < 1000 {
        world.begin_episode();
        sut.reset(&mut scorers.0, &stop).unwrap();
        sut.begin_episode();
        loop {
            let (report, allocations) = allocations_in(|| sut.step(&mut scorers.0));
            if report.is_none() {
                break;
            }
            step_allocations += allocations;
            steps += 1;
        }
        sut.finish_episode(&mut scorers.0, &mut scorers.1, false);
        while outbox.queue().pop().is_some() {}
    }
    assert_eq!(step_allocations, 0, "allocations in {steps} steps");
}

#[test]
fn whole_episodes_with_episode_scoring_allocate_nothing_in_either_reward_mode() {
    for settings in [Settings::default(), Settings::paper()] {
        let fixture = fixture(settings);
        let outbox = Outbox::detached(2 * 64);
        let (mut sut, world) = fixture.started(fixture.constant_policy(0.9), outbox.clone());
        let mut scorers = fixture.scorers();
        let stop = StopFlag::new();
        episode(&mut sut, &mut scorers, None, &stop);
        while outbox.queue().pop().is_some() {}
        for _ in 0..5 {
            let (report, allocations) = allocations_in(|| {
                world.begin_episode();
                episode(&mut sut, &mut scorers, None, &stop)
            });
            assert!(report.published);
            assert!(report.summary.beat_count >= 1, "the finger never tapped");
            assert_eq!(allocations, 0, "allocations in a whole episode");
            while outbox.queue().pop().is_some() {}
        }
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
    let fixture = fixture(Settings::default());
    let learner = services::node::<local::Service>("no-alloc-learner").unwrap();
    let layout = layout(fixture.obs_dim());
    let weights_service = services::weights(&learner, &prefix).unwrap();
    let weights_publisher =
        services::weights_publisher(&weights_service, layout.n_params()).unwrap();

    let (mut sut, world) = fixture.started(fixture.initial_policy(), publisher.outbox());
    let mut scorers = fixture.scorers();
    let stop = StopFlag::new();
    episode(&mut sut, &mut scorers, Some(&mut subscriber), &stop);

    for version in 1..=4u64 {
        let weights = shared::policy::PolicyWeights::initial(layout, version).unwrap();
        let mut sample = weights_publisher
            .loan_slice_uninit(layout.n_params())
            .unwrap();
        *sample.user_header_mut() = weights.weights_header(version, 0);
        sample.write_from_slice(weights.params()).send().unwrap();
        world.begin_episode();
        let (report, allocations) =
            allocations_in(|| episode(&mut sut, &mut scorers, Some(&mut subscriber), &stop));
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

#[test]
fn a_session_across_two_references_switches_between_episodes_without_allocating() {
    let fixture = Fixture::new();
    plays_two_references_in_turn_without_allocating(&fixture, None);
    // A policy of offsets from each reference's plan: the plans switch with the references.
    let mut settings = fixture.settings.clone();
    settings.control.action_mode = ActionMode::PlanOffset;
    let fit = RigFit {
        level_slope_db_per_decade: 26.0,
        level_at_1_rad_s_dbfs: -27.0,
        travel_rad: 0.6,
        lag_s: 0.04,
    };
    plays_two_references_in_turn_without_allocating(&Fixture::with_settings(settings), Some(&fit));
}

/// Plays `fixture`'s reference and the bundled double in turn, planned from `rig_fit`, and
/// checks that no episode after the warm-up allocates, its switch included.
fn plays_two_references_in_turn_without_allocating(fixture: &Fixture, rig_fit: Option<&RigFit>) {
    let settings = &fixture.settings;
    let control = &settings.control;
    let double =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../references/double_tap.wav");
    let double = ReferenceTap::load(&double, control.control_hz, control.episode_duration_s)
        .unwrap()
        .0;
    let rig = Rig::build(&HandSpec::Sim, &AudioSpec::Sim, Pace::Fast, settings, 3).unwrap();
    let outbox = Outbox::detached(2 * 64);
    let scored = ScoredReference::new(
        settings,
        &fixture.reference,
        rig.audio.sample_rate_hz(),
        rig_fit,
    )
    .unwrap();
    let mut sut = Session::start(
        rig,
        settings,
        scored,
        fixture.config(),
        fixture.constant_policy(0.0),
        outbox.clone(),
        StopFlag::new(),
    )
    .unwrap();
    sut.add_references(settings, &[double], rig_fit).unwrap();
    let mut play = || {
        let (played, allocations) = allocations_in(|| sut.play(None).unwrap());
        while outbox.queue().pop().is_some() {}
        let Played::Episode(report) = played else {
            panic!("no episode: {played:?}");
        };
        (report.summary.reference_beat_count, allocations)
    };
    for beats in [1, 2] {
        assert_eq!(play().0, beats, "warm-up");
    }
    for episode in 0..4 {
        let (beats, allocations) = play();
        assert_eq!(beats, 1 + episode % 2, "the references in turn");
        assert_eq!(
            allocations, 0,
            "allocations in episode {episode} and its switch"
        );
    }
}
