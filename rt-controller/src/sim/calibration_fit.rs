//! Fitting the simulator to a lab's recordings: [`fit`] finds the [`FitParams`] under which the
//! scripted single and double taps' figures ([`analyse`]) come closest, by least squares, to
//! those of the [`Recording`]s of the same kind; [`score`] gives any parameters' residuals on
//! other recordings (the held-out check); [`settings_toml`] writes a fit as a settings file for
//! `train --config`.
//!
//! | Parameter | Settings key | Identified by |
//! |---|---|---|
//! | Recorder gain of the recordings over the rig's nominal gain (dB) | `sim.reference_gain_db` | level |
//! | Common factor on the pad modes' T60s | `sim.pad.t60_scale.nominal` | decay T60 |
//! | Common factor on the pad modes' frequencies | `sim.pad.freq_scale.nominal` | centroid |
//!
//! A residual is (simulated − recorded) in the figure's unit; the search minimises the sum of
//! squares of the residuals divided by the figure's [`TOLERANCE`], so 1 is the documented
//! tolerance. Each parameter is searched within the span the base settings randomise it over
//! ([`search_box`]; for the default preset sim-spec §5's ranges, where a real rig is expected),
//! and a fitted value at a span's end says the recordings ask for more than the simulator's
//! documented range. The simulated taps are compared in the [`lab_world`]: the settings' nominal rig,
//! fault- and event-free, recorded at the recordings' gain. The seed is fixed, so the
//! objective is deterministic. The search is [`super::coordinate_search::minimise`] (a grid
//! scan and golden-section search per parameter, in turn) over the gain (dB) and the
//! logarithms of the two scales: each parameter acts mostly on its own figure, and the
//! simulated figures move in small steps that finite differences trip on.
//!
//! The gain goes into `sim.reference_gain_db`: the simulated rig keeps its nominal recorder
//! gain and hears the recordings that much quieter, which for the finger is the same as
//! recording it that much hotter, and stays right on a drawn rig.
//!
//! Every other parameter keeps the default preset's value: the band shares depend at once on
//! the contact pulse, the attack noise and fifteen mode levels, which two clips cannot tell
//! apart (the levels were tuned on human taps already); the peak is clipped at 0 dBFS in hot
//! recordings and the fall 20 dB moves in whole frames, so neither can steer a search; the
//! floor is set in dBFS after the recorder gain (`sim.ambience.floor_dbfs`, measured on the
//! human references), so it says nothing of the gain; the room's tail lies 16 dB under the
//! direct sound and its decay past the decay T60's first 10 dB, so the figures cannot tell it
//! from the pad's; the finger's dynamics and latencies leave no figure of a recording.
//!
//! Precision: on recordings simulated at known values the fit recovers the gain within 0.75 dB,
//! the frequency scale within 3 % and the T60 scale within 20 % (the level rises with the T60s
//! too, and below a scale of about 1 the finger resting on the pad, not the free T60s, sets the
//! decay).

use serde::Serialize;
use shared::config::sim::{SimSettings, Span};
use shared::features::{ClipAnalyzer, FeatureError};
use thiserror::Error;

use super::calibration::{
    CENTROID, CalibrationError, ClipFigures, DECAY_T60, FIGURE_NAMES, FIGURES, LEVEL, TOLERANCE,
    analyse,
};
use super::coordinate_search::{Problem, minimise};
use super::episode::{EpisodeError, record_scripted};
use super::timebase::SAMPLE_RATE_HZ;
use crate::script::TapKind;

/// The figures the fit reads, in [`FitParams`] order (indices into [`FIGURE_NAMES`]).
pub const FITTED_FIGURES: [usize; 3] = [LEVEL, DECAY_T60, CENTROID];
/// Most simulations of a single and a double tap one fit may run (each takes some 20 ms).
pub const MAX_EVALUATIONS: usize = 250;
/// Precision wanted: gain (dB), ln T60 scale, ln frequency scale.
const PRECISION: [f64; 3] = [0.05, 0.005, 0.002];

/// The range each parameter is searched in, in [`FitParams`] order: the recorder gain within
/// `base`'s microphone gain span (relative to its nominal), the scales within their spans.
pub fn search_box(base: &SimSettings) -> [(f64, f64); 3] {
    let gain = base.mic.gain_db;
    [
        (gain.min - gain.nominal, gain.max - gain.nominal),
        (base.pad.t60_scale.min, base.pad.t60_scale.max),
        (base.pad.freq_scale.min, base.pad.freq_scale.max),
    ]
}

