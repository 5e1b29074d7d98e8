//! Comparing simulated taps with real recordings: [`analyse`] computes a clip's
//! [`ClipFigures`], [`CalibrationReport`] tabulates simulated against real clips and flags
//! simulated figures outside the real range (widened by [`TOLERANCE`]).
//!
//! | Figure | Definition |
//! |---|---|
//! | Band shares | energy below 200 Hz, 200-1000, 1000-4000 and above 4000 Hz as a share of the whole clip's (DC excluded), dB; from one FFT over the whole clip |
//! | Centroid | power-weighted mean frequency of that spectrum (Hz) |
//! | Fall 20 dB | from the loudest 64-sample RMS frame to the first later frame 20 dB under it (ms) |
//! | Decay T60 | early decay time (ISO 3382's EDT) of the ring above 200 Hz (the clip with its spectrum below 200 Hz zeroed): six times the time the backward-integrated energy of its 50 ms from its loudest sample takes to fall 10 dB, interpolated between samples (ms) |
//! | Peak | `20·log10(max |x|)` (dBFS) |
//! | Level | RMS of the 10 ms from the loudest sample (dBFS) |
//! | Floor | 10th percentile of the RMS of 20 ms windows (dBFS) |
//!
//! Peak and fall 20 dB move in steps (a clipped recording's peak stays at 0 dBFS; the fall
//! counts whole frames), so fitting the simulator ([`super::calibration_fit`]) reads the level
//! and the decay T60, which change smoothly with the recorder gain and the pad's T60s and
//! barely notice a few clipped samples.

use rustfft::FftPlanner;
use rustfft::num_complex::Complex;
use thiserror::Error;

/// Number of figures per clip.
pub const FIGURES: usize = 10;
/// Names of the figures, in [`ClipFigures::values`] order.
pub const FIGURE_NAMES: [&str; FIGURES] = [
    "<200 Hz share (dB)",
    "200-1k share (dB)",
    "1-4k share (dB)",
    ">4k share (dB)",
    "centroid (Hz)",
    "fall 20 dB (ms)",
    "decay T60 (ms)",
    "peak (dBFS)",
    "level (dBFS)",
    "floor (dBFS)",
];
/// Index of the spectral centroid in [`FIGURE_NAMES`].
pub const CENTROID: usize = 4;
/// Index of the decay T60 in [`FIGURE_NAMES`].
pub const DECAY_T60: usize = 6;
/// Index of the level in [`FIGURE_NAMES`].
pub const LEVEL: usize = 8;
/// How far outside the real range a simulated figure may lie before it is flagged. Four real
/// clips under-sample the human spread, so each range is widened by about a quarter of its
/// typical width: 1 dB on the three larger band shares, 2 dB on the >4k share (dominated by
/// how hard the tap was), 30 Hz on the centroid, 2 ms on the fall, 5 ms on the decay T60, 1 dB
/// on peak, level and floor.
pub const TOLERANCE: [f64; FIGURES] = [1.0, 1.0, 1.0, 2.0, 30.0, 2.0, 5.0, 1.0, 1.0, 1.0];

const BAND_EDGES_HZ: [f64; 3] = [200.0, 1000.0, 4000.0];
const ENVELOPE_FRAME: usize = 64;
const FLOOR_WINDOW_S: f64 = 0.02;
const FLOOR_PERCENTILE: f64 = 0.1;
const LEVEL_WINDOW_S: f64 = 0.01;
/// The ring's decay is read over this span: long enough for its first 10 dB at the longest
/// T60s the pad is drawn with.
const DECAY_WINDOW_S: f64 = 0.05;
/// The decay is that of the ring above this (Hz): the pad's plate modes, without the body mode,
/// the room's rumble and the low bump, which would otherwise set it.
const RING_FROM_HZ: f64 = 200.0;
/// The early decay time's drop: the energy left after it is a tenth (10 dB).
const DECAY_ENERGY_LEFT: f64 = 0.1;
/// A T60 is six of the early decay's 10 dB drops.
const DECAY_DROPS_PER_T60: f64 = 6.0;

/// A clip that cannot be analysed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum CalibrationError {
    /// Shorter than two 20 ms windows.
    #[error("clip too short to analyse")]
    TooShort,
    /// All samples are zero.
    #[error("clip is silent")]
    Silent,
}

