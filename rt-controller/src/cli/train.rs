//! `rt-controller train`: plays training episodes and publishes them for the learner.
//! [`TrainArgs`] are the options, [`run`] the command.
//!
//! # What happens
//! 1. The settings are resolved (`--config` or `--preset`, then `--prefix`) and written to the
//!    run directory with the reference WAV (`--reference`, or the bundled single tap); see
//!    [`super::run_dir`].
//! 2. The rig is opened (`--hand`, `--audio`; the simulator by default, seeded by `--seed`),
//!    the publisher thread starts (iceoryx2 services under the prefix, episode log in the run
//!    directory) and the weights subscriber opens.
//! 3. Episodes run one after the other, forever or `--episodes` times, each with a reset, its
//!    steps, scoring and publication. Between episodes the newest valid weights from the
//!    learner are swapped in. Without a learner the controller keeps playing the policy it
//!    has and says so once.
//! 4. Ctrl-C or SIGTERM ends the episode after the current step (published, flagged
//!    truncated), walks the finger to rest, leaves API mode, publishes what is queued and
//!    exits 0.
//!
//! Progress: a bar on a terminal, else one line per episode on stdout.
//!
//! # The initial policy
//! `--policy FILE` starts from a policy file (its layout is kept, so the learner's weights
//! must follow it). Otherwise the controller plays `PolicyWeights::initial` for the seed with
//! [`initial_layout`]: the observation the settings build, 2 x 128 hidden units, tanh.

use std::io::IsTerminal;
use std::path::PathBuf;

use anyhow::Context;
use iceoryx2::prelude::{LogLevel, ipc, set_log_level};
use indicatif::{ProgressBar, ProgressStyle};
use shared::config::Settings;
use shared::msg::EpisodeFlags;
use shared::policy::{ActionMode, PolicyFile, PolicyLayout, PolicyWeights};
use shared::reference::ReferenceTap;

use super::rig::{Rig, RigClock};
use super::run_dir::RunDir;
use super::session::{
    DeviceArgs, Played, Session, SettingsArgs, describe, heard_offset_note, load_reference,
    reference_heard_on,
};
use super::warm_start::{self, MatchWindow, WarmStart};
use crate::clock::{Clock, MonotonicClock, unix_time_s};
use crate::control::{EpisodeReport, LoopConfig};
use crate::ipc::publisher::{Outbox, PublisherConfig, TransitionPublisher};
use crate::ipc::weights::WeightsSubscriber;
use crate::policy_slot::PolicySlot;
use crate::realtime::{lock_memory, set_fifo_priority};
use crate::score::aim::ReferenceAim;
use crate::shutdown::{StopFlag, install_signal_handler};
use crate::warm_start::{CalibrationError, Calibrator};

/// The reference played when `--reference` is not given: the project's synthesised human
/// single tap (`references/single_tap.wav`).
pub const BUNDLED_REFERENCE: &[u8] = include_bytes!("../../../references/single_tap.wav");

/// `SCHED_FIFO` priority of the loop thread with `--realtime`.
pub const REALTIME_PRIORITY: i32 = 80;

/// Options of `train`.
#[derive(Debug, Clone, clap::Args)]
pub struct TrainArgs {
    /// Episodes to play [default: until Ctrl-C].
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: Option<u64>,
    /// The reference tap to imitate (WAV) [default: the bundled single tap].
    #[arg(long, value_name = "WAV")]
    pub reference: Option<PathBuf>,
    /// Where the settings come from.
    #[command(flatten)]
    pub settings: SettingsArgs,
    /// Seed of the simulated world, the initial policy and the action sampling.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Run directory for the settings, the reference and the episode log
    /// [default: runs/<UTC date-time>-train].
    #[arg(long, value_name = "DIR")]
    pub run_dir: Option<PathBuf>,
    /// iceoryx2 service prefix, overriding `ipc.service_prefix`.
    #[arg(long, value_name = "P")]
    pub prefix: Option<String>,
    /// The hand and the microphone.
    #[command(flatten)]
    pub devices: DeviceArgs,
    /// Start from this policy file instead of fresh weights.
    #[arg(long, value_name = "FILE")]
    pub policy: Option<PathBuf>,
    /// Run the loop under SCHED_FIFO with locked memory (warns and goes on when refused).
    #[arg(long)]
    pub realtime: bool,
    /// Wait for the learner between rollouts: before the first episode until its first policy
    /// arrives, and after every `ppo.n_steps` clean transitions until the next one does, so
    /// every episode is played by the newest policy. For simulation, where the world runs far
    /// faster than the learner; a real hand is slower than the learner and needs no waiting.
    #[arg(long)]
    pub lockstep: bool,
}

