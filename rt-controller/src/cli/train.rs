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
//! # Across references
//! `--references WAV|DIR...` trains one policy across several references: episode `e` plays
//! the `e`-th mod their count, the switch made between episodes from scorers built before the
//! first ([`crate::training::session`]). Every one is checked playable before the run starts,
//! and the run directory keeps each as the rig hears it (`reference.wav`, `reference-1.wav`,
//! ...). The warm start fits one reference, so none runs: the run starts from `--policy FILE`
//! (a generalist, which the learner goes on training by PPO with `learner serve --policy
//! FILE`), or from the learner's first policy with `warm_start.enabled = false`.
//!
//! # Held-out references
//! `--held-out-references WAV|DIR...` judges the policy while it trains on references the run
//! never trains on: every `--held-out-every` policy versions, `--held-out-episodes` each, on a
//! simulated copy of the rig ([`crate::training::HeldOutCheck`]; a real hand is judged with
//! `tap` after the run). Each check appends to `RUN_DIR/held-out.csv` and prints one line.
//!
//! # The initial policy
//! `--policy FILE` starts from a policy file, played from the first episode. Its layout must be
//! the settings' (the learner's weights follow the settings), else the run is refused naming both
//! layouts; the learner continues from it with `learner serve --policy FILE`. With
//! `warm_start.labelled_episodes` above 0 the warm start runs too, and the file's policy plays
//! its labelled episodes: each step it visits labelled with the fitted script's target there,
//! which the learner clones with the demonstrations (DAgger). Otherwise the
//! controller plays only what the learner trained: the warm start's script until the clone
//! arrives, or nothing (the finger at rest) until the learner's first policy does. Its slot is
//! sized by [`initial_layout`](crate::training::setup::initial_layout): the observation the
//! settings build and the learner's actor.

use std::path::PathBuf;

use anyhow::{Context, bail};
use shared::config::Settings;

use super::link::ListenArgs;
use super::options::{DeviceArgs, SettingsArgs, load_reference, load_rig_fit};
use super::progress::Progress;
use crate::shutdown::{StopFlag, install_signal_handler};
use crate::training::TrainSummary;
use crate::training::launch::PreparedRun;
use crate::training::session::heard_offset_note;
use crate::training::setup::{HeldOutOptions, TrainOptions, enter_realtime};

/// Options of `train`.
#[derive(Debug, Clone, clap::Args)]
pub struct TrainArgs {
    /// Episodes to play, probes and demonstrations included [default: until Ctrl-C].
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: Option<u64>,
    /// The reference tap to imitate (WAV) [default: the bundled single tap].
    #[arg(long, value_name = "WAV")]
    pub reference: Option<PathBuf>,
    /// Train one policy across several references instead: WAV files, or directories whose
    /// WAV files are taken in name order. Episode e plays the e-th mod their count, each
    /// checked playable first. No warm start (its script fits one reference): start from
    /// `--policy FILE` (a generalist), or set `warm_start.enabled = false`.
    #[arg(long, value_name = "WAV|DIR", num_args = 1.., conflicts_with = "reference")]
    pub references: Vec<PathBuf>,
    /// References the run never trains on (WAV files, or directories of them), played every
    /// `--held-out-every` policy versions on a simulated copy of the rig, with fresh noise and
    /// the policy's mean action, and never published. Each check's success goes to
    /// RUN_DIR/held-out.csv, which `learner report` draws beside the training episodes.
    #[arg(long, value_name = "WAV|DIR", num_args = 1..)]
    pub held_out_references: Vec<PathBuf>,
    /// Policy versions between two held-out checks (the first checks the first policy played).
    #[arg(long, value_name = "K", default_value_t = 5,
          value_parser = clap::value_parser!(u64).range(1..))]
    pub held_out_every: u64,
    /// Episodes of each held-out reference per check.
    #[arg(long, value_name = "E", default_value_t = 2,
          value_parser = clap::value_parser!(u64).range(1..))]
    pub held_out_episodes: u64,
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
    /// Start from this policy file, played from the first episode; its layout must be the
    /// settings'. Start the learner with the same `--policy FILE`. No warm start, unless
    /// `warm_start.labelled_episodes` is above 0: then the probes fit the script and this policy
    /// plays the labelled episodes, each step labelled with the script's target (DAgger).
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
        let mut references = expand_references(&self.references)?.into_iter();
        Ok(TrainOptions {
            settings: resolve_settings(self)?,
            episodes: self.episodes,
            reference: references.next().or_else(|| self.reference.clone()),
            further_references: references.collect(),
            seed: self.seed,
            run_dir: self.run_dir.clone(),
            hand: self.devices.hand.clone(),
            audio: self.devices.audio.clone(),
            pace: self.devices.pace,
            policy: self.policy.clone(),
            lockstep: self.lockstep,
            rig_fit: load_rig_fit(self.rig_fit.as_deref())?,
            held_out: (!self.held_out_references.is_empty())
                .then(|| -> anyhow::Result<HeldOutOptions> {
                    Ok(HeldOutOptions {
                        references: expand_references(&self.held_out_references)?,
                        every_versions: self.held_out_every,
                        episodes: self.held_out_episodes,
                    })
                })
                .transpose()?,
        })
    }
}