/// The figures of one clip.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClipFigures {
    /// Energy share of the four bands (dB).
    pub band_share_db: [f64; 4],
    /// Spectral centroid (Hz).
    pub centroid_hz: f64,
    /// Time for the envelope to fall 20 dB after the peak (ms).
    pub fall_20db_ms: f64,
    /// Early decay time from the loudest sample, as a T60 (ms).
    pub decay_t60_ms: f64,
    /// Sample peak (dBFS).
    pub peak_dbfs: f64,
    /// RMS of the 10 ms from the loudest sample (dBFS).
    pub level_dbfs: f64,
    /// Noise floor (dBFS).
    pub floor_dbfs: f64,
}

impl ClipFigures {
    /// The figures in [`FIGURE_NAMES`] order.
    pub fn values(&self) -> [f64; FIGURES] {
        let [a, b, c, d] = self.band_share_db;
        [
            a,
            b,
            c,
            d,
            self.centroid_hz,
            self.fall_20db_ms,
            self.decay_t60_ms,
            self.peak_dbfs,
            self.level_dbfs,
            self.floor_dbfs,
        ]
    }
}

fn db(x: f64) -> f64 {
    10.0 * x.max(1e-30).log10()
}

fn mean_square(samples: &[f32]) -> f64 {
    samples.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>() / samples.len().max(1) as f64
}

/// The clip whose spectrum is `spectrum` with every bin under `from_bin` (and its mirror) zeroed.
fn above(spectrum: &[Complex<f64>], from_bin: f64, planner: &mut FftPlanner<f64>) -> Vec<f32> {
    let n = spectrum.len();
    let mut filtered: Vec<Complex<f64>> = spectrum
        .iter()
        .enumerate()
        .map(|(k, c)| {
            let bin = k.min(n - k) as f64;
            if bin < from_bin {
                Complex::new(0.0, 0.0)
            } else {
                *c
            }
        })
        .collect();
    planner.plan_fft_inverse(n).process(&mut filtered);
    filtered.iter().map(|c| (c.re / n as f64) as f32).collect()
}

/// Time for the backward-integrated energy of the `span_s` of `samples` from their loudest
/// sample (Schroeder's curve) to fall 10 dB from its start (s), interpolated within the sample
/// where it crosses; continuous in the samples.
fn early_decay_s(samples: &[f32], span_s: f64, rate_hz: f64) -> f64 {
    let start = samples
        .iter()
        .enumerate()
        .fold((0, 0.0f32), |(bi, bv), (i, v)| {
            if v.abs() > bv { (i, v.abs()) } else { (bi, bv) }
        })
        .0;
    let end = (start + (span_s * rate_hz) as usize).min(samples.len());
    let samples = samples.get(start..end).unwrap_or_default();
    let total: f64 = samples.iter().map(|v| f64::from(*v).powi(2)).sum();
    let spent = total * (1.0 - DECAY_ENERGY_LEFT);
    let mut before = 0.0;
    for (i, v) in samples.iter().enumerate() {
        let energy = f64::from(*v).powi(2);
        if before + energy >= spent && energy > 0.0 {
            return (i as f64 + (spent - before) / energy) / rate_hz;
        }
        before += energy;
    }
    samples.len() as f64 / rate_hz
}

