#!/usr/bin/env bash
# Runs the whole fault table of tests/tests/faults/matrix.rs: every fault (an agent killed, an
# agent hung by SIGSTOP, the coordinator killed under the launcher and started by hand, an
# agent that reports a non-finite state) over transport {iceoryx2, zenoh} x protocol
# {per-stage, per-tick} x pace {asfast, realtime:0.1}, 40 cases. The default test run (and
# CI) takes a seeded sample of 10 of them.
#
#   scripts/faults.sh [SEED]
#
# SEED (else $DPTCO_FAULT_SEED, else one drawn from the clock; printed either way) draws each
# case's victim and the row at which the fault comes, so a failing case replays with
#   DPTCO_FAULT_SEED=SEED DPTCO_FAULT_SAMPLE=<fault/transport/protocol/pace,...> \
#     cargo test --release -p dptco-tests --test faults -- --nocapture every_fault_of_the_table
# The test names every failing case with the command line that replays it.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ $# -gt 1 ]; then
  echo "usage: scripts/faults.sh [SEED]" >&2
  exit 2
fi
if [ $# = 1 ]; then
  export DPTCO_FAULT_SEED="$1"
fi
export DPTCO_FAULT_SAMPLE=all
cargo build --release --workspace --bins
cargo test --release -p dptco-tests --test faults -- --nocapture \
  every_fault_of_the_table_stops_the_run_cleanly_naming_who_failed