/// What a training run did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TrainSummary {
    /// Episodes played (published or dropped by a full queue).
    pub episodes: u64,
    /// Episodes flagged as corrupted.
    pub flagged: u64,
    /// Resets that failed.
    pub reset_failures: u64,
    /// Policy version in use at the end.
    pub policy_version: u64,
    /// Transitions the publisher handed to iceoryx2.
    pub transitions_sent: u64,
    /// Episodes the outbound queue dropped whole.
    pub episodes_dropped: u64,
    /// True when a stop request ended the run.
    pub stopped: bool,
}

/// The policy layout of fresh weights: the settings' observation and the learner's actor
/// (`ppo.hidden`, `ppo.activation`), so the learner's weights fit it.
pub fn initial_layout(settings: &Settings) -> PolicyLayout {
    PolicyLayout {
        obs_dim: settings.observation.layout().dim(),
        hidden: settings.ppo.hidden,
        activation: settings.ppo.activation,
    }
}

/// The settings of a run: the file or preset, with `--prefix` applied, validated.
pub fn resolve_settings(args: &TrainArgs) -> anyhow::Result<Settings> {
    let mut settings = args.settings.load()?;
    if let Some(prefix) = &args.prefix {
        settings.ipc.service_prefix = prefix.clone();
    }
    settings.validate().context("checking the settings")?;
    Ok(settings)
}

/// The policy to start from, with its version.
fn initial_policy(args: &TrainArgs, settings: &Settings) -> anyhow::Result<PolicySlot> {
    match &args.policy {
        Some(path) => {
            let file = PolicyFile::load(path)
                .with_context(|| format!("loading the policy {}", path.display()))?;
            Ok(PolicySlot::new(file.weights, file.weights_version))
        }
        None => Ok(PolicySlot::new(
            PolicyWeights::initial(initial_layout(settings), args.seed)?,
            0,
        )),
    }
}

/// Runs `train`; returns once the episodes are done or a stop was requested.
pub fn run(args: &TrainArgs) -> anyhow::Result<TrainSummary> {
    let stop = StopFlag::new();
    install_signal_handler(&stop).context("installing the Ctrl-C handler")?;
    run_until(args, stop)
}

