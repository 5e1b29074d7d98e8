//! The hand's serial link and sensors as delay lines in substeps: [`LinkParams`] and [`Link`].
//!
//! A command sent at substep `s` reaches the joint at `s + L_cmd ± 1` (never before an earlier
//! command); a read at substep `s` returns the joint as it was at `s − L_fb`, measured by the
//! sensors: angle quantised to 0.0046° with Gaussian noise, joint speed quantised to the rotor
//! counter's `0.25 / 649` rad/s with noise, the current and the stall bit.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::stream::normal;
use super::timebase::SUBSTEP_S;

const COMMANDS: usize = 64;
const HISTORY: usize = 128;
const ANGLE_STEP_RAD: f64 = 0.0046 * std::f64::consts::PI / 180.0;
const VELOCITY_STEP_RAD_S: f64 = 0.25 / 649.0;

/// The link's values for a session.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct LinkParams {
    /// Command latency (substeps).
    pub command_substeps: u64,
    /// Feedback latency (substeps).
    pub feedback_substeps: u64,
    /// Angle sensor noise (rad).
    pub angle_noise_rad: f64,
    /// Velocity sensor noise (rad/s).
    pub velocity_noise_rad_s: f64,
}

impl LinkParams {
    /// From latencies in seconds and noise levels.
    pub(crate) fn new(
        command_s: f64,
        feedback_s: f64,
        angle_noise_rad: f64,
        velocity_noise_rad_s: f64,
    ) -> Self {
        Self {
            command_substeps: (command_s / SUBSTEP_S).round() as u64,
            feedback_substeps: (feedback_s / SUBSTEP_S).round().min((HISTORY - 8) as f64) as u64,
            angle_noise_rad,
            velocity_noise_rad_s,
        }
    }
}

/// The true joint state at the end of a substep.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct JointSample {
    /// Substep boundary this state belongs to.
    pub substep: u64,
    /// Angle (rad).
    pub angle_rad: f64,
    /// Velocity (rad/s).
    pub velocity_rad_s: f64,
    /// Motor current (A).
    pub current_a: f64,
    /// Halt-on-collision active.
    pub stalled: bool,
}

/// Command and feedback delay lines plus sensor noise.
#[derive(Debug, Clone)]
pub(crate) struct Link {
    params: LinkParams,
    commands: [(u64, f64); COMMANDS],
    head: usize,
    len: usize,
    last_apply: u64,
    history: [JointSample; HISTORY],
    rng: ChaCha8Rng,
}

impl Link {
    /// An idle link.
    pub(crate) fn new(params: LinkParams, rng: ChaCha8Rng) -> Self {
        Self {
            params,
            commands: [(0, 0.0); COMMANDS],
            head: 0,
            len: 0,
            last_apply: 0,
            history: [JointSample::default(); HISTORY],
            rng,
        }
    }

    /// Drops pending commands and takes a new random stream (a new episode).
    pub(crate) fn begin_episode(&mut self, rng: ChaCha8Rng) {
        self.len = 0;
        self.rng = rng;
    }

    /// Queues `target_rad`, sent at substep `now`; the oldest is dropped if the line is full.
    pub(crate) fn send(&mut self, now: u64, target_rad: f64) {
        let jitter = self.rng.random_range(0..3u64);
        let apply = (now + self.params.command_substeps + jitter)
            .saturating_sub(1)
            .max(self.last_apply);
        self.last_apply = apply;
        if self.len == COMMANDS {
            self.head = (self.head + 1) % COMMANDS;
            self.len -= 1;
        }
        if let Some(slot) = self.commands.get_mut((self.head + self.len) % COMMANDS) {
            *slot = (apply, target_rad);
        }
        self.len += 1;
    }

    /// The newest command due at substep `now`, removing every due one.
    pub(crate) fn due(&mut self, now: u64) -> Option<f64> {
        let mut target = None;
        while self.len > 0 {
            let Some(&(apply, t)) = self.commands.get(self.head) else {
                break;
            };
            if apply > now {
                break;
            }
            target = Some(t);
            self.head = (self.head + 1) % COMMANDS;
            self.len -= 1;
        }
        target
    }

    /// Records the joint state at a substep boundary.
    pub(crate) fn record(&mut self, sample: JointSample) {
        if let Some(slot) = self.history.get_mut(sample.substep as usize % HISTORY) {
            *slot = sample;
        }
    }

    /// What the sensors report when read at substep `now`: the state `L_fb` earlier, with noise.
    pub(crate) fn measure(&mut self, now: u64) -> JointSample {
        let wanted = now.saturating_sub(self.params.feedback_substeps);
        let truth = self
            .history
            .get(wanted as usize % HISTORY)
            .copied()
            .filter(|s| s.substep == wanted)
            .unwrap_or_default();
        let angle = truth.angle_rad + self.params.angle_noise_rad * normal(&mut self.rng);
        let velocity =
            truth.velocity_rad_s + self.params.velocity_noise_rad_s * normal(&mut self.rng);
        JointSample {
            angle_rad: (angle / ANGLE_STEP_RAD).round() * ANGLE_STEP_RAD,
            velocity_rad_s: (velocity / VELOCITY_STEP_RAD_S).round() * VELOCITY_STEP_RAD_S,
            ..truth
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::stream::{Stream, stream_rng};

    fn sut() -> Link {
        Link::new(
            LinkParams::new(0.002, 0.004, 0.0, 0.0),
            stream_rng(1, Stream::EpisodeLink, 0),
        )
    }

    #[test]
    fn a_command_arrives_after_its_latency_give_or_take_a_substep() {
        let mut sut = sut();
        sut.send(100, 0.5);
        let delay = sut.command_delay();
        assert!((8..=10).contains(&delay), "{delay}");
        assert_eq!(sut.due(100 + delay - 1), None);
        assert_eq!(sut.due(100 + delay), Some(0.5));
    }

    #[test]
    fn commands_never_overtake_each_other() {
        let mut sut = sut();
        let mut applied = Vec::new();
        for s in 0..200u64 {
            sut.send(s, s as f64);
            if let Some(t) = sut.due(s) {
                applied.push(t);
            }
        }
        assert!(applied.windows(2).all(|w| w[1] > w[0]));
    }

    #[test]
    fn a_read_returns_the_state_from_the_feedback_latency_ago() {
        let mut sut = sut();
        for s in 0..50u64 {
            sut.record(JointSample {
                substep: s,
                angle_rad: s as f64 * 0.01,
                ..JointSample::default()
            });
        }
        let m = sut.measure(49);
        assert_eq!(m.substep, 49 - 18);
        assert!((m.angle_rad - 0.31).abs() <= ANGLE_STEP_RAD);
    }

    impl Link {
        fn command_delay(&self) -> u64 {
            self.commands[self.head].0 - 100
        }
    }
}
