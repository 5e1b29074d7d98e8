//! The non-real-time publisher thread: [`TransitionPublisher`] drains the loop's
//! [`Outbox`] into iceoryx2, stamps `t_send_ns`, wakes the learner, writes the episode log
//! and sends the controller's heartbeat at a fixed rate.
//!
//! The loop never touches iceoryx2 on its deadline path: an iceoryx2 0.10 loan allocates once
//! per sample, so the loop pushes finished episodes into the preallocated [`OutboundQueue`]
//! (through [`Outbox::push_episode`], which also unparks this thread) and this thread does
//! the sending.
//!
//! # What the thread allocates
//! Per transition, summary and heartbeat sent: one small allocation inside iceoryx2 (each loan
//! wraps the sample's state in a new `Arc`). Per logged record: occasionally the growth of the
//! log's reused encoding buffer and of the file buffer. `notify()` allocates nothing. Set-up (node, services, ports, log file)
//! allocates once.
//!
//! # Latency
//! The first transition of an episode reaches a thread that has just woken on a cold core,
//! where an iceoryx2 loan takes several microseconds. So the thread keeps one transition
//! sample loaned ahead ([`SpareSample`]), taken while it is idle after draining the queue;
//! the first transition of the next episode is then only written and sent. `t_send_ns` is
//! stamped before the sample is taken, so a loan made on the path still counts in the
//! transport's latency.
//!
//! # At exit
//! [`TransitionPublisher::finish`] publishes everything still queued before the ports close.
//! A subscriber that has polled at least once while the publisher lived keeps the samples it
//! has not read yet after the publisher is gone (iceoryx2 keeps a departed sender's
//! connection while it holds data); one that never polled loses them.
//!
//! # Liveness
//! Each send reports how many subscribers received the sample. When transitions reach nobody,
//! the thread logs once that no learner listens (the controller keeps playing its current
//! policy) and logs again when one subscribes; [`Outbox::listeners`] exposes the count.

use std::mem::MaybeUninit;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc;
use std::thread::{JoinHandle, Thread};
use std::time::Duration;

use iceoryx2::port::SendError;
use iceoryx2::prelude::*;
use iceoryx2::sample_mut_uninit::SampleMutUninit;
use shared::episode_log::{EpisodeLogWriter, LogError, LogRecord};
use shared::msg::services::{self, ServiceError};
use shared::msg::{EpisodeSummary, Transition};
use thiserror::Error;

use super::queue::{DropCounts, OutboundQueue, Outgoing, QueueFull, StatusBoard};
use crate::clock::Clock;

/// Longest the thread sleeps between looks at the queue when nobody wakes it.
const IDLE_WAIT: Duration = Duration::from_millis(5);

/// Where and how the publisher thread publishes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PublisherConfig {
    /// Service-name prefix (`{prefix}/transitions`, ...); unique per test.
    pub prefix: String,
    /// iceoryx2 node name of the thread.
    pub node_name: String,
    /// Messages the outbound queue holds: at least one rollout of transitions plus its
    /// summaries and a margin.
    pub queue_capacity: usize,
    /// Subscriber buffer of the transitions service (at least one rollout).
    pub transitions_buffer: usize,
    /// Time between heartbeats on the thread's clock (ns).
    pub heartbeat_period_ns: u64,
    /// The run's episode log, created by the thread (the file must not exist).
    pub episode_log: Option<PathBuf>,
}

