//! A training run launched from [`TrainOptions`], in steps, so a command can say what the run
//! does between them (the rig it opened, the services it publishes on):
//!
//! | step | gives | does |
//! | --- | --- | --- |
//! | [`PreparedRun::prepare`] | [`PreparedRun`] | creates the run directory, writes the settings, the provenance and the reference into it ([`RunDir`]), loads the reference, the first policy ([`initial_policy`]) and the rig, and moves the reference to the level the rig hears it at ([`reference_heard_on`], written over the run's copy); the same for each further reference (`reference-<n>.wav`, as heard); loads the held-out references ([`HeldOutCheck`]) |
//! | [`PreparedRun::connect`] | [`ConnectedRun`] | starts the publisher thread (iceoryx2 services under the prefix, the episode log in the run directory), opens the weights subscriber, builds the loop configuration |
//! | [`ConnectedRun::start`] | [`StartedRun`] | starts the loop on the rig ([`Session::start`]) |
//! | [`StartedRun::train`] | [`TrainSummary`] | plays the run ([`super::train`], by [`training_plan`]), shuts the hand down, stops the publisher and writes a finished calibration's rig fit into the run directory |

use std::path::{Path, PathBuf};

use anyhow::Context;
use iceoryx2::prelude::{LogLevel, ipc, set_log_level};
use shared::config::Settings;
use shared::policy::ActionMode;
use shared::reference::ReferenceTap;

use super::run_dir::RunDir;
use super::setup::{
    BUNDLED_REFERENCE, TrainOptions, check_playable, check_references, initial_policy,
    publisher_config, training_plan,
};
use super::{
    HeldOutCheck, ScoredReference, Session, TrainSummary, TrainingObserver, TrainingPlan,
    reference_heard_on,
};
use crate::clock::{Clock, MonotonicClock, unix_time_s};
use crate::control::LoopConfig;
use crate::ipc::publisher::{Outbox, TransitionPublisher};
use crate::ipc::weights::WeightsSubscriber;
use crate::policy_slot::PolicySlot;
use crate::rig::{Rig, RigClock};
use crate::shutdown::StopFlag;
use crate::warm_start::RIG_FIT_FILE;

/// How often [`ConnectedRun::wait_for_learner`] looks for the learner's heartbeat (ns).
const LEARNER_POLL_NS: u64 = 10_000_000;

/// How a run loads a reference WAV for its settings' episode (the command's loader, which says
/// what it changed).
pub type LoadReference = dyn Fn(&Path, &Settings) -> anyhow::Result<ReferenceTap>;

/// A run with its files written, its first policy loaded and its rig open.
#[derive(Debug)]
pub struct PreparedRun {
    options: TrainOptions,
    run_dir: RunDir,
    reference: ReferenceTap,
    reference_path: PathBuf,
    further_references: Vec<ReferenceTap>,
    heard_offset_db: Option<f64>,
    policy: PolicySlot,
    rig: Rig,
    held_out: Option<HeldOutCheck>,
}

impl PreparedRun {
    /// Creates the run directory of `options`, writes the settings and the reference (loaded
    /// by `load_reference`) into it, loads the first policy and opens the rig.
    pub fn prepare(options: TrainOptions, load_reference: &LoadReference) -> anyhow::Result<Self> {
        let settings = &options.settings;
        check_references(&options)?;
        let run_dir = RunDir::create(
            &options
                .run_dir
                .clone()
                .unwrap_or_else(|| RunDir::default_path(unix_time_s(), "train")),
        )?;
        run_dir.write_settings(settings, options.seed)?;
        let (reference, reference_path) = match &options.reference {
            Some(path) => {
                let tap = load_reference(path, settings)?;
                let bytes =
                    std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
                run_dir.write_reference(&bytes)?;
                (tap, path.clone())
            }
            None => {
                let path = run_dir.write_reference(BUNDLED_REFERENCE)?;
                (load_reference(&path, settings)?, path)
            }
        };
        check_playable(&reference, settings, &options.hand)
            .with_context(|| format!("the reference {}", reference_path.display()))?;
        let further: Vec<ReferenceTap> = options
            .further_references
            .iter()
            .map(|path| {
                let tap = load_reference(path, settings)?;
                check_playable(&tap, settings, &options.hand)
                    .with_context(|| format!("the reference {}", path.display()))?;
                Ok(tap)
            })
            .collect::<anyhow::Result<_>>()?;
        let held_out = held_out_check(&options, &run_dir, load_reference)?;
        let policy = initial_policy(options.policy.as_deref(), settings, options.seed)?;
        let rig = Rig::build(
            &options.hand,
            &options.audio,
            options.pace,
            settings,
            options.seed,
        )?;
        let (reference, heard_offset_db) = reference_heard_on(&rig, settings, reference)?;
        if heard_offset_db.is_some() {
            run_dir.write_reference_samples(reference.samples())?;
        }
        let mut further_references = Vec::with_capacity(further.len());
        for (n, tap) in (1..).zip(further) {
            let (heard, _) = reference_heard_on(&rig, settings, tap)?;
            run_dir.write_further_reference(n, heard.samples())?;
            further_references.push(heard);
        }
        Ok(Self {
            options,
            run_dir,
            reference,
            reference_path,
            further_references,
            heard_offset_db,
            policy,
            rig,
            held_out,
        })
    }

