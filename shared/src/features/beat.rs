//! soundtap's beat count: which of librosa's onsets are real taps.
//!
//! librosa's `onset_detect` normalises the envelope over the clip, so it reports onsets in any
//! clip, even pure background noise (the golden `noise_only` gives 9), and most clips with a
//! steady noise floor get an edge onset at frame 3 from the zero padding. [`BeatCounter`]
//! keeps an onset only if the sound level really rises there, by the [`BeatRule`]:
//!
//! 1. The clip is cut into consecutive 10 ms windows; each window's RMS level in dBFS is taken
//!    with [`super::window_rms_dbfs`].
//! 2. The clip's noise floor is the 20th percentile of those levels (robust while at least a
//!    fifth of the clip is background).
//! 3. An onset at frame `t` (centred on sample `512 t`) is a beat if the loudest window that
//!    overlaps samples `[512 (t - 2), 512 (t + 2))` is at least [`BeatRule::margin_db`] (6 dB)
//!    above the floor **and** at least [`BeatRule::min_level_dbfs`] (-50 dBFS).
//!
//! The padding-edge onset needs no special case: when the clip starts with a real tap, its
//! level rise is kept like any other, and when it comes from noise it fails step 3.
//!
//! Why these numbers (all ten golden and reference clips, 10 ms windows): spurious onsets rise
//! at most 1.5 dB above the floor (the noise clips, the frame-3 edge onsets); real taps rise at
//! least 10.4 dB (the tap over a -22 dBFS motor hum), mostly 24 to 63 dB. 6 dB (twice the
//! amplitude) sits between the two with margin on both sides. The quietest real tap peaks at
//! -37.9 dBFS (quiet_tap, peak amplitude 0.03) and every background floor lies at or below
//! -56 dBFS except the hum; -50 dBFS keeps 12 dB below the quietest tap and rejects a blip in
//! near-silence that is large only relative to a very low floor.
//!
//! Minimum spacing: two taps count as two only if librosa reports two onsets. Its peak picker
//! skips 2 frames (23 ms) after a detection and frames are 11.6 ms apart, so taps 40 ms or more
//! apart are counted separately; closer ones (30 to 35 ms) may merge, depending on where they
//! fall between frames.

use super::HOP_LENGTH;
use super::rms::window_rms_dbfs;

/// The thresholds of the beat count (see the module documentation for their justification).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BeatRule {
    /// Length of the level windows (s). Default 0.010.
    pub window_s: f64,
    /// Quantile of the window levels taken as the noise floor, in [0, 1]. Default 0.2.
    pub floor_quantile: f64,
    /// Rise above the noise floor a beat needs (dB). Default 6.
    pub margin_db: f64,
    /// Level a beat needs in any case (dBFS). Default -50.
    pub min_level_dbfs: f64,
    /// Frames on each side of the onset frame searched for the attack. Default 2.
    pub search_frames: usize,
}

impl Default for BeatRule {
    fn default() -> Self {
        Self {
            window_s: 0.010,
            floor_quantile: 0.2,
            margin_db: 6.0,
            min_level_dbfs: -50.0,
            search_frames: 2,
        }
    }
}

/// Applies a [`BeatRule`] to a clip's librosa onsets, with preallocated level buffers.
#[derive(Debug, Clone)]
pub struct BeatCounter {
    rule: BeatRule,
    window_len_samples: usize,
    levels_dbfs: Vec<f32>,
    sorted_dbfs: Vec<f32>,
    noise_floor_dbfs: f64,
}

impl BeatCounter {
    /// A counter for clips of up to `max_len_samples` at `sample_rate_hz`.
    pub fn new(sample_rate_hz: u32, max_len_samples: usize, rule: BeatRule) -> Self {
        let window_len_samples =
            ((rule.window_s * f64::from(sample_rate_hz)).round() as usize).max(1);
        let max_windows = max_len_samples.div_ceil(window_len_samples).max(1);
        Self {
            rule,
            window_len_samples,
            levels_dbfs: Vec::with_capacity(max_windows),
            sorted_dbfs: Vec::with_capacity(max_windows),
            noise_floor_dbfs: super::FLOOR_DBFS,
        }
    }

    /// The rule in use.
    pub fn rule(&self) -> &BeatRule {
        &self.rule
    }

    /// Noise floor (dBFS) estimated by the last [`Self::count_into`].
    pub fn noise_floor_dbfs(&self) -> f64 {
        self.noise_floor_dbfs
    }

