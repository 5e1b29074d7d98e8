//! The learner on another host: `rt-controller train --listen` on the hand's host and `learner
//! serve --connect` on the workstation's, each on its own iceoryx2 prefix, joined only by the
//! link (Zenoh over TLS with mutual authentication, `shared::link`). Both run at real-time
//! pace without lockstep, as on a hand.
//!
//! The hosts are two network namespaces joined by a veth pair where the machine allows it
//! (root), else loopback ([`TwoHosts`] says which on stderr). Delay and loss come from netem on
//! the veth pair where the kernel has it, else each end of the link injects them on what it
//! sends (this project's build machine has no `sch_netem`); the test says which on stderr.
//!
//! - On a slow and lossy link (20 ms and 5 % loss each way), weights come back
//!   across and versions rise; the link is cut for longer than its lease and
//!   restored; training goes on, the loop kept its period throughout (the episodes in the cut
//!   follow each other as those before it did, with no missed deadline the ones before did not
//!   have), and the episodes lost in the cut are counted on both sides. A run of as many
//!   episodes with the learner on the hand's host misses no fewer deadlines.
//! - A peer with a certificate from another CA reads no transition and pushes no weights.

use std::path::Path;
use std::process::Command;

use integration_tests::child::Running;
use integration_tests::hosts::{Side, TwoHosts, lab_certificates};
use integration_tests::learner::{Received, TestLearner};
use integration_tests::observer::{
    Observer, distinct, policy_versions, receive_until, versions_newer_than,
};
use integration_tests::{
    controller_binary, learner_binary, real_time_config, real_time_train, serve, unique_prefix,
};
use rt_controller::clock::{Clock, MonotonicClock};
use shared::msg::{EpisodeFlags, EpisodeSummary};

const S: u64 = 1_000_000_000;
/// Longest wait for anything; only a failing run comes near it.
const TIMEOUT_NS: u64 = 240 * S;
/// How long the link stays cut: more than its 2 s lease, so the session dies and comes back.
const CUT_NS: u64 = 6 * S;
/// The slow, lossy network of the cut test where the machine has no netem, injected by each end
/// on what it sends: 20 ms one way, and 1 sample in 20 lost. A sample carries up to 64 of the controller's transitions,
/// about an episode's worth as the controller publishes them, and a lost transition costs the
/// learner its whole episode.
const SLOW_LINK: [&str; 4] = ["--link-delay-ms", "20", "--link-loss", "0.05"];

/// A TCP port for this test process's link.
fn port(offset: u32) -> u32 {
    20_000 + (std::process::id() % 20_000) + offset
}

/// The workstation's end of the link alone (`learner link`), with `faults` injected: for
/// loopback, where the link is cut by killing it, and for the intruder.
fn workstation_link(
    hosts: &TwoHosts,
    prefix: &str,
    (endpoint, certs): (&str, &Path),
    faults: &[&str],
) -> Running {
    let mut command = hosts.command(Side::Workstation, learner_binary());
    command
        .args(["link", "--prefix", prefix, "--connect", endpoint, "--certs"])
        .arg(certs)
        .args(faults);
    Running::spawn(&mut command)
}

/// Ctrl-C to a child, as a terminal sends it; what it said.
fn stop(child: Running) -> String {
    child.interrupt(60 * S)
}

/// The number after `label` in the link's statistics line for `channel` (`episodes: sent 3,
/// ..., not sent while down 2, ...`), the last such line in `text`.
fn link_count(text: &str, channel: &str, label: &str) -> Option<u64> {
    let line = text.lines().rev().find(|l| l.contains("link: "))?;
    let part = line
        .split("; ")
        .find(|p| p.starts_with(&format!("{channel}:")))?;
    let after = part.split(label).nth(1)?;
    after
        .trim()
        .split(|c: char| !c.is_ascii_digit())
        .next()?
        .parse()
        .ok()
}

/// Episodes flagged for a missed deadline.
fn missed(summaries: &[EpisodeSummary]) -> usize {
    summaries
        .iter()
        .filter(|s| EpisodeFlags(s.flags).contains(EpisodeFlags::DEADLINE_MISSED))
        .count()
}

