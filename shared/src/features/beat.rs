//! soundtap's beat count: which of librosa's onsets are real taps.
//!
//! librosa's `onset_detect` normalises the envelope over the clip, so it reports onsets in any
//! clip, even pure background noise (the golden `noise_only` gives 9), and most clips with a
//! steady noise floor get an edge onset at frame 3 from the zero padding. In a recording of the
//! rig it also reports the rig's own sounds: the motor speeding up on the approach, the finger
//! lifting off and the return starting (a reversal click, then the motor at full speed), the
//! stop click at rest, the pad's low lift-off bump, and onsets in a tap's decaying ring.
//! [`BeatCounter`] keeps an onset only if it is a loud attack that stands out, by the
//! [`BeatRule`]:
//!
//! 1. The clip is cut into consecutive 10 ms windows; each window's RMS level in dBFS is taken
//!    with [`super::window_rms_dbfs`].
//! 2. The clip's noise floor is the 20th percentile of those levels (robust while at least a
//!    fifth of the clip is background).
//! 3. The attack of an onset at frame `t` (centred on sample `512 t`) is the loudest window that
//!    overlaps samples `[512 (t - 2), 512 (t + 2))`; its level is the attack level `L`. The
//!    level before the attack `P` is the louder of the two windows before the one preceding
//!    the attack window: that one is skipped, since the attack may have begun in it. Where the
//!    clip has no window there (an attack in its first 20 ms), the noise floor stands in.
//! 4. The onset is a candidate if `L` is at least [`BeatRule::margin_db`] (6 dB) above the
//!    floor, at least [`BeatRule::min_level_dbfs`] (-50 dBFS) **and** rises at least
//!    [`BeatRule::rise_db`] (6 dB) over `P`. Let `T` be the loudest candidate's `L`.
//! 5. A candidate is a beat if it rises over `P` by at least 6 dB more than it falls short of
//!    `T`: `L - P >= 6 + (T - L)`. The loudest candidate needs the plain 6 dB; one 5 dB
//!    quieter needs 11.
//! 6. An attack is counted once: a beat whose attack window is the previous beat's, or the
//!    window right after it, is the same tap reported twice by librosa (it does so for loud
//!    taps, 35 ms apart) and is dropped.
//!
//! The padding-edge onset needs no special case: when the clip starts with a real tap, its
//! level rise is kept like any other, and when it comes from noise it fails step 4.
//!
//! Why these numbers (10 ms windows; the ten golden and reference clips, and the scripted
//! single and double taps of `rt-controller`'s simulator, 20 seeds at 3, 5, 7 and 8 rad/s in
//! the randomised and the nominal world, leaving out the clips with an external sound such as
//! a phone buzz):
//!
//! - Floor and absolute level (step 4): spurious onsets in noise rise at most 1.5 dB above the
//!   floor (the noise clips, the frame-3 edge onsets); real taps rise at least 10.4 dB (the tap
//!   over a -22 dBFS motor hum), mostly 24 to 63 dB. 6 dB (twice the amplitude) sits between
//!   the two with margin on both sides. The quietest golden tap peaks at -37.9 dBFS
//!   (quiet_tap, peak amplitude 0.03) and every background floor lies at or below -56 dBFS
//!   except the hum; -50 dBFS keeps 12 dB below the quietest tap and rejects a blip in
//!   near-silence that is large only relative to a very low floor.
//! - Rise (step 4): real taps rise at least 8.6 dB over `P` (hum_tap again; the human taps at
//!   least 18.4, the simulated ones at least 14.6). Onsets in a ring's decay, and most of the
//!   rig's sounds (the approach, the lift-off in the ring's tail), do not rise: 340 of the 396
//!   non-tap onsets of the randomised clips that pass the floor tests rise less than 6 dB.
//! - Standing out (step 5): the rest are real attacks, rising up to 17.7 dB (the reversal
//!   click and motor of the return) or 19.4 dB (a late bump, in the nominal world), more than
//!   hum_tap's tap, so no rise threshold alone can tell them apart. They are quiet, though: at least
//!   10.2 dB under the clip's loudest beat (18.2 dB in the nominal world), while a tap falls
//!   short of the loudest one by at most 5.8 dB in the human doubles and 7.1 dB in the
//!   simulated ones (a second stroke started before the finger was back at rest meets the pad
//!   slower). Two taps rise from the same background, so the quieter one rises about as much
//!   less as it is quieter: rise minus shortfall is at least 8.6 dB for every tap (hum_tap;
//!   9.6 simulated) and at most 1.6 dB for every other attack. The same 6 dB sits between.
//! - Over 200 seeds (1600 randomised clips) the rule miscounts 7 clips without an external
//!   sound: 2 where the finger misses a far pad and a motor sound, the only one in the clip,
//!   counts as a beat; 1 where a room-rumble swell at the clip's start is nearly as loud as a
//!   very soft tap (-43.5 against -41.3 dBFS); and 4 in three very quiet rooms (floors -61 to
//!   -65 dBFS) where the return or a late bump rises 18 to 31 dB over the silence before it.
//!   Telling those from taps takes their spectrum, which this count does not look at. (Of the
//!   264 clips with an external sound, 78 count it, or lose a tap under it.)
//!
//! Minimum spacing: two taps count as two only if librosa reports two onsets. Its peak picker
//! skips 2 frames (23 ms) after a detection and frames are 11.6 ms apart, so taps 40 ms or more
//! apart are counted separately; closer ones (30 to 35 ms) may merge, depending on where they
//! fall between frames, and attacks in adjacent windows (step 6) always do.