    /// Writes into `beats` the onset frames of `onset_frames` that are real taps in `samples`.
    /// Allocates nothing when `beats` and the clip fit the sizes given at construction.
    pub fn count_into(&mut self, samples: &[f32], onset_frames: &[usize], beats: &mut Vec<usize>) {
        beats.clear();
        self.measure_levels(samples);
        beats.extend(onset_frames.iter().copied().filter(|&t| {
            let level = self.attack_level_dbfs(t, samples.len());
            level >= self.noise_floor_dbfs + self.rule.margin_db
                && level >= self.rule.min_level_dbfs
        }));
    }

    fn measure_levels(&mut self, samples: &[f32]) {
        self.levels_dbfs.clear();
        if samples.len() < self.window_len_samples {
            self.levels_dbfs.push(window_rms_dbfs(samples));
        } else {
            self.levels_dbfs.extend(
                samples
                    .chunks_exact(self.window_len_samples)
                    .map(window_rms_dbfs),
            );
        }
        self.sorted_dbfs.clear();
        self.sorted_dbfs.extend_from_slice(&self.levels_dbfs);
        let rank = (self.rule.floor_quantile.clamp(0.0, 1.0) * (self.sorted_dbfs.len() - 1) as f64)
            .floor() as usize;
        let (_, floor, _) = self
            .sorted_dbfs
            .select_nth_unstable_by(rank, f32::total_cmp);
        self.noise_floor_dbfs = f64::from(*floor);
    }

    /// Loudest window overlapping the attack region of onset frame `frame`.
    fn attack_level_dbfs(&self, frame: usize, len_samples: usize) -> f64 {
        let start = frame.saturating_sub(self.rule.search_frames) * HOP_LENGTH;
        let end = ((frame + self.rule.search_frames) * HOP_LENGTH).min(len_samples);
        let last = self.levels_dbfs.len() - 1;
        let first_window = (start / self.window_len_samples).min(last);
        let end_window = end
            .div_ceil(self.window_len_samples)
            .clamp(first_window + 1, last + 1);
        self.levels_dbfs[first_window..end_window]
            .iter()
            .copied()
            .fold(f32::NEG_INFINITY, f32::max)
            .into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn counter() -> BeatCounter {
        BeatCounter::new(44_100, 44_100, BeatRule::default())
    }

    /// Deterministic noise in [-amplitude, amplitude] from a linear congruential generator.
    fn noise(len: usize, amplitude: f32) -> Vec<f32> {
        let mut state: u32 = 12_345;
        (0..len)
            .map(|_| {
                state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                (state as f32 / u32::MAX as f32 * 2.0 - 1.0) * amplitude
            })
            .collect()
    }

    #[test]
    fn onset_with_a_loud_attack_is_kept_and_one_in_noise_is_dropped() {
        let mut clip = noise(44_100, 0.001);
        for (n, s) in clip[13_000..13_400].iter_mut().enumerate() {
            *s += 0.5 * (-(n as f32) / 100.0).exp();
        }
        let mut sut = counter();
        let mut beats = Vec::new();
        sut.count_into(&clip, &[3, 26, 60], &mut beats);
        assert_eq!(beats, vec![26]);
        // Uniform noise of amplitude 0.001 has RMS 0.001 / sqrt 3: -64.8 dBFS.
        assert!((sut.noise_floor_dbfs() + 64.8).abs() < 1.0);
    }

    #[test]
    fn loud_rise_below_the_absolute_floor_is_dropped() {
        let mut clip = noise(44_100, 1e-5);
        for s in &mut clip[13_000..13_400] {
            *s += 0.002; // -54 dBFS: 45 dB above the floor but below -50 dBFS
        }
        let mut beats = Vec::new();
        counter().count_into(&clip, &[26], &mut beats);
        assert!(beats.is_empty());
    }

    #[test]
    fn silence_keeps_nothing() {
        let mut beats = vec![7];
        counter().count_into(&[0.0; 44_100], &[3, 40], &mut beats);
        assert!(beats.is_empty());
    }

    #[test]
    fn onset_at_the_clip_end_and_clips_shorter_than_a_window_are_handled() {
        let mut sut = counter();
        let mut beats = Vec::new();
        sut.count_into(&[0.5; 100], &[0], &mut beats);
        // One window only: it is both the floor and the peak, so no rise.
        assert!(beats.is_empty());
        let mut clip = noise(44_100, 0.001);
        clip[44_000..].iter_mut().for_each(|s| *s = 0.5);
        sut.count_into(&clip, &[86], &mut beats);
        assert_eq!(beats, vec![86]);
    }
}
