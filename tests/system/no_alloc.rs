//! The real-time paths allocate nothing: a `SerialHand` exchange on the emulator's pty and the
//! audio callback's `CaptureWriter`. `shared::alloc_count`'s counting global allocator counts, per
//! thread, the allocations made while a measurement runs.

use integration_tests::emulator::{Emulator, EmulatorConfig};
use rt_controller::audio::cpal_source::CaptureWriter;
use rt_controller::audio::ring::block_ring;
use rt_controller::clock::{Clock, MonotonicClock};
use rt_controller::hand::Hand;
use rt_controller::hand::serial::SerialHand;
use shared::alloc_count::{CountingAllocator, allocations_in as counted_allocations};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// Allocations made by this thread while `f` runs.
fn allocations_in(f: impl FnOnce()) -> u64 {
    counted_allocations(f).1
}

#[test]
fn the_counter_sees_an_allocation() {
    let n = allocations_in(|| drop(std::hint::black_box(vec![1u8; 64])));
    assert_eq!(n, 1);
}

#[test]
fn serial_hand_exchanges_do_not_allocate() {
    let emulator = Emulator::spawn(EmulatorConfig::default()).expect("opening a pty");
    let mut hand = SerialHand::open(emulator.hand_settings(), MonotonicClock).expect("open");
    let mut clock = MonotonicClock;
    hand.connect(clock.now_ns()).expect("connect");
    hand.activate(clock.now_ns()).expect("activate");
    for k in 0..20 {
        hand.command(clock.now_ns(), 0.3 + 0.01 * k as f32)
            .expect("warm-up");
    }
    let mut results = Vec::with_capacity(200);
    let n = allocations_in(|| {
        for k in 0..100 {
            let now_ns = clock.now_ns();
            results.push(hand.read_state(now_ns).map(|_| ()));
            results.push(hand.command(now_ns, 0.3 + 0.005 * k as f32));
            clock.sleep_until_ns(now_ns + 2_000_000);
        }
    });
    assert!(results.iter().all(Result::is_ok), "{:?}", hand.stats());
    assert_eq!(n, 0, "allocations in 200 exchanges");
}

#[test]
fn the_capture_callback_does_not_allocate() {
    let (producer, consumer) = block_ring(64);
    let mut sut = CaptureWriter::new(producer, 2);
    let data: Vec<i16> = (0..2048).map(|i| (i * 13) as i16).collect();
    sut.write_interleaved(&data, 0);
    while consumer.pop().is_some() {}
    let n = allocations_in(|| {
        for k in 0..20u64 {
            sut.write_interleaved(&data, k * 23_219_955);
            while consumer.pop().is_some() {}
        }
    });
    assert_eq!(n, 0);
}
