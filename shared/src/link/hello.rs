//! The hello each end of the link sends every second: what it runs and what it speaks.
//!
//! iceoryx2 refuses a peer built with other message types, but only within one host; across the
//! link a [`Hello`] does that check. [`Hello::mismatch`] lists everything two hellos disagree on;
//! a link forwards nothing to or from a peer until its hello agrees with its own.

use std::fmt;
use std::mem::size_of;

use serde::{Deserialize, Serialize};

use crate::msg::{EpisodeSummary, Heartbeat, OBS_MAX, Transition, WeightsHeader};
use crate::policy::PolicyLayout;

/// The version of the link's own framing ([`super::wire`]); raised whenever a frame changes.
pub const WIRE_VERSION: u32 = 1;

/// Which end of the link a host is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum LinkRole {
    /// The prosthesis host: the controller's side, which listens.
    Hand,
    /// The workstation: the learner's side, which connects.
    Workstation,
}

impl fmt::Display for LinkRole {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Hand => "hand",
            Self::Workstation => "workstation",
        })
    }
}

/// A message type as both ends must lay it out.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct MessageType {
    /// The Rust type's name.
    pub name: String,
    /// Its size (bytes).
    pub size: u64,
}

impl MessageType {
    fn of<T>() -> Self {
        Self {
            name: std::any::type_name::<T>().to_owned(),
            size: size_of::<T>() as u64,
        }
    }
}

/// What one end of the link runs and speaks.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Hello {
    /// The sender's end.
    pub role: LinkRole,
    /// The sender's host name, to name it in a refusal.
    pub host: String,
    /// The soundtap version it was built from.
    pub software_version: String,
    /// [`WIRE_VERSION`] of its build.
    pub wire_version: u32,
    /// The message types it publishes and reads.
    pub messages: Vec<MessageType>,
    /// Capacity of a transition's observation (`msg::OBS_MAX`).
    pub obs_capacity: u32,
    /// The observation length and policy layout its settings give.
    pub layout: PolicyLayout,
    /// [`PolicyLayout::layout_hash`] of that layout.
    pub layout_hash: u64,
}

impl Hello {
    /// This build's hello, for `role` on `host`, under the settings' policy `layout`.
    pub fn local(role: LinkRole, host: &str, layout: PolicyLayout) -> Self {
        Self {
            role,
            host: host.to_owned(),
            software_version: env!("CARGO_PKG_VERSION").to_owned(),
            wire_version: WIRE_VERSION,
            messages: vec![
                MessageType::of::<Transition>(),
                MessageType::of::<EpisodeSummary>(),
                MessageType::of::<Heartbeat>(),
                MessageType::of::<WeightsHeader>(),
            ],
            obs_capacity: OBS_MAX as u32,
            layout,
            layout_hash: layout.layout_hash(),
        }
    }

    /// Everything `peer` disagrees with this hello on, one phrase each; empty when they agree.
    /// A peer of the same role is a mismatch too: two hands (or two workstations) on one link.
    pub fn mismatch(&self, peer: &Hello) -> Vec<String> {
        let mut differences = Vec::new();
        if peer.role == self.role {
            differences.push(format!("it is a {} too", peer.role));
        }
        if peer.software_version != self.software_version {
            differences.push(format!(
                "software {} against {}",
                peer.software_version, self.software_version
            ));
        }
        if peer.wire_version != self.wire_version {
            differences.push(format!(
                "link framing v{} against v{}",
                peer.wire_version, self.wire_version
            ));
        }
        if peer.messages != self.messages {
            let theirs: Vec<String> = peer
                .messages
                .iter()
                .map(|m| format!("{} ({} B)", m.name, m.size))
                .collect();
            differences.push(format!("message types {}", theirs.join(", ")));
        }
        if peer.obs_capacity != self.obs_capacity {
            differences.push(format!(
                "observation capacity {} against {}",
                peer.obs_capacity, self.obs_capacity
            ));
        }
        if peer.layout_hash != self.layout_hash {
            differences.push(format!(
                "policy layout {} (hash {:#x}) against {} (hash {:#x})",
                peer.layout, peer.layout_hash, self.layout, self.layout_hash
            ));
        }
        differences
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::Activation;

    fn layout(obs_dim: usize) -> PolicyLayout {
        PolicyLayout::new(obs_dim, Activation::Tanh)
    }

    #[test]
    fn a_matching_peer_has_no_differences() {
        let hand = Hello::local(LinkRole::Hand, "hand-pc", layout(17));
        let workstation = Hello::local(LinkRole::Workstation, "ws", layout(17));
        assert!(hand.mismatch(&workstation).is_empty());
        assert!(workstation.mismatch(&hand).is_empty());
    }

    #[test]
    fn every_difference_is_named() {
        let hand = Hello::local(LinkRole::Hand, "hand-pc", layout(17));
        let mut peer = Hello::local(LinkRole::Hand, "other", layout(6));
        peer.software_version = "0.0.1".to_owned();
        peer.wire_version = 99;
        peer.messages[0].size += 4;
        peer.obs_capacity = 3;
        let differences = hand.mismatch(&peer);
        assert_eq!(differences.len(), 6, "{differences:?}");
        let text = differences.join("; ");
        for needle in [
            "hand too",
            "software 0.0.1",
            "v99",
            "Transition",
            "capacity 3",
            "policy layout",
        ] {
            assert!(text.contains(needle), "{needle} not in {text}");
        }
    }
}
