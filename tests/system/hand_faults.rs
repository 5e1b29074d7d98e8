//! `SerialHand` against each fault the emulator can inject: every fault shows up in the right
//! `LinkStats` counter, no damaged reply becomes a state, and every command reaches the hand
//! unchanged.

use integration_tests::emulator::faults::FaultPlan;
use integration_tests::emulator::{Emulator, EmulatorConfig, EmulatorStatus};
use rt_controller::clock::{Clock, MonotonicClock};
use rt_controller::hand::serial::{LinkStats, SerialHand};
use rt_controller::hand::{FingerState, Hand, HandError, protocol};
use serialport::TTYPort;

const PERIOD_NS: u64 = 10_000_000;
/// Longest stuffed-reply length without escapes.
const REPLY_WIRE_LEN: u64 = 41;

/// An emulator and an active serial hand on it, with the logs cleared after activation.
struct Rig {
    emulator: Emulator,
    hand: SerialHand<TTYPort, MonotonicClock>,
    clock: MonotonicClock,
}

/// What one run of commands produced.
struct Run {
    results: Vec<Result<(), HandError>>,
    targets_counts: Vec<i16>,
    states: Vec<FingerState>,
}

impl Rig {
    fn new() -> Self {
        let emulator = Emulator::spawn(EmulatorConfig::default()).expect("opening a pty");
        let mut hand =
            SerialHand::open(emulator.hand_settings(), MonotonicClock).expect("opening the pty");
        let clock = MonotonicClock;
        hand.connect(clock.now_ns()).expect("connect");
        hand.activate(clock.now_ns()).expect("activate");
        emulator.clear_log();
        Self {
            emulator,
            hand,
            clock,
        }
    }

    /// Waits until the emulator thread has applied its pending requests.
    fn settle(&mut self) {
        let now_ns = self.clock.now_ns();
        self.clock.sleep_until_ns(now_ns + 20_000_000);
    }

    fn with_faults(plan: FaultPlan) -> Self {
        let mut rig = Self::new();
        rig.emulator.set_faults(plan);
        rig.settle();
        rig
    }

    /// `count` commands on absolute deadlines one period apart, sweeping the target up and down
    /// the range; like the control loop, a late command skips the deadlines it missed.
    fn command(&mut self, count: usize) -> Run {
        let mut run = Run {
            results: Vec::new(),
            targets_counts: Vec::new(),
            states: Vec::new(),
        };
        let mut deadline_ns = self.clock.now_ns();
        for k in 0..count {
            let target_rad = 0.3 + 0.5 * ((k % 10) as f32 / 10.0);
            let result = self.hand.command(deadline_ns, target_rad);
            run.targets_counts
                .push(protocol::angle_to_counts(target_rad));
            if result.is_ok() {
                run.states.push(self.hand.last_state());
            }
            run.results.push(result);
            deadline_ns += PERIOD_NS;
            let now_ns = self.clock.now_ns();
            if now_ns > deadline_ns {
                deadline_ns += (now_ns - deadline_ns).div_ceil(PERIOD_NS) * PERIOD_NS;
            }
            self.clock.sleep_until_ns(deadline_ns);
        }
        run
    }

    fn stats(&self) -> LinkStats {
        self.hand.stats()
    }

    fn status(&self) -> EmulatorStatus {
        self.emulator.status()
    }
}

/// Every accepted state is one of the emulator's intact replies, in order.
fn assert_states_are_intact_replies(states: &[FingerState], status: &EmulatorStatus) {
    let mut intact = status.intact_index_positions.iter();
    for state in states {
        assert!(
            intact.any(|&p| protocol::counts_to_angle(p) == state.angle_rad),
            "state {} rad is no intact reply (in order) of {:?}",
            state.angle_rad,
            status.intact_index_positions
        );
    }
}

/// Every position command the emulator accepted is one the test sent, unchanged and in order.
fn assert_commands_arrived_unchanged(run: &Run, status: &EmulatorStatus) {
    assert_eq!(status.accepted_index_targets, run.targets_counts);
    assert_eq!(status.firmware.bad_checksums, 0);
    assert_eq!(status.firmware.malformed_frames, 0);
}

