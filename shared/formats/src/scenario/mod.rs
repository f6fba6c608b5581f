//! Scenario files: the public part (`scenario.toml`) and one private file per agent.
//!
//! ```text
//! scenarios/<name>/scenario.toml       public: topology, T, t0, dimension, gains, schedule, end
//! scenarios/<name>/private/agent-<id>.toml   private to agent <id>: objective, p0, plant, controller
//! ```
//!
//! The coordinator reads only the public file. Agent `i` reads the public file and its own
//! private file, nothing else. Only the after-run analysis (`summary`) reads every private file.
//! Every error names the file, the field and what is wrong.
//!
//! - `spec`: the serde types of both files, with their defaults;
//! - `load`: reading the files, the command-line [`Overrides`], the private files' listing;
//! - `validate`: the checks of the public and the private files, one concern each;
//! - `schedule`: the natural clock, `t_end` and the tick schedule with the hold phase's ticks;
//! - `error`: [`ScenarioError`].
//!
//! [`Scenario::agent_params`] is the one place that turns the files into the engine's plain
//! values.

pub(crate) mod error;
mod load;
mod schedule;
mod spec;
mod validate;

#[cfg(test)]
mod tests;

pub use error::{AgentsDiffer, ScenarioError};
pub use load::{parse_public, Overrides};
pub use spec::{
    EndPolicy, EndSpec, Gains, GeneratorInit, PrivateSpec, PublicSpec, RuntimeSpec, ScheduleSpec,
    TrackingSpec, DEFAULT_CHECKPOINT_EVERY, DEFAULT_STEP_RTOL, MIN_STEP_RTOL,
};

use crate::topology::Topology;
use dptco_engine::engine::AgentParams;
use dptco_engine::stiff::StiffOptions;
use error::invalid;
use std::path::PathBuf;

/// Name of the public scenario file inside a scenario directory.
pub const PUBLIC_FILE: &str = "scenario.toml";

/// The longest tick schedule a scenario may ask for (`schedule.max_step` against the span to
/// `t_end`). The coordinator holds the whole schedule in memory (48 bytes a tick) and a run
/// takes some 0.3 ms a tick, so longer schedules are refused before anything starts instead of
/// exhausting memory.
pub const MAX_TICKS: usize = 10_000_000;

/// A loaded and validated public scenario with its topology.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// The scenario directory.
    pub dir: PathBuf,
    /// The public file's path.
    pub file: PathBuf,
    /// The public fields (after overrides).
    pub spec: PublicSpec,
    /// The topology file actually used.
    pub topology_file: PathBuf,
    /// The validated topology.
    pub topology: Topology,
}

impl Scenario {
    /// The plain parameter values of agent `private.id`'s engine: its private file, its place
    /// in the topology and the public gains, clock and tolerances.
    pub fn agent_params(&self, private: &PrivateSpec) -> Result<AgentParams, ScenarioError> {
        let index = self.topology.index_of(private.id).ok_or_else(|| {
            invalid(
                &self.private_file(private.id),
                "id",
                format!("agent {} is not in the topology", private.id),
            )
        })?;
        Ok(AgentParams {
            id: private.id,
            index,
            neighbours: self.topology.neighbours(index).to_vec(),
            scheme: self.spec.schedule.scheme,
            objective: private.objective.clone(),
            varpi0: private.generator.varpi0.clone(),
            p0: private.generator.p0.clone(),
            plant: private.plant.clone(),
            controller: private.controller.clone(),
            loop_gains: self.spec.gains.loop_gains(),
            clock: self.clock(),
            t0: self.spec.t0,
            hold_from: self.hold_from().map(|(t, _)| t),
            stiff: StiffOptions {
                rtol: self.spec.tracking.rtol.into(),
                atol: self.spec.tracking.atol.into(),
                ..StiffOptions::default()
            },
            step_tolerance: self.spec.schedule.step_tolerance(),
        })
    }

    /// Path of agent `id`'s private file.
    pub fn private_file(&self, id: u32) -> PathBuf {
        self.dir
            .join(&self.spec.private_dir)
            .join(format!("agent-{id}.toml"))
    }

    /// The directory of the private files.
    pub fn private_dir(&self) -> PathBuf {
        self.dir.join(&self.spec.private_dir)
    }
}
