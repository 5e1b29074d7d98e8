//! The hand's end of the link to a learner on another host: [`ListenArgs`], which `train
//! --listen` runs on a thread beside the loop, and `rt-controller link` ([`LinkArgs`], [`run`]),
//! which runs it alone beside a `train` on the same `--prefix`.
//!
//! The link is `shared::link`: the controller's transitions, episode summaries and heartbeats
//! go over Zenoh with mutual TLS to the workstation, and the learner's weights and heartbeats
//! come back onto this host's iceoryx2 services, where the controller validates the weights as
//! it validates a local learner's. The loop never waits on it.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::Context;
use shared::config::Settings;
use shared::link::{
    CertificateDir, InjectedFaults, LinkEndpoint, LinkOptions, LinkRole, local_host_name,
};

use super::options::SettingsArgs;
use crate::clock::MonotonicClock;

/// Where the hand's end of the link listens, and with which certificates.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ListenArgs {
    /// Serve a learner on another host through the link, over TLS: listen on this endpoint,
    /// e.g. tls/0.0.0.0:7447; the workstation runs `learner serve --connect tls/THIS-HOST:7447`.
    #[arg(long, value_name = "tls/HOST:PORT", requires = "certs")]
    pub listen: Option<String>,
    /// This host's lab certificates: a directory made by scripts/make-link-certs (ca.pem,
    /// host.pem, host.key). Only a peer with a certificate from the same CA is accepted.
    #[arg(long, value_name = "DIR")]
    pub certs: Option<PathBuf>,
    /// Tests: delay every sample this end sends by this long (ms), as a slow network would.
    #[arg(long, value_name = "MS", default_value_t = 0.0)]
    pub link_delay_ms: f64,
    /// Tests: drop this share (0 to 1) of the samples this end sends, as a lossy network would.
    #[arg(long, value_name = "SHARE", default_value_t = 0.0)]
    pub link_loss: f64,
}

impl ListenArgs {
    /// The link these arguments ask for, for the services of `settings`; `None` without
    /// `--listen`.
    pub fn options(&self, settings: &Settings) -> anyhow::Result<Option<LinkOptions>> {
        let (Some(listen), Some(certs)) = (&self.listen, &self.certs) else {
            return Ok(None);
        };
        if !(0.0..1.0).contains(&self.link_loss) || !self.link_delay_ms.is_finite() {
            anyhow::bail!("--link-loss must lie in [0, 1) and --link-delay-ms be finite");
        }
        Ok(Some(LinkOptions {
            role: LinkRole::Hand,
            endpoint: LinkEndpoint::parse(listen)?,
            certs: CertificateDir::open(certs)?,
            prefix: settings.ipc.service_prefix.clone(),
            transitions_buffer_len: settings.ipc.transitions_buffer_len as usize,
            layout: settings.policy_layout(),
            host: local_host_name(),
            faults: InjectedFaults {
                delay_ms: self.link_delay_ms.max(0.0),
                loss: self.link_loss,
                seed: 1,
            },
            clock: MonotonicClock::read_ns,
        }))
    }
}

/// Options of `link`.
#[derive(Debug, Clone, clap::Args)]
pub struct LinkArgs {
    /// Where to listen and with which certificates (`--listen` is required here).
    #[command(flatten)]
    pub link: ListenArgs,
    /// The settings the controller beside it runs with (the policy layout the learner's must
    /// match, the transitions buffer).
    #[command(flatten)]
    pub settings: SettingsArgs,
    /// iceoryx2 service prefix of the controller beside it, overriding `ipc.service_prefix`.
    #[arg(long, value_name = "P")]
    pub prefix: Option<String>,
}

/// Runs `link` until Ctrl-C; prints what it carried and lost every 2 s and at the end.
pub fn run(args: &LinkArgs) -> anyhow::Result<()> {
    let mut settings = args.settings.load()?;
    if let Some(prefix) = &args.prefix {
        settings.ipc.service_prefix = prefix.clone();
    }
    settings.validate().context("checking the settings")?;
    let options = args
        .link
        .options(&settings)?
        .context("rt-controller link needs --listen tls/HOST:PORT and --certs DIR")?;
    let stop = Arc::new(AtomicBool::new(false));
    let handler_stop = Arc::clone(&stop);
    ctrlc::set_handler(move || handler_stop.store(true, Ordering::Relaxed))
        .context("installing the Ctrl-C handler")?;
    eprintln!(
        "link: listening on {} for the services {}/*",
        options.endpoint.as_str(),
        options.prefix
    );
    let stats = shared::link::run(&options, &stop, &mut |stats| eprintln!("link: {stats}"))
        .context("rt-controller link")?;
    eprintln!("link stopped: {stats}");
    Ok(())
}
