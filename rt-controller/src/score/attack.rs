//! What each stroke of a tap sounded like: [`StrokeSound`], measured by [`measure_stroke`]
//! (and [`measure_strokes`]) around the beats the feature analysis found.
//!
//! The beats' librosa onset times come in frames of 512 samples (11.6 ms at 44.1 kHz), too
//! coarse to steer a stroke by. Around each beat the attack is timed to the sample instead:
//! the first sample in `[beat - 30 ms, beat + 40 ms]` whose magnitude reaches half of the
//! window's peak. The stroke's level is the peak in the 50 ms from its attack (dBFS).

use shared::features::amplitude_dbfs;

/// How far before a beat's onset time the attack is searched (s).
const SEARCH_BEFORE_S: f64 = 0.030;
/// How far after a beat's onset time the attack is searched (s).
const SEARCH_AFTER_S: f64 = 0.040;
/// Share of the window's peak magnitude that marks the attack.
const ATTACK_FRACTION: f32 = 0.5;
/// Span after the attack whose peak is the stroke's level (s).
const PEAK_SPAN_S: f64 = 0.050;

/// The sound of one stroke.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StrokeSound {
    /// The beat's librosa onset time (s from the clip's start).
    pub beat_s: f64,
    /// Attack time, to the sample (s from the clip's start).
    pub attack_s: f64,
    /// Peak level in the 50 ms from the attack (dBFS).
    pub peak_dbfs: f64,
}

/// Measures the stroke behind each of `beat_times_s` in `samples` (mono, `sample_rate_hz`).
pub fn measure_strokes(
    samples: &[f32],
    sample_rate_hz: u32,
    beat_times_s: &[f64],
) -> Vec<StrokeSound> {
    beat_times_s
        .iter()
        .map(|&beat_s| measure_stroke(samples, sample_rate_hz, beat_s))
        .collect()
}

/// Measures the stroke behind the beat at `beat_s` in `samples` (mono, `sample_rate_hz`);
/// allocates nothing.
pub fn measure_stroke(samples: &[f32], sample_rate_hz: u32, beat_s: f64) -> StrokeSound {
    let rate = f64::from(sample_rate_hz);
    let index = |t_s: f64| ((t_s * rate).max(0.0) as usize).min(samples.len());
    let lo = index(beat_s - SEARCH_BEFORE_S);
    let window = samples
        .get(lo..index(beat_s + SEARCH_AFTER_S))
        .unwrap_or_default();
    let threshold = ATTACK_FRACTION * peak_magnitude(window);
    let attack = lo
        + window
            .iter()
            .position(|x| x.abs() >= threshold)
            .unwrap_or(0);
    let after = samples
        .get(attack..index(attack as f64 / rate + PEAK_SPAN_S))
        .unwrap_or_default();
    StrokeSound {
        beat_s,
        attack_s: attack as f64 / rate,
        peak_dbfs: amplitude_dbfs(f64::from(peak_magnitude(after))),
    }
}

/// Largest magnitude in `samples` (0 for none).
fn peak_magnitude(samples: &[f32]) -> f32 {
    samples.iter().fold(0.0, |peak, x| peak.max(x.abs()))
}

#[cfg(test)]
mod tests {
    use super::*;

    const RATE: u32 = 44_100;

    /// A clip of silence with a decaying burst of `amplitude` starting at sample `at`.
    fn burst(len: usize, at: usize, amplitude: f32) -> Vec<f32> {
        let mut clip = vec![0.0f32; len];
        for (i, x) in clip.iter_mut().skip(at).take(2000).enumerate() {
            let envelope = amplitude * (-(i as f32) / 300.0).exp();
            *x = envelope * if i % 2 == 0 { 1.0 } else { -1.0 };
        }
        clip
    }

    #[test]
    fn the_attack_is_timed_to_the_sample_and_the_peak_measured() {
        let clip = burst(44_100, 11_111, 0.5);
        let got = measure_strokes(&clip, RATE, &[11_111.0 / 44_100.0 + 0.008]);
        assert_eq!(got.len(), 1);
        assert!(
            (got[0].attack_s * 44_100.0 - 11_111.0).abs() < 0.5,
            "{got:?}"
        );
        assert!((got[0].peak_dbfs - amplitude_dbfs(0.5)).abs() < 1e-9);
    }

    #[test]
    fn each_beat_gets_its_own_stroke() {
        let mut clip = burst(44_100, 8_000, 0.25);
        for (x, y) in clip.iter_mut().zip(burst(44_100, 24_000, 0.5)) {
            *x += y;
        }
        let beats = [8_000.0 / 44_100.0, 24_000.0 / 44_100.0];
        let got = measure_strokes(&clip, RATE, &beats);
        let attacks: Vec<i64> = got
            .iter()
            .map(|s| (s.attack_s * 44_100.0).round() as i64)
            .collect();
        assert_eq!(attacks, vec![8_000, 24_000]);
        assert!(got[1].peak_dbfs - got[0].peak_dbfs > 5.9);
    }

    #[test]
    fn a_beat_at_the_clip_edge_stays_inside_the_clip() {
        let clip = burst(1_000, 0, 0.1);
        let got = measure_strokes(&clip, RATE, &[0.0, 0.5]);
        assert_eq!(got.len(), 2);
        assert_eq!(got[0].attack_s, 0.0);
        assert_eq!(got[1].peak_dbfs, amplitude_dbfs(0.0));
    }
}
