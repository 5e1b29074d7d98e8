//! Figures of the link between hosts (`shared::link`), measured on this machine's loopback:
//! transitions per second across the link, weights publish-to-receipt at the controller's
//! subscriber (p50, p99; the controller swaps them in at its next episode boundary, which is not
//! timed here), and the latency the link adds to local iceoryx2, on loopback and with 5 ms of
//! delay injected inside the link on each end.
//!
//! ```text
//! scripts/make-link-certs /tmp/link-certs hand workstation
//! cargo run --release -p shared --example link_figures -- /tmp/link-certs
//! ```
//!
//! It times the wall clock and paces its senders by sleeping, which the project's code leaves
//! to a `Clock`; a measurement of real time is the one place for both.
//!
//! Every setting timed is pinned here: the policy layout (extended observation of 17 numbers,
//! 2 x 128 tanh), the offered rates, the counts, the injected delay and the port.

#![allow(clippy::disallowed_methods)]

use std::error::Error;
use std::path::Path;
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use shared::link::{
    CertificateDir, InjectedFaults, LinkEndpoint, LinkOptions, LinkRole, LinkThread,
};
use shared::msg::Transition;
use shared::msg::services::{self, TRANSITIONS_BUFFER_DEFAULT};
use shared::policy::{Activation, PolicyLayout, PolicyWeights};

/// The policy layout whose weights are sent: the default preset's.
const LAYOUT: PolicyLayout = PolicyLayout::new(17, Activation::Tanh);
/// The port the hand listens on.
const PORT: u16 = 27_447;
/// Transitions per second offered in the throughput runs, and how long each runs.
const OFFERED_PER_S: [u64; 3] = [2_500, 20_000, 100_000];
const THROUGHPUT_RUN: Duration = Duration::from_secs(3);
/// Transitions per second in the latency runs (the loop's 50 Hz), and how many.
const LATENCY_RATE_PER_S: u64 = 50;
const LATENCY_SAMPLES: usize = 250;
/// Weights messages sent, and the pause between two.
const WEIGHTS_SAMPLES: usize = 100;
const WEIGHTS_PERIOD: Duration = Duration::from_millis(50);
/// The delay injected on each end in the slow runs (ms).
const INJECTED_DELAY_MS: f64 = 5.0;

type Result<T> = std::result::Result<T, Box<dyn Error>>;

fn now_ns() -> u64 {
    static START: std::sync::OnceLock<Instant> = std::sync::OnceLock::new();
    START.get_or_init(Instant::now).elapsed().as_nanos() as u64
}

/// The p-th percentile (0-100) of `values`, sorted in place; NaN when empty.
fn percentile(values: &mut [f64], p: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_by(f64::total_cmp);
    let rank = ((p / 100.0) * (values.len() - 1) as f64).round() as usize;
    values[rank.min(values.len() - 1)]
}

/// Both ends of the link on loopback, between the services under `hand` and `ws`.
fn links(certs: &Path, hand: &str, ws: &str, delay_ms: f64) -> Result<(LinkThread, LinkThread)> {
    let endpoint = LinkEndpoint::parse(&format!("tls/127.0.0.1:{PORT}"))?;
    let end = |role, prefix: &str, dir: &str| -> Result<LinkOptions> {
        Ok(LinkOptions {
            role,
            endpoint: endpoint.clone(),
            certs: CertificateDir::open(&certs.join(dir))?,
            prefix: prefix.to_owned(),
            transitions_buffer_len: TRANSITIONS_BUFFER_DEFAULT,
            layout: LAYOUT,
            host: dir.to_owned(),
            faults: InjectedFaults {
                delay_ms,
                loss: 0.0,
                seed: 1,
            },
            clock: now_ns,
        })
    };
    let hand_end = shared::link::spawn(end(LinkRole::Hand, hand, "hand")?)?;
    let ws_end = shared::link::spawn(end(LinkRole::Workstation, ws, "workstation")?)?;
    Ok((hand_end, ws_end))
}

/// What one run measured.
struct Figures {
    delivered_per_s: Vec<(u64, f64, f64)>,
    transition_ms: (f64, f64),
    weights_ms: (f64, f64),
}

