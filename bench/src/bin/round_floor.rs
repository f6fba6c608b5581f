//! `round-floor`: the runtime's process structure and round pattern with no mathematics, over
//! raw iceoryx2, the runtime's transport links, or Unix domain sockets (see
//! `dptco_bench::floor`).
//!
//! `round-floor run --transport iox --topology topologies/ring6.toml --rounds 8000` starts the
//! agents, times the rounds and prints one JSON object (`us_per_round`, `wall_seconds`, the
//! agents' memory, ...) on stdout. `round-floor agent ...` is one agent; `run` starts them.

use anyhow::Result;
use clap::{Parser, Subcommand};
use dptco_bench::floor::{self, Plan, Transport};
use dptco_os::placement::Placement;
use dptco_os::sched::Scheduling;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, Parser)]
#[command(name = "round-floor", about)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Be the coordinator: start the agents, time the rounds, print the result as JSON.
    Run {
        /// Transport.
        #[arg(long, value_enum)]
        transport: Transport,
        /// Topology file (the graph of who reads whom).
        #[arg(long)]
        topology: PathBuf,
        /// Rounds to time.
        #[arg(long)]
        rounds: u64,
        /// Length of each agent's sample vector.
        #[arg(long, default_value_t = 2)]
        dim: usize,
        /// Which cores the processes run on.
        #[arg(long, default_value_t = Placement::default())]
        placement: Placement,
        /// Kernel scheduling policy of the processes.
        #[arg(long, default_value_t = Scheduling::default())]
        scheduling: Scheduling,
        /// Run id (default: derived from the process id and the clock).
        #[arg(long)]
        run: Option<String>,
    },
    /// Be one agent of a run (started by `run`).
    Agent {
        /// Transport.
        #[arg(long, value_enum)]
        transport: Transport,
        /// Topology file.
        #[arg(long)]
        topology: PathBuf,
        /// Length of each agent's sample vector.
        #[arg(long)]
        dim: usize,
        /// Run id.
        #[arg(long)]
        run: String,
        /// This agent's index.
        #[arg(long)]
        index: usize,
    },
}

fn default_run_id() -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    format!("rf{}-{:x}", std::process::id(), nanos)
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("round-floor: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Cmd::Run {
            transport,
            topology,
            rounds,
            dim,
            placement,
            scheduling,
            run,
        } => {
            let plan = Plan::new(run.unwrap_or_else(default_run_id), &topology, dim, rounds)?;
            let outcome = floor::run_coordinator(transport, &plan, placement, scheduling)?;
            println!("{}", serde_json::to_string(&outcome)?);
            Ok(())
        }
        Cmd::Agent {
            transport,
            topology,
            dim,
            run,
            index,
        } => {
            // The agent reads the same topology file; the coordinator validated it.
            let plan = Plan::new(run, &topology, dim, 0)?;
            floor::run_agent(transport, &plan, index)
        }
    }
}
