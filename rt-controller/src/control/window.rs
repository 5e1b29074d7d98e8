//! Audio windowing by capture time: [`EpisodeClip`] places timestamped blocks in one
//! preallocated episode buffer and exposes each step's window once all of it has arrived.
//!
//! Sample `i` of the clip is the sample captured at `t0 + i / sample_rate`, where `t0` is the
//! episode's first deadline; a block lands where its capture timestamp says, not where its
//! arrival time would put it. Step `k`'s window is `[t0 + k * period, t0 + (k + 1) * period)`,
//! i.e. the samples captured while the command of step `k` was in force.
//!
//! # Windows and input latency
//! Samples reach the loop some 5-30 ms after capture (ADC, USB and host buffering), so at
//! step `k` window `k` has not even begun to arrive: window `k` is *complete* only some steps
//! later. The design that keeps the step non-blocking:
//! - the step's amplitude observation uses the newest **complete** window
//!   ([`EpisodeClip::newest_complete_window`]), as old as the latency makes it;
//! - the step's amplitude reward (eq. 1) is **not** computed in the step: the episode's
//!   transitions are held in a preallocated buffer, and at the episode end (after waiting,
//!   with a bound, for the latency tail of the last window) every step's reward is computed
//!   from its aligned window of the finished clip ([`EpisodeClip::window`]). The episode-end
//!   terms (eq. 2-4) need the whole clip and are added to the last step anyway, and the
//!   episode is published only after scoring, so finalising eq. 1 there costs the learner
//!   nothing and keeps the deadline path free of reward work.
//!
//! # Defects
//! Consecutive blocks are contiguous when a block's first sample lands within
//! `jitter_tolerance_samples` of where the previous block ended; it is then placed exactly
//! there, so timestamp jitter does not tear the clip. A block that starts later leaves a
//! gap (zeros, counted); one that starts earlier overlaps (the first arrival is kept, the
//! repeat counted). Either sets [`EpisodeFlags::AUDIO_GAP`] through [`EpisodeClip::flags`].
//! Samples captured before `t0` are pre-roll and ignored; samples after the clip's capacity
//! are counted, not flagged.

use shared::msg::EpisodeFlags;
use thiserror::Error;

use crate::audio::TimedBlock;

const NS_PER_S: i128 = 1_000_000_000;

/// An episode clip that cannot be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum ClipError {
    /// The sample rate must be positive.
    #[error("the audio sample rate must be positive")]
    ZeroSampleRate,
    /// The step period must be positive.
    #[error("the control period must be positive")]
    ZeroPeriod,
    /// The episode must have at least one step.
    #[error("an episode needs at least one step")]
    NoSteps,
}

/// How an [`EpisodeClip`] is sized and how strict it is about timestamps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClipSpec {
    /// Sample rate of the audio source (Hz).
    pub sample_rate_hz: u32,
    /// Control period (ns); one window per step.
    pub period_ns: u64,
    /// Steps per episode (`T`).
    pub n_steps: u32,
    /// Extra capture time kept after the last window (ns), e.g. a reverb tail for scoring.
    pub margin_ns: u64,
    /// Largest timestamp disagreement between consecutive blocks still taken as contiguous
    /// (samples).
    pub jitter_tolerance_samples: u32,
}

/// What went wrong with the episode's audio so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ClipDefects {
    /// Blocks that started later than the previous block ended.
    pub gap_events: u32,
    /// Samples missing in those gaps (left zero).
    pub gap_samples: u64,
    /// Blocks that started earlier than the previous block ended.
    pub overlap_events: u32,
    /// Samples dropped because they repeated already placed capture times.
    pub overlap_samples: u64,
    /// Samples captured after the clip's end (normal once the episode is over).
    pub beyond_end_samples: u64,
}

