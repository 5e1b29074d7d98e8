//! `learner`: the command line of soundtap's PPO process.

use clap::{Parser, Subcommand};

/// soundtap's PPO learner: trains on the controller's transitions and pushes policy weights back.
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
