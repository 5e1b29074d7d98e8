//! The Zenoh session of one end of the link: TLS with mutual authentication, nothing else.
//!
//! [`LinkEndpoint`] and [`CertificateDir`] say where to listen or connect and which lab
//! certificates to present; [`zenoh_config`] turns them into a Zenoh configuration that:
//! - listens (the hand) or connects (the workstation) on the one `tls/HOST:PORT` endpoint given,
//!   and on no other: no TCP, UDP or multicast scouting, no gossip;
//! - presents the host's certificate and accepts only peers whose certificate the lab's CA
//!   signed, both ways (`enable_mtls`), and checks the hand's name against its certificate;
//! - notices a dead link within [`LEASE_MS`] and, on the connecting side, tries again every
//!   second, for ever.

use std::path::{Path, PathBuf};

use thiserror::Error;

use super::LinkRole;

/// How long a silent link lives before Zenoh closes it (ms); keep-alives go 4 times per lease.
pub const LEASE_MS: u64 = 2000;
/// Longest wait between two connection attempts of the workstation (ms).
pub const RETRY_MAX_MS: u64 = 1000;

/// A `tls/HOST:PORT` endpoint.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LinkEndpoint(String);

/// A link set-up that cannot work.
#[derive(Debug, Error)]
pub enum SessionError {
    /// The endpoint is not `tls/HOST:PORT`.
    #[error(
        "link endpoint {0:?} is not tls/HOST:PORT: the link runs over TLS only \
         (for example tls/0.0.0.0:7447 to listen, tls/hand-pc.lab:7447 to connect)"
    )]
    Endpoint(String),
    /// A certificate file is missing.
    #[error(
        "{path} does not exist: --certs names a directory made by scripts/make-link-certs \
         (ca.pem, host.pem, host.key)"
    )]
    MissingFile {
        /// The missing file.
        path: PathBuf,
    },
    /// Zenoh refused the configuration.
    #[error("zenoh refused the link configuration key {key}: {reason}")]
    Config {
        /// The key.
        key: &'static str,
        /// Zenoh's reason.
        reason: String,
    },
    /// The session could not open (the listening port is taken, say).
    #[error("cannot open the zenoh session: {0}")]
    Open(String),
}

impl LinkEndpoint {
    /// Checks that `text` is `tls/HOST:PORT`.
    pub fn parse(text: &str) -> Result<Self, SessionError> {
        let rest = text
            .strip_prefix("tls/")
            .ok_or_else(|| SessionError::Endpoint(text.to_owned()))?;
        let valid = rest
            .rsplit_once(':')
            .is_some_and(|(host, port)| !host.is_empty() && port.parse::<u16>().is_ok());
        if valid {
            Ok(Self(text.to_owned()))
        } else {
            Err(SessionError::Endpoint(text.to_owned()))
        }
    }

    /// The endpoint as Zenoh writes it.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

/// A host's certificates: the lab CA's, the host's own and its key (PEM).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CertificateDir {
    /// The lab CA's certificate: the only issuer a peer's certificate is accepted from.
    pub ca: PathBuf,
    /// This host's certificate, signed by the CA.
    pub certificate: PathBuf,
    /// This host's private key.
    pub key: PathBuf,
}

impl CertificateDir {
    /// `dir/ca.pem`, `dir/host.pem` and `dir/host.key`, each of which must exist.
    pub fn open(dir: &Path) -> Result<Self, SessionError> {
        let found = |name: &str| {
            let path = dir.join(name);
            if path.is_file() {
                Ok(path)
            } else {
                Err(SessionError::MissingFile { path })
            }
        };
        Ok(Self {
            ca: found("ca.pem")?,
            certificate: found("host.pem")?,
            key: found("host.key")?,
        })
    }
}

/// A JSON string literal.
fn json_string(text: &str) -> String {
    serde_json::Value::from(text).to_string()
}

/// A JSON string literal of a path.
fn json_path(path: &Path) -> String {
    json_string(&path.to_string_lossy())
}

/// How many keys [`zenoh_config_entries`] sets.
pub const CONFIG_ENTRIES: usize = 14;

