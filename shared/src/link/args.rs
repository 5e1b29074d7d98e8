//! The command-line options both ends of the link take beside their endpoint (`train
//! --listen` on the hand, `serve --connect` on the workstation, and each binary's `link`):
//! [`EndArgs`], this host's certificates and the faults a test injects, and the
//! [`LinkOptions`] they make with the settings of the process beside the link.

use std::path::PathBuf;

use super::{
    CertificateDir, InjectedFaults, LinkEndpoint, LinkError, LinkOptions, LinkRole, local_host_name,
};
use crate::config::Settings;

/// Seed of the injected loss's draws, so that a test's losses repeat.
const INJECTED_LOSS_SEED: u64 = 1;

/// This host's certificates, and the delay and loss a test injects on what this end sends.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct EndArgs {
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

impl EndArgs {
    /// `role`'s end on `endpoint` for the services under `prefix`, with the transitions buffer
    /// and policy layout of `settings`, timed by `clock` (ns).
    pub fn options(
        &self,
        role: LinkRole,
        endpoint: &str,
        prefix: &str,
        settings: &Settings,
        clock: fn() -> u64,
    ) -> Result<LinkOptions, LinkError> {
        let certs = self.certs.as_ref().ok_or(LinkError::NoCertificates)?;
        let delay_ok = self.link_delay_ms.is_finite() && self.link_delay_ms >= 0.0;
        if !delay_ok || !(0.0..1.0).contains(&self.link_loss) {
            return Err(LinkError::Faults {
                delay_ms: self.link_delay_ms,
                loss: self.link_loss,
            });
        }
        Ok(LinkOptions {
            role,
            endpoint: LinkEndpoint::parse(endpoint)?,
            certs: CertificateDir::open(certs)?,
            prefix: prefix.to_owned(),
            transitions_buffer_len: settings.ipc.transitions_buffer_len as usize,
            layout: settings.policy_layout(),
            host: local_host_name(),
            faults: InjectedFaults {
                delay_ms: self.link_delay_ms,
                loss: self.link_loss,
                seed: INJECTED_LOSS_SEED,
            },
            clock,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn clock() -> u64 {
        0
    }

    #[test]
    fn faults_out_of_range_and_missing_certificates_are_refused_by_name() {
        let settings = Settings::default();
        let options = |args: &EndArgs| {
            args.options(LinkRole::Hand, "tls/127.0.0.1:7447", "p", &settings, clock)
        };
        let no_certs = EndArgs::default();
        assert!(matches!(options(&no_certs), Err(LinkError::NoCertificates)));
        for (delay_ms, loss) in [(0.0, 1.0), (0.0, -0.1), (-1.0, 0.0), (f64::NAN, 0.0)] {
            let args = EndArgs {
                certs: Some(PathBuf::from("/nowhere")),
                link_delay_ms: delay_ms,
                link_loss: loss,
            };
            let error = options(&args).unwrap_err();
            assert!(
                matches!(error, LinkError::Faults { .. }),
                "{delay_ms} ms, {loss}: {error}"
            );
        }
        let args = EndArgs {
            certs: Some(PathBuf::from("/nowhere")),
            ..EndArgs::default()
        };
        let error = options(&args).unwrap_err().to_string();
        assert!(error.contains("/nowhere"), "{error}");
    }
}