#[test]
fn weights_come_back_across_a_slow_lossy_link_and_training_survives_a_cut() {
    let hosts = TwoHosts::set_up();
    let faults: &[&str] = if hosts.netem(20, 5.0) {
        eprintln!("delay and loss: netem on the veth pair, 20 ms and 5 % each way");
        &[]
    } else {
        eprintln!(
            "delay and loss: no netem here, so each end injects them inside the link ({})",
            SLOW_LINK.join(" ")
        );
        &SLOW_LINK
    };
    let dir = tempfile::tempdir().unwrap();
    let certs = lab_certificates(
        &dir.path().join("certs"),
        hosts.hand_address(),
        &["hand", "workstation"],
    );
    let config = real_time_config(dir.path());
    let (_, _) = (learner_binary(), controller_binary());
    let endpoint = format!("tls/{}:{}", hosts.hand_address(), port(0));
    let started_ns = MonotonicClock.now_ns();
    let (hand_prefix, ws_prefix) = (unique_prefix("link-hand"), unique_prefix("link-ws"));
    // A third party on the hand's services: it sees every episode the loop plays, cut or not.
    let observer = Observer::open(&hand_prefix);
    let mut controller = Running::spawn(
        real_time_train(
            hosts.command(Side::Hand, controller_binary()),
            &hand_prefix,
            &config,
            &dir.path().join("hand"),
        )
        .args(["--listen", &endpoint, "--certs"])
        .arg(certs.join("hand"))
        .args(faults),
    );
    let mut serve = serve(
        hosts.command(Side::Workstation, learner_binary()),
        &ws_prefix,
        &config,
        &dir.path().join("ws"),
    );
    let mut ws_link = None;
    if hosts.isolated() {
        serve
            .args(["--connect", &endpoint, "--certs"])
            .arg(certs.join("workstation"))
            .args(faults);
    } else {
        ws_link = Some(workstation_link(
            &hosts,
            &ws_prefix,
            (&endpoint, &certs.join("workstation")),
            faults,
        ));
    }
    let mut serve = Running::spawn(&mut serve);
    let mut received = Received::default();
    // The clone and two updates came back across: three trained versions.
    let trained = receive_until(
        &observer,
        &mut received,
        &mut [&mut controller, &mut serve],
        TIMEOUT_NS,
        |summaries| distinct(&policy_versions(summaries)).len() >= 3,
    );
    if !trained {
        let (c, l) = (stop(controller), stop(serve));
        let link = ws_link.map(stop).unwrap_or_default();
        panic!(
            "versions {:?}; controller {c}; learner {l}; link {link}",
            policy_versions(&received.summaries)
        );
    }
    let before = *policy_versions(&received.summaries).iter().max().unwrap();
    let mut clock = MonotonicClock;
    eprintln!(
        "{:.0} s: v{before} played, {} episodes; cutting the link",
        (clock.now_ns() - started_ns) as f64 / 1e9,
        received.summaries.len()
    );

    // The cut: the hand's network link goes down (or the workstation's link process dies).
    let cut_start_ns = clock.now_ns();
    if !hosts.set_link(false)
        && let Some(link) = ws_link.take()
    {
        link.signal(libc::SIGKILL);
        link.finish(30 * S);
    }
    let resume_ns = clock.now_ns() + CUT_NS;
    clock.sleep_until_ns(resume_ns);
    if !hosts.set_link(true) {
        ws_link = Some(workstation_link(
            &hosts,
            &ws_prefix,
            (&endpoint, &certs.join("workstation")),
            faults,
        ));
    }
    let cut_end_ns = clock.now_ns();

    // Training goes on: two versions newer than any played before the cut.
    let went_on = receive_until(
        &observer,
        &mut received,
        &mut [&mut controller, &mut serve],
        TIMEOUT_NS,
        |summaries| versions_newer_than(summaries, before) >= 2,
    );
    eprintln!(
        "{:.0} s: training went on to {:?}; stopping",
        (clock.now_ns() - started_ns) as f64 / 1e9,
        distinct(&policy_versions(&received.summaries))
    );
    let controller_out = stop(controller);
    let learner_out = stop(serve);
    let link_out = ws_link.map(stop).unwrap_or_default();
    eprintln!(
        "{:.0} s: stopped",
        (clock.now_ns() - started_ns) as f64 / 1e9
    );
    let versions = policy_versions(&received.summaries);
    assert!(
        went_on,
        "v{before} before the cut, then {versions:?}; controller {controller_out}; learner \
         {learner_out}; link {link_out}"
    );

    // The loop kept playing through the cut, at its pace: episodes started inside the cut
    // window, about one per second and a bit.
    let in_cut = received
        .summaries
        .iter()
        .filter(|s| (cut_start_ns..cut_end_ns).contains(&s.t_start_ns))
        .count();
    assert!(in_cut >= 3, "{in_cut} episodes started in the 6 s cut");

    // The loss is counted on both sides: the hand did not send the episodes of the cut, the
    // learner saw the holes in their numbers.
    let not_sent = link_count(&controller_out, "episodes", "not sent while down").unwrap_or(0);
    let injected: Vec<u64> = ["transitions", "episodes"]
        .iter()
        .map(|channel| link_count(&controller_out, channel, "injected loss").unwrap_or(0))
        .collect();
    let missing: u64 = learner_out
        .lines()
        .find_map(|l| {
            l.strip_suffix(" episodes never arrived (holes in the controller's episode numbers)")
        })
        .and_then(|n| n.trim().parse().ok())
        .unwrap_or(0);
    assert!(
        not_sent >= 1 && missing >= not_sent,
        "not sent while down {not_sent}, missing at the learner {missing}; controller \
         {controller_out}; learner {learner_out}"
    );
    // What the hand could not see, its summary says it could not.
    assert!(
        controller_out.contains(shared::link::UNSEEN_LOSSES),
        "controller {controller_out}"
    );

    // The loop kept its period and its deadlines through the cut: the episodes started in
    // the cut follow each other as those before it did, and none missed a deadline that the
    // ones before did not.
    let starts: Vec<u64> = received.summaries.iter().map(|s| s.t_start_ns).collect();
    let intervals = |range: std::ops::Range<u64>| -> Vec<u64> {
        starts
            .windows(2)
            .filter(|w| range.contains(&w[1]))
            .map(|w| w[1] - w[0])
            .collect()
    };
    let before_cut = intervals(0..cut_start_ns);
    let during_cut = intervals(cut_start_ns..cut_end_ns);
    let longest_before = before_cut.iter().max().copied().unwrap_or(0);
    let longest_during = during_cut.iter().max().copied().unwrap_or(u64::MAX);
    let missed_before = missed(
        &received
            .summaries
            .iter()
            .filter(|s| s.t_start_ns < cut_start_ns)
            .copied()
            .collect::<Vec<_>>(),
    );
    let missed_during = missed(
        &received
            .summaries
            .iter()
            .filter(|s| (cut_start_ns..cut_end_ns).contains(&s.t_start_ns))
            .copied()
            .collect::<Vec<_>>(),
    );
    eprintln!(
        "{in_cut} episodes in the cut, longest start-to-start {:.2} s (before: {:.2} s); missed \
         deadlines in {missed_during} (before: {missed_before}); {not_sent} not sent, {missing} \
         missing at the learner; lost to the injected loss: {} transitions, {} episodes",
        longest_during as f64 / 1e9,
        longest_before as f64 / 1e9,
        injected[0],
        injected[1]
    );
    assert!(
        longest_during <= longest_before + longest_before / 5,
        "episodes {during_cut:?} ns apart in the cut, at most {longest_before} before"
    );
    assert!(
        missed_during == 0 || missed_before > 0,
        "{missed_during} episodes missed deadlines in the cut, none before"
    );

    // Over the whole run, the link cost no deadline: a run of as many episodes with the
    // learner on the same host missed at least as many.
    let episodes = received.summaries.len();
    let missed_with_link = missed(&received.summaries);
    let missed_alone = missed_on_one_host(&config, dir.path(), episodes);
    eprintln!(
        "{episodes} episodes: {missed_with_link} missed deadlines with the link, {missed_alone} \
         on one host"
    );
    assert!(
        missed_with_link <= missed_alone,
        "{missed_with_link} of {episodes} episodes missed deadlines with the link, \
         {missed_alone} on one host"
    );
}

