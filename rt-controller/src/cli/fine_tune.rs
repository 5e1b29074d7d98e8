//! `tap --fine-tune N`: before a policy is judged on a reference, it is fitted to that
//! reference on this rig in N episodes, every one counted: on a real hand the rig is new too.
//!
//! The fine-tune is a short training run ([`crate::training::launch`]) beside a learner
//! process that starts from the policy (`learner serve --policy FILE --clone-only`, two
//! processes over iceoryx2 under a prefix of their own):
//! 1. the warm start fits the scripted tap to the reference on the rig (its probes, from the
//!    rig fit of `--rig-fit` when given); the policy then plays `--fine-tune-labelled`
//!    episodes, each step labelled with the script's target there (DAgger); then the script
//!    plays its demonstrations;
//! 2. the learner clones them (and the labelled episodes) into the policy, continuing from its
//!    weights, and publishes the clone;
//! 3. the clone plays the episodes left.
//!
//! The clone the learner wrote (its `policy.bin`) is what `tap` then plays. The run
//! directory keeps both processes' files: `controller/` (settings, reference, episode log,
//! rig fit) and `learner/` (the fine-tuned policy, CSV metrics).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use anyhow::{Context, bail};
use shared::config::Settings;
use shared::msg::SuccessCriterion;
use shared::policy::PolicyFile;

use super::options::{DeviceArgs, describe, load_reference};
use crate::clock::unix_time_s;
use crate::control::EpisodeReport;
use crate::evaluation::FineTuneSummary;
use crate::shutdown::StopFlag;
use crate::training::launch::PreparedRun;
use crate::training::run_dir::{RunDir, SETTINGS_FILE};
use crate::training::setup::{LEARNER_TIMEOUT_NS, TrainOptions};
use crate::training::{TrainSummary, TrainingObserver};
use crate::warm_start::RigFit;

/// The learner's policy file in its run directory.
const LEARNER_POLICY_FILE: &str = "policy.bin";

/// What a fine-tune asks for.
#[derive(Debug, Clone)]
pub struct FineTuneRequest<'a> {
    /// Episodes the hand plays, probes and demonstrations included.
    pub episodes: u64,
    /// The policy to start from.
    pub policy: &'a PolicyFile,
    /// The reference to fit it to.
    pub reference: &'a Path,
    /// The settings the policy was trained with.
    pub settings: &'a Settings,
    /// Seed of the simulated world.
    pub seed: u64,
    /// The hand and the microphone.
    pub devices: &'a DeviceArgs,
    /// The rig's models from an earlier calibration on it.
    pub rig_fit: Option<RigFit>,
    /// Labelled episodes of the policy after the probes (`warm_start.labelled_episodes`).
    pub labelled_episodes: u32,
    /// Run directory (none: `runs/<UTC date-time>-fine-tune`).
    pub run_dir: Option<PathBuf>,
    /// The learner's binary (none: `learner` beside this one).
    pub learner: Option<PathBuf>,
}

