//! The data scenarios against an oracle nobody on this project wrote: scikit-learn fits the
//! pooled problem (`scripts/sklearn_oracle.py`, run here as a subprocess on the committed
//! shards), and the prescribed-time run, in-process and as processes, must reach its
//! coefficients at the scenario's default `t_end`: within 1e-8 (relative) for least squares,
//! 1e-6 for logistic regression. The two runs must be bit-identical, and the project's own
//! centralised solver (`z*` in `summary.json`) must agree with scikit-learn to 1e-12.
//!
//! The interpreter is `$DPTCO_PYTHON` when set (`scripts/test.sh` sets it to the virtual
//! environment it keeps under `target/` with the pinned packages), else `python3`. Without
//! Python or scikit-learn the test fails and says how to get them.

use dptco_tests::*;
use std::path::Path;
use std::process::Command;

/// The environment variable naming the Python interpreter of the oracle.
const PYTHON_ENV: &str = "DPTCO_PYTHON";

const INSTALL: &str = "run the suite with scripts/test.sh, which installs the pinned packages of \
                       scripts/requirements.txt into a virtual environment under target/ and \
                       passes its interpreter as DPTCO_PYTHON";

/// The interpreter that runs the oracle, and where it came from.
fn python() -> (String, &'static str) {
    match std::env::var(PYTHON_ENV) {
        Ok(p) if !p.is_empty() => (p, "$DPTCO_PYTHON"),
        _ => (
            "python3".to_string(),
            "python3 on the PATH ($DPTCO_PYTHON is not set)",
        ),
    }
}

/// scikit-learn's coefficients for a scenario.
fn oracle(scenario: &Path) -> (Vec<f64>, serde_json::Value) {
    let script = root().join("scripts/sklearn_oracle.py");
    let (python, origin) = python();
    let out = Command::new(&python)
        .arg(&script)
        .arg(scenario)
        .output()
        .unwrap_or_else(|e| {
            panic!("cannot run {python} ({origin}): {e}; the scikit-learn oracle needs Python 3.11 or newer with scikit-learn: {INSTALL}")
        });
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "{} failed under {python} ({origin}): {stderr}\nthe oracle needs scikit-learn and numpy: {INSTALL}",
        script.display()
    );
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).expect("oracle JSON");
    let coef = json["coef"]
        .as_array()
        .expect("coef")
        .iter()
        .map(|c| c.as_f64().unwrap())
        .collect();
    (coef, json)
}

fn relative(x: &[f64], reference: &[f64]) -> f64 {
    let d: f64 = x
        .iter()
        .zip(reference)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    d / reference.iter().map(|b| b * b).sum::<f64>().sqrt()
}

fn floats(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn check(name: &str, family: &str, dimension: usize, bound: f64) {
    let dir = scenario(name);
    let (coef, json) = oracle(&dir);
    assert_eq!(json["family"], family);
    assert_eq!(coef.len(), dimension);
    let sim = scratch(&format!("oracle-{name}-sim"));
    let procs = scratch(&format!("oracle-{name}-procs"));
    simulate(&dir, &sim, &[]);
    let out = launch(&dir, &procs, &run_id("oracle"), &[]);
    assert!(
        out.status.success(),
        "launch failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_bit_identical(&sim, &procs);
    let z_star = floats(&summary(&sim)["z_star"]);
    let solver = relative(&z_star, &coef);
    println!(
        "{name}: {} with scikit-learn {}: the centralised solver within {solver:.2e}",
        json["estimator"], json["scikit_learn"]
    );
    assert!(
        solver <= 1e-12,
        "{name}: the centralised solver is {solver:e} from scikit-learn"
    );
    for (mode, out) in [("in-process", &sim), ("processes", &procs)] {
        let s = summary(out);
        assert_eq!(s["mode"], mode);
        let mut worst: f64 = 0.0;
        for a in s["per_agent"].as_array().unwrap() {
            let varpi = floats(&a["varpi_final"]);
            assert_eq!(varpi.len(), dimension);
            worst = worst.max(relative(&varpi, &coef));
        }
        println!(
            "{name} ({mode}): every agent within {worst:.2e} of scikit-learn, {} ticks, {} rounds, {:.2} s",
            s["ticks"], s["rounds"], s["wall_seconds"].as_f64().unwrap()
        );
        assert!(
            worst <= bound,
            "{name} ({mode}): an agent is {worst:e} from scikit-learn (bound {bound:e})"
        );
    }
}

#[test]
fn diabetes_least_squares_reaches_scikit_learns_ridge() {
    check("diabetes-ring6", "least-squares", 11, 1e-8);
}

#[test]
fn breast_cancer_logistic_regression_reaches_scikit_learns_fit() {
    check("breast-cancer-ring6", "logistic", 31, 1e-6);
}
