#!/usr/bin/env bash
# Runs every check soundtap's CI runs: formatting, clippy with warnings as errors, and all tests
# but the long suite (the sweeps: `scripts/learning-benchmark --long-suite`).
# Tests run in release mode: the simulator and PPO tests are far too slow unoptimised.
set -euo pipefail
cd "$(dirname "$0")/.."

scripts/install-deps.sh

echo "== cargo fmt --check"
cargo fmt --all -- --check

echo "== cargo clippy"
cargo clippy --workspace --all-targets --release -- -D warnings

# The system tests run the rt-controller and learner binaries as child processes, and build them
# first (`build_binary` in tests/src/lib.rs) with exactly these commands, in the tests' profile.
# Built here, before any test runs, that nested build finds them fresh and does nothing.
echo "== cargo build: the binaries the system tests run"
cargo build --release -p rt-controller --bin rt-controller --features rt-controller/conformance
cargo build --release -p learner --bin learner

# Tests that keep wall-clock deadlines (the hand emulator on a pty, training on it, the simulated
# rig at real-time pace, the link between two hosts), as name filters of the system test binary. The first pass skips them,
# the second runs only them, so none runs twice or is left out, and none runs beside the
# CPU-heavy tests.
realtime=(
    hand_conformance::
    hand_faults::
    link::
    no_alloc::serial_hand_exchanges_do_not_allocate
    train_free::
    train_serial::
)
skip_realtime=()
for filter in "${realtime[@]}"; do
    skip_realtime+=(--skip "$filter")
done

echo "== cargo test: all but the real-time tests"
cargo test --workspace --release -- "${skip_realtime[@]}"

echo "== cargo test: the real-time tests, on their own"
cargo test --workspace --release --test system -- "${realtime[@]}"

echo "== learning-benchmark: unit tests of its parsing (the benchmark itself is not run)"
scripts/learning-benchmark --self-test

echo "== train-generalist: unit tests of its parsing (the training itself is not run)"
scripts/train-generalist --self-test
