//! What a training run is set up from: [`TrainOptions`] (the command's options, resolved) and
//! the pieces [`super::launch`] wires from them: the controller's first policy
//! ([`initial_policy`], in a slot of [`initial_layout`]), the publisher thread's configuration
//! ([`publisher_config`]), the run's [`TrainingPlan`] ([`training_plan`]) and the real-time
//! request ([`enter_realtime`]). [`check_playable`] refuses a reference the hand cannot play,
//! before `train` or `tap` starts; [`check_references`] refuses a warm start across several.
//!
//! # The initial policy
//! A policy file is played from the first episode. Its layout must be the settings' (the
//! learner's weights follow the settings), else the run is refused naming both layouts.
//! Otherwise the slot holds untrained weights of [`initial_layout`] at version 0, which are
//! never played: the controller plays the warm start's script until the clone arrives, or
//! nothing (the finger at rest) until the learner's first policy does.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use shared::config::Settings;
use shared::features::SAMPLE_RATE_HZ;
use shared::msg::WeightsOrigin;
use shared::policy::{PolicyFile, PolicyLayout, PolicyWeights};
use shared::reference::ReferenceTap;

use super::warm_start::WarmStart;
use super::{LearnerPace, TrainingObserver, TrainingPlan};
use crate::evaluation::reach::out_of_reach;
use crate::ipc::publisher::PublisherConfig;
use crate::policy_slot::PolicySlot;
use crate::realtime::{RealtimeWarning, lock_memory, set_fifo_priority};
use crate::rig::{AudioSpec, HandSpec, Pace};
use crate::score::aim::ReferenceAim;
use crate::score::attack::measure_strokes;
use crate::sim::generated::BeatRules;
use crate::warm_start::{CalibrationError, Calibrator, RigFit};

/// The reference played when none is given: the project's synthesised human single tap
/// (`references/single_tap.wav`).
pub const BUNDLED_REFERENCE: &[u8] = include_bytes!("../../../references/single_tap.wav");

/// Refuses `reference` where the hand of `hand` cannot play its beats, as far as it can tell
/// before playing (`sim::generated::BeatRules::for_hand`): on the simulated hand, a first beat
/// before the finger can reach the pad, a gap shorter than its stroke or a last beat without
/// time to ring out; on a real hand, only the last. The error names the beat and the rule.
/// Each beat is timed by its attack, to the sample ([`measure_strokes`]), not by librosa's
/// 11.6 ms onset frame, which lags the attack by up to a frame.
pub fn check_playable(
    reference: &ReferenceTap,
    settings: &Settings,
    hand: &HandSpec,
) -> anyhow::Result<()> {
    let attacks_s: Vec<f64> = measure_strokes(
        reference.samples(),
        SAMPLE_RATE_HZ,
        reference.beat_times_s(),
    )
    .iter()
    .map(|stroke| stroke.attack_s)
    .collect();
    BeatRules::for_hand(settings, *hand == HandSpec::Sim)
        .check_attacks(&attacks_s)
        .context("the hand cannot play this reference")
}

/// `SCHED_FIFO` priority of the loop thread in real-time mode ([`enter_realtime`]).
pub const REALTIME_PRIORITY: i32 = 80;

/// Longest wait for the learner's next policy (ns): an update or a clone takes seconds here,
/// so a minute means the learner is gone.
pub const LEARNER_TIMEOUT_NS: u64 = 60_000_000_000;

/// What a training run is asked for.
#[derive(Debug, Clone)]
pub struct TrainOptions {
    /// The run's settings, validated.
    pub settings: Settings,
    /// Episodes to play, probes and demonstrations included (none: until stopped).
    pub episodes: Option<u64>,
    /// The reference tap to imitate (WAV; none: [`BUNDLED_REFERENCE`]).
    pub reference: Option<PathBuf>,
    /// More reference WAVs, played in turn after `reference`, one per episode, to train one
    /// policy across them (`train --references`; see [`super::session`]). No warm start runs
    /// with them: its script fits one reference ([`check_references`]).
    pub further_references: Vec<PathBuf>,
    /// Seed of the simulated world and the action sampling.
    pub seed: u64,
    /// Run directory for the settings, the reference and the episode log (none:
    /// `runs/<UTC date-time>-train`).
    pub run_dir: Option<PathBuf>,
    /// The hand.
    pub hand: HandSpec,
    /// The microphone.
    pub audio: AudioSpec,
    /// How fast a simulated rig runs.
    pub pace: Pace,
    /// A policy file to start from, played from the first episode (no warm start, unless
    /// `warm_start.labelled_episodes` asks it for labelled episodes).
    pub policy: Option<PathBuf>,
    /// Wait for the learner between rollouts ([`LearnerPace::Lockstep`]).
    pub lockstep: bool,
    /// The rig's models from an earlier calibration on it, which the warm start starts from.
    pub rig_fit: Option<RigFit>,
    /// References the run never trains on, played every few policy versions
    /// ([`super::HeldOutCheck`]; `train --held-out-references`).
    pub held_out: Option<HeldOutOptions>,
}

