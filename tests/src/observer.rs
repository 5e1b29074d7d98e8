//! A third party on a run's services, for tests of a real controller and a real learner:
//! [`Observer`] subscribes to the transitions and the episode summaries next to the learner and
//! lists the iceoryx2 resources under the run's prefix ([`Resources`]); [`nodes_still_listed`],
//! [`services_under`] and [`files_naming`] say afterwards what is left of them.
//!
//! iceoryx2 names its files after the ids of the things they belong to: a service's static
//! config after its hash (`<root>/services/iox2_<hash>.service`), its dynamic config after its
//! unique id, a node's directory after the node id, a publisher's data segment, a connection
//! or a listener's event after the port ids (mostly in `/dev/shm`). So a file whose name holds
//! one of a run's ids belongs to that run.
//!
//! [`receive_until`] waits for the summaries a test needs; [`policy_versions`] and [`distinct`]
//! read the policy versions off them.

use std::collections::BTreeSet;
use std::fmt::Debug;
use std::path::{Path, PathBuf};

use iceoryx2::config::Config;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{PortFactory, publish_subscribe};
use shared::msg::services::{self, EventService, PubSubService, TRANSITIONS_BUFFER_DEFAULT};
use shared::msg::{EpisodeFlags, EpisodeSummary, Heartbeat, Transition, WeightsHeader};

use rt_controller::clock::{Clock, MonotonicClock};

use crate::child::Running;
use crate::learner::Received;

/// Where POSIX shared memory lives on Linux; iceoryx2 keeps its segments there.
const SHM_DIR: &str = "/dev/shm";

/// The ids of a run's iceoryx2 resources, as they appear in file names (decimal ids, hex
/// hashes).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Resources {
    /// Service names.
    pub services: BTreeSet<String>,
    /// Service hashes and unique service ids.
    pub service_ids: BTreeSet<String>,
    /// Ids of the nodes attached to the services, other than the observer's.
    pub nodes: BTreeSet<u128>,
    /// Ids of the ports (publishers, subscribers, notifiers, listeners) of those nodes.
    pub ports: BTreeSet<u128>,
}

impl Resources {
    /// Every id, as a string to look for in file names.
    pub fn ids(&self) -> Vec<String> {
        self.service_ids
            .iter()
            .cloned()
            .chain(self.nodes.iter().map(u128::to_string))
            .chain(self.ports.iter().map(u128::to_string))
            .collect()
    }
}

/// Subscribers on a run's transitions and episode summaries, and handles on all of its services
/// (no other ports), on a node of its own (`ipc` transport).
#[derive(Debug)]
pub struct Observer {
    transitions: Subscriber<ipc::Service, Transition, ()>,
    episodes: Subscriber<ipc::Service, EpisodeSummary, ()>,
    transitions_service: PubSubService<ipc::Service, Transition>,
    ready_service: EventService<ipc::Service>,
    episodes_service: PubSubService<ipc::Service, EpisodeSummary>,
    weights_service: PubSubService<ipc::Service, [f32], WeightsHeader>,
    status_service: PubSubService<ipc::Service, Heartbeat>,
    // Declared last: ports and services are dropped before their node.
    node: Node<ipc::Service>,
}

impl Observer {
    /// Opens (or creates, with the processes' QoS) every service under `prefix` and subscribes
    /// to the transitions (the second of the two subscribers the service allows, next to the
    /// learner) and the episode summaries.
    pub fn open(prefix: &str) -> Self {
        set_log_level(LogLevel::Error);
        let node = services::node::<ipc::Service>(&format!("{prefix}-observer")).unwrap();
        let transitions_service =
            services::transitions(&node, prefix, TRANSITIONS_BUFFER_DEFAULT).unwrap();
        let transitions = transitions_service
            .subscriber_builder()
            .buffer_size(TRANSITIONS_BUFFER_DEFAULT)
            .create()
            .unwrap();
        let episodes_service = services::episodes(&node, prefix).unwrap();
        let episodes = episodes_service.subscriber_builder().create().unwrap();
        Self {
            transitions,
            episodes,
            transitions_service,
            ready_service: services::transitions_ready(&node, prefix).unwrap(),
            episodes_service,
            weights_service: services::weights(&node, prefix).unwrap(),
            status_service: services::status(&node, prefix).unwrap(),
            node,
        }
    }

    /// Moves everything waiting into `into`; returns how many messages arrived.
    pub fn receive(&self, into: &mut Received) -> usize {
        let mut n = 0;
        while let Some(sample) = self.transitions.receive().unwrap() {
            into.transitions.push(*sample.payload());
            n += 1;
        }
        while let Some(sample) = self.episodes.receive().unwrap() {
            into.summaries.push(*sample.payload());
            n += 1;
        }
        n
    }

    /// The resources of the run's services as they are now: the services, the other nodes
    /// attached to them and those nodes' ports.
    pub fn resources(&self) -> Resources {
        let mut found = Resources::default();
        let own = self.node.id().value();
        pub_sub_resources(&self.transitions_service, own, &mut found);
        pub_sub_resources(&self.episodes_service, own, &mut found);
        pub_sub_resources(&self.weights_service, own, &mut found);
        pub_sub_resources(&self.status_service, own, &mut found);
        let ready = &self.ready_service;
        service_resources(ready, own, &mut found);
        ready.dynamic_config().list_listeners(|l| {
            if l.node_id.value() != own {
                found.ports.insert(l.listener_id.value());
            }
            CallbackProgression::Continue
        });
        ready.dynamic_config().list_notifiers(|n| {
            if n.node_id.value() != own {
                found.ports.insert(n.notifier_id.value());
            }
            CallbackProgression::Continue
        });
        found
    }
}