fn count_errors(run: &Run, error: HandError) -> usize {
    run.results.iter().filter(|r| **r == Err(error)).count()
}

#[test]
fn a_clean_line_answers_every_command() {
    let mut rig = Rig::new();
    let run = rig.command(30);
    let stats = rig.stats();
    assert!(run.results.iter().all(Result::is_ok), "{:?}", run.results);
    assert_eq!(
        (
            stats.timeouts,
            stats.bad_checksums,
            stats.malformed_frames,
            stats.fragments
        ),
        (0, 0, 0, 0)
    );
    let status = rig.status();
    assert_states_are_intact_replies(&run.states, &status);
    assert_commands_arrived_unchanged(&run, &status);
}

#[test]
fn noise_bursts_are_counted_and_every_reply_still_lands() {
    let mut rig = Rig::with_faults(FaultPlan {
        noise_every: 1,
        noise_len: 24,
        ..FaultPlan::default()
    });
    let run = rig.command(30);
    let stats = rig.stats();
    let status = rig.status();
    assert!(run.results.iter().all(Result::is_ok), "{:?}", run.results);
    assert_eq!(status.noise_bursts, 30);
    let garbage = stats.fragments + stats.malformed_frames + stats.bad_checksums;
    assert!(garbage >= 30, "{stats:?}");
    assert_states_are_intact_replies(&run.states, &status);
    assert_commands_arrived_unchanged(&run, &status);
}

#[test]
fn dropped_replies_time_out_one_by_one_without_losing_the_link() {
    let mut rig = Rig::with_faults(FaultPlan {
        drop_every: 3,
        ..FaultPlan::default()
    });
    let run = rig.command(30);
    let stats = rig.stats();
    let status = rig.status();
    assert_eq!(status.replies_dropped, 10);
    assert_eq!(
        count_errors(&run, HandError::Timeout),
        10,
        "{:?}",
        run.results
    );
    assert!(
        run.results
            .iter()
            .skip(2)
            .step_by(3)
            .all(|r| *r == Err(HandError::Timeout))
    );
    assert_eq!((stats.timeouts, stats.link_losses), (10, 0));
    assert_states_are_intact_replies(&run.states, &status);
    assert_commands_arrived_unchanged(&run, &status);
}

#[test]
fn bit_flips_are_caught_and_never_reach_the_state() {
    let mut rig = Rig::with_faults(FaultPlan {
        flip_every: 2,
        ..FaultPlan::default()
    });
    let run = rig.command(30);
    let stats = rig.stats();
    let status = rig.status();
    assert_eq!(status.replies_flipped, 15);
    assert_eq!(
        stats.bad_checksums + stats.malformed_frames,
        15,
        "{stats:?}"
    );
    assert_eq!(stats.timeouts, 15);
    assert_eq!(run.states.len(), 15);
    assert_states_are_intact_replies(&run.states, &status);
    assert_commands_arrived_unchanged(&run, &status);
}

#[test]
fn truncated_replies_are_counted_malformed() {
    let mut rig = Rig::with_faults(FaultPlan {
        truncate_every: 2,
        ..FaultPlan::default()
    });
    let run = rig.command(30);
    let stats = rig.stats();
    let status = rig.status();
    assert_eq!(status.replies_truncated, 15);
    assert_eq!(
        (stats.malformed_frames, stats.timeouts),
        (15, 15),
        "{stats:?}"
    );
    assert_states_are_intact_replies(&run.states, &status);
    assert_commands_arrived_unchanged(&run, &status);
}

#[test]
fn late_replies_are_discarded_as_stale() {
    let mut rig = Rig::with_faults(FaultPlan {
        delay_every: 5,
        delay_ms: 150,
        ..FaultPlan::default()
    });
    let run = rig.command(20);
    // Let the last late reply arrive, then one more exchange discards it.
    rig.emulator.set_faults(FaultPlan::default());
    rig.settle();
    let now_ns = rig.clock.now_ns();
    rig.clock.sleep_until_ns(now_ns + 300_000_000);
    let last = rig.hand.command(rig.clock.now_ns(), 0.5);
    let stats = rig.stats();
    let status = rig.status();
    assert_eq!(status.replies_delayed, 4);
    assert!(last.is_ok(), "{last:?}");
    // A late reply can be taken for the next command's (the protocol has no sequence numbers),
    // so a delay costs one or more timeouts, never none.
    assert!((1..=8).contains(&stats.timeouts), "{stats:?}");
    assert_eq!(stats.link_losses, 0);
    // Every reply that timed out arrived later and was thrown away unread.
    assert!(
        stats.stale_bytes >= REPLY_WIRE_LEN * stats.timeouts,
        "{stats:?}"
    );
    assert_states_are_intact_replies(&run.states, &status);
}

