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
    /// List audio inputs (rates, channels) and serial ports (USB ids).
    Devices(cli::devices::DevicesArgs),
    /// Record a reference tap from the microphone into a WAV file.
    Record(cli::record::RecordArgs),
}

fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Inspect(args) => cli::inspect::run(&args),
        Command::Dtw(args) => cli::dtw::run(&args),
        Command::Devices(args) => cli::devices::run(&args, &mut std::io::stdout().lock()),
        Command::Record(args) => cli::record::run(&args).map(|_| ()),
    }
}

fn main() -> ExitCode {
    match run(Cli::parse().command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}
