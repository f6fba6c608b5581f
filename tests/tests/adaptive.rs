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
//! * Bad tolerances and schemes are refused naming the file and the field.
//!
//! The benchmark of BENCHMARKS.md (rounds of adaptive and fixed schedules at the same
//! whole-path accuracy) is the ignored test `benchmark_rounds_at_equal_accuracy`.

use dptco_engine::clock::{Schedule, Tick};
use dptco_engine::engine::Row;
use dptco_engine::generator::Scheme;
use dptco_formats::scenario::{Overrides, PrivateSpec, Scenario};
use dptco_protocol::simulate;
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

fn load(dir: &Path, overrides: &Overrides) -> (Scenario, Vec<PrivateSpec>) {
    let scn = Scenario::load(dir, overrides).unwrap();
    let privates = scn.load_all_private().unwrap();
    (scn, privates)
}

fn adaptive(scheme: &str, rtol: f64, eps: Option<f64>) -> Overrides {
    Overrides {
        scheme: Some(match scheme {
            "bs32" => Scheme::Bs32,
            _ => Scheme::Dp54,
        }),
        spacing: Some(dptco_engine::clock::Spacing::Adaptive),
        rtol: Some(rtol),
        eps,
        ..Overrides::default()
    }
}

/// The run's own grid (agent 0's row times), every step cut into `parts` equal steps in `s`.
fn refined_grid(scn: &Scenario, rows: &[Row], parts: usize) -> Schedule {
    let clock = scn.clock();
    let mut ticks = Vec::new();
    for w in rows.windows(2) {
        let (ta, tb) = (w[0].t, w[1].t);
        let (sa, sb) = (clock.s_of_t(ta), clock.s_of_t(tb));
        let h = (sb - sa) / parts as f64;
        for m in 0..parts {
            let t = if m == 0 {
                ta
            } else {
                clock.t_of_s(sa + m as f64 * h)
            };
            let t_next = if m + 1 == parts {
                tb
            } else {
                clock.t_of_s(sa + (m + 1) as f64 * h)
            };
            ticks.push(Tick {
                k: ticks.len() as u64,
                t,
                t_next,
                s: sa + m as f64 * h,
                h,
                mu: clock.horizon.mu(t),
            });
        }
    }
    Schedule {
        t_end: rows.last().unwrap().t,
        ticks,
        adaptive: None,
    }
}

/// What a run's whole path is worth against its 8-times refined reference.
struct PathAccuracy {
    /// Largest `|x - x_ref| / (atol + rtol |x_ref|)` over every row, agent and component of
    /// `y` and `varpi`.
    weighted: f64,
    /// Largest `|x - x_ref|` (absolute).
    absolute: f64,
    /// Rows compared (per agent).
    rows: usize,
}

/// Run `scn` in-process and compare every row with the reference on its refined grid.
fn path_accuracy(
    scn: &Scenario,
    privates: &[PrivateSpec],
    rtol: f64,
    atol: f64,
) -> (PathAccuracy, simulate::Simulation) {
    let run = simulate::run(scn, privates, None, |_, _| {}).unwrap();
    assert!(run.failure.is_none(), "{:?}", run.failure);
    let parts = 8;
    let grid = refined_grid(scn, &run.rows[0], parts);
    let mut reference_scn = scn.clone();
    reference_scn.spec.schedule.scheme = Scheme::Dp54;
    let reference = simulate::run_on(&reference_scn, privates, &grid, |_, _| {}).unwrap();
    assert!(reference.failure.is_none(), "{:?}", reference.failure);
    let (mut weighted, mut absolute): (f64, f64) = (0.0, 0.0);
    for (mine, theirs) in run.rows.iter().zip(&reference.rows) {
        assert_eq!(theirs.len(), (mine.len() - 1) * parts + 1);
        for (j, row) in mine.iter().enumerate() {
            let r = &theirs[j * parts];
            assert_eq!(row.t.to_bits(), r.t.to_bits(), "row {j}: the grids differ");
            for (x, y) in row
                .y
                .iter()
                .chain(&row.varpi)
                .zip(r.y.iter().chain(&r.varpi))
            {
                let d = (x - y).abs();
                absolute = absolute.max(d);
                weighted = weighted.max(d / (atol + rtol * y.abs()));
            }
        }
    }
    let rows = run.rows[0].len();
    (
        PathAccuracy {
            weighted,
            absolute,
            rows,
        },
        run,
    )
}