    /// How far the reference's level was moved to the level the rig hears it at (dB), if it
    /// was ([`reference_heard_on`]).
    pub fn heard_offset_db(&self) -> Option<f64> {
        self.heard_offset_db
    }

    /// Starts the publisher thread, opens the weights subscriber and builds the loop
    /// configuration.
    pub fn connect(self) -> anyhow::Result<ConnectedRun> {
        let settings = &self.options.settings;
        // iceoryx2 warns on stdout when it runs without a config file, which is the normal case.
        set_log_level(LogLevel::Error);
        let prefix = settings.ipc.service_prefix.clone();
        let episode_log = self.run_dir.fresh_episode_log();
        let publisher = TransitionPublisher::spawn::<ipc::Service, _>(
            publisher_config(settings, Some(episode_log.clone())),
            self.rig.clock.clone(),
        )
        .with_context(|| format!("publishing under the service prefix {prefix:?}"))?;
        let weights = WeightsSubscriber::<ipc::Service>::open(
            "rt-controller-weights",
            &prefix,
            u64::from(settings.ipc.peer_timeout_ms) * 1_000_000,
        )
        .with_context(|| format!("subscribing to {prefix}/weights"))?;
        let config = LoopConfig::from_settings(
            settings,
            &self.reference,
            MonotonicClock::read_ns(),
            self.options.seed,
            ActionMode::Stochastic,
        )?
        .with_rig_seed(self.rig.world.as_ref().map(|_| self.options.seed));
        Ok(ConnectedRun {
            prepared: self,
            episode_log,
            publisher,
            weights,
            config,
        })
    }
}

/// The held-out check `options` ask for, its references loaded and checked playable, its rows
/// going to `run_dir`; a held-out reference that is also a training reference is refused.
fn held_out_check(
    options: &TrainOptions,
    run_dir: &RunDir,
    load_reference: &LoadReference,
) -> anyhow::Result<Option<HeldOutCheck>> {
    let Some(held_out) = &options.held_out else {
        return Ok(None);
    };
    let settings = &options.settings;
    let training: Vec<PathBuf> = options
        .reference
        .iter()
        .chain(&options.further_references)
        .filter_map(|path| path.canonicalize().ok())
        .collect();
    let mut references = Vec::with_capacity(held_out.references.len());
    for path in &held_out.references {
        if path
            .canonicalize()
            .is_ok_and(|canonical| training.contains(&canonical))
        {
            anyhow::bail!(
                "the held-out reference {} is also a training reference: a held-out check \
                 judges references the run never trains on",
                path.display()
            );
        }
        let tap = load_reference(path, settings)?;
        check_playable(&tap, settings, &options.hand)
            .with_context(|| format!("the held-out reference {}", path.display()))?;
        references.push((path.clone(), tap));
    }
    HeldOutCheck::new(
        settings,
        (&options.hand, &options.audio),
        options.seed,
        references,
        (held_out.every_versions, held_out.episodes),
        run_dir.path(),
    )
    .map(|check| Some(check.with_rig_fit(options.rig_fit)))
}

/// A prepared run with its publisher thread, weights subscriber and loop configuration.
#[derive(Debug)]
pub struct ConnectedRun {
    prepared: PreparedRun,
    episode_log: PathBuf,
    publisher: TransitionPublisher,
    weights: WeightsSubscriber<ipc::Service>,
    config: LoopConfig,
}

