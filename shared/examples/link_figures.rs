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
//! Given iceoryx2's own Zenoh link as a second argument (`iox2-link-tunnel-zenoh`, from `cargo
//! install iceoryx2-integrations-zenoh-link-tunnel-cli@0.10.0`), it measures that too, between
//! two iceoryx2 domains of this machine, on the link's own Zenoh settings.
//!
//! It times the wall clock and paces its senders by sleeping, which the project's code leaves
//! to a `Clock`; a measurement of real time is the one place for both.
//!
//! Every setting timed is pinned here: the policy layout (extended observation of 17 numbers,
//! 2 x 128 tanh), the offered rates, the counts, the injected delay and the port.

#![allow(clippy::disallowed_methods)]

use std::error::Error;
use std::path::Path;
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use serde_json::{Map, Value};
use shared::link::{
    CertificateDir, InjectedFaults, LinkEndpoint, LinkOptions, LinkRole, LinkThread, session,
};
use shared::msg::services::{self, ServiceKind, TRANSITIONS_BUFFER_DEFAULT};
use shared::msg::{Transition, WeightsHeader};
use shared::policy::{Activation, PolicyLayout, PolicyWeights};

/// The policy layout whose weights are sent: the default preset's.
const LAYOUT: PolicyLayout = PolicyLayout::new(17, Activation::Tanh);
/// The port the hand listens on; iceoryx2's tunnel listens on the next.
const PORT: u16 = 27_447;
/// The two iceoryx2 domains of the tunnel's run, one per side: the certificates' host name, the
/// side's role, and the prefix of every file iceoryx2 makes in that domain.
const TUNNEL_DOMAINS: [(&str, LinkRole, &str); 2] = [
    ("hand", LinkRole::Hand, "stfig_hand_"),
    ("workstation", LinkRole::Workstation, "stfig_ws_"),
];
/// How often iceoryx2's tunnel polls its local services (ms), besides waking on its peer's
/// data: the link's pump waits at most 1 ms too.
const TUNNEL_POLL_MS: &str = "1";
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

/// iceoryx2's own Zenoh link (`iox2-link-tunnel-zenoh`) between two iceoryx2 domains on this
/// machine: one tunnel process in each domain and a node of this process in each.
struct Tunnels {
    children: Vec<Child>,
    /// The hand's node, then the workstation's.
    nodes: [Node<ipc::Service>; 2],
    logs: Vec<std::path::PathBuf>,
    _dir: tempfile::TempDir,
}

/// The services the figures time, created under `prefix` on `node` before `measure` opens them,
/// with one publisher and one subscriber more than soundtap's own: every service iceoryx2's
/// tunnel bridges needs both, on each host, and soundtap sizes its ports exactly. The rest of
/// each service is soundtap's, so that `services::transitions` and `services::weights` open
/// these.
type TunnelServices = (
    services::PubSubService<ipc::Service, Transition>,
    services::PubSubService<ipc::Service, [f32], WeightsHeader>,
);

fn services_for_tunnel(node: &Node<ipc::Service>, prefix: &str) -> Result<TunnelServices> {
    let transitions = services::transitions_builder(
        node,
        &services::service_name(prefix, ServiceKind::Transitions)?,
        TRANSITIONS_BUFFER_DEFAULT,
    )
    .max_publishers(2)
    .max_subscribers(3)
    .create()?;
    let weights =
        services::weights_builder(node, &services::service_name(prefix, ServiceKind::Weights)?)
            .max_publishers(2)
            .max_subscribers(3)
            .create()?;
    Ok((transitions, weights))
}

/// Sets `value` at the `/`-separated `key` of `map`, making the objects on the way.
fn insert_at(map: &mut Map<String, Value>, key: &str, value: Value) {
    match key.split_once('/') {
        None => {
            map.insert(key.to_owned(), value);
        }
        Some((head, rest)) => {
            let inner = map.entry(head).or_insert_with(|| Value::Object(Map::new()));
            if let Value::Object(inner) = inner {
                insert_at(inner, rest, value);
            }
        }
    }
}

/// Starts iceoryx2's tunnel `binary` in each of [`TUNNEL_DOMAINS`], bridging only the services
/// under `services_prefix`. Each tunnel's Zenoh runs on the link's own configuration keys
/// (`session::zenoh_config_entries`: the one TLS endpoint, mutual TLS, the lease), from a file.
fn tunnels(binary: &Path, certs: &Path, services_prefix: &str) -> Result<Tunnels> {
    let dir = tempfile::tempdir()?;
    let endpoint = LinkEndpoint::parse(&format!("tls/127.0.0.1:{}", PORT + 1))?;
    let (mut children, mut nodes, mut logs) = (Vec::new(), Vec::new(), Vec::new());
    for (side, role, domain) in TUNNEL_DOMAINS {
        let home = dir.path().join(side);
        std::fs::create_dir_all(home.join("config"))?;
        let iceoryx2_toml = format!("[global]\nprefix = \"{domain}\"\n");
        std::fs::write(home.join("config").join("iceoryx2.toml"), &iceoryx2_toml)?;
        let config: iceoryx2::config::Config = toml::from_str(&iceoryx2_toml)?;
        nodes.push(
            NodeBuilder::new()
                .config(&config)
                .create::<ipc::Service>()?,
        );
        let mut zenoh = Map::new();
        let side_certs = CertificateDir::open(&certs.join(side))?;
        for (key, value) in session::zenoh_config_entries(role, &endpoint, &side_certs) {
            insert_at(&mut zenoh, key, serde_json::from_str(&value)?);
        }
        std::fs::write(home.join("zenoh.json5"), Value::Object(zenoh).to_string())?;
        let log_path = home.join("tunnel.log");
        let log = std::fs::File::create(&log_path)?;
        children.push(
            Command::new(binary)
                .current_dir(&home)
                .args(["--zenoh-config", "zenoh.json5", "--allow"])
                .arg(format!("{services_prefix}/*"))
                .args(["--reactive", "--poll", TUNNEL_POLL_MS])
                .stdout(log.try_clone()?)
                .stderr(log)
                .spawn()
                .map_err(|e| format!("cannot start {}: {e}", binary.display()))?,
        );
        logs.push(log_path);
    }
    let [hand, ws]: [Node<ipc::Service>; 2] =
        nodes.try_into().map_err(|_| "one node per domain")?;
    Ok(Tunnels {
        children,
        nodes: [hand, ws],
        logs,
        _dir: dir,
    })
}

