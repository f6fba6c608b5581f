#!/usr/bin/env python3
"""Regenerates the README's accuracy numbers from real runs of `coordinator simulate`.

    python3 scripts/readme_numbers.py [--coordinator PATH] [--out DIR] [--quick]

Runs each row of the README's accuracy table (the paper's two examples at several t_end),
Example 2 with the hold policy (as tests/tests/numerics/hold.rs does), and prints the table in the
README's markdown, then the figures the README quotes around it: Example 1's default max
varpi error, Example 2's ||u|| near T and what its hold phase keeps. The runs go to
`target/readme-numbers/` (or --out); the coordinator is `target/release/coordinator` (build it
first: `cargo build --release --workspace --bins`). `--quick` skips Example 2 to T (1 - 1e-6)
(2e5 ticks, a minute or two in one process). Standard library only.
"""

import argparse
import csv
import json
import math
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent

# (scenario, eps, the README's label of t_end, whether it is the scenario's default)
ROWS = [
    ("paper-example1", "1e-2", "`T(1-1e-2)`", False),
    ("paper-example1", "1e-3", "`T(1-1e-3)`", False),
    ("paper-example1", "1e-4", "`T(1-1e-4)`", True),
    ("paper-example2", "1e-2", "`T(1-1e-2)`", False),
    ("paper-example2", "1e-3", "`T(1-1e-3)`", True),
    ("paper-example2", "1e-4", "`T(1-1e-4)`", False),
    ("paper-example2", "1e-6", "`T(1-1e-6)`", False),
]


def sci(x, digits):
    """`x` with `digits` significant digits as the README writes it: 2.14e-3, 0, 647."""
    if x == 0:
        return "0"
    if 1 <= abs(x) < 1e5:
        return f"{x:.0f}"
    mantissa, exponent = f"{x:.{digits - 1}e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def simulate(coordinator, scenario_dir, out, extra):
    args = [str(coordinator), "simulate", "--scenario", str(scenario_dir), "--out", str(out), "--force"]
    done = subprocess.run(args + extra, capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"{' '.join(args + extra)} failed:\n{done.stderr}")
    return json.loads((out / "summary.json").read_text())


def trajectory(out, agent_id):
    """The header and the rows of `agent-<id>.csv`, as floats."""
    with open(out / f"agent-{agent_id}.csv", newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], [[float(v) for v in r] for r in rows[1:]]


def columns(header, prefix):
    return [i for i, c in enumerate(header) if c.startswith(prefix) and c[len(prefix):].isdigit()]


def norm(values):
    """The Euclidean norm, scaled: the squares of values near 1e-293 underflow."""
    return math.hypot(*values)


def largest_u_norm_near(out, agents, t):
    """max_i ||u_i|| on the row whose time is nearest `t`, and that row's time."""
    best, at = 0.0, None
    for i in agents:
        header, rows = trajectory(out, i)
        u = columns(header, "u")
        row = min(rows, key=lambda r: abs(r[0] - t))
        best, at = max(best, norm([row[c] for c in u])), row[0]
    return best, at


def hold_copy(work):
    """Example 2 with `policy = "hold"` to t = 1.5 in steps of 0.005, as tests/tests/numerics/hold.rs."""
    src = ROOT / "scenarios" / "paper-example2"
    dst = work / "paper-example2-hold"
    (dst / "private").mkdir(parents=True, exist_ok=True)
    lines = []
    for line in (src / "scenario.toml").read_text().splitlines():
        if line.startswith("topology = "):
            line = f"topology = {json.dumps(str(ROOT / 'topologies' / 'ring6.toml'))}"
        elif line.startswith("policy = "):
            line = 'policy = "hold"\nhold_until = 1.5\nhold_step = 0.005'
        lines.append(line)
    (dst / "scenario.toml").write_text("\n".join(lines) + "\n")
    for p in (src / "private").iterdir():
        (dst / "private" / p.name).write_text(p.read_text())
    return dst