/// What a run's held-out check plays ([`super::HeldOutCheck`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HeldOutOptions {
    /// The held-out reference WAVs, none of them a training reference.
    pub references: Vec<PathBuf>,
    /// Policy versions between two checks.
    pub every_versions: u64,
    /// Episodes per reference and check.
    pub episodes: u64,
}

/// Refuses further references where the warm start would run: it fits its script, and clones
/// it, for one reference. A run across references starts from a policy file (with
/// `warm_start.labelled_episodes = 0`) or from the learner's first policy
/// (`warm_start.enabled = false`).
pub fn check_references(options: &TrainOptions) -> anyhow::Result<()> {
    let warm = &options.settings.warm_start;
    let warm_start_runs = warm.enabled && (options.policy.is_none() || warm.labelled_episodes > 0);
    if !options.further_references.is_empty() && warm_start_runs {
        bail!(
            "a run across {} references has no warm start, which fits its script to one \
             reference: start from a policy file (--policy, with warm_start.labelled_episodes = \
             0) or set warm_start.enabled = false",
            options.further_references.len() + 1
        );
    }
    Ok(())
}

/// The policy layout of the controller's slot: the settings' observation and the learner's
/// actor (`ppo.hidden`, `ppo.activation`), so the learner's weights fit it.
pub fn initial_layout(settings: &Settings) -> PolicyLayout {
    settings.policy_layout()
}

/// The policy slot to start from: the policy file's weights and version, or untrained weights
/// of the settings' layout drawn from `seed` at version 0, which are never played (the run
/// waits for the learner's).
pub fn initial_policy(
    policy_file: Option<&Path>,
    settings: &Settings,
    seed: u64,
) -> anyhow::Result<PolicySlot> {
    match policy_file {
        Some(path) => {
            let file =
                PolicyFile::load_expecting(path, &initial_layout(settings)).with_context(|| {
                    format!(
                        "loading the policy {}: the learner trains the settings' actor \
                         (`ppo.hidden`, `ppo.activation`, the observation) and the controller \
                         would refuse its weights; give the settings the policy was trained with",
                        path.display()
                    )
                })?;
            Ok(PolicySlot::new(
                file.weights,
                file.weights_version,
                WeightsOrigin::Update,
            ))
        }
        None => Ok(PolicySlot::new(
            PolicyWeights::initial(initial_layout(settings), seed)?,
            0,
            WeightsOrigin::Initial,
        )),
    }
}

/// The publisher thread's configuration for `settings`, writing `episode_log` if given.
pub fn publisher_config(settings: &Settings, episode_log: Option<PathBuf>) -> PublisherConfig {
    let ipc_settings = &settings.ipc;
    let n_steps = settings.control.steps_per_episode() as usize;
    let buffer = ipc_settings.transitions_buffer_len as usize;
    PublisherConfig {
        prefix: ipc_settings.service_prefix.clone(),
        node_name: "rt-controller".to_owned(),
        queue_capacity: 2 * (buffer + buffer / n_steps.max(1) + 2),
        transitions_buffer: buffer,
        heartbeat_period_ns: u64::from(ipc_settings.heartbeat_period_ms) * 1_000_000,
        episode_log,
    }
}

/// The run's plan: its budget, its pace with the learner and its warm start
/// (`warm_start.enabled`, unless a policy file gives weights to start from and no labelled
/// episodes are asked of it; a reference the script cannot be fitted to is told to `observer`
/// and skipped).
pub fn training_plan(
    options: &TrainOptions,
    reference: &ReferenceTap,
    aim: &ReferenceAim,
    observer: &dyn TrainingObserver,
) -> anyhow::Result<TrainingPlan> {
    let settings = &options.settings;
    let policy_without_labels =
        options.policy.is_some() && settings.warm_start.labelled_episodes == 0;
    let warm_start = if !settings.warm_start.enabled || policy_without_labels {
        None
    } else {
        let criterion = settings.success.criterion();
        match Calibrator::new(reference, aim, &settings.control, criterion) {
            Ok(calibrator) => Some(WarmStart {
                calibrator: match &options.rig_fit {
                    Some(fit) => {
                        if let Some(short_db) = calibrator.short_by_fit_db(fit) {
                            observer.note(&format!(
                                "warm start: {}",
                                out_of_reach(
                                    short_db,
                                    "by the rig fit, a stroke at the velocity limit"
                                )
                            ));
                        }
                        calibrator.starting_from(fit)
                    }
                    None => calibrator,
                },
                settings: settings.warm_start.clone(),
            }),
            Err(CalibrationError::Features(e)) => {
                return Err(e).context("analysing the reference for the warm start");
            }
            Err(reason) => {
                observer.note(&format!("warm start skipped: {reason}"));
                None
            }
        }
    };
    Ok(TrainingPlan {
        episodes: options.episodes,
        pace: if options.lockstep {
            LearnerPace::Lockstep {
                rollout_steps: settings.ppo.n_steps as u64,
            }
        } else {
            LearnerPace::Free
        },
        warm_start,
        starts_from_policy_file: options.policy.is_some(),
        learner_timeout_ns: LEARNER_TIMEOUT_NS,
        held_out: None,
    })
}

