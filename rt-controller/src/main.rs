//! `rt-controller`: the command line of soundtap's real-time process.

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use rt_controller::cli;

/// soundtap's real-time controller: trains and plays a prosthetic finger's tap against a reference sound.
#[derive(Debug, Parser)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    // Each subcommand's help text lives on its `Args`.
    Inspect(cli::inspect::Args),
    Dtw(cli::dtw::Args),
    /// Play training episodes (the simulator by default) and publish them for the learner.
    Train(cli::train::TrainArgs),
    /// Play a trained policy against a reference and report how well it matches.
    Tap(cli::tap::TapArgs),
    /// List audio inputs (rates, channels) and serial ports (USB ids).
    Devices(cli::devices::DevicesArgs),
    /// Record a reference tap from the microphone into a WAV file.
    Record(cli::record::RecordArgs),
    /// Runs one scripted episode in the simulated world and writes its clip.
    Simulate(cli::simulate::SimulateArgs),
    Calibrate(cli::calibrate::CalibrateArgs),
    /// Writes a synthesised human reference tap: the project's own, beats at given times and
    /// levels, or beats drawn from the settings' `[generator]` spans.
    SynthesizeReference(cli::synthesize::SynthesizeArgs),
    /// The hand's end of the link to a learner on another host, alone, beside a `train` on
    /// the same --prefix (`train --listen` runs it inside the controller instead).
    Link(cli::link::LinkArgs),
}

fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Inspect(args) => cli::inspect::run(&args),
        Command::Dtw(args) => cli::dtw::run(&args),
        Command::Train(args) => cli::train::run(&args).map(|_| ()),
        Command::Tap(args) => cli::tap::run(&args).map(|_| ()),
        Command::Devices(args) => cli::devices::run(&args, &mut std::io::stdout().lock()),
        Command::Record(args) => cli::record::run(&args).map(|_| ()),
        Command::Simulate(args) => cli::simulate::run(&args),
        Command::Calibrate(args) => cli::calibrate::run(&args),
        Command::SynthesizeReference(args) => cli::synthesize::run(&args),
        Command::Link(args) => cli::link::run(&args),
    }
}

fn main() -> ExitCode {
    shared::logging::init_stderr_logging();
    match run(Cli::parse().command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}
