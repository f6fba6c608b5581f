//! The in-process simulator: every agent's engine in one process, driven by the same loops as
//! the multi-process runtime ([`crate::drive`]) over the in-process transport
//! ([`crate::memory`]). In each round every agent reads its neighbours' values published in the
//! previous round, computes its stage and publishes the next value; the coordinator's loop
//! steps the agents in index order between broadcasting a round and collecting its reports.
//!
//! In the masked privacy mode the caller hands in every agent's key pair: the randomness comes
//! from outside ([`dptco_privacy::masks::KeyPair::generate`] draws fresh ones), and given keys
//! make the masks reproducible.

use crate::drive::{self, AgentDriver, AgentError, ClockError, ClockPlan, SinkError, Step};
use crate::masking::Masking;
use crate::memory::{Memory, MemoryAgent, MemoryCoordinator, MemoryError};
use crate::transport::{LinkOptions, RunConfig, Transport};
use dptco_engine::clock::{Schedule, Spacing};
use dptco_engine::engine::{AgentEngine, EngineError, Row};
use dptco_formats::scenario::{PrivateSpec, Scenario, ScenarioError};
use dptco_privacy::masks::KeyPair;
use dptco_wire::failure::Failure;
use dptco_wire::pace::TickTiming;
use dptco_wire::tag::Tag;
use std::time::{Duration, Instant};
use thiserror::Error;

/// Run id of an in-process run (it names nothing outside this process).
const RUN_ID: &str = "in-process";

/// The outcome of a simulation.
#[derive(Debug, Clone)]
pub struct Simulation {
    /// Rows per agent (index order), starting with the state at `t0`.
    pub rows: Vec<Vec<Row>>,
    /// Completed ticks.
    pub ticks: usize,
    /// Completed exchange rounds.
    pub rounds: usize,
    /// Ticks whose step was kept (every tick of a fixed schedule).
    pub accepted_steps: u64,
    /// Error-controlled ticks whose step was rejected and redone.
    pub rejected_steps: u64,
    /// Peak `|u|` per agent at the local integrators' accepted points.
    pub peak_u: Vec<f64>,
    /// Wall time of the rounds, in seconds.
    pub wall_seconds: f64,
    /// Set when an agent stopped the run; `rows` then end at the last finite state.
    pub failure: Option<Failure>,
    /// The drive loop's tick log: when each completed tick (every attempt, with
    /// error-controlled ticks) was released and completed, in wall seconds since the
    /// start-up (no pace: no due time, no lateness).
    pub timings: Vec<TickTiming>,
}

/// Why a simulation could not run.
#[derive(Debug, Error)]
pub enum SimulateError {
    /// A private file does not fit the scenario.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// An agent's engine could not be built.
    #[error("agent {agent}: {source}")]
    Engine {
        /// Agent id.
        agent: u32,
        /// The engine's error.
        source: EngineError,
    },
    /// The masked mode needs one key pair per agent.
    #[error("the masked mode needs {expected} key pairs, got {got}")]
    Keys {
        /// Agents.
        expected: usize,
        /// Key pairs given.
        got: usize,
    },
    /// An agent's start-up failed.
    #[error("agent {agent}: {source}")]
    Agent {
        /// Agent id.
        agent: u32,
        /// What failed.
        source: AgentError<MemoryError>,
    },
    /// The in-process transport failed outside a round (a protocol bug).
    #[error("in-process transport: {cause}")]
    Transport {
        /// The transport's error.
        cause: MemoryError,
    },
    /// The coordinator's loop over the in-process transport could not run.
    #[error("in-process transport: {cause}")]
    Clock {
        /// The loop's error.
        cause: ClockError<MemoryError>,
    },
    /// An agent was given a round after the stop (a protocol bug).
    #[error("in-process transport: agent {agent} got round {tag} after the stop")]
    RoundAfterStop {
        /// Agent id.
        agent: u32,
        /// The round it was given.
        tag: Tag,
    },
}

