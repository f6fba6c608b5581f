//! Error-controlled ticks (`spacing = "adaptive"`).
//!
//! * Whole-path accuracy: on both paper examples and a scaffolded quadratic, for `rtol` in
//!   {1e-6, 1e-9}, the run's `y` and `varpi` at every row deviate from a reference run by at
//!   most 10 times the requested tolerance (`atol + rtol |reference|`). The reference runs the
//!   same agents on the adaptive run's own grid with every accepted step cut into 8 equal steps
//!   in `s` (Dormand-Prince 5(4), fixed steps), so that every row of the run has a row of the
//!   reference at exactly the same `t` and no interpolation enters the comparison.
//! * Over iceoryx2, an adaptive run with forced rejections (a tight tolerance and a large first
//!   step) writes trajectories identical to the last bit to `coordinator simulate`'s, and both
//!   summaries count the same accepted and rejected steps.
//! * The error norm on the wire is one scalar per agent and attempt, the engine's own.
//!
//! Bad tolerances and schemes: `bad_input/runtime.rs`. The benchmark of BENCHMARKS.md
//! (rounds of adaptive and fixed schedules at the same whole-path accuracy) is
//! `adaptive-rounds` of the bench package (`scripts/bench-adaptive.sh`).

use dptco_formats::scenario::Overrides;
use dptco_protocol::simulate;
use dptco_tests::inproc::{adaptive_ticks, path_accuracy};
use dptco_tests::*;
use std::path::{Path, PathBuf};

