//! Helpers shared by the engine's acceptance tests: shipped data, scratch copies of
//! scenarios, in-process runs and their summaries.

#![allow(dead_code)]

use dptco_engine::engine::{AgentEngine, Row};
use dptco_formats::output::{AgentOutcome, RunMode, RunRecord, Summary};
use dptco_formats::scenario::{Overrides, PrivateSpec, Scenario, PUBLIC_FILE};
use dptco_formats::topology::Topology;
use dptco_protocol::simulate::{self, Simulation};
use dptco_wire::failure::Failure;
use nalgebra::DMatrix;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// The shipped topologies.
pub const TOPOLOGIES: [&str; 6] = ["ring6", "path6", "star6", "complete6", "ring24", "random10"];

/// The shipped six-agent topologies.
pub const TOPOLOGIES_6: [&str; 4] = ["ring6", "path6", "star6", "complete6"];

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A shipped scenario directory.
pub fn scenario_dir(name: &str) -> PathBuf {
    root().join("scenarios").join(name)
}

/// A shipped topology file.
pub fn topology_file(name: &str) -> PathBuf {
    root().join("topologies").join(format!("{name}.toml"))
}

/// A scratch directory under the system temporary directory, removed on drop.
pub struct TempDir {
    path: PathBuf,
}

static COUNTER: AtomicUsize = AtomicUsize::new(0);

