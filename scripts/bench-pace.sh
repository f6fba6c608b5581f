#!/usr/bin/env bash
# Real time (BENCHMARKS.md, 8): how close to T a run keeps real time, and what a tick costs.
#
# Usage: scripts/bench-pace.sh [--out DIR] [--no-zenoh] [--protocol per-tick|per-stage] [--only-paced]
#
# --protocol passes the round protocol to every launch (default: launch's own default);
# --only-paced runs part 1 alone.
#
# 1. Example 1 paced in real time (--pace realtime) at T = 1 s and T = 10 s
#    (--prescribed-time), RK4 and Heun (--scheme), over iceoryx2 and over zenoh on loopback:
#    summary.json's pace (eps_kept, first late tick, largest lateness) next to the bound that
#    the tick spacing predicts from the measured median tick latency L: uniform ticks in s give
#    dt = (max_step / k)(T - t) for alpha = k mu, so every tick fits while
#    (max_step / k)(T - t) >= L, that is up to eps = k L / (max_step T).
# 2. The tick latency against T - t of both paper examples at full speed over iceoryx2, by
#    decade of T - t (clock.csv).
# 3. The tick latency of the round protocol (launch's default, or --protocol) on quadratic
#    rings of N = 6, 24 and 96 agents (scaffolded, seed 1, --eps 0.5 for N > 6).
# Every run of one invocation is made one after the other, so the table compares within one
# run of the script. Prints markdown tables (scripts/pace_table.py).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
out="${TMPDIR:-/tmp}/dptco-bench-pace"
zenoh=1
protocol=()
only_paced=0
while [ $# -gt 0 ]; do
  case "$1" in
    --out) out="$2"; shift 2 ;;
    --no-zenoh) zenoh=0; shift ;;
    --protocol) protocol=(--protocol "$2"); shift 2 ;;
    --only-paced) only_paced=1; shift ;;
    -h|--help) sed -n '2,21p' "$0"; exit 0 ;;
    *) echo "bench-pace.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done
if [ "${DPTCO_NO_BUILD:-0}" != 1 ]; then
  cargo build --release --quiet --bins --manifest-path "$root/Cargo.toml"
fi
coordinator="$root/target/release/coordinator"
mkdir -p "$out"
echo "load average before: $(cut -d' ' -f1-3 /proc/loadavg)"
launch() { # dir args...
  local dir="$1"; shift
  "$coordinator" launch --out "$dir" --force --quiet ${protocol[@]+"${protocol[@]}"} "$@" >"$dir.log" 2>&1 || echo "failed: $dir (see $dir.log)" >&2
}
transports=iceoryx2
[ "$zenoh" = 1 ] && transports="iceoryx2 zenoh"
for tr in $transports; do
  for T in 1 10; do
    for scheme in rk4 heun; do
      launch "$out/ex1-$tr-T$T-$scheme" --scenario "$root/scenarios/paper-example1" \
        --pace realtime --prescribed-time "$T" --scheme "$scheme" --transport "$tr"
    done
  done
done
if [ "$only_paced" = 1 ]; then
  echo "load average after: $(cut -d' ' -f1-3 /proc/loadavg)"
  python3 "$root/scripts/pace_table.py" "$out"
  exit 0
fi
for ex in 1 2; do
  launch "$out/ex$ex-asfast" --scenario "$root/scenarios/paper-example$ex"
done
launch "$out/n6" --scenario "$root/scenarios/quadratic-ring6"
python3 - "$out" <<'PY'
import sys
n = 96
lines = ['name = "ring96"', 'description = "Ring 1-2-...-96-1, unit weights"',
         'agents = [%s]' % ", ".join(str(i) for i in range(1, n + 1)), 'edges = [']
lines += ['    [%d, %d],' % (i, i % n + 1) for i in range(1, n + 1)]
open(sys.argv[1] + "/ring96.toml", "w").write("\n".join(lines) + "\n]\n")
PY
for n in 24 96; do
  topo="$root/topologies/ring$n.toml"
  [ "$n" = 96 ] && topo="$out/ring96.toml"
  rm -rf "$out/scen$n"
  "$coordinator" scaffold --topology "$topo" --seed 1 --out "$out/scen$n" >/dev/null 2>&1
  launch "$out/n$n" --scenario "$out/scen$n" --eps 0.5
done
echo "load average after: $(cut -d' ' -f1-3 /proc/loadavg)"
python3 "$root/scripts/pace_table.py" "$out"
