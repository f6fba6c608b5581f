#!/usr/bin/env bash
# The round protocols side by side (BENCHMARKS.md, 10): the per-tick latency of the per-stage
# and the per-tick protocol on quadratic rings of N = 6, 24 and 96 agents (RK4; N = 6 the
# shipped quadratic-ring6, N = 24 and 96 scaffolded, seed 1, --eps 0.99: their first ~1% of T, a few hundred ticks), over iceoryx2 at
# full speed. Each (N, protocol) runs REPS times, the protocols alternating, all in one
# invocation, so the ratios compare within one run of the script. The latency of a tick is
# done_s - release_s of the coordinator's clock.csv; the table gives the median over the
# ticks of every repetition, the ratio per-tick / per-stage, and the cost per agent.
#
# Usage: scripts/bench-protocol.sh [--out DIR] [--reps N] [--zenoh]
#   --zenoh also measures N = 6 over zenoh on loopback.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
out="${TMPDIR:-/tmp}/dptco-bench-protocol"
reps=3
zenoh=0
while [ $# -gt 0 ]; do
  case "$1" in
    --out) out="$2"; shift 2 ;;
    --reps) reps="$2"; shift 2 ;;
    --zenoh) zenoh=1; shift ;;
    -h|--help) sed -n '2,12p' "$0"; exit 0 ;;
    *) echo "bench-protocol.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done
if [ "${DPTCO_NO_BUILD:-0}" != 1 ]; then
  cargo build --release --quiet --bins --manifest-path "$root/Cargo.toml"
fi
coordinator="$root/target/release/coordinator"
mkdir -p "$out"
echo "load average before: $(cut -d' ' -f1-3 /proc/loadavg)"
python3 - "$out" <<'PY'
import sys
n = 96
lines = ['name = "ring96"', 'description = "Ring 1-2-...-96-1, unit weights"',
         'agents = [%s]' % ", ".join(str(i) for i in range(1, n + 1)), 'edges = [']
lines += ['    [%d, %d],' % (i, i % n + 1) for i in range(1, n + 1)]
open(sys.argv[1] + "/ring96.toml", "w").write("\n".join(lines) + "\n]\n")
PY
declare -A scen
scen[6]="$root/scenarios/quadratic-ring6"
for n in 24 96; do
  topo="$root/topologies/ring$n.toml"
  [ "$n" = 96 ] && topo="$out/ring96.toml"
  rm -rf "$out/scen$n"
  "$coordinator" scaffold --topology "$topo" --seed 1 --out "$out/scen$n" >/dev/null 2>&1
  scen[$n]="$out/scen$n"
done
launch() { # dir args...
  local dir="$1"; shift
  "$coordinator" launch --out "$dir" --force --quiet "$@" >"$dir.log" 2>&1 || echo "failed: $dir (see $dir.log)" >&2
}
cases="6 24 96"
for n in $cases; do
  extra=()
  [ "$n" != 6 ] && extra=(--eps 0.99)
  for r in $(seq 1 "$reps"); do
    for p in per-stage per-tick; do
      launch "$out/n$n-$p-$r" --scenario "${scen[$n]}" --scheme rk4 --protocol "$p" "${extra[@]}"
    done
  done
done
if [ "$zenoh" = 1 ]; then
  for r in $(seq 1 "$reps"); do
    for p in per-stage per-tick; do
      launch "$out/z6-$p-$r" --scenario "${scen[6]}" --scheme rk4 --protocol "$p" --transport zenoh
    done
  done
fi
echo "load average after: $(cut -d' ' -f1-3 /proc/loadavg)"
python3 - "$out" "$reps" "$zenoh" <<'PY'
import csv, glob, statistics, sys
out, reps, zenoh = sys.argv[1], int(sys.argv[2]), sys.argv[3] == "1"
def lat(prefix):
    v = []
    for r in range(1, reps + 1):
        try:
            with open(f"{out}/{prefix}-{r}/clock.csv") as f:
                v += [float(x["done_s"]) - float(x["release_s"]) for x in csv.DictReader(f)]
        except FileNotFoundError:
            pass
    return v
print("| transport | N | ticks per run | per-stage median [us] | p90 | per-tick median [us] | p90 | per-tick / per-stage | per-tick per agent [us] |")
print("|---|---|---|---|---|---|---|---|---|")
rows = [("iceoryx2", n, f"n{n}") for n in (6, 24, 96)]
if zenoh:
    rows.append(("zenoh", 6, "z6"))
for tr, n, key in rows:
    s, t = sorted(lat(f"{key}-per-stage")), sorted(lat(f"{key}-per-tick"))
    if not s or not t:
        print(f"| {tr} | {n} | missing | | | | | | |")
        continue
    ms, mt = statistics.median(s), statistics.median(t)
    p90 = lambda v: v[int(0.9 * (len(v) - 1))]
    print(f"| {tr} | {n} | {len(t) // reps} | {1e6*ms:.1f} | {1e6*p90(s):.1f} | {1e6*mt:.1f} | {1e6*p90(t):.1f} | {mt/ms:.2f} | {1e6*mt/n:.2f} |")
PY
