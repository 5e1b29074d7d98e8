//! The reach probe: [`Evaluation::reach`] plays [`full_speed_probe`], the scripted tap at the
//! velocity limit, and says in a [`Reach`] whether the rig can make the reference's level
//! ([`out_of_reach`] says it when it cannot). It also finds the pad, as a lab touches it once
//! before playing.

use shared::config::ControlSettings;

use super::{Evaluation, RigSession, play_one};
use crate::control::{ScriptRole, ScriptedEpisode};
use crate::script::ScriptedTap;

/// Start of the reach probe's stroke (s): its tap sounds well inside the episode.
const REACH_PROBE_START_S: f64 = 0.2;

/// How loud a rig's full-speed tap is against the reference it hears.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reach {
    /// Peak of the full-speed probe minus the reference's (dB).
    pub full_speed_peak_error_db: f32,
    /// The probe came within the success bound of the reference's peak, or louder.
    pub reachable: bool,
}

impl Evaluation<'_> {
    /// Plays one probe on `rig`, the scripted tap at the velocity limit, and says whether the
    /// rig can make the reference's level. `None` when no probe could be played (stopped).
    pub fn reach(&self, rig: &mut RigSession) -> anyhow::Result<Option<Reach>> {
        let control = &self.settings.control;
        rig.session
            .control
            .set_script(Some(full_speed_probe(control)));
        let played = play_one(rig);
        rig.session.control.set_script(None);
        let Some(report) = played? else {
            return Ok(None);
        };
        let error_db = report.summary.peak_error_db;
        Ok(Some(Reach {
            full_speed_peak_error_db: error_db,
            reachable: error_db >= -rig.session.criterion().peak_error_db_max,
        }))
    }
}

/// Says that the reference's level is out of the rig's reach: `what` sounds `short_db` (dB,
/// negative) from the reference's beat. `tap` and the warm start say it before or as they play.
pub fn out_of_reach(short_db: f64, what: &str) -> String {
    format!(
        "the reference's level is out of reach on this rig: {what} sounds {short_db:+.1} dB \
         from the reference's beat, beyond the success bound, so its episodes cannot be \
         expected to match (record the reference softer, or move the microphone closer to the \
         pad)"
    )
}

/// The scripted probe of [`Evaluation::reach`]: one stroke from rest to the upper joint limit at
/// the velocity limit. It also finds the pad: the finger stops against it.
pub fn full_speed_probe(control: &ControlSettings) -> ScriptedEpisode {
    ScriptedEpisode {
        script: ScriptedTap::single_stroke(
            control,
            REACH_PROBE_START_S,
            control.velocity_limit_rad_s,
        ),
        noise_rad: 0.0,
        role: ScriptRole::Probe,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reach_probe_is_one_stroke_to_the_upper_limit_at_the_velocity_limit() {
        let control = ControlSettings::default();
        let sut = full_speed_probe(&control).script;
        assert_eq!(sut.strokes, 1);
        assert_eq!(sut.speeds_rad_s[0], control.velocity_limit_rad_s);
        assert_eq!(sut.reach_rad, control.angle_max_rad);
        assert_eq!(sut.rest_rad, control.rest_angle_rad);
    }
}
