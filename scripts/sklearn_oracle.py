#!/usr/bin/env python3
"""Fit a data scenario's pooled problem with scikit-learn and print the coefficients as JSON.

    python3 scripts/sklearn_oracle.py scenarios/<name>

Reads the public scenario file (its `[features]` standardisation and `dimension`), every private
file of the scenario and the CSV file each names, pools the samples and fits the same problem
the agents solve together:

- least-squares: `sum_i 1/2 ||X_i z - y_i||^2 + lambda_i/2 ||z||^2` is `Ridge(alpha=sum_i
  lambda_i, fit_intercept=False)` on the features with the intercept column appended;
- logistic: `sum_i sum_k log(1 + exp(-l_k x_k' z)) + lambda_i/2 ||z||^2` is
  `LogisticRegression(C=1/sum_i lambda_i, fit_intercept=False)` with an L2 penalty and a Newton
  solver, so that the intercept is penalised like the other coefficients.

Every agent must use the same family, label column and intercept setting. The requirements are
pinned in scripts/requirements.txt; `scripts/pyenv.sh` installs them into target/pyenv and prints its
interpreter (scripts/test.sh runs it and passes the interpreter to the tests as DPTCO_PYTHON).
"""

import csv
import json
import sys
import tomllib
from pathlib import Path

import numpy as np
import sklearn
from sklearn.linear_model import LogisticRegression, Ridge


def read_shard(path, label):
    with open(path, newline="") as f:
        rows = [r for r in csv.reader(f) if any(c.strip() for c in r)]
    header = [c.strip() for c in rows[0]]
    values = np.array([[float(c) for c in r] for r in rows[1:]], dtype=float)
    j = header.index(label)
    features = [c for c in header if c != label]
    return features, np.delete(values, j, axis=1), values[:, j]


def pooled(scenario_dir):
    scenario_dir = Path(scenario_dir)
    public = tomllib.loads((scenario_dir / "scenario.toml").read_text())
    private_dir = scenario_dir / public.get("private_dir", "private")
    scaling = public.get("features")
    specs = []
    for path in sorted(private_dir.glob("agent-*.toml")):
        spec = tomllib.loads(path.read_text())
        specs.append((path, spec["objective"]))
    families = {o["family"] for _, o in specs}
    labels = {o["label"] for _, o in specs}
    intercepts = {bool(o.get("intercept", False)) for _, o in specs}
    if len(families) != 1 or len(labels) != 1 or len(intercepts) != 1:
        sys.exit("the agents must share one family, label column and intercept setting")
    family, label, intercept = families.pop(), labels.pop(), intercepts.pop()
    xs, ys = [], []
    for path, objective in specs:
        names, x, y = read_shard(path.parent / objective["data"], label)
        if scaling is not None:
            if names != scaling["names"]:
                sys.exit(f"{path}: the feature columns differ from [features] names")
            x = (x - np.array(scaling["mean"])) / np.array(scaling["scale"])
        if intercept:
            x = np.hstack([x, np.ones((x.shape[0], 1))])
        xs.append(x)
        ys.append(y)
    total_lambda = sum(float(o["lambda"]) for _, o in specs)
    return family, np.vstack(xs), np.concatenate(ys), total_lambda, public["dimension"]


def fit(scenario_dir):
    family, x, y, total_lambda, dimension = pooled(scenario_dir)
    if x.shape[1] != dimension:
        sys.exit(f"{x.shape[1]} columns but dimension {dimension}")
    if family == "least-squares":
        model = Ridge(alpha=total_lambda, fit_intercept=False, solver="cholesky")
        model.fit(x, y)
        coef = model.coef_
        estimator = f"Ridge(alpha={total_lambda!r}, fit_intercept=False, solver='cholesky')"
        quality = {"residual_norm": float(np.linalg.norm(x @ coef - y))}
    elif family == "logistic":
        labels = np.where(y == 1.0, 1, 0)
        model = LogisticRegression(
            C=1.0 / total_lambda,
            fit_intercept=False,
            solver="newton-cholesky",
            tol=1e-12,
            max_iter=1000,
        )
        model.fit(x, labels)
        coef = model.coef_[0]
        estimator = (
            f"LogisticRegression(penalty='l2', C=1/{total_lambda!r}, fit_intercept=False, "
            "solver='newton-cholesky', tol=1e-12, max_iter=1000)"
        )
        quality = {"accuracy": float(np.mean((x @ coef > 0) == (labels == 1)))}
    else:
        sys.exit(f"family {family} is not a data family")
    return {
        "family": family,
        "samples": int(x.shape[0]),
        "dimension": int(x.shape[1]),
        "total_lambda": total_lambda,
        "estimator": estimator,
        "scikit_learn": sklearn.__version__,
        "numpy": np.__version__,
        "coef": [float(c) for c in coef],
        **quality,
    }


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: sklearn_oracle.py SCENARIO_DIR")
    print(json.dumps(fit(sys.argv[1]), indent=2))