/// One episode's audio, aligned by capture time, in a buffer sized once at construction.
#[derive(Debug, Clone)]
pub struct EpisodeClip {
    spec: ClipSpec,
    samples: Vec<f32>,
    t0_ns: u64,
    started: bool,
    /// Clip position just after the newest placed sample (may lie before 0 or past the end).
    next_pos: i64,
    complete_windows: u32,
    defects: ClipDefects,
}

impl EpisodeClip {
    /// A clip for episodes of `spec.n_steps` windows plus `spec.margin_ns` of tail.
    pub fn new(spec: ClipSpec) -> Result<Self, ClipError> {
        if spec.sample_rate_hz == 0 {
            return Err(ClipError::ZeroSampleRate);
        }
        if spec.period_ns == 0 {
            return Err(ClipError::ZeroPeriod);
        }
        if spec.n_steps == 0 {
            return Err(ClipError::NoSteps);
        }
        let episode_ns = u64::from(spec.n_steps).saturating_mul(spec.period_ns);
        let capacity = samples_in(
            episode_ns.saturating_add(spec.margin_ns),
            spec.sample_rate_hz,
        );
        Ok(Self {
            spec,
            samples: vec![0.0; capacity],
            t0_ns: 0,
            started: false,
            next_pos: 0,
            complete_windows: 0,
            defects: ClipDefects::default(),
        })
    }

    /// The spec the clip was built with.
    pub fn spec(&self) -> ClipSpec {
        self.spec
    }

    /// Capacity of the clip (samples): the episode's windows plus the margin.
    pub fn capacity_samples(&self) -> usize {
        self.samples.len()
    }

    /// Starts a new episode whose step 0 is due at `t0_ns`: clears the clip and its defects.
    pub fn begin(&mut self, t0_ns: u64) {
        self.samples.fill(0.0);
        self.t0_ns = t0_ns;
        self.started = false;
        self.next_pos = 0;
        self.complete_windows = 0;
        self.defects = ClipDefects::default();
    }

    /// Time of the clip's sample 0 (ns).
    pub fn t0_ns(&self) -> u64 {
        self.t0_ns
    }

    /// Clip position of the sample captured at `t_ns` (rounded to the nearest sample).
    fn position_of(&self, t_ns: u64) -> i64 {
        let since_t0 = i128::from(t_ns) - i128::from(self.t0_ns);
        let scaled = since_t0 * i128::from(self.spec.sample_rate_hz) + NS_PER_S / 2;
        let pos = scaled.div_euclid(NS_PER_S);
        i64::try_from(pos).unwrap_or(if pos < 0 { i64::MIN } else { i64::MAX })
    }

    /// Sample range `[start, end)` of step `k`'s window.
    pub fn window_range(&self, k: u32) -> (usize, usize) {
        let start_ns = u64::from(k).saturating_mul(self.spec.period_ns);
        let end_ns = start_ns.saturating_add(self.spec.period_ns);
        (
            samples_in(start_ns, self.spec.sample_rate_hz),
            samples_in(end_ns, self.spec.sample_rate_hz),
        )
    }

    /// Places one block by its capture time.
    pub fn feed(&mut self, block: TimedBlock<'_>) {
        let len = i64::try_from(block.samples.len()).unwrap_or(i64::MAX);
        let pos = self.position_of(block.t_first_ns);
        let tolerance = i64::from(self.spec.jitter_tolerance_samples);
        let expected = self.next_pos;
        let first = !self.started;
        let (start, lowest) = if first {
            // The first block sits where it was captured; samples before t0 are pre-roll.
            if pos > tolerance {
                self.note_gap(pos);
            }
            (pos, 0)
        } else if pos.abs_diff(expected) <= tolerance.unsigned_abs() {
            (expected, expected)
        } else if pos > expected {
            self.note_gap(pos - expected);
            (pos, pos)
        } else {
            self.defects.overlap_events = self.defects.overlap_events.saturating_add(1);
            let repeated = (expected - pos).min(len);
            self.defects.overlap_samples = self
                .defects
                .overlap_samples
                .saturating_add(repeated.unsigned_abs());
            (pos, expected)
        };
        self.started = true;
        self.place(block.samples, start, lowest.max(0));
        let end = start.saturating_add(len);
        self.next_pos = if first { end } else { expected.max(end) };
        self.advance_complete_windows();
    }

