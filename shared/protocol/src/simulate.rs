//! The in-process simulator: every agent's [`AgentEngine`] in one process, driven round by
//! round with exactly the exchange semantics of the multi-process runtime. In each round every
//! agent reads its neighbours' values published in the previous round (a snapshot), computes
//! its stage and publishes the next value.
//!
//! In the masked privacy mode the key exchange happens in this process: every agent gets a key
//! pair from the operating system's random source, and its mask of `p_i(t0)` is derived with
//! the same code as in an agent process ([`dptco_privacy::masks::agent_mask`]).

use dptco_engine::engine::{AgentEngine, EngineError, Row, StageOutcome};
use dptco_formats::scenario::{PrivateSpec, Scenario};
use dptco_privacy::masks::{self as privacy, KeyPair};

/// An agent that stopped the run.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentFailure {
    /// Agent id.
    pub agent: u32,
    /// Tick at which it failed.
    pub k: u64,
    /// Stage at which it failed.
    pub stage: u32,
    /// What happened.
    pub message: String,
}

/// The outcome of a simulation.
#[derive(Debug, Clone)]
pub struct Simulation {
    /// Rows per agent (index order), starting with the state at `t0`.
    pub rows: Vec<Vec<Row>>,
    /// Completed ticks.
    pub ticks: usize,
    /// Completed exchange rounds.
    pub rounds: usize,
    /// Peak `|u|` per agent at the local integrators' accepted points.
    pub peak_u: Vec<f64>,
    /// Set when an agent stopped the run; `rows` then end at the last finite state.
    pub failure: Option<AgentFailure>,
}

/// Build every agent's engine (index order).
pub fn build_engines(
    scenario: &Scenario,
    privates: &[PrivateSpec],
) -> Result<Vec<AgentEngine>, (u32, EngineError)> {
    privates
        .iter()
        .map(|p| {
            let params = scenario
                .agent_params(p)
                .map_err(|e| (p.id, EngineError::Mask(e.to_string())))?;
            AgentEngine::new(params).map_err(|e| (p.id, e))
        })
        .collect()
}

/// Run the whole schedule in this process. `on_row(index, row)` sees every row as it is made.
/// In the masked mode every agent draws a fresh key pair.
pub fn run(
    scenario: &Scenario,
    privates: &[PrivateSpec],
    on_row: impl FnMut(usize, &Row),
) -> Result<Simulation, (u32, EngineError)> {
    let keys = if scenario.spec.privacy.is_masked() {
        let mut keys = Vec::with_capacity(privates.len());
        for p in privates {
            keys.push(KeyPair::generate().map_err(|e| (p.id, EngineError::Mask(e.to_string())))?);
        }
        Some(keys)
    } else {
        None
    };
    run_with_keys(scenario, privates, keys.as_deref(), on_row)
}

/// Every agent's mask of `p_i(t0)` in the masked mode, from the agents' key pairs (index order).
pub fn masks(scenario: &Scenario, keys: &[KeyPair]) -> Result<Vec<Vec<f64>>, (u32, EngineError)> {
    let topo = &scenario.topology;
    let ids = topo.agents();
    let neighbours: Vec<Vec<usize>> = (0..topo.n())
        .map(|i| topo.neighbours(i).iter().map(|(j, _)| *j).collect())
        .collect();
    privacy::network_masks(
        ids,
        &neighbours,
        keys,
        scenario.spec.dimension,
        scenario.spec.privacy.mask_scale,
    )
    .map_err(|e| (u32::MAX, EngineError::Mask(e.to_string())))
}

