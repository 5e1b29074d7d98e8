//! Line faults the emulator can inject into its replies: [`FaultPlan`] says which and how
//! often, [`FaultInjector`] applies it to each reply and says what became of it
//! ([`ReplyFate`], [`Outgoing`]).
//!
//! Faults are counted per reply since the plan was set: with `drop_every: 3` replies 3, 6, 9...
//! are dropped. One reply suffers at most one of drop > truncate > flip > delay; noise is
//! independent and goes on the wire just before the reply.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::wire::{self, REPLY_LEN, Reply};

/// Which faults to inject; 0 switches a fault off.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FaultPlan {
    /// Every n-th reply is preceded by `noise_len` random bytes (flags and escapes included).
    pub noise_every: u32,
    /// Length of a noise burst (bytes).
    pub noise_len: usize,
    /// Every n-th reply is not sent.
    pub drop_every: u32,
    /// Every n-th reply has one bit flipped (before stuffing, so the framing stays intact).
    pub flip_every: u32,
    /// Every n-th reply is cut short (3 to 38 of its 39 bytes, then a closing flag).
    pub truncate_every: u32,
    /// Every n-th reply goes out `delay_ms` late.
    pub delay_every: u32,
    /// Extra delay of a delayed reply (ms).
    pub delay_ms: u64,
    /// After this many replies the emulator hangs up the line.
    pub disconnect_after: Option<u64>,
}

/// What happened to one reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReplyFate {
    /// Sent as it was (possibly late: see [`Outgoing::extra_delay_ns`]).
    Intact,
    /// Not sent.
    Dropped,
    /// Sent with a flipped bit.
    Flipped,
    /// Sent cut short.
    Truncated,
}

/// The bytes to put on the line for one reply.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Outgoing {
    /// Noise, then the stuffed (possibly damaged) reply; empty when dropped.
    pub bytes: Vec<u8>,
    /// What became of the reply.
    pub fate: ReplyFate,
    /// True when noise precedes the reply.
    pub noisy: bool,
    /// Extra delay before sending (ns).
    pub extra_delay_ns: u64,
    /// True when the line is to be hung up after this reply.
    pub hang_up: bool,
}

/// Applies a [`FaultPlan`] reply by reply, with a seeded random stream.
#[derive(Debug, Clone)]
pub struct FaultInjector {
    plan: FaultPlan,
    rng: ChaCha8Rng,
    replies: u64,
}

fn every(n: u32, count: u64) -> bool {
    n > 0 && count.is_multiple_of(u64::from(n))
}

impl FaultInjector {
    /// An injector for `plan` with random stream `seed`.
    pub fn new(plan: FaultPlan, seed: u64) -> Self {
        Self {
            plan,
            rng: ChaCha8Rng::seed_from_u64(seed),
            replies: 0,
        }
    }

    /// Replaces the plan and restarts the reply count.
    pub fn set_plan(&mut self, plan: FaultPlan) {
        self.plan = plan;
        self.replies = 0;
    }

    /// The plan in force.
    pub fn plan(&self) -> FaultPlan {
        self.plan
    }

    /// Shapes the next reply for the wire.
    pub fn shape(&mut self, reply: &Reply) -> Outgoing {
        self.replies += 1;
        let n = self.replies;
        let plan = self.plan;
        let mut body = reply.encode().to_vec();
        let mut fate = ReplyFate::Intact;
        let mut extra_delay_ns = 0;
        if every(plan.drop_every, n) {
            fate = ReplyFate::Dropped;
        } else if every(plan.truncate_every, n) {
            body.truncate(self.rng.random_range(3..REPLY_LEN));
            fate = ReplyFate::Truncated;
        } else if every(plan.flip_every, n) {
            let byte = self.rng.random_range(0..REPLY_LEN);
            body[byte] ^= 1 << self.rng.random_range(0..8u32);
            fate = ReplyFate::Flipped;
        } else if every(plan.delay_every, n) {
            extra_delay_ns = plan.delay_ms.saturating_mul(1_000_000);
        }
        let noisy = every(plan.noise_every, n) && plan.noise_len > 0;
        let mut bytes = Vec::new();
        if noisy {
            bytes.extend((0..plan.noise_len).map(|_| self.rng.random::<u8>()));
        }
        if fate != ReplyFate::Dropped {
            bytes.extend(wire::stuff(&body));
        }
        Outgoing {
            bytes,
            fate,
            noisy,
            extra_delay_ns,
            hang_up: plan.disconnect_after.is_some_and(|limit| n >= limit),
        }
    }
}

#[cfg(test)]
mod tests {
    // The replies are read back by the driver's decoder (`rt_controller::hand::protocol`), so
    // these tests also check that the two independent codecs agree.
    use super::*;
    use rt_controller::hand::protocol::{FrameError, ReplyV3, UnstuffEvent, Unstuffer};

