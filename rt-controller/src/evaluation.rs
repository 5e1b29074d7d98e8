//! Judging a trained policy on a rig: [`Evaluation`] opens a session per rig (the training rig
//! as training left it, or a held-out one), checks that a rig can make the reference's level
//! ([`Evaluation::reach`]) and plays deterministic episodes; [`TapSummary`] and [`EpisodeRow`]
//! are the figures.
//!
//! # Fresh noise
//! A simulated rig draws every evaluation episode's noise from streams no training episode
//! uses (`SimWorld::use_evaluation_noise`), so a policy is never judged on the noise it was
//! trained on.
//!
//! # Held-out rigs
//! [`held_out_seeds`] gives drawn rigs (`sim.draw_rig`) of seeds from [`HELD_OUT_FIRST_SEED`]
//! on, skipping the seed the policy was trained on (the policy file records it). A rig counts
//! only when it can make the reference's level: one probe, the scripted tap at the velocity
//! limit, must come within `success.peak_error_db_max` of the reference's peak as the rig hears
//! it. A rig that cannot is reported and replaced by the next seed; at most
//! [`HELD_OUT_MAX_TRIES`] seeds are tried per rig asked for.

use anyhow::Context;
use shared::config::{ControlSettings, Settings};
use shared::msg::{EpisodeSummary, SuccessCriterion, WeightsOrigin};
use shared::policy::{ActionMode, PolicyWeights};
use shared::reference::ReferenceTap;

use crate::clock::MonotonicClock;
use crate::control::{EpisodeReport, LoopConfig, ScriptedEpisode};
use crate::ipc::publisher::Outbox;
use crate::policy_slot::PolicySlot;
use crate::rig::{AudioSpec, HandSpec, Pace, Rig};
use crate::script::ScriptedTap;
use crate::shutdown::StopFlag;
use crate::training::{Played, Session, reference_heard_on};

/// First seed of the held-out rigs.
pub const HELD_OUT_FIRST_SEED: u64 = 10_000;

/// Seeds tried per held-out rig asked for before giving up on finding one that reaches the
/// reference's level.
pub const HELD_OUT_MAX_TRIES: u64 = 4;

/// Start of the reach probe's stroke (s): its tap sounds well inside the episode.
const REACH_PROBE_START_S: f64 = 0.2;

/// The seeds of held-out rigs, in order: from [`HELD_OUT_FIRST_SEED`] on, without
/// `training_seed`.
pub fn held_out_seeds(training_seed: Option<u64>) -> impl Iterator<Item = u64> {
    (HELD_OUT_FIRST_SEED..).filter(move |&seed| Some(seed) != training_seed)
}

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

/// How loud a rig's full-speed tap is against the reference it hears.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reach {
    /// Peak of the full-speed probe minus the reference's (dB).
    pub full_speed_peak_error_db: f32,
    /// The probe came within the success bound of the reference's peak, or louder.
    pub reachable: bool,
}

/// The devices and settings an evaluation opens its sessions with.
#[derive(Debug, Clone)]
pub struct Evaluation<'a> {
    /// The settings the policy was trained with.
    pub settings: &'a Settings,
    /// The hand.
    pub hand: &'a HandSpec,
    /// The microphone.
    pub audio: &'a AudioSpec,
    /// The simulated rig's pace.
    pub pace: Pace,
    /// The reference as loaded, before a rig hears it.
    pub reference: &'a ReferenceTap,
    /// The policy and its version.
    pub policy: (&'a PolicyWeights, u64),
    /// Ends the evaluation early.
    pub stop: StopFlag,
}

/// A session on one rig, with what its simulated part did to the reference.
#[derive(Debug)]
pub struct RigSession {
    /// The started session.
    pub session: Session,
    /// The outbox its episodes go to (detached: nothing is published).
    pub outbox: Outbox,
    /// How far the simulated rig moved the reference's level (dB), if it did.
    pub heard_offset_db: Option<f64>,
}

impl Evaluation<'_> {
    /// A session on the rig of `seed` (drawn when `draw_rig`), moved on by `after_episodes`
    /// played episodes, with evaluation noise, playing the policy's mean action.
    pub fn session_on(
        &self,
        seed: u64,
        draw_rig: bool,
        after_episodes: u64,
    ) -> anyhow::Result<RigSession> {
        let mut settings = self.settings.clone();
        settings.sim.draw_rig |= draw_rig;
        let rig = Rig::build(self.hand, self.audio, self.pace, &settings, seed)?;
        if let Some(world) = &rig.world {
            world.skip_episodes(after_episodes);
            world.use_evaluation_noise();
        }
        let (reference, heard_offset_db) =
            reference_heard_on(&rig, &settings, self.reference.clone())?;
        let config = LoopConfig::from_settings(
            &settings,
            &reference,
            MonotonicClock::read_ns(),
            seed,
            ActionMode::Deterministic,
        )?
        .with_rig_seed(rig.world.as_ref().map(|_| seed));
        let outbox = Outbox::detached(config.n_steps as usize + 2);
        let (weights, version) = self.policy;
        let policy = PolicySlot::new(weights.clone(), version, WeightsOrigin::Update);
        let session = Session::start(
            rig,
            &settings,
            &reference,
            config,
            policy,
            outbox.clone(),
            self.stop.clone(),
        )?;
        Ok(RigSession {
            session,
            outbox,
            heard_offset_db,
        })
    }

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
        demonstration: false,
    }
}