impl Tunnels {
    /// Stops both tunnels as Ctrl-C does, so that they remove their iceoryx2 files, and returns
    /// what each logged.
    fn stop(self) -> Result<Vec<String>> {
        for child in &self.children {
            Command::new("kill")
                .args(["-INT", &child.id().to_string()])
                .status()?;
        }
        for mut child in self.children {
            let give_up = Instant::now() + Duration::from_secs(10);
            while child.try_wait()?.is_none() && Instant::now() < give_up {
                std::thread::sleep(Duration::from_millis(50));
            }
            if child.try_wait()?.is_none() {
                child.kill()?;
                child.wait()?;
            }
        }
        Ok(self
            .logs
            .iter()
            .map(|path| std::fs::read_to_string(path).unwrap_or_default())
            .collect())
    }
}

/// What one run measured.
struct Figures {
    delivered_per_s: Vec<(u64, f64, f64)>,
    transition_ms: (f64, f64),
    transitions_timed: usize,
    weights_ms: (f64, f64),
    weights_received: usize,
}

/// One host's side: its iceoryx2 node and the services' prefix on it.
type Side<'a> = (&'a Node<ipc::Service>, &'a str);

/// Sends transitions on the hand's side and weights on the workstation's, as the controller and
/// the learner would, and times what arrives on the other.
fn measure((hand_node, hand): Side, (ws_node, ws): Side, linked: bool) -> Result<Figures> {
    let tx = services::transitions(hand_node, hand, TRANSITIONS_BUFFER_DEFAULT)?
        .publisher_builder()
        .create()?;
    let rx = services::transitions(ws_node, ws, TRANSITIONS_BUFFER_DEFAULT)?
        .subscriber_builder()
        .buffer_size(TRANSITIONS_BUFFER_DEFAULT)
        .create()?;
    let weights_tx =
        services::weights_publisher(&services::weights(ws_node, ws)?, LAYOUT.n_params())?;
    let weights_rx = services::weights(hand_node, hand)?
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
        transitions_timed: transition_ms.len(),
        weights_received: weights_ms.len(),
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
        "transition publish to receipt ({} of {LATENCY_SAMPLES} arrived): p50 {:.2} ms, p99 {:.2} \
         ms",
        f.transitions_timed, f.transition_ms.0, f.transition_ms.1
    );
    println!(
        "weights ({} floats) publish to receipt at the controller's subscriber ({} of \
         {WEIGHTS_SAMPLES} arrived): p50 {:.2} ms, p99 {:.2} ms",
        LAYOUT.n_params(),
        f.weights_received,
        f.weights_ms.0,
        f.weights_ms.1
    );
}

fn main() -> Result<()> {
    let certs = std::env::args().nth(1).ok_or(
        "usage: link_figures CERTS_DIR [IOX2_LINK_TUNNEL_ZENOH] (CERTS_DIR made by \
         scripts/make-link-certs DIR hand workstation; the second, iceoryx2's tunnel binary, \
         adds its figures)",
    )?;
    let certs = Path::new(&certs);
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
    let node = services::node::<ipc::Service>("")?;
    let tag = std::process::id();

    let local = format!("figures-{tag}-local");
    print(
        "local iceoryx2 (no link)",
        &measure((&node, &local), (&node, &local), false)?,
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
        let figures = measure((&node, &hand), (&node, &ws), true)?;
        print(name, &figures);
        println!("hand end: {}", hand_end.finish()?);
        println!("workstation end: {}", ws_end.finish()?);
    }

    if let Some(binary) = std::env::args().nth(2) {
        let prefix = format!("figures-{tag}-tunnel");
        let tunnels = tunnels(Path::new(&binary), certs, &prefix)?;
        let _hand_services = services_for_tunnel(&tunnels.nodes[0], &prefix)?;
        let _ws_services = services_for_tunnel(&tunnels.nodes[1], &prefix)?;
        let figures = measure(
            (&tunnels.nodes[0], &prefix),
            (&tunnels.nodes[1], &prefix),
            true,
        );
        let logs = tunnels.stop()?;
        for ((side, _, _), log) in TUNNEL_DOMAINS.iter().zip(&logs) {
            let tail: Vec<&str> = log.lines().rev().take(5).collect();
            println!("{side}'s tunnel, last lines: {tail:?}");
        }
        print(
            &format!(
                "iceoryx2's Zenoh link ({binary} --reactive --poll {TUNNEL_POLL_MS}) on loopback"
            ),
            &figures?,
        );
    }
    Ok(())
}