/// Adds a service's name, ids and nodes other than `own`.
fn service_resources<F: PortFactory<Service = ipc::Service>>(
    factory: &F,
    own: u128,
    into: &mut Resources,
) {
    into.services.insert(factory.name().to_string());
    into.service_ids
        .insert(factory.service_hash().as_str().to_owned());
    into.service_ids
        .insert(factory.unique_service_id().value().to_string());
    factory
        .nodes(|state| {
            let id = state.node_id().value();
            if id != own {
                into.nodes.insert(id);
            }
            CallbackProgression::Continue
        })
        .unwrap();
}

/// [`service_resources`] plus the publishers and subscribers of nodes other than `own`.
fn pub_sub_resources<P, H>(
    factory: &publish_subscribe::PortFactory<ipc::Service, P, H>,
    own: u128,
    into: &mut Resources,
) where
    P: Debug + IceoryxSend + ?Sized,
    H: Debug + ZeroCopySend,
{
    service_resources(factory, own, into);
    factory.dynamic_config().list_publishers(|p| {
        if p.node_id.value() != own {
            into.ports.insert(p.publisher_id.value());
        }
        CallbackProgression::Continue
    });
    factory.dynamic_config().list_subscribers(|s| {
        if s.node_id.value() != own {
            into.ports.insert(s.subscriber_id.value());
        }
        CallbackProgression::Continue
    });
}

/// Those of `nodes` that iceoryx2 still lists, alive or dead.
pub fn nodes_still_listed(nodes: &BTreeSet<u128>) -> Vec<u128> {
    let mut listed = Vec::new();
    Node::<ipc::Service>::list(Config::global_config(), |state| {
        let id = state.node_id().value();
        if nodes.contains(&id) {
            listed.push(id);
        }
        CallbackProgression::Continue
    })
    .unwrap();
    listed
}

/// Names of the services that exist under `prefix`.
pub fn services_under(prefix: &str) -> Vec<String> {
    let start = format!("{prefix}/");
    let mut names = Vec::new();
    ipc::Service::list(Config::global_config(), |details| {
        let name = details.static_details.name().to_string();
        if name.starts_with(&start) {
            names.push(name);
        }
        CallbackProgression::Continue
    })
    .unwrap();
    names
}

/// The files and directories under iceoryx2's root directory and in `/dev/shm` whose names
/// contain one of `ids`.
pub fn files_naming(ids: &[String]) -> Vec<PathBuf> {
    let root = Config::global_config().global.root_path().to_string();
    let mut found = Vec::new();
    for dir in [Path::new(&root), Path::new(SHM_DIR)] {
        walk(dir, &mut |path| {
            let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
            if name.is_some_and(|name| ids.iter().any(|id| name.contains(id.as_str()))) {
                found.push(path.to_path_buf());
            }
        });
    }
    found
}

/// Calls `visit` with every entry under `dir`, depth first; entries that vanish meanwhile
/// (other processes' resources come and go) are skipped.
fn walk(dir: &Path, visit: &mut dyn FnMut(&Path)) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        visit(&path);
        if entry.file_type().is_ok_and(|t| t.is_dir()) {
            walk(&path, visit);
        }
    }
}

/// Versions of the episodes the policy played (not the warm start's script), in order.
pub fn policy_versions(summaries: &[EpisodeSummary]) -> Vec<u64> {
    summaries
        .iter()
        .filter(|s| !EpisodeFlags(s.flags).contains(EpisodeFlags::SCRIPTED))
        .map(|s| s.policy_version)
        .collect()
}

/// The distinct versions of `versions`, in order of first appearance.
pub fn distinct(versions: &[u64]) -> Vec<u64> {
    let mut out: Vec<u64> = Vec::new();
    for &v in versions {
        if !out.contains(&v) {
            out.push(v);
        }
    }
    out
}

/// How many distinct policy versions newer than `before` played the `summaries`' episodes.
pub fn versions_newer_than(summaries: &[EpisodeSummary], before: u64) -> usize {
    distinct(&policy_versions(summaries))
        .iter()
        .filter(|&&v| v > before)
        .count()
}

/// Receives on `observer` into `received` until `done` holds for the summaries (true), one of
/// `children` has exited or `timeout_ns` passes (false).
pub fn receive_until(
    observer: &Observer,
    received: &mut Received,
    children: &mut [&mut Running],
    timeout_ns: u64,
    done: impl Fn(&[EpisodeSummary]) -> bool,
) -> bool {
    let mut clock = MonotonicClock;
    let give_up_ns = clock.now_ns() + timeout_ns;
    loop {
        observer.receive(received);
        if done(&received.summaries) {
            return true;
        }
        let now_ns = clock.now_ns();
        if now_ns >= give_up_ns || children.iter_mut().any(|c| c.try_status().is_some()) {
            return false;
        }
        clock.sleep_until_ns(now_ns + 20_000_000);
    }
}