/// The episodes that missed a deadline in a run of `episodes` episodes trained as the cut test
/// trains, but with the learner on the same host, over iceoryx2 alone; stopped the same way.
fn missed_on_one_host(config: &Path, dir: &Path, episodes: usize) -> usize {
    let prefix = unique_prefix("link-one-host");
    let run_dir = dir.join("one-host");
    let observer = Observer::open(&prefix);
    let mut learner = Running::spawn(&mut serve(
        Command::new(learner_binary()),
        &prefix,
        config,
        &run_dir,
    ));
    let mut controller = Running::spawn(&mut real_time_train(
        Command::new(controller_binary()),
        &prefix,
        config,
        &run_dir,
    ));
    let mut received = Received::default();
    let played = receive_until(
        &observer,
        &mut received,
        &mut [&mut controller, &mut learner],
        TIMEOUT_NS,
        |summaries| summaries.len() >= episodes,
    );
    let (controller_out, learner_out) = (stop(controller), stop(learner));
    assert!(
        played,
        "{} of {episodes} episodes on one host; controller {controller_out}; learner \
         {learner_out}",
        received.summaries.len()
    );
    missed(&received.summaries[..episodes])
}

#[test]
fn a_peer_without_a_certificate_from_the_labs_ca_reads_nothing_and_pushes_no_weights() {
    let hosts = TwoHosts::loopback();
    let dir = tempfile::tempdir().unwrap();
    let lab = lab_certificates(&dir.path().join("lab"), "127.0.0.1", &["hand"]);
    let foreign = lab_certificates(&dir.path().join("foreign"), "127.0.0.1", &["intruder"]);
    let config = real_time_config(dir.path());
    let (_, _) = (learner_binary(), controller_binary());
    let endpoint = format!("tls/127.0.0.1:{}", port(1));
    let (hand_prefix, rogue_prefix) = (unique_prefix("link-lab"), unique_prefix("link-rogue"));
    let hand_observer = Observer::open(&hand_prefix);
    // The intruder's learner offers trained weights of the right layout on its own host.
    let layout = rt_controller::training::setup::initial_layout(
        &shared::config::Settings::load_over(&config, None).unwrap(),
    );
    let weights = shared::policy::PolicyWeights::initial(layout, 3).unwrap();
    let rogue_learner = TestLearner::open(&rogue_prefix, layout.n_params());
    let mut rogue_link = workstation_link(
        &hosts,
        &rogue_prefix,
        (&endpoint, &foreign.join("intruder")),
        &[],
    );
    let mut controller = Running::spawn(
        real_time_train(
            hosts.command(Side::Hand, controller_binary()),
            &hand_prefix,
            &config,
            &dir.path().join("hand"),
        )
        .args(["--episodes", "8", "--listen", &endpoint, "--certs"])
        .arg(lab.join("hand")),
    );
    let mut hand = Received::default();
    let mut rogue = Received::default();
    let mut clock = MonotonicClock;
    let give_up_ns = clock.now_ns() + TIMEOUT_NS;
    while controller.try_status().is_none() && clock.now_ns() < give_up_ns {
        rogue_learner.publish_weights(&weights, 50);
        hand_observer.receive(&mut hand);
        rogue_learner.receive(&mut rogue);
        let now_ns = clock.now_ns();
        clock.sleep_until_ns(now_ns + 200_000_000);
    }
    hand_observer.receive(&mut hand);
    rogue_learner.receive(&mut rogue);
    let controller_out = stop(controller);
    assert!(
        rogue_link.try_status().is_none(),
        "the intruder's link gave up"
    );
    let rogue_out = stop(rogue_link);
    assert_eq!(hand.summaries.len(), 8, "controller {controller_out}");
    assert!(
        rogue.transitions.is_empty() && rogue.summaries.is_empty(),
        "the intruder read {} transitions and {} episodes; its link {rogue_out}",
        rogue.transitions.len(),
        rogue.summaries.len()
    );
    assert!(
        hand.summaries.iter().all(|s| s.policy_version == 0),
        "the controller played pushed weights: {:?}",
        policy_versions(&hand.summaries)
    );
    assert!(
        controller_out.contains("no peer (0 connections"),
        "controller {controller_out}"
    );
    assert!(rogue_out.contains("no peer (0 connections"), "{rogue_out}");
}