/// Scaffold a quadratic scenario on the ring of six.
fn scaffolded_quadratic(name: &str) -> PathBuf {
    let out = scratch(name).join("scenario");
    let o = coordinator(&[
        "scaffold",
        "--topology",
        topology("ring6").to_str().unwrap(),
        "--seed",
        "7",
        "--dimension",
        "3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

fn check_accuracy(dir: &Path, label: &str, scheme: &str, eps: Option<f64>) {
    for rtol in [1e-6, 1e-9] {
        let (scn, privates) = load_all(dir, &adaptive_ticks(scheme, rtol, eps));
        let (acc, run) = path_accuracy(&scn, &privates, rtol, rtol);
        println!(
            "{label} {scheme} rtol {rtol:e}: {} rows, {} rounds ({} accepted, {} rejected), \
             largest deviation {:.3e} ({:.2} x tolerance)",
            acc.rows,
            run.rounds,
            run.accepted_steps,
            run.rejected_steps,
            acc.absolute,
            acc.weighted
        );
        assert!(acc.rows > 20, "{label}: too few rows");
        assert_eq!(run.accepted_steps as usize + 1, acc.rows);
        assert!(
            acc.weighted <= 10.0,
            "{label} {scheme} rtol {rtol:e}: the path deviates by {:.2} x the tolerance",
            acc.weighted
        );
    }
}

#[test]
fn paper_example1_stays_within_the_tolerance_along_the_whole_path() {
    check_accuracy(&scenario("paper-example1"), "paper-example1", "dp54", None);
}

#[test]
fn paper_example2_stays_within_the_tolerance_along_the_whole_path() {
    check_accuracy(
        &scenario("paper-example2"),
        "paper-example2",
        "dp54",
        Some(1e-2),
    );
}

#[test]
fn a_scaffolded_quadratic_stays_within_the_tolerance_with_either_pair() {
    let dir = scaffolded_quadratic("adaptive-scaffold");
    check_accuracy(&dir, "scaffolded quadratic", "dp54", None);
    check_accuracy(&dir, "scaffolded quadratic", "bs32", None);
}

/// A tight tolerance and a large first step: the first attempts are rejected.
fn forced_rejections(name: &str, label: &str) -> PathBuf {
    let dir = scenario_copy(name, label);
    edit(
        &dir.join("scenario.toml"),
        "spacing = \"uniform-s\"",
        "spacing = \"adaptive\"\nrtol = 1e-9\nfirst_step = 0.1",
    );
    edit(
        &dir.join("scenario.toml"),
        "scheme = \"rk4\"",
        "scheme = \"dp54\"",
    );
    dir
}

/// `extra` for both runs, `transport` for the launch only.
fn simulate_equals_launch(name: &str, label: &str, extra: &[&str], transport: &[&str]) {
    let dir = forced_rejections(name, label);
    let sim = scratch(&format!("{label}-sim"));
    let procs = scratch(&format!("{label}-procs"));
    simulate(&dir, &sim, extra);
    let flags: Vec<&str> = extra.iter().chain(transport).copied().collect();
    let o = launch(&dir, &procs, &run_id(label), &flags);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_bit_identical(&sim, &procs);
    let (a, b) = (summary(&sim), summary(&procs));
    let rejected = a["rejected_steps"].as_u64().unwrap();
    let accepted = a["accepted_steps"].as_u64().unwrap();
    assert!(rejected >= 1, "no step was rejected: {a}");
    assert_eq!(b["rejected_steps"], a["rejected_steps"]);
    assert_eq!(b["accepted_steps"], a["accepted_steps"]);
    // Every attempt is a tick of every stage; one row per accepted step.
    assert_eq!(a["ticks"].as_u64().unwrap(), accepted + rejected);
    assert_eq!(a["rounds"].as_u64().unwrap(), 7 * (accepted + rejected));
    let (_, rows) = csv(&sim, a["per_agent"][0]["id"].as_u64().unwrap() as u32);
    assert_eq!(rows.len() as u64, accepted + 1);
    // The rows' times increase strictly and the last is t_end.
    assert!(rows.windows(2).all(|w| w[1][0] > w[0][0]));
    assert_eq!(rows.last().unwrap()[0], a["t_end"].as_f64().unwrap());
}

#[test]
fn an_adaptive_quadratic_over_iceoryx2_is_bit_identical_with_rejections() {
    simulate_equals_launch("quadratic-ring6", "adaptive-eq-quad", &[], &[]);
}

#[test]
fn an_adaptive_paper_example1_over_iceoryx2_is_bit_identical_with_rejections() {
    simulate_equals_launch("paper-example1", "adaptive-eq-ex1", &["--eps", "1e-3"], &[]);
}

#[test]
fn an_adaptive_paper_example1_over_zenoh_is_bit_identical_with_rejections() {
    simulate_equals_launch(
        "paper-example1",
        "adaptive-eq-ex1-zenoh",
        &["--eps", "1e-2"],
        &["--transport", "zenoh"],
    );
}

/// What the error norm on the wire is: the recorder (a read-only observer of every service)
/// sees one `error_norm` per agent and attempt, on the last stage's report only (0 on every
/// other report), and each is exactly the agent's local error estimate that the in-process
/// simulator's engine computes for that attempt: one scalar of the change of the agent's own
/// generator state over the step, nothing else.
#[test]
fn the_error_norm_on_the_wire_is_one_scalar_per_agent_and_attempt() {
    use dptco_formats::recording::{Recording, FILE_NAME};
    use dptco_wire::message::{DoneKind, WireMessage};
    let dir = forced_rejections("quadratic-ring6", "adaptive-wire");
    let out = scratch("adaptive-wire-out");
    let o = launch(&dir, &out, &run_id("adaptive-wire"), &["--record"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rec = Recording::read(&out.join(FILE_NAME)).expect("recording");
    let (scn, privates) = load_all(&dir, &Overrides::default());
    let stages = scn.spec.schedule.scheme.stages() as u32;
    let mut expected: Vec<Vec<u64>> = Vec::new();
    simulate::run_observed(
        &scn,
        &privates,
        None,
        |_, _| {},
        |engines| expected.push(engines.iter().map(|e| e.error_norm().to_bits()).collect()),
    )
    .unwrap();
    let mut seen = vec![vec![None; scn.topology.n()]; expected.len()];
    let mut rejected = 0;
    for r in &rec.records {
        if let WireMessage::Done(d) = r {
            if d.kind() != Some(DoneKind::Round) {
                continue;
            }
            if d.stage + 1 < stages {
                assert_eq!(d.error_norm.to_bits(), 0.0f64.to_bits(), "{r:?}");
                continue;
            }
            assert!(d.error_norm.is_finite() && d.error_norm >= 0.0, "{r:?}");
            let error_norm = &d.error_norm;
            let slot = &mut seen[d.k as usize][d.agent as usize];
            assert!(slot.is_none(), "two norms for one attempt: {r:?}");
            *slot = Some(error_norm.to_bits());
        }
    }
    for (k, (row, want)) in seen.iter().zip(&expected).enumerate() {
        let got: Vec<u64> = row.iter().map(|v| v.expect("a norm per agent")).collect();
        assert_eq!(&got, want, "attempt {k}");
        if got.iter().any(|&b| f64::from_bits(b) > 1.0) {
            rejected += 1;
        }
    }
    assert_eq!(rejected, summary(&out)["rejected_steps"].as_u64().unwrap());
    assert!(rejected >= 1);
}
