//! The figures an evaluation reports: [`TapSummary`] (the means over one rig's episodes),
//! [`EpisodeRow`] (one episode, a line of `tap --jsonl`) and [`TapReport`] (the training rig's
//! means and the held-out rigs', `tap --json`).

use shared::msg::{EpisodeSummary, SuccessCriterion};

use super::held_out::HeldOut;

/// Means over the episodes of one rig.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TapSummary {
    /// Share of successful episodes.
    pub success_rate: f64,
    /// Share of episodes with the right beat count.
    pub beat_count_accuracy: f64,
    /// Mean of the episodes' librosa onset errors (ms), over the episodes where one matched.
    pub onset_error_ms: Option<f64>,
    /// Mean of the episodes' attack errors, timed to the sample (ms), over the episodes where
    /// one matched.
    pub attack_error_ms: Option<f64>,
    /// Mean magnitude of the peak level error (dB).
    pub peak_error_db: f64,
    /// Mean normalised DTW distance of the onset envelopes.
    pub dtw_norm: f64,
}

impl TapSummary {
    /// The means over `episodes`, judged by `criterion` (all zero, no errors, when there are
    /// none).
    pub fn of(episodes: &[EpisodeSummary], criterion: &SuccessCriterion) -> Self {
        let n = episodes.len().max(1) as f64;
        let share = |pred: &dyn Fn(&EpisodeSummary) -> bool| {
            episodes.iter().filter(|e| pred(e)).count() as f64 / n
        };
        let mean = |value: &dyn Fn(&EpisodeSummary) -> f32| {
            episodes.iter().map(|e| f64::from(value(e))).sum::<f64>() / n
        };
        let finite_mean = |value: &dyn Fn(&EpisodeSummary) -> f32| {
            let finite: Vec<f64> = episodes
                .iter()
                .map(|e| f64::from(value(e)))
                .filter(|v| v.is_finite())
                .collect();
            (!finite.is_empty()).then(|| finite.iter().sum::<f64>() / finite.len() as f64)
        };
        Self {
            success_rate: share(&|e| e.judge(criterion).success),
            beat_count_accuracy: share(&|e| e.judge(criterion).beat_count_ok),
            onset_error_ms: finite_mean(&|e| e.onset_error_ms),
            attack_error_ms: finite_mean(&|e| e.attack_error_ms),
            peak_error_db: mean(&|e| e.peak_error_db.abs()),
            dtw_norm: mean(&|e| e.dtw_norm),
        }
    }
}

/// One evaluation episode's figures, a line of `tap --jsonl`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct EpisodeRow {
    /// Seed of the rig it was played on.
    pub rig_seed: u64,
    /// Episode number of the run.
    pub episode: u32,
    /// Beats heard.
    pub beat_count: u32,
    /// Beats of the reference.
    pub reference_beat_count: u32,
    /// Mean absolute error of the matched librosa onsets (ms); `null` when none matched.
    pub onset_error_ms: Option<f32>,
    /// Mean absolute error of the matched attacks, timed to the sample (ms); `null` when none
    /// matched.
    pub attack_error_ms: Option<f32>,
    /// Peak level minus the reference's (dB).
    pub peak_error_db: f32,
    /// Normalised DTW distance of the onset envelopes.
    pub dtw_norm: f32,
    /// Judged a success by the run's criterion.
    pub success: bool,
}

impl EpisodeRow {
    /// The row of `summary`, played on the rig of `rig_seed` and judged by `criterion`.
    pub fn of(summary: &EpisodeSummary, rig_seed: u64, criterion: &SuccessCriterion) -> Self {
        let finite = |v: f32| v.is_finite().then_some(v);
        Self {
            rig_seed,
            episode: summary.episode,
            beat_count: summary.beat_count,
            reference_beat_count: summary.reference_beat_count,
            onset_error_ms: finite(summary.onset_error_ms),
            attack_error_ms: finite(summary.attack_error_ms),
            peak_error_db: summary.peak_error_db,
            dtw_norm: summary.dtw_norm,
            success: summary.judge(criterion).success,
        }
    }
}

/// What `tap --fine-tune` played before judging, in `tap --json`'s `fine_tune`.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FineTuneSummary {
    /// Episodes the hand played, probes and demonstrations included.
    pub episodes: u64,
    /// Of those, episodes the fine-tuned policy played.
    pub policy_episodes: u64,
    /// Version of the fine-tuned policy.
    pub policy_version: u64,
    /// Where the fine-tuned policy is.
    pub policy: std::path::PathBuf,
    /// A `plan_offset` policy's fine-tune: the plan its probes fitted.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plan: Option<FittedPlan>,
}