/// The figures of `samples` recorded at `sample_rate_hz`.
pub fn analyse(samples: &[f32], sample_rate_hz: u32) -> Result<ClipFigures, CalibrationError> {
    let rate = f64::from(sample_rate_hz);
    let window = (FLOOR_WINDOW_S * rate) as usize;
    if samples.len() < 2 * window.max(1) {
        return Err(CalibrationError::TooShort);
    }
    let (peak_index, peak) = samples
        .iter()
        .enumerate()
        .fold((0, 0.0f32), |(bi, bv), (i, v)| {
            if v.abs() > bv { (i, v.abs()) } else { (bi, bv) }
        });
    if peak == 0.0 {
        return Err(CalibrationError::Silent);
    }
    let n = samples.len();
    let mut spectrum: Vec<Complex<f64>> = samples
        .iter()
        .map(|&x| Complex::new(f64::from(x), 0.0))
        .collect();
    let mut planner = FftPlanner::new();
    planner.plan_fft_forward(n).process(&mut spectrum);
    let ring = above(&spectrum, RING_FROM_HZ * n as f64 / rate, &mut planner);
    let mut bands = [0.0f64; 4];
    let (mut total, mut weighted) = (0.0, 0.0);
    for (k, c) in spectrum.iter().enumerate().take(n / 2 + 1).skip(1) {
        let f = k as f64 * rate / n as f64;
        let p = c.norm_sqr();
        let band = BAND_EDGES_HZ.iter().filter(|&&e| f >= e).count();
        if let Some(b) = bands.get_mut(band) {
            *b += p;
        }
        total += p;
        weighted += p * f;
    }
    let band_share_db = bands.map(|b| db(b / total.max(1e-30)));
    let frames: Vec<f64> = samples
        .chunks(ENVELOPE_FRAME)
        .map(|c| c.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>() / c.len() as f64)
        .collect();
    let (peak_frame, peak_energy) = frames.iter().enumerate().fold(
        (0, 0.0),
        |(bi, be), (i, &e)| if e > be { (i, e) } else { (bi, be) },
    );
    let fall_frames = frames
        .iter()
        .skip(peak_frame)
        .position(|&e| e <= peak_energy * 0.01)
        .unwrap_or(frames.len() - peak_frame);
    let mut floors: Vec<f64> = samples
        .chunks_exact(window)
        .map(|c| db(mean_square(c)))
        .collect();
    let after = |span_s: f64| {
        let end = (peak_index + (span_s * rate) as usize).min(n);
        samples.get(peak_index..end).unwrap_or_default()
    };
    floors.sort_by(f64::total_cmp);
    let floor_index = ((floors.len() - 1) as f64 * FLOOR_PERCENTILE).floor() as usize;
    Ok(ClipFigures {
        band_share_db,
        centroid_hz: weighted / total.max(1e-30),
        fall_20db_ms: fall_frames as f64 * ENVELOPE_FRAME as f64 / rate * 1e3,
        decay_t60_ms: DECAY_DROPS_PER_T60 * early_decay_s(&ring, DECAY_WINDOW_S, rate) * 1e3,
        peak_dbfs: 20.0 * f64::from(peak).log10(),
        level_dbfs: db(mean_square(after(LEVEL_WINDOW_S))),
        floor_dbfs: floors
            .get(floor_index)
            .copied()
            .unwrap_or(f64::NEG_INFINITY),
    })
}

/// Simulated and real clips' figures, side by side.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CalibrationReport {
    /// Simulated clips: label and figures.
    pub sim: Vec<(String, ClipFigures)>,
    /// Real clips: label and figures.
    pub real: Vec<(String, ClipFigures)>,
}

/// A simulated figure outside the real range.
#[derive(Debug, Clone, PartialEq)]
pub struct Deviation {
    /// The simulated clip's label.
    pub clip: String,
    /// Index into [`FIGURE_NAMES`].
    pub figure: usize,
    /// The simulated value.
    pub value: f64,
    /// The real range (min, max), before tolerance.
    pub range: (f64, f64),
}

impl CalibrationReport {
    /// The real clips' (min, max) per figure; `None` without real clips.
    pub fn real_range(&self) -> Option<[(f64, f64); FIGURES]> {
        let (_, first) = self.real.first()?;
        let mut range = first.values().map(|v| (v, v));
        for (_, f) in &self.real {
            for ((lo, hi), v) in range.iter_mut().zip(f.values()) {
                *lo = lo.min(v);
                *hi = hi.max(v);
            }
        }
        Some(range)
    }

    /// Simulated figures outside the real range widened by `tolerance`.
    pub fn deviations(&self, tolerance: &[f64; FIGURES]) -> Vec<Deviation> {
        let Some(range) = self.real_range() else {
            return Vec::new();
        };
        let mut out = Vec::new();
        for (clip, figures) in &self.sim {
            for (figure, ((v, (lo, hi)), tol)) in figures
                .values()
                .into_iter()
                .zip(range)
                .zip(tolerance)
                .enumerate()
            {
                if v < lo - tol || v > hi + tol || !v.is_finite() {
                    out.push(Deviation {
                        clip: clip.clone(),
                        figure,
                        value: v,
                        range: (lo, hi),
                    });
                }
            }
        }
        out
    }