/// [`run`] with a caller's stop flag and no signal handler.
pub fn run_until(args: &TrainArgs, stop: StopFlag) -> anyhow::Result<TrainSummary> {
    let settings = resolve_settings(args)?;
    let run_dir = RunDir::create(
        &args
            .run_dir
            .clone()
            .unwrap_or_else(|| RunDir::default_path(unix_time_s(), "train")),
    )?;
    run_dir.write_settings(&settings)?;
    let (reference, reference_path) = match &args.reference {
        Some(path) => {
            let tap = load_reference(path, &settings)?;
            let bytes =
                std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
            run_dir.write_reference(&bytes)?;
            (tap, path.clone())
        }
        None => {
            let path = run_dir.write_reference(BUNDLED_REFERENCE)?;
            (load_reference(&path, &settings)?, path)
        }
    };
    let policy = initial_policy(args, &settings)?;
    let rig = Rig::build(
        &args.devices.hand,
        &args.devices.audio,
        &settings,
        args.seed,
    )?;
    let (reference, heard_offset_db) = reference_heard_on(&rig, &settings, reference)?;
    if let Some(offset_db) = heard_offset_db {
        run_dir.write_reference_samples(reference.samples())?;
        println!("{}", heard_offset_note(offset_db));
    }
    // iceoryx2 warns on stdout when it runs without a config file, which is the normal case.
    set_log_level(LogLevel::Error);
    let ipc_settings = &settings.ipc;
    let prefix = ipc_settings.service_prefix.clone();
    let n_steps = settings.control.steps_per_episode() as usize;
    let buffer = ipc_settings.transitions_buffer_len as usize;
    let episode_log = run_dir.fresh_episode_log();
    let publisher = TransitionPublisher::spawn::<ipc::Service, _>(
        PublisherConfig {
            prefix: prefix.clone(),
            node_name: "rt-controller".to_owned(),
            queue_capacity: 2 * (buffer + buffer / n_steps.max(1) + 2),
            transitions_buffer: buffer,
            heartbeat_period_ns: u64::from(ipc_settings.heartbeat_period_ms) * 1_000_000,
            episode_log: Some(episode_log.clone()),
        },
        rig.clock.clone(),
    )
    .with_context(|| format!("publishing under the service prefix {prefix:?}"))?;
    let mut weights = WeightsSubscriber::<ipc::Service>::open(
        "rt-controller-weights",
        &prefix,
        u64::from(ipc_settings.peer_timeout_ms) * 1_000_000,
    )
    .with_context(|| format!("subscribing to {prefix}/weights"))?;
    let config = LoopConfig::from_settings(
        &settings,
        &reference,
        MonotonicClock::read_ns(),
        args.seed,
        ActionMode::Stochastic,
    )?;
    println!(
        "training on the {}: reference {}, run directory {}, services {prefix}/*, episode log {}",
        rig.description,
        reference_path.display(),
        run_dir.path().display(),
        episode_log.display()
    );
    if args.realtime {
        if matches!(rig.clock, RigClock::Sim(_)) {
            eprintln!(
                "note: the simulated rig runs on simulated time, as fast as it can; --realtime \
                 changes only its scheduling"
            );
        }
        enter_realtime();
    }
    let outbox = publisher.outbox();
    let session = Session::start(
        rig,
        &settings,
        &reference,
        config,
        policy,
        outbox.clone(),
        stop.clone(),
    );
    let mut session = match session {
        Ok(session) => session,
        Err(e) => {
            let _ = publisher.finish();
            return Err(e);
        }
    };
    let mut progress = Progress::new(args.episodes, &prefix);
    let lockstep = args.lockstep.then_some(Lockstep {
        rollout_steps: settings.ppo.n_steps as u64,
        stop: stop.clone(),
    });
    let warm = warm_start_of(
        args,
        &settings,
        &reference,
        session.reference_aim(),
        &progress,
    )?;
    let played = play_episodes(
        &mut session,
        &mut weights,
        &outbox,
        (args.episodes, lockstep, warm),
        &mut progress,
    );
    let shutdown = session.shutdown();
    let stats = publisher.finish().context("stopping the publisher")?;
    let mut summary = played?;
    shutdown?;
    summary.policy_version = session.control.policy().version();
    summary.transitions_sent = stats.transitions_sent;
    summary.episodes_dropped = stats.dropped.episodes;
    progress.finish(&summary);
    Ok(summary)
}

/// The run's warm start: with `warm_start.enabled`, unless `--policy` gives weights to start
/// from; a reference the script cannot be fitted to is said and skipped.
fn warm_start_of(
    args: &TrainArgs,
    settings: &Settings,
    reference: &ReferenceTap,
    aim: &ReferenceAim,
    progress: &Progress,
) -> anyhow::Result<Option<WarmStart>> {
    if !settings.warm_start.enabled || args.policy.is_some() {
        return Ok(None);
    }
    match Calibrator::new(reference, aim, &settings.control) {
        Ok(calibrator) => Ok(Some(WarmStart {
            calibrator,
            settings: settings.warm_start.clone(),
        })),
        Err(CalibrationError::Features(e)) => {
            Err(e).context("analysing the reference for the warm start")
        }
        Err(reason) => {
            progress.note(&format!("warm start skipped: {reason}"));
            Ok(None)
        }
    }
}

