//! The step-stability check refuses no shipped scenario, on any shipped topology it can run
//! on, and no scaffolded scenario (what the integration tests run); the numbers it prints are
//! the calibration quoted in RELIABILITY.md.

use dptco_formats::scenario::{Overrides, Scenario, ScenarioError};
use dptco_formats::{scaffold, topology};
use dptco_plan::stability::{check_step, StepStability};
use std::path::{Path, PathBuf};

const SCENARIOS: [&str; 4] = [
    "paper-example1",
    "paper-example2",
    "quadratic-ring6",
    "quadratic-scalar-ring6",
];

const TOPOLOGIES: [&str; 6] = ["ring6", "path6", "star6", "complete6", "ring24", "random10"];

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn topology_file(name: &str) -> PathBuf {
    root().join("topologies").join(format!("{name}.toml"))
}

/// Loads a scenario and its private files and checks its step; `None` if the scenario does
/// not run on the topology (another number of agents).
fn checked(dir: &Path, overrides: &Overrides) -> Option<StepStability> {
    let scenario = match Scenario::load(dir, overrides) {
        Ok(s) => s,
        Err(ScenarioError::Invalid { field, .. }) if field == "agents" => return None,
        Err(e) => panic!("{}: {e}", dir.display()),
    };
    let privates = match scenario.load_all_private() {
        Ok(p) => p,
        // A topology with other ids than the scenario's agents.
        Err(ScenarioError::AgentsDiffer(_)) => return None,
        Err(e) => panic!("{}: {e}", dir.display()),
    };
    Some(check_step(&scenario, &privates).unwrap_or_else(|e| panic!("refused: {e}")))
}

fn show(what: &str, s: &StepStability) {
    println!(
        "{what:<44} {:?} lambda_N {:>7.4} H_max {:>8.4} (Weyl {:>8.4}) rate {:>8.4}{}; h {:.4}; h * rate {:.3} <= {:.3}; stable max_step {:.3e}",
        s.scheme,
        s.lambda_n,
        s.hessian_max,
        s.lambda_n + s.hessian_max,
        s.rate,
        if s.exact { " exact" } else { "" },
        s.largest_step,
        s.step_times_rate(),
        s.bound,
        s.stable_max_step
    );
}

#[test]
fn no_shipped_scenario_is_refused_on_any_shipped_topology() {
    for name in SCENARIOS {
        let dir = root().join("scenarios").join(name);
        let shipped = checked(&dir, &Overrides::default()).expect("its own topology");
        show(&format!("{name} (its own topology)"), &shipped);
        for topo in TOPOLOGIES {
            let overrides = Overrides {
                topology: Some(topology_file(topo)),
                ..Overrides::default()
            };
            match checked(&dir, &overrides) {
                Some(s) => show(&format!("{name} --topology {topo}"), &s),
                None => println!("{name} --topology {topo}: does not fit (agents)"),
            }
        }
    }
}

#[test]
fn no_scaffolded_scenario_is_refused() {
    let base = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("step-stability-{}", std::process::id()));
    for topo in TOPOLOGIES {
        let graph = topology::load(&topology_file(topo)).expect("shipped topology");
        for (seed, dimension) in [(1, 2), (2024, 2), (7, 3)] {
            let dir = base.join(format!("{topo}-{seed}-{dimension}"));
            std::fs::create_dir_all(dir.join("private")).unwrap();
            std::fs::write(dir.join("topology.toml"), graph.to_toml()).unwrap();
            for (path, text) in
                scaffold::quadratic_scenario(&graph, "topology.toml", dimension, seed)
            {
                std::fs::write(dir.join(path), text).unwrap();
            }
            let s = checked(&dir, &Overrides::default()).expect("its own topology");
            show(&format!("scaffold {topo} seed {seed} m = {dimension}"), &s);
        }
    }
    std::fs::remove_dir_all(&base).unwrap();
}
