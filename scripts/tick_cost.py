#!/usr/bin/env python3
"""The wall time of a tick against how close to T it is, from run output directories.

Usage: scripts/tick_cost.py DIR [DIR ...]

Each DIR is the output of `coordinator launch` or `coordinator simulate` (summary.json and
clock.csv). A tick's wall time is done_s - release_s of clock.csv; ticks are grouped by decade
of (T + t0 - t) / T, t the tick's start. Prints one Markdown table per directory: ticks,
median, p90 and mean wall time per tick, and the decade's share of the run's tick time.
Standard library only.
"""
import csv
import json
import math
import os
import statistics
import sys


def table(out):
    summary = json.load(open(os.path.join(out, "summary.json")))
    rows = list(csv.DictReader(open(os.path.join(out, "clock.csv"))))
    big_t, t0 = summary["T"], summary["t0"]
    decades = {}
    for r in rows:
        rest = (t0 + big_t - float(r["t"])) / big_t
        if rest <= 0:
            key = None  # the hold phase past T
        else:
            key = math.floor(math.log10(rest) + 1e-12)
        decades.setdefault(key, []).append(float(r["done_s"]) - float(r["release_s"]))
    total = sum(sum(v) for v in decades.values())
    print(f"{out}: {summary['scenario']}, {summary['mode']}, {len(rows)} ticks, "
          f"t_end = {summary['t_end']:.10g}, tick time {total:.3f} s")
    print()
    print("| (T - t)/T in | ticks | median [ms] | p90 [ms] | mean [ms] | share of tick time |")
    print("|---|---|---|---|---|---|")
    order = sorted((k for k in decades if k is not None), reverse=True)
    if None in decades:
        order.append(None)
    for key in order:
        v = sorted(decades[key])
        span = "past T (hold)" if key is None else f"[1e{key}, 1e{key + 1})"
        p90 = v[int(0.9 * (len(v) - 1))]
        print(f"| {span} | {len(v)} | {1e3 * statistics.median(v):.3f} | {1e3 * p90:.3f} "
              f"| {1e3 * statistics.fmean(v):.3f} | {100 * sum(v) / total:.1f}% |")
    print()


def main():
    if len(sys.argv) < 2:
        print(__doc__.strip(), file=sys.stderr)
        return 2
    for out in sys.argv[1:]:
        table(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
