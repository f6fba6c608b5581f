#!/usr/bin/env bash
# The main job: the paper's Example 1 (six Euler-Lagrange robots, heat source, hexagon
# formation) on the ring 1-2-3-4-5-6-1, run as 7 processes: one clock coordinator and six
# agents exchanging only their estimates over iceoryx2 shared memory.
#
# Usage: scripts/ring6.sh [--topology FILE] [--scenario DIR] [--out DIR] [--run ID]
# Swapping the topology or the scenario needs no rebuild. After the run, the figures (PNG,
# SVG) and report.md are written to DIR/report/. The results of an earlier run in DIR are
# replaced (launch --force), and the launcher's warning line says which files it replaced.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
scenario="$root/scenarios/paper-example1"
out="$root/out/ring6"
extra=()
topology=()
while [ $# -gt 0 ]; do
  case "$1" in
    --topology) extra+=(--topology "$2"); topology=(--topology "$2"); shift 2 ;;
    --scenario) scenario="$2"; shift 2 ;;
    --out) out="$2"; shift 2 ;;
    --run) extra+=(--run "$2"); shift 2 ;;
    -h|--help) sed -n '2,11p' "$0"; exit 0 ;;
    *) echo "ring6.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done
# DPTCO_NO_BUILD=1 skips the build (the test suite sets it: it has built the binaries).
if [ "${DPTCO_NO_BUILD:-0}" != 1 ]; then
  cargo build --release --quiet --bins --manifest-path "$root/Cargo.toml"
fi
coordinator="$root/target/release/coordinator"
"$coordinator" launch --force --scenario "$scenario" --out "$out" "${extra[@]}"
"$coordinator" report --quiet --scenario "$scenario" "${topology[@]}" "$out"
