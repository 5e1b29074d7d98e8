//! One control step as the learner needs it.

use iceoryx2::prelude::*;
use serde::{Deserialize, Serialize};

/// Capacity of [`Transition::obs`]; the used length is [`Transition::obs_len`].
pub const OBS_MAX: usize = 32;

/// Why an episode must not be trained on (bit flags, see [`Transition::flags`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EpisodeFlags(pub u32);

impl EpisodeFlags {
    /// No fault.
    pub const CLEAN: Self = Self(0);
    /// The recorder lost, repeated or zero-filled samples.
    pub const AUDIO_DROPOUT: Self = Self(1 << 0);
    /// The audio ring overflowed or a window had no samples.
    pub const AUDIO_GAP: Self = Self(1 << 1);
    /// The hand link failed or reported a fault.
    pub const HAND_FAULT: Self = Self(1 << 2);
    /// The loop missed deadlines during the episode.
    pub const DEADLINE_MISSED: Self = Self(1 << 3);
    /// The safety guard replaced a non-finite action or tripped.
    pub const SAFETY_TRIP: Self = Self(1 << 4);
    /// The episode was cut short (shutdown, reset failure).
    pub const TRUNCATED: Self = Self(1 << 5);
    /// The warm start's script played the episode, not the policy (a calibration probe); PPO
    /// never trains on it.
    pub const SCRIPTED: Self = Self(1 << 6);
    /// A warm-start demonstration: the script played it (with [`Self::SCRIPTED`]) and each
    /// transition's `action` is the script's clean target, for behaviour cloning only.
    pub const DEMONSTRATION: Self = Self(1 << 7);
    /// Both flags of a demonstration, as a clean demonstration carries them.
    pub const CLEAN_DEMONSTRATION: Self = Self((1 << 6) | (1 << 7));
    /// A labelled demonstration (with [`Self::DEMONSTRATION`], without [`Self::SCRIPTED`]): the
    /// policy played it, and each transition's `action` is the script's clean target at that
    /// step, not what the policy did, for behaviour cloning only (DAgger: the states the policy
    /// itself visits, with the script's answer).
    pub const LABELLED: Self = Self(1 << 8);
    /// Both flags of a labelled demonstration, as a clean one carries them.
    pub const LABELLED_DEMONSTRATION: Self = Self((1 << 7) | (1 << 8));

    /// True when no flag is set.
    pub fn is_clean(self) -> bool {
        self.0 == 0
    }

    /// The fault flags alone: `self` without [`Self::SCRIPTED`], [`Self::DEMONSTRATION`] and
    /// [`Self::LABELLED`].
    #[must_use]
    pub fn faults(self) -> Self {
        Self(self.0 & !(Self::CLEAN_DEMONSTRATION.0 | Self::LABELLED.0))
    }

    /// True for a demonstration, played by the script or labelled by it, without any fault
    /// flag.
    pub fn is_clean_demonstration(self) -> bool {
        self == Self::CLEAN_DEMONSTRATION || self == Self::LABELLED_DEMONSTRATION
    }

    /// True when every flag of `other` is set in `self`.
    pub fn contains(self, other: Self) -> bool {
        self.0 & other.0 == other.0
    }

    /// `self` with the flags of `other` added.
    #[must_use]
    pub fn with(self, other: Self) -> Self {
        Self(self.0 | other.0)
    }
}