/// A failure to fit or score.
#[derive(Debug, Error, PartialEq)]
pub enum FitError {
    /// A clip could not be analysed.
    #[error("{label}: {source}")]
    Analysis {
        /// The clip.
        label: String,
        /// Why.
        source: CalibrationError,
    },
    /// A recording's beats could not be counted.
    #[error("{label}: counting its taps: {source}")]
    Features {
        /// The recording.
        label: String,
        /// Why.
        source: FeatureError,
    },
    /// A recording is neither a single nor a double tap, so no scripted tap matches it.
    #[error("{label}: {beats} taps; only single and double taps can be compared")]
    Kind {
        /// The recording.
        label: String,
        /// Its beat count.
        beats: usize,
    },
    /// There is nothing to fit to.
    #[error("no recordings to fit to")]
    NoRecordings,
    /// A simulated tap failed.
    #[error("simulating the taps: {0}")]
    Sim(#[from] EpisodeError),
    /// The fit could not be written as TOML.
    #[error("writing the settings: {0}")]
    Toml(String),
}

/// The fitted parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitParams {
    /// Recorder gain of the recordings over the rig's nominal gain (dB).
    pub gain_db: f64,
    /// Factor on every pad mode's T60.
    pub t60_scale: f64,
    /// Factor on every pad mode's frequency.
    pub freq_scale: f64,
}

impl FitParams {
    /// The values `settings` hold.
    pub fn of(settings: &SimSettings) -> Self {
        Self {
            gain_db: settings.reference_gain_db,
            t60_scale: settings.pad.t60_scale.nominal,
            freq_scale: settings.pad.freq_scale.nominal,
        }
    }

    /// `settings` with these values (each span widened to hold its new nominal).
    pub fn applied_to(&self, settings: &SimSettings) -> SimSettings {
        let mut out = settings.clone();
        out.reference_gain_db = self.gain_db;
        out.pad.t60_scale = with_nominal(out.pad.t60_scale, self.t60_scale);
        out.pad.freq_scale = with_nominal(out.pad.freq_scale, self.freq_scale);
        out
    }

    /// Rounded as written: gain to 0.01 dB, scales to 0.001.
    pub fn rounded(&self) -> Self {
        let round = |v: f64, per_unit: f64| (v * per_unit).round() / per_unit;
        Self {
            gain_db: round(self.gain_db, 100.0),
            t60_scale: round(self.t60_scale, 1000.0),
            freq_scale: round(self.freq_scale, 1000.0),
        }
    }

    /// The values in [`search_box`] order.
    pub fn to_array(self) -> [f64; 3] {
        [self.gain_db, self.t60_scale, self.freq_scale]
    }

    fn from_box([gain_db, t60_scale, freq_scale]: [f64; 3]) -> Self {
        Self {
            gain_db,
            t60_scale,
            freq_scale,
        }
    }

    fn to_search(self) -> [f64; 3] {
        [self.gain_db, self.t60_scale.ln(), self.freq_scale.ln()]
    }

    fn from_search([gain_db, ln_t60, ln_freq]: [f64; 3]) -> Self {
        Self {
            gain_db,
            t60_scale: ln_t60.exp(),
            freq_scale: ln_freq.exp(),
        }
    }
}

fn with_nominal(span: Span, nominal: f64) -> Span {
    Span::new(nominal, span.min.min(nominal), span.max.max(nominal))
}

/// The world the simulated taps are compared in: `settings`' nominal rig with randomisation,
/// transients, hum and faults off (as in [`SimSettings::paper`]), its recorder at the nominal
/// gain plus `reference_gain_db`, the gain the recordings were made at.
pub fn lab_world(settings: &SimSettings) -> SimSettings {
    let mut world = settings.clone();
    world.randomize = false;
    world.ambience.hum_probability = 0.0;
    world.ambience.transient_rate_per_s = Span::fixed(0.0);
    world.faults.dropout_per_clip = Span::fixed(0.0);
    world.faults.crc_click_per_clip = 0.0;
    let gain_db = world.mic.gain_db.nominal + settings.reference_gain_db;
    world.mic.gain_db = with_nominal(world.mic.gain_db, gain_db);
    world
}

/// A real recording's figures and which scripted tap it is compared with.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// Its name (the file stem).
    pub label: String,
    /// Single or double, from its beat count.
    pub kind: TapKind,
    /// Its figures.
    pub figures: ClipFigures,
}