/// Build every agent's engine (index order).
pub fn build_engines(
    scenario: &Scenario,
    privates: &[PrivateSpec],
) -> Result<Vec<AgentEngine>, SimulateError> {
    privates
        .iter()
        .map(|p| {
            AgentEngine::new(scenario.agent_params(p)?).map_err(|source| SimulateError::Engine {
                agent: p.id,
                source,
            })
        })
        .collect()
}

/// Run the whole schedule in this process. `keys` holds every agent's key pair (index
/// order) in the masked mode and is ignored in the plain mode. `on_row(index, row)` sees every
/// row as it is made.
pub fn run(
    scenario: &Scenario,
    privates: &[PrivateSpec],
    keys: Option<Vec<KeyPair>>,
    on_row: impl FnMut(usize, &Row),
) -> Result<Simulation, SimulateError> {
    run_observed(scenario, privates, keys, on_row, |_| {}).map(|(sim, _)| sim)
}

/// [`run`], also calling `after_tick(engines)` once every agent has completed a tick, and
/// returning the engines as they are at the end.
pub fn run_observed(
    scenario: &Scenario,
    privates: &[PrivateSpec],
    keys: Option<Vec<KeyPair>>,
    on_row: impl FnMut(usize, &Row),
    after_tick: impl FnMut(&[&AgentEngine]),
) -> Result<(Simulation, Vec<AgentEngine>), SimulateError> {
    let schedule = scenario.schedule();
    run_scheduled(scenario, privates, &schedule, keys, on_row, after_tick)
}

/// [`run_observed`] on the given fixed `schedule` instead of the scenario's (the agents run
/// as with a fixed spacing), for reference runs on a chosen grid.
pub fn run_on(
    scenario: &Scenario,
    privates: &[PrivateSpec],
    schedule: &Schedule,
    on_row: impl FnMut(usize, &Row),
) -> Result<Simulation, SimulateError> {
    let mut fixed = scenario.clone();
    let spec = &mut fixed.spec.schedule;
    spec.spacing = Spacing::UniformS;
    (spec.rtol, spec.atol, spec.first_step) = (None, None, None);
    let fixed_schedule = Schedule {
        adaptive: None,
        ..schedule.clone()
    };
    run_scheduled(&fixed, privates, &fixed_schedule, None, on_row, |_| {}).map(|(sim, _)| sim)
}

/// Every agent of an in-process run: its driver and its end of the in-process transport, by
/// index.
struct Agents {
    drivers: Vec<AgentDriver>,
    ports: Vec<MemoryAgent>,
}

/// Every agent's rows as they are made, also shown to the caller's `on_row`.
struct Rows<F> {
    on_row: F,
    rows: Vec<Vec<Row>>,
}

impl<F: FnMut(usize, &Row)> Rows<F> {
    fn give(&mut self, i: usize, row: &Row) -> Result<(), SinkError> {
        (self.on_row)(i, row);
        self.rows[i].push(row.clone());
        Ok(())
    }
}

impl Agents {
    /// The drivers of `engines` (index order), masked with `keys` (one pair per agent, index
    /// order; empty in the plain mode).
    fn drivers(
        scenario: &Scenario,
        engines: Vec<AgentEngine>,
        keys: Vec<KeyPair>,
    ) -> Vec<AgentDriver> {
        let stages = scenario.spec.schedule.scheme.stages() as u32;
        let mut keys = keys.into_iter();
        engines
            .into_iter()
            .map(|engine| {
                let masking = keys
                    .next()
                    .map(|keys| Masking::for_agent(scenario, engine.index(), keys));
                let dim = scenario.spec.dimension;
                AgentDriver::new(engine, dim, stages, Duration::ZERO, masking)
            })
            .collect()
    }

