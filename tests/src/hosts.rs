//! Two hosts on one machine for the tests of the link between them: [`TwoHosts`], two network
//! namespaces joined by a veth pair where the machine allows it (root with `ip netns`), else
//! loopback; and [`lab_certificates`], a lab's certificates made by `scripts/make-link-certs`.
//!
//! iceoryx2 lives in `/dev/shm` and `/tmp/iceoryx2`, which network namespaces share, so each
//! host's processes also use a service prefix of their own: the two sets of services meet only
//! through the link.

use std::path::{Path, PathBuf};
use std::process::Command;

/// Which end of the link a process runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The prosthesis PC: the controller.
    Hand,
    /// The workstation: the learner.
    Workstation,
}

/// Two hosts: namespaces joined by a veth pair, or loopback.
#[derive(Debug)]
pub struct TwoHosts {
    /// The namespaces (hand, workstation) and the hand's veth end; `None` on loopback.
    namespaces: Option<(String, String, String)>,
    hand_address: String,
}

/// Runs `ip` with `args`; true when it succeeded.
fn ip(args: &[&str]) -> bool {
    Command::new("ip")
        .args(args)
        .output()
        .is_ok_and(|out| out.status.success())
}

impl TwoHosts {
    /// Two namespaces `sth<pid>` and `stw<pid>` with addresses 10.213.N.1 and .2 on a veth pair,
    /// when the machine lets this process make them; else loopback (127.0.0.1).
    pub fn set_up() -> Self {
        let pid = std::process::id();
        let (hand, ws) = (format!("sth{pid}"), format!("stw{pid}"));
        let (veth_hand, veth_ws) = (format!("vh{pid}"), format!("vw{pid}"));
        let subnet = format!("10.213.{}", pid % 250);
        let (hand_cidr, ws_cidr) = (format!("{subnet}.1/24"), format!("{subnet}.2/24"));
        let made = ip(&["netns", "add", &hand])
            && ip(&["netns", "add", &ws])
            && ip(&[
                "link", "add", &veth_hand, "netns", &hand, "type", "veth", "peer", "name",
                &veth_ws, "netns", &ws,
            ])
            && ip(&["-n", &hand, "addr", "add", &hand_cidr, "dev", &veth_hand])
            && ip(&["-n", &ws, "addr", "add", &ws_cidr, "dev", &veth_ws])
            && ip(&["-n", &hand, "link", "set", "lo", "up"])
            && ip(&["-n", &ws, "link", "set", "lo", "up"])
            && ip(&["-n", &hand, "link", "set", &veth_hand, "up"])
            && ip(&["-n", &ws, "link", "set", &veth_ws, "up"]);
        if made {
            eprintln!("two hosts: network namespaces {hand} and {ws} joined by a veth pair");
            Self {
                namespaces: Some((hand, ws, veth_hand)),
                hand_address: format!("{subnet}.1"),
            }
        } else {
            ip(&["netns", "del", &hand]);
            ip(&["netns", "del", &ws]);
            eprintln!(
                "two hosts: no network namespaces here (not root, or no `ip netns`); both ends on \
                 loopback, each with its own iceoryx2 prefix"
            );
            Self::loopback()
        }
    }

    /// Both ends on this host's loopback.
    pub fn loopback() -> Self {
        Self {
            namespaces: None,
            hand_address: "127.0.0.1".to_owned(),
        }
    }

    /// True with network namespaces, false on loopback.
    pub fn isolated(&self) -> bool {
        self.namespaces.is_some()
    }

    /// The address the workstation reaches the hand at.
    pub fn hand_address(&self) -> &str {
        &self.hand_address
    }

    /// A command that runs `program` on `side`'s host.
    pub fn command(&self, side: Side, program: &Path) -> Command {
        match &self.namespaces {
            Some((hand, ws, _)) => {
                let mut command = Command::new("ip");
                let name = if side == Side::Hand { hand } else { ws };
                command.args(["netns", "exec", name]).arg(program);
                command
            }
            None => Command::new(program),
        }
    }

    /// Takes the hand's network link down (`up = false`) or brings it back; false on loopback,
    /// where there is no link to cut.
    pub fn set_link(&self, up: bool) -> bool {
        let Some((hand, _, veth)) = &self.namespaces else {
            return false;
        };
        let state = if up { "up" } else { "down" };
        assert!(
            ip(&["-n", hand, "link", "set", veth, state]),
            "ip link set {veth} {state}"
        );
        true
    }
}

impl TwoHosts {
    /// Delays and drops what each host sends on its end of the veth pair with netem (`tc qdisc
    /// add ... netem delay DELAY_MS loss LOSS_PERCENT%`), where the kernel has it; false, with
    /// nothing changed, where it does not (no `sch_netem`) or on loopback.
    pub fn netem(&self, delay_ms: u32, loss_percent: f64) -> bool {
        let Some((hand, ws, veth_hand)) = &self.namespaces else {
            return false;
        };
        let veth_ws = veth_hand.replacen("vh", "vw", 1);
        let ends = [
            (hand.as_str(), veth_hand.as_str()),
            (ws.as_str(), veth_ws.as_str()),
        ];
        let tc = |namespace: &str, args: &[&str]| {
            Command::new("ip")
                .args(["netns", "exec", namespace, "tc", "qdisc"])
                .args(args)
                .output()
                .is_ok_and(|out| out.status.success())
        };
        let (delay, loss) = (format!("{delay_ms}ms"), format!("{loss_percent}%"));
        let added = ends.iter().all(|(namespace, dev)| {
            tc(
                namespace,
                &[
                    "add", "dev", dev, "root", "netem", "delay", &delay, "loss", &loss,
                ],
            )
        });
        if !added {
            for (namespace, dev) in ends {
                tc(namespace, &["del", "dev", dev, "root"]);
            }
        }
        added
    }
}

impl Drop for TwoHosts {
    fn drop(&mut self) {
        if let Some((hand, ws, _)) = &self.namespaces {
            ip(&["netns", "del", hand]);
            ip(&["netns", "del", ws]);
        }
    }
}

/// Makes a lab CA in `dir` with certificates for the hosts `hand` (also valid for
/// `hand_address`) and `workstation`; returns `dir`. Each host's directory is `dir/<host>`.
pub fn lab_certificates(dir: &Path, hand_address: &str, hosts: &[&str]) -> PathBuf {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/make-link-certs");
    let mut command = Command::new(&script);
    command.arg(dir);
    for host in hosts {
        if *host == "hand" {
            command.arg(format!("hand=hand,localhost,127.0.0.1,{hand_address}"));
        } else {
            command.arg(host);
        }
    }
    let out = command.output().expect("running scripts/make-link-certs");
    assert!(
        out.status.success(),
        "make-link-certs: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    dir.to_owned()
}
