//! The warm start of a training run (`[warm_start]`, see [`crate::warm_start`]): calibration
//! probes until the scripted tap matches the reference ([`calibrate`]), the policy's episodes
//! labelled by the script where trained weights are in play ([`label`]), then the
//! demonstrations the learner clones ([`demonstrate`]).

use anyhow::Context;
use shared::config::WarmStartSettings;
use shared::msg::{EpisodeFlags, WeightsOrigin};

use super::TrainingObserver;
use super::player::EpisodePlayer;
use super::session::Session;
use crate::control::{EpisodeReport, ScriptRole, ScriptedEpisode};
use crate::evaluation::reach::out_of_reach;
use crate::warm_start::{Calibrator, ProbeOutcome};

/// What the warm start of a run plays by.
#[derive(Debug)]
pub struct WarmStart {
    /// The script being fitted to the reference.
    pub calibrator: Calibrator,
    /// Probe and demonstration counts, demonstration noise.
    pub settings: WarmStartSettings,
}

/// How far a calibration got.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Calibration {
    /// Probes played.
    pub probes: u32,
    /// The last probes matched the reference.
    pub calibrated: bool,
}

/// Plays probes through `player`, within its episode budget, until the script matches the
/// reference or `warm_start.max_calibration_episodes` are played, then aims eq. 3 where the
/// calibration aimed the script. Calibration starts from `warm`'s current script, so a second
/// run refits the last one.
pub fn calibrate(
    session: &mut Session,
    player: &mut EpisodePlayer<'_>,
    observer: &dyn TrainingObserver,
    warm: &mut WarmStart,
) -> anyhow::Result<Calibration> {
    let WarmStart {
        calibrator,
        settings,
    } = warm;
    calibrator.recalibrate();
    let mut probes = 0;
    while probes < settings.max_calibration_episodes && !calibrator.is_done() && player.may_play() {
        let probe = ScriptedEpisode {
            script: *calibrator.script(),
            noise_rad: 0.0,
            role: ScriptRole::Probe,
        };
        let Some(report) = play_scripted(session, player, observer, probe)? else {
            continue;
        };
        probes += 1;
        if report.stopped {
            break;
        }
        let pad_rad = session.control.pad_contact().estimate_rad().map(f64::from);
        let probe = calibrator
            .observe(
                session.control.clip().episode_samples(),
                &report.summary,
                pad_rad,
            )
            .context("calibrating the scripted tap")?;
        observer.note(&format!(
            "warm start: {}",
            describe_probe(u64::from(probes), &probe)
        ));
        if let Some(short_db) = probe.short_at_full_speed_db {
            observer.note(&format!(
                "warm start: {}",
                out_of_reach(short_db, "a stroke at the velocity limit")
            ));
        }
    }
    let calibrated = calibrator.is_done();
    session.aim_attacks(&calibrator.aimed_attacks_s());
    let script = calibrator.script();
    observer.note(&format!(
        "warm start: {} after {probes} probes; starts {:?} s, speeds {:?} rad/s",
        if calibrated {
            "calibrated"
        } else {
            "calibration stopped"
        },
        rounded(script.starts_s.iter().take(script.strokes)),
        rounded(script.speeds_rad_s.iter().take(script.strokes)),
    ));
    Ok(Calibration { probes, calibrated })
}

/// Plays `warm_start.labelled_episodes` episodes of the policy in use through `player`, each
/// step labelled with the fitted script's clean target, and tells `observer` how many were
/// clean. They leave the budget room for the demonstrations and one episode of their clone. None are played
/// while the policy in use is untrained weights nobody published.
pub fn label(
    session: &mut Session,
    player: &mut EpisodePlayer<'_>,
    observer: &dyn TrainingObserver,
    warm: &WarmStart,
) -> anyhow::Result<()> {
    let wanted = warm.settings.labelled_episodes;
    if wanted == 0 || session.control.policy().origin() == WeightsOrigin::Initial {
        return Ok(());
    }
    let script = *warm.calibrator.script();
    let mut clean = 0;
    let mut played = 0;
    let kept_for_demonstrations = u64::from(warm.settings.demo_episodes) + 1;
    while played < wanted
        && player.may_play()
        && player
            .remaining()
            .is_none_or(|left| left > kept_for_demonstrations)
    {
        let labels = ScriptedEpisode {
            script,
            noise_rad: 0.0,
            role: ScriptRole::Labels,
        };
        let Some(report) = play_scripted(session, player, observer, labels)? else {
            continue;
        };
        played += 1;
        if EpisodeFlags(report.summary.flags).is_clean_demonstration() {
            clean += 1;
        }
        if report.stopped {
            break;
        }
    }
    observer.note(&format!(
        "warm start: policy version {} played {clean} episodes labelled by the script",
        session.control.policy().version()
    ));
    Ok(())
}

/// Plays `warm_start.demo_episodes` clean demonstrations of the fitted script through
/// `player` (at most twice as many attempts), within its budget; returns how many were clean.
pub fn demonstrate(
    session: &mut Session,
    player: &mut EpisodePlayer<'_>,
    observer: &dyn TrainingObserver,
    warm: &WarmStart,
) -> anyhow::Result<u32> {
    let settings = &warm.settings;
    let script = *warm.calibrator.script();
    let mut clean = 0;
    let mut attempts = 0;
    while clean < settings.demo_episodes
        && attempts < 2 * settings.demo_episodes
        && player.may_play()
    {
        let demonstration = ScriptedEpisode {
            script,
            noise_rad: settings.demo_noise_rad as f32,
            role: ScriptRole::Demonstration,
        };
        attempts += 1;
        let Some(report) = play_scripted(session, player, observer, demonstration)? else {
            continue;
        };
        if EpisodeFlags(report.summary.flags).is_clean_demonstration() {
            clean += 1;
        }
        if report.stopped {
            break;
        }
    }
    observer.note(&format!(
        "warm start: {clean} demonstrations played for the learner to clone"
    ));
    Ok(clean)
}

/// Plays one episode of `scripted` through `player` and reports it ([`EpisodePlayer::play_one`]);
/// the episodes after it are the policy's again.
pub fn play_scripted(
    session: &mut Session,
    player: &mut EpisodePlayer<'_>,
    observer: &dyn TrainingObserver,
    scripted: ScriptedEpisode,
) -> anyhow::Result<Option<EpisodeReport>> {
    session.control.set_script(Some(scripted));
    let played = player.play_one(session, observer);
    session.control.set_script(None);
    played
}

/// One probe in a line: `probe N: ...`.
pub fn describe_probe(probe: u64, outcome: &ProbeOutcome) -> String {
    format!(
        "probe {probe}: {} strokes heard, attack error {:+.1} ms, level error \
         {:+.1} dB{}{}",
        outcome.paired,
        outcome.worst_attack_error_ms,
        outcome.worst_level_error_db,
        outcome
            .alpha
            .map_or_else(String::new, |a| format!(", loudness exponent {a:.2}")),
        if outcome.success { ", matches" } else { "" }
    )
}

/// Values rounded to 3 decimals, for display.
fn rounded<'a>(values: impl Iterator<Item = &'a f64>) -> Vec<f64> {
    values.map(|v| (v * 1e3).round() / 1e3).collect()
}
