//! Proves the feature code that runs per step, or at episode end with preallocated scratch,
//! allocates nothing. A counting `#[global_allocator]` (this test binary only) counts the
//! allocations of the current thread, so parallel tests do not disturb each other.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use shared::features::{ClipAnalyzer, ClipFeatures, Dtw, window_rms_dbfs};

struct CountingAllocator;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn count_one() {
    // `try_with` because the allocator can run while this thread's locals are torn down.
    let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
}

// SAFETY: every call is forwarded unchanged to the system allocator; counting has no effect on
// the memory handed out.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_one();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count_one();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_one();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

fn allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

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

#[test]
fn window_rms_dbfs_allocates_nothing_over_many_calls() {
    let clip = tap_clip();
    let before = allocations();
    let mut sum_dbfs = 0.0;
    for _ in 0..200 {
        for window in clip.chunks_exact(882) {
            sum_dbfs += window_rms_dbfs(std::hint::black_box(window));
        }
    }
    let after = allocations();
    assert!(sum_dbfs < 0.0);
    assert_eq!(after - before, 0, "10000 window_rms_dbfs calls allocated");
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
    let before = allocations();
    for _ in 0..5 {
        analyzer.analyze_into(&clip, &mut features).unwrap();
        dtw.align(&features.onset_env, &reference).unwrap();
    }
    let after = allocations();
    assert_eq!(features.beat_count(), 1);
    assert_eq!(after - before, 0, "5 episode analyses allocated");
}