impl ConnectedRun {
    /// What the rig is, in words.
    pub fn rig_description(&self) -> &str {
        &self.prepared.rig.description
    }

    /// The clock the loop will run on.
    pub fn clock(&self) -> &RigClock {
        &self.prepared.rig.clock
    }

    /// The reference WAV the run imitates: as given, or the run directory's copy of the
    /// bundled one.
    pub fn reference_path(&self) -> &Path {
        &self.prepared.reference_path
    }

    /// How many references the run plays after the first, in turn ([`Session::add_references`]).
    pub fn further_reference_count(&self) -> usize {
        self.prepared.further_references.len()
    }

    /// The run directory.
    pub fn run_dir(&self) -> &Path {
        self.prepared.run_dir.path()
    }

    /// Waits until a learner's heartbeat arrives, so the learner subscribes before the first
    /// episode is published and misses none (weights it sends meanwhile go to the first policy's
    /// slot as any would); an error after `timeout_ns` of wall time; returns at once on `stop`.
    pub fn wait_for_learner(&mut self, stop: &StopFlag, timeout_ns: u64) -> anyhow::Result<()> {
        let give_up_ns = MonotonicClock::read_ns().saturating_add(timeout_ns);
        loop {
            let now_ns = MonotonicClock::read_ns();
            self.weights.poll(now_ns, &mut self.prepared.policy);
            if self.weights.learner_alive(now_ns) || stop.is_stop_requested() {
                return Ok(());
            }
            if now_ns >= give_up_ns {
                anyhow::bail!(
                    "no learner answered under the prefix {} within {} s",
                    self.prefix(),
                    timeout_ns / 1_000_000_000
                );
            }
            MonotonicClock.sleep_until_ns(now_ns.saturating_add(LEARNER_POLL_NS));
        }
    }

    /// The held-out check, if the run has one.
    pub fn held_out(&self) -> Option<&HeldOutCheck> {
        self.prepared.held_out.as_ref()
    }

    /// The iceoryx2 service prefix.
    pub fn prefix(&self) -> &str {
        &self.prepared.options.settings.ipc.service_prefix
    }

    /// The episode log the publisher writes.
    pub fn episode_log(&self) -> &Path {
        &self.episode_log
    }

    /// Starts the loop on the rig (hand connected and active, microphone running), stopping
    /// at `stop`; a loop that does not start stops the publisher.
    pub fn start(self, stop: StopFlag) -> anyhow::Result<StartedRun> {
        let Self {
            prepared,
            publisher,
            weights,
            config,
            ..
        } = self;
        let settings = &prepared.options.settings;
        let rig_fit = prepared.options.rig_fit.as_ref();
        let started = ScoredReference::new(
            settings,
            &prepared.reference,
            prepared.rig.audio.sample_rate_hz(),
            rig_fit,
        )
        .and_then(|scored| {
            Session::start(
                prepared.rig,
                settings,
                scored,
                config,
                prepared.policy,
                publisher.outbox(),
                stop,
            )
        })
        .and_then(|mut session| {
            session.add_references(settings, &prepared.further_references, rig_fit)?;
            Ok(session)
        });
        match started {
            Ok(session) => Ok(StartedRun {
                options: prepared.options,
                run_dir: prepared.run_dir,
                reference: prepared.reference,
                held_out: prepared.held_out,
                session,
                publisher,
                weights,
            }),
            Err(e) => {
                let _ = publisher.finish();
                Err(e)
            }
        }
    }
}

/// A run whose loop has started, ready to train.
#[derive(Debug)]
pub struct StartedRun {
    options: TrainOptions,
    run_dir: RunDir,
    reference: ReferenceTap,
    held_out: Option<HeldOutCheck>,
    session: Session,
    publisher: TransitionPublisher,
    weights: WeightsSubscriber<ipc::Service>,
}

impl StartedRun {
    /// The iceoryx2 service prefix.
    pub fn prefix(&self) -> &str {
        &self.options.settings.ipc.service_prefix
    }

    /// The publisher thread's queue: what it sent, who listens.
    pub fn outbox(&self) -> Outbox {
        self.publisher.outbox()
    }

