//! Floors of a lockstep round: the runtime's process structure and exchange pattern with no
//! mathematics in the loop.
//!
//! A run is one coordinator process and `N` agent processes, exactly as in the runtime. After
//! a start-up barrier every round is: the coordinator sends a tick to every agent and wakes
//! it; every agent reads the sample each of its graph neighbours published in the previous
//! round, publishes its own sample (a vector of the run's dimension, tagged with the round)
//! and reports done to the coordinator; the coordinator waits for all `N` reports. Nothing is
//! computed: the agents publish constant vectors.
//!
//! Transports ([`Transport`]):
//!
//! * [`iox`]: a minimal iceoryx2 program with the runtime's services (clock pub/sub + event,
//!   done pub/sub + event, one estimate pub/sub per agent) and no liveness checks, tag
//!   bookkeeping or observer slots: the transport's own limit. `iox-threadsafe` uses the
//!   thread-safe service variant the runtime uses; `iox-poll` waits as the runtime's
//!   transport does (`ppoll` on the listener's socket, then a non-blocking take) instead of
//!   with iceoryx2's `Listener::timed_wait`.
//! * [`links`]: the runtime's own transport, [`dptco_iox::CoordinatorLink`] and
//!   [`dptco_iox::AgentLink`], driven without the engine, the trajectory files or the
//!   logging: what the runtime's transport layer costs on top of iceoryx2.
//! * [`uds`]: the same processes and pattern over plain Unix domain stream sockets with
//!   blocking reads, what a user might write instead of iceoryx2.
//! * [`handoff`]: no exchange at all, only the `N + 1` wake-ups of a round passed along a
//!   ring of FIFOs: the least any lockstep round of these processes can cost.
//!
//! Every wait blocks in the kernel (an iceoryx2 listener or a socket read); nothing spins.

pub mod handoff;
pub mod iox;
pub mod links;
pub mod uds;

use anyhow::{bail, Context, Result};
use clap::ValueEnum;
use dptco_os::placement::Placement;
use dptco_os::sched::{self, Scheduling};
use dptco_protocol::transport::RunConfig;
use serde::{Deserialize, Serialize};
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use crate::procs::{self, Memory};
use iceoryx2::service::{ipc, ipc_threadsafe};
use iox::Wait;

/// The directory of a floor run's sockets or FIFOs, `<tmp>/dptco-rf-<run>`.
pub fn run_dir(run: &str) -> PathBuf {
    std::env::temp_dir().join(format!("dptco-rf-{run}"))
}

/// A floor run's directory, made empty by [`RunDir::create`] and removed when dropped.
pub struct RunDir(PathBuf);

impl RunDir {
    /// Creates an empty [`run_dir`] for `run`, removing what a previous run left there.
    pub fn create(run: &str) -> Result<RunDir> {
        let dir = run_dir(run);
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create {}", dir.display()))?;
        Ok(RunDir(dir))
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for RunDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Longest a single wait of a floor program may take before it gives up (a peer died).
pub const WAIT: Duration = Duration::from_secs(30);

/// Which transport a floor program uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Transport {
    /// Raw iceoryx2, `ipc::Service` (single-threaded ports).
    Iox,
    /// Raw iceoryx2, `ipc_threadsafe::Service` (the variant the runtime uses).
    IoxThreadsafe,
    /// Raw iceoryx2, `ipc::Service`, waiting with `ppoll` on the listener's socket and then
    /// taking the notifications without blocking.
    IoxPoll,
    /// The runtime's transport links without the engine.
    Links,
    /// Unix domain stream sockets.
    Uds,
    /// No exchange: one wake-up per process per round along a ring of FIFOs.
    Handoff,
}

impl Transport {
    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Iox => "iox",
            Self::IoxThreadsafe => "iox-threadsafe",
            Self::IoxPoll => "iox-poll",
            Self::Links => "links",
            Self::Uds => "uds",
            Self::Handoff => "handoff",
        }
    }
}

/// What a floor run does.
#[derive(Debug, Clone)]
pub struct Plan {
    /// Run id (names the iceoryx2 domain or the socket directory).
    pub run: String,
    /// Topology file the neighbour lists come from.
    pub topology: PathBuf,
    /// `neighbours[i]`: the agents whose samples agent `i` reads.
    pub neighbours: Vec<Vec<usize>>,
    /// Length of every agent's sample vector.
    pub dim: usize,
    /// Rounds to time.
    pub rounds: u64,
}

impl Plan {
    /// A plan for the graph in `topology`.
    pub fn new(run: String, topology: &Path, dim: usize, rounds: u64) -> Result<Plan> {
        let topo = dptco_formats::topology::load(topology)?;
        let neighbours = RunConfig::from_topology(&run, &topo, dim).neighbours;
        Ok(Plan {
            run,
            topology: topology.to_path_buf(),
            neighbours,
            dim,
            rounds,
        })
    }

    /// Number of agents.
    pub fn n(&self) -> usize {
        self.neighbours.len()
    }

    /// Number of agents that read agent `j`'s samples.
    pub fn readers_of(&self, j: usize) -> usize {
        self.neighbours.iter().filter(|l| l.contains(&j)).count()
    }

    /// The constant sample agent `i` publishes.
    pub fn value_of(&self, i: usize) -> Vec<f64> {
        (0..self.dim).map(|d| (i * self.dim + d) as f64).collect()
    }
}

