//! Runs in one process, through the library: loading a scenario with its private files,
//! running it with the simulator (`dptco_protocol::simulate`), its after-run summary, the
//! generator's linearisation, scaffolded scenarios.
//!
//! The acceptance tests of `shared/protocol/tests` compile this file as a module of their own
//! (`#[path]`), next to [`files`](super::files); it uses only the crates those tests have.

use super::files::load;
use super::files::scratch;
use dptco_engine::clock::{Schedule, Tick};
use dptco_engine::engine::{AgentEngine, Row};
use dptco_engine::generator::Scheme;
use dptco_formats::output::{AgentOutcome, RunMode, RunRecord, Summary};
use dptco_formats::scenario::{Overrides, PrivateSpec, Scenario};
use dptco_formats::topology::Topology;
use dptco_protocol::simulate::{self, Simulation};
use dptco_wire::failure::Failure;
use nalgebra::DMatrix;
use std::path::{Path, PathBuf};

/// Overrides of error-controlled ticks: the pair `scheme` (`"bs32"`, else `"dp54"`), `rtol`
/// (`atol` the scenario's), `eps` if given.
pub fn adaptive_ticks(scheme: &str, rtol: f64, eps: Option<f64>) -> Overrides {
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

/// Write a scaffolded quadratic scenario on `topology` into a scratch directory (its
/// topology beside it as `topology.toml`); returns the directory.
pub fn scaffold(topology: &Topology, dimension: usize, seed: u64) -> PathBuf {
    let dir = scratch(&format!("scaffold-{}-{seed}", topology.name()));
    for (rel, text) in
        dptco_formats::scaffold::quadratic_scenario(topology, "topology.toml", dimension, seed)
    {
        let file = dir.join(rel);
        std::fs::create_dir_all(file.parent().expect("a folder")).expect("create a folder");
        std::fs::write(file, text).expect("write a scaffolded file");
    }
    std::fs::write(dir.join("topology.toml"), topology.to_toml()).expect("write the topology");
    dir
}

/// The run's own grid (agent 0's row times), every step cut into `parts` equal steps in `s`.
pub fn refined_grid(scn: &Scenario, rows: &[Row], parts: usize) -> Schedule {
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
pub struct PathAccuracy {
    /// Largest `|x - x_ref| / (atol + rtol |x_ref|)` over every row, agent and component of
    /// `y` and `varpi`.
    pub weighted: f64,
    /// Largest `|x - x_ref|` (absolute).
    pub absolute: f64,
    /// Rows compared (per agent).
    pub rows: usize,
}

/// Run `scn` in process and compare every row of `y` and `varpi` with a reference run on the
/// run's own grid, every step cut into 8 equal steps in `s` (Dormand-Prince 5(4), fixed
/// steps), so that every row has a reference row at exactly the same `t`.
pub fn path_accuracy(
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