#[test]
fn a_hang_up_is_reported_as_link_lost() {
    let mut rig = Rig::with_faults(FaultPlan {
        disconnect_after: Some(5),
        ..FaultPlan::default()
    });
    let run = rig.command(8);
    let stats = rig.stats();
    assert!(
        run.results[..5].iter().all(Result::is_ok),
        "{:?}",
        run.results
    );
    assert_eq!(run.results[5], Err(HandError::LinkLost));
    assert!(
        run.results[6..]
            .iter()
            .all(|r| *r == Err(HandError::LinkLost))
    );
    assert_eq!(stats.link_losses, 1);
    assert_eq!(
        rig.hand.read_state(rig.clock.now_ns()),
        Err(HandError::LinkLost)
    );
    assert_eq!(
        rig.hand.deactivate(rig.clock.now_ns()),
        Err(HandError::LinkLost)
    );
    assert!(rig.status().disconnected);
}

#[test]
fn silence_becomes_link_lost_after_consecutive_timeouts() {
    let mut rig = Rig::with_faults(FaultPlan {
        drop_every: 1,
        ..FaultPlan::default()
    });
    let run = rig.command(6);
    assert_eq!(
        run.results,
        vec![
            Err(HandError::Timeout),
            Err(HandError::Timeout),
            Err(HandError::Timeout),
            Err(HandError::Timeout),
            Err(HandError::LinkLost),
            Err(HandError::LinkLost),
        ]
    );
    assert_eq!(rig.stats().link_losses, 1);
    // Once the line answers again, connect recovers the link.
    rig.emulator.set_faults(FaultPlan::default());
    rig.settle();
    rig.hand.connect(rig.clock.now_ns()).expect("reconnect");
    rig.hand.activate(rig.clock.now_ns()).expect("reactivate");
    rig.hand.command(rig.clock.now_ns(), 0.4).expect("command");
}

#[test]
fn keep_alive_holds_api_mode_and_silence_lets_the_watchdog_expire() {
    let mut rig = Rig::new();
    let start_ns = rig.clock.now_ns();
    let mut sent = 0;
    let mut deadline_ns = start_ns;
    while deadline_ns < start_ns + 700_000_000 {
        if rig.hand.keep_alive(deadline_ns).expect("keep-alive") {
            sent += 1;
        }
        deadline_ns += PERIOD_NS;
        rig.clock.sleep_until_ns(deadline_ns);
    }
    let status = rig.status();
    assert!(status.api_mode);
    assert_eq!(status.firmware.watchdog_expiries, 0);
    // One frame per 50 ms keep-alive period, not one per call.
    assert!((12..=16).contains(&sent), "{sent} keep-alive frames");
    rig.clock.sleep_until_ns(deadline_ns + 500_000_000);
    let status = rig.status();
    assert!(!status.api_mode);
    assert_eq!(status.firmware.watchdog_expiries, 1);
    rig.hand.command(rig.clock.now_ns(), 0.5).expect("command");
    rig.settle();
    assert_eq!(rig.status().firmware.api_entries, 2);
}

#[test]
fn deactivate_walks_to_rest_and_leaves_api_mode() {
    let mut rig = Rig::new();
    rig.command(30);
    rig.hand.deactivate(rig.clock.now_ns()).expect("deactivate");
    rig.settle();
    let status = rig.status();
    assert!(!status.api_mode);
    assert_eq!(status.firmware.exits, 1);
    assert!(
        (status.index_angle_rad - 0.087).abs() < 0.03,
        "{}",
        status.index_angle_rad
    );
}
