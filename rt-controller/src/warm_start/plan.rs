//! [`plan`]: the scripted tap a rig fit puts at a reference's beats before any probe, which a
//! `plan_offset` policy's actions are offsets from (`control.action_mode = "plan_offset"`).
//!
//! It is the script a warm start from the fit would play first ([`Calibrator::starting_from`]):
//! each stroke's speed is the one the fit's loudness model puts at the beat's level, and its
//! start (and, for a stroke too slow to ramp from rest in the time there is, where its ramp
//! starts) the one the fit's lead model puts at the beat's aimed attack. Every number in it comes
//! from the reference and from the fit, which the rig's own probes measured.

use shared::config::ControlSettings;
use shared::msg::SuccessCriterion;
use shared::reference::ReferenceTap;

use super::{CalibrationError, Calibrator, RigFit};
use crate::score::aim::ReferenceAim;
use crate::script::ScriptedTap;

/// The script `fit` plans for `reference`, whose strokes and aim are `aim`, within the joint
/// limits of `control`.
pub fn plan(
    reference: &ReferenceTap,
    aim: &ReferenceAim,
    control: &ControlSettings,
    criterion: SuccessCriterion,
    fit: &RigFit,
) -> Result<ScriptedTap, CalibrationError> {
    Ok(*Calibrator::new(reference, aim, control, criterion)?
        .starting_from(fit)
        .script())
}

#[cfg(test)]
pub(crate) mod tests {
    use shared::config::Settings;

    use super::*;
    use crate::score::tap_scorers;
    use crate::script::TapKind;
    use crate::sim::reference::{synthesize, to_float};

    /// A rig fit of the nominal rig's order.
    pub(crate) fn fit() -> RigFit {
        RigFit {
            level_slope_db_per_decade: 26.0,
            level_at_1_rad_s_dbfs: -27.0,
            travel_rad: 0.6,
            lag_s: 0.04,
        }
    }

    /// The bundled-style tap of `kind` as the default settings load it, and its aim.
    pub(crate) fn bundled(kind: TapKind) -> (ReferenceTap, ReferenceAim) {
        let settings = Settings::default();
        let control = &settings.control;
        let samples = to_float(&synthesize(kind, 1));
        let reference =
            ReferenceTap::from_samples(&samples, control.control_hz, control.episode_duration_s)
                .unwrap();
        let (_, scorer) = tap_scorers(
            &settings.reward,
            &settings.success.criterion(),
            &reference,
            control.sample_rate_hz,
            control.steps_per_episode() as usize,
        )
        .unwrap();
        let aim = scorer.reference_aim().clone();
        (reference, aim)
    }

    #[test]
    fn the_plan_puts_each_stroke_at_its_beat_by_the_fits_lead_and_loudness() {
        let settings = Settings::default();
        let control = &settings.control;
        let criterion = settings.success.criterion();
        let (reference, aim) = bundled(TapKind::Double);
        let aim = &aim;
        let fit = fit();
        let sut = plan(&reference, aim, control, criterion, &fit).unwrap();
        assert_eq!(sut.strokes, 2);
        let strokes = aim.strokes();
        for (k, stroke) in strokes.iter().enumerate() {
            let speed = sut.speeds_rad_s[k];
            assert!(
                (speed
                    - fit
                        .speed_for(stroke.peak_dbfs)
                        .min(control.velocity_limit_rad_s))
                .abs()
                    < 1e-9,
                "stroke {k} at {speed} rad/s"
            );
            let attack_s = sut.starts_s[k] + fit.travel_rad / speed + fit.lag_s;
            assert!(
                (attack_s - stroke.attack_s).abs() < 0.012,
                "stroke {k} lands at {attack_s} s, the beat's attack is at {} s",
                stroke.attack_s
            );
        }
    }
}