/// Plays one episode on `rig`, retrying failed resets; `None` when a stop came first.
pub fn play_one(rig: &mut RigSession) -> anyhow::Result<Option<EpisodeReport>> {
    loop {
        match rig
            .session
            .play(None)
            .context("playing an evaluation episode")?
        {
            Played::Episode(report) => {
                while rig.outbox.queue().pop().is_some() {}
                return Ok((!report.stopped).then_some(report));
            }
            Played::ResetFailed(failure) => eprintln!("reset failed: {failure}; trying again"),
            Played::Stopped => return Ok(None),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::script::TapKind;
    use crate::sim::reference::synthesize;

    /// The bundled-style single tap, as loaded.
    fn single_tap(settings: &Settings) -> ReferenceTap {
        let samples: Vec<f32> = synthesize(TapKind::Single, 1)
            .iter()
            .map(|&x| f32::from(x) / 32768.0)
            .collect();
        let control = &settings.control;
        ReferenceTap::from_samples(&samples, control.control_hz, control.episode_duration_s)
            .unwrap()
    }

    /// The samples the microphone heard in the full-speed probe, the first episode of `rig`.
    fn probe_clip(mut rig: RigSession, control: &ControlSettings) -> Vec<f32> {
        rig.session
            .control
            .set_script(Some(full_speed_probe(control)));
        play_one(&mut rig).unwrap().unwrap();
        let clip = rig.session.control.clip().episode_samples().to_vec();
        rig.session.shutdown().unwrap();
        clip
    }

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
    fn held_out_seeds_skip_the_training_seed() {
        let seeds: Vec<u64> = held_out_seeds(Some(HELD_OUT_FIRST_SEED + 1))
            .take(3)
            .collect();
        assert_eq!(
            seeds,
            [
                HELD_OUT_FIRST_SEED,
                HELD_OUT_FIRST_SEED + 2,
                HELD_OUT_FIRST_SEED + 3
            ]
        );
    }

    #[test]
    fn the_reach_probe_is_one_stroke_to_the_upper_limit_at_the_velocity_limit() {
        let control = ControlSettings::default();
        let sut = full_speed_probe(&control).script;
        assert_eq!(sut.strokes, 1);
        assert_eq!(sut.speeds_rad_s[0], control.velocity_limit_rad_s);
        assert_eq!(sut.reach_rad, control.angle_max_rad);
        assert_eq!(sut.rest_rad, control.rest_angle_rad);
    }

    #[test]
    fn evaluation_episodes_hear_other_noise_than_the_training_episodes_of_the_same_rig() {
        let settings = Settings::default();
        let reference = single_tap(&settings);
        let weights = PolicyWeights::initial(
            crate::training::setup::initial_layout(&settings),
            settings.ppo.seed,
        )
        .unwrap();
        let evaluation = Evaluation {
            settings: &settings,
            hand: &HandSpec::Sim,
            audio: &AudioSpec::Sim,
            pace: Pace::Fast,
            reference: &reference,
            policy: (&weights, 1),
            stop: StopFlag::new(),
        };
        let seed = 1;
        let evaluated = probe_clip(
            evaluation.session_on(seed, false, 0).unwrap(),
            &settings.control,
        );
        // The same rig and episode, started as training starts it: the training noise streams.
        let rig = Rig::build(&HandSpec::Sim, &AudioSpec::Sim, Pace::Fast, &settings, seed).unwrap();
        let (heard, _) = reference_heard_on(&rig, &settings, reference.clone()).unwrap();
        let config = LoopConfig::from_settings(
            &settings,
            &heard,
            MonotonicClock::read_ns(),
            seed,
            ActionMode::Deterministic,
        )
        .unwrap();
        let outbox = Outbox::detached(config.n_steps as usize + 2);
        let session = Session::start(
            rig,
            &settings,
            &heard,
            config,
            PolicySlot::new(weights.clone(), 1, WeightsOrigin::Update),
            outbox.clone(),
            StopFlag::new(),
        )
        .unwrap();
        let trained = probe_clip(
            RigSession {
                session,
                outbox,
                heard_offset_db: None,
            },
            &settings.control,
        );
        assert!(evaluated.iter().any(|&x| x != 0.0), "the probe is heard");
        // A rig replays its streams exactly, so the difference is the streams' and nothing else.
        let evaluated_again = probe_clip(
            evaluation.session_on(seed, false, 0).unwrap(),
            &settings.control,
        );
        assert_eq!(evaluated, evaluated_again);
        assert_eq!(evaluated.len(), trained.len());
        let differing = evaluated
            .iter()
            .zip(&trained)
            .filter(|(a, b)| a != b)
            .count();
        assert!(
            differing > evaluated.len() / 2,
            "evaluation replays training noise: {differing} of {} samples differ",
            evaluated.len()
        );
    }
}
