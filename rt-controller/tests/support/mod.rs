//! Small deterministic doubles of the loop's devices and hooks, for the loop's tests until
//! they run against the simulator: [`TestHand`] (a first-order finger), [`TestMic`] (a
//! microphone delivering samples late, stamped with their true capture time),
//! [`TestScorer`] and [`QueuedWeights`]. None of them allocates after construction.
#![allow(dead_code)]

use rt_controller::audio::{AudioError, AudioSource, AudioStats, TimedBlock};
use rt_controller::clock::{Clock, SimClock};
use rt_controller::control::scoring::{
    EpisodeScore, EpisodeScorer, RewardParts, StepScorer, WeightsSource,
};
use rt_controller::hand::{FingerState, Hand, HandError, HandStatus};
use rt_controller::ipc::weights::WeightsPoll;
use rt_controller::policy_slot::PolicySlot;

pub const RATE_HZ: u32 = 44_100;
pub const PERIOD_NS: u64 = 20_000_000;
pub const MS: u64 = 1_000_000;

/// What the hand does at a given command (counted from 0 over its whole life).
pub type CommandScript = Box<dyn FnMut(u64, &SimClock) -> Option<HandError>>;

/// A finger that follows its target with a first-order lag; a script can fail commands or
/// stall the clock at chosen commands.
pub struct TestHand {
    clock: SimClock,
    angle_rad: f32,
    velocity_rad_s: f32,
    target_rad: f32,
    time_constant_s: f32,
    last_t_ns: u64,
    commands: u64,
    failing: bool,
    script: Option<CommandScript>,
    /// Replace the measured angle by NaN at this command count.
    pub nan_state_at: Option<u64>,
    pub active: bool,
    pub last_command_rad: f32,
}

impl TestHand {
    pub fn new(clock: SimClock, angle_rad: f32) -> Self {
        Self {
            last_t_ns: clock.now_ns(),
            clock,
            angle_rad,
            velocity_rad_s: 0.0,
            target_rad: angle_rad,
            time_constant_s: 0.03,
            commands: 0,
            failing: false,
            script: None,
            nan_state_at: None,
            active: false,
            last_command_rad: angle_rad,
        }
    }

    pub fn with_script(mut self, script: CommandScript) -> Self {
        self.script = Some(script);
        self
    }

    pub fn with_time_constant(mut self, time_constant_s: f32) -> Self {
        self.time_constant_s = time_constant_s;
        self
    }

    pub fn commands(&self) -> u64 {
        self.commands
    }

    pub fn angle_rad(&self) -> f32 {
        self.angle_rad
    }

    fn advance(&mut self, now_ns: u64) {
        let dt_s = now_ns.saturating_sub(self.last_t_ns) as f32 * 1e-9;
        if dt_s > 0.0 {
            let before = self.angle_rad;
            let alpha = 1.0 - (-dt_s / self.time_constant_s).exp();
            self.angle_rad += (self.target_rad - self.angle_rad) * alpha;
            self.velocity_rad_s = (self.angle_rad - before) / dt_s;
            self.last_t_ns = now_ns;
        }
    }
}

impl Hand for TestHand {
    fn connect(&mut self, _now_ns: u64) -> Result<(), HandError> {
        Ok(())
    }

    fn activate(&mut self, _now_ns: u64) -> Result<(), HandError> {
        self.active = true;
        Ok(())
    }

    fn read_state(&mut self, now_ns: u64) -> Result<FingerState, HandError> {
        if self.failing {
            return Err(HandError::Timeout);
        }
        self.advance(now_ns);
        let nan = self.nan_state_at == Some(self.commands);
        Ok(FingerState {
            t_ns: now_ns,
            angle_rad: if nan { f32::NAN } else { self.angle_rad },
            velocity_rad_s: self.velocity_rad_s,
            current_a: 0.0,
            status: HandStatus::default(),
        })
    }

    fn command(&mut self, now_ns: u64, target_rad: f32) -> Result<(), HandError> {
        let count = self.commands;
        self.commands += 1;
        if let Some(script) = self.script.as_mut()
            && let Some(err) = script(count, &self.clock)
        {
            self.failing = true;
            return Err(err);
        }
        if self.failing {
            return Err(HandError::Timeout);
        }
        self.advance(now_ns);
        self.target_rad = target_rad;
        self.last_command_rad = target_rad;
        Ok(())
    }

    fn deactivate(&mut self, _now_ns: u64) -> Result<(), HandError> {
        self.active = false;
        Ok(())
    }
}

/// The sound at a capture time (ns).
pub type Signal = Box<dyn FnMut(u64) -> f32>;

