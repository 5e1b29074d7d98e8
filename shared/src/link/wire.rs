//! What crosses the link: every Zenoh sample is one [`Envelope`] around one [`Frame`], encoded
//! with postcard, and [`GapCounter`] counts what the link lost from the envelopes' numbers.
//!
//! Frames are decoded, never reinterpreted as raw memory: a peer's bytes are parsed field by
//! field, and a sample that does not parse is counted and dropped. Transitions travel in
//! batches (all that waited since the last pump), the other kinds one per frame.

use serde::{Deserialize, Serialize};

use super::hello::Hello;
use crate::msg::{EpisodeSummary, Heartbeat, Transition, WeightsHeader};

/// Transitions one frame carries at most, so that a frame stays well under Zenoh's batch size.
pub const TRANSITIONS_PER_FRAME: usize = 64;

/// One of the link's channels; each has its own Zenoh key and its own numbering.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Channel {
    /// A host's hello, every second.
    Hello,
    /// Controller → learner: transitions.
    Transitions,
    /// Controller → learner: episode summaries.
    Episodes,
    /// Controller → learner: the controller's heartbeats.
    ControllerStatus,
    /// Learner → controller: policy weights.
    Weights,
    /// Learner → controller: the learner's heartbeats.
    LearnerStatus,
}

impl Channel {
    /// Every channel.
    pub const ALL: [Self; 6] = [
        Self::Hello,
        Self::Transitions,
        Self::Episodes,
        Self::ControllerStatus,
        Self::Weights,
        Self::LearnerStatus,
    ];

    /// Last component of the channel's Zenoh key.
    pub fn suffix(self) -> &'static str {
        match self {
            Self::Hello => "hello",
            Self::Transitions => "transitions",
            Self::Episodes => "episodes",
            Self::ControllerStatus => "status/controller",
            Self::Weights => "weights",
            Self::LearnerStatus => "status/learner",
        }
    }

    /// Position in [`Channel::ALL`], for per-channel counters.
    pub fn index(self) -> usize {
        Self::ALL.iter().position(|c| *c == self).unwrap_or(0)
    }
}

/// The policy weights of one message: its header, as the learner wrote it (the controller
/// validates it), and its flat parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WeightsFrame {
    /// Version, layout hash, parameter count, checksum and origin.
    pub header: WeightsHeader,
    /// The parameters.
    pub params: Vec<f32>,
}

/// What one sample carries.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Frame {
    /// A host's hello.
    Hello(Hello),
    /// Transitions, in the order the controller published them.
    Transitions(Vec<Transition>),
    /// One episode summary.
    Episode(EpisodeSummary),
    /// One heartbeat.
    Heartbeat(Heartbeat),
    /// One weights message.
    Weights(WeightsFrame),
}

impl Frame {
    /// Items the frame carries: transitions in a batch, else 1.
    pub fn items(&self) -> u64 {
        match self {
            Self::Transitions(batch) => batch.len() as u64,
            _ => 1,
        }
    }
}

/// A frame with its place in its channel's stream.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Envelope {
    /// Frames sent on this channel before this one, by this link since it started.
    pub seq: u64,
    /// Items (transitions, summaries, ...) sent on this channel before this frame's.
    pub items_before: u64,
    /// Sender's monotonic clock when the frame was put (ns).
    pub sent_ns: u64,
    /// Identifies the sending link's run, so a restarted sender's numbering is not a gap.
    pub sender_id: u64,
    /// The payload.
    pub frame: Frame,
}

/// A sample that is not an envelope.
#[derive(Debug, thiserror::Error)]
#[error("a link sample does not decode: {0}")]
pub struct DecodeError(#[from] postcard::Error);

impl Envelope {
    /// The envelope's bytes.
    pub fn encode(&self) -> Result<Vec<u8>, postcard::Error> {
        postcard::to_allocvec(self)
    }

    /// Parses a sample's bytes.
    pub fn decode(bytes: &[u8]) -> Result<Self, DecodeError> {
        Ok(postcard::from_bytes(bytes)?)
    }
}

/// Numbers the frames one channel sends.
#[derive(Debug, Clone, Copy, Default)]
pub struct Numbering {
    frames: u64,
    items: u64,
}

impl Numbering {
    /// The envelope of the next frame, and counts it.
    pub fn seal(&mut self, frame: Frame, sender_id: u64, sent_ns: u64) -> Envelope {
        let envelope = Envelope {
            seq: self.frames,
            items_before: self.items,
            sent_ns,
            sender_id,
            frame,
        };
        self.frames += 1;
        self.items += envelope.frame.items();
        envelope
    }
}

/// What the receiving end of one channel saw missing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Gaps {
    /// Frames missing from the sequence.
    pub frames: u64,
    /// Items (transitions, summaries, ...) those frames held.
    pub items: u64,
    /// Frames that arrived after a later one (counted, still delivered).
    pub reordered: u64,
}