/// Asks for `SCHED_FIFO` at [`REALTIME_PRIORITY`] for the calling thread and for locked
/// memory; returns what the system refused.
pub fn enter_realtime() -> Vec<RealtimeWarning> {
    [
        set_fifo_priority(REALTIME_PRIORITY).err(),
        lock_memory().err(),
    ]
    .into_iter()
    .flatten()
    .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::generated::GeneratedBeat;
    use crate::sim::reference::{synthesize_beats, to_float};

    /// A reference of beats at `times_s`, as loaded for `settings`' episode.
    fn reference_at(times_s: &[f64], settings: &Settings) -> ReferenceTap {
        let beats: Vec<GeneratedBeat> = times_s.iter().copied().map(GeneratedBeat::firm).collect();
        let samples = to_float(&synthesize_beats(&beats, 1));
        let control = &settings.control;
        ReferenceTap::from_samples(&samples, control.control_hz, control.episode_duration_s)
            .unwrap()
    }

    #[test]
    fn a_double_faster_than_the_simulated_stroke_is_refused_but_a_real_hand_may_try_it() {
        let settings = Settings::default();
        let fast = reference_at(&[0.25, 0.34], &settings);
        assert_eq!(fast.beat_count(), 2);
        let err = check_playable(&fast, &settings, &HandSpec::Sim).unwrap_err();
        let text = format!("{err:#}");
        assert!(text.contains("beat 2") && text.contains("stroke"), "{text}");
        let serial = HandSpec::Serial {
            port_path: "/dev/ttyUSB0".to_owned(),
        };
        check_playable(&fast, &settings, &serial).unwrap();
        check_playable(
            &reference_at(&[0.25, 0.6], &settings),
            &settings,
            &HandSpec::Sim,
        )
        .unwrap();
    }

    #[test]
    fn beats_drawn_at_the_limits_are_timed_by_their_attacks_not_by_their_onset_frames() {
        let settings = Settings::default();
        let rules = BeatRules::new(&settings);
        let last_s = rules.last_onset_max_s - 0.002;
        let times_s = [
            last_s - 2.0 * (rules.stroke_s + 0.002),
            last_s - rules.stroke_s - 0.002,
            last_s,
        ];
        let edge = reference_at(&times_s, &settings);
        assert_eq!(edge.beat_count(), 3);
        let frame_lag_s = edge
            .beat_times_s()
            .iter()
            .zip(times_s)
            .map(|(onset_s, time_s)| onset_s - time_s)
            .fold(f64::MIN, f64::max);
        assert!(frame_lag_s > 0.002, "onset frames lag by {frame_lag_s} s");
        check_playable(&edge, &settings, &HandSpec::Sim).unwrap();
    }

    #[test]
    fn drawn_beats_rendered_stay_playable_at_the_rules_limits() {
        let settings = Settings::default();
        let rules = BeatRules::new(&settings);
        let control = &settings.control;
        // Seeds whose last drawn attack sat within a millisecond of the ring-out limit.
        for seed in [31108, 31114, 31120, 31128, 31175] {
            let beats = rules.draw(&settings.generator, 3, seed).unwrap();
            let samples = to_float(&synthesize_beats(&beats, seed));
            let reference = ReferenceTap::from_samples(
                &samples,
                control.control_hz,
                control.episode_duration_s,
            )
            .unwrap();
            check_playable(&reference, &settings, &HandSpec::Sim)
                .unwrap_or_else(|err| panic!("seed {seed}: {err:#}"));
        }
    }

    #[test]
    fn a_beat_too_late_to_ring_out_is_refused_on_any_hand() {
        let settings = Settings::default();
        let late = reference_at(&[0.3, 0.92], &settings);
        let serial = HandSpec::Serial {
            port_path: "/dev/ttyUSB0".to_owned(),
        };
        let err = check_playable(&late, &settings, &serial).unwrap_err();
        assert!(format!("{err:#}").contains("ring out"), "{err:#}");
    }
}