/// The publisher thread could not start or failed.
#[derive(Debug, Error)]
pub enum PublisherError {
    /// A service, node or port could not be set up.
    #[error("publisher set-up failed")]
    Service(#[from] ServiceError),
    /// The transitions-ready notifier could not be created.
    #[error("cannot create the transitions-ready notifier")]
    Notifier(#[source] iceoryx2::port::notifier::NotifierCreateError),
    /// The episode log could not be created.
    #[error("cannot create the episode log")]
    Log(#[from] LogError),
    /// The operating system refused to start the thread.
    #[error("cannot start the publisher thread")]
    Spawn(#[source] std::io::Error),
    /// The thread panicked.
    #[error("the publisher thread panicked")]
    Panicked,
}

/// Counters the thread keeps, readable while it runs.
#[derive(Debug, Default)]
struct Counters {
    transitions_sent: AtomicU64,
    summaries_sent: AtomicU64,
    heartbeats_sent: AtomicU64,
    send_errors: AtomicU64,
    log_errors: AtomicU64,
    listeners: AtomicUsize,
}

/// What the publisher thread did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PublisherStats {
    /// Transitions handed to iceoryx2.
    pub transitions_sent: u64,
    /// Episode summaries handed to iceoryx2.
    pub summaries_sent: u64,
    /// Heartbeats sent.
    pub heartbeats_sent: u64,
    /// Sends or notifications iceoryx2 refused.
    pub send_errors: u64,
    /// Episode-log writes that failed.
    pub log_errors: u64,
    /// Episodes the queue dropped because it was full.
    pub dropped: DropCounts,
}

/// The loop's end of the publisher: a cheap clonable handle on the queue and the status board.
#[derive(Debug, Clone)]
pub struct Outbox {
    queue: Arc<OutboundQueue>,
    status: Arc<StatusBoard>,
    counters: Arc<Counters>,
    waker: Option<Thread>,
}

impl Outbox {
    /// An outbox that nothing drains: for tests and runs without IPC, read it with
    /// [`Outbox::queue`].
    pub fn detached(queue_capacity: usize) -> Self {
        Self {
            queue: Arc::new(OutboundQueue::new(queue_capacity)),
            status: Arc::new(StatusBoard::default()),
            counters: Arc::new(Counters::default()),
            waker: None,
        }
    }

    /// Queues a finished episode and wakes the publisher thread; never blocks or allocates.
    pub fn push_episode(
        &self,
        transitions: &[Transition],
        summary: &EpisodeSummary,
    ) -> Result<(), QueueFull> {
        let pushed = self.queue.push_episode(transitions, summary);
        if let Some(thread) = &self.waker {
            thread.unpark();
        }
        pushed
    }

    /// The queue itself.
    pub fn queue(&self) -> &OutboundQueue {
        &self.queue
    }

    /// The board the heartbeat reports.
    pub fn status(&self) -> &StatusBoard {
        &self.status
    }

    /// Subscribers that received the newest transition (0 when no learner listens).
    pub fn listeners(&self) -> usize {
        self.counters.listeners.load(Ordering::Relaxed)
    }

    /// The thread's counters so far.
    pub fn stats(&self) -> PublisherStats {
        let c = &self.counters;
        PublisherStats {
            transitions_sent: c.transitions_sent.load(Ordering::Relaxed),
            summaries_sent: c.summaries_sent.load(Ordering::Relaxed),
            heartbeats_sent: c.heartbeats_sent.load(Ordering::Relaxed),
            send_errors: c.send_errors.load(Ordering::Relaxed),
            log_errors: c.log_errors.load(Ordering::Relaxed),
            dropped: self.queue.dropped(),
        }
    }
}

/// The publisher thread and its outbox.
#[derive(Debug)]
pub struct TransitionPublisher {
    outbox: Outbox,
    stop: Arc<AtomicBool>,
    thread: JoinHandle<()>,
}

impl TransitionPublisher {
    /// Starts the thread on transport `S`, with `clock` for `t_send_ns` and heartbeats. Returns
    /// once the node, services, ports and log are set up, or with the error that stopped them.
    pub fn spawn<S, C>(config: PublisherConfig, clock: C) -> Result<Self, PublisherError>
    where
        S: Service,
        C: Clock + Send + 'static,
    {
        let queue = Arc::new(OutboundQueue::new(config.queue_capacity));
        let status = Arc::new(StatusBoard::default());
        let counters = Arc::new(Counters::default());
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = mpsc::sync_channel(1);
        let worker = Worker {
            queue: Arc::clone(&queue),
            status: Arc::clone(&status),
            counters: Arc::clone(&counters),
            stop: Arc::clone(&stop),
        };
        let thread = std::thread::Builder::new()
            .name("publisher".into())
            .spawn(move || worker.run::<S, C>(&config, clock, &ready_tx))
            .map_err(PublisherError::Spawn)?;
        match ready_rx.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                let _ = thread.join();
                return Err(e);
            }
            Err(_) => return Err(PublisherError::Panicked),
        }
        let outbox = Outbox {
            queue,
            status,
            counters,
            waker: Some(thread.thread().clone()),
        };
        Ok(Self {
            outbox,
            stop,
            thread,
        })
    }

    /// A handle for the loop.
    pub fn outbox(&self) -> Outbox {
        self.outbox.clone()
    }

    /// Publishes everything still queued, sends a last heartbeat, flushes the log and stops.
    pub fn finish(self) -> Result<PublisherStats, PublisherError> {
        self.stop.store(true, Ordering::SeqCst);
        self.thread.thread().unpark();
        self.thread.join().map_err(|_| PublisherError::Panicked)?;
        Ok(self.outbox.stats())
    }
}

/// The thread's state.
struct Worker {
    queue: Arc<OutboundQueue>,
    status: Arc<StatusBoard>,
    counters: Arc<Counters>,
    stop: Arc<AtomicBool>,
}

/// A transition sample loaned ahead of the transition that will fill it.
type SpareSample<S> = Option<SampleMutUninit<S, MaybeUninit<Transition>, ()>>;

/// The iceoryx2 ports the thread sends on.
struct Ports<S: Service> {
    transitions: iceoryx2::port::publisher::Publisher<S, Transition, ()>,
    ready: iceoryx2::port::notifier::Notifier<S>,
    episodes: iceoryx2::port::publisher::Publisher<S, EpisodeSummary, ()>,
    status: iceoryx2::port::publisher::Publisher<S, shared::msg::Heartbeat, ()>,
}

fn open_ports<S: Service>(
    node: &Node<S>,
    config: &PublisherConfig,
) -> Result<Ports<S>, PublisherError> {
    use services::ServiceKind;
    let publisher_error = |kind| move |source| ServiceError::Publisher { kind, source };
    let prefix = config.prefix.as_str();
    let transitions = services::transitions(node, prefix, config.transitions_buffer)?
        .publisher_builder()
        .create()
        .map_err(publisher_error(ServiceKind::Transitions))?;
    let ready = services::transitions_ready(node, prefix)?
        .notifier_builder()
        .create()
        .map_err(PublisherError::Notifier)?;
    let episodes = services::episodes(node, prefix)?
        .publisher_builder()
        .create()
        .map_err(publisher_error(ServiceKind::Episodes))?;
    let status = services::status(node, prefix)?
        .publisher_builder()
        .create()
        .map_err(publisher_error(ServiceKind::Status))?;
    Ok(Ports {
        transitions,
        ready,
        episodes,
        status,
    })
}

impl Worker {
    fn run<S: Service, C: Clock>(
        self,
        config: &PublisherConfig,
        clock: C,
        ready_tx: &mpsc::SyncSender<Result<(), PublisherError>>,
    ) {
        let setup = services::node::<S>(&config.node_name)
            .map_err(PublisherError::from)
            .and_then(|node| {
                let ports = open_ports(&node, config)?;
                let log = match &config.episode_log {
                    Some(path) => Some(EpisodeLogWriter::create(path)?),
                    None => None,
                };
                Ok((node, ports, log))
            });
        let (_node, ports, log) = match setup {
            Ok(parts) => {
                let _ = ready_tx.send(Ok(()));
                parts
            }
            Err(e) => {
                let _ = ready_tx.send(Err(e));
                return;
            }
        };
        self.serve(config, &clock, &ports, log);
    }

