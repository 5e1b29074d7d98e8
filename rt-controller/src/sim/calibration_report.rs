//! What `calibrate` reports, as text: [`figures_report`] sets the scripted taps' figures beside
//! the recordings' and lists the simulated figures outside the real range, [`comparison_report`]
//! adds the residuals of the recordings of one or two taps; [`fit_report`]
//! gives a [`Fit`]'s parameters, its residuals on the fit set and on held-out recordings, and
//! every figure in the fitted world; [`fitted_settings_file`] is the settings file a fit is
//! written as, its header saying what it was fitted to.

use super::calibration::{CalibrationReport, ClipFigures, FIGURE_NAMES, TOLERANCE};
use super::calibration_fit::{
    Fit, FitError, Recording, TapFigures, TapOptions, render_residuals, residuals, rms,
    settings_toml,
};

/// The fitted parameters' names and settings keys, in [`super::calibration_fit::FitParams`]
/// order.
const PARAMETERS: [(&str, &str); 3] = [
    ("recorder gain (dB)", "sim.reference_gain_db"),
    ("T60 scale", "sim.pad.t60_scale.nominal"),
    ("frequency scale", "sim.pad.freq_scale.nominal"),
];

/// The table of `sim`'s single and double tap beside the `real` clips (label and figures),
/// then each simulated figure outside the real range widened by [`TOLERANCE`], or a line saying
/// there is none.
pub fn figures_report(sim: &TapFigures, real: &[(String, ClipFigures)]) -> String {
    let report = CalibrationReport {
        sim: vec![
            ("sim single".to_owned(), sim.single),
            ("sim double".to_owned(), sim.double),
        ],
        real: real.to_vec(),
    };
    let mut lines = vec![report.render(&TOLERANCE)];
    let deviations = report.deviations(&TOLERANCE);
    if deviations.is_empty() {
        lines.push("every simulated figure lies inside the real range (tolerance included)".into());
    }
    for d in deviations {
        let name = FIGURE_NAMES.get(d.figure).copied().unwrap_or("?");
        lines.push(format!(
            "* {}: {} = {:.1}, real {:.1}..{:.1}",
            d.clip, name, d.value, d.range.0, d.range.1
        ));
    }
    lines.join("\n")
}

/// Plain `calibrate`'s report: [`figures_report`] of `sim` beside the `real` clips, then, when
/// there are any, the residuals of the `comparable` recordings against the scripted tap of their
/// kind.
pub fn comparison_report(
    sim: &TapFigures,
    real: &[(String, ClipFigures)],
    comparable: &[Recording],
) -> String {
    let mut lines = vec![figures_report(sim, real)];
    if !comparable.is_empty() {
        lines.push("\nresiduals, simulated - recorded (in tolerances):".to_owned());
        lines.push(render_residuals(&residuals(sim, comparable)));
    }
    lines.join("\n")
}

/// `fitted` as `calibrate --fit` prints it: each parameter's start, fitted value, range and
/// settings key (flagged at the end of its range), the simulations run, the residuals on
/// `fit_set` and, when there are any, on `held_out` (in the fitted world, not fitted to), then
/// [`figures_report`] of the fitted world against all of them.
pub fn fit_report(fitted: &Fit, fit_set: &[Recording], held_out: &[Recording]) -> String {
    let mut lines = vec![format!(
        "{:<20} {:>8} {:>8} {:>15}  settings key",
        "parameter", "start", "fitted", "searched in"
    )];
    let values = fitted
        .start
        .to_array()
        .into_iter()
        .zip(fitted.params.to_array());
    for (((name, key), (start, value)), (lo, hi)) in
        PARAMETERS.iter().zip(values).zip(fitted.bounds)
    {
        let at_bound = if value <= lo || value >= hi {
            "  (at the end of its range)"
        } else {
            ""
        };
        lines.push(format!(
            "{name:<20} {start:>8.3} {value:>8.3} {:>15}  {key}{at_bound}",
            format!("{lo:.2}..{hi:.2}")
        ));
    }
    lines.push(format!(
        "{} simulations; every other parameter keeps the default preset's value (see --help)",
        fitted.evaluations
    ));
    lines.push(format!(
        "\nfit set, simulated - recorded (in tolerances); rms at the start {:.2}:",
        fitted.start_rms
    ));
    lines.push(render_residuals(&fitted.residuals));
    if !held_out.is_empty() {
        lines.push("\nheld out, simulated - recorded (in tolerances):".to_owned());
        lines.push(render_residuals(&residuals(&fitted.sim, held_out)));
    }
    let real: Vec<_> = fit_set
        .iter()
        .chain(held_out)
        .map(|r| (r.label.clone(), r.figures))
        .collect();
    lines.push(format!(
        "\nevery figure in the fitted world:\n{}",
        figures_report(&fitted.sim, &real)
    ));
    lines.join("\n")
}