/// Both ends of a link in this process, on loopback, between the services under `hand` and
/// `ws`; the workstation's settings give it `ws_layout`.
fn both_ends(
    certs: &Path,
    port: u32,
    (hand, ws): (&str, &str),
    ws_layout: shared::policy::PolicyLayout,
) -> (shared::link::LinkThread, shared::link::LinkThread) {
    use shared::link::{CertificateDir, InjectedFaults, LinkEndpoint, LinkOptions, LinkRole};
    let endpoint = LinkEndpoint::parse(&format!("tls/127.0.0.1:{port}")).unwrap();
    let settings = shared::config::Settings::default();
    let end = |role, prefix: &str, dir: &str, layout| LinkOptions {
        role,
        endpoint: endpoint.clone(),
        certs: CertificateDir::open(&certs.join(dir)).unwrap(),
        prefix: prefix.to_owned(),
        transitions_buffer_len: 4096,
        layout,
        host: dir.to_owned(),
        faults: InjectedFaults::default(),
        clock: MonotonicClock::read_ns,
    };
    let hand_end =
        shared::link::spawn(end(LinkRole::Hand, hand, "hand", settings.policy_layout())).unwrap();
    let ws_end =
        shared::link::spawn(end(LinkRole::Workstation, ws, "workstation", ws_layout)).unwrap();
    (hand_end, ws_end)
}