/// Asks for SCHED_FIFO and locked memory; says what the system refused.
fn enter_realtime() {
    if let Err(warning) = set_fifo_priority(REALTIME_PRIORITY) {
        eprintln!("warning: {warning}");
    }
    if let Err(warning) = lock_memory() {
        eprintln!("warning: {warning}");
    }
}

/// Longest wait for the learner's next policy in lockstep mode (ns): an update takes about a
/// second here, so a minute means the learner is gone.
const LOCKSTEP_TIMEOUT_NS: u64 = 60_000_000_000;

/// How often lockstep mode polls for the learner's next policy (ns).
const LOCKSTEP_POLL_NS: u64 = 2_000_000;

/// Lockstep mode: the rollout size after which the controller waits for the learner.
struct Lockstep {
    /// Clean transitions per learner rollout (`ppo.n_steps`).
    rollout_steps: u64,
    /// Ends a wait early on Ctrl-C.
    stop: StopFlag,
}

impl Lockstep {
    /// Polls for weights newer than `version` until they are swapped in, a stop is requested
    /// or the timeout passes. Wall-clock waiting, outside the loop (between episodes).
    fn wait_for_newer_policy(
        &self,
        session: &mut Session,
        weights: &mut WeightsSubscriber<ipc::Service>,
        version: u64,
    ) -> anyhow::Result<()> {
        let mut clock = MonotonicClock;
        let give_up_ns = MonotonicClock::read_ns().saturating_add(LOCKSTEP_TIMEOUT_NS);
        while session.control.policy().version() <= version {
            if self.stop.is_stop_requested() {
                return Ok(());
            }
            let now_ns = MonotonicClock::read_ns();
            if now_ns > give_up_ns {
                anyhow::bail!(
                    "lockstep: no policy newer than version {version} arrived from the learner \
                     within {} s",
                    LOCKSTEP_TIMEOUT_NS / 1_000_000_000
                );
            }
            session.control.swap_weights(Some(&mut *weights));
            clock.sleep_until_ns(now_ns.saturating_add(LOCKSTEP_POLL_NS));
        }
        Ok(())
    }
}

/// Plays one episode at a time within a run's episode budget, counting them in the summary.
pub struct EpisodePlayer<'a> {
    weights: &'a mut WeightsSubscriber<ipc::Service>,
    episodes: Option<u64>,
    summary: TrainSummary,
}

impl EpisodePlayer<'_> {
    /// True while the budget has episodes left and no stop was requested.
    pub fn may_play(&self) -> bool {
        !self.summary.stopped && self.episodes.is_none_or(|n| self.summary.episodes < n)
    }

    /// Plays one episode (swapping in newer weights first) and reports it; `None` when no
    /// episode was played: the reset failed (counted, try again) or a stop was requested.
    pub fn play_one(
        &mut self,
        session: &mut Session,
        progress: &mut Progress,
    ) -> anyhow::Result<Option<EpisodeReport>> {
        match session.play(Some(&mut *self.weights))? {
            Played::Episode(report) => {
                self.summary.episodes += 1;
                if !EpisodeFlags(report.summary.flags).faults().is_clean() {
                    self.summary.flagged += 1;
                }
                progress.episode(&report);
                self.summary.stopped |= report.stopped;
                Ok(Some(report))
            }
            Played::ResetFailed(failure) => {
                self.summary.reset_failures += 1;
                progress.note(&format!("reset failed: {failure}; trying again"));
                Ok(None)
            }
            Played::Stopped => {
                self.summary.stopped = true;
                Ok(None)
            }
        }
    }
}

