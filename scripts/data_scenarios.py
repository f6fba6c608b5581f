#!/usr/bin/env python3
"""Regenerate the data scenarios from the data sets that scikit-learn bundles.

    python=$(bash scripts/pyenv.sh)   # target/pyenv, with the pinned scripts/requirements.txt
    "$python" scripts/data_scenarios.py          # writes scenarios/{breast-cancer,diabetes}-ring6/

For each data set it writes, under scenarios/<name>/:

- private/agent-<id>.csv: agent <id>'s shard of the raw samples (the features as scikit-learn
  ships them and the label or target column `target`). The samples are sorted by one feature
  (stable sort, ties in the data set's order) and cut into six consecutive blocks of nearly
  equal size, so that every agent sees another part of the feature space and every local
  optimum differs from the global one;
- private/agent-<id>.toml: the agent's objective (family, data file, label column,
  intercept, lambda) and its initial generator state (zero);
- scenario.toml: the public file, with the pooled statistics that standardise the features
  (`[features]`: each feature is centred by its pooled mean and divided by its pooled standard
  deviation times sqrt(n), the scaling of scikit-learn's own copy of the diabetes data, so
  that every pooled column has unit norm) and gains chosen from the scenario's own lambda_2,
  rho and varrho (see `gains`);
- scikit-learn.json: scikit-learn's fit of the pooled problem (scripts/sklearn_oracle.py),
  which `coordinator report` prints next to the run's coefficients.
"""

import json
import math
from pathlib import Path

import numpy as np
import sklearn
from sklearn.datasets import load_breast_cancer, load_diabetes

import sklearn_oracle

ROOT = Path(__file__).resolve().parent.parent
AGENTS = 6
# The ring of six, 1-2-3-4-5-6-1 with unit weights (topologies/ring6.toml).
RING = [(i, (i + 1) % AGENTS) for i in range(AGENTS)]
RK4_BOUND = 2.785
EPS = 1e-3
# Relative accuracy the generator's slowest mode is given time to reach.
TARGET = 1e-12


def laplacian():
    lap = np.zeros((AGENTS, AGENTS))
    for a, b in RING:
        lap[a, b] -= 1.0
        lap[b, a] -= 1.0
        lap[a, a] += 1.0
        lap[b, b] += 1.0
    return lap


def round_down(x, digits=2):
    scale = 10.0 ** (math.floor(math.log10(x)) - digits + 1)
    return math.floor(x / scale) * scale


def constants(shards, family, lam):
    """rho_i and varrho_i of each agent, as the engine computes them."""
    rho, varrho = [], []
    for x, _ in shards:
        eig = np.linalg.eigvalsh(x.T @ x)
        if family == "least-squares":
            rho.append(lam + max(eig.min(), 0.0))
            varrho.append(lam + eig.max())
        else:
            rho.append(lam)
            varrho.append(lam + eig.max() / 4.0)
    return rho, varrho


def gains(rho, varrho):
    """The generator's gain alpha = k mu and max_step from the scenario's own constants.

    In the natural clock s the generator's linearisation has two kinds of slow modes: the
    consensus mode, which decays at least at the mean strong convexity rho_bar, and the
    disagreement modes, whose slowest root of z^2 + (l + h) z + l = 0 (a Laplacian eigenvalue
    l, a Hessian eigenvalue h) is about l / (l + h), at worst lambda_2 / (lambda_2 + varrho).
    The run's s_end = k ln(1/eps) must let the slower of the two decay by TARGET:
    k = ln(1/TARGET) / (rate ln(1/eps)). The RK4 step is stable when h_s (lambda_N + varrho)
    stays below RK4's bound on the real axis (the pre-flight's sufficient condition with
    Weyl's bound), so max_step is that bound with a 10% margin.
    """
    eig = np.linalg.eigvalsh(laplacian())
    lambda_2, lambda_n = eig[1], eig[-1]
    rho_bar, varrho_max = float(np.mean(rho)), float(max(varrho))
    rate = min(rho_bar, lambda_2 / (lambda_2 + varrho_max))
    s_end = math.log(1.0 / TARGET) / rate
    k = round_down(s_end / math.log(1.0 / EPS))
    max_step = round_down(0.9 * RK4_BOUND / (lambda_n + varrho_max))
    return {
        "lambda_2": float(lambda_2),
        "lambda_n": float(lambda_n),
        "rho_bar": rho_bar,
        "rho_min": float(min(rho)),
        "varrho_max": varrho_max,
        "rate": rate,
        "k": k,
        "max_step": max_step,
        "ticks": math.ceil(k * math.log(1.0 / EPS) / max_step),
    }


def fmt(x):
    return repr(float(x))