/// The settings file of `fitted` ([`settings_toml`]), its header naming the recordings of
/// `fit_set`, how the taps were played (`taps`) and the residuals' rms.
pub fn fitted_settings_file(
    fitted: &Fit,
    fit_set: &[Recording],
    taps: TapOptions,
) -> Result<String, FitError> {
    let sources: Vec<&str> = fit_set.iter().map(|r| r.label.as_str()).collect();
    let header = [
        "soundtap settings: the simulator fitted to a lab's recordings by `rt-controller \
         calibrate --fit`"
            .to_owned(),
        format!(
            "fitted to {} (scripted taps at {} rad/s, seed {}); rms of the residuals {:.2} \
             tolerances",
            sources.join(", "),
            taps.speed_rad_s,
            taps.seed,
            rms(&fitted.residuals)
        ),
        "keys left out take the default preset's values: `rt-controller train --config FILE`"
            .to_owned(),
    ];
    settings_toml(&fitted.settings, &header)
}

#[cfg(test)]
mod tests {
    use shared::config::Settings;
    use shared::config::sim::SimSettings;

    use super::*;
    use crate::script::TapKind;
    use crate::sim::calibration_fit::{FitParams, lab_world, search_box};
    use crate::sim::episode::{CALIBRATION_SPEED_RAD_S, record_scripted};
    use crate::sim::timebase::SAMPLE_RATE_HZ;

    const TAPS: TapOptions = TapOptions {
        speed_rad_s: CALIBRATION_SPEED_RAD_S,
        seed: 1,
    };

    /// A fit that stayed at the default preset, against recordings of its own world.
    fn fit_at_the_default() -> (Fit, Vec<Recording>) {
        let base = SimSettings::default();
        let world = lab_world(&base);
        let recordings: Vec<Recording> = [(TapKind::Single, "one"), (TapKind::Double, "two")]
            .into_iter()
            .map(|(kind, label)| {
                let (clip, _) = record_scripted(&world, TAPS.seed, kind, TAPS.speed_rad_s).unwrap();
                Recording::new(label, &clip.samples, SAMPLE_RATE_HZ).unwrap()
            })
            .collect();
        let sim = TapFigures::simulate(&world, TAPS.speed_rad_s, TAPS.seed).unwrap();
        let fit = Fit {
            start: FitParams::of(&base),
            params: FitParams::of(&base),
            settings: base.clone(),
            bounds: search_box(&base),
            residuals: residuals(&sim, &recordings),
            sim,
            start_rms: 0.0,
            evaluations: 1,
        };
        (fit, recordings)
    }

    #[test]
    fn the_figures_report_says_when_every_simulated_figure_lies_in_the_real_range() {
        let (fit, recordings) = fit_at_the_default();
        let real: Vec<_> = recordings
            .iter()
            .map(|r| (r.label.clone(), r.figures))
            .collect();
        let sut = figures_report(&fit.sim, &real);
        assert!(sut.ends_with("(tolerance included)"), "{sut}");
        assert!(!sut.contains("\n* "), "{sut}");
        let compared = comparison_report(&fit.sim, &real, &recordings);
        let residuals = compared
            .strip_prefix(&format!(
                "{sut}\n\nresiduals, simulated - recorded (in tolerances):\n"
            ))
            .unwrap();
        assert!(residuals.starts_with("recording "), "{compared}");
        assert_eq!(comparison_report(&fit.sim, &real, &[]), sut);
    }

    #[test]
    fn the_fit_report_shows_held_out_residuals_only_when_there_are_held_out_recordings() {
        let (fit, recordings) = fit_at_the_default();
        let sut = fit_report(&fit, &recordings, &[]);
        assert!(sut.starts_with("parameter "), "{sut}");
        assert!(sut.contains("sim.pad.freq_scale.nominal"), "{sut}");
        assert!(sut.contains("\n1 simulations;"), "{sut}");
        assert!(!sut.contains("held out"), "{sut}");
        let with_held_out = fit_report(&fit, &recordings[..1], &recordings[1..]);
        let held_out = with_held_out
            .split_once("\nheld out, simulated - recorded (in tolerances):\n")
            .map(|(_, rest)| rest)
            .unwrap();
        assert!(held_out.contains("two "), "{with_held_out}");
        assert!(with_held_out.contains("every figure in the fitted world:"));
    }

    #[test]
    fn the_settings_file_names_its_recordings_and_loads_with_the_fitted_values() {
        let (fit, recordings) = fit_at_the_default();
        let sut = fitted_settings_file(&fit, &recordings, TAPS).unwrap();
        assert!(
            sut.contains("# fitted to one, two (scripted taps at"),
            "{sut}"
        );
        let loaded = Settings::from_toml_str(&sut).unwrap();
        assert_eq!(FitParams::of(&loaded.sim), fit.params);
    }
}
