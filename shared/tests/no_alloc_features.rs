//! Proves the feature code that runs per step, or at episode end with preallocated scratch,
//! allocates nothing. A counting `#[global_allocator]` (this test binary only) counts the
//! allocations of the current thread, so parallel tests do not disturb each other.

use shared::alloc_count::{CountingAllocator, allocations_in};
use shared::features::{ClipAnalyzer, ClipFeatures, Dtw, window_rms_dbfs};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// A 1 s clip: low noise and one decaying 400 Hz tap at 0.3 s.
fn tap_clip() -> Vec<f32> {
    (0..44_100)
        .map(|n| {
            let noise = 1e-3 * ((n * 7919 % 1000) as f32 / 500.0 - 1.0);
            let t = (n as f32 - 13_230.0) / 44_100.0;
            let tap = if t >= 0.0 {
                0.6 * (-t / 0.01).exp() * (2.0 * std::f32::consts::PI * 400.0 * t).sin()
            } else {
                0.0
            };
            noise + tap
        })
        .collect()
}

/// Without this, a binary whose counter counted nothing would pass every test below.
#[test]
fn the_counter_sees_an_allocation() {
    let ((), allocations) = allocations_in(|| drop(std::hint::black_box(vec![1u8; 64])));
    assert_eq!(allocations, 1);
}

#[test]
fn window_rms_dbfs_allocates_nothing_over_many_calls() {
    let clip = tap_clip();
    let (sum_dbfs, allocations) = allocations_in(|| {
        let mut sum_dbfs = 0.0;
        for _ in 0..200 {
            for window in clip.chunks_exact(882) {
                sum_dbfs += window_rms_dbfs(std::hint::black_box(window));
            }
        }
        sum_dbfs
    });
    assert!(sum_dbfs < 0.0);
    assert_eq!(allocations, 0, "10000 window_rms_dbfs calls allocated");
}

#[test]
fn episode_analysis_and_dtw_allocate_nothing_with_prebuilt_scratch() {
    let clip = tap_clip();
    let mut analyzer = ClipAnalyzer::new(44_100, clip.len()).unwrap();
    let mut features = ClipFeatures::with_capacity(clip.len());
    let reference = analyzer.analyze(&clip).unwrap().onset_env;
    let mut dtw = Dtw::new(reference.len(), reference.len());
    // The counter starts only after a first, warm-up episode.
    analyzer.analyze_into(&clip, &mut features).unwrap();
    let ((), allocations) = allocations_in(|| {
        for _ in 0..5 {
            analyzer.analyze_into(&clip, &mut features).unwrap();
            dtw.align(&features.onset_env, &reference).unwrap();
        }
    });
    assert_eq!(features.beat_count(), 1);
    assert_eq!(allocations, 0, "5 episode analyses allocated");
}
