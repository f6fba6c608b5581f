//! The quasi-steady state of Section V's sliding variable.
//!
//! With `alpha_s = exp(mu)` the `s~` loop of Example 1 relaxes at a rate `A` that outgrows
//! anything `f64` can integrate; once `A / mu^2` passes `qss_ratio` the loop runs on the
//! quasi-steady state `s~' = 0`. The neglected term is `s~'` itself, whose size relative to
//! the loop's restoring term is `O(mu^2 / A) <= 1 / qss_ratio`. Switching at `qss_ratio =
//! 1e18` (the smallest accepted: `1e-18` is far below `f64`'s resolution) instead of the
//! default `1e20` therefore perturbs the closed loop by a relative `1e-18` from the earlier
//! switch on, on top of the local integrator's own tolerance
//! (`rtol = 1e-10`), which the full loop spends on `s~` and the quasi-steady one does not.
//! The bounds checked, at every tick after the earlier switch:
//!
//! - the outputs differ by at most `1e-3` times their tracking error (`y - r` is `e1`, whose
//!   equation sees `s~` only through `x2 = alpha_x k1 (s~ - e1)`, and `s~` is of the order of
//!   `u / alpha_s` with `alpha_s > e^40` there, negligible against `e1`);
//! - the inputs (equivalent control against `-gain alpha_s s~ - ...` with an integrated
//!   `s~`) differ by at most `1e-8` relative, a hundred times the integrator's tolerance;
//! - `x2` differs by at most `1e-10` relative.
//!
//! Before the earlier switch both runs are the same floating-point computation.

mod common;

use common::*;
use dptco_engine::engine::{AgentEngine, Row};
use dptco_protocol::simulate;
use std::path::{Path, PathBuf};

/// Example 1 with `qss_ratio` set in every private file (`None`: the default).
fn example1_with_qss_ratio(ratio: Option<&str>) -> PathBuf {
    let dir = scenario_copy("paper-example1", "qss");
    if let Some(q) = ratio {
        edit_privates(&dir, "psi = 1.0", &format!("psi = 1.0\nqss_ratio = {q}"));
    }
    dir
}

/// A run to `T (1 - eps)` with, per agent, the end time of the first tick after which the
/// loop was quasi-steady.
struct QssRun {
    switched_at: Vec<Option<f64>>,
    errors: Vec<f64>,
    outputs: Vec<Vec<f64>>,
    targets: Vec<Vec<f64>>,
    rows: Vec<Vec<Row>>,
}

fn run_recording_switch(dir: &Path, eps_end: f64) -> QssRun {
    let scenario = load(dir, &eps(eps_end));
    let privates = scenario.load_all_private().expect("private files");
    let engines = simulate::build_engines(&scenario, &privates).expect("engines");
    assert!(
        engines.iter().all(|e| !e.is_quasi_steady()),
        "no loop starts quasi-steady"
    );
    let mut switched_at = vec![None; privates.len()];
    let driven = drive(&scenario, &privates, |engines: &[&AgentEngine]| {
        for (i, e) in engines.iter().enumerate() {
            if e.is_quasi_steady() && switched_at[i].is_none() {
                switched_at[i] = Some(e.last_row().t);
            }
        }
    });
    assert!(driven.failure.is_none(), "{:?}", driven.failure);
    let summary = driven.summary(&scenario, &privates);
    QssRun {
        switched_at,
        errors: summary.per_agent.iter().map(|a| a.output_error).collect(),
        outputs: summary
            .per_agent
            .iter()
            .map(|a| a.y_final.clone())
            .collect(),
        targets: summary.per_agent.iter().map(|a| a.target.clone()).collect(),
        rows: driven.rows,
    }
}

/// How far two runs drift apart along the whole run, for agent `i`.
struct Gaps {
    /// Largest `|y_a - y_b|` over the tracking error `|y_a - target|` at the same tick.
    output: f64,
    /// Largest `|u_a - u_b| / |u_a|`.
    input: f64,
    /// Largest `|x2_a - x2_b| / |x2_a|`.
    velocity: f64,
}