use super::HOP_LENGTH;
use super::rms::window_rms_dbfs;

/// Windows between the attack window and the level before it, skipped because the attack may
/// have begun in them.
const SKIPPED_WINDOWS: usize = 1;
/// Windows whose louder one is the level before the attack.
const BEFORE_WINDOWS: usize = 2;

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
    /// Rise over the level just before the attack that the clip's loudest beat needs (dB); a
    /// beat that falls short of the loudest one by `d` dB needs `rise_db + d`. Default 6.
    pub rise_db: f64,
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
            rise_db: 6.0,
            search_frames: 2,
        }
    }
}

/// The attack found for one onset.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Attack {
    /// Index of the loudest window of the search region.
    window: usize,
    /// Its level (dBFS).
    level_dbfs: f64,
    /// Its rise over the level before the attack (dB).
    rise_db: f64,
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

    /// Writes into `beats` the onset frames of `onset_frames` (ascending) that are real taps in
    /// `samples`. Allocates nothing when `beats` and the clip fit the sizes given at
    /// construction.
    pub fn count_into(&mut self, samples: &[f32], onset_frames: &[usize], beats: &mut Vec<usize>) {
        beats.clear();
        self.measure_levels(samples);
        let len = samples.len();
        let loudest_dbfs = onset_frames
            .iter()
            .map(|&t| self.attack(t, len))
            .filter(|a| self.is_candidate(a))
            .fold(f64::NEG_INFINITY, |m, a| m.max(a.level_dbfs));
        let mut last_window: Option<usize> = None;
        for &t in onset_frames {
            let attack = self.attack(t, len);
            let shortfall_db = loudest_dbfs - attack.level_dbfs;
            let same_attack = last_window.is_some_and(|w| attack.window <= w + 1);
            if self.is_candidate(&attack)
                && attack.rise_db >= self.rule.rise_db + shortfall_db
                && !same_attack
            {
                beats.push(t);
                last_window = Some(attack.window);
            }
        }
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

    /// Step 4: loud enough and rising.
    fn is_candidate(&self, attack: &Attack) -> bool {
        attack.level_dbfs >= self.noise_floor_dbfs + self.rule.margin_db
            && attack.level_dbfs >= self.rule.min_level_dbfs
            && attack.rise_db >= self.rule.rise_db
    }

    /// The loudest window overlapping the attack region of onset frame `frame` (the first of
    /// equals), and its rise over the level before it.
    fn attack(&self, frame: usize, len_samples: usize) -> Attack {
        let start = frame.saturating_sub(self.rule.search_frames) * HOP_LENGTH;
        let end = ((frame + self.rule.search_frames) * HOP_LENGTH).min(len_samples);
        let last = self.levels_dbfs.len() - 1;
        let first_window = (start / self.window_len_samples).min(last);
        let end_window = end
            .div_ceil(self.window_len_samples)
            .clamp(first_window + 1, last + 1);
        let (window, level) = self.levels_dbfs[first_window..end_window]
            .iter()
            .enumerate()
            .fold((0, f32::NEG_INFINITY), |(best, max), (i, &level)| {
                if level > max { (i, level) } else { (best, max) }
            });
        let window = first_window + window;
        let level_dbfs = f64::from(level);
        Attack {
            window,
            level_dbfs,
            rise_db: level_dbfs - self.level_before_dbfs(window),
        }
    }

    /// The louder of the [`BEFORE_WINDOWS`] windows that end [`SKIPPED_WINDOWS`] before
    /// `window`, or the noise floor where the clip has none.
    fn level_before_dbfs(&self, window: usize) -> f64 {
        let end = window.saturating_sub(SKIPPED_WINDOWS);
        let start = end.saturating_sub(BEFORE_WINDOWS);
        self.levels_dbfs[start..end]
            .iter()
            .copied()
            .reduce(f32::max)
            .map_or(self.noise_floor_dbfs, f64::from)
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

    /// Adds to `clip` a decaying 400 Hz burst of peak `amplitude` and decay time `decay_s`,
    /// starting at sample `start`.
    fn add_tap(clip: &mut [f32], start: usize, amplitude: f32, decay_s: f32) {
        for (n, s) in clip[start..].iter_mut().enumerate() {
            let t = n as f32 / 44_100.0;
            *s += amplitude * (-t / decay_s).exp() * (std::f32::consts::TAU * 400.0 * t).sin();
        }
    }

    #[test]
    fn onsets_in_a_decaying_ring_are_not_beats() {
        let mut clip = noise(44_100, 0.001);
        add_tap(&mut clip, 13_000, 0.5, 0.06);
        let mut beats = Vec::new();
        // Frame 25 holds the attack; 29, 33 and 40 lie 50 to 190 ms into the ring, whose
        // windows are far above the floor but falling.
        counter().count_into(&clip, &[25, 29, 33, 40], &mut beats);
        assert_eq!(beats, vec![25]);
    }

    #[test]
    fn an_attack_far_under_the_loudest_beat_must_rise_further() {
        let mut clip = noise(44_100, 0.001);
        add_tap(&mut clip, 13_000, 0.5, 0.01);
        // A click 20 ms long at -40 dBFS: it rises 25 dB over the floor, but lies 26 dB under
        // the tap, so it would need 32 dB.
        clip[26_000..26_882].iter_mut().for_each(|s| *s += 0.01);
        // A second tap 5.5 dB softer rises 45 dB: a beat.
        add_tap(&mut clip, 35_000, 0.25, 0.01);
        let mut sut = counter();
        let mut beats = Vec::new();
        sut.count_into(&clip, &[25, 51, 68], &mut beats);
        assert_eq!(beats, vec![25, 68]);
        // Alone, the click is the loudest attack and counts.
        let mut click = noise(44_100, 0.001);
        click[26_000..26_882].iter_mut().for_each(|s| *s += 0.01);
        sut.count_into(&click, &[51], &mut beats);
        assert_eq!(beats, vec![51]);
    }

    #[test]
    fn one_attack_reported_by_two_onsets_counts_once() {
        let mut clip = noise(44_100, 0.001);
        // The tap starts 30 samples before the end of window 29.
        add_tap(&mut clip, 13_200, 0.5, 0.03);
        let mut sut = counter();
        let mut beats = Vec::new();
        // Frame 23 searches up to window 29, where the attack begins; frame 26 finds the
        // loudest window right after it, 30.
        sut.count_into(&clip, &[23, 26], &mut beats);
        assert_eq!(beats, vec![23]);
        // Frames 24 and 27 both find window 30.
        sut.count_into(&clip, &[24, 27], &mut beats);
        assert_eq!(beats, vec![24]);
    }

    #[test]
    fn an_attack_in_the_first_windows_rises_over_the_noise_floor() {
        let mut clip = noise(44_100, 0.001);
        add_tap(&mut clip, 200, 0.5, 0.01);
        let mut beats = Vec::new();
        counter().count_into(&clip, &[0], &mut beats);
        assert_eq!(beats, vec![0]);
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