#[test]
fn a_transition_crosses_one_way_and_weights_the_other_and_a_mismatched_peer_gets_neither() {
    use shared::msg::Transition;
    use shared::msg::services;
    let dir = tempfile::tempdir().unwrap();
    let certs = lab_certificates(dir.path(), "127.0.0.1", &["hand", "workstation"]);
    let layout = shared::config::Settings::default().policy_layout();
    let other = shared::policy::PolicyLayout {
        obs_dim: 6,
        ..layout
    };
    for (case, ws_layout) in [("agreed", layout), ("mismatched", other)] {
        let (hand, ws) = (
            unique_prefix(&format!("link-{case}-hand")),
            unique_prefix(&format!("link-{case}-ws")),
        );
        let offset = if case == "agreed" { 2 } else { 3 };
        let (hand_end, ws_end) = both_ends(&certs, port(offset), (&hand, &ws), ws_layout);
        let node = services::node::<iceoryx2::prelude::ipc::Service>("").unwrap();
        let tx = services::transitions(&node, &hand, 4096)
            .unwrap()
            .publisher_builder()
            .create()
            .unwrap();
        let learner = TestLearner::open(&ws, ws_layout.n_params());
        let weights_rx = services::weights(&node, &hand)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let weights = shared::policy::PolicyWeights::initial(ws_layout, 9).unwrap();
        let mut received = Received::default();
        let mut weights_seen = 0;
        let mut clock = MonotonicClock;
        let give_up_ns = clock.now_ns() + 10 * S;
        while clock.now_ns() < give_up_ns && (received.transitions.is_empty() || weights_seen == 0)
        {
            tx.send_copy(Transition {
                episode: 7,
                obs_len: 6,
                ..Transition::default()
            })
            .unwrap();
            learner.publish_weights(&weights, 4);
            learner.receive(&mut received);
            while let Some(sample) = weights_rx.receive().unwrap() {
                assert_eq!(sample.user_header().version, 4);
                assert_eq!(sample.payload(), weights.params());
                weights_seen += 1;
            }
            let now_ns = clock.now_ns();
            clock.sleep_until_ns(now_ns + 50_000_000);
        }
        let (hand_stats, ws_stats) = (hand_end.finish().unwrap(), ws_end.finish().unwrap());
        if case == "agreed" {
            assert!(
                !received.transitions.is_empty() && weights_seen > 0,
                "{} transitions, {weights_seen} weights; {hand_stats}; {ws_stats}",
                received.transitions.len()
            );
            assert_eq!(received.transitions[0].episode, 7);
            assert_eq!(hand_stats.peer.as_deref(), Some("workstation"));
        } else {
            assert!(
                received.transitions.is_empty() && weights_seen == 0,
                "a mismatched peer got data: {hand_stats}; {ws_stats}"
            );
            assert!(
                hand_stats.refused_hellos > 0 && ws_stats.refused_hellos > 0,
                "{hand_stats}; {ws_stats}"
            );
            assert_eq!(hand_stats.connections + ws_stats.connections, 0);
        }
    }
}
