//! The link between hosts: the controller's and the learner's iceoryx2 services carried over
//! Zenoh, so that the learner can train on a workstation beside the prosthesis PC.
//!
//! Each host keeps its processes on local iceoryx2 and runs one end of the link beside them
//! ([`run`]): the hand's end (beside `rt-controller train`) listens, the workstation's (beside
//! `learner serve`) connects. Each end reads its own process's services, puts them to Zenoh, and
//! publishes what arrives from the peer on its local services, where the other process reads
//! them as if its peer were local. The controller never waits on the link: the link is only one
//! more subscriber of its services, whose buffers overflow safely.
//!
//! - [`session`]: the Zenoh configuration: TLS with mutual authentication on one endpoint.
//! - [`hello`]: what each end runs and speaks; nothing is forwarded until the peer's agrees.
//! - [`wire`]: the frames, their numbering, and the gap count of what the link lost.
//! - [`local`]: the ports on the local iceoryx2 services.
//! - [`faults`]: delay and loss injected inside the link (no netem needed).
//!
//! What each end can see of a loss, and says in its [`LinkStats`]: the sender counts what it
//! could not send (no agreed peer: the link was down) and what the injected loss dropped; the
//! receiver counts what never arrived, from gaps in the numbering. A sample Zenoh accepted and
//! then lost on a dying connection is invisible to the sender; the receiver counts it.

#[cfg(feature = "cli")]
pub mod args;
pub mod faults;
pub mod hello;
pub mod local;
pub mod session;
pub mod wire;

use std::fmt;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use thiserror::Error;
use zenoh::Wait;
use zenoh::handlers::{FifoChannel, FifoChannelHandler};
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;

#[cfg(feature = "cli")]
pub use args::EndArgs;
pub use faults::InjectedFaults;
pub use hello::{Hello, LinkRole};
pub use session::{CertificateDir, LinkEndpoint, SessionError};
pub use wire::{Channel, Gaps};

use crate::msg::ProcessRole;
use crate::policy::PolicyLayout;
use faults::DelayLine;
use local::{LocalError, LocalPorts};
use wire::{Envelope, Frame, GapCounter, Numbering};

/// Root of every Zenoh key the link uses.
pub const KEY_ROOT: &str = "soundtap/link";
/// How often each end says hello (ns).
const HELLO_PERIOD_NS: u64 = 1_000_000_000;
/// How often the peer list is looked at (ns).
const PEER_CHECK_PERIOD_NS: u64 = 100_000_000;
/// How often the statistics are handed to the caller (ns).
const REPORT_PERIOD_NS: u64 = 2_000_000_000;
/// Longest wait for input between two pumps of the link.
const PUMP_WAIT: Duration = Duration::from_millis(1);
/// Samples a receiving channel buffers between two pumps.
const RECEIVE_BUFFER: usize = 4096;

/// What an end of the link needs.
#[derive(Debug, Clone)]
pub struct LinkOptions {
    /// Which end this is.
    pub role: LinkRole,
    /// Where the hand listens, or where the workstation connects to.
    pub endpoint: LinkEndpoint,
    /// This host's lab certificates.
    pub certs: CertificateDir,
    /// Prefix of the local iceoryx2 services (the `--prefix` of the process beside it).
    pub prefix: String,
    /// Transitions the hand's subscriber buffers (`ipc.transitions_buffer_len`).
    pub transitions_buffer_len: usize,
    /// The policy layout the settings give, which the peer's must equal.
    pub layout: PolicyLayout,
    /// This host's name, for the peer's messages.
    pub host: String,
    /// Delay and loss injected on the outgoing samples.
    pub faults: InjectedFaults,
    /// The monotonic clock (ns).
    pub clock: fn() -> u64,
}