/// A microphone whose samples arrive `latency_ns` after capture, in fixed blocks, stamped
/// with their true capture time.
pub struct TestMic {
    origin_ns: u64,
    latency_ns: u64,
    next_n: u64,
    block: Vec<f32>,
    signal: Signal,
    started: bool,
}

impl TestMic {
    pub fn new(origin_ns: u64, latency_ns: u64, block_len: usize, signal: Signal) -> Self {
        Self {
            origin_ns,
            latency_ns,
            next_n: 0,
            block: vec![0.0; block_len],
            signal,
            started: false,
        }
    }

    /// A silent microphone with 20 ms latency.
    pub fn silent(origin_ns: u64) -> Self {
        Self::new(origin_ns, 20 * MS, 256, Box::new(|_| 0.0))
    }

    pub fn capture_ns(&self, n: u64) -> u64 {
        self.origin_ns + (n as f64 * 1e9 / f64::from(RATE_HZ)).round() as u64
    }
}

impl AudioSource for TestMic {
    fn sample_rate_hz(&self) -> u32 {
        RATE_HZ
    }

    fn start(&mut self, _now_ns: u64) -> Result<(), AudioError> {
        self.started = true;
        Ok(())
    }

    fn drain(
        &mut self,
        now_ns: u64,
        sink: &mut dyn FnMut(TimedBlock<'_>),
    ) -> Result<usize, AudioError> {
        if !self.started {
            return Err(AudioError::NotStarted);
        }
        let len = self.block.len() as u64;
        let mut delivered = 0;
        while self.capture_ns(self.next_n + len - 1) + self.latency_ns <= now_ns {
            let first = self.next_n;
            for i in 0..len {
                let t_ns = self.capture_ns(first + i);
                self.block[i as usize] = (self.signal)(t_ns);
            }
            sink(TimedBlock {
                t_first_ns: self.capture_ns(first),
                samples: &self.block,
            });
            self.next_n += len;
            delivered += self.block.len();
        }
        Ok(delivered)
    }

    fn stop(&mut self) {
        self.started = false;
    }

    fn stats(&self) -> AudioStats {
        AudioStats::default()
    }
}

/// Level = RMS in dBFS floored at -100; the amplitude reward is the window's level itself, so
/// tests can read which window a step was scored on; fixed episode-end terms.
#[derive(Debug, Default)]
pub struct TestScorer {
    pub episodes_scored: u32,
}

pub const FLOOR_DBFS: f32 = -100.0;
pub const END_SCORE: EpisodeScore = EpisodeScore {
    reward_onset: -0.5,
    reward_timing: 0.25,
    reward_hit: 1.0,
    beat_count: 1,
    reference_beat_count: 1,
    onset_error_ms: 3.0,
    peak_error_db: -1.0,
    dtw_norm: 0.5,
    flags: shared::msg::EpisodeFlags::CLEAN,
};

impl StepScorer for TestScorer {
    fn level_dbfs(&mut self, window: &[f32]) -> f32 {
        if window.is_empty() {
            return FLOOR_DBFS;
        }
        let mean_sq = window.iter().map(|s| s * s).sum::<f32>() / window.len() as f32;
        (10.0 * mean_sq.log10()).max(FLOOR_DBFS)
    }

    fn amplitude_reward(&mut self, _step: u32, window: &[f32]) -> f32 {
        self.level_dbfs(window)
    }
}

impl EpisodeScorer for TestScorer {
    fn score_episode(&mut self, _clip: &[f32]) -> EpisodeScore {
        self.episodes_scored += 1;
        END_SCORE
    }

    fn total_reward(&self, parts: RewardParts) -> f32 {
        parts.amp + parts.onset + parts.timing + parts.hit
    }
}

/// Weights that become available at a given poll (counted from 0), recording every poll time.
pub struct QueuedWeights {
    pub offers: Vec<(u32, u64, Vec<f32>)>,
    pub poll_times_ns: Vec<u64>,
    polls: u32,
}

impl QueuedWeights {
    pub fn new(offers: Vec<(u32, u64, Vec<f32>)>) -> Self {
        Self {
            offers,
            poll_times_ns: Vec::with_capacity(1024),
            polls: 0,
        }
    }
}

impl WeightsSource for QueuedWeights {
    fn poll(&mut self, now_ns: u64, slot: &mut PolicySlot) -> WeightsPoll {
        self.poll_times_ns.push(now_ns);
        let poll = self.polls;
        self.polls += 1;
        let Some((_, version, params)) = self.offers.iter().find(|(at, ..)| *at == poll) else {
            return WeightsPoll::Nothing;
        };
        match slot.offer(*version, params) {
            Ok(()) => WeightsPoll::Accepted(*version),
            Err(e) => WeightsPoll::SlotRefused(e),
        }
    }
}