    /// Plays the run, telling `observer`; then walks the finger to rest, leaves API mode,
    /// publishes what is queued and stops the publisher. The summary counts what the
    /// publisher sent and dropped. A finished calibration's rig fit is written to the run
    /// directory ([`RIG_FIT_FILE`]), and `observer` told where.
    pub fn train(mut self, observer: &dyn TrainingObserver) -> anyhow::Result<TrainSummary> {
        let held_out = self.held_out.take();
        let plan = training_plan(
            &self.options,
            &self.reference,
            self.session.reference_aim(),
            observer,
        )
        .map(|plan| TrainingPlan { held_out, ..plan });
        let trained = plan
            .and_then(|plan| super::train(&mut self.session, &mut self.weights, plan, observer));
        let shutdown = self.session.shutdown();
        let stats = self.publisher.finish().context("stopping the publisher")?;
        let mut summary = trained?;
        shutdown?;
        summary.policy_version = self.session.control.policy().version();
        summary.transitions_sent = stats.transitions_sent;
        summary.episodes_dropped = stats.dropped.episodes;
        if let Some(fit) = &summary.rig_fit {
            let path = self.run_dir.path().join(RIG_FIT_FILE);
            fit.save(&path)?;
            observer.note(&format!("the rig's fit: {}", path.display()));
        }
        Ok(summary)
    }
}

#[cfg(test)]
mod tests {
    use shared::msg::SuccessCriterion;
    use shared::policy::{PolicyFile, PolicyWeights};

    use super::*;
    use crate::control::EpisodeReport;
    use crate::rig::{AudioSpec, HandSpec, Pace};
    use crate::training::held_out_check::{HELD_OUT_FILE, HELD_OUT_HEADER};
    use crate::training::setup::{HeldOutOptions, initial_layout};

    /// An observer that keeps nothing.
    struct Unobserved;

    impl TrainingObserver for Unobserved {
        fn note(&self, _line: &str) {}
        fn episode(&self, _report: &EpisodeReport, _criterion: &SuccessCriterion) {}
    }

    fn load(path: &Path, settings: &Settings) -> anyhow::Result<ReferenceTap> {
        let control = &settings.control;
        Ok(ReferenceTap::load(path, control.control_hz, control.episode_duration_s)?.0)
    }

    /// One episode of the default settings on the simulated rig, under a prefix of its own.
    fn options(run_dir: &Path, test: &str) -> TrainOptions {
        let mut settings = Settings::default();
        settings.ipc.service_prefix = format!("test-{}-launch-{test}", std::process::id());
        TrainOptions {
            settings,
            episodes: Some(1),
            reference: None,
            further_references: Vec::new(),
            seed: 1,
            run_dir: Some(run_dir.to_owned()),
            hand: HandSpec::Sim,
            audio: AudioSpec::Sim,
            pace: Pace::Fast,
            policy: None,
            lockstep: false,
            rig_fit: None,
            held_out: None,
        }
    }

    /// An observer that keeps its notes.
    #[derive(Default)]
    struct Notes(std::cell::RefCell<Vec<String>>);

    impl TrainingObserver for Notes {
        fn note(&self, line: &str) {
            self.0.borrow_mut().push(line.to_owned());
        }
        fn episode(&self, _report: &EpisodeReport, _criterion: &SuccessCriterion) {}
    }

    /// An observer that keeps each episode's reference beat count.
    #[derive(Default)]
    struct ReferenceBeats(std::cell::RefCell<Vec<u32>>);

    impl TrainingObserver for ReferenceBeats {
        fn note(&self, _line: &str) {}
        fn episode(&self, report: &EpisodeReport, _criterion: &SuccessCriterion) {
            self.0
                .borrow_mut()
                .push(report.summary.reference_beat_count);
        }
    }

    fn train(options: TrainOptions) -> TrainSummary {
        train_observed(options, &Unobserved)
    }

    fn train_observed(options: TrainOptions, observer: &dyn TrainingObserver) -> TrainSummary {
        PreparedRun::prepare(options, &load)
            .unwrap()
            .connect()
            .unwrap()
            .start(StopFlag::new())
            .unwrap()
            .train(observer)
            .unwrap()
    }