/// [`run`] with given key pairs (index order) for the masked mode, so that the masks are
/// reproducible; `None` in the plain mode.
pub fn run_with_keys(
    scenario: &Scenario,
    privates: &[PrivateSpec],
    keys: Option<&[KeyPair]>,
    mut on_row: impl FnMut(usize, &Row),
) -> Result<Simulation, (u32, EngineError)> {
    let mut engines = build_engines(scenario, privates)?;
    if let Some(keys) = keys {
        for (engine, mask) in engines.iter_mut().zip(masks(scenario, keys)?) {
            let id = engine.id();
            engine.mask_initial_p(&mask).map_err(|e| (id, e))?;
        }
    }
    let schedule = scenario.schedule();
    let stages = scenario.spec.schedule.scheme.stages() as u32;
    let mut rows: Vec<Vec<Row>> = engines.iter().map(|e| vec![e.last_row().clone()]).collect();
    for (i, r) in rows.iter().enumerate() {
        on_row(i, &r[0]);
    }
    let (mut ticks, mut rounds) = (0, 0);
    let mut failure = None;
    'outer: for k in 0..schedule.len() {
        for stage in 0..stages {
            let tick = schedule.ticks[k];
            let board: Vec<Vec<f64>> = engines.iter().map(|e| e.published().to_vec()).collect();
            for (i, engine) in engines.iter_mut().enumerate() {
                let inputs: Vec<&[f64]> = engine
                    .neighbours()
                    .iter()
                    .map(|(j, _)| board[*j].as_slice())
                    .collect();
                match engine.stage(&tick, stage, &inputs) {
                    Ok(StageOutcome::Continue) => {}
                    Ok(StageOutcome::TickComplete(row)) => {
                        on_row(i, &row);
                        rows[i].push(row);
                    }
                    Err(e) => {
                        failure = Some(AgentFailure {
                            agent: engine.id(),
                            k: tick.k,
                            stage,
                            message: e.to_string(),
                        });
                        break 'outer;
                    }
                }
            }
            rounds += 1;
        }
        ticks += 1;
    }
    let peak_u = engines.iter().map(|e| e.peak_u()).collect();
    Ok(Simulation {
        rows,
        ticks,
        rounds,
        peak_u,
        failure,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use dptco_formats::scenario::Overrides;
    use std::path::{Path, PathBuf};

    fn copy_dir(from: &Path, to: &Path) {
        std::fs::create_dir_all(to).unwrap();
        for e in std::fs::read_dir(from).unwrap().flatten() {
            let target = to.join(e.file_name());
            if e.path().is_dir() {
                copy_dir(&e.path(), &target);
            } else {
                std::fs::copy(e.path(), target).unwrap();
            }
        }
    }

    fn scratch_scenario(name: &str) -> PathBuf {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
        let dir = std::env::temp_dir().join(format!("dptco-sim-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        copy_dir(&root.join("scenarios/quadratic-ring6"), &dir);
        let text = std::fs::read_to_string(dir.join("scenario.toml")).unwrap();
        let topo = root.join("topologies/ring6.toml");
        std::fs::write(
            dir.join("scenario.toml"),
            text.replace("../../topologies/ring6.toml", topo.to_str().unwrap()),
        )
        .unwrap();
        dir
    }

    /// An objective whose gradient overflows stops the run cleanly: the failure names the
    /// agent and the tick, every row kept is finite, and the other agents stop at the same
    /// round.
    #[test]
    fn a_non_finite_value_stops_the_run_with_the_last_finite_state() {
        let dir = scratch_scenario("nonfinite");
        let agent3 = "id = 3\n\n[objective]\nfamily = \"exp-quadratic\"\np = [[400.0, 0.0], [0.0, 400.0]]\nzd2 = [0.5, 0.5]\nq = [[1.0, 0.0], [0.0, 1.0]]\nzd1 = [1.0, 1.0]\n\n[generator]\nvarpi0 = [-1.0, 2.0]\np0 = [0.0, 0.0]\n";
        std::fs::write(dir.join("private/agent-3.toml"), agent3).unwrap();
        let scenario = Scenario::load(&dir, &Overrides::default()).unwrap();
        let privates = scenario.load_all_private().unwrap();
        let sim = run(&scenario, &privates, |_, _| {}).unwrap();
        let failure = sim.failure.expect("the run must stop");
        assert_eq!(failure.agent, 3);
        assert!(
            failure.message.contains("non-finite"),
            "{}",
            failure.message
        );
        assert!(sim.ticks < scenario.schedule().len());
        for rows in &sim.rows {
            assert!(rows
                .iter()
                .all(|r| r.varpi.iter().chain(&r.y).all(|x| x.is_finite())));
            assert!(rows.last().unwrap().t <= scenario.schedule().ticks[failure.k as usize].t_next);
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