def hold_numbers(coordinator, work):
    out = work / "ex2-hold"
    out.mkdir(parents=True, exist_ok=True)
    s = simulate(coordinator, hold_copy(work), out, [])
    t_end, until = s["t_end"], s["hold_until"]
    errors, theta_end, theta_last, u_hold = [], [], [], 0.0
    for a in s["per_agent"]:
        header, rows = trajectory(out, a["id"])
        y, u = columns(header, "y"), columns(header, "u")
        th = header.index("theta_hat")
        for r in rows:
            if r[0] >= t_end:
                errors.append(norm([r[c] - z for c, z in zip(y, a["target"])]))
            if r[0] > t_end:
                u_hold = max(u_hold, max(abs(r[c]) for c in u))
        end_row = next(r for r in rows if r[0] == t_end)
        theta_end.append(abs(end_row[th]))
        theta_last.append(abs(rows[-1][th]))
    return {
        "t_end": t_end,
        "until": until,
        "errors": (min(errors), max(errors)),
        "theta_end": max(theta_end),
        "theta_last": max(theta_last),
        "u_hold": u_hold,
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--coordinator", default=str(ROOT / "target" / "release" / "coordinator"))
    parser.add_argument("--out", default=str(ROOT / "target" / "readme-numbers"))
    parser.add_argument("--quick", action="store_true", help="skip Example 2 to T (1 - 1e-6)")
    args = parser.parse_args()
    coordinator = pathlib.Path(args.coordinator)
    if not coordinator.is_file():
        sys.exit(f"{coordinator}: not built; run cargo build --release --workspace --bins")
    work = pathlib.Path(args.out)

    print("| scenario | `t_end` | max output error | max `varpi` error | max \\|u\\| |")
    print("|---|---|---|---|---|")
    facts = {}
    for name, eps, label, default in ROWS:
        if args.quick and eps == "1e-6":
            continue
        out = work / f"{name}-eps{eps}"
        out.mkdir(parents=True, exist_ok=True)
        s = simulate(coordinator, ROOT / "scenarios" / name, out, ["--eps", eps])
        peak = max(a["max_abs_u"] for a in s["per_agent"])
        shown = f"{name} (default)" if default else name
        digits = 3 if name == "paper-example1" else 2
        print(
            f"| {shown} | {label} | {sci(s['max_output_error'], digits)} "
            f"| {sci(s['max_varpi_error'], 2)} | {sci(peak, 3)} |"
        )
        facts[(name, eps)] = (s, out)

    print()
    s, _ = facts[("paper-example1", "1e-4")]
    print(
        f"Example 1 (default): max output error {s['max_output_error']:.3e}, "
        f"max varpi error {s['max_varpi_error']:.3e}"
    )
    if ("paper-example2", "1e-6") in facts:
        s, out = facts[("paper-example2", "1e-6")]
        agents = [a["id"] for a in s["per_agent"]]
        big_t, t0 = s["T"], s["t0"]
        for fraction in (0.99, None):
            t = t0 + big_t * fraction if fraction else s["t_end"]
            u, at = largest_u_norm_near(out, agents, t)
            print(f"Example 2: max_i ||u_i|| = {u:.1e} at t = {at!r}")
        print(f"Example 2 to T (1 - 1e-6): {s['ticks']} ticks, {s['wall_seconds']:.1f} s in one process")
    h = hold_numbers(coordinator, work)
    print(
        f"Example 2, hold to {h['until']}: output errors {h['errors'][0]:.1e} to {h['errors'][1]:.1e} "
        f"at t_end = {h['t_end']} and after; |theta_hat| at most {h['theta_end']:.1e} at t_end, "
        f"{h['theta_last']:.1e} at {h['until']}; largest |u| after t_end {h['u_hold']:.1e}"
    )


if __name__ == "__main__":
    main()
