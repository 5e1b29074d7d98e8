//! Stale iceoryx2 resources of a crashed controller are cleaned up when the next one starts:
//! a child process opens the controller's services and is SIGKILLed; a new controller on the
//! same prefix then creates its node (which removes dead nodes' resources) and publishes.
//! The transitions service allows a single publisher, so this fails if the dead one lingers.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use rt_controller::clock::{Clock, MonotonicClock};
use rt_controller::ipc::publisher::{PublisherConfig, TransitionPublisher};

const CHILD_ENV: &str = "SOUNDTAP_IPC_CLEANUP_CHILD";

fn config(prefix: &str, node_name: &str) -> PublisherConfig {
    PublisherConfig {
        prefix: prefix.to_owned(),
        node_name: node_name.to_owned(),
        queue_capacity: 64,
        transitions_buffer: 64,
        heartbeat_period_ns: 100_000_000,
        episode_log: None,
    }
}

/// Nodes named `name` that iceoryx2 lists as dead.
fn dead_nodes_named(name: &str) -> usize {
    let mut dead = 0;
    Node::<ipc::Service>::list(Config::global_config(), |state| {
        if let NodeState::Dead(view) = state
            && view
                .details()
                .as_ref()
                .is_some_and(|d| d.name().as_str() == name)
        {
            dead += 1;
        }
        CallbackProgression::Continue
    })
    .unwrap();
    dead
}

/// The child: opens the services as a controller, says READY, then waits to be killed.
#[test]
#[ignore = "child process of the cleanup test"]
fn child_holds_the_services() {
    let Some(prefix) = std::env::var_os(CHILD_ENV) else {
        return;
    };
    let prefix = prefix.to_string_lossy().into_owned();
    let publisher = TransitionPublisher::spawn::<ipc::Service, _>(
        config(&prefix, &child_name(&prefix)),
        MonotonicClock,
    )
    .unwrap();
    println!("READY");
    let mut clock = MonotonicClock;
    let give_up_ns = clock.now_ns() + 60_000_000_000;
    while clock.now_ns() < give_up_ns {
        let now = clock.now_ns();
        clock.sleep_until_ns(now + 10_000_000);
    }
    drop(publisher);
}

fn child_name(prefix: &str) -> String {
    format!("{prefix}-child")
}

#[test]
fn a_killed_controller_leaves_nothing_that_stops_the_next_one() {
    let prefix = format!("test-{}-cleanup", std::process::id());
    let exe = std::env::current_exe().unwrap();
    let mut child = Command::new(exe)
        .args([
            "--ignored",
            "--exact",
            "child_holds_the_services",
            "--nocapture",
        ])
        .env(CHILD_ENV, &prefix)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let ready = BufReader::new(stdout)
        .lines()
        .map_while(Result::ok)
        .any(|line| line.contains("READY"));
    assert!(ready, "the child never opened the services");
    child.kill().unwrap();
    child.wait().unwrap();
    assert_eq!(dead_nodes_named(&child_name(&prefix)), 1);

    let next =
        TransitionPublisher::spawn::<ipc::Service, _>(config(&prefix, "next"), MonotonicClock)
            .expect("a new controller on the dead one's services");
    assert_eq!(dead_nodes_named(&child_name(&prefix)), 0);
    let stats = next.finish().unwrap();
    assert_eq!(stats.send_errors, 0);
}
