//! The warm start of `train` (`[warm_start]`, see [`crate::warm_start`]): calibration probes
//! until the scripted tap matches the reference, then the demonstrations the learner clones
//! ([`run`]); [`MatchWindow`] watches the policy's episodes afterwards, so `train` can run the
//! warm start again when the policy stops matching (the rig changed under it).

use anyhow::Context;
use shared::config::WarmStartSettings;
use shared::msg::EpisodeFlags;
use shared::obs::ANGLE_RAD;

use super::session::Session;
use super::train::{EpisodePlayer, Progress};
use crate::control::ScriptedEpisode;
use crate::warm_start::{Calibrator, ProbeOutcome};

/// What the warm start of a run plays by.
#[derive(Debug)]
pub struct WarmStart {
    /// The script being fitted to the reference.
    pub calibrator: Calibrator,
    /// Probe and demonstration counts, demonstration noise.
    pub settings: WarmStartSettings,
}

/// How far the warm start got.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WarmStartOutcome {
    /// Probes played.
    pub probes: u32,
    /// The last probes matched the reference.
    pub calibrated: bool,
    /// Clean demonstrations played.
    pub demonstrations: u32,
}

/// Plays the probes and then the demonstrations through `player`, within its episode budget;
/// the policy plays again afterwards. Calibration starts from `warm`'s current script, so a
/// second run refits the last one.
pub fn run(
    session: &mut Session,
    player: &mut EpisodePlayer<'_>,
    progress: &mut Progress,
    warm: &mut WarmStart,
) -> anyhow::Result<WarmStartOutcome> {
    let WarmStart {
        calibrator,
        settings,
    } = warm;
    calibrator.recalibrate();
    let mut outcome = WarmStartOutcome {
        probes: 0,
        calibrated: false,
        demonstrations: 0,
    };
    while outcome.probes < settings.max_calibration_episodes
        && !calibrator.is_done()
        && player.may_play()
    {
        session.control.set_script(Some(ScriptedEpisode {
            script: *calibrator.script(),
            noise_rad: 0.0,
            demonstration: false,
        }));
        let Some(report) = player.play_one(session, progress)? else {
            continue;
        };
        outcome.probes += 1;
        if report.stopped {
            break;
        }
        let max_angle_rad = session
            .control
            .transitions()
            .iter()
            .filter_map(|t| t.observation().get(ANGLE_RAD))
            .fold(f64::NEG_INFINITY, |max, &a| max.max(f64::from(a)));
        let probe = calibrator
            .observe(
                session.control.clip().episode_samples(),
                &report.summary,
                max_angle_rad,
            )
            .context("calibrating the scripted tap")?;
        progress.note(&describe_probe(outcome.probes, &probe));
    }
    outcome.calibrated = calibrator.is_done();
    let script = *calibrator.script();
    progress.note(&format!(
        "warm start: {} after {} probes; starts {:?} s, speeds {:?} rad/s; {} demonstrations \
         next",
        if outcome.calibrated {
            "calibrated"
        } else {
            "calibration stopped"
        },
        outcome.probes,
        rounded(script.starts_s.iter().take(script.strokes)),
        rounded(script.speeds_rad_s.iter().take(script.strokes)),
        settings.demo_episodes
    ));
    let mut attempts = 0;
    while outcome.demonstrations < settings.demo_episodes
        && attempts < 2 * settings.demo_episodes
        && player.may_play()
    {
        session.control.set_script(Some(ScriptedEpisode {
            script,
            noise_rad: settings.demo_noise_rad as f32,
            demonstration: true,
        }));
        attempts += 1;
        let Some(report) = player.play_one(session, progress)? else {
            continue;
        };
        if EpisodeFlags(report.summary.flags).is_clean_demonstration() {
            outcome.demonstrations += 1;
        }
        if report.stopped {
            break;
        }
    }
    session.control.set_script(None);
    Ok(outcome)
}

/// Whether the policy's last episodes matched the reference: a window of the most recent
/// `len` of them.
#[derive(Debug, Clone, PartialEq)]
pub struct MatchWindow {
    matched: Vec<bool>,
    next: usize,
    filled: usize,
}

impl MatchWindow {
    /// A window over the last `len` episodes (0: it never fills).
    pub fn new(len: usize) -> Self {
        Self {
            matched: vec![false; len],
            next: 0,
            filled: 0,
        }
    }

    /// Records one policy episode.
    pub fn push(&mut self, matched: bool) {
        let len = self.matched.len();
        if let Some(slot) = self.matched.get_mut(self.next) {
            *slot = matched;
            self.next = (self.next + 1) % len;
            self.filled = (self.filled + 1).min(len);
        }
    }

    /// Share of the window's episodes that matched, once it is full.
    pub fn share(&self) -> Option<f64> {
        let len = self.matched.len();
        (len > 0 && self.filled == len)
            .then(|| self.matched.iter().filter(|&&m| m).count() as f64 / len as f64)
    }

    /// Forgets every episode.
    pub fn clear(&mut self) {
        self.next = 0;
        self.filled = 0;
    }
}

/// One probe in a line.
fn describe_probe(probe: u32, outcome: &ProbeOutcome) -> String {
    format!(
        "warm start: probe {probe}: {} strokes heard, attack error {:+.1} ms, level error \
         {:+.1} dB{}",
        outcome.paired,
        outcome.worst_attack_error_ms,
        outcome.worst_level_error_db,
        if outcome.success { ", matches" } else { "" }
    )
}

/// Values rounded to 3 decimals, for display.
fn rounded<'a>(values: impl Iterator<Item = &'a f64>) -> Vec<f64> {
    values.map(|v| (v * 1e3).round() / 1e3).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_window_has_a_share_only_once_full_and_forgets_the_oldest() {
        let mut sut = MatchWindow::new(4);
        for matched in [true, true, false] {
            sut.push(matched);
        }
        assert_eq!(sut.share(), None);
        sut.push(false);
        assert_eq!(sut.share(), Some(0.5));
        sut.push(false);
        sut.push(false);
        assert_eq!(sut.share(), Some(0.0));
        sut.clear();
        assert_eq!(sut.share(), None);
    }

    #[test]
    fn an_empty_window_never_fills() {
        let mut sut = MatchWindow::new(0);
        sut.push(true);
        assert_eq!(sut.share(), None);
    }
}
