//! `hand-emulator`: the Ability Hand firmware emulator on a pseudo-terminal, for trying the
//! serial hand without hardware. It prints the device path to open on stdout, then serves it
//! and prints a status line every second on stderr until killed or hung up by `--disconnect-after`.
//!
//! ```text
//! cargo run --release -p integration-tests --bin hand-emulator -- --drop-every 10
//! ```

use std::io::Write;
use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use integration_tests::emulator::faults::FaultPlan;
use integration_tests::emulator::{Emulator, EmulatorConfig, EmulatorStatus};
use rt_controller::clock::{Clock, MonotonicClock};

/// An emulated Ability Hand on a pseudo-terminal (variant-3 position protocol, byte stuffing,
/// 300 ms API watchdog, injectable line faults).
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    /// Line rate used to pace replies (baud).
    #[arg(long, default_value_t = 460_800)]
    baud: u32,
    /// Hand address, decimal or 0x-hex.
    #[arg(long, default_value = "0x50", value_parser = parse_address)]
    address: u8,
    /// Firmware latency before each reply (µs).
    #[arg(long, default_value_t = 100)]
    latency_us: u64,
    /// Initial index angle (rad).
    #[arg(long, default_value_t = 0.2)]
    index_rad: f32,
    /// Precede every N-th reply with random noise bytes (0 = off).
    #[arg(long, default_value_t = 0)]
    noise_every: u32,
    /// Length of a noise burst (bytes).
    #[arg(long, default_value_t = 16)]
    noise_len: usize,
    /// Drop every N-th reply (0 = off).
    #[arg(long, default_value_t = 0)]
    drop_every: u32,
    /// Flip one bit in every N-th reply (0 = off).
    #[arg(long, default_value_t = 0)]
    flip_every: u32,
    /// Cut every N-th reply short (0 = off).
    #[arg(long, default_value_t = 0)]
    truncate_every: u32,
    /// Send every N-th reply late (0 = off).
    #[arg(long, default_value_t = 0)]
    delay_every: u32,
    /// Lateness of a delayed reply (ms).
    #[arg(long, default_value_t = 50)]
    delay_ms: u64,
    /// Hang up the line after this many replies.
    #[arg(long)]
    disconnect_after: Option<u64>,
    /// Seed of the fault injector's random stream.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

fn parse_address(text: &str) -> Result<u8, String> {
    let parsed = match text.strip_prefix("0x").or_else(|| text.strip_prefix("0X")) {
        Some(hex) => u8::from_str_radix(hex, 16),
        None => text.parse(),
    };
    match parsed {
        Ok(0) => Err("0x00 is not a valid hand address".to_owned()),
        Ok(address) => Ok(address),
        Err(e) => Err(format!("not an address (0x01..0xFF): {e}")),
    }
}

fn config_from(args: &Args) -> EmulatorConfig {
    let defaults = EmulatorConfig::default();
    let mut initial_pose_rad = defaults.initial_pose_rad;
    initial_pose_rad[0] = args.index_rad;
    EmulatorConfig {
        baud: args.baud,
        address: args.address,
        latency_ns: args.latency_us.saturating_mul(1_000),
        initial_pose_rad,
        faults: FaultPlan {
            noise_every: args.noise_every,
            noise_len: args.noise_len,
            drop_every: args.drop_every,
            flip_every: args.flip_every,
            truncate_every: args.truncate_every,
            delay_every: args.delay_every,
            delay_ms: args.delay_ms,
            disconnect_after: args.disconnect_after,
        },
        seed: args.seed,
        keep_log: false,
        ..defaults
    }
}

fn status_line(status: &EmulatorStatus) -> String {
    let fw = &status.firmware;
    format!(
        "api {} | index {:.3} rad -> {:.3} rad | commands {} probes {} exits {} | replies {} \
         dropped {} flipped {} truncated {} delayed {} noise {} | bad frames {} | watchdog {}",
        if status.api_mode { "on " } else { "off" },
        status.index_angle_rad,
        status.index_target_rad,
        fw.position_commands,
        fw.read_only_requests,
        fw.exits,
        status.replies_sent,
        status.replies_dropped,
        status.replies_flipped,
        status.replies_truncated,
        status.replies_delayed,
        status.noise_bursts,
        fw.bad_checksums + fw.malformed_frames + fw.foreign_frames + fw.unsupported_frames,
        fw.watchdog_expiries,
    )
}

fn run(args: &Args) -> anyhow::Result<()> {
    let emulator = Emulator::spawn(config_from(args)).context("opening a pseudo-terminal")?;
    let mut stdout = std::io::stdout().lock();
    writeln!(stdout, "{}", emulator.slave_path()).context("printing the device path")?;
    stdout.flush().context("printing the device path")?;
    eprintln!(
        "hand emulator on {} (open it with --hand serial:{}); Ctrl-C to stop",
        emulator.slave_path(),
        emulator.slave_path()
    );
    let mut clock = MonotonicClock;
    while emulator.is_running() {
        let now_ns = clock.now_ns();
        clock.sleep_until_ns(now_ns + 1_000_000_000);
        eprintln!("{}", status_line(&emulator.status()));
    }
    eprintln!("line hung up");
    Ok(())
}

fn main() -> ExitCode {
    match run(&Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
