//! Closed-loop runs of the paper's two examples: generator, plants and controllers together.

mod common;

use common::*;
use dptco_formats::output::Summary;
use std::sync::OnceLock;

/// The ends of Example 1's runs, as `t = T (1 - eps)`.
const EXAMPLE1_EPS: [f64; 3] = [1e-2, 1e-3, 1e-4];

/// Example 1 as shipped, run to each of [`EXAMPLE1_EPS`].
fn example1() -> &'static [Run] {
    static RUNS: OnceLock<Vec<Run>> = OnceLock::new();
    RUNS.get_or_init(|| {
        EXAMPLE1_EPS
            .iter()
            .map(|&e| run(&scenario("paper-example1"), &eps(e)))
            .collect()
    })
}

#[test]
fn example1_default_end_is_past_0_999_t() {
    let scenario = load(&scenario("paper-example1"), &Default::default());
    let h = scenario.horizon();
    let t_end = scenario.t_end();
    assert!(
        t_end >= h.t0 + h.big_t * (1.0 - 1e-3),
        "default t_end {t_end} is before T (1 - 1e-3)"
    );
    let schedule = scenario.schedule();
    assert_eq!(schedule.t_end, t_end);
    assert_eq!(schedule.ticks.last().map(|t| t.t_next), Some(t_end));
}

#[test]
fn example1_output_error_bounds() {
    let runs = example1();
    for (r, e) in runs.iter().zip(EXAMPLE1_EPS) {
        println!(
            "example 1, eps = {e:e}: output error {:e}, varpi error {:e}",
            r.summary.max_output_error, r.summary.max_varpi_error
        );
    }
    let (e3, e4) = (
        runs[1].summary.max_output_error,
        runs[2].summary.max_output_error,
    );
    assert!(e3 <= 3e-5, "output error {e3:e} at eps = 1e-3");
    assert!(e4 <= 3e-7, "output error {e4:e} at eps = 1e-4");
}

/// `y - varpi` is tied to `x2 / (k1 mu)`, so the output error shrinks like `(T - t)^2`: a
/// factor 100 per decade of `eps`.
#[test]
fn example1_output_error_shrinks_like_time_to_go_squared() {
    let errors: Vec<f64> = example1()
        .iter()
        .map(|r| r.summary.max_output_error)
        .collect();
    for w in errors.windows(2) {
        let ratio = w[0] / w[1];
        assert!(
            (60.0..=160.0).contains(&ratio),
            "error ratio per decade of eps: {ratio} (errors {errors:?})"
        );
    }
}

#[test]
fn example1_inputs_are_bounded_and_every_row_is_finite() {
    for (r, e) in example1().iter().zip(EXAMPLE1_EPS) {
        assert!(r.sim.failure.is_none(), "eps = {e}: {:?}", r.sim.failure);
        assert!(r.summary.run.failure.is_none());
        assert_eq!(r.sim.ticks, r.scenario.schedule().len());
        assert_eq!(r.summary.t_reached, r.scenario.t_end());
        for (i, rows) in r.sim.rows.iter().enumerate() {
            assert_eq!(rows.len(), r.sim.ticks + 1);
            for row in rows {
                assert!(row_is_finite(row), "eps = {e}, agent {i}: {row:?}");
                assert_eq!(row.u.len(), 2);
            }
        }
        for (a, peak) in r.summary.per_agent.iter().zip(&r.sim.peak_u) {
            assert!(
                a.max_abs_u >= *peak,
                "the summary's max |u| must include the local integrator's peak"
            );
            assert!(
                a.max_abs_u < 5e3,
                "eps = {e}, agent {}: max |u| = {}",
                a.id,
                a.max_abs_u
            );
        }
        println!(
            "example 1, eps = {e:e}: max |u| per agent {:?}",
            r.summary
                .per_agent
                .iter()
                .map(|a| a.max_abs_u)
                .collect::<Vec<_>>()
        );
    }
}

/// The plants never feed back into the generator: the closed loop's estimates are exactly
/// those of the objectives alone.
#[test]
fn example1_estimates_do_not_depend_on_the_plants() {
    let closed = &example1()[0];
    let dir = scenario_copy("paper-example1", "open-loop");
    strip_plants(&dir);
    let open = run(&dir, &eps(EXAMPLE1_EPS[0]));
    assert!(open
        .privates
        .iter()
        .all(|p| matches!(p.plant, dptco_engine::plant::Plant::None)));
    for (a, b) in closed.sim.rows.iter().zip(&open.sim.rows) {
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            assert_eq!(x.t, y.t);
            assert_eq!(x.varpi, y.varpi);
        }
    }
}