    /// The in-process run of `scenario`: the coordinator's end, and every agent's driver (of
    /// `engines`, masked with `keys` in the masked mode) with its end.
    fn open(
        scenario: &Scenario,
        engines: Vec<AgentEngine>,
        keys: Option<Vec<KeyPair>>,
    ) -> Result<(MemoryCoordinator, Agents), SimulateError> {
        let n = engines.len();
        let masked = scenario.spec.privacy.is_masked();
        let keys = key_pairs(masked, keys, n)?;
        let cfg = RunConfig::from_topology(RUN_ID, &scenario.topology, scenario.spec.dimension);
        let transport = Memory::new();
        let options = LinkOptions {
            key_exchange: masked,
        };
        let transport_error = |cause: MemoryError| SimulateError::Transport { cause };
        let clock = transport
            .create_coordinator(&cfg, &options)
            .map_err(transport_error)?;
        let ports = (0..n)
            .map(|i| transport.open_agent(&cfg, i, Instant::now(), &options))
            .collect::<Result<_, _>>()
            .map_err(transport_error)?;
        let drivers = Agents::drivers(scenario, engines, keys);
        Ok((clock, Agents { drivers, ports }))
    }

    /// Every driver's start-up, in index order.
    fn start<F: FnMut(usize, &Row)>(&mut self, rows: &mut Rows<F>) -> Result<(), SimulateError> {
        for (i, (driver, port)) in self.drivers.iter_mut().zip(&mut self.ports).enumerate() {
            let agent = driver.engine().id();
            driver
                .start(port, &mut |row: &Row| rows.give(i, row))
                .map_err(|source| SimulateError::Agent { agent, source })?;
        }
        Ok(())
    }

    /// Every agent carries out round `tag`, in index order; the first that fails gives its
    /// own account of the failure and the others are not stepped.
    fn step<F: FnMut(usize, &Row)>(&mut self, tag: Tag, rows: &mut Rows<F>) -> Option<Failure> {
        for (i, (driver, port)) in self.drivers.iter_mut().zip(&mut self.ports).enumerate() {
            if let Err(e) = driver.step(port, &mut |row: &Row| rows.give(i, row)) {
                return Some(Failure {
                    agent: driver.engine().id(),
                    tick: tag.k,
                    stage: tag.stage,
                    message: match e {
                        AgentError::Engine { source, .. } => source.to_string(),
                        other => other.to_string(),
                    },
                    // One process, no link: a failure here is the computation's.
                    transient: false,
                });
            }
        }
        None
    }

    /// Every agent takes the stop, as an agent process does (a masked run of no tick gives its
    /// initial row there).
    fn stop<F: FnMut(usize, &Row)>(&mut self, rows: &mut Rows<F>) -> Result<(), SimulateError> {
        for (i, (driver, port)) in self.drivers.iter_mut().zip(&mut self.ports).enumerate() {
            let agent = driver.engine().id();
            match driver.step(port, &mut |row: &Row| rows.give(i, row)) {
                Ok(Step::Stopped { .. }) => {}
                Ok(Step::Round(tag)) => return Err(SimulateError::RoundAfterStop { agent, tag }),
                Err(source) => return Err(SimulateError::Agent { agent, source }),
            }
        }
        Ok(())
    }

    fn engines(&self) -> Vec<&AgentEngine> {
        self.drivers.iter().map(AgentDriver::engine).collect()
    }
}

/// The key pairs of the masked mode (none in the plain mode), checked: one per agent.
fn key_pairs(
    masked: bool,
    keys: Option<Vec<KeyPair>>,
    n: usize,
) -> Result<Vec<KeyPair>, SimulateError> {
    match (masked, keys) {
        (false, _) => Ok(Vec::new()),
        (true, Some(keys)) if keys.len() == n => Ok(keys),
        (true, keys) => Err(SimulateError::Keys {
            expected: n,
            got: keys.map_or(0, |k| k.len()),
        }),
    }
}

