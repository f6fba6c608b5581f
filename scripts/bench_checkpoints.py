#!/usr/bin/env python3
"""Checkpoints and recovery, measured (BENCHMARKS.md section 14).

    python3 scripts/bench_checkpoints.py [--reps R] [--kills K]

Builds nothing: run `cargo build --release --bins` first. Three measurements, each over real
`coordinator launch` runs on this host (iceoryx2, the default protocol and placement):

1. Overhead: the extra wall time of the checkpoint boundaries of Example 1 and Example 2 at
   `--checkpoint-every` 100, 500 (the default) and 1000, within each run: from `clock.csv`,
   each boundary tick's latency and the gap after it (the agents' and the coordinator's
   writes) over the median of the other ticks. Comparing whole runs' wall times instead is
   useless here: they vary by up to 50% from run to run on this machine.
2. Recovery: Example 2 with a process killed (SIGKILL) mid-run, agents and the coordinator in
   turn; `restarts[0].recovery_seconds` of `summary.json` (from the fault's detection by the
   launcher to the first tick completed after it), median and worst. Over zenoh too.
3. Size: bytes of each process's checkpoint file (the files of a run stopped mid-way with
   `--restarts 0`, which keeps them until the launcher removes them: read while it runs).
"""

import argparse
import csv
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
COORDINATOR = os.path.join(ROOT, "target", "release", "coordinator")
SCENARIOS = {
    "example1": os.path.join(ROOT, "scenarios", "paper-example1"),
    "example2": os.path.join(ROOT, "scenarios", "paper-example2"),
}


def launch(scenario, out, run, extra):
    return subprocess.Popen(
        [COORDINATOR, "launch", "--scenario", scenario, "--out", out, "--run", run,
         "--quiet", "--force"] + extra,
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def summary(out):
    with open(os.path.join(out, "summary.json")) as f:
        return json.load(f)


def rows(out, agent=1):
    try:
        with open(os.path.join(out, f"agent-{agent}.csv"), "rb") as f:
            return f.read().count(b"\n")
    except FileNotFoundError:
        return 0


def pids(pattern):
    found = subprocess.run(["pgrep", "-f", pattern], capture_output=True, text=True)
    return [int(p) for p in found.stdout.split()]


def boundary_cost(out, every):
    """From a run's clock.csv: the extra wall time of its checkpoint boundaries (the latency
    of each boundary tick and the gap after it, over the median of the other ticks) and
    the run's wall time."""
    with open(os.path.join(out, "clock.csv")) as f:
        rows = list(csv.DictReader(f))
    due = lambda k: (k + 1) % every == 0
    lat = [(int(r["k"]), float(r["done_s"]) - float(r["release_s"])) for r in rows]
    gaps = [(int(rows[i]["k"]), float(rows[i + 1]["release_s"]) - float(rows[i]["done_s"]))
            for i in range(len(rows) - 1)]
    base_lat = statistics.median([l for k, l in lat if not due(k)])
    base_gap = statistics.median([g for k, g in gaps if not due(k)])
    extra = (sum(l - base_lat for k, l in lat if due(k))
             + sum(g - base_gap for k, g in gaps if due(k)))
    count = sum(1 for k, _ in lat if due(k))
    return extra, count, float(rows[-1]["done_s"])


def overhead(reps, tmp):
    spacings = [100, 500, 1000]
    print("## overhead: the checkpoint boundaries' extra wall time, from clock.csv "
          "(median over %d runs)" % reps)
    for name, scenario in SCENARIOS.items():
        for every in spacings:
            per_boundary, share = [], []
            for r in range(reps):
                out = os.path.join(tmp, f"ovh-{name}-{every}-{r}")
                p = launch(scenario, out, f"ovh{os.getpid()}", [
                    "--restarts", "0", "--checkpoint-every", str(every)])
                _, err = p.communicate()
                if p.returncode != 0:
                    sys.exit(f"{name} every {every} failed: {err}")
                extra, count, wall = boundary_cost(out, every)
                per_boundary.append(extra / max(count, 1))
                share.append(extra / (wall - extra))
            print(f"{name} every {every:>4}: {count} boundaries, "
                  f"{1e3 * statistics.median(per_boundary):.2f} ms each, "
                  f"{100 * statistics.median(share):.1f}% of the run "
                  f"(all {[round(100 * x, 1) for x in share]})")


def recovery(kills, tmp, zenoh):
    label = "zenoh" if zenoh else "iceoryx2"
    scenario = SCENARIOS["example1" if zenoh else "example2"]
    seconds = []
    for i in range(kills):
        out = os.path.join(tmp, f"rec-{label}-{i}")
        run = f"rec{os.getpid()}x{i}"
        extra = ["--restarts", "1", "--checkpoint-every", "100"]
        if zenoh:
            extra += ["--transport", "zenoh"]
        p = launch(scenario, out, run, extra)
        target = 300 + 37 * i
        while rows(out) < target and p.poll() is None:
            time.sleep(0.002)
        victim = (pids(f"coordinator run .*--run {run} ") if i % 3 == 0
                  else pids(f"agent .*--run {run} .*--id {1 + i % 6}"))
        if victim:
            os.kill(victim[0], signal.SIGKILL)
        _, err = p.communicate()
        if p.returncode != 0:
            sys.exit(f"recovery run {i} failed: {err}")
        r = summary(out)["restarts"]
        seconds.append(r[0]["recovery_seconds"])
        print(f"{label} kill {i}: {r[0]['process']} at tick {r[0]['tick']}, "
              f"{r[0]['rolled_back_ticks']} ticks rolled back, recovery {r[0]['recovery_seconds']:.3f} s")
    print(f"## recovery over {label}: median {statistics.median(seconds):.3f} s, "
          f"worst {max(seconds):.3f} s, of {len(seconds)}")


def sizes(tmp):
    print("## checkpoint size per process (bytes)")
    for name, scenario in SCENARIOS.items():
        out = os.path.join(tmp, f"size-{name}")
        run = f"size{os.getpid()}"
        p = launch(scenario, out, run, ["--restarts", "0", "--checkpoint-every", "100"])
        ckpt = os.path.join(out, "checkpoints")
        seen = {}
        while p.poll() is None:
            try:
                for f in os.listdir(ckpt):
                    if f.endswith(".ckpt") or f.endswith(".ticks"):
                        proc = f.split(".")[0] + (".ticks" if f.endswith(".ticks") else "")
                        seen[proc] = max(seen.get(proc, 0), os.path.getsize(os.path.join(ckpt, f)))
            except FileNotFoundError:
                pass
            time.sleep(0.005)
        print(f"{name}: " + ", ".join(f"{k} {v}" for k, v in sorted(seen.items())))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--kills", type=int, default=9)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="dptco-bench-ckpt-") as tmp:
        overhead(args.reps, tmp)
        recovery(args.kills, tmp, zenoh=False)
        recovery(max(3, args.kills // 3), tmp, zenoh=True)
        sizes(tmp)


if __name__ == "__main__":
    main()