impl Recording {
    /// Analyses `samples` at `sample_rate_hz`; its kind is soundtap's beat count of it.
    pub fn new(label: &str, samples: &[f32], sample_rate_hz: u32) -> Result<Self, FitError> {
        let features = ClipAnalyzer::new(sample_rate_hz, samples.len())
            .and_then(|mut analyzer| analyzer.analyze(samples))
            .map_err(|source| FitError::Features {
                label: label.to_owned(),
                source,
            })?;
        let kind = match features.beat_count() {
            1 => TapKind::Single,
            2 => TapKind::Double,
            beats => {
                return Err(FitError::Kind {
                    label: label.to_owned(),
                    beats,
                });
            }
        };
        let figures = analyse(samples, sample_rate_hz).map_err(|source| FitError::Analysis {
            label: label.to_owned(),
            source,
        })?;
        Ok(Self {
            label: label.to_owned(),
            kind,
            figures,
        })
    }
}

/// The scripted taps' figures in one world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TapFigures {
    /// The single tap's.
    pub single: ClipFigures,
    /// The double tap's.
    pub double: ClipFigures,
}

impl TapFigures {
    /// Simulates the scripted single and double tap at `speed_rad_s` in `world` for `seed`.
    pub fn simulate(world: &SimSettings, speed_rad_s: f64, seed: u64) -> Result<Self, FitError> {
        let figures = |kind: TapKind, label: &str| {
            let (recording, _) = record_scripted(world, seed, kind, speed_rad_s)?;
            analyse(&recording.samples, SAMPLE_RATE_HZ).map_err(|source| FitError::Analysis {
                label: label.to_owned(),
                source,
            })
        };
        Ok(Self {
            single: figures(TapKind::Single, "sim single")?,
            double: figures(TapKind::Double, "sim double")?,
        })
    }

    /// The figures of the scripted tap of `kind`.
    pub fn of(&self, kind: TapKind) -> &ClipFigures {
        match kind {
            TapKind::Single => &self.single,
            TapKind::Double => &self.double,
        }
    }
}

/// One recording's residuals.
#[derive(Debug, Clone, PartialEq)]
pub struct Residuals {
    /// The recording.
    pub label: String,
    /// Its kind.
    pub kind: TapKind,
    /// Simulated − recorded, per figure in [`FIGURE_NAMES`] order, in the figure's unit.
    pub difference: [f64; FIGURES],
}

impl Residuals {
    /// The difference in tolerances ([`TOLERANCE`]).
    pub fn normalised(&self) -> [f64; FIGURES] {
        let mut out = self.difference;
        for (v, tol) in out.iter_mut().zip(TOLERANCE) {
            *v /= tol;
        }
        out
    }

    /// The fitted figures' normalised residuals, in [`FITTED_FIGURES`] order.
    pub fn fitted(&self) -> [f64; 3] {
        let normalised = self.normalised();
        FITTED_FIGURES.map(|i| normalised.get(i).copied().unwrap_or(f64::NAN))
    }
}

/// Root mean square of the fitted figures' normalised residuals over `residuals`.
pub fn rms(residuals: &[Residuals]) -> f64 {
    let values: Vec<f64> = residuals.iter().flat_map(Residuals::fitted).collect();
    (values.iter().map(|v| v * v).sum::<f64>() / values.len().max(1) as f64).sqrt()
}

/// Each recording's residuals against the scripted tap of its kind in `sim`.
pub fn residuals(sim: &TapFigures, recordings: &[Recording]) -> Vec<Residuals> {
    recordings
        .iter()
        .map(|r| {
            let simulated = sim.of(r.kind).values();
            let mut difference = simulated;
            for (d, real) in difference.iter_mut().zip(r.figures.values()) {
                *d -= real;
            }
            Residuals {
                label: r.label.clone(),
                kind: r.kind,
                difference,
            }
        })
        .collect()
}

/// How the scripted taps are played.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TapOptions {
    /// Speed of the strokes (rad/s).
    pub speed_rad_s: f64,
    /// Seed of the simulated world.
    pub seed: u64,
}

/// The scripted taps in [`lab_world`] of `settings` and each recording's residuals there.
pub fn score(
    settings: &SimSettings,
    recordings: &[Recording],
    taps: TapOptions,
) -> Result<(TapFigures, Vec<Residuals>), FitError> {
    let sim = TapFigures::simulate(&lab_world(settings), taps.speed_rad_s, taps.seed)?;
    let found = residuals(&sim, recordings);
    Ok((sim, found))
}

