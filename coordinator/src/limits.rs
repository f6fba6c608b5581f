//! Pre-flight check of the operating-system limits a run needs, done before any process of
//! the run starts.
//!
//! The coordinator process keeps a file descriptor for every iceoryx2 shared-memory segment,
//! connection and event socket of the run: about 7 per agent (measured: 66 open files with 6
//! agents, 304 with 40). With the common default soft limit of 1024 open files a run of some
//! 140 agents would fail half-started, so the launcher raises its soft `RLIMIT_NOFILE` (which
//! every process of the run inherits) up to the hard limit when needed, and refuses the run as
//! bad input, naming the topology file and its `agents`, when even the hard limit is too low.

use dptco_formats::scenario::{Scenario, ScenarioError};

/// Open files the coordinator needs per agent, with a margin over the measured 7.
const FILES_PER_AGENT: u64 = 8;
/// Open files a run's process needs whatever the number of agents, with a margin.
const FILES_BASE: u64 = 64;

/// Open files the coordinator of a run with `n` agents needs (the launcher and the agents
/// need fewer).
pub fn open_files_needed(n: usize) -> u64 {
    FILES_BASE + FILES_PER_AGENT * n as u64
}

/// Makes sure this process, and so every process it starts, may open the files a run of
/// `scenario` needs: raises the soft `RLIMIT_NOFILE` if it is too low and the hard limit
/// allows; otherwise fails with a [`ScenarioError`] (exit code 2) naming the topology file.
pub fn ensure_open_files(scenario: &Scenario) -> Result<(), ScenarioError> {
    let n = scenario.topology.n();
    let needed = open_files_needed(n);
    let limit = match dptco_os::limits::open_file_limit() {
        Ok(limit) => limit,
        Err(e) => {
            tracing::warn!("cannot read the open-file limit: {e}");
            return Ok(());
        }
    };
    let shown = |v: Option<u64>| v.map_or("unlimited".to_string(), |v| v.to_string());
    let Some(soft) = limit.soft.filter(|&soft| soft < needed) else {
        return Ok(());
    };
    if limit.hard.is_some_and(|hard| hard < needed) {
        return Err(ScenarioError::Invalid {
            file: scenario.topology_file.clone(),
            field: "agents".into(),
            problem: format!(
                "{n} agents need about {needed} open files in the coordinator process, but the \
                 open-file limit (RLIMIT_NOFILE, `ulimit -n`) is {soft} (hard limit {}): raise it \
                 or use fewer agents",
                shown(limit.hard)
            ),
        });
    }
    match dptco_os::limits::set_soft_open_file_limit(needed) {
        Err(e) => tracing::warn!("cannot raise the open-file limit from {soft} to {needed}: {e}"),
        Ok(()) => tracing::debug!(from = soft, to = needed, "raised the open-file limit"),
    }
    Ok(())
}