impl TempDir {
    /// A fresh, empty directory whose name contains `label`.
    pub fn new(label: &str) -> TempDir {
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let path = std::env::temp_dir().join(format!(
            "dptco-shared-tests-{}-{n}-{label}",
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&path);
        std::fs::create_dir_all(&path).expect("create a scratch directory");
        TempDir { path }
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// A file inside the directory.
    pub fn join(&self, rel: &str) -> PathBuf {
        self.path.join(rel)
    }

    /// Write `contents` to `rel`, creating parent folders.
    pub fn write(&self, rel: &str, contents: &str) -> PathBuf {
        let file = self.path.join(rel);
        if let Some(parent) = file.parent() {
            std::fs::create_dir_all(parent).expect("create a scratch folder");
        }
        std::fs::write(&file, contents).expect("write a scratch file");
        file
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.path);
    }
}

/// A scratch copy of a shipped scenario: its public file, its private files and its topology
/// (copied as `topology.toml`, which the public file then names).
pub fn copy_scenario(name: &str) -> TempDir {
    let src = scenario_dir(name);
    let scenario = Scenario::load(&src, &Overrides::default()).expect("shipped scenario loads");
    let dir = TempDir::new(name);
    let public = std::fs::read_to_string(src.join(PUBLIC_FILE)).expect("read the public file");
    let public: String = public
        .lines()
        .map(|line| {
            if line.trim_start().starts_with("topology =") {
                "topology = \"topology.toml\"".to_string()
            } else {
                line.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    dir.write(PUBLIC_FILE, &(public + "\n"));
    let topology = std::fs::read_to_string(&scenario.topology_file).expect("read the topology");
    dir.write("topology.toml", &topology);
    let private = src.join(&scenario.spec.private_dir);
    for entry in std::fs::read_dir(&private).expect("list the private files") {
        let path = entry.expect("private entry").path();
        let file = path.file_name().unwrap().to_string_lossy().to_string();
        let text = std::fs::read_to_string(&path).expect("read a private file");
        dir.write(&format!("private/{file}"), &text);
    }
    dir
}

/// Replace the single occurrence of `from` in `file` by `to`.
pub fn edit(file: &Path, from: &str, to: &str) {
    let text = std::fs::read_to_string(file).expect("read a file to edit");
    assert_eq!(
        text.matches(from).count(),
        1,
        "{}: expected exactly one `{from}`",
        file.display()
    );
    std::fs::write(file, text.replacen(from, to, 1)).expect("write an edited file");
}

/// Replace `from` by `to` in every private file of a scenario directory.
pub fn edit_privates(dir: &Path, from: &str, to: &str) {
    for entry in std::fs::read_dir(dir.join("private")).expect("list the private files") {
        edit(&entry.expect("private entry").path(), from, to);
    }
}

/// Remove the `[plant]` and `[controller]` tables of every private file, leaving the
/// objective and the generator: the agents' outputs are then their estimates.
pub fn strip_plants(dir: &Path) {
    for entry in std::fs::read_dir(dir.join("private")).expect("list the private files") {
        let path = entry.expect("private entry").path();
        let text = std::fs::read_to_string(&path).expect("read a private file");
        let mut keep = true;
        let kept: Vec<&str> = text
            .lines()
            .filter(|line| {
                let l = line.trim();
                if l.starts_with('[') {
                    keep = l != "[plant]" && l != "[controller]";
                }
                keep
            })
            .collect();
        std::fs::write(&path, kept.join("\n") + "\n").expect("write a private file");
    }
}

/// Load a scenario, panicking with the error message.
pub fn load(dir: &Path, overrides: &Overrides) -> Scenario {
    Scenario::load(dir, overrides).unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
}

/// Overrides of `T` and `eps`.
pub fn at(big_t: f64, eps: f64) -> Overrides {
    Overrides {
        big_t: Some(big_t),
        eps: Some(eps),
        ..Overrides::default()
    }
}

/// Overrides of `eps`.
pub fn eps(eps: f64) -> Overrides {
    Overrides {
        eps: Some(eps),
        ..Overrides::default()
    }
}

/// A finished in-process run and its summary.
pub struct Run {
    /// The scenario.
    pub scenario: Scenario,
    /// Every agent's private file.
    pub privates: Vec<PrivateSpec>,
    /// The simulation.
    pub sim: Simulation,
    /// The after-run summary.
    pub summary: Summary,
}

/// The summary of rows produced by any driver.
pub fn summary_of(
    scenario: &Scenario,
    privates: &[PrivateSpec],
    rows: &[Vec<Row>],
    peak_u: &[f64],
    ticks: usize,
    rounds: usize,
    failure: Option<Failure>,
) -> Summary {
    let outcomes: Vec<AgentOutcome> = privates
        .iter()
        .zip(rows)
        .zip(peak_u)
        .map(|((p, r), &u)| AgentOutcome::from_rows(p.id, r, u))
        .collect();
    let record = RunRecord::new(scenario, RunMode::InProcess, ticks, rounds, 0.0, failure);
    dptco_plan::judge::summarize(scenario, privates, &outcomes, record).expect("summary")
}

/// Run a loaded scenario with [`simulate::run`] and summarise it.
pub fn run_scenario(scenario: Scenario) -> Run {
    let privates = scenario
        .load_all_private()
        .unwrap_or_else(|e| panic!("private files: {e}"));
    let sim =
        simulate::run(&scenario, &privates, None, |_, _| {}).unwrap_or_else(|e| panic!("{e}"));
    let summary = summary_of(
        &scenario,
        &privates,
        &sim.rows,
        &sim.peak_u,
        sim.ticks,
        sim.rounds,
        sim.failure.clone(),
    );
    Run {
        scenario,
        privates,
        sim,
        summary,
    }
}

/// Load and run a scenario directory.
pub fn run(dir: &Path, overrides: &Overrides) -> Run {
    run_scenario(load(dir, overrides))
}

/// A run driven engine by engine, keeping the engines for inspection.
pub struct Driven {
    /// Rows per agent, starting with the state at `t0`.
    pub rows: Vec<Vec<Row>>,
    /// The engines at the end of the run.
    pub engines: Vec<AgentEngine>,
    /// The first error, if an agent stopped the run.
    pub failure: Option<String>,
    /// Completed ticks.
    pub ticks: usize,
    /// Completed exchange rounds.
    pub rounds: usize,
}

impl Driven {
    /// Each engine's peak `|u|`.
    pub fn peak_u(&self) -> Vec<f64> {
        self.engines.iter().map(AgentEngine::peak_u).collect()
    }

    /// The run's summary (without a failure record).
    pub fn summary(&self, scenario: &Scenario, privates: &[PrivateSpec]) -> Summary {
        summary_of(
            scenario,
            privates,
            &self.rows,
            &self.peak_u(),
            self.ticks,
            self.rounds,
            None,
        )
    }
}

/// Run a scenario in process (the simulator), calling `after_tick(engines)` once all agents
/// have completed a tick, and keep the engines for inspection.
pub fn drive(
    scenario: &Scenario,
    privates: &[PrivateSpec],
    after_tick: impl FnMut(&[&AgentEngine]),
) -> Driven {
    let (sim, engines) = simulate::run_observed(scenario, privates, None, |_, _| {}, after_tick)
        .unwrap_or_else(|e| panic!("{e}"));
    Driven {
        rows: sim.rows,
        engines,
        failure: sim
            .failure
            .map(|f| format!("agent {}: {}", f.agent, f.message)),
        ticks: sim.ticks,
        rounds: sim.rounds,
    }
}

/// Euclidean norm.
pub fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// Euclidean distance.
pub fn distance(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Whether every number of a row is finite.
pub fn row_is_finite(row: &Row) -> bool {
    [row.t, row.mu]
        .iter()
        .chain(&row.y)
        .chain(&row.varpi)
        .chain(&row.u)
        .chain(row.theta_hat.iter())
        .chain(&row.p)
        .chain(row.x.iter().flatten())
        .all(|x| x.is_finite())
}

/// The Jacobian of the generator in the natural clock at the consensus point `z`:
/// `varpi' = -(L varpi + grad F(varpi) + p)`, `p' = L varpi`, state `(varpi, p)` agent-major.
pub fn generator_jacobian(
    scenario: &Scenario,
    privates: &[PrivateSpec],
    z: &[f64],
) -> DMatrix<f64> {
    let n = scenario.topology.n();
    let m = z.len();
    let nm = n * m;
    let l = scenario.topology.laplacian();
    let mut j = DMatrix::<f64>::zeros(2 * nm, 2 * nm);
    for a in 0..n {
        for b in 0..n {
            for c in 0..m {
                j[(a * m + c, b * m + c)] -= l[(a, b)];
                j[(nm + a * m + c, b * m + c)] += l[(a, b)];
            }
        }
    }
    for (a, p) in privates.iter().enumerate() {
        let h = p.objective.hessian(z);
        for c in 0..m {
            for d in 0..m {
                j[(a * m + c, a * m + d)] -= h[(c, d)];
            }
            j[(a * m + c, nm + a * m + c)] = -1.0;
        }
    }
    j
}

/// The slowest decay rate of the generator's linearisation at `z`, leaving out the `m` zero
/// eigenvalues of the conserved sum of the `p_i`.
pub fn slowest_rate(scenario: &Scenario, privates: &[PrivateSpec], z: &[f64]) -> f64 {
    let eig = generator_jacobian(scenario, privates, z).complex_eigenvalues();
    let mut rates: Vec<f64> = eig.iter().map(|e| -e.re).collect();
    rates.sort_by(f64::total_cmp);
    let m = z.len();
    for r in &rates[..m] {
        assert!(
            r.abs() < 1e-9,
            "expected {m} zero eigenvalues, got {rates:?}"
        );
    }
    assert!(rates[m] > 1e-6, "the generator is not stable: {rates:?}");
    rates[m]
}

/// The spectral radius of the generator's linearisation at `z`.
pub fn fastest_rate(scenario: &Scenario, privates: &[PrivateSpec], z: &[f64]) -> f64 {
    let eig = generator_jacobian(scenario, privates, z).complex_eigenvalues();
    eig.iter().map(|e| e.norm()).fold(0.0, f64::max)
}

/// Write a scaffolded quadratic scenario on `topology` into a scratch directory.
pub fn scaffold(topology: &Topology, dimension: usize, seed: u64) -> TempDir {
    let dir = TempDir::new(&format!("scaffold-{}-{seed}", topology.name()));
    for (rel, text) in
        dptco_formats::scaffold::quadratic_scenario(topology, "topology.toml", dimension, seed)
    {
        dir.write(&rel, &text);
    }
    dir.write("topology.toml", &topology.to_toml());
    dir
}