/// Fits `request.policy` to the reference on the rig; returns the fine-tuned policy and what
/// was played. An error when the learner's clone did not arrive within the episodes.
pub fn fine_tune(
    request: &FineTuneRequest<'_>,
    stop: StopFlag,
) -> anyhow::Result<(PolicyFile, FineTuneSummary)> {
    let run_dir = request
        .run_dir
        .clone()
        .unwrap_or_else(|| RunDir::default_path(unix_time_s(), "fine-tune"));
    std::fs::create_dir_all(&run_dir)
        .with_context(|| format!("creating the fine-tune's directory {}", run_dir.display()))?;
    let start_policy = run_dir.join("start-policy.bin");
    request.policy.save(&start_policy)?;
    let mut settings = request.settings.clone();
    settings.ipc.service_prefix = format!("soundtap-fine-tune-{}", std::process::id());
    settings.warm_start.labelled_episodes = request.labelled_episodes;
    let labels_policy = request.labelled_episodes > 0;
    let options = TrainOptions {
        settings,
        episodes: Some(request.episodes),
        reference: Some(request.reference.to_owned()),
        further_references: Vec::new(),
        seed: request.seed,
        run_dir: Some(run_dir.join("controller")),
        hand: request.devices.hand.clone(),
        audio: request.devices.audio.clone(),
        pace: request.devices.pace,
        policy: labels_policy.then(|| start_policy.clone()),
        lockstep: false,
        rig_fit: request.rig_fit,
        held_out: None,
    };
    let prefix = options.settings.ipc.service_prefix.clone();
    let mut connected = PreparedRun::prepare(options, &load_reference)?.connect()?;
    let learner_dir = run_dir.join("learner");
    let learner = Learner::spawn(
        &learner_binary(request.learner.as_deref())?,
        &[
            "serve".as_ref(),
            "--run-dir".as_ref(),
            learner_dir.as_os_str(),
            "--config".as_ref(),
            connected.run_dir().join(SETTINGS_FILE).as_os_str(),
            "--prefix".as_ref(),
            prefix.as_ref(),
            "--policy".as_ref(),
            start_policy.as_os_str(),
            "--clone-only".as_ref(),
        ],
        &run_dir.join("learner.txt"),
    )?;
    eprintln!(
        "fine-tune: {} episodes on the reference, beside a learner cloning into the policy \
         (run directory {})",
        request.episodes,
        run_dir.display()
    );
    // The learner must hear the probes and the labelled episodes: they are not played again.
    let trained = connected
        .wait_for_learner(&stop, LEARNER_TIMEOUT_NS)
        .and_then(|()| connected.start(stop))
        .and_then(|run| run.train(&FineTuneOutput));
    learner.stop()?;
    let summary: TrainSummary = trained?;
    let path = learner_dir.join(LEARNER_POLICY_FILE);
    let tuned = PolicyFile::load(&path)
        .with_context(|| format!("loading the fine-tuned policy {}", path.display()))?;
    if tuned.weights_version <= request.policy.weights_version || summary.policy_episodes == 0 {
        bail!(
            "the fine-tune's {} episodes ended before the learner's clone of the warm start's \
             demonstrations was played ({} probes and demonstrations); give --fine-tune more \
             episodes, or --rig-fit to need fewer probes (the run: {})",
            summary.episodes,
            summary.episodes - summary.policy_episodes,
            run_dir.display()
        );
    }
    eprintln!(
        "fine-tune: {} episodes played ({} by the fine-tuned policy, version {}); policy {}",
        summary.episodes,
        summary.policy_episodes,
        tuned.weights_version,
        path.display()
    );
    let played = FineTuneSummary {
        episodes: summary.episodes,
        policy_episodes: summary.policy_episodes,
        policy_version: tuned.weights_version,
        policy: path,
        plan: None,
    };
    Ok((tuned, played))
}

/// The learner's binary: `given`, else `learner` beside this program.
fn learner_binary(given: Option<&Path>) -> anyhow::Result<PathBuf> {
    if let Some(path) = given {
        return Ok(path.to_owned());
    }
    let this = std::env::current_exe().context("finding this program's path")?;
    let beside = this.with_file_name("learner");
    if !beside.exists() {
        bail!(
            "the fine-tune needs the learner, and there is none beside {} (give --learner FILE)",
            this.display()
        );
    }
    Ok(beside)
}

/// The learner process of a fine-tune: stopped with SIGINT (it saves and exits) when done,
/// killed if it outlives [`Learner::stop`].
#[derive(Debug)]
struct Learner {
    child: Option<Child>,
}

impl Learner {
    /// Starts `binary` with `args`, its output to `log`.
    fn spawn(binary: &Path, args: &[&std::ffi::OsStr], log: &Path) -> anyhow::Result<Self> {
        let out = std::fs::File::create(log)
            .with_context(|| format!("creating the learner's log {}", log.display()))?;
        let err = out.try_clone().context("sharing the learner's log")?;
        let child = Command::new(binary)
            .args(args)
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .spawn()
            .with_context(|| format!("starting the learner {}", binary.display()))?;
        Ok(Self { child: Some(child) })
    }

    /// Asks the learner to stop (SIGINT) and waits for it; an error when it failed.
    fn stop(mut self) -> anyhow::Result<()> {
        let Some(mut child) = self.child.take() else {
            return Ok(());
        };
        interrupt(&child);
        let status = child.wait().context("waiting for the learner")?;
        if !status.success() {
            bail!("the fine-tune's learner exited with {status} (its log: learner.txt)");
        }
        Ok(())
    }
}

impl Drop for Learner {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            interrupt(&child);
            if child.wait().is_err() {
                let _ = child.kill();
            }
        }
    }
}

/// Sends SIGINT to `child`.
fn interrupt(child: &Child) {
    if let Ok(pid) = libc::pid_t::try_from(child.id()) {
        // SAFETY: kill(2) with a child's pid and a valid signal number has no memory effects.
        unsafe {
            libc::kill(pid, libc::SIGINT);
        }
    }
}

/// Where the fine-tune's episodes and notes go: stderr, so `tap --json`'s stdout stays one
/// object.
struct FineTuneOutput;

impl TrainingObserver for FineTuneOutput {
    fn note(&self, line: &str) {
        eprintln!("fine-tune: {line}");
    }

    fn episode(&self, report: &EpisodeReport, criterion: &SuccessCriterion) {
        eprintln!("fine-tune: {}", describe(report, criterion));
    }
}
