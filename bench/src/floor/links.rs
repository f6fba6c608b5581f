//! The floor over the runtime's own transport: [`CoordinatorLink`] and [`AgentLink`] with their
//! start-up handshake, round tags, liveness checks and observer slots, but without the engine,
//! the trajectory files and the logging of the `agent` and `coordinator` binaries.

use super::{Plan, Spawn, WAIT};
use crate::procs::Memory;
use anyhow::{Context, Result};
use dptco_engine::clock::Tick;
use dptco_iox::{AgentLink, CoordinatorLink};
use dptco_protocol::transport::{AgentPort, Command, CoordinatorPort, RunConfig};
use dptco_wire::message::Done;
use dptco_wire::tag::Tag;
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
        link.broadcast(
            &Tick {
                k,
                ..Tick::default()
            },
            0,
        )?;
        link.wait_round(Tag::new(k, 0), Instant::now() + WAIT)?;
    }
    let wall = start.elapsed();
    let memory = agents.memory();
    link.stop()?;
    agents.wait()?;
    drop(link);
    dptco_iox::cleanup_run(&plan.run)?;
    Ok((wall, memory))
}

/// Agent side.
pub fn agent(plan: &Plan, index: usize) -> Result<()> {
    let cfg = run_config(plan);
    let mut link = AgentLink::open(&cfg, index, Instant::now() + WAIT)?;
    let own = plan.value_of(index);
    link.publish_estimate(Tag::START, &own)?;
    link.announce_ready()?;
    let mut inputs = vec![vec![0.0; plan.dim]; plan.neighbours[index].len()];
    loop {
        let Command::Round { tick, stage } = link.wait_tick(Instant::now() + WAIT)? else {
            return Ok(());
        };
        let tag = Tag::new(tick.k, stage);
        link.read_neighbours(tag, &mut inputs)?;
        link.publish_estimate(Tag::new(tick.k + 1, 0), &own)?;
        link.report_done(tag, Done::STATUS_OK, 0.0)?;
    }
}
