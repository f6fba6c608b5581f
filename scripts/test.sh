#!/usr/bin/env bash
# Runs the whole test suite: unit tests of the engine and integration tests that start real
# agent and coordinator processes. The integration tests use the release binaries.
#
#   scripts/test.sh [--long] [cargo test arguments...]
#
# --long also runs the tests marked #[ignore] as long (the 20-kill-point fault test of
# tests/tests/reliability_faults.rs), but not the benchmarks named benchmark_*; CI runs with
# --long.
set -euo pipefail
cd "$(dirname "$0")/.."
long=0
separator=0
args=()
for a in "$@"; do
  if [ "$a" = "--long" ] && [ "$separator" = 0 ]; then
    long=1
    continue
  fi
  [ "$a" = "--" ] && separator=1
  args+=("$a")
done
if [ "$long" = 1 ]; then
  # Test-binary arguments follow `--`; add one unless the caller already did.
  [ "$separator" = 0 ] && args+=("--")
  # Benchmarks (tests named benchmark_*) are ignored too, but they measure, not test.
  args+=("--include-ignored" "--skip" "benchmark_")
fi
cargo build --release --workspace --bins
cargo test --release --workspace ${args[@]+"${args[@]}"}