/// A link that could not run.
#[derive(Debug, Error)]
pub enum LinkError {
    /// The Zenoh side could not be set up.
    #[error(transparent)]
    Session(#[from] SessionError),
    /// A local iceoryx2 port failed.
    #[error(transparent)]
    Local(#[from] LocalError),
    /// An endpoint was given without the host's certificates.
    #[error(
        "the link needs this host's certificates: --certs DIR (made by scripts/make-link-certs)"
    )]
    NoCertificates,
    /// Injected faults out of range.
    #[error(
        "cannot inject {delay_ms} ms of delay and a loss of {loss}: the delay must be finite and \
         not negative, the loss in [0, 1)"
    )]
    Faults {
        /// The delay asked for (ms).
        delay_ms: f64,
        /// The loss asked for.
        loss: f64,
    },
    /// The link's thread could not start, or panicked.
    #[error("the link thread {0}")]
    Thread(&'static str),
    /// A Zenoh publisher or subscriber could not be declared.
    #[error("cannot declare the link's zenoh {what} on {key}: {reason}")]
    Declare {
        /// Publisher or subscriber.
        what: &'static str,
        /// The key.
        key: String,
        /// Zenoh's reason.
        reason: String,
    },
}

/// What one end of the link has seen since it started.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LinkStats {
    /// Which end.
    pub role: Option<LinkRole>,
    /// A peer is connected and its hello agreed.
    pub connected: bool,
    /// The agreed peer's host name, when connected.
    pub peer: Option<String>,
    /// Times a peer connected and agreed.
    pub connections: u64,
    /// Hellos of peers that did not agree (each refusal is logged with its reasons).
    pub refused_hellos: u64,
    /// Items sent, per channel (index: [`Channel::index`]).
    pub sent: [u64; 6],
    /// Items that could not be sent because no agreed peer was connected, per channel.
    pub dropped_unconnected: [u64; 6],
    /// Items the injected loss dropped, per channel.
    pub dropped_injected: [u64; 6],
    /// Items received and published locally, per channel.
    pub received: [u64; 6],
    /// What the peer sent that never arrived, per channel, from the numbering.
    pub lost: [Gaps; 6],
    /// Samples that did not decode, or came before the peer's hello agreed.
    pub refused_samples: u64,
    /// Samples waiting in the injected delay.
    pub backlog: usize,
}

impl LinkStats {
    /// Items of `channel` sent.
    pub fn sent_on(&self, channel: Channel) -> u64 {
        self.sent[channel.index()]
    }

    /// Items of `channel` received.
    pub fn received_on(&self, channel: Channel) -> u64 {
        self.received[channel.index()]
    }

    /// Items of `channel` that were not sent or never arrived: dropped here while unconnected
    /// or by the injected loss, plus the gaps seen in what arrived.
    pub fn lost_on(&self, channel: Channel) -> u64 {
        let i = channel.index();
        self.dropped_unconnected[i] + self.dropped_injected[i] + self.lost[i].items
    }

    /// The end-of-run report: these counts, and what they cannot hold ([`UNSEEN_LOSSES`]).
    pub fn final_report(&self) -> String {
        format!("{self}. {UNSEEN_LOSSES}")
    }
}

/// What no end's counts can hold, said with every end-of-run report.
pub const UNSEEN_LOSSES: &str = "Not counted by the sending end: samples Zenoh had taken when a \
     connection died; the receiving end counts them as missing on arrival";

impl fmt::Display for LinkStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let role = self.role.map_or("link".to_owned(), |r| r.to_string());
        match (&self.peer, self.connected) {
            (Some(peer), true) => write!(f, "{role} end: connected to {peer}")?,
            _ => write!(f, "{role} end: no peer")?,
        }
        write!(
            f,
            " ({} connections, {} refused hellos)",
            self.connections, self.refused_hellos
        )?;
        for channel in Channel::ALL.into_iter().filter(|c| *c != Channel::Hello) {
            let i = channel.index();
            let (sent, received) = (self.sent[i], self.received[i]);
            if sent == 0 && received == 0 && self.lost_on(channel) == 0 {
                continue;
            }
            write!(
                f,
                "; {}: sent {sent}, received {received}, not sent while down {}, \
                 injected loss {}, missing on arrival {}",
                channel.suffix(),
                self.dropped_unconnected[i],
                self.dropped_injected[i],
                self.lost[i].items
            )?;
        }
        write!(
            f,
            "; refused samples {}, backlog {}",
            self.refused_samples, self.backlog
        )
    }
}

