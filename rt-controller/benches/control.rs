//! Criterion benchmarks of the controller's deadline path.
//!
//! - `control_step`: one [`ControlLoop::step`] on the test doubles (first-order finger,
//!   late microphone, 441-sample blocks at 44.1 kHz) with the paper's 6-entry observation
//!   and a 2 × 128 tanh actor; the simulated clock makes the deadline wait free, so this is
//!   the step's own work. Episode boundaries are excluded from the measurement.
//! - `policy_forward`: the actor's mean action alone (`shared::policy`).
//!
//! Run with `cargo bench -p rt-controller --bench control`.

#[path = "../tests/support/mod.rs"]
mod support;

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use rt_controller::clock::{MonotonicClock, SimClock};
use rt_controller::control::{ControlLoop, LoopConfig, ReferenceTracks, ResetSpec};
use rt_controller::ipc::publisher::Outbox;
use rt_controller::policy_slot::PolicySlot;
use rt_controller::safety::{SafetyLimits, WatchdogLimits};
use shared::obs::ObservationLayout;
use shared::policy::{ActionMode, Activation, PolicyLayout, PolicyScratch, PolicyWeights};
use support::*;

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

fn layout() -> PolicyLayout {
    PolicyLayout::new(6, Activation::Tanh)
}

fn control_step(c: &mut Criterion) {
    let clock = SimClock::new(1_000_000_000);
    let hand = TestHand::new(clock.clone(), 0.3);
    let mic = TestMic::new(
        12_345,
        20 * MS,
        441,
        Box::new(|t_ns| ((t_ns / 1_000) % 7) as f32 * 1e-3),
    );
    let slot = PolicySlot::new(PolicyWeights::initial(layout(), 5).unwrap(), 0);
    let outbox = Outbox::detached(4 * 64);
    let mut sut = ControlLoop::new(hand, mic, clock, config(), slot, outbox.clone()).unwrap();
    sut.start().unwrap();
    let (mut scorer, mut episode_scorer) = (TestScorer::default(), TestScorer::default());
    sut.begin_episode();
    c.bench_function("control_step", |b| {
        b.iter_custom(|iters| {
            let mut total_ns = 0;
            for _ in 0..iters {
                let start_ns = MonotonicClock::read_ns();
                let report = sut.step(&mut scorer);
                total_ns += MonotonicClock::read_ns() - start_ns;
                if report.is_none() {
                    sut.finish_episode(&mut scorer, &mut episode_scorer, false);
                    while outbox.queue().pop().is_some() {}
                    sut.begin_episode();
                }
            }
            Duration::from_nanos(total_ns)
        });
    });
}

fn policy_forward(c: &mut Criterion) {
    let weights = PolicyWeights::initial(layout(), 5).unwrap();
    let mut scratch = PolicyScratch::new(weights.layout());
    let obs = [0.3, 0.31, 0.5, 0.4, -2.0, -60.0];
    c.bench_function("policy_forward", |b| {
        b.iter(|| weights.mean_action(black_box(&obs), &mut scratch).unwrap());
    });
}

criterion_group!(benches, control_step, policy_forward);
criterion_main!(benches);