fn run_scheduled(
    scenario: &Scenario,
    privates: &[PrivateSpec],
    schedule: &Schedule,
    keys: Option<Vec<KeyPair>>,
    on_row: impl FnMut(usize, &Row),
    mut after_tick: impl FnMut(&[&AgentEngine]),
) -> Result<(Simulation, Vec<AgentEngine>), SimulateError> {
    let engines = build_engines(scenario, privates)?;
    let n = engines.len();
    let (mut clock, mut agents) = Agents::open(scenario, engines, keys)?;
    let mut rows = Rows {
        on_row,
        rows: vec![Vec::new(); n],
    };
    agents.start(&mut rows)?;
    let stages = scenario.spec.schedule.scheme.stages() as u32;
    let plan = ClockPlan {
        schedule,
        stages,
        connect_timeout: Duration::ZERO,
        stage_timeout: Duration::ZERO,
        // On one thread an agent cannot wait for a neighbour's stage, so the simulator drives
        // stage by stage; the per-tick protocol computes the same values in the same order.
        protocol: dptco_wire::protocol::Protocol::PerStage,
        agent_ids: scenario.topology.agents(),
        pace: dptco_wire::pace::Pace::AsFast,
        on_late: dptco_wire::pace::LatePolicy::Report,
        checkpoints: None,
        resume: None,
    };
    // The agent's own account of a failure says more than the report the clock received.
    let mut agent_failure: Option<Failure> = None;
    let outcome = drive::run_clock(
        &mut clock,
        &plan,
        |_, _| {},
        |tag| {
            if agent_failure.is_some() {
                return;
            }
            agent_failure = agents.step(tag, &mut rows);
            if agent_failure.is_none() && tag.ends_tick(stages) {
                after_tick(&agents.engines());
            }
        },
    )
    .map_err(|cause| SimulateError::Clock { cause })?;
    if outcome.failure.is_none() {
        agents.stop(&mut rows)?;
    }
    let sim = Simulation {
        rows: rows.rows,
        ticks: outcome.ticks,
        rounds: outcome.rounds,
        accepted_steps: outcome.accepted_steps,
        rejected_steps: outcome.rejected_steps,
        peak_u: agents.drivers.iter().map(|d| d.engine().peak_u()).collect(),
        wall_seconds: outcome.wall_seconds,
        failure: outcome.failure.map(|f| agent_failure.unwrap_or(f)),
        timings: outcome.timings,
    };
    let engines = agents.drivers.into_iter().map(AgentDriver::into_engine);
    Ok((sim, engines.collect()))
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
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let dir = std::env::temp_dir().join(format!("dptco-sim-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        copy_dir(&root.join("scenarios/quadratic-ring6"), &dir);
        let text = std::fs::read_to_string(dir.join("scenario.toml")).unwrap();
        let topo = root.join("topologies/ring6.toml").canonicalize().unwrap();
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
        let sim = run(&scenario, &privates, None, |_, _| {}).unwrap();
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
            assert!(
                rows.last().unwrap().t <= scenario.schedule().ticks[failure.tick as usize].t_next
            );
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// The masked mode refuses to run without a key pair for every agent.
    #[test]
    fn the_masked_mode_needs_every_key() {
        let dir = scratch_scenario("keys");
        let text = std::fs::read_to_string(dir.join("scenario.toml")).unwrap();
        std::fs::write(
            dir.join("scenario.toml"),
            format!("{text}\n[privacy]\nmode = \"masked\"\n"),
        )
        .unwrap();
        let scenario = Scenario::load(&dir, &Overrides::default()).unwrap();
        let privates = scenario.load_all_private().unwrap();
        let err = run(&scenario, &privates, None, |_, _| {}).unwrap_err();
        assert!(
            matches!(
                err,
                SimulateError::Keys {
                    expected: 6,
                    got: 0
                }
            ),
            "{err}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