/// One agent of Example 2 after one tick.
#[derive(Debug, Clone, Copy)]
struct Example2Sample {
    t: f64,
    theta_hat: f64,
    x2: f64,
    x3: f64,
}

/// Example 2 as shipped, run to `0.99 T`, with the plant states of every agent after each tick.
struct Example2 {
    summary: Summary,
    failure: Option<String>,
    samples: Vec<Vec<Example2Sample>>,
    big_t: f64,
}

fn example2() -> &'static Example2 {
    static RUN: OnceLock<Example2> = OnceLock::new();
    RUN.get_or_init(|| {
        let scenario = load(&scenario("paper-example2"), &eps(1e-2));
        let privates = scenario.load_all_private().expect("private files");
        let offsets: Vec<Vec<f64>> = privates
            .iter()
            .map(|p| p.objective.output_offset())
            .collect();
        let mut samples = vec![Vec::new(); privates.len()];
        let driven = drive(&scenario, &privates, |engines| {
            for (i, engine) in engines.iter().enumerate() {
                let row = engine.last_row();
                let r: Vec<f64> = row
                    .varpi
                    .iter()
                    .zip(&offsets[i])
                    .map(|(v, o)| v + o)
                    .collect();
                let s = engine.tracking().sample(row.t, &r, &vec![0.0; r.len()]);
                assert_eq!(s.x.len(), 3, "Example 2's plants have three state blocks");
                let dy = distance(&s.x[0], &row.y);
                assert!(dy <= 1e-12, "x1 must be the output: differs by {dy:e}");
                assert_eq!(s.theta_hat, row.theta_hat);
                assert_eq!(row.x.len(), 2, "rows carry x2 and x3");
                for (logged, sampled) in row.x.iter().zip(&s.x[1..]) {
                    assert!(distance(logged, sampled) <= 1e-12 * (1.0 + norm(sampled)));
                }
                samples[i].push(Example2Sample {
                    t: row.t,
                    theta_hat: row.theta_hat.expect("Section VI rows carry theta_hat"),
                    x2: norm(&row.x[0]),
                    x3: norm(&row.x[1]),
                });
            }
        });
        let summary = driven.summary(&scenario, &privates);
        Example2 {
            summary,
            failure: driven.failure,
            samples,
            big_t: scenario.spec.big_t,
        }
    })
}

#[test]
fn example2_output_error_at_0_99_t() {
    let r = example2();
    assert!(r.failure.is_none(), "{:?}", r.failure);
    let t_end = r.big_t * (1.0 - 1e-2);
    assert!((r.summary.t_reached - t_end).abs() <= 1e-12);
    println!(
        "example 2, eps = 1e-2: output error {:e}, varpi error {:e}",
        r.summary.max_output_error, r.summary.max_varpi_error
    );
    assert!(
        r.summary.max_output_error <= 1e-12,
        "output error {:e} at 0.99 T",
        r.summary.max_output_error
    );
}

/// `theta_hat`, `||x2||` and `||x3||` stay bounded and die out: their values over the last
/// stretch of the run (from `0.98 T`) are tiny against their peaks.
#[test]
fn example2_estimate_and_states_are_bounded_and_vanish() {
    let r = example2();
    assert!(r.failure.is_none(), "{:?}", r.failure);
    type Pick = fn(&Example2Sample) -> f64;
    let quantities: [(&str, Pick, f64); 3] = [
        ("theta_hat", |s| s.theta_hat.abs(), 100.0),
        ("||x2||", |s| s.x2, 100.0),
        ("||x3||", |s| s.x3, 1e3),
    ];
    for (i, samples) in r.samples.iter().enumerate() {
        assert!(samples.len() > 100);
        for (name, pick, bound) in quantities {
            let values: Vec<f64> = samples.iter().map(pick).collect();
            assert!(
                values.iter().all(|v| v.is_finite()),
                "agent {i}: {name} not finite"
            );
            let peak = values.iter().fold(0.0f64, |m, &v| m.max(v));
            let last = *values.last().unwrap();
            let tail = samples
                .iter()
                .zip(&values)
                .filter(|(s, _)| s.t >= 0.98 * r.big_t)
                .fold(0.0f64, |m, (_, &v)| m.max(v));
            println!("example 2, agent {i}: {name} peak {peak:e}, max from 0.98 T {tail:e}, last {last:e}");
            assert!(peak > 0.0 && peak < bound, "agent {i}: {name} peak {peak}");
            assert!(
                tail <= 1e-4 * peak,
                "agent {i}: {name} is {tail:e} after 0.98 T, peak {peak:e}"
            );
            assert!(
                last <= 1e-6 * peak,
                "agent {i}: {name} ends at {last:e}, peak {peak:e}"
            );
        }
    }
}
