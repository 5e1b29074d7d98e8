#!/usr/bin/env bash
# Runs every check soundtap's CI runs: formatting, clippy with warnings as errors, and all tests.
# Tests run in release mode: the simulator and PPO tests are far too slow unoptimised.
set -euo pipefail
cd "$(dirname "$0")/.."

scripts/install-deps.sh

echo "== cargo fmt --check"
cargo fmt --all -- --check

echo "== cargo clippy"
cargo clippy --workspace --all-targets --release -- -D warnings

echo "== cargo test"
cargo test --workspace --release

echo "== learning-benchmark: unit tests of its parsing (the benchmark itself is not run)"
scripts/learning-benchmark --self-test