/// Counts the frames a channel's receiver never got, from the envelopes' numbers.
#[derive(Debug, Clone, Copy, Default)]
pub struct GapCounter {
    /// The sender's run and the next frame and item numbers expected from it.
    expected: Option<(u64, u64, u64)>,
    gaps: Gaps,
}

impl GapCounter {
    /// Takes note of an arrived envelope. A new sender restarts the numbering without a gap: what
    /// the old one sent last and what the new one sent first cannot be told apart here.
    pub fn observe(&mut self, envelope: &Envelope) {
        let next = (
            envelope.seq + 1,
            envelope.items_before + envelope.frame.items(),
        );
        match self.expected {
            Some((sender, seq, items)) if sender == envelope.sender_id => {
                if envelope.seq < seq {
                    self.gaps.reordered += 1;
                    return;
                }
                self.gaps.frames += envelope.seq - seq;
                self.gaps.items += envelope.items_before.saturating_sub(items);
            }
            _ => {}
        }
        self.expected = Some((envelope.sender_id, next.0, next.1));
    }

    /// What was missing so far.
    pub fn gaps(&self) -> Gaps {
        self.gaps
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode(n: u32) -> Frame {
        Frame::Episode(EpisodeSummary {
            episode: n,
            ..EpisodeSummary::default()
        })
    }

    #[test]
    fn an_envelope_round_trips_and_garbage_is_an_error() {
        let mut numbering = Numbering::default();
        let batch = vec![
            Transition {
                episode: 4,
                step: 7,
                obs_len: 6,
                ..Transition::default()
            };
            3
        ];
        let sent = numbering.seal(Frame::Transitions(batch), 9, 123);
        let back = Envelope::decode(&sent.encode().unwrap()).unwrap();
        assert_eq!(back, sent);
        assert!(Envelope::decode(&[0xff, 0xff, 0xff]).is_err());
        let next = numbering.seal(episode(1), 9, 124);
        assert_eq!((next.seq, next.items_before), (1, 3));
    }

    #[test]
    fn weights_and_heartbeats_keep_every_field_across_the_link() {
        let header = WeightsHeader {
            version: 5,
            layout_hash: 77,
            t_send_ns: 1,
            n_params: 2,
            checksum: 0xdead,
            origin: 2,
            pad: 0,
        };
        let beat = Heartbeat {
            t_ns: 3,
            policy_version: 4,
            episodes: 5,
            dropped: 6,
            counter: 7,
            rejected_weights: 8,
            last_error: 9,
            role: 1,
            phase: 2,
            pad: [0; 6],
        };
        let mut numbering = Numbering::default();
        for frame in [
            Frame::Weights(WeightsFrame {
                header,
                params: vec![1.0, -2.0],
            }),
            Frame::Heartbeat(beat),
        ] {
            let sent = numbering.seal(frame, 1, 0);
            assert_eq!(Envelope::decode(&sent.encode().unwrap()).unwrap(), sent);
        }
    }

    #[test]
    fn gaps_count_missing_frames_and_their_items() {
        let mut numbering = Numbering::default();
        let sent: Vec<Envelope> = (0..6)
            .map(|i| {
                let frame = if i % 2 == 0 {
                    Frame::Transitions(vec![Transition::default(); 10])
                } else {
                    episode(i)
                };
                numbering.seal(frame, 1, 0)
            })
            .collect();
        let mut sut = GapCounter::default();
        for index in [0, 1, 4, 5] {
            sut.observe(&sent[index]);
        }
        assert_eq!(
            sut.gaps(),
            Gaps {
                frames: 2,
                items: 11,
                reordered: 0
            }
        );
        sut.observe(&sent[2]);
        assert_eq!(sut.gaps().reordered, 1);
    }

    #[test]
    fn a_restarted_sender_is_not_a_gap() {
        let mut first = Numbering::default();
        let mut second = Numbering::default();
        let mut sut = GapCounter::default();
        for _ in 0..3 {
            sut.observe(&first.seal(episode(0), 1, 0));
        }
        sut.observe(&second.seal(episode(0), 2, 0));
        assert_eq!(sut.gaps(), Gaps::default());
    }
}
