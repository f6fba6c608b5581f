//! The README's main job: `scripts/ring6.sh` with no scenario arguments runs Example 1 on the
//! ring of six as 7 processes, meets Example 1's accuracy thresholds and writes the report;
//! run a second time into the same directory, it replaces the first run's results and says so.

use dptco_tests::*;
use std::path::Path;
use std::process::{Command, Output};

/// `scripts/ring6.sh --out OUT --run RUN`; panics unless it succeeds.
fn ring6(out: &Path, run: &str) -> Output {
    let o = Command::new(root().join("scripts/ring6.sh"))
        .args(["--out", out.to_str().unwrap(), "--run", run])
        .env("DPTCO_NO_BUILD", "1")
        .output()
        .expect("run scripts/ring6.sh");
    assert!(
        o.status.success(),
        "ring6.sh failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

#[test]
fn ring6_script_runs_example1_and_meets_the_thresholds() {
    let out = scratch("ring6-script");
    let first = ring6(&out, &run_id("script"));
    assert!(
        !String::from_utf8_lossy(&first.stderr).contains("replaced"),
        "nothing to replace in a fresh directory"
    );
    // The main job runs twice in a row into one directory and says what it replaced.
    let o = ring6(&out, &run_id("scriptagain"));
    let stderr = String::from_utf8_lossy(&o.stderr);
    let replaced = format!(
        "replaced the results of an earlier run of paper-example1 in {}: summary.json, agent-1.csv,",
        out.display()
    );
    assert!(
        stderr.contains(&replaced) && stderr.contains("agent-6.csv, clock.csv, report/"),
        "the second run must say what it replaced: {stderr}"
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("final output") && stdout.contains("target") && stdout.contains("error"),
        "no table: {stdout}"
    );
    assert!(
        stdout.contains(out.to_str().unwrap()),
        "does not say where the outputs are"
    );
    let s = summary(&out);
    assert_eq!(s["mode"], "processes");
    assert_eq!(s["scenario"], "paper-example1");
    assert_eq!(s["agents"], 6);
    let t_end = s["t_end"].as_f64().unwrap();
    assert!(
        t_end >= 1.0 - 1e-3,
        "default t_end {t_end} must be at least T (1 - 1e-3)"
    );
    // Example 1 thresholds: 3e-5 at T(1 - 1e-3), 3e-7 at T(1 - 1e-4) (the default end).
    let err = s["max_output_error"].as_f64().unwrap();
    let limit = if t_end >= 1.0 - 1e-4 { 3e-7 } else { 3e-5 };
    assert!(err <= limit, "max_output_error {err} above {limit}");
    for a in s["per_agent"].as_array().unwrap() {
        let u = a["max_abs_u"].as_f64().unwrap();
        assert!(u.is_finite() && u < 5e3, "agent {}: max |u| = {u}", a["id"]);
    }
    for id in 1..=6 {
        assert!(out.join(format!("agent-{id}.csv")).exists());
    }
    // The script ends with `coordinator report`: figures and report.md in out/report/.
    let report = out.join("report");
    assert!(
        stdout.contains(report.join("report.md").to_str().unwrap()),
        "does not say where the report is: {stdout}"
    );
    for stem in [
        "fig2-positions",
        "fig3-generator-residual",
        "fig4-tracking-errors",
        "generator-error",
    ] {
        for ext in ["png", "svg"] {
            let f = report.join(format!("{stem}.{ext}"));
            assert!(f.exists(), "{} not written", f.display());
            assert!(stdout.contains(stem), "does not say where {stem} is");
        }
    }
    std::fs::remove_dir_all(&out).expect("remove the scratch directory");
}
