//! Criterion benchmark `sim_episode_1s`: one simulated 1 s episode (world and audio, no
//! learner) of the scripted single tap, driven at 50 Hz through the controller traits.
//!
//! Run with `cargo bench -p rt-controller --bench sim`. Real time is 1 s per iteration, so the
//! x-real-time figure is `1 s / median`.

use criterion::{Criterion, criterion_group, criterion_main};
use rt_controller::script::{ScriptedTap, TapKind};
use rt_controller::sim::episode::{play_scripted, ready_rig};
use shared::config::sim::SimSettings;
use std::hint::black_box;

fn sim_episode_1s(c: &mut Criterion) {
    let Ok(mut rig) = ready_rig(&SimSettings::default(), 1) else {
        return;
    };
    let script = ScriptedTap::new(TapKind::Single, ScriptedTap::DEFAULT_SPEED_RAD_S);
    c.bench_function("sim_episode_1s", |b| {
        b.iter(|| {
            rig.world.begin_episode();
            let recording = play_scripted(&mut rig, &script);
            black_box(recording.map(|r| r.samples.len()).unwrap_or(0))
        });
    });
}

criterion_group!(benches, sim_episode_1s);
criterion_main!(benches);
