//! Comparing simulated taps with real recordings: [`analyse`] computes a clip's
//! [`ClipFigures`], [`CalibrationReport`] tabulates simulated against real clips and flags
//! simulated figures outside the real range (widened by [`TOLERANCE`]).
//!
//! | Figure | Definition |
//! |---|---|
//! | Band shares | energy below 200 Hz, 200-1000, 1000-4000 and above 4000 Hz as a share of the whole clip's (DC excluded), dB; from one FFT over the whole clip |
//! | Centroid | power-weighted mean frequency of that spectrum (Hz) |
//! | Fall 20 dB | from the loudest 64-sample RMS frame to the first later frame 20 dB under it (ms) |
//! | Peak | `20·log10(max |x|)` (dBFS) |
//! | Floor | 10th percentile of the RMS of 20 ms windows (dBFS) |

use rustfft::FftPlanner;
use rustfft::num_complex::Complex;
use thiserror::Error;

/// Number of figures per clip.
pub const FIGURES: usize = 8;
/// Names of the figures, in [`ClipFigures::values`] order.
pub const FIGURE_NAMES: [&str; FIGURES] = [
    "<200 Hz share (dB)",
    "200-1k share (dB)",
    "1-4k share (dB)",
    ">4k share (dB)",
    "centroid (Hz)",
    "fall 20 dB (ms)",
    "peak (dBFS)",
    "floor (dBFS)",
];
/// How far outside the real range a simulated figure may lie before it is flagged. Four real
/// clips under-sample the human spread, so each range is widened by about a quarter of its
/// typical width: 1 dB on the three larger band shares, 2 dB on the >4k share (dominated by
/// how hard the tap was), 30 Hz on the centroid, 2 ms on the fall, 1 dB on peak and floor.
pub const TOLERANCE: [f64; FIGURES] = [1.0, 1.0, 1.0, 2.0, 30.0, 2.0, 1.0, 1.0];

const BAND_EDGES_HZ: [f64; 3] = [200.0, 1000.0, 4000.0];
const ENVELOPE_FRAME: usize = 64;
const FLOOR_WINDOW_S: f64 = 0.02;
const FLOOR_PERCENTILE: f64 = 0.1;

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
    /// Sample peak (dBFS).
    pub peak_dbfs: f64,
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
            self.peak_dbfs,
            self.floor_dbfs,
        ]
    }
}

fn db(x: f64) -> f64 {
    10.0 * x.max(1e-30).log10()
}

/// The figures of `samples` recorded at `sample_rate_hz`.
pub fn analyse(samples: &[f32], sample_rate_hz: u32) -> Result<ClipFigures, CalibrationError> {
    let rate = f64::from(sample_rate_hz);
    let window = (FLOOR_WINDOW_S * rate) as usize;
    if samples.len() < 2 * window.max(1) {
        return Err(CalibrationError::TooShort);
    }
    let peak = samples.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    if peak == 0.0 {
        return Err(CalibrationError::Silent);
    }
    let n = samples.len();
    let mut spectrum: Vec<Complex<f64>> = samples
        .iter()
        .map(|&x| Complex::new(f64::from(x), 0.0))
        .collect();
    FftPlanner::new().plan_fft_forward(n).process(&mut spectrum);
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
        .map(|c| db(c.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>() / c.len() as f64))
        .collect();
    floors.sort_by(f64::total_cmp);
    let floor_index = ((floors.len() - 1) as f64 * FLOOR_PERCENTILE).floor() as usize;
    Ok(ClipFigures {
        band_share_db,
        centroid_hz: weighted / total.max(1e-30),
        fall_20db_ms: fall_frames as f64 * ENVELOPE_FRAME as f64 / rate * 1e3,
        peak_dbfs: 20.0 * f64::from(peak).log10(),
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
    fn an_exponential_decay_falls_20_db_in_a_third_of_its_t60() {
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