/// The channels an end sends and the ones it receives.
fn channels(role: LinkRole) -> ([Channel; 4], [Channel; 4]) {
    use Channel::*;
    match role {
        LinkRole::Hand => (
            [Hello, Transitions, Episodes, ControllerStatus],
            [Hello, Weights, LearnerStatus, LearnerStatus],
        ),
        LinkRole::Workstation => (
            [Hello, Weights, LearnerStatus, LearnerStatus],
            [Hello, Transitions, Episodes, ControllerStatus],
        ),
    }
}

/// The Zenoh key of `channel` as sent by `sender`.
pub fn key(channel: Channel, sender: LinkRole) -> String {
    match channel {
        Channel::Hello => format!("{KEY_ROOT}/hello/{sender}"),
        other => format!("{KEY_ROOT}/{}", other.suffix()),
    }
}

/// The channel a frame travels on.
fn channel_of(frame: &Frame) -> Channel {
    match frame {
        Frame::Hello(_) => Channel::Hello,
        Frame::Transitions(_) => Channel::Transitions,
        Frame::Episode(_) => Channel::Episodes,
        Frame::Weights(_) => Channel::Weights,
        Frame::Heartbeat(beat) if beat.role == ProcessRole::Controller as u8 => {
            Channel::ControllerStatus
        }
        Frame::Heartbeat(_) => Channel::LearnerStatus,
    }
}

/// This machine's host name, for the peer's messages (`localhost` when it cannot be read).
pub fn local_host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|name| name.trim().to_owned())
        .ok()
        .filter(|name| !name.is_empty())
        .unwrap_or_else(|| "localhost".to_owned())
}

/// An end of the link running on its own thread beside the process's work ([`spawn`]).
#[derive(Debug)]
pub struct LinkThread {
    stop: Arc<AtomicBool>,
    thread: JoinHandle<Result<LinkStats, LinkError>>,
}

impl LinkThread {
    /// Stops the link and returns what it saw.
    pub fn finish(self) -> Result<LinkStats, LinkError> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread
            .join()
            .map_err(|_| LinkError::Thread("panicked"))?
    }
}

/// Starts [`run`] on a thread of its own; its statistics go to the log (`debug`) every 2 s, its
/// peer's arrivals, departures and refusals at `info`, `warn` and `error`.
pub fn spawn(options: LinkOptions) -> Result<LinkThread, LinkError> {
    let stop = Arc::new(AtomicBool::new(false));
    let thread_stop = Arc::clone(&stop);
    let thread = std::thread::Builder::new()
        .name("soundtap-link".to_owned())
        .spawn(move || {
            run(&options, &thread_stop, &mut |stats| {
                tracing::debug!("link: {stats}");
            })
        })
        .map_err(|_| LinkError::Thread("could not start"))?;
    Ok(LinkThread { stop, thread })
}

