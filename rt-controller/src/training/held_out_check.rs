//! [`HeldOutCheck`]: references the run never trains on, played every few policy versions to
//! show whether the policy generalises while it trains (`train --held-out-references`).
//!
//! # A check
//! Every [`HeldOutCheck::every_versions`] policy versions, between two training episodes, the
//! newest policy plays [`HeldOutCheck::episodes`] episodes on each held-out reference: on a
//! simulated copy of the training rig (its seed, moved on by the episodes the run played),
//! with evaluation noise and the policy's mean action, as `tap` judges a policy
//! ([`crate::evaluation::Evaluation::training_rig`], its full-speed probe first). Nothing of it
//! is published: the learner never trains on a held-out reference. Each check appends one row
//! per reference to `RUN_DIR/held-out.csv` ([`HELD_OUT_FILE`]) and tells the observer its
//! success by beat count; `learner report` draws the rows beside the training episodes' match
//! share.
//!
//! A check needs a simulated rig: a real hand's own copy cannot be simulated, so on one the
//! held-out references are judged with `tap` after the run.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use shared::config::Settings;
use shared::msg::EpisodeSummary;
use shared::reference::ReferenceTap;

use crate::control::EpisodeReport;
use crate::evaluation::{Evaluation, EvaluationObserver, RigSession, TapSummary};
use crate::policy_slot::PolicySlot;
use crate::rig::{AudioSpec, HandSpec, Pace};
use crate::shutdown::StopFlag;
use crate::warm_start::RigFit;

/// File of the held-out checks' rows, in the run directory.
pub const HELD_OUT_FILE: &str = "held-out.csv";

/// Header of [`HELD_OUT_FILE`].
pub const HELD_OUT_HEADER: &str = "episodes_played,policy_version,reference,reference_beats,\
                                   episodes,success_rate,attack_error_ms,peak_error_db";

/// Held-out references and how often the run plays them.
#[derive(Debug)]
pub struct HeldOutCheck {
    /// The run's settings.
    settings: Settings,
    /// Seed of the training rig, which the checks' copies share.
    rig_seed: u64,
    /// Each held-out reference as loaded, with its file.
    references: Vec<(PathBuf, ReferenceTap)>,
    /// Policy versions between two checks.
    every_versions: u64,
    /// Episodes per reference and check.
    episodes: u64,
    /// Where the rows go.
    csv_path: PathBuf,
    /// Version of the policy last checked (none yet).
    last_checked: Option<u64>,
    /// The rig fit a `plan_offset` policy's plans come from.
    rig_fit: Option<RigFit>,
}

/// What one check measured.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckResult {
    /// The policy version checked.
    pub policy_version: u64,
    /// Episodes the training run had played when it ran.
    pub episodes_played: u64,
    /// Means over every held-out episode of the check.
    pub overall: TapSummary,
    /// Means by the references' beat count.
    pub by_beats: BTreeMap<u32, TapSummary>,
}

impl CheckResult {
    /// One line: the success overall and by beat count.
    pub fn line(&self) -> String {
        let mut line = format!(
            "held-out check, policy version {} after {} episodes: success {:.2}",
            self.policy_version, self.episodes_played, self.overall.success_rate
        );
        let parts: Vec<String> = self
            .by_beats
            .iter()
            .map(|(beats, s)| format!("{beats} beat(s) {:.2}", s.success_rate))
            .collect();
        if !parts.is_empty() {
            let _ = write!(line, " ({})", parts.join(", "));
        }
        line
    }
}

impl HeldOutCheck {
    /// A check of `references` every `every_versions` policy versions, `episodes` each, on
    /// copies of the rig of `rig_seed` (`hand` and `audio` must be simulated), appending to
    /// `RUN_DIR/held-out.csv` (created with its header when missing).
    pub fn new(
        settings: &Settings,
        (hand, audio): (&HandSpec, &AudioSpec),
        rig_seed: u64,
        references: Vec<(PathBuf, ReferenceTap)>,
        (every_versions, episodes): (u64, u64),
        run_dir: &Path,
    ) -> anyhow::Result<Self> {
        if *hand != HandSpec::Sim || *audio != AudioSpec::Sim {
            bail!(
                "a held-out check plays on a simulated copy of the training rig, and a real hand \
                 or microphone has none: judge the held-out references with `tap` after the run"
            );
        }
        if every_versions == 0 || episodes == 0 {
            bail!("a held-out check needs at least one version between checks and one episode");
        }
        let csv_path = run_dir.join(HELD_OUT_FILE);
        if !csv_path.exists() {
            std::fs::write(&csv_path, format!("{HELD_OUT_HEADER}\n"))
                .with_context(|| format!("writing {}", csv_path.display()))?;
        }
        Ok(Self {
            settings: settings.clone(),
            rig_seed,
            references,
            every_versions,
            episodes,
            csv_path,
            last_checked: None,
            rig_fit: None,
        })
    }

    /// The check, planning each reference's script from `rig_fit` (which a `plan_offset`
    /// policy needs).
    #[must_use]
    pub fn with_rig_fit(self, rig_fit: Option<RigFit>) -> Self {
        Self { rig_fit, ..self }
    }

    /// Policy versions between two checks.
    pub fn every_versions(&self) -> u64 {
        self.every_versions
    }

