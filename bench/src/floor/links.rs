//! The floor over the runtime's own transport: [`CoordinatorLink`] and [`AgentLink`] with their
//! start-up handshake, round tags, liveness checks and observer slots, but without the engine,
//! the trajectory files and the logging of the `agent` and `coordinator` binaries.

use super::{Plan, Spawn, WAIT};
use crate::procs::Memory;
use anyhow::{Context, Result};
use dptco_iox::ipc::{self, AgentLink, CoordinatorLink, RunConfig};
use dptco_protocol::wire::{Done, Tick, TickKind};
use std::time::{Duration, Instant};

fn run_config(plan: &Plan) -> RunConfig {
    RunConfig {
        run_id: plan.run.clone(),
        n_agents: plan.n(),
        dim: plan.dim,
        neighbours: plan.neighbours.clone(),
    }
}

/// Coordinator side; returns the wall time of the timed rounds and the agents' memory.
pub fn coordinator(plan: &Plan, spawn: Spawn) -> Result<(Duration, Vec<Memory>)> {
    let cfg = run_config(plan);
    let mut link = CoordinatorLink::create(&cfg).context("cannot create the run's services")?;
    let agents = spawn()?;
    link.wait_all_ready(Instant::now() + WAIT)?;
    let start = Instant::now();
    for k in 0..plan.rounds {
        link.broadcast(&Tick {
            kind: TickKind::Run as u32,
            k,
            ..Tick::default()
        })?;
        link.wait_round(k, 0, Instant::now() + WAIT)?;
    }
    let wall = start.elapsed();
    let memory = agents.memory();
    link.stop()?;
    agents.wait()?;
    drop(link);
    ipc::cleanup_run(&plan.run)?;
    Ok((wall, memory))
}

/// Agent side.
pub fn agent(plan: &Plan, index: usize) -> Result<()> {
    let cfg = run_config(plan);
    let mut link = AgentLink::open(&cfg, index, Instant::now() + WAIT)?;
    let own = plan.value_of(index);
    link.publish_estimate(0, 0, &own)?;
    link.announce_ready()?;
    let mut inputs = vec![vec![0.0; plan.dim]; plan.neighbours[index].len()];
    loop {
        let tick = link.wait_tick(Instant::now() + WAIT)?;
        if tick.kind() == Some(TickKind::Stop) {
            return Ok(());
        }
        link.read_neighbours(tick.k, tick.stage, &mut inputs)?;
        link.publish_estimate(tick.k + 1, 0, &own)?;
        link.report_done(tick.k, tick.stage, Done::STATUS_OK)?;
    }
}