/// The rows agree exactly until `b`'s (earlier) switch; the gaps after it.
fn gaps_along_the_run(a: &QssRun, b: &QssRun, i: usize) -> Gaps {
    let switch = b.switched_at[i].unwrap();
    let mut g = Gaps {
        output: 0.0,
        input: 0.0,
        velocity: 0.0,
    };
    assert_eq!(a.rows[i].len(), b.rows[i].len());
    for (ra, rb) in a.rows[i].iter().zip(&b.rows[i]) {
        assert_eq!(ra.t, rb.t);
        if ra.t < switch {
            assert_eq!(ra, rb, "agent {i}: the runs differ before the switch");
            continue;
        }
        g.output = g
            .output
            .max(distance(&ra.y, &rb.y) / distance(&ra.y, &a.targets[i]));
        g.input = g.input.max(distance(&ra.u, &rb.u) / norm(&ra.u));
        g.velocity = g
            .velocity
            .max(distance(&ra.x[0], &rb.x[0]) / norm(&ra.x[0]));
    }
    g
}

#[test]
fn an_earlier_switch_changes_the_outputs_by_far_less_than_their_error() {
    let default = example1_with_qss_ratio(None);
    let early = example1_with_qss_ratio(Some("1e18"));
    for eps_end in [1e-2, 1e-4] {
        let a = run_recording_switch(&default, eps_end);
        let b = run_recording_switch(&early, eps_end);
        for i in 0..a.errors.len() {
            let (ta, tb) = (a.switched_at[i].unwrap(), b.switched_at[i].unwrap());
            assert!(
                tb < ta,
                "agent {i}: qss_ratio = 1e18 must switch before 1e20 ({tb} vs {ta})"
            );
            let diff = distance(&a.outputs[i], &b.outputs[i]);
            let de = (a.errors[i] - b.errors[i]).abs();
            println!(
                "eps = {eps_end:e}, agent {i}: switch at {ta} (1e20) and {tb} (1e18); output error {:e}; output difference {diff:e}",
                a.errors[i]
            );
            assert!(
                diff <= 1e-3 * a.errors[i],
                "agent {i}: outputs differ by {diff:e}, error {:e}",
                a.errors[i]
            );
            assert!(de <= 1e-3 * a.errors[i]);
            let g = gaps_along_the_run(&a, &b, i);
            println!(
                "eps = {eps_end:e}, agent {i}: along the run, output gap {:e} of the error, input gap {:e}, x2 gap {:e} (relative)",
                g.output, g.input, g.velocity
            );
            assert!(
                g.output <= 1e-3,
                "agent {i}: output gap {:e} of the error",
                g.output
            );
            // The inputs are the equivalent control on one side and `-gain alpha_s s~ - ..` with
            // an integrated `s~` on the other: they agree to the local integrator's tolerance.
            assert!(g.input <= 1e-8, "agent {i}: inputs differ by {:e}", g.input);
            assert!(
                g.velocity <= 1e-10,
                "agent {i}: x2 differs by {:e}",
                g.velocity
            );
        }
    }
}

#[test]
fn the_default_run_ends_quasi_steady() {
    let dir = scenario("paper-example1");
    let scenario = load(&dir, &Default::default());
    let privates = scenario.load_all_private().expect("private files");
    let mut quasi_steady_after_first_tick = None;
    let driven = drive(&scenario, &privates, |engines| {
        quasi_steady_after_first_tick
            .get_or_insert_with(|| engines.iter().any(|e| e.is_quasi_steady()));
    });
    assert!(driven.failure.is_none(), "{:?}", driven.failure);
    assert_eq!(quasi_steady_after_first_tick, Some(false));
    for e in &driven.engines {
        assert!(
            e.is_quasi_steady(),
            "agent {} is not quasi-steady at t_end = {}",
            e.id(),
            scenario.t_end()
        );
    }
    // The engine-by-engine driver used above is the simulator.
    let sim = simulate::run(&scenario, &privates, None, |_, _| {}).expect("simulation");
    assert_eq!(sim.rows, driven.rows);
    assert_eq!(sim.peak_u, driven.peak_u());
}

#[test]
fn loops_without_a_sliding_variable_are_never_quasi_steady() {
    let scenario = load(&scenario("quadratic-ring6"), &eps(1e-2));
    let privates = scenario.load_all_private().expect("private files");
    let driven = drive(&scenario, &privates, |engines| {
        assert!(engines.iter().all(|e| !e.is_quasi_steady()));
    });
    assert!(driven.failure.is_none());
    assert!(driven.ticks > 0);
}