/// Sends transitions under `from` and weights under `to`'s opposite, as the controller and the
/// learner would, and times what arrives.
fn measure(node: &Node<ipc::Service>, hand: &str, ws: &str, linked: bool) -> Result<Figures> {
    let tx = services::transitions(node, hand, TRANSITIONS_BUFFER_DEFAULT)?
        .publisher_builder()
        .create()?;
    let rx = services::transitions(node, ws, TRANSITIONS_BUFFER_DEFAULT)?
        .subscriber_builder()
        .buffer_size(TRANSITIONS_BUFFER_DEFAULT)
        .create()?;
    let weights_tx = services::weights_publisher(&services::weights(node, ws)?, LAYOUT.n_params())?;
    let weights_rx = services::weights(node, hand)?
        .subscriber_builder()
        .create()?;
    let weights = PolicyWeights::initial(LAYOUT, 1)?;
    // Let the link's peers find each other and agree.
    if linked {
        let ready_by = Instant::now() + Duration::from_secs(20);
        loop {
            tx.send_copy(Transition::default())?;
            std::thread::sleep(Duration::from_millis(20));
            if rx.receive()?.is_some() || Instant::now() > ready_by {
                break;
            }
        }
    }
    while rx.receive()?.is_some() {}

    let mut delivered_per_s = Vec::new();
    for offered in OFFERED_PER_S {
        let period_ns = 1_000_000_000 / offered;
        let start = now_ns();
        let (mut sent, mut got) = (0u64, 0u64);
        let end = start + THROUGHPUT_RUN.as_nanos() as u64;
        while now_ns() < end {
            let due = (now_ns() - start) / period_ns;
            while sent < due {
                tx.send_copy(Transition::default())?;
                sent += 1;
            }
            while rx.receive()?.is_some() {
                got += 1;
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        let drain_by = now_ns() + 500_000_000;
        while now_ns() < drain_by {
            while rx.receive()?.is_some() {
                got += 1;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        let seconds = THROUGHPUT_RUN.as_secs_f64();
        delivered_per_s.push((
            offered,
            got as f64 / seconds,
            1.0 - got as f64 / sent as f64,
        ));
    }

    let mut transition_ms = Vec::new();
    let period = Duration::from_nanos(1_000_000_000 / LATENCY_RATE_PER_S);
    for _ in 0..LATENCY_SAMPLES {
        tx.send_copy(Transition {
            t_send_ns: now_ns(),
            ..Transition::default()
        })?;
        let give_up = Instant::now() + period;
        while Instant::now() < give_up {
            while let Some(sample) = rx.receive()? {
                transition_ms.push((now_ns() - sample.payload().t_send_ns) as f64 / 1e6);
            }
            std::thread::sleep(Duration::from_micros(50));
        }
    }

    let mut weights_ms = Vec::new();
    for version in 1..=WEIGHTS_SAMPLES as u64 {
        let params = weights.params();
        let mut sample = weights_tx.loan_slice_uninit(params.len())?;
        *sample.user_header_mut() = weights.weights_header(version, now_ns());
        sample.write_from_slice(params).send()?;
        let give_up = Instant::now() + WEIGHTS_PERIOD;
        while Instant::now() < give_up {
            while let Some(sample) = weights_rx.receive()? {
                weights_ms.push((now_ns() - sample.user_header().t_send_ns) as f64 / 1e6);
            }
            std::thread::sleep(Duration::from_micros(50));
        }
    }
    Ok(Figures {
        delivered_per_s,
        transition_ms: (
            percentile(&mut transition_ms, 50.0),
            percentile(&mut transition_ms, 99.0),
        ),
        weights_ms: (
            percentile(&mut weights_ms, 50.0),
            percentile(&mut weights_ms, 99.0),
        ),
    })
}

fn print(name: &str, f: &Figures) {
    println!("## {name}");
    for (offered, delivered, lost) in &f.delivered_per_s {
        println!(
            "transitions offered {offered}/s: delivered {delivered:.0}/s, lost {:.1} %",
            100.0 * lost
        );
    }
    println!(
        "transition publish to receipt: p50 {:.2} ms, p99 {:.2} ms",
        f.transition_ms.0, f.transition_ms.1
    );
    println!(
        "weights ({} floats) publish to receipt at the controller's subscriber: p50 {:.2} ms, \
         p99 {:.2} ms",
        LAYOUT.n_params(),
        f.weights_ms.0,
        f.weights_ms.1
    );
}

fn main() -> Result<()> {
    let certs = std::env::args().nth(1).ok_or(
        "usage: link_figures CERTS_DIR (made by scripts/make-link-certs DIR hand workstation)",
    )?;
    let certs = Path::new(&certs);
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
    let node = services::node::<ipc::Service>("")?;
    let tag = std::process::id();

    let local = format!("figures-{tag}-local");
    print(
        "local iceoryx2 (no link)",
        &measure(&node, &local, &local, false)?,
    );

    for (name, delay_ms) in [
        ("link on loopback", 0.0),
        (
            "link on loopback, 5 ms injected on each end",
            INJECTED_DELAY_MS,
        ),
    ] {
        let (hand, ws) = (
            format!("figures-{tag}-{delay_ms}-hand"),
            format!("figures-{tag}-{delay_ms}-ws"),
        );
        let (hand_end, ws_end) = links(certs, &hand, &ws, delay_ms)?;
        let figures = measure(&node, &hand, &ws, true)?;
        print(name, &figures);
        println!("hand end: {}", hand_end.finish()?);
        println!("workstation end: {}", ws_end.finish()?);
    }
    Ok(())
}