/// A finished fit.
#[derive(Debug, Clone, PartialEq)]
pub struct Fit {
    /// Where the search started (`base`'s values).
    pub start: FitParams,
    /// The fitted values, rounded as written ([`FitParams::rounded`]).
    pub params: FitParams,
    /// `base` with the fitted values.
    pub settings: SimSettings,
    /// The range each parameter was searched in ([`search_box`]).
    pub bounds: [(f64, f64); 3],
    /// The scripted taps' figures in the fitted world.
    pub sim: TapFigures,
    /// The recordings' residuals in the fitted world.
    pub residuals: Vec<Residuals>,
    /// [`rms`] at the start.
    pub start_rms: f64,
    /// Simulations run (one single and one double tap each).
    pub evaluations: usize,
}

/// Fits [`FitParams`] over `base` to `recordings`, starting from `base`'s values;
/// `on_evaluation` is called after each simulation (at most [`MAX_EVALUATIONS`] + 1).
pub fn fit(
    base: &SimSettings,
    recordings: &[Recording],
    taps: TapOptions,
    on_evaluation: &mut dyn FnMut(),
) -> Result<Fit, FitError> {
    if recordings.is_empty() {
        return Err(FitError::NoRecordings);
    }
    let start = FitParams::of(base);
    let bounds = search_box(base);
    let lower = FitParams::from_box(bounds.map(|b| b.0)).to_search();
    let upper = FitParams::from_box(bounds.map(|b| b.1)).to_search();
    let problem = Problem {
        start: start.to_search(),
        lower,
        upper,
        tolerance: PRECISION,
        max_evaluations: MAX_EVALUATIONS,
    };
    let solution = minimise(&problem, &mut |x| {
        let settings = FitParams::from_search(*x).applied_to(base);
        let (_, found) = score(&settings, recordings, taps)?;
        on_evaluation();
        Ok::<_, FitError>(
            found
                .iter()
                .flat_map(Residuals::fitted)
                .map(|r| r * r)
                .sum(),
        )
    })?;
    let start_rms = (solution.start_cost / (3 * recordings.len()) as f64).sqrt();
    let params = FitParams::from_search(solution.x).rounded();
    let settings = params.applied_to(base);
    let (sim, residuals) = score(&settings, recordings, taps)?;
    on_evaluation();
    Ok(Fit {
        start,
        params,
        settings,
        bounds,
        sim,
        residuals,
        start_rms,
        evaluations: solution.evaluations + 1,
    })
}

#[derive(Serialize)]
struct FittedFile {
    sim: FittedSim,
}

#[derive(Serialize)]
struct FittedSim {
    reference_gain_db: f64,
    pad: FittedPad,
}

#[derive(Serialize)]
struct FittedPad {
    t60_scale: Span,
    freq_scale: Span,
}

/// A settings file holding only the fitted keys of `settings` (`sim.reference_gain_db`,
/// `sim.pad.t60_scale`, `sim.pad.freq_scale`), after `header` as `#` comment lines; loaded by
/// `train --config`, every other key takes the default preset's value.
pub fn settings_toml(settings: &SimSettings, header: &[String]) -> Result<String, FitError> {
    let file = FittedFile {
        sim: FittedSim {
            reference_gain_db: settings.reference_gain_db,
            pad: FittedPad {
                t60_scale: settings.pad.t60_scale,
                freq_scale: settings.pad.freq_scale,
            },
        },
    };
    let body = toml::to_string(&file).map_err(|e| FitError::Toml(e.to_string()))?;
    let mut text: String = header.iter().map(|line| format!("# {line}\n")).collect();
    text.push_str(&body);
    Ok(text)
}

