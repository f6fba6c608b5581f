#!/usr/bin/env python3
"""The tables of scripts/bench-pace.sh from its output directories (summary.json, clock.csv)."""
import csv
import json
import math
import os
import statistics
import sys

out = sys.argv[1]


def load(name):
    d = os.path.join(out, name)
    if not os.path.exists(os.path.join(d, "summary.json")):
        return None, None
    s = json.load(open(os.path.join(d, "summary.json")))
    rows = list(csv.DictReader(open(os.path.join(d, "clock.csv"))))
    return s, rows


def latency(r):
    return float(r["done_s"]) - float(r["release_s"])


def wake_delays(rows):
    """release - due over the ticks before which the clock slept (the previous one ended early)."""
    out, prev = [], 0.0
    for r in rows:
        due = float(r["due_s"])
        if due > prev:
            out.append(float(r["release_s"]) - due)
        prev = float(r["done_s"])
    return sorted(out)


print("| transport | T [s] | scheme | ticks | wake delay median / p90 [ms] | median tick latency L [ms] | p90 [ms] | predicted eps = k L / (h T) | eps_kept | first late tick (t) | max lateness [ms] |")
print("|---|---|---|---|---|---|---|---|---|---|---|")
for tr in ["iceoryx2", "zenoh"]:
    for T in [1, 10]:
        for scheme in ["rk4", "heun"]:
            s, rows = load(f"ex1-{tr}-T{T}-{scheme}")
            if s is None:
                continue
            lat = sorted(latency(r) for r in rows)
            L = statistics.median(lat)
            p90 = lat[int(0.9 * (len(lat) - 1))]
            spec = s["scenario_spec"]
            k = spec["gains"]["alpha"]["k"]
            h = spec["schedule"]["max_step"]
            pred = k * L / (h * s["T"])
            p = s["pace"]
            first = "none" if p["first_late_tick"] is None else f'{p["first_late_tick"]} ({p["first_late_t"]:.6g})'
            w = wake_delays(rows)
            wake = f"{1e3*statistics.median(w):.3f} / {1e3*w[int(0.9*(len(w)-1))]:.3f}" if w else "-"
            print(f'| {tr} | {T} | {scheme} | {s["ticks"]} | {wake} | {1e3*L:.3f} | {1e3*p90:.3f} | {pred:.2e} | {p["eps_kept"]:.2e} | {first} | {1e3*p["max_lateness_s"]:.1f} |')

print()
print("| example | T - t in | ticks | median tick latency [ms] | p90 [ms] |")
print("|---|---|---|---|---|")
for ex in [1, 2]:
    s, rows = load(f"ex{ex}-asfast")
    if s is None:
        continue
    T, t0 = s["T"], s["t0"]
    bins = {}
    for r in rows:
        rest = t0 + T - float(r["t"])
        if rest <= 0:
            continue
        d = math.floor(math.log10(rest / T) + 1e-12)
        bins.setdefault(d, []).append(latency(r))
    for d in sorted(bins, reverse=True):
        v = sorted(bins[d])
        print(f"| {ex} | [1e{d}, 1e{d+1}) T | {len(v)} | {1e3*statistics.median(v):.3f} | {1e3*v[int(0.9*(len(v)-1))]:.3f} |")

print()
print("| N | ticks | stages | median tick latency [ms] | per round [us] | per round per agent [us] |")
print("|---|---|---|---|---|---|")
for n in [6, 24, 96]:
    s, rows = load(f"n{n}")
    if s is None:
        continue
    L = statistics.median(latency(r) for r in rows)
    st = s["rounds"] // max(s["ticks"], 1)
    print(f'| {n} | {s["ticks"]} | {st} | {1e3*L:.3f} | {1e6*L/st:.1f} | {1e6*L/st/n:.2f} |')