def write_csv(path, names, x, y, integer_target):
    with open(path, "w") as f:
        f.write(",".join(names + ["target"]) + "\n")
        for row, t in zip(x, y):
            cells = [fmt(v) for v in row]
            cells.append(str(int(t)) if integer_target else fmt(t))
            f.write(",".join(cells) + "\n")


def build(spec):
    x, y, names = spec["x"], spec["y"], spec["names"]
    n = x.shape[0]
    mean = x.mean(axis=0)
    scale = x.std(axis=0) * math.sqrt(n)
    sort_column = names.index(spec["sort_by"])
    order = np.argsort(x[:, sort_column], kind="stable")
    blocks = np.array_split(order, AGENTS)
    z = (x - mean) / scale
    z = np.hstack([z, np.ones((n, 1))])
    shards = [(z[b], y[b]) for b in blocks]
    rho, varrho = constants(shards, spec["family"], spec["lambda"])
    g = gains(rho, varrho)
    out = ROOT / "scenarios" / spec["name"]
    private = out / "private"
    private.mkdir(parents=True, exist_ok=True)
    for i, b in enumerate(blocks, start=1):
        write_csv(private / f"agent-{i}.csv", names, x[b], y[b], spec["integer_target"])
        (private / f"agent-{i}.toml").write_text(
            f"""# Private to agent {i}: {len(b)} samples of {spec['title']}, block {i} of {AGENTS} after
# sorting on `{spec['sort_by']}`.
id = {i}

[objective]
family = "{spec['family']}"
data = "agent-{i}.csv"
label = "target"
intercept = true
lambda = {fmt(spec['lambda'])}

[generator]
varpi0 = [{", ".join(["0.0"] * (len(names) + 1))}]
p0 = [{", ".join(["0.0"] * (len(names) + 1))}]
"""
        )
    m = len(names) + 1
    names_toml = ",\n    ".join(json.dumps(nm) for nm in names)
    (out / "scenario.toml").write_text(
        f"""name = "{spec['name']}"
description = \"\"\"{spec['description']}\"\"\"
topology = "../../topologies/ring6.toml"
agents = {AGENTS}
dimension = {m}
T = 1.0
t0 = 0.0

# Chosen by scripts/data_scenarios.py from the scenario's own constants (README.md):
# lambda_2 = {g['lambda_2']:.4g}, lambda_N = {g['lambda_n']:.4g}, mean rho = {g['rho_bar']:.4g},
# largest varrho = {g['varrho_max']:.4g}; slowest rate in s about {g['rate']:.4g}.
[gains]
alpha = {{ family = "linear", k = {fmt(g['k'])} }}

[schedule]
scheme = "rk4"
max_step = {fmt(g['max_step'])}
spacing = "uniform-s"

[end]
eps = {fmt(EPS)}
policy = "stop"

# The coordinates of z are these features, standardised as (x - mean) / scale with the
# pooled statistics below (public), then the intercept.
[features]
names = [
    {names_toml},
]
mean = [{", ".join(fmt(v) for v in mean)}]
scale = [{", ".join(fmt(v) for v in scale)}]
"""
    )
    oracle = sklearn_oracle.fit(out)
    oracle["feature_names"] = names + ["intercept"]
    (out / "scikit-learn.json").write_text(json.dumps(oracle, indent=2) + "\n")
    print(f"{spec['name']}: {n} samples, dimension {m}, shards {[len(b) for b in blocks]}, {g}")


def main():
    cancer = load_breast_cancer()
    diabetes = load_diabetes(scaled=False)
    build(
        {
            "name": "breast-cancer-ring6",
            "title": "the Wisconsin breast cancer (diagnostic) data",
            "description": "Logistic regression on the Wisconsin breast cancer (diagnostic) data, 569 samples of 30\nfeatures split over the ring of six by `mean radius`; label 1 = benign, 0 = malignant.",
            "x": cancer.data,
            "y": cancer.target.astype(float),
            "names": list(cancer.feature_names),
            "sort_by": "mean radius",
            "family": "logistic",
            "lambda": 0.1,
            "integer_target": True,
        }
    )
    build(
        {
            "name": "diabetes-ring6",
            "title": "the diabetes data",
            "description": "Ridge least squares on the diabetes data, 442 samples of 10 features split over the ring\nof six by `bmi`; the target is the disease progression one year after baseline.",
            "x": diabetes.data,
            "y": diabetes.target.astype(float),
            "names": list(diabetes.feature_names),
            "sort_by": "bmi",
            "family": "least-squares",
            "lambda": 0.1,
            "integer_target": True,
        }
    )
    print(f"scikit-learn {sklearn.__version__}")


if __name__ == "__main__":
    main()