/// The keys of the Zenoh configuration that [`zenoh_config`] sets for `role`'s end on
/// `endpoint` with `certs`, each with its JSON5 value, over Zenoh's defaults. Any Zenoh
/// session set up from them (iceoryx2's own tunnel, say, through a configuration file) runs
/// with the same security and timing as the link.
pub fn zenoh_config_entries(
    role: LinkRole,
    endpoint: &LinkEndpoint,
    certs: &CertificateDir,
) -> [(&'static str, String); CONFIG_ENTRIES] {
    let endpoints = format!("[{}]", json_string(endpoint.as_str()));
    let (listen, connect) = match role {
        LinkRole::Hand => (endpoints, "[]".to_owned()),
        LinkRole::Workstation => ("[]".to_owned(), endpoints),
    };
    let (cert_key, key_key) = match role {
        LinkRole::Hand => (
            "transport/link/tls/listen_certificate",
            "transport/link/tls/listen_private_key",
        ),
        LinkRole::Workstation => (
            "transport/link/tls/connect_certificate",
            "transport/link/tls/connect_private_key",
        ),
    };
    [
        ("mode", "\"peer\"".to_owned()),
        ("listen/endpoints", listen),
        ("connect/endpoints", connect),
        ("connect/timeout_ms", "-1".to_owned()),
        ("connect/exit_on_failure", "false".to_owned()),
        (
            "connect/retry",
            format!(
                "{{\"period_init_ms\": 200, \"period_max_ms\": {RETRY_MAX_MS}, \
                 \"period_increase_factor\": 2}}"
            ),
        ),
        ("scouting/multicast/enabled", "false".to_owned()),
        ("scouting/gossip/enabled", "false".to_owned()),
        ("transport/link/tx/lease", LEASE_MS.to_string()),
        (
            "transport/link/tls/root_ca_certificate",
            json_path(&certs.ca),
        ),
        (cert_key, json_path(&certs.certificate)),
        (key_key, json_path(&certs.key)),
        ("transport/link/tls/enable_mtls", "true".to_owned()),
        (
            "transport/link/tls/verify_name_on_connect",
            "true".to_owned(),
        ),
    ]
}

/// The Zenoh configuration of `role`'s end on `endpoint` with `certs`.
pub fn zenoh_config(
    role: LinkRole,
    endpoint: &LinkEndpoint,
    certs: &CertificateDir,
) -> Result<zenoh::Config, SessionError> {
    let mut config = zenoh::Config::default();
    for (key, value) in zenoh_config_entries(role, endpoint, certs) {
        config
            .insert_json5(key, &value)
            .map_err(|e| SessionError::Config {
                key,
                reason: e.to_string(),
            })?;
    }
    Ok(config)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_tls_endpoints_with_a_port_are_taken() {
        assert!(LinkEndpoint::parse("tls/0.0.0.0:7447").is_ok());
        assert!(LinkEndpoint::parse("tls/hand-pc.lab:7447").is_ok());
        for bad in [
            "tcp/0.0.0.0:7447",
            "tls/host",
            "tls/:7447",
            "tls/h:port",
            "7447",
        ] {
            let err = LinkEndpoint::parse(bad).unwrap_err();
            assert!(err.to_string().contains("TLS only"), "{bad}: {err}");
        }
    }

    #[test]
    fn a_missing_certificate_is_named() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("ca.pem"), "x").unwrap();
        let err = CertificateDir::open(dir.path()).unwrap_err();
        assert!(err.to_string().contains("host.pem"), "{err}");
    }

    #[test]
    fn both_ends_configure_mutual_tls_on_their_one_endpoint() {
        let dir = tempfile::tempdir().unwrap();
        for name in ["ca.pem", "host.pem", "host.key"] {
            std::fs::write(dir.path().join(name), "x").unwrap();
        }
        let certs = CertificateDir::open(dir.path()).unwrap();
        let endpoint = LinkEndpoint::parse("tls/127.0.0.1:7447").unwrap();
        for role in [LinkRole::Hand, LinkRole::Workstation] {
            let config = zenoh_config(role, &endpoint, &certs).unwrap();
            let text = format!("{config}");
            assert!(text.contains("\"enable_mtls\":true"), "{text}");
            assert!(text.contains("tls/127.0.0.1:7447"), "{text}");
            assert!(!text.contains("tcp/"), "{role}: {text}");
        }
    }
}