/// What a floor run measured.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Outcome {
    /// Transport used.
    pub transport: Transport,
    /// Placement of the processes.
    pub placement: String,
    /// Scheduling policy of the processes.
    pub scheduling: String,
    /// Number of agents.
    pub agents: usize,
    /// Number of directed neighbour links (sum of the degrees).
    pub links: usize,
    /// Rounds timed.
    pub rounds: u64,
    /// Wall time of the timed rounds (after the start-up barrier, before the stop).
    pub wall_seconds: f64,
    /// `1e6 wall_seconds / rounds`.
    pub us_per_round: f64,
    /// Memory of every agent process, read just before the stop.
    pub agent_memory: Vec<Memory>,
}

/// The agent processes of a floor run.
pub struct Agents {
    children: Vec<Child>,
}

impl Agents {
    /// Starts agent `i` for every `i` as `<this executable> agent ...`, each on the core of
    /// `cpus` that `placement` gives its slot (`1 + i`; the coordinator is slot 0).
    pub fn spawn(
        transport: Transport,
        plan: &Plan,
        placement: Placement,
        scheduling: Scheduling,
        cpus: &[usize],
    ) -> Result<Agents> {
        let exe = std::env::current_exe().context("cannot locate this executable")?;
        let mut agents = Agents {
            children: Vec::new(),
        };
        for i in 0..plan.n() {
            let args: Vec<OsString> = vec![
                "agent".into(),
                "--transport".into(),
                transport.name().into(),
                "--topology".into(),
                plan.topology.clone().into(),
                "--dim".into(),
                plan.dim.to_string().into(),
                "--run".into(),
                plan.run.clone().into(),
                "--index".into(),
                i.to_string().into(),
            ];
            let mut command = Command::new(&exe);
            command.args(args).stdin(Stdio::null());
            let cpu: Vec<usize> = placement.cpu_for(cpus, 1 + i).into_iter().collect();
            sched::prepare_command(&mut command, &cpu, Some(scheduling))?;
            let child = command
                .spawn()
                .with_context(|| format!("cannot start agent {i}"))?;
            agents.children.push(child);
        }
        Ok(agents)
    }

    /// Memory of every agent process now.
    pub fn memory(&self) -> Vec<Memory> {
        self.children
            .iter()
            .map(|c| procs::memory(c.id()).unwrap_or_default())
            .collect()
    }

    /// Waits for every agent to exit; fails if one failed.
    pub fn wait(mut self) -> Result<()> {
        let mut failed = Vec::new();
        for (i, child) in self.children.iter_mut().enumerate() {
            let status = child.wait()?;
            if !status.success() {
                failed.push(format!("agent {i}: {status}"));
            }
        }
        self.children.clear();
        if !failed.is_empty() {
            bail!("agents failed: {}", failed.join(", "));
        }
        Ok(())
    }
}

impl Drop for Agents {
    fn drop(&mut self) {
        for child in &mut self.children {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// Runs the coordinator of a floor run: pins this process to slot 0 of `placement`, gives it
/// and the agents the policy `scheduling`, sets up the transport, starts the agents, times
/// `plan.rounds` rounds and stops the agents.
pub fn run_coordinator(
    transport: Transport,
    plan: &Plan,
    placement: Placement,
    scheduling: Scheduling,
) -> Result<Outcome> {
    let placement = placement.resolve(plan.n());
    // The cores are read before this process pins itself, which narrows its own mask.
    let cpus = sched::run_cpus()?;
    if let Some(cpu) = placement.cpu_for(&cpus, 0) {
        sched::pin_self(cpu)?;
    }
    sched::schedule_self(scheduling)?;
    let spawn = || Agents::spawn(transport, plan, placement, scheduling, &cpus);
    let (wall, agent_memory) = match transport {
        Transport::Iox => iox::coordinator::<ipc::Service>(plan, Wait::Listener, &spawn)?,
        Transport::IoxThreadsafe => {
            iox::coordinator::<ipc_threadsafe::Service>(plan, Wait::Listener, &spawn)?
        }
        Transport::IoxPoll => iox::coordinator::<ipc::Service>(plan, Wait::Poll, &spawn)?,
        Transport::Links => links::coordinator(plan, &spawn)?,
        Transport::Uds => uds::coordinator(plan, &spawn)?,
        Transport::Handoff => handoff::coordinator(plan, &spawn)?,
    };
    let wall_seconds = wall.as_secs_f64();
    Ok(Outcome {
        transport,
        placement: placement.name().to_owned(),
        scheduling: scheduling.name().to_owned(),
        agents: plan.n(),
        links: plan.neighbours.iter().map(Vec::len).sum(),
        rounds: plan.rounds,
        wall_seconds,
        us_per_round: 1e6 * wall_seconds / plan.rounds.max(1) as f64,
        agent_memory,
    })
}

/// Runs agent `index` of a floor run until the coordinator stops it.
pub fn run_agent(transport: Transport, plan: &Plan, index: usize) -> Result<()> {
    match transport {
        Transport::Iox => iox::agent::<ipc::Service>(plan, Wait::Listener, index),
        Transport::IoxThreadsafe => {
            iox::agent::<ipc_threadsafe::Service>(plan, Wait::Listener, index)
        }
        Transport::IoxPoll => iox::agent::<ipc::Service>(plan, Wait::Poll, index),
        Transport::Links => links::agent(plan, index),
        Transport::Uds => uds::agent(plan, index),
        Transport::Handoff => handoff::agent(plan, index),
    }
}

/// A coordinator's way to start the agents once its transport is set up.
pub type Spawn<'a> = &'a dyn Fn() -> Result<Agents>;
