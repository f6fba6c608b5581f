#!/usr/bin/env bash
# The round cost over zenoh across three emulated hosts (network namespaces, scripts/hosts3.sh)
# against zenoh on loopback and iceoryx2 on one host, at N = 6 (scenarios/quadratic-ring6) and
# N = 24 (a quadratic scenario scaffolded on topologies/ring24.toml, seed 1, shortened with
# --eps 0.5), and the time from start to exit of Example 1 in each setting.
#
# Usage: sudo scripts/bench-zenoh.sh [--reps R]   (default 3)
#
# Each repetition runs every setting once, one after the other (interleaved), so that a change
# in the machine's load hits all of them alike. Settings:
#   netns             scripts/hosts3.sh: zenoh across namespaces A, B, C, agents in thirds
#   zenoh-loopback    coordinator launch --transport zenoh (the launcher's default placement,
#                     which leaves zenoh's processes to the scheduler, as the netns ones are)
#   zenoh-loopback-1  the same with --placement one-core (every process on one core, the
#                     iceoryx2 default up to 16 agents)
#   iceoryx2          coordinator launch (the default transport and placement)
# The round cost is wall_seconds / rounds of the run's summary.json (the coordinator's
# `us_per_round`). Prints every measurement, then the medians and the ratios to iceoryx2.
# Needs root (for the namespaces). Other work on the machine distorts the figures: each
# measurement waits until the machine is at least 90% idle (at most 10 minutes, then it is
# flagged as busy).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
reps=3
while [ $# -gt 0 ]; do
  case "$1" in
    --reps) reps="$2"; shift 2 ;;
    -h|--help) sed -n '2,19p' "$0"; exit 0 ;;
    *) echo "bench-zenoh.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done
if [ "$(id -u)" != 0 ]; then
  echo "bench-zenoh.sh: must run as root: the cross-host runs use network namespaces (try: sudo $0)" >&2
  exit 1
fi
if [ "${DPTCO_NO_BUILD:-0}" != 1 ]; then
  cargo build --release --quiet --bins --manifest-path "$root/Cargo.toml"
fi
export DPTCO_NO_BUILD=1
coordinator="$root/target/release/coordinator"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

"$coordinator" scaffold --topology "$root/topologies/ring24.toml" --seed 1 --out "$work/ring24" \
  2>/dev/null
# N | scenario | flags
cases=(
  "6|$root/scenarios/quadratic-ring6|"
  "24|$work/ring24|--eps 0.5"
)
settings=(netns zenoh-loopback zenoh-loopback-1 iceoryx2)

# A field of the top level of summary.json (the first occurrence of "NAME": VALUE).
field() {
  sed -n "s/^  \"$2\": \([^,]*\),\{0,1\}$/\1/p" "$1/summary.json" | head -n 1
}

# run SETTING SCENARIO OUT FLAGS...: one run; its output and log in OUT.
run() {
  local setting="$1" scenario="$2" out="$3"
  shift 3
  mkdir -p "$out"
  case "$setting" in
    netns)
      "$root/scripts/hosts3.sh" --scenario "$scenario" --out "$out" -- "$@" ;;
    zenoh-loopback)
      "$coordinator" launch --quiet --force --transport zenoh --scenario "$scenario" \
        --out "$out" "$@" ;;
    zenoh-loopback-1)
      "$coordinator" launch --quiet --force --transport zenoh --placement one-core \
        --scenario "$scenario" --out "$out" "$@" ;;
    iceoryx2)
      "$coordinator" launch --quiet --force --scenario "$scenario" --out "$out" "$@" ;;
  esac >"$out.log" 2>&1 || {
    echo "bench-zenoh.sh: the $setting run of $scenario failed; its log:" >&2
    tail -n 20 "$out.log" >&2
    exit 1
  }
}

now() { date +%s.%N; }

# The fraction of the last second the machine's CPUs were idle, in percent.
idle_percent() {
  local a b
  a="$(head -n 1 /proc/stat)"
  sleep 1
  b="$(head -n 1 /proc/stat)"
  awk -v a="$a" -v b="$b" 'BEGIN {
    n = split(a, x); split(b, y); total = 0
    for (i = 2; i <= n; i++) total += y[i] - x[i]
    idle = (y[5] - x[5]) + (y[6] - x[6])
    printf "%d", (total > 0 ? 100 * idle / total : 100) }'
}

# Before each measurement: wait (at most 10 minutes) until the machine is at least 90% idle,
# so that other work does not distort it; a measurement that starts busy is flagged.
flag=""
wait_idle() {
  local waited=0 idle
  while idle="$(idle_percent)" && [ "$idle" -lt 90 ]; do
    if [ "$waited" -ge 600 ]; then
      echo "bench-zenoh.sh: the machine is still busy (${idle}% idle); measuring anyway" >&2
      flag=" (busy: ${idle}% idle)"
      return
    fi
    sleep 4
    waited=$((waited + 5))
  done
  flag=""
}

echo "load average at the start: $(cut -d' ' -f1-3 /proc/loadavg)"
results="$work/results"
: >"$results"
for rep in $(seq 1 "$reps"); do
  for c in "${cases[@]}"; do
    IFS='|' read -r n scenario flags <<<"$c"
    for s in "${settings[@]}"; do
      out="$work/round-$n-$s-$rep"
      wait_idle
      # shellcheck disable=SC2086 # flags are words
      run "$s" "$scenario" "$out" $flags
      wall="$(field "$out" wall_seconds)"
      rounds="$(field "$out" rounds)"
      us="$(awk -v w="$wall" -v r="$rounds" 'BEGIN { printf "%.1f", 1e6 * w / r }')"
      echo "round N=$n $s rep $rep: $rounds rounds, $wall s, $us us/round$flag"
      echo "round-$n $s $rep $us" >>"$results"
    done
  done
  for s in "${settings[@]}"; do
    out="$work/ex1-$s-$rep"
    wait_idle
    start="$(now)"
    run "$s" "$root/scenarios/paper-example1" "$out"
    seconds="$(awk -v a="$start" -v b="$(now)" 'BEGIN { printf "%.2f", b - a }')"
    echo "example 1 start to exit, $s rep $rep: $seconds s$flag"
    echo "ex1 $s $rep $seconds" >>"$results"
  done
done
echo "load average at the end: $(cut -d' ' -f1-3 /proc/loadavg)"

# median KEY SETTING
median() {
  awk -v k="$1" -v s="$2" '$1 == k && $2 == s { print $4 }' "$results" | sort -g |
    awk '{ v[NR] = $1 } END { if (NR % 2) print v[(NR + 1) / 2]; else printf "%.2f\n", (v[NR / 2] + v[NR / 2 + 1]) / 2 }'
}
minmax() {
  awk -v k="$1" -v s="$2" '$1 == k && $2 == s { print $4 }' "$results" | sort -g |
    awk 'NR == 1 { lo = $1 } { hi = $1 } END { print lo "-" hi }'
}
echo
echo "medians of $reps ([min-max]); ratio = median / median of iceoryx2"
printf '%-10s %-18s %22s %8s\n' "what" "setting" "median [min-max]" "ratio"
for key in round-6 round-24 ex1; do
  base="$(median "$key" iceoryx2)"
  for s in "${settings[@]}"; do
    m="$(median "$key" "$s")"
    ratio="$(awk -v a="$m" -v b="$base" 'BEGIN { printf "%.1f", a / b }')"
    unit="us/round"
    [ "$key" = ex1 ] && unit="s"
    printf '%-10s %-18s %22s %8s\n' "$key" "$s" "$m $unit [$(minmax "$key" "$s")]" "$ratio"
  done
done