    fn note_gap(&mut self, missing: i64) {
        self.defects.gap_events = self.defects.gap_events.saturating_add(1);
        self.defects.gap_samples = self
            .defects
            .gap_samples
            .saturating_add(missing.unsigned_abs());
    }

    /// Copies the samples of a block starting at clip position `start` into the clip, keeping
    /// only positions at or after `lowest`.
    fn place(&mut self, samples: &[f32], start: i64, lowest: i64) {
        let skip = usize::try_from(lowest.saturating_sub(start)).unwrap_or(0);
        let Some(kept) = samples.get(skip..) else {
            return;
        };
        let Ok(first) = usize::try_from(start.max(lowest)) else {
            return;
        };
        let capacity = self.samples.len();
        let fits = capacity.saturating_sub(first).min(kept.len());
        if let (Some(dst), Some(src)) =
            (self.samples.get_mut(first..first + fits), kept.get(..fits))
        {
            dst.copy_from_slice(src);
        }
        let beyond = (kept.len() - fits) as u64;
        self.defects.beyond_end_samples = self.defects.beyond_end_samples.saturating_add(beyond);
    }

    /// Samples placed contiguously from the clip's start, capped at the capacity.
    fn frontier(&self) -> usize {
        usize::try_from(self.next_pos.max(0))
            .unwrap_or(usize::MAX)
            .min(self.samples.len())
    }

    fn advance_complete_windows(&mut self) {
        let frontier = self.frontier();
        while self.complete_windows < self.spec.n_steps {
            let (_, end) = self.window_range(self.complete_windows);
            if end > frontier {
                break;
            }
            self.complete_windows += 1;
        }
    }

    /// Number of leading windows whose every sample has arrived (at most `n_steps`).
    pub fn complete_windows(&self) -> u32 {
        self.complete_windows
    }

    /// True once all `n_steps` windows have arrived.
    pub fn is_complete(&self) -> bool {
        self.complete_windows == self.spec.n_steps
    }

    /// The samples of step `k`'s window, once all of them have arrived.
    pub fn window(&self, k: u32) -> Option<&[f32]> {
        if k >= self.complete_windows {
            return None;
        }
        let (start, end) = self.window_range(k);
        self.samples.get(start..end)
    }

    /// The newest complete window and its step index, if any window is complete.
    pub fn newest_complete_window(&self) -> Option<(u32, &[f32])> {
        let k = self.complete_windows.checked_sub(1)?;
        self.window(k).map(|w| (k, w))
    }

    /// The clip of the episode's `n_steps` windows (what has not arrived is zero).
    pub fn episode_samples(&self) -> &[f32] {
        let (_, end) = self.window_range(self.spec.n_steps.saturating_sub(1));
        self.samples.get(..end).unwrap_or(&self.samples)
    }

    /// The whole buffer, windows and margin (what has not arrived is zero).
    pub fn all_samples(&self) -> &[f32] {
        &self.samples
    }

    /// Defect counters of the current episode.
    pub fn defects(&self) -> ClipDefects {
        self.defects
    }

    /// [`EpisodeFlags::AUDIO_GAP`] when a gap or overlap was seen, else clean.
    pub fn flags(&self) -> EpisodeFlags {
        let d = self.defects;
        if d.gap_events > 0 || d.overlap_events > 0 {
            EpisodeFlags::AUDIO_GAP
        } else {
            EpisodeFlags::CLEAN
        }
    }
}