    fn reply() -> Reply {
        Reply {
            header: 0x12,
            positions_counts: [6258, 3276, 3276, 3276, 3276, -3276],
            ..Reply::default()
        }
    }

    /// What the driver decodes from `reply()`.
    fn decoded() -> ReplyV3 {
        ReplyV3 {
            header: 0x12,
            positions_counts: [6258, 3276, 3276, 3276, 3276, -3276],
            ..ReplyV3::default()
        }
    }

    fn frames(bytes: &[u8]) -> Vec<Vec<u8>> {
        let mut unstuffer = Unstuffer::new();
        let mut out = Vec::new();
        for &b in bytes {
            if unstuffer.push(b) == UnstuffEvent::Frame {
                out.push(unstuffer.frame().to_vec());
            }
        }
        out
    }

    #[test]
    fn without_a_plan_every_reply_is_sent_intact() {
        let mut sut = FaultInjector::new(FaultPlan::default(), 1);
        for _ in 0..5 {
            let out = sut.shape(&reply());
            assert_eq!(out.fate, ReplyFate::Intact);
            assert_eq!(frames(&out.bytes), vec![reply().encode().to_vec()]);
            assert!(!out.noisy && !out.hang_up && out.extra_delay_ns == 0);
        }
    }

    #[test]
    fn every_nth_reply_is_dropped() {
        let mut sut = FaultInjector::new(
            FaultPlan {
                drop_every: 3,
                ..FaultPlan::default()
            },
            1,
        );
        let fates: Vec<ReplyFate> = (0..6).map(|_| sut.shape(&reply()).fate).collect();
        assert_eq!(fates[2], ReplyFate::Dropped);
        assert_eq!(fates[5], ReplyFate::Dropped);
        assert_eq!(
            fates.iter().filter(|f| **f == ReplyFate::Dropped).count(),
            2
        );
    }

    #[test]
    fn flipped_replies_fail_decoding_and_truncated_ones_are_short() {
        let plan = FaultPlan {
            flip_every: 2,
            truncate_every: 3,
            ..FaultPlan::default()
        };
        let mut sut = FaultInjector::new(plan, 7);
        for n in 1..=12u64 {
            let out = sut.shape(&reply());
            let bodies = frames(&out.bytes);
            if n % 3 == 0 {
                assert_eq!(out.fate, ReplyFate::Truncated);
                assert!(bodies[0].len() < REPLY_LEN);
            } else if n % 2 == 0 {
                assert_eq!(out.fate, ReplyFate::Flipped);
                assert!(ReplyV3::decode(&bodies[0]).is_err());
            } else {
                assert_eq!(ReplyV3::decode(&bodies[0]), Ok(decoded()));
            }
        }
    }

    #[test]
    fn a_single_flip_is_always_caught() {
        let plan = FaultPlan {
            flip_every: 1,
            ..FaultPlan::default()
        };
        let mut sut = FaultInjector::new(plan, 3);
        for _ in 0..200 {
            let body = frames(&sut.shape(&reply()).bytes).remove(0);
            assert!(matches!(
                ReplyV3::decode(&body),
                Err(FrameError::Checksum
                    | FrameError::Length { .. }
                    | FrameError::UnknownVariant { .. })
            ));
        }
    }

    #[test]
    fn noise_precedes_the_reply_and_delays_and_hang_ups_are_flagged() {
        let plan = FaultPlan {
            noise_every: 1,
            noise_len: 16,
            delay_every: 2,
            delay_ms: 40,
            disconnect_after: Some(3),
            ..FaultPlan::default()
        };
        let mut sut = FaultInjector::new(plan, 5);
        let first = sut.shape(&reply());
        assert!(first.noisy);
        assert!(first.bytes.len() >= 16 + 41);
        assert!(frames(&first.bytes).contains(&reply().encode().to_vec()));
        let second = sut.shape(&reply());
        assert_eq!(second.extra_delay_ns, 40_000_000);
        assert!(!second.hang_up);
        assert!(sut.shape(&reply()).hang_up);
    }

    #[test]
    fn setting_a_plan_restarts_the_count() {
        let mut sut = FaultInjector::new(FaultPlan::default(), 1);
        sut.shape(&reply());
        sut.set_plan(FaultPlan {
            drop_every: 2,
            ..FaultPlan::default()
        });
        assert_eq!(sut.shape(&reply()).fate, ReplyFate::Intact);
        assert_eq!(sut.shape(&reply()).fate, ReplyFate::Dropped);
        assert_eq!(sut.plan().drop_every, 2);
    }
}