    fn serve<S: Service, C: Clock>(
        &self,
        config: &PublisherConfig,
        clock: &C,
        ports: &Ports<S>,
        mut log: Option<EpisodeLogWriter>,
    ) {
        let mut next_heartbeat_ns = clock.now_ns();
        let mut warned_no_listener = false;
        let mut spare: SpareSample<S> = None;
        loop {
            let stopping = self.stop.load(Ordering::SeqCst);
            while let Some(message) = self.queue.pop() {
                self.publish(message, clock, ports, &mut spare, log.as_mut());
            }
            if spare.is_none() {
                // A failed loan here is retried, and counted, when the next transition is sent.
                spare = ports.transitions.loan_uninit().ok();
            }
            self.note_listeners(&config.prefix, &mut warned_no_listener);
            let now_ns = clock.now_ns();
            if stopping || now_ns >= next_heartbeat_ns {
                self.heartbeat(now_ns, ports);
                next_heartbeat_ns = now_ns.saturating_add(config.heartbeat_period_ns);
            }
            if stopping && self.queue.is_empty() {
                break;
            }
            std::thread::park_timeout(IDLE_WAIT);
        }
        if let Some(writer) = log.as_mut() {
            self.count_log(writer.flush());
        }
    }

    fn publish<S: Service, C: Clock>(
        &self,
        message: Outgoing,
        clock: &C,
        ports: &Ports<S>,
        spare: &mut SpareSample<S>,
        log: Option<&mut EpisodeLogWriter>,
    ) {
        let c = &self.counters;
        match message {
            Outgoing::Transition(mut t) => {
                t.t_send_ns = clock.now_ns();
                let sample = match spare.take() {
                    Some(sample) => Ok(sample),
                    None => ports.transitions.loan_uninit(),
                };
                let sent = sample
                    .map_err(SendError::from)
                    .and_then(|sample| sample.write_payload(t).send());
                match sent {
                    Ok(receivers) => {
                        c.listeners.store(receivers, Ordering::Relaxed);
                        c.transitions_sent.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(_) => {
                        c.send_errors.fetch_add(1, Ordering::Relaxed);
                    }
                }
                if let Some(writer) = log {
                    self.count_log(writer.append(&LogRecord::Transition(t)));
                }
            }
            Outgoing::Summary(s) => {
                match ports.episodes.send_copy(s) {
                    Ok(_) => c.summaries_sent.fetch_add(1, Ordering::Relaxed),
                    Err(_) => c.send_errors.fetch_add(1, Ordering::Relaxed),
                };
                // The episode is complete: wake the learner once for the whole batch.
                if ports.ready.notify().is_err() {
                    c.send_errors.fetch_add(1, Ordering::Relaxed);
                }
                if let Some(writer) = log {
                    self.count_log(writer.append(&LogRecord::Summary(s)));
                    self.count_log(writer.flush());
                }
            }
        }
    }

    fn heartbeat<S: Service>(&self, now_ns: u64, ports: &Ports<S>) {
        let beat = self
            .status
            .heartbeat(now_ns, self.queue.dropped().transitions);
        let counter = match ports.status.send_copy(beat) {
            Ok(_) => &self.counters.heartbeats_sent,
            Err(_) => &self.counters.send_errors,
        };
        counter.fetch_add(1, Ordering::Relaxed);
    }

    fn note_listeners(&self, prefix: &str, warned: &mut bool) {
        if self.counters.transitions_sent.load(Ordering::Relaxed) == 0 {
            return;
        }
        let listeners = self.counters.listeners.load(Ordering::Relaxed);
        if listeners == 0 && !*warned {
            tracing::warn!(
                "no learner subscribes to {prefix}/transitions; the controller keeps playing its current policy"
            );
            *warned = true;
        } else if listeners > 0 && *warned {
            tracing::info!("a learner subscribes to {prefix}/transitions again");
            *warned = false;
        }
    }

    fn count_log(&self, result: Result<(), LogError>) {
        if result.is_err() {
            self.counters.log_errors.fetch_add(1, Ordering::Relaxed);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::{MonotonicClock, SimClock};
    use iceoryx2::port::listener::Listener;
    use iceoryx2::port::subscriber::Subscriber;
    use shared::episode_log::EpisodeLogReader;
    use shared::msg::{Heartbeat, Phase, ProcessRole};

    type Local = local::Service;

    fn prefix(test: &str) -> String {
        format!("test-{}-publisher-{test}", std::process::id())
    }

    fn config(prefix: &str) -> PublisherConfig {
        PublisherConfig {
            prefix: prefix.to_owned(),
            node_name: "controller-publisher".to_owned(),
            queue_capacity: 256,
            transitions_buffer: 256,
            heartbeat_period_ns: 1_000_000_000,
            episode_log: None,
        }
    }

    /// The learner's side of the services.
    struct Learner {
        transitions: Subscriber<Local, Transition, ()>,
        episodes: Subscriber<Local, EpisodeSummary, ()>,
        status: Subscriber<Local, Heartbeat, ()>,
        ready: Listener<Local>,
        _node: Node<Local>,
    }

    fn learner(prefix: &str) -> Learner {
        let node = services::node::<Local>("learner").unwrap();
        Learner {
            transitions: services::transitions(&node, prefix, 256)
                .unwrap()
                .subscriber_builder()
                .create()
                .unwrap(),
            episodes: services::episodes(&node, prefix)
                .unwrap()
                .subscriber_builder()
                .create()
                .unwrap(),
            status: services::status(&node, prefix)
                .unwrap()
                .subscriber_builder()
                .create()
                .unwrap(),
            ready: services::transitions_ready(&node, prefix)
                .unwrap()
                .listener_builder()
                .create()
                .unwrap(),
            _node: node,
        }
    }

    /// Polls `f` until it returns `Some`, for at most 10 s of real time.
    fn eventually<T>(mut f: impl FnMut() -> Option<T>) -> T {
        let mut clock = MonotonicClock;
        let give_up_ns = clock.now_ns() + 10_000_000_000;
        loop {
            if let Some(value) = f() {
                return value;
            }
            assert!(clock.now_ns() < give_up_ns, "timed out");
            let now = clock.now_ns();
            clock.sleep_until_ns(now + 1_000_000);
        }
    }

    fn episode(n: u32, episode: u32) -> (Vec<Transition>, EpisodeSummary) {
        let transitions = (0..n)
            .map(|step| Transition {
                episode,
                step,
                done: u8::from(step + 1 == n),
                ..Transition::default()
            })
            .collect();
        let summary = EpisodeSummary {
            episode,
            n_steps: n,
            ..EpisodeSummary::default()
        };
        (transitions, summary)
    }

    #[test]
    fn an_episode_reaches_the_learner_in_order_stamped_then_its_summary_and_a_wake_up() {
        let prefix = prefix("order");
        let learner = learner(&prefix);
        let clock = SimClock::new(5_000);
        let sut = TransitionPublisher::spawn::<Local, _>(config(&prefix), clock.clone()).unwrap();
        clock.advance_ns(2_777);
        let (transitions, summary) = episode(3, 7);
        sut.outbox().push_episode(&transitions, &summary).unwrap();

        let mut got = Vec::new();
        eventually(|| {
            while let Some(sample) = learner.transitions.receive().unwrap() {
                got.push(*sample.payload());
            }
            (got.len() == 3).then_some(())
        });
        for (k, t) in got.iter().enumerate() {
            assert_eq!((t.episode, t.step), (7, k as u32));
            assert_eq!(t.t_send_ns, 7_777);
        }
        let summary_got = eventually(|| learner.episodes.receive().unwrap());
        assert_eq!(*summary_got.payload(), summary);
        let mut wake_ups = 0;
        learner
            .ready
            .timed_wait(|_| wake_ups += 1, Duration::from_secs(10))
            .unwrap();
        assert!(wake_ups >= 1);
        assert_eq!(sut.outbox().listeners(), 1);
        let stats = sut.finish().unwrap();
        assert_eq!((stats.transitions_sent, stats.summaries_sent), (3, 1));
        assert_eq!(stats.send_errors, 0);
    }

    #[test]
    fn heartbeats_report_the_status_board_once_per_period_of_the_clock() {
        let prefix = prefix("heartbeat");
        let learner = learner(&prefix);
        let clock = SimClock::new(1_000);
        let sut = TransitionPublisher::spawn::<Local, _>(config(&prefix), clock.clone()).unwrap();
        let first = eventually(|| learner.status.receive().unwrap());
        assert_eq!(first.payload().t_ns, 1_000);
        assert_eq!(first.payload().role, ProcessRole::Controller as u8);
        let outbox = sut.outbox();
        outbox.status().set_phase(Phase::Running);
        outbox.status().set_episodes(3);
        // No time passes on the clock: no heartbeat is due.
        outbox
            .push_episode(&[], &EpisodeSummary::default())
            .unwrap();
        eventually(|| learner.episodes.receive().unwrap());
        assert!(learner.status.receive().unwrap().is_none());
        clock.advance_ns(1_000_000_000);
        let second = eventually(|| learner.status.receive().unwrap());
        assert_eq!(second.payload().t_ns, 1_000_001_000);
        assert_eq!(second.payload().phase, Phase::Running as u8);
        assert_eq!(second.payload().episodes, 3);
        sut.finish().unwrap();
    }

    #[test]
    fn without_a_learner_transitions_reach_nobody_and_publishing_goes_on() {
        let prefix = prefix("nobody");
        let sut =
            TransitionPublisher::spawn::<Local, _>(config(&prefix), SimClock::new(0)).unwrap();
        for e in 0..3 {
            let (transitions, summary) = episode(20, e);
            sut.outbox().push_episode(&transitions, &summary).unwrap();
        }
        let outbox = sut.outbox();
        let stats = sut.finish().unwrap();
        assert_eq!(stats.transitions_sent, 60);
        assert_eq!(stats.summaries_sent, 3);
        assert_eq!(stats.send_errors, 0);
        assert_eq!(outbox.listeners(), 0);
    }

    #[test]
    fn finish_publishes_everything_queued_and_the_log_holds_it() {
        let prefix = prefix("log");
        let learner = learner(&prefix);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("episodes.log");
        let mut config = config(&prefix);
        config.episode_log = Some(path.clone());
        let sut = TransitionPublisher::spawn::<Local, _>(config, SimClock::new(99)).unwrap();
        // A subscriber connects to a publisher when it looks for samples; once connected,
        // what it has not read yet survives the publisher's departure.
        assert!(learner.transitions.receive().unwrap().is_none());
        let (transitions, summary) = episode(10, 0);
        sut.outbox().push_episode(&transitions, &summary).unwrap();
        let stats = sut.finish().unwrap();
        assert_eq!(stats.transitions_sent, 10);
        assert_eq!(stats.log_errors, 0);
        let mut received = 0;
        while learner.transitions.receive().unwrap().is_some() {
            received += 1;
        }
        assert_eq!(received, 10);
        let log = EpisodeLogReader::read(&path).unwrap();
        assert_eq!(log.records.len(), 11);
        assert_eq!(log.skipped_bytes, 0);
        let LogRecord::Transition(first) = &log.records[0] else {
            panic!("the log starts with a summary");
        };
        assert_eq!(first.t_send_ns, 99);
        assert!(matches!(log.records[10], LogRecord::Summary(_)));
    }

    #[test]
    fn a_full_queue_drops_whole_episodes_and_the_heartbeat_reports_them() {
        let prefix = prefix("full");
        let learner = learner(&prefix);
        let mut config = config(&prefix);
        config.queue_capacity = 30;
        let clock = SimClock::new(0);
        let sut = TransitionPublisher::spawn::<Local, _>(config, clock.clone()).unwrap();
        let outbox = sut.outbox();
        let (transitions, summary) = episode(40, 0);
        assert!(outbox.push_episode(&transitions, &summary).is_err());
        clock.advance_ns(2_000_000_000);
        let beat = eventually(|| {
            let sample = learner.status.receive().unwrap()?;
            (sample.payload().dropped == 40).then_some(*sample.payload())
        });
        assert_eq!(beat.dropped, 40);
        let stats = sut.finish().unwrap();
        assert_eq!(stats.dropped.episodes, 1);
        assert_eq!(stats.transitions_sent, 0);
    }

    #[test]
    fn an_invalid_prefix_fails_at_spawn() {
        let err =
            TransitionPublisher::spawn::<Local, _>(config("bad-ü"), SimClock::new(0)).unwrap_err();
        assert!(matches!(err, PublisherError::Service(_)), "{err}");
    }

    #[test]
    fn a_second_controller_on_the_same_prefix_is_refused() {
        let prefix = prefix("two");
        let _first =
            TransitionPublisher::spawn::<Local, _>(config(&prefix), SimClock::new(0)).unwrap();
        let err =
            TransitionPublisher::spawn::<Local, _>(config(&prefix), SimClock::new(0)).unwrap_err();
        assert!(
            matches!(err, PublisherError::Service(ServiceError::Publisher { .. })),
            "{err}"
        );
    }

    #[test]
    fn a_log_that_exists_already_fails_at_spawn() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("episodes.log");
        std::fs::write(&path, b"x").unwrap();
        let mut config = config(&prefix("log-exists"));
        config.episode_log = Some(path);
        let err = TransitionPublisher::spawn::<Local, _>(config, SimClock::new(0)).unwrap_err();
        assert!(matches!(err, PublisherError::Log(_)), "{err}");
    }
}