    /// A text table: one row per figure, one column per clip, then the real range; simulated
    /// values outside the range widened by `tolerance` carry a `*`.
    pub fn render(&self, tolerance: &[f64; FIGURES]) -> String {
        let flagged = self.deviations(tolerance);
        let mut header = format!("{:<20}", "figure");
        for (label, _) in self.sim.iter().chain(&self.real) {
            header.push_str(&format!(" {label:>16}"));
        }
        header.push_str(&format!(" {:>18}", "real min..max"));
        let mut lines = vec![header];
        let range = self.real_range();
        for (i, name) in FIGURE_NAMES.iter().enumerate() {
            let mut line = format!("{name:<20}");
            for (label, f) in &self.sim {
                let v = f.values().get(i).copied().unwrap_or(f64::NAN);
                let mark = if flagged.iter().any(|d| &d.clip == label && d.figure == i) {
                    "*"
                } else {
                    " "
                };
                line.push_str(&format!(" {:>15.1}{mark}", v));
            }
            for (_, f) in &self.real {
                line.push_str(&format!(
                    " {:>16.1}",
                    f.values().get(i).copied().unwrap_or(f64::NAN)
                ));
            }
            if let Some((lo, hi)) = range.and_then(|r| r.get(i).copied()) {
                line.push_str(&format!(" {:>8.1}..{:<8.1}", lo, hi));
            }
            lines.push(line);
        }
        lines.join("\n")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tone(freq_hz: f64, amp: f64) -> Vec<f32> {
        (0..44_100)
            .map(|n| (amp * (std::f64::consts::TAU * freq_hz * n as f64 / 44_100.0).sin()) as f32)
            .collect()
    }

    #[test]
    fn a_tone_puts_its_energy_in_its_band_and_centroid() {
        let sut = analyse(&tone(500.0, 0.5), 44_100).unwrap();
        assert!(sut.band_share_db[1] > -0.1);
        assert!(sut.band_share_db[0] < -40.0);
        assert!((sut.centroid_hz - 500.0).abs() < 5.0);
        assert!((sut.peak_dbfs + 6.02).abs() < 0.1);
        assert!((sut.floor_dbfs + 9.03).abs() < 0.2, "{}", sut.floor_dbfs);
    }

    #[test]
    fn an_exponential_decay_falls_20_db_in_a_third_of_its_t60_and_shows_its_t60() {
        let t60 = 0.06;
        let x: Vec<f32> = (0..44_100)
            .map(|n| {
                let t = n as f64 / 44_100.0;
                let env = if t < 0.1 {
                    0.0
                } else {
                    (-6.91 * (t - 0.1) / t60).exp()
                };
                (env * (std::f64::consts::TAU * 700.0 * t).sin()) as f32
            })
            .collect();
        let sut = analyse(&x, 44_100).unwrap();
        assert!(
            (sut.fall_20db_ms - 20.0).abs() < 3.0,
            "{}",
            sut.fall_20db_ms
        );
        assert!(
            (sut.decay_t60_ms - 60.0).abs() < 3.0,
            "{}",
            sut.decay_t60_ms
        );
    }

    #[test]
    fn short_and_silent_clips_are_rejected() {
        assert_eq!(
            analyse(&[0.1; 100], 44_100),
            Err(CalibrationError::TooShort)
        );
        assert_eq!(
            analyse(&[0.0; 44_100], 44_100),
            Err(CalibrationError::Silent)
        );
    }

    #[test]
    fn figures_outside_the_real_range_are_flagged_and_marked() {
        let a = analyse(&tone(500.0, 0.5), 44_100).unwrap();
        let b = analyse(&tone(700.0, 0.25), 44_100).unwrap();
        let sim = analyse(&tone(3000.0, 0.5), 44_100).unwrap();
        let sut = CalibrationReport {
            sim: vec![("sim".into(), sim)],
            real: vec![("a".into(), a), ("b".into(), b)],
        };
        let flagged = sut.deviations(&TOLERANCE);
        assert!(flagged.iter().any(|d| d.figure == 4));
        assert!(!flagged.iter().any(|d| d.figure == 6));
        assert!(sut.render(&TOLERANCE).contains('*'));
    }
}