/// Plays episodes until `episodes` are done or a stop is requested: first the warm start (if
/// any), then the policy, waiting for the learner between rollouts in lockstep mode.
fn play_episodes(
    session: &mut Session,
    weights: &mut WeightsSubscriber<ipc::Service>,
    outbox: &Outbox,
    (episodes, lockstep, warm_start): (Option<u64>, Option<Lockstep>, Option<WarmStart>),
    progress: &mut Progress,
) -> anyhow::Result<TrainSummary> {
    if let Some(lockstep) = &lockstep {
        progress.note("lockstep: waiting for the learner's first policy");
        lockstep.wait_for_newer_policy(session, weights, 0)?;
    }
    let mut player = EpisodePlayer {
        weights,
        episodes,
        summary: TrainSummary::default(),
    };
    let mut warm_start = warm_start;
    if let Some(warm) = warm_start.as_mut() {
        warm_up(session, &mut player, progress, warm, lockstep.as_ref())?;
    }
    let mut window = MatchWindow::new(
        warm_start
            .as_ref()
            .map_or(0, |w| w.settings.refresh_window_episodes as usize),
    );
    let mut clean_steps_since_swap = 0_u64;
    while player.may_play() {
        let version_before = session.control.policy().version();
        if let Some(report) = player.play_one(session, progress)? {
            window.push(report.summary.judge().success);
            if EpisodeFlags(report.summary.flags).is_clean() {
                clean_steps_since_swap += u64::from(report.recorded_steps);
            }
        }
        if !player.may_play() {
            break;
        }
        if let Some(warm) = warm_start.as_mut()
            && let Some(share) = window.share()
            && share < warm.settings.refresh_success_below
        {
            progress.note(&format!(
                "warm start: the policy matched the reference in {:.0} % of its last {} \
                 episodes; fitting the script again",
                share * 100.0,
                warm.settings.refresh_window_episodes
            ));
            window.clear();
            warm_up(session, &mut player, progress, warm, lockstep.as_ref())?;
            clean_steps_since_swap = 0;
            continue;
        }
        if let Some(lockstep) = &lockstep
            && clean_steps_since_swap >= lockstep.rollout_steps
            && session.control.policy().version() == version_before
        {
            lockstep.wait_for_newer_policy(session, player.weights, version_before)?;
        }
        let version = session.control.policy().version();
        if version != version_before {
            clean_steps_since_swap = 0;
            progress.note(&format!("policy version {version} swapped in"));
        }
        progress.listeners(outbox, session.control.policy().version());
    }
    Ok(player.summary)
}

/// Runs the warm start and, in lockstep mode, waits for the learner's clone of its
/// demonstrations.
fn warm_up(
    session: &mut Session,
    player: &mut EpisodePlayer<'_>,
    progress: &mut Progress,
    warm: &mut WarmStart,
    lockstep: Option<&Lockstep>,
) -> anyhow::Result<()> {
    let version = session.control.policy().version();
    let outcome = warm_start::run(session, player, progress, warm)?;
    if let Some(lockstep) = lockstep
        && outcome.demonstrations > 0
        && player.may_play()
    {
        progress.note("lockstep: waiting for the learner's clone of the demonstrations");
        lockstep.wait_for_newer_policy(session, player.weights, version)?;
    }
    Ok(())
}

/// Progress output: a bar on a terminal, else plain lines on stdout.
pub struct Progress {
    bar: Option<ProgressBar>,
    prefix: String,
    told_no_listener: bool,
}