/// A text table of `residuals`: one row per recording, for each fitted figure the difference
/// in its unit and, in brackets, in tolerances; then the RMS in tolerances.
pub fn render_residuals(residuals: &[Residuals]) -> String {
    let mut header = format!("{:<18} {:<7}", "recording", "kind");
    for i in FITTED_FIGURES {
        header.push_str(&format!(
            " {:>22}",
            FIGURE_NAMES.get(i).copied().unwrap_or("?")
        ));
    }
    let mut lines = vec![header];
    for r in residuals {
        let kind = match r.kind {
            TapKind::Single => "single",
            TapKind::Double => "double",
        };
        let mut line = format!("{:<18} {kind:<7}", r.label);
        for (i, n) in FITTED_FIGURES.iter().zip(r.fitted()) {
            let d = r.difference.get(*i).copied().unwrap_or(f64::NAN);
            line.push_str(&format!(" {:>+13.2} ({n:>+6.2})", d));
        }
        lines.push(line);
    }
    lines.push(format!(
        "rms of the residuals in tolerances: {:.2}",
        rms(residuals)
    ));
    lines.join("\n")
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::config::Settings;

    const TAPS: TapOptions = TapOptions {
        speed_rad_s: super::super::episode::CALIBRATION_SPEED_RAD_S,
        seed: 1,
    };

    fn recordings_of(settings: &SimSettings, seed: u64) -> Vec<Recording> {
        let world = lab_world(settings);
        [TapKind::Single, TapKind::Double]
            .into_iter()
            .map(|kind| {
                let (clip, _) = record_scripted(&world, seed, kind, TAPS.speed_rad_s).unwrap();
                Recording::new(&format!("{kind:?}"), &clip.samples, SAMPLE_RATE_HZ).unwrap()
            })
            .collect()
    }

    #[test]
    fn a_fit_recovers_the_gain_and_scales_recordings_were_simulated_at() {
        let truth = FitParams {
            gain_db: 4.0,
            t60_scale: 1.4,
            freq_scale: 1.06,
        };
        let base = SimSettings::default();
        let recordings = recordings_of(&truth.applied_to(&base), TAPS.seed);
        assert_eq!(recordings[0].kind, TapKind::Single);
        assert_eq!(recordings[1].kind, TapKind::Double);
        let mut calls = 0;
        let sut = fit(&base, &recordings, TAPS, &mut || calls += 1).unwrap();
        // The level rises with the T60 scale too, and the decay T60 moves in steps of a few ms,
        // so the gain and the T60 scale trade a little against each other.
        assert!((sut.params.gain_db - truth.gain_db).abs() < 0.75, "{sut:?}");
        assert!(
            (sut.params.t60_scale / truth.t60_scale - 1.0).abs() < 0.2,
            "{sut:?}"
        );
        assert!(
            (sut.params.freq_scale / truth.freq_scale - 1.0).abs() < 0.03,
            "{sut:?}"
        );
        assert!(rms(&sut.residuals) < 0.5 && sut.start_rms > 1.0, "{sut:?}");
        assert_eq!(calls, sut.evaluations);
        assert!(sut.evaluations <= MAX_EVALUATIONS + 1);
    }

    #[test]
    fn the_lab_world_records_at_the_reference_gain_without_events() {
        let sut = lab_world(&SimSettings {
            reference_gain_db: 3.0,
            ..SimSettings::default()
        });
        assert_eq!(sut.mic.gain_db.nominal, 3.0);
        assert!(!sut.randomize);
        assert_eq!(sut.faults.dropout_per_clip, Span::fixed(0.0));
        sut.validate().unwrap();
    }

    #[test]
    fn the_written_settings_load_as_a_settings_file_with_the_fitted_values() {
        let params = FitParams {
            gain_db: 3.25,
            t60_scale: 0.5,
            freq_scale: 1.04,
        };
        let fitted = params.applied_to(&SimSettings::default());
        let text = settings_toml(&fitted, &["a header".to_owned()]).unwrap();
        assert!(text.starts_with("# a header\n"), "{text}");
        let sut = Settings::from_toml_str(&text).unwrap();
        assert_eq!(FitParams::of(&sut.sim), params);
        assert_eq!(sut.sim.pad.t60_scale, Span::new(0.5, 0.5, 1.8));
        assert_eq!(
            Settings {
                sim: SimSettings::default(),
                ..sut.clone()
            },
            Settings::default()
        );
        assert_eq!(sut.sim, fitted);
    }

    #[test]
    fn a_recording_of_three_taps_is_refused() {
        let mut samples = vec![0.0f32; 44_100];
        for start in [5_000, 18_000, 31_000] {
            for (i, s) in samples.iter_mut().skip(start).take(400).enumerate() {
                *s = 0.8 * (-(i as f32) / 60.0).exp() * (i as f32 * 0.1425).sin();
            }
        }
        let err = Recording::new("triple", &samples, 44_100).unwrap_err();
        assert_eq!(
            err,
            FitError::Kind {
                label: "triple".to_owned(),
                beats: 3
            }
        );
    }
}