    /// A policy file of untrained weights of the default layout at version 9.
    fn policy_file(dir: &Path) -> PathBuf {
        let path = dir.join("policy.bin");
        PolicyFile {
            weights_version: 9,
            weights: PolicyWeights::initial(initial_layout(&Settings::default()), 2).unwrap(),
            training_rig_seed: None,
            provenance: None,
            trained_on: None,
        }
        .save(&path)
        .unwrap();
        path
    }

    /// The bundled double tap.
    fn double_tap() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../references/double_tap.wav")
    }

    #[test]
    fn a_second_run_in_the_same_directory_keeps_the_first_episode_log() {
        let dir = tempfile::tempdir().unwrap();
        for _ in 0..2 {
            train(options(dir.path(), "again"));
        }
        assert!(dir.path().join("episodes.log").exists());
        assert!(dir.path().join("episodes-2.log").exists());
    }

    #[test]
    fn a_policy_file_is_started_from_with_its_version() {
        let dir = tempfile::tempdir().unwrap();
        let sut = train(TrainOptions {
            policy: Some(policy_file(dir.path())),
            ..options(dir.path(), "policy")
        });
        assert_eq!(sut.policy_version, 9);
    }

    #[test]
    fn a_run_across_references_plays_them_in_turn_and_keeps_each_as_heard() {
        let dir = tempfile::tempdir().unwrap();
        let observer = ReferenceBeats::default();
        let sut = train_observed(
            TrainOptions {
                episodes: Some(5),
                policy: Some(policy_file(dir.path())),
                further_references: vec![double_tap()],
                ..options(dir.path(), "across")
            },
            &observer,
        );
        assert_eq!(sut.episodes, 5);
        assert_eq!(
            observer.0.into_inner(),
            [1, 2, 1, 2, 1],
            "the single tap, then the double, in turn"
        );
        let heard = shared::wav::load_wav(&dir.path().join("reference-1.wav")).unwrap();
        assert_eq!(heard.samples.len(), 44_100);
    }

    #[test]
    fn a_held_out_check_plays_its_references_apart_and_publishes_none_of_them() {
        let dir = tempfile::tempdir().unwrap();
        let observer = Notes::default();
        let sut = train_observed(
            TrainOptions {
                episodes: Some(2),
                policy: Some(policy_file(dir.path())),
                held_out: Some(HeldOutOptions {
                    references: vec![double_tap()],
                    every_versions: 1,
                    episodes: 2,
                }),
                ..options(dir.path(), "held-out")
            },
            &observer,
        );
        assert_eq!((sut.episodes, sut.transitions_sent), (2, 100));
        let rows = std::fs::read_to_string(dir.path().join(HELD_OUT_FILE)).unwrap();
        let rows: Vec<&str> = rows.lines().collect();
        assert_eq!(rows.len(), 2, "{rows:?}");
        assert_eq!(rows[0], HELD_OUT_HEADER);
        // Checked before the first policy episode, after the probe that found the pad.
        assert!(
            rows[1].starts_with("1,9,double_tap.wav,2,2,"),
            "{}",
            rows[1]
        );
        let notes = observer.0.into_inner();
        assert!(
            notes
                .iter()
                .any(|n| n.starts_with("held-out check, policy version 9")),
            "{notes:?}"
        );
    }

    #[test]
    fn a_held_out_reference_that_is_also_trained_on_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let options = TrainOptions {
            policy: Some(policy_file(dir.path())),
            further_references: vec![double_tap()],
            held_out: Some(HeldOutOptions {
                references: vec![double_tap()],
                every_versions: 1,
                episodes: 1,
            }),
            ..options(&dir.path().join("run"), "trained-on")
        };
        let message = format!("{:#}", PreparedRun::prepare(options, &load).unwrap_err());
        assert!(message.contains("also a training reference"), "{message}");
    }

    #[test]
    fn a_run_across_references_with_a_warm_start_is_refused_before_anything_is_written() {
        let dir = tempfile::tempdir().unwrap();
        let run_dir = dir.path().join("run");
        let options = TrainOptions {
            further_references: vec![double_tap()],
            ..options(&run_dir, "refused")
        };
        assert!(options.settings.warm_start.enabled);
        let message = format!("{:#}", PreparedRun::prepare(options, &load).unwrap_err());
        assert!(message.contains("no warm start"), "{message}");
        assert!(!run_dir.exists());
    }
}