/// The plan a `plan_offset` policy's fine-tune fitted, in `tap --json`'s `fine_tune.plan`.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FittedPlan {
    /// Probes played.
    pub probes: u64,
    /// The last two probes matched the reference.
    pub calibrated: bool,
    /// Each stroke's start (s).
    pub starts_s: Vec<f64>,
    /// Each stroke's ramp speed (rad/s).
    pub speeds_rad_s: Vec<f64>,
}

/// What `tap` reports: the training rig, and the held-out rigs when asked for.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TapReport {
    /// The means on the training rig.
    #[serde(flatten)]
    pub training_rig: TapSummary,
    /// The held-out rigs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub held_out: Option<HeldOut>,
    /// What the fine-tune before them played (`tap --fine-tune`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fine_tune: Option<FineTuneSummary>,
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;
    use crate::evaluation::held_out::HeldOutRig;

    fn episode(beats: u32, onset_error_ms: f32, peak_error_db: f32, dtw: f32) -> EpisodeSummary {
        EpisodeSummary {
            beat_count: beats,
            reference_beat_count: 1,
            onset_error_ms,
            attack_error_ms: onset_error_ms,
            peak_error_db,
            dtw_norm: dtw,
            ..EpisodeSummary::default()
        }
    }

    #[test]
    fn the_summary_averages_the_episodes() {
        let sut = TapSummary::of(
            &[
                episode(1, 2.0, -1.0, 0.5),
                episode(1, f32::NAN, 3.0, 1.5),
                episode(2, 4.0, 0.0, 1.0),
                episode(1, 3.0, 0.5, 1.0),
            ],
            &SuccessCriterion::SOUNDTAP,
        );
        assert_eq!(sut.success_rate, 0.5);
        assert_eq!(sut.beat_count_accuracy, 0.75);
        assert_eq!(sut.onset_error_ms, Some(3.0));
        assert_eq!(sut.attack_error_ms, Some(3.0));
        assert_eq!(sut.peak_error_db, 1.125);
        assert_eq!(sut.dtw_norm, 1.0);
    }

    #[test]
    fn an_episode_row_carries_its_figures_and_judgement() {
        let sut = EpisodeRow::of(&episode(1, 3.0, 1.5, 0.4), 7, &SuccessCriterion::SOUNDTAP);
        let value: serde_json::Value = serde_json::to_value(sut).unwrap();
        assert_eq!(value["success"], true);
        assert_eq!(value["rig_seed"], 7);
        assert_eq!(value["beat_count"], 1);
        assert_eq!(value["attack_error_ms"], 3.0);
        let unmatched = EpisodeRow::of(
            &episode(1, f32::NAN, 0.0, 0.5),
            7,
            &SuccessCriterion::SOUNDTAP,
        );
        let value = serde_json::to_value(unmatched).unwrap();
        assert!(value["onset_error_ms"].is_null());
        assert!(value["attack_error_ms"].is_null());
    }

    #[test]
    fn the_json_line_holds_the_training_rigs_means_and_the_held_out_rigs_apart() {
        let episode = EpisodeSummary {
            beat_count: 1,
            reference_beat_count: 1,
            onset_error_ms: f32::NAN,
            attack_error_ms: 2.0,
            ..EpisodeSummary::default()
        };
        let summary = TapSummary::of(&[episode], &SuccessCriterion::SOUNDTAP);
        let report = TapReport {
            training_rig: summary,
            held_out: None,
            fine_tune: None,
        };
        let value: serde_json::Value = serde_json::to_value(&report).unwrap();
        let mut keys: Vec<&str> = value
            .as_object()
            .unwrap()
            .keys()
            .map(String::as_str)
            .collect();
        keys.sort_unstable();
        assert_eq!(
            keys,
            [
                "attack_error_ms",
                "beat_count_accuracy",
                "dtw_norm",
                "onset_error_ms",
                "peak_error_db",
                "success_rate"
            ]
        );
        assert!(value["onset_error_ms"].is_null());
        let with_held_out = TapReport {
            held_out: Some(HeldOut {
                summary,
                rigs: BTreeMap::from([(
                    10_000,
                    HeldOutRig {
                        full_speed_peak_error_db: 3.0,
                        summary,
                    },
                )]),
                unreachable: BTreeMap::from([(10_001, -6.5)]),
            }),
            ..report
        };
        let value: serde_json::Value = serde_json::to_value(&with_held_out).unwrap();
        assert_eq!(value["held_out"]["attack_error_ms"], 2.0);
        assert_eq!(
            value["held_out"]["rigs"]["10000"]["full_speed_peak_error_db"],
            3.0
        );
        assert_eq!(value["held_out"]["unreachable"]["10001"], -6.5);
    }
}
