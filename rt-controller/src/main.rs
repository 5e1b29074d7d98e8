//! `rt-controller`: the command line of soundtap's real-time process.

mod cli;

use clap::{Parser, Subcommand};

/// soundtap's real-time controller: trains and plays a prosthetic finger's tap against a reference sound.
#[derive(Debug, Parser)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Runs one scripted episode in the simulated world and writes its clip.
    Simulate(cli::simulate::SimulateArgs),
    /// Compares simulated taps with real recordings.
    Calibrate(cli::calibrate::CalibrateArgs),
    /// Writes one of the project's synthesised human reference taps.
    SynthesizeReference(cli::synthesize::SynthesizeArgs),
}

fn run(cli: &Cli) -> anyhow::Result<()> {
    match &cli.command {
        Command::Simulate(args) => cli::simulate::run(args),
        Command::Calibrate(args) => cli::calibrate::run(args),
        Command::SynthesizeReference(args) => cli::synthesize::run(args),
    }
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    match run(&cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
