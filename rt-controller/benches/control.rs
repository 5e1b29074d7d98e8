//! Criterion benchmarks of the controller's deadline path.
//!
//! - `control_step`: one `ControlLoop::step` on the simulator (`SimRig`: simulated finger,
//!   pad, room and microphone with domain randomisation on; 256-frame blocks at 44.1 kHz, 5-30 ms
//!   input latency) with the default extended observation (17 entries), a 2 x 128 tanh actor
//!   and the real step scorer. The simulated clock makes the deadline wait free, so this is the
//!   step's own work plus the simulation of one 20 ms period. Episode boundaries (scoring,
//!   reset) are excluded from the measurement. Before criterion's run, 10^4 single steps are
//!   timed one by one and their p50 / p99 / max printed (criterion reports no percentiles).
//! - `policy_forward`: the actor's mean action alone (`shared::policy`).
//!
//! Run with `cargo bench -p rt-controller --bench control`.

#[path = "../tests/support/mod.rs"]
mod support;

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use rt_controller::clock::MonotonicClock;
use rt_controller::ipc::publisher::Outbox;
use shared::config::Settings;
use shared::policy::{PolicyScratch, PolicyWeights};
use support::*;

fn control_step(c: &mut Criterion) {
    let fixture = Fixture::with_settings(Settings::default());
    let outbox = Outbox::detached(4 * 64);
    let (mut sut, world) = fixture.started(fixture.initial_policy(), outbox.clone());
    let (mut step_scorer, mut clip_scorer) = fixture.scorers();
    sut.begin_episode();
    let mut step = |sut: &mut SimLoop| {
        let start_ns = MonotonicClock::read_ns();
        let report = sut.step(&mut step_scorer);
        let elapsed_ns = MonotonicClock::read_ns() - start_ns;
        if report.is_none() {
            sut.finish_episode(&mut step_scorer, &mut clip_scorer, false);
            while outbox.queue().pop().is_some() {}
            world.begin_episode();
            sut.begin_episode();
        }
        elapsed_ns
    };
    let mut samples_ns: Vec<u64> = (0..10_000).map(|_| step(&mut sut)).collect();
    samples_ns.sort_unstable();
    let at = |q: f64| samples_ns[((samples_ns.len() - 1) as f64 * q) as usize] as f64 / 1e3;
    println!(
        "control_step single-step timings over {} steps: p50 {:.1} us, p99 {:.1} us, max {:.1} us",
        samples_ns.len(),
        at(0.5),
        at(0.99),
        at(1.0)
    );
    c.bench_function("control_step", |b| {
        b.iter_custom(|iters| {
            let total_ns: u64 = (0..iters).map(|_| step(&mut sut)).sum();
            Duration::from_nanos(total_ns)
        });
    });
}

fn policy_forward(c: &mut Criterion) {
    let weights = PolicyWeights::initial(layout(6), 5).unwrap();
    let mut scratch = PolicyScratch::new(weights.layout());
    let obs = [0.3, 0.31, 0.5, 0.4, -2.0, -60.0];
    c.bench_function("policy_forward", |b| {
        b.iter(|| weights.mean_action(black_box(&obs), &mut scratch).unwrap());
    });
}

criterion_group!(benches, control_step, policy_forward);
criterion_main!(benches);
