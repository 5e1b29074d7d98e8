//! The simulator's record of what it did to the audio: [`FaultKind`], [`FaultEvent`] and the
//! bounded [`FaultLog`].
//!
//! Every injected fault and every external transient is logged with the capture sample it
//! starts at, its capture time on the controller clock and its length, so tests can check that
//! the controller notices it.

use super::transient::TransientKind;

/// What happened to the audio.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum FaultKind {
    /// An xrun whose frames the host filled with zeros (the stream keeps its length).
    ZeroFilledGap,
    /// An xrun whose frames were lost: later blocks arrive with a gap in their capture times,
    /// and a clip assembled by concatenation moves earlier.
    DroppedSamples,
    /// An xrun that repeated the previous block in place of the lost one.
    RepeatedBlock,
    /// A USB transfer error: one sample with a flipped high bit.
    CrcClick,
    /// Samples beyond full scale before the converter's knee (a run of them).
    Clipping,
    /// An external sound in the room.
    Transient(TransientKind),
    /// Mains hum is present for the whole session (logged once at the start).
    MainsHum,
}

impl FaultKind {
    /// The kinds a test can force at a given time with `SimWorld::inject_fault`.
    pub const INJECTABLE: [Self; 8] = [
        Self::ZeroFilledGap,
        Self::DroppedSamples,
        Self::RepeatedBlock,
        Self::CrcClick,
        Self::Transient(TransientKind::DoorSlam),
        Self::Transient(TransientKind::Voice),
        Self::Transient(TransientKind::Click),
        Self::Transient(TransientKind::PhoneBuzz),
    ];
}

/// One logged fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FaultEvent {
    /// What happened.
    pub kind: FaultKind,
    /// First affected capture sample, counted from the world's origin.
    pub sample: u64,
    /// Capture time of that sample on the controller clock (ns).
    pub t_ns: u64,
    /// Affected samples (0 for a session-long condition).
    pub len_samples: u64,
}

/// A preallocated log; events past its capacity are counted, not stored.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct FaultLog {
    events: Vec<FaultEvent>,
    lost: u64,
}

impl FaultLog {
    /// An empty log holding up to `capacity` events.
    pub(crate) fn with_capacity(capacity: usize) -> Self {
        Self {
            events: Vec::with_capacity(capacity),
            lost: 0,
        }
    }

    /// Records an event without allocating.
    pub(crate) fn push(&mut self, event: FaultEvent) {
        if self.events.len() < self.events.capacity() {
            self.events.push(event);
        } else {
            self.lost += 1;
        }
    }

    /// Stored events, oldest first.
    pub(crate) fn events(&self) -> &[FaultEvent] {
        &self.events
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_log_counts_what_it_cannot_store() {
        let mut sut = FaultLog::with_capacity(1);
        let event = FaultEvent {
            kind: FaultKind::CrcClick,
            sample: 3,
            t_ns: 68_027,
            len_samples: 1,
        };
        sut.push(event);
        sut.push(event);
        assert_eq!(sut.events(), &[event]);
        assert_eq!(sut.lost, 1);
    }
}