impl Progress {
    fn new(episodes: Option<u64>, prefix: &str) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let (bar, template) = match episodes {
                Some(n) => (
                    ProgressBar::new(n),
                    "[{elapsed}] {pos}/{len} episodes {msg}",
                ),
                None => (ProgressBar::no_length(), "[{elapsed}] {pos} episodes {msg}"),
            };
            if let Ok(style) = ProgressStyle::with_template(template) {
                bar.set_style(style);
            }
            bar
        });
        Self {
            bar,
            prefix: prefix.to_owned(),
            told_no_listener: false,
        }
    }

    /// Prints a line above the bar.
    pub fn note(&self, line: &str) {
        match &self.bar {
            Some(bar) => bar.println(line),
            None => println!("{line}"),
        }
    }

    /// Shows one played episode.
    pub fn episode(&self, report: &EpisodeReport) {
        let line = describe(report);
        match &self.bar {
            Some(bar) => {
                bar.inc(1);
                bar.set_message(line);
            }
            None => println!("{line}"),
        }
    }

    /// Says once when transitions reach nobody, and again when a learner comes back.
    fn listeners(&mut self, outbox: &Outbox, version: u64) {
        let sent = outbox.stats().transitions_sent > 0;
        let listening = outbox.listeners() > 0;
        if sent && !listening && !self.told_no_listener {
            self.note(&format!(
                "no learner is listening on {}/transitions: playing policy version {version} \
                 until one is",
                self.prefix
            ));
            self.told_no_listener = true;
        } else if listening && self.told_no_listener {
            self.note(&format!("a learner listens on {}/transitions", self.prefix));
            self.told_no_listener = false;
        }
    }

    fn finish(&self, summary: &TrainSummary) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
        println!(
            "played {} episodes ({} flagged, {} failed resets){}; policy version {}; {} \
             transitions sent, {} episodes dropped",
            summary.episodes,
            summary.flagged,
            summary.reset_failures,
            if summary.stopped { ", stopped" } else { "" },
            summary.policy_version,
            summary.transitions_sent,
            summary.episodes_dropped
        );
    }
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Debug, Parser)]
    struct Command {
        #[command(flatten)]
        args: TrainArgs,
    }

    fn args(run_dir: &std::path::Path, test: &str, extra: &[&str]) -> TrainArgs {
        let prefix = format!("test-{}-train-{test}", std::process::id());
        let run_dir = run_dir.display().to_string();
        let base = ["train", "--prefix", &prefix, "--run-dir", &run_dir];
        Command::parse_from(base.iter().chain(extra)).args
    }

    #[test]
    fn two_episodes_are_played_published_and_logged_in_the_run_directory() {
        let dir = tempfile::tempdir().unwrap();
        let sut = run_until(
            &args(dir.path(), "two", &["--episodes", "2", "--seed", "5"]),
            StopFlag::new(),
        )
        .unwrap();
        assert_eq!(
            (sut.episodes, sut.policy_version, sut.transitions_sent),
            (2, 0, 100)
        );
        assert!(!sut.stopped);
        assert_eq!(sut.episodes_dropped, 0);
        for file in ["controller.toml", "reference.wav", "episodes.log"] {
            assert!(dir.path().join(file).exists(), "{file}");
        }
        let heard = shared::reference::load_wav(&dir.path().join("reference.wav")).unwrap();
        assert_eq!(
            heard.samples.len(),
            44_100,
            "the reference as the run heard it"
        );
    }

    #[test]
    fn a_stop_requested_before_the_start_plays_nothing_and_rests() {
        let dir = tempfile::tempdir().unwrap();
        let stop = StopFlag::new();
        stop.request_stop();
        let sut = run_until(&args(dir.path(), "stopped", &[]), stop).unwrap();
        assert!(sut.stopped);
        assert_eq!((sut.episodes, sut.transitions_sent), (0, 0));
    }

    #[test]
    fn a_second_run_in_the_same_directory_keeps_the_first_episode_log() {
        let dir = tempfile::tempdir().unwrap();
        for _ in 0..2 {
            run_until(
                &args(dir.path(), "again", &["--episodes", "1"]),
                StopFlag::new(),
            )
            .unwrap();
        }
        assert!(dir.path().join("episodes.log").exists());
        assert!(dir.path().join("episodes-2.log").exists());
    }

    #[test]
    fn an_invalid_prefix_is_refused_naming_the_key() {
        let dir = tempfile::tempdir().unwrap();
        let run_dir = dir.path().display().to_string();
        let parsed = Command::parse_from(["train", "--prefix", "", "--run-dir", &run_dir]).args;
        let message = format!("{:#}", resolve_settings(&parsed).unwrap_err());
        assert!(message.contains("ipc.service_prefix"), "{message}");
    }

    #[test]
    fn a_policy_file_is_started_from_with_its_version() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("policy.bin");
        PolicyFile {
            weights_version: 9,
            weights: PolicyWeights::initial(initial_layout(&Settings::default()), 2).unwrap(),
        }
        .save(&path)
        .unwrap();
        let path_arg = path.display().to_string();
        let sut = run_until(
            &args(
                dir.path(),
                "policy",
                &["--episodes", "1", "--policy", &path_arg],
            ),
            StopFlag::new(),
        )
        .unwrap();
        assert_eq!(sut.policy_version, 9);
    }
}
