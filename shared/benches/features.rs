//! Timings of the sound features on their two paths.
//!
//! - `episode_features_1s`: scoring a 1 s, 44.1 kHz episode clip with a pre-built analyzer and
//!   DTW scratch (onset envelope, onsets, beats, RMS, then DTW against a reference envelope).
//!   Target: under 2 ms.
//! - `step_rms`: one control step's window level (882 samples, 20 ms at 50 Hz). Target: under 5 us.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use shared::features::{ClipAnalyzer, ClipFeatures, Dtw, window_rms_dbfs};

/// 1 s of low noise with a decaying 400 Hz tap starting at `tap_s`.
fn tap_clip(tap_s: f32) -> Vec<f32> {
    (0..44_100)
        .map(|n| {
            let noise = 1e-3 * ((n * 7919 % 1000) as f32 / 500.0 - 1.0);
            let t = n as f32 / 44_100.0 - tap_s;
            let tap = if t >= 0.0 {
                0.6 * (-t / 0.01).exp() * (2.0 * std::f32::consts::PI * 400.0 * t).sin()
            } else {
                0.0
            };
            noise + tap
        })
        .collect()
}

fn episode_features(c: &mut Criterion) {
    let clip = tap_clip(0.30);
    let mut analyzer = ClipAnalyzer::new(44_100, clip.len()).expect("analyzer");
    let reference = analyzer
        .analyze(&tap_clip(0.25))
        .expect("reference")
        .onset_env;
    let mut features = ClipFeatures::with_capacity(clip.len());
    let mut dtw = Dtw::new(reference.len(), reference.len());
    c.bench_function("episode_features_1s", |b| {
        b.iter(|| {
            analyzer
                .analyze_into(black_box(&clip), &mut features)
                .expect("analysis");
            dtw.align(&features.onset_env, &reference).expect("dtw")
        })
    });
}

fn step_rms(c: &mut Criterion) {
    let clip = tap_clip(0.0);
    let window = &clip[..882];
    c.bench_function("step_rms", |b| {
        b.iter(|| window_rms_dbfs(black_box(window)))
    });
}

criterion_group!(benches, episode_features, step_rms);
criterion_main!(benches);