/// One end of the link while it runs.
struct LinkEnd {
    options: LinkOptions,
    hello: Hello,
    session: zenoh::Session,
    local: LocalPorts,
    publishers: Vec<(Channel, Publisher<'static>)>,
    subscribers: Vec<(Channel, Subscriber<FifoChannelHandler<Sample>>)>,
    numbering: [Numbering; 6],
    gaps: [GapCounter; 6],
    delay: DelayLine,
    sender_id: u64,
    zenoh_peers: usize,
    stats: LinkStats,
}

/// Runs one end of the link until `stop` is set; `report` gets the statistics every 2 s and
/// once more at the end, which are also returned.
pub fn run(
    options: &LinkOptions,
    stop: &AtomicBool,
    report: &mut dyn FnMut(&LinkStats),
) -> Result<LinkStats, LinkError> {
    let mut end = LinkEnd::open(options)?;
    let mut next_hello = 0;
    let mut next_peer_check = 0;
    let mut next_report = (options.clock)() + REPORT_PERIOD_NS;
    while !stop.load(Ordering::Relaxed) {
        let now = (options.clock)();
        if now >= next_peer_check {
            if end.check_peers() {
                next_hello = now;
            }
            next_peer_check = now + PEER_CHECK_PERIOD_NS;
        }
        if now >= next_hello {
            end.say_hello(now);
            next_hello = now + HELLO_PERIOD_NS;
        }
        end.receive(PUMP_WAIT)?;
        end.forward(now)?;
        end.release(now);
        if now >= next_report {
            report(&end.stats());
            next_report = now + REPORT_PERIOD_NS;
        }
    }
    let stats = end.stats();
    report(&stats);
    Ok(stats)
}

impl LinkEnd {
    fn open(options: &LinkOptions) -> Result<Self, LinkError> {
        let config = session::zenoh_config(options.role, &options.endpoint, &options.certs)?;
        let session = zenoh::open(config)
            .wait()
            .map_err(|e| SessionError::Open(e.to_string()))?;
        let local = LocalPorts::open(
            options.role,
            &options.prefix,
            options.transitions_buffer_len,
        )?;
        let peer_role = match options.role {
            LinkRole::Hand => LinkRole::Workstation,
            LinkRole::Workstation => LinkRole::Hand,
        };
        let (outgoing, incoming) = channels(options.role);
        let mut publishers = Vec::new();
        for channel in outgoing {
            if publishers.iter().any(|(c, _)| *c == channel) {
                continue;
            }
            let key = key(channel, options.role);
            let publisher = session
                .declare_publisher(key.clone())
                .congestion_control(CongestionControl::Drop)
                .wait()
                .map_err(|e| LinkError::Declare {
                    what: "publisher",
                    key,
                    reason: e.to_string(),
                })?;
            publishers.push((channel, publisher));
        }
        let mut subscribers = Vec::new();
        for channel in incoming {
            if subscribers.iter().any(|(c, _)| *c == channel) {
                continue;
            }
            let key = key(channel, peer_role);
            let subscriber = session
                .declare_subscriber(key.clone())
                .with(FifoChannel::new(RECEIVE_BUFFER))
                .wait()
                .map_err(|e| LinkError::Declare {
                    what: "subscriber",
                    key,
                    reason: e.to_string(),
                })?;
            subscribers.push((channel, subscriber));
        }
        Ok(Self {
            hello: Hello::local(options.role, &options.host, options.layout),
            options: options.clone(),
            session,
            local,
            publishers,
            subscribers,
            numbering: [Numbering::default(); 6],
            gaps: [GapCounter::default(); 6],
            delay: DelayLine::new(options.faults),
            sender_id: (options.clock)() ^ u64::from(std::process::id()) << 32,
            zenoh_peers: 0,
            stats: LinkStats {
                role: Some(options.role),
                ..LinkStats::default()
            },
        })
    }

    /// Looks at Zenoh's peers; true when one appeared (say hello at once). A peer that left
    /// takes its agreement with it: the next one must say hello first.
    fn check_peers(&mut self) -> bool {
        let peers = self.session.info().peers_zid().wait().count();
        let appeared = peers > 0 && self.zenoh_peers == 0;
        if peers == 0 && self.stats.connected {
            tracing::warn!(peer = ?self.stats.peer, "the link's peer is gone");
            self.stats.connected = false;
        }
        self.zenoh_peers = peers;
        appeared
    }

    fn say_hello(&mut self, now: u64) {
        self.send(Frame::Hello(self.hello.clone()), now);
    }

    /// Takes in what the peer sent, after waiting up to `wait` for the busiest incoming
    /// channel's next sample (the second: weights on the hand, transitions on the workstation),
    /// so that an idle link waits on its input instead of spinning.
    fn receive(&mut self, wait: Duration) -> Result<(), LinkError> {
        const BUSIEST: usize = 1;
        let waited = self
            .subscribers
            .get(BUSIEST)
            .and_then(|(_, subscriber)| subscriber.recv_timeout(wait).ok().flatten());
        if let Some(sample) = waited {
            self.take(BUSIEST, &sample)?;
        }
        for index in 0..self.subscribers.len() {
            while let Ok(Some(sample)) = self.subscribers[index].1.try_recv() {
                self.take(index, &sample)?;
            }
        }
        Ok(())
    }

