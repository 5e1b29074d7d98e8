//! `rt-controller`: the command line of soundtap's real-time process.

use clap::{Parser, Subcommand};

/// soundtap's real-time controller: trains and plays a prosthetic finger's tap against a reference sound.
#[derive(Debug, Parser)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    match cli.command {}
}
