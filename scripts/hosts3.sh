#!/usr/bin/env bash
# Three hosts emulated with network namespaces: the paper's Example 1 on the ring of six over
# zenoh, with the coordinator and agents 1-2 on host A, agents 3-4 on host B and agents 5-6 on
# host C (a scenario of N agents: agents 1..N in three consecutive thirds over A, B, C).
# A is the hub: one veth pair A-B (10.213.1.0/24) and one A-C (10.213.2.0/24); B and C route
# to A's addresses through their link. The coordinator listens on A's address on the A-B link
# (10.213.1.1); every agent connects to it. No address outside 10.213.0.0/16 is used and the
# namespaces have no link to the host's own network.
#
# Usage: sudo scripts/hosts3.sh [--scenario DIR] [--out DIR] [--port PORT] [-- FLAGS...]
# FLAGS (e.g. --eps 1e-3, --max-step 0.05, --topology FILE) are given to every process of the
# run and to `coordinator summarize`. Prints the same results table as scripts/ring6.sh.
# Needs root (network namespaces). Every namespace and link it makes is removed at the end,
# also on failure and on Ctrl-C; the run key lives in a temporary directory removed too.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
scenario="$root/scenarios/paper-example1"
out="$root/out/hosts3"
port=7447
extra=()
while [ $# -gt 0 ]; do
  case "$1" in
    --scenario) scenario="$2"; shift 2 ;;
    --out) out="$2"; shift 2 ;;
    --port) port="$2"; shift 2 ;;
    --) shift; extra+=("$@"); break ;;
    -h|--help) sed -n '2,14p' "$0"; exit 0 ;;
    *) extra+=("$1"); shift ;;
  esac
done
if [ "$(id -u)" != 0 ]; then
  echo "hosts3.sh: must run as root: it creates network namespaces and veth pairs (try: sudo $0 $*)" >&2
  exit 1
fi
if ! ip netns list >/dev/null 2>&1; then
  echo "hosts3.sh: 'ip netns' does not work here (iproute2 with network namespace support is needed)" >&2
  exit 1
fi
# DPTCO_NO_BUILD=1 skips the build (the test suite sets it: it has built the binaries).
if [ "${DPTCO_NO_BUILD:-0}" != 1 ]; then
  cargo build --release --quiet --bins --manifest-path "$root/Cargo.toml"
fi
coordinator="$root/target/release/coordinator"
agent="$root/target/release/agent"
for b in "$coordinator" "$agent"; do
  [ -x "$b" ] || { echo "hosts3.sh: $b is missing (cargo build --release --bins)" >&2; exit 1; }
done

if [ ! -f "$scenario/scenario.toml" ]; then
  echo "hosts3.sh: no scenario at $scenario (expected $scenario/scenario.toml)" >&2
  exit 2
fi
# The number of agents: `agents = N` of the scenario file (the agent ids are 1..N).
n="$(sed -n 's/^agents *= *\([0-9][0-9]*\).*/\1/p' "$scenario/scenario.toml" | head -n 1)"
if [ -z "$n" ] || [ "$n" -lt 1 ]; then
  echo "hosts3.sh: cannot read 'agents = N' from $scenario/scenario.toml" >&2
  exit 2
fi
ns_a="dptco-a-$$"
ns_b="dptco-b-$$"
ns_c="dptco-c-$$"
tmp="$(mktemp -d)"
pids=()
made=()
cleanup() {
  local rc=$?
  trap - EXIT INT TERM
  for p in "${pids[@]}"; do
    kill -KILL "$p" 2>/dev/null || true
  done
  for p in "${pids[@]}"; do
    wait "$p" 2>/dev/null || true
  done
  # Removing a namespace removes the veth ends inside it (and so their peers).
  for ns in "${made[@]}"; do
    ip netns delete "$ns" 2>/dev/null || true
  done
  rm -rf "$tmp"
  exit "$rc"
}
trap cleanup EXIT
trap 'echo "hosts3.sh: interrupted" >&2; exit 130' INT
trap 'echo "hosts3.sh: terminated" >&2; exit 143' TERM

for ns in "$ns_a" "$ns_b" "$ns_c"; do
  ip netns add "$ns"
  made+=("$ns")
  ip -n "$ns" link set lo up
done
# The veth ends are created directly inside the namespaces: no name in the host's namespace.
ip link add to-b netns "$ns_a" type veth peer name to-a netns "$ns_b"
ip link add to-c netns "$ns_a" type veth peer name to-a netns "$ns_c"
ip -n "$ns_a" addr add 10.213.1.1/24 dev to-b
ip -n "$ns_b" addr add 10.213.1.2/24 dev to-a
ip -n "$ns_a" addr add 10.213.2.1/24 dev to-c
ip -n "$ns_c" addr add 10.213.2.2/24 dev to-a
ip -n "$ns_a" link set to-b up
ip -n "$ns_a" link set to-c up
ip -n "$ns_b" link set to-a up
ip -n "$ns_c" link set to-a up
# C reaches the coordinator's address (on A's A-B link) through A.
ip -n "$ns_c" route add 10.213.1.0/24 via 10.213.2.1
ip -n "$ns_b" route add 10.213.2.0/24 via 10.213.1.1

hub="10.213.1.1"
key="$tmp/run.key"
"$coordinator" keygen --out "$key" >/dev/null
run="hosts3-$$"
mkdir -p "$out"
rm -f "$out"/agent-*.csv "$out"/summary.json
common=(--scenario "$scenario" --run "$run" --out "$out" --transport zenoh --run-key "$key" ${extra[@]+"${extra[@]}"})
echo "hosts: A=$ns_a (coordinator; $hub), B=$ns_b (10.213.1.2), C=$ns_c (10.213.2.2); agents 1-$n in thirds over A, B, C" >&2

# Every process's log lines are prefixed with its name, as `coordinator launch` does; the
# coordinator's machine-readable stdout lines (dptco-...) are dropped.
ip netns exec "$ns_a" "$coordinator" run "${common[@]}" --listen "tcp/$hub:$port" \
  > >(grep --line-buffered -v '^dptco-' >&2) 2> >(sed -u 's/^/[coordinator] /' >&2) &
coordinator_pid=$!
pids+=("$coordinator_pid")
# Agents 1..N in three consecutive thirds: for six, 1-2 on A, 3-4 on B, 5-6 on C.
hosts=("$ns_a" "$ns_b" "$ns_c")
agent_pids=()
for id in $(seq 1 "$n"); do
  ip netns exec "${hosts[$(( (id - 1) * 3 / n ))]}" "$agent" "${common[@]}" --id "$id" --connect "tcp/$hub:$port" \
    2> >(sed -u "s/^/[agent $id] /" >&2) &
  pids+=("$!")
  agent_pids+=("$id:$!")
done

failed=0
if ! wait "$coordinator_pid"; then
  echo "hosts3.sh: the coordinator failed" >&2
  failed=1
fi
for entry in "${agent_pids[@]}"; do
  if ! wait "${entry#*:}"; then
    echo "hosts3.sh: agent ${entry%%:*} failed" >&2
    failed=1
  fi
done
pids=()
[ "$failed" = 0 ] || exit 1
"$coordinator" summarize --scenario "$scenario" --out "$out" ${extra[@]+"${extra[@]}"}
echo "outputs: $out"