/// The WAV files `paths` name: each file as given, each directory's `.wav` files (any case)
/// in name order; a directory without one is refused.
pub fn expand_references(paths: &[PathBuf]) -> anyhow::Result<Vec<PathBuf>> {
    let mut wavs = Vec::new();
    for path in paths {
        if !path.is_dir() {
            wavs.push(path.clone());
            continue;
        }
        let mut found: Vec<PathBuf> = std::fs::read_dir(path)
            .with_context(|| format!("listing the references in {}", path.display()))?
            .map(|entry| entry.map(|e| e.path()))
            .collect::<std::io::Result<_>>()
            .with_context(|| format!("listing the references in {}", path.display()))?;
        found.retain(|p| {
            p.is_file()
                && p.extension()
                    .is_some_and(|ext| ext.eq_ignore_ascii_case("wav"))
        });
        if found.is_empty() {
            bail!("{} holds no WAV file", path.display());
        }
        found.sort();
        wavs.extend(found);
    }
    Ok(wavs)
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
    let references = match connected.further_reference_count() {
        0 => format!("reference {}", connected.reference_path().display()),
        more => format!(
            "references {} and {more} more (reference-1.wav ... in the run directory, as heard), \
             one per episode in turn",
            connected.reference_path().display()
        ),
    };
    println!(
        "training on the {}: {references}, run directory {}, services {}/*, episode log {}",
        connected.rig_description(),
        connected.run_dir().display(),
        connected.prefix(),
        connected.episode_log().display()
    );
    if let Some(check) = connected.held_out() {
        println!(
            "held-out check: {} references, {} episodes each, every {} policy versions \
             (held-out.csv in the run directory)",
            check.reference_count(),
            check.episodes(),
            check.every_versions()
        );
    }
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
    fn references_take_each_directorys_wavs_in_name_order_and_refuse_one_without() {
        let dir = tempfile::tempdir().unwrap();
        let refs = dir.path().join("refs");
        std::fs::create_dir(&refs).unwrap();
        for name in ["b.wav", "a.WAV", "notes.txt"] {
            std::fs::write(refs.join(name), b"").unwrap();
        }
        let single = dir.path().join("single.wav");
        let sut = expand_references(&[single.clone(), refs.clone()]).unwrap();
        assert_eq!(sut, [single, refs.join("a.WAV"), refs.join("b.wav")]);
        let empty = dir.path().join("empty");
        std::fs::create_dir(&empty).unwrap();
        let message = format!("{:#}", expand_references(&[empty]).unwrap_err());
        assert!(message.contains("holds no WAV file"), "{message}");
    }

    #[test]
    fn references_and_a_reference_are_refused_together() {
        let parsed =
            Command::try_parse_from(["train", "--reference", "a.wav", "--references", "b.wav"]);
        assert!(parsed.is_err());
        let parsed = Command::parse_from(["train", "--references", "a.wav", "b.wav"]).args;
        let options = parsed.options().unwrap();
        assert_eq!(
            options.reference.as_deref(),
            Some(std::path::Path::new("a.wav"))
        );
        assert_eq!(
            options.further_references,
            [std::path::PathBuf::from("b.wav")]
        );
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
