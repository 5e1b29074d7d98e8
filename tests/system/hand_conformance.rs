//! The `Hand` conformance suite against `SerialHand` on the firmware emulator's pty. Another
//! hand runs the same suite by giving `hand_conformance_tests!` its own constructor.

use integration_tests::emulator::{Emulator, EmulatorConfig};
use rt_controller::clock::MonotonicClock;
use rt_controller::hand::conformance::ConformanceSpec;
use rt_controller::hand::serial::SerialHand;
use serialport::TTYPort;

/// A serial hand opened on a fresh emulator; the emulator is the guard.
fn serial_hand_on_emulator() -> (
    SerialHand<TTYPort, MonotonicClock>,
    MonotonicClock,
    Emulator,
) {
    let emulator = Emulator::spawn(EmulatorConfig::default()).expect("opening a pty");
    let hand = SerialHand::open(emulator.hand_settings(), MonotonicClock)
        .expect("opening the emulator's pty slave");
    (hand, MonotonicClock, emulator)
}

rt_controller::hand_conformance_tests!(serial_hand_on_emulator, ConformanceSpec::default());