    /// Takes one sample of subscriber `index`: a hello, or the data of an agreed peer.
    fn take(&mut self, index: usize, sample: &Sample) -> Result<(), LinkError> {
        let channel = self.subscribers[index].0;
        let bytes = sample.payload().to_bytes();
        let Ok(envelope) = Envelope::decode(&bytes) else {
            self.stats.refused_samples += 1;
            return Ok(());
        };
        if let Frame::Hello(peer) = &envelope.frame {
            self.meet(peer);
            return Ok(());
        }
        if !self.stats.connected {
            self.stats.refused_samples += 1;
            return Ok(());
        }
        self.gaps[channel.index()].observe(&envelope);
        if self.local.publish(&envelope.frame)? {
            self.stats.received[channel.index()] += envelope.frame.items();
        } else {
            self.stats.refused_samples += 1;
        }
        Ok(())
    }

    /// Takes note of a peer's hello: agreed, or refused with every reason.
    fn meet(&mut self, peer: &Hello) {
        let differences = self.hello.mismatch(peer);
        if differences.is_empty() {
            if !self.stats.connected {
                tracing::info!(peer = %peer.host, role = %peer.role, "link peer agreed");
                self.stats.connections += 1;
            }
            self.stats.connected = true;
            self.stats.peer = Some(peer.host.clone());
        } else {
            self.stats.refused_hellos += 1;
            if self.stats.connected || self.stats.refused_hellos == 1 {
                tracing::error!(
                    peer = %peer.host,
                    role = %peer.role,
                    "refusing the link peer: {}",
                    differences.join("; ")
                );
            }
            self.stats.connected = false;
            self.stats.peer = None;
        }
    }

    /// Sends what waits on the local services.
    fn forward(&mut self, now: u64) -> Result<(), LinkError> {
        let mut frames = Vec::new();
        self.local.drain(&mut |frame| frames.push(frame))?;
        for frame in frames {
            self.send(frame, now);
        }
        self.local.connect_late_subscribers()?;
        Ok(())
    }

    /// Numbers a frame and hands it to the delay line; data waits for an agreed peer.
    fn send(&mut self, frame: Frame, now: u64) {
        let channel = channel_of(&frame);
        let i = channel.index();
        let items = frame.items();
        if channel != Channel::Hello && !self.stats.connected {
            self.stats.dropped_unconnected[i] += items;
            return;
        }
        let envelope = self.numbering[i].seal(frame, self.sender_id, now);
        let Ok(bytes) = envelope.encode() else {
            self.stats.refused_samples += 1;
            return;
        };
        if self.delay.push(now, i, bytes) {
            self.stats.sent[i] += items;
        } else {
            self.stats.dropped_injected[i] += items;
        }
        self.release(now);
    }

    /// Puts every sample whose injected delay is over.
    fn release(&mut self, now: u64) {
        let publishers = &self.publishers;
        self.delay.release(now, &mut |index, bytes| {
            let channel = Channel::ALL[index];
            if let Some((_, publisher)) = publishers.iter().find(|(c, _)| *c == channel)
                && let Err(e) = publisher.put(bytes.to_vec()).wait()
            {
                tracing::warn!(channel = channel.suffix(), "link put failed: {e}");
            }
        });
    }

    fn stats(&self) -> LinkStats {
        let mut stats = self.stats.clone();
        for (i, gaps) in self.gaps.iter().enumerate() {
            stats.lost[i] = gaps.gaps();
        }
        stats.backlog = self.delay.backlog();
        stats
    }
}

impl fmt::Debug for LinkEnd {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("LinkEnd")
            .field("role", &self.options.role)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}