fn check_accuracy(dir: &Path, label: &str, scheme: &str, eps: Option<f64>) {
    for rtol in [1e-6, 1e-9] {
        let (scn, privates) = load(dir, &adaptive(scheme, rtol, eps));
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
    let (scn, privates) = load(&dir, &Overrides::default());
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

#[test]
fn bad_step_tolerances_and_schemes_are_refused_naming_the_field() {
    let cases: [(&str, &str, &str, &[&str]); 7] = [
        (
            "rtol-zero",
            "rtol = 0.0",
            "dp54",
            &["schedule.rtol", "[1e-13, 1)"],
        ),
        ("rtol-negative", "rtol = -1e-6", "dp54", &["schedule.rtol"]),
        ("rtol-nan", "rtol = nan", "dp54", &["schedule.rtol"]),
        (
            "rtol-tiny",
            "rtol = 1e-14",
            "dp54",
            &["schedule.rtol", "rounding"],
        ),
        (
            "atol-zero",
            "atol = 0.0",
            "dp54",
            &["schedule.atol", "positive"],
        ),
        (
            "no-pair",
            "rtol = 1e-6",
            "rk4",
            &["schedule.scheme", "embedded error estimate", "rk4"],
        ),
        (
            "first-step",
            "first_step = inf",
            "dp54",
            &["schedule.first_step"],
        ),
    ];
    for (label, line, scheme, words) in cases {
        let dir = scenario_copy("quadratic-ring6", &format!("adaptive-bad-{label}"));
        let file = dir.join("scenario.toml");
        edit(
            &file,
            "spacing = \"uniform-s\"",
            &format!("spacing = \"adaptive\"\n{line}"),
        );
        edit(&file, "scheme = \"rk4\"", &format!("scheme = \"{scheme}\""));
        let out = scratch(&format!("adaptive-bad-{label}-out"));
        let o = coordinator(&[
            "simulate",
            "--scenario",
            dir.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(!o.status.success(), "{label} was accepted");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("scenario.toml"), "{label}: {err}");
        for w in words {
            assert!(err.contains(w), "{label}: {w:?} missing from {err}");
        }
    }
    // A tolerance without the adaptive spacing is refused too.
    let dir = scenario_copy("quadratic-ring6", "adaptive-bad-fixed-rtol");
    edit(
        &dir.join("scenario.toml"),
        "spacing = \"uniform-s\"",
        "spacing = \"uniform-s\"\nrtol = 1e-6",
    );
    let out = scratch("adaptive-bad-fixed-rtol-out");
    let o = coordinator(&[
        "simulate",
        "--scenario",
        dir.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("schedule.rtol") && err.contains("adaptive"),
        "{err}"
    );
}

/// The rounds an adaptive schedule and a fixed RK4 schedule need for the same whole-path
/// accuracy (BENCHMARKS.md): `cargo test --release -p dptco-tests --test adaptive --
/// --ignored --nocapture benchmark`. Ignored, and skipped by `scripts/test.sh --long` (it takes
/// about half an hour): a benchmark, not a test of the build.
#[test]
#[ignore = "benchmark (about half an hour): BENCHMARKS.md section 10; scripts/test.sh --long skips it"]
fn benchmark_rounds_at_equal_accuracy() {
    let quadratic = scaffolded_quadratic("adaptive-bench-scaffold");
    let cases: [(&str, PathBuf, Option<f64>); 3] = [
        ("paper-example1", scenario("paper-example1"), None),
        ("paper-example2", scenario("paper-example2"), Some(1e-2)),
        ("scaffolded quadratic", quadratic, None),
    ];
    println!("| scenario | rtol | adaptive dp54: rounds (accepted/rejected) | deviation | fixed rk4: max_step | rounds | deviation | rounds fixed / adaptive |");
    println!("|---|---|---|---|---|---|---|---|");
    for (label, dir, eps) in cases {
        for rtol in [1e-6, 1e-9] {
            let (scn, privates) = load(&dir, &adaptive("dp54", rtol, eps));
            let (acc, run) = path_accuracy(&scn, &privates, rtol, rtol);
            // The coarsest fixed RK4 step (halving from 0.1) at least as accurate.
            let mut max_step = 0.1;
            let (fixed, fixed_run) = loop {
                let o = Overrides {
                    max_step: Some(max_step),
                    eps,
                    ..Overrides::default()
                };
                let (fscn, fprivates) = load(&dir, &o);
                let (facc, frun) = path_accuracy(&fscn, &fprivates, rtol, rtol);
                if facc.absolute <= acc.absolute || max_step < 1e-4 {
                    break (facc, frun);
                }
                max_step /= 2.0;
            };
            println!(
                "| {label} | {rtol:e} | {} ({}/{}) | {:.2e} | {max_step} | {} | {:.2e} | {:.1} |",
                run.rounds,
                run.accepted_steps,
                run.rejected_steps,
                acc.absolute,
                fixed_run.rounds,
                fixed.absolute,
                fixed_run.rounds as f64 / run.rounds as f64
            );
        }
    }
}