    /// Episodes per reference and check.
    pub fn episodes(&self) -> u64 {
        self.episodes
    }

    /// How many held-out references it plays.
    pub fn reference_count(&self) -> usize {
        self.references.len()
    }

    /// Whether a policy of `version` is due a check: a trained one (above 0), at least
    /// [`Self::every_versions`] after the last checked.
    pub fn is_due(&self, version: u64) -> bool {
        version > 0
            && self
                .last_checked
                .is_none_or(|last| version >= last + self.every_versions)
    }

    /// Plays the check on the policy in `slot`, the training run having played
    /// `episodes_played` episodes; appends its rows to the CSV. Fewer episodes on a stop.
    pub fn run(
        &mut self,
        slot: &PolicySlot,
        episodes_played: u64,
        stop: &StopFlag,
    ) -> anyhow::Result<CheckResult> {
        self.last_checked = Some(slot.version());
        let criterion = self.settings.success.criterion();
        let mut all: Vec<EpisodeSummary> = Vec::new();
        let mut by_beats: BTreeMap<u32, Vec<EpisodeSummary>> = BTreeMap::new();
        let mut rows = String::new();
        for (path, reference) in &self.references {
            let evaluation = Evaluation {
                settings: &self.settings,
                hand: &HandSpec::Sim,
                audio: &AudioSpec::Sim,
                pace: Pace::Fast,
                reference,
                policy: (slot.current(), slot.version()),
                episodes: self.episodes,
                rig_fit: self.rig_fit.as_ref(),
                fitted_calibration: None,
                track_plan: false,
                stop: stop.clone(),
            };
            let played = evaluation
                .training_rig(self.rig_seed, episodes_played, &Unobserved, &mut Vec::new())
                .with_context(|| format!("the held-out reference {}", path.display()))?;
            let summary = TapSummary::of(&played, &criterion);
            let beats = reference.beat_count() as u32;
            let _ = writeln!(
                rows,
                "{episodes_played},{},{},{beats},{},{:.4},{},{:.3}",
                slot.version(),
                csv_cell(&reference_name(path)),
                played.len(),
                summary.success_rate,
                summary
                    .attack_error_ms
                    .map_or_else(String::new, |ms| format!("{ms:.3}")),
                summary.peak_error_db
            );
            by_beats.entry(beats).or_default().extend(&played);
            all.extend(played);
        }
        let mut file = std::fs::OpenOptions::new()
            .append(true)
            .open(&self.csv_path)
            .with_context(|| format!("opening {}", self.csv_path.display()))?;
        file.write_all(rows.as_bytes())
            .with_context(|| format!("writing {}", self.csv_path.display()))?;
        Ok(CheckResult {
            policy_version: slot.version(),
            episodes_played,
            overall: TapSummary::of(&all, &criterion),
            by_beats: by_beats
                .into_iter()
                .map(|(beats, played)| (beats, TapSummary::of(&played, &criterion)))
                .collect(),
        })
    }
}

/// The file name of `path`, or the whole path where it has none.
fn reference_name(path: &Path) -> String {
    path.file_name().map_or_else(
        || path.display().to_string(),
        |name| name.to_string_lossy().into_owned(),
    )
}

/// `text` as a CSV cell: quoted (RFC 4180) where it holds a comma, a quote or a line break.
fn csv_cell(text: &str) -> String {
    if text.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_owned()
    }
}

/// The evaluation's observer in a check: the check reports its own line.
struct Unobserved;

impl EvaluationObserver for Unobserved {
    fn before_episode(&self, _index: usize) -> anyhow::Result<bool> {
        Ok(true)
    }

    fn episode(&self, _rig: &RigSession, _report: &EpisodeReport) -> anyhow::Result<()> {
        Ok(())
    }

    fn note(&self, _line: &str) {}
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(every_versions: u64) -> HeldOutCheck {
        let dir = tempfile::tempdir().unwrap();
        HeldOutCheck::new(
            &Settings::default(),
            (&HandSpec::Sim, &AudioSpec::Sim),
            1,
            Vec::new(),
            (every_versions, 1),
            dir.path(),
        )
        .unwrap()
    }

    #[test]
    fn a_check_is_due_for_the_first_trained_policy_then_every_k_versions() {
        let mut sut = check(3);
        assert!(!sut.is_due(0), "untrained weights are never judged");
        assert!(sut.is_due(2));
        sut.last_checked = Some(2);
        assert!(!sut.is_due(4));
        assert!(sut.is_due(5));
    }

    #[test]
    fn a_real_hand_or_microphone_has_no_simulated_copy_to_check_on() {
        let dir = tempfile::tempdir().unwrap();
        let serial = HandSpec::Serial {
            port_path: "/dev/ttyUSB0".to_owned(),
        };
        let err = HeldOutCheck::new(
            &Settings::default(),
            (&serial, &AudioSpec::Sim),
            1,
            Vec::new(),
            (1, 1),
            dir.path(),
        )
        .unwrap_err();
        assert!(format!("{err}").contains("simulated copy"), "{err}");
    }

    #[test]
    fn reference_names_with_commas_are_quoted() {
        assert_eq!(csv_cell("a.wav"), "a.wav");
        assert_eq!(csv_cell("a,\"b\".wav"), "\"a,\"\"b\"\".wav\"");
    }
}
