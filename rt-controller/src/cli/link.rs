//! The hand's end of the link to a learner on another host: [`ListenArgs`], which `train
//! --listen` runs on a thread beside the loop, and `rt-controller link` ([`LinkArgs`], [`run`]),
//! which runs it alone beside a `train` on the same `--prefix`.
//!
//! The link is `shared::link`: the controller's transitions, episode summaries and heartbeats
//! go over Zenoh with mutual TLS to the workstation, and the learner's weights and heartbeats
//! come back onto this host's iceoryx2 services, where the controller validates the weights as
//! it validates a local learner's. The loop never waits on it.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::Context;
use shared::config::Settings;
use shared::link::{EndArgs, LinkOptions, LinkRole};

use super::options::SettingsArgs;
use crate::clock::MonotonicClock;

/// Where the hand's end of the link listens, and with which certificates.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ListenArgs {
    /// Serve a learner on another host through the link, over TLS: listen on this endpoint,
    /// e.g. tls/0.0.0.0:7447; the workstation runs `learner serve --connect tls/THIS-HOST:7447`.
    #[arg(long, value_name = "tls/HOST:PORT", requires = "certs")]
    pub listen: Option<String>,
    /// This host's certificates and the faults a test injects.
    #[command(flatten)]
    pub end: EndArgs,
}

impl ListenArgs {
    /// The link these arguments ask for, for the services of `settings`; `None` without
    /// `--listen`.
    pub fn options(&self, settings: &Settings) -> anyhow::Result<Option<LinkOptions>> {
        let Some(listen) = &self.listen else {
            return Ok(None);
        };
        Ok(Some(self.end.options(
            LinkRole::Hand,
            listen,
            &settings.ipc.service_prefix,
            settings,
            MonotonicClock::read_ns,
        )?))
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
    eprintln!("link stopped: {}", stats.final_report());
    Ok(())
}
