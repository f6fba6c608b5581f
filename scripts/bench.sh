#!/usr/bin/env bash
# Every benchmark figure of dptco from one command: builds the release binaries, runs the
# measurements (separate processes, repeated, medians), writes bench/results.json and prints
# the tables. BENCHMARKS.md explains each figure.
#
# Usage: scripts/bench.sh [--quick] [--reps N] [--only round,auto,scaling,accuracy,profile]
#   --quick   a short version (three repetitions, fewer configurations): about 8 minutes
#   --only    re-run some sections and keep the others of an existing bench/results.json
# Other work on the machine distorts the figures: a measurement during which other processes
# used more than 15% of the CPU is repeated, and flagged in the results if it stays busy.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
case "${1:-}" in
  -h|--help) sed -n '2,10p' "$0"; exit 0 ;;
esac
if [ "${DPTCO_NO_BUILD:-0}" != 1 ]; then
  cargo build --release --quiet --bins --manifest-path "$root/Cargo.toml"
fi
cd "$root"
exec "$root/target/release/dptco-bench" --root "$root" "$@"
