//! `rt-controller train`: plays training episodes and publishes them for the learner.
//! [`TrainArgs`] are the options, [`run`] the command.
//!
//! # What happens
//! 1. The settings are resolved (`--config` or `--preset`, then `--prefix`) and written to the
//!    run directory with the reference WAV (`--reference`, or the bundled single tap); see
//!    [`crate::training::run_dir`].
//! 2. The rig is opened (`--hand`, `--audio`; the simulator by default, seeded by `--seed`),
//!    the publisher thread starts (iceoryx2 services under the prefix, episode log in the run
//!    directory) and the weights subscriber opens ([`crate::training::launch`]).
//! 3. The run itself is [`crate::training::train`]: the warm start, the policy's episodes, the
//!    waits for the learner and the refresh, forever or `--episodes` times. Between episodes
//!    the newest valid weights from the learner are swapped in.
//! 4. Ctrl-C or SIGTERM ends the episode after the current step (published, flagged
//!    truncated), walks the finger to rest, leaves API mode, publishes what is queued and
//!    exits 0.
//!
//! Progress: a bar on a terminal, else one line per episode on stdout.
//!
//! # The rig's fit
//! A warm start whose calibration finished writes the rig's loudness and lead models to
//! `RUN_DIR/rig-fit.toml` ([`crate::warm_start::RigFit`]). `--rig-fit FILE` starts a later
//! warm start on the same rig from them: its strokes are set before the first probe and the
//! loudness slope is not measured again, so its probes only confirm or correct the script.
//!
//! # The initial policy
//! `--policy FILE` starts from a policy file, played from the first episode. Its layout must be
//! the settings' (the learner's weights follow the settings), else the run is refused naming both
//! layouts; the learner continues from it with `learner serve --policy FILE`. Otherwise the
//! controller plays only what the learner trained: the warm start's script until the clone
//! arrives, or nothing (the finger at rest) until the learner's first policy does. Its slot is
//! sized by [`initial_layout`](crate::training::setup::initial_layout): the observation the
//! settings build and the learner's actor.

use std::path::PathBuf;

use anyhow::Context;
use shared::config::Settings;

use super::link::ListenArgs;
use super::options::{DeviceArgs, SettingsArgs, load_reference, load_rig_fit};
use super::progress::Progress;
use crate::shutdown::{StopFlag, install_signal_handler};
use crate::training::TrainSummary;
use crate::training::launch::PreparedRun;
use crate::training::session::heard_offset_note;
use crate::training::setup::{TrainOptions, enter_realtime};

/// Options of `train`.
#[derive(Debug, Clone, clap::Args)]
pub struct TrainArgs {
    /// Episodes to play, probes and demonstrations included [default: until Ctrl-C].
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: Option<u64>,
    /// The reference tap to imitate (WAV) [default: the bundled single tap].
    #[arg(long, value_name = "WAV")]
    pub reference: Option<PathBuf>,
    /// Where the settings come from.
    #[command(flatten)]
    pub settings: SettingsArgs,
    /// Seed of the simulated world and the action sampling.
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
    /// Start from this policy file, played from the first episode (no warm start); its layout
    /// must be the settings'. Start the learner with the same `--policy FILE`.
    #[arg(long, value_name = "FILE")]
    pub policy: Option<PathBuf>,
    /// Run the loop under SCHED_FIFO with locked memory (warns and goes on when refused).
    #[arg(long)]
    pub realtime: bool,
    /// Wait for the learner between rollouts: before the first episode until its first policy
    /// arrives, and after every `ppo.n_steps` clean transitions until the next one does, so
    /// every episode is played by the newest policy. For a simulated rig at `--pace fast`,
    /// which runs far faster than the learner. Without it (a real hand, or `--pace
    /// real-time`), episodes follow each other and the learner's weights are swapped in as
    /// they arrive.
    #[arg(long)]
    pub lockstep: bool,
    /// Start the warm start from the rig's models an earlier calibration on this rig wrote
    /// (RUN_DIR/rig-fit.toml): every stroke is set from them before the first probe, and the
    /// loudness slope is not measured again. Every finished calibration writes its own.
    #[arg(long, value_name = "FILE")]
    pub rig_fit: Option<PathBuf>,
    /// A learner on another host: the link's end on this host (`--listen`, `--certs`).
    #[command(flatten)]
    pub link: ListenArgs,
}

impl TrainArgs {
    /// The run these arguments ask for, with the settings resolved ([`resolve_settings`]).
    pub fn options(&self) -> anyhow::Result<TrainOptions> {
        Ok(TrainOptions {
            settings: resolve_settings(self)?,
            episodes: self.episodes,
            reference: self.reference.clone(),
            seed: self.seed,
            run_dir: self.run_dir.clone(),
            hand: self.devices.hand.clone(),
            audio: self.devices.audio.clone(),
            pace: self.devices.pace,
            policy: self.policy.clone(),
            lockstep: self.lockstep,
            rig_fit: load_rig_fit(self.rig_fit.as_deref())?,
        })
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

/// Runs `train`; returns once the episodes are done or a stop was requested.
pub fn run(args: &TrainArgs) -> anyhow::Result<TrainSummary> {
    let stop = StopFlag::new();
    install_signal_handler(&stop).context("installing the Ctrl-C handler")?;
    run_until(args, stop)
}

/// [`run`] with a caller's stop flag and no signal handler.
pub fn run_until(args: &TrainArgs, stop: StopFlag) -> anyhow::Result<TrainSummary> {
    let options = args.options()?;
    let link = args
        .link
        .options(&options.settings)?
        .map(|link| shared::link::spawn(link).context("starting the link"))
        .transpose()?;
    let trained = train_with(args, options, stop);
    if let Some(link) = link {
        println!(
            "link: {}",
            link.finish().context("the link")?.final_report()
        );
    }
    trained
}

/// Prepares, connects and runs the training of `options`.
fn train_with(
    args: &TrainArgs,
    options: TrainOptions,
    stop: StopFlag,
) -> anyhow::Result<TrainSummary> {
    let prepared = PreparedRun::prepare(options, &load_reference)?;
    if let Some(offset_db) = prepared.heard_offset_db() {
        println!("{}", heard_offset_note(offset_db));
    }
    let connected = prepared.connect()?;
    println!(
        "training on the {}: reference {}, run directory {}, services {}/*, episode log {}",
        connected.rig_description(),
        connected.reference_path().display(),
        connected.run_dir().display(),
        connected.prefix(),
        connected.episode_log().display()
    );
    if args.realtime {
        if connected.clock().is_simulated() {
            eprintln!(
                "note: the simulated rig runs on simulated time, as fast as it can; --realtime \
                 changes only its scheduling"
            );
        }
        for warning in enter_realtime() {
            eprintln!("warning: {warning}");
        }
    }
    let started = connected.start(stop)?;
    let progress = Progress::new(args.episodes, started.prefix(), started.outbox());
    let summary = started.train(&progress)?;
    progress.finish(&summary);
    Ok(summary)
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
        let heard = shared::wav::load_wav(&dir.path().join("reference.wav")).unwrap();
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
    fn an_invalid_prefix_is_refused_naming_the_key() {
        let dir = tempfile::tempdir().unwrap();
        let run_dir = dir.path().display().to_string();
        let parsed = Command::parse_from(["train", "--prefix", "", "--run-dir", &run_dir]).args;
        let message = format!("{:#}", resolve_settings(&parsed).unwrap_err());
        assert!(message.contains("ipc.service_prefix"), "{message}");
    }
}
