//! Latency of a `Transition` from the loop's outbox to a learner process, over iceoryx2.
//!
//! ```text
//! cargo run --release -p rt-controller --example transport_latency [N]
//! ```
//! The process starts a copy of itself as the subscriber (busy-polling `receive()`), then
//! pushes `N` (default 5000) one-step episodes through [`TransitionPublisher`], one every
//! millisecond, each stamped with `CLOCK_MONOTONIC` at the push (`t_step_ns`); the publisher
//! thread stamps `t_send_ns`. The subscriber prints p50 / p99 / max of receive − push (the
//! whole path: queue, publisher thread, iceoryx2) and of receive − send (iceoryx2 alone).

use std::io::{BufRead, BufReader};
use std::process::{Command, ExitCode, Stdio};

use anyhow::{Context, bail};
use iceoryx2::prelude::*;
use rt_controller::clock::{Clock, MonotonicClock};
use rt_controller::ipc::publisher::{PublisherConfig, TransitionPublisher};
use shared::msg::services;
use shared::msg::{EpisodeSummary, Transition};

const BUFFER: usize = 4096;
const PERIOD_NS: u64 = 1_000_000;

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run() -> anyhow::Result<()> {
    set_log_level(LogLevel::Error);
    let args: Vec<String> = std::env::args().collect();
    if let [_, mode, prefix, n] = args.as_slice()
        && mode == "subscribe"
    {
        return subscribe(prefix, n.parse().context("message count")?);
    }
    let n: usize = match args.get(1) {
        Some(n) => n.parse().context("message count")?,
        None => 5000,
    };
    publish(n)
}

fn publish(n: usize) -> anyhow::Result<()> {
    let prefix = format!("transport-latency-{}", std::process::id());
    let exe = std::env::current_exe().context("own executable")?;
    let mut child = Command::new(exe)
        .args(["subscribe", &prefix, &n.to_string()])
        .stdout(Stdio::piped())
        .spawn()
        .context("starting the subscriber")?;
    let mut lines = BufReader::new(child.stdout.take().context("subscriber stdout")?).lines();
    if !lines.any(|l| l.is_ok_and(|l| l == "READY")) {
        bail!("the subscriber did not start");
    }
    let config = PublisherConfig {
        prefix: prefix.clone(),
        node_name: "latency-controller".to_owned(),
        queue_capacity: BUFFER,
        transitions_buffer: BUFFER,
        heartbeat_period_ns: 1_000_000_000,
        episode_log: None,
    };
    let publisher = TransitionPublisher::spawn::<ipc::Service, _>(config, MonotonicClock)
        .context("starting the publisher")?;
    let outbox = publisher.outbox();
    let mut clock = MonotonicClock;
    let mut deadline_ns = clock.now_ns() + 100 * PERIOD_NS;
    for step in 0..n {
        clock.sleep_until_ns(deadline_ns);
        deadline_ns += PERIOD_NS;
        let t = Transition {
            t_step_ns: MonotonicClock::read_ns(),
            step: step as u32,
            ..Transition::default()
        };
        if outbox
            .push_episode(&[t], &EpisodeSummary::default())
            .is_err()
        {
            bail!("the outbox overflowed");
        }
    }
    for line in lines.map_while(Result::ok) {
        println!("{line}");
    }
    child.wait().context("waiting for the subscriber")?;
    publisher.finish().context("stopping the publisher")?;
    Ok(())
}

fn subscribe(prefix: &str, n: usize) -> anyhow::Result<()> {
    let node = services::node::<ipc::Service>("latency-learner")?;
    let subscriber = services::transitions(&node, prefix, BUFFER)?
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("{e:?}"))
        .context("subscribing")?;
    println!("READY");
    let mut from_push_ns = Vec::with_capacity(n);
    let mut from_send_ns = Vec::with_capacity(n);
    let give_up_ns = MonotonicClock::read_ns() + 60_000_000_000;
    while from_push_ns.len() < n && MonotonicClock::read_ns() < give_up_ns {
        while let Some(sample) = subscriber.receive().map_err(|e| anyhow::anyhow!("{e:?}"))? {
            let now_ns = MonotonicClock::read_ns();
            let t = sample.payload();
            from_push_ns.push(now_ns.saturating_sub(t.t_step_ns));
            from_send_ns.push(now_ns.saturating_sub(t.t_send_ns));
        }
        std::hint::spin_loop();
    }
    println!("received {} of {n} transitions", from_push_ns.len());
    report(
        "push -> receive (queue + publisher thread + iceoryx2)",
        &mut from_push_ns,
    );
    report("send -> receive (iceoryx2)", &mut from_send_ns);
    Ok(())
}

fn report(what: &str, samples_ns: &mut [u64]) {
    samples_ns.sort_unstable();
    let at = |q: f64| {
        let i = ((samples_ns.len() as f64 - 1.0) * q).round() as usize;
        samples_ns.get(i).copied().unwrap_or(0) as f64 / 1e3
    };
    println!(
        "{what}: p50 {:.1} us, p99 {:.1} us, max {:.1} us",
        at(0.5),
        at(0.99),
        at(1.0)
    );
}
