//! Criterion benchmark `sim_episode_1s`: one simulated 1 s episode (world and audio, no
//! learner) of the scripted single tap, driven at 50 Hz through the controller traits.
//!
//! Run with `cargo bench -p rt-controller --bench sim`. Real time is 1 s per iteration, so the
//! x-real-time figure is `1 s / median`.

use criterion::{Criterion, criterion_group, criterion_main};
use rt_controller::audio::AudioSource;
use rt_controller::hand::Hand;
use rt_controller::script::{ScriptedTap, TapKind};
use rt_controller::sim::SimRig;
use rt_controller::sim::episode::run_open_loop;
use shared::config::sim::SimSettings;
use std::hint::black_box;

fn sim_episode_1s(c: &mut Criterion) {
    let Ok(mut rig) = SimRig::new(&SimSettings::default(), 1) else {
        return;
    };
    let ready = rig.hand.connect(0).and_then(|()| rig.hand.activate(0));
    if ready.is_err() || rig.microphone.start(0).is_err() {
        return;
    }
    let script = ScriptedTap::new(TapKind::Single, ScriptedTap::DEFAULT_SPEED_RAD_S);
    c.bench_function("sim_episode_1s", |b| {
        b.iter(|| {
            rig.world.begin_episode();
            let recording = run_open_loop(
                &mut rig.hand,
                &mut rig.microphone,
                &mut rig.clock,
                &script,
                1.0,
                50.0,
            );
            black_box(recording.map(|r| r.samples.len()).unwrap_or(0))
        });
    });
}

criterion_group!(benches, sim_episode_1s);
criterion_main!(benches);