/// Number of whole samples in `duration_ns` at `rate_hz`, rounded to the nearest sample.
fn samples_in(duration_ns: u64, rate_hz: u32) -> usize {
    let n = (u128::from(duration_ns) * u128::from(rate_hz) + 500_000_000) / 1_000_000_000;
    usize::try_from(n).unwrap_or(usize::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::audio::{AudioError, AudioSource, AudioStats};
    use crate::clock::{Clock, SimClock};

    const RATE_HZ: u32 = 44_100;
    const PERIOD_NS: u64 = 20_000_000;
    const SAMPLE_NS: f64 = 1e9 / RATE_HZ as f64;

    fn spec(n_steps: u32) -> ClipSpec {
        ClipSpec {
            sample_rate_hz: RATE_HZ,
            period_ns: PERIOD_NS,
            n_steps,
            margin_ns: 0,
            jitter_tolerance_samples: 2,
        }
    }

    /// Capture time of absolute sample `n` of a stream whose sample 0 was captured at `origin_ns`.
    fn capture_ns(origin_ns: u64, n: u64) -> u64 {
        origin_ns + (n as f64 * SAMPLE_NS).round() as u64
    }

    /// A microphone that delivers each sample `latency_ns` after it was captured, in fixed
    /// blocks, stamped with the true capture time. Each sample's value is its absolute index.
    struct LateMicrophone {
        origin_ns: u64,
        latency_ns: u64,
        block_len: usize,
        next_n: u64,
        block: Vec<f32>,
    }

    impl LateMicrophone {
        fn new(origin_ns: u64, latency_ns: u64, block_len: usize) -> Self {
            Self {
                origin_ns,
                latency_ns,
                block_len,
                next_n: 0,
                block: vec![0.0; block_len],
            }
        }
    }

    impl AudioSource for LateMicrophone {
        fn sample_rate_hz(&self) -> u32 {
            RATE_HZ
        }

        fn start(&mut self, _now_ns: u64) -> Result<(), AudioError> {
            Ok(())
        }

        fn drain(
            &mut self,
            now_ns: u64,
            sink: &mut dyn FnMut(TimedBlock<'_>),
        ) -> Result<usize, AudioError> {
            let mut delivered = 0;
            loop {
                let last_n = self.next_n + self.block_len as u64 - 1;
                if capture_ns(self.origin_ns, last_n) + self.latency_ns > now_ns {
                    return Ok(delivered);
                }
                for (i, s) in self.block.iter_mut().enumerate() {
                    *s = (self.next_n + i as u64) as f32;
                }
                sink(TimedBlock {
                    t_first_ns: capture_ns(self.origin_ns, self.next_n),
                    samples: &self.block,
                });
                self.next_n += self.block_len as u64;
                delivered += self.block_len;
            }
        }

        fn stop(&mut self) {}

        fn stats(&self) -> AudioStats {
            AudioStats::default()
        }
    }

    #[test]
    fn invalid_specs_are_rejected() {
        let zero_rate = ClipSpec {
            sample_rate_hz: 0,
            ..spec(5)
        };
        assert_eq!(
            EpisodeClip::new(zero_rate).unwrap_err(),
            ClipError::ZeroSampleRate
        );
        let zero_period = ClipSpec {
            period_ns: 0,
            ..spec(5)
        };
        assert_eq!(
            EpisodeClip::new(zero_period).unwrap_err(),
            ClipError::ZeroPeriod
        );
        assert_eq!(EpisodeClip::new(spec(0)).unwrap_err(), ClipError::NoSteps);
    }

    #[test]
    fn capacity_covers_the_episode_and_the_margin() {
        let sut = EpisodeClip::new(ClipSpec {
            margin_ns: 100_000_000,
            ..spec(50)
        })
        .unwrap();
        assert_eq!(sut.capacity_samples(), 44_100 + 4_410);
        assert_eq!(sut.window_range(1), (882, 1764));
    }

    #[test]
    fn late_audio_is_windowed_by_capture_time_for_latencies_from_5_to_30_ms() {
        for latency_ms in [5u64, 12, 23, 30] {
            let n_steps = 50;
            // The stream began at an arbitrary time, not aligned with the episode.
            let origin_ns = 3_141_593;
            let t0_ns = 1_000_000_000;
            let mut clock = SimClock::new(t0_ns);
            let mut mic = LateMicrophone::new(origin_ns, latency_ms * 1_000_000, 441);
            // Everything delivered before the episode belongs to the reset phase.
            mic.drain(t0_ns, &mut |_| {}).unwrap();
            let mut sut = EpisodeClip::new(spec(n_steps)).unwrap();
            sut.begin(t0_ns);
            let mut seen_at_step = vec![None; n_steps as usize];
            for k in 0..u64::from(n_steps) + 4 {
                clock.sleep_until_ns(t0_ns + k * PERIOD_NS);
                mic.drain(clock.now_ns(), &mut |b| sut.feed(b)).unwrap();
                if let Some((j, window)) = sut.newest_complete_window() {
                    seen_at_step[j as usize].get_or_insert(k);
                    let first_n = window[0] as u64;
                    let first_capture_ns = capture_ns(origin_ns, first_n) as f64;
                    let command_ns = (t0_ns + u64::from(j) * PERIOD_NS) as f64;
                    assert!(
                        (first_capture_ns - command_ns).abs() <= SAMPLE_NS,
                        "latency {latency_ms} ms: window {j} starts {} ns from its command",
                        first_capture_ns - command_ns
                    );
                    assert_eq!(window.len(), 882);
                    assert!(window.windows(2).all(|p| p[1] == p[0] + 1.0));
                }
            }
            assert!(sut.is_complete(), "latency {latency_ms} ms");
            assert_eq!(sut.flags(), EpisodeFlags::CLEAN);
            assert_eq!(sut.defects().gap_samples + sut.defects().overlap_samples, 0);
            // Window j completes only after its end plus the latency has passed.
            for (j, step) in seen_at_step.iter().enumerate() {
                let step = step.unwrap();
                let window_end_ns = (j as u64 + 1) * PERIOD_NS;
                let arrival_ns = (window_end_ns + latency_ms * 1_000_000) as f64 - SAMPLE_NS;
                assert!((step * PERIOD_NS) as f64 >= arrival_ns);
            }
        }
    }

    #[test]
    fn window_is_unavailable_until_it_has_fully_arrived() {
        let mut sut = EpisodeClip::new(spec(3)).unwrap();
        sut.begin(0);
        sut.feed(TimedBlock {
            t_first_ns: 0,
            samples: &[0.5; 881],
        });
        assert_eq!(sut.window(0), None);
        assert_eq!(sut.newest_complete_window(), None);
        sut.feed(TimedBlock {
            t_first_ns: capture_ns(0, 881),
            samples: &[0.5; 10],
        });
        assert_eq!(sut.window(0).map(<[f32]>::len), Some(882));
        assert_eq!(sut.window(1), None);
        assert_eq!(sut.complete_windows(), 1);
    }

    #[test]
    fn pre_roll_before_the_episode_start_is_ignored() {
        let mut sut = EpisodeClip::new(spec(2)).unwrap();
        let t0_ns = 1_000_000_000;
        sut.begin(t0_ns);
        // 100 samples of pre-roll, then the episode's first samples.
        let mut block = vec![-1.0; 100];
        block.extend(std::iter::repeat_n(0.25, 900));
        sut.feed(TimedBlock {
            t_first_ns: t0_ns - (100.0 * SAMPLE_NS).round() as u64,
            samples: &block,
        });
        let w = sut.window(0).unwrap();
        assert!(w.iter().all(|&s| s == 0.25));
        assert_eq!(sut.flags(), EpisodeFlags::CLEAN);
    }

    #[test]
    fn a_missing_block_is_a_gap_left_zero_and_flagged() {
        let mut sut = EpisodeClip::new(spec(3)).unwrap();
        sut.begin(0);
        sut.feed(TimedBlock {
            t_first_ns: 0,
            samples: &[1.0; 441],
        });
        // Samples 441..882 never arrive.
        sut.feed(TimedBlock {
            t_first_ns: capture_ns(0, 882),
            samples: &[1.0; 882],
        });
        let w = sut.window(0).unwrap();
        assert!(w[..441].iter().all(|&s| s == 1.0));
        assert!(w[441..].iter().all(|&s| s == 0.0));
        assert_eq!(sut.defects().gap_events, 1);
        assert_eq!(sut.defects().gap_samples, 441);
        assert!(sut.flags().contains(EpisodeFlags::AUDIO_GAP));
    }

    #[test]
    fn a_late_first_block_is_a_gap_at_the_start() {
        let mut sut = EpisodeClip::new(spec(3)).unwrap();
        sut.begin(0);
        sut.feed(TimedBlock {
            t_first_ns: capture_ns(0, 100),
            samples: &[1.0; 882],
        });
        assert_eq!(sut.defects().gap_samples, 100);
        assert!(sut.flags().contains(EpisodeFlags::AUDIO_GAP));
    }

    #[test]
    fn a_repeated_block_is_an_overlap_and_the_first_arrival_is_kept() {
        let mut sut = EpisodeClip::new(spec(3)).unwrap();
        sut.begin(0);
        sut.feed(TimedBlock {
            t_first_ns: 0,
            samples: &[1.0; 441],
        });
        sut.feed(TimedBlock {
            t_first_ns: 0,
            samples: &[2.0; 882],
        });
        let w = sut.window(0).unwrap();
        assert!(w[..441].iter().all(|&s| s == 1.0));
        assert!(w[441..].iter().all(|&s| s == 2.0));
        assert_eq!(sut.defects().overlap_events, 1);
        assert_eq!(sut.defects().overlap_samples, 441);
        assert!(sut.flags().contains(EpisodeFlags::AUDIO_GAP));
    }

    #[test]
    fn timestamp_jitter_within_tolerance_keeps_blocks_contiguous() {
        let mut sut = EpisodeClip::new(spec(3)).unwrap();
        sut.begin(0);
        sut.feed(TimedBlock {
            t_first_ns: 0,
            samples: &[1.0; 441],
        });
        // Stamped two samples late, within the tolerance of 2.
        sut.feed(TimedBlock {
            t_first_ns: capture_ns(0, 443),
            samples: &[2.0; 441],
        });
        let w = sut.window(0).unwrap();
        assert!(w[..441].iter().all(|&s| s == 1.0));
        assert!(w[441..].iter().all(|&s| s == 2.0));
        assert_eq!(sut.flags(), EpisodeFlags::CLEAN);
    }

    #[test]
    fn samples_past_the_end_are_counted_not_flagged() {
        let mut sut = EpisodeClip::new(spec(1)).unwrap();
        sut.begin(0);
        sut.feed(TimedBlock {
            t_first_ns: 0,
            samples: &[1.0; 1000],
        });
        assert!(sut.is_complete());
        assert_eq!(sut.defects().beyond_end_samples, 118);
        assert_eq!(sut.episode_samples().len(), 882);
        assert_eq!(sut.flags(), EpisodeFlags::CLEAN);
    }

    #[test]
    fn begin_clears_the_previous_episode() {
        let mut sut = EpisodeClip::new(spec(1)).unwrap();
        sut.begin(0);
        sut.feed(TimedBlock {
            t_first_ns: capture_ns(0, 10),
            samples: &[1.0; 1000],
        });
        sut.begin(1_000_000_000);
        assert_eq!(sut.complete_windows(), 0);
        assert_eq!(sut.defects(), ClipDefects::default());
        assert!(sut.all_samples().iter().all(|&s| s == 0.0));
        assert_eq!(sut.t0_ns(), 1_000_000_000);
    }
}
