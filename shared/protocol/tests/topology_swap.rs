//! Swapping the topology of a scenario without touching its files.

mod common;

use common::*;
use dptco_formats::scenario::{Overrides, Scenario, ScenarioError};

fn with_topology(name: &str) -> Overrides {
    Overrides {
        topology: Some(topology(name)),
        ..Overrides::default()
    }
}

/// `(lambda_2, lambda_N)` of the shipped six-agent graphs, in closed form.
fn expected_spectrum(name: &str) -> (f64, f64) {
    let s3 = 3f64.sqrt();
    match name {
        "ring6" => (1.0, 4.0),
        "path6" => (2.0 - s3, 2.0 + s3),
        "star6" => (1.0, 6.0),
        "complete6" => (6.0, 6.0),
        _ => unreachable!("{name}"),
    }
}

#[test]
fn quadratic_ring6_runs_on_every_six_agent_topology() {
    let dir = scenario("quadratic-ring6");
    let base = run(&dir, &Overrides::default());
    let base_spectrum = base.scenario.topology.spectrum();
    let (mid, end) = (base.sim.ticks / 10, base.sim.ticks);
    for name in TOPOLOGIES_6 {
        let r = run(&dir, &with_topology(name));
        assert_eq!(r.scenario.topology_file, topology(name));
        assert_eq!(r.scenario.topology.name(), name);
        let spectrum = r.scenario.topology.spectrum();
        let (l2, ln) = expected_spectrum(name);
        assert!(
            (spectrum.lambda_2 - l2).abs() <= 1e-9 && (spectrum.lambda_n - ln).abs() <= 1e-9,
            "{name}: lambda_2 = {}, lambda_N = {}",
            spectrum.lambda_2,
            spectrum.lambda_n
        );
        assert_eq!(r.summary.run.lambda_2, spectrum.lambda_2);
        assert_eq!(r.summary.run.lambda_n, spectrum.lambda_n);
        assert_eq!(r.summary.run.topology, name);
        println!(
            "quadratic-ring6 on {name}: lambda_2 {:.6}, lambda_N {:.6}, varpi error {:e}",
            spectrum.lambda_2, spectrum.lambda_n, r.summary.max_varpi_error
        );
        assert!(r.sim.failure.is_none(), "{name}: {:?}", r.sim.failure);
        assert!(
            r.summary.max_varpi_error <= 1e-8,
            "{name}: varpi error {:e}",
            r.summary.max_varpi_error
        );
        assert_eq!(r.summary.z_star, base.summary.z_star);
        // Same gains and end: the same tick times, so rows compare tick by tick.
        assert_eq!(r.sim.ticks, end);
        let gap = r
            .sim
            .rows
            .iter()
            .zip(&base.sim.rows)
            .map(|(a, b)| distance(&a[mid].varpi, &b[mid].varpi))
            .fold(0.0f64, f64::max);
        if name == "ring6" {
            assert_eq!(r.sim.rows, base.sim.rows);
        } else {
            assert!(
                (spectrum.lambda_2, spectrum.lambda_n)
                    != (base_spectrum.lambda_2, base_spectrum.lambda_n)
            );
            assert!(
                gap > 1e-3,
                "{name}: the trajectory at tick {mid} is within {gap:e} of ring6's"
            );
            assert_ne!(
                r.sim
                    .rows
                    .iter()
                    .map(|a| a[end].clone())
                    .collect::<Vec<_>>(),
                base.sim
                    .rows
                    .iter()
                    .map(|a| a[end].clone())
                    .collect::<Vec<_>>(),
                "{name}: final rows equal ring6's"
            );
        }
    }
}

#[test]
fn a_topology_with_another_agent_count_is_refused() {
    let file = topology("ring24");
    let err = Scenario::load(&scenario("quadratic-ring6"), &with_topology("ring24"))
        .expect_err("a 24-agent topology for a 6-agent scenario");
    let message = err.to_string();
    assert!(
        message.contains(&file.display().to_string()),
        "the message must name the topology file: {message}"
    );
    assert!(
        message.contains("`agents`"),
        "the message must name the field: {message}"
    );
    assert!(message.contains("24") && message.contains('6'), "{message}");
    match err {
        ScenarioError::Invalid { file: f, field, .. } => {
            assert_eq!(f, file);
            assert_eq!(field, "agents");
        }
        other => panic!("expected an invalid-field error, got {other:?}"),
    }
}