/// One control step: what was observed, what the behaviour policy did, and what it earned.
///
/// Published by the controller for every step of every episode; the last step of an episode
/// has `done = 1` and carries the episode-end reward terms (eq. 2-4) in its reward.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("soundtap::Transition.v1")]
pub struct Transition {
    /// Controller-clock time of the step's deadline (ns).
    pub t_step_ns: u64,
    /// Controller-clock time when the publisher thread handed the sample to iceoryx2 (ns).
    pub t_send_ns: u64,
    /// Identifies the controller run (the host's `CLOCK_MONOTONIC` at its start, ns).
    pub run_id: u64,
    /// Version of the policy weights that chose the action (0 = the initial policy).
    pub policy_version: u64,
    /// Episode number within the run, from 0.
    pub episode: u32,
    /// Step number within the episode, from 0.
    pub step: u32,
    /// Number of steps in the episode.
    pub n_steps: u32,
    /// Number of used entries in `obs`.
    pub obs_len: u32,
    /// Observation before normalisation (layout in `shared::obs`), zero past `obs_len`.
    pub obs: [f32; OBS_MAX],
    /// Raw action sampled from the behaviour policy (before the safety guard).
    pub action: f32,
    /// Log-probability of `action` under the behaviour policy.
    pub log_prob: f32,
    /// Joint target actually commanded after the safety guard (rad).
    pub commanded_rad: f32,
    /// Total reward of the step (eq. 5: weighted sum of the parts below).
    pub reward: f32,
    /// Amplitude term of the step (eq. 1), unweighted.
    pub reward_amp: f32,
    /// Onset-strength term (eq. 2), unweighted; non-zero on the last step only.
    pub reward_onset: f32,
    /// Onset-timing term (eq. 3), unweighted; non-zero on the last step only.
    pub reward_timing: f32,
    /// Hit term (eq. 4), unweighted; non-zero on the last step only.
    pub reward_hit: f32,
    /// Episode flags ([`EpisodeFlags`] bits); set on every step once known, always on the last.
    pub flags: u32,
    /// 1 on the episode's last step, else 0.
    pub done: u8,
    /// Explicit padding so the layout has no hidden bytes (not serialised).
    #[serde(skip)]
    pub pad: [u8; 3],
}

impl Default for Transition {
    fn default() -> Self {
        Self {
            t_step_ns: 0,
            t_send_ns: 0,
            run_id: 0,
            policy_version: 0,
            episode: 0,
            step: 0,
            n_steps: 0,
            obs_len: 0,
            obs: [0.0; OBS_MAX],
            action: 0.0,
            log_prob: 0.0,
            commanded_rad: 0.0,
            reward: 0.0,
            reward_amp: 0.0,
            reward_onset: 0.0,
            reward_timing: 0.0,
            reward_hit: 0.0,
            flags: 0,
            done: 0,
            pad: [0; 3],
        }
    }
}

impl Transition {
    /// The used part of the observation.
    pub fn observation(&self) -> &[f32] {
        let len = (self.obs_len as usize).min(OBS_MAX);
        &self.obs[..len]
    }

    /// The episode flags.
    pub fn episode_flags(&self) -> EpisodeFlags {
        EpisodeFlags(self.flags)
    }

    /// True on the episode's last step.
    pub fn is_done(&self) -> bool {
        self.done != 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transition_has_no_implicit_padding() {
        let fields = 4 * 8 + 4 * 4 + OBS_MAX * 4 + 9 * 4 + 1 + 3;
        assert_eq!(std::mem::size_of::<Transition>(), fields);
    }

    #[test]
    fn observation_is_clamped_to_capacity() {
        let sut = Transition {
            obs_len: 99,
            ..Transition::default()
        };
        assert_eq!(sut.observation().len(), OBS_MAX);
    }

    #[test]
    fn flags_combine_and_test() {
        let f = EpisodeFlags::CLEAN.with(EpisodeFlags::AUDIO_GAP);
        assert!(!f.is_clean());
        assert!(f.contains(EpisodeFlags::AUDIO_GAP));
        assert!(!f.contains(EpisodeFlags::HAND_FAULT));
    }

    #[test]
    fn script_played_and_labelled_demonstrations_are_demonstrations_and_no_fault() {
        for demo in [
            EpisodeFlags::CLEAN_DEMONSTRATION,
            EpisodeFlags::LABELLED_DEMONSTRATION,
        ] {
            assert!(demo.is_clean_demonstration());
            assert!(demo.faults().is_clean());
            let late = demo.with(EpisodeFlags::DEADLINE_MISSED);
            assert!(!late.is_clean_demonstration());
            assert_eq!(late.faults(), EpisodeFlags::DEADLINE_MISSED);
        }
        assert!(!EpisodeFlags::SCRIPTED.is_clean_demonstration());
        assert!(!EpisodeFlags::LABELLED.is_clean_demonstration());
    }
}
