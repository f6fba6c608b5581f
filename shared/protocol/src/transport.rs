//! The seam between the round protocol and a transport.
//!
//! A transport moves four kinds of message: the coordinator's ticks to every agent, each
//! agent's estimate to the agents that list it as a neighbour, each agent's done reports to the
//! coordinator, and (masked privacy mode) each agent's public key to its neighbours. It also
//! detects dead peers and enforces deadlines. Everything else (which round comes next, what an
//! agent computes, how a failure is described) is the protocol's, written once in
//! [`crate::drive`] against the traits here.
//!
//! Implementations: `dptco-iox` (iceoryx2 shared memory, one host) and [`crate::memory`] (one
//! process, for the simulator and for tests of the protocol itself).

use dptco_engine::clock::Tick;
use dptco_formats::topology::Topology;
use dptco_wire::tag::Tag;
use std::collections::HashSet;
use std::time::Instant;
use thiserror::Error;

/// Length of a public key of the masked mode, in bytes.
pub const KEY_LEN: usize = 32;

/// Longest run id: run ids name shared-memory files and network keys.
pub const MAX_RUN_ID_LEN: usize = 32;

/// A [`RunConfig`] that cannot describe a run.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ConfigError {
    /// The run id is not 1 to [`MAX_RUN_ID_LEN`] characters from `[A-Za-z0-9_-]`.
    #[error(
        "invalid run id {run_id:?}: expected 1 to {MAX_RUN_ID_LEN} characters from [A-Za-z0-9_-]"
    )]
    InvalidRunId {
        /// The rejected run id.
        run_id: String,
    },
    /// The shape of the run is inconsistent.
    #[error("invalid run configuration: {0}")]
    Inconsistent(String),
}

/// Checks that `run_id` is 1 to [`MAX_RUN_ID_LEN`] characters from `[A-Za-z0-9_-]`.
pub fn validate_run_id(run_id: &str) -> Result<(), ConfigError> {
    let ok = !run_id.is_empty()
        && run_id.len() <= MAX_RUN_ID_LEN
        && run_id
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if ok {
        Ok(())
    } else {
        Err(ConfigError::InvalidRunId {
            run_id: run_id.to_owned(),
        })
    }
}

/// Shape of a run: who takes part and who reads whom.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunConfig {
    /// Run id, 1 to [`MAX_RUN_ID_LEN`] characters from `[A-Za-z0-9_-]`.
    pub run_id: String,
    /// Number of agents `N`; agents are indexed `0..N`.
    pub n_agents: usize,
    /// Dimension `m` of every estimate vector.
    pub dim: usize,
    /// `neighbours[i]` lists the agents whose estimates agent `i` reads.
    pub neighbours: Vec<Vec<usize>>,
}

impl RunConfig {
    /// The run of `topology` with estimates of dimension `dim`: every agent reads its graph
    /// neighbours, in the topology's order (the order the engine takes their values in).
    pub fn from_topology(run_id: &str, topology: &Topology, dim: usize) -> Self {
        RunConfig {
            run_id: run_id.to_owned(),
            n_agents: topology.n(),
            dim,
            neighbours: (0..topology.n())
                .map(|i| topology.neighbours(i).iter().map(|(j, _)| *j).collect())
                .collect(),
        }
    }

    /// Checks the run id and that `neighbours` has one entry per agent, with indices in range,
    /// no self-loops and no duplicates.
    pub fn validate(&self) -> Result<(), ConfigError> {
        validate_run_id(&self.run_id)?;
        let invalid = |msg: String| Err(ConfigError::Inconsistent(msg));
        if self.n_agents == 0 || self.n_agents > u32::MAX as usize {
            return invalid(format!("n_agents = {} is out of range", self.n_agents));
        }
        if self.dim == 0 {
            return invalid("dim must be at least 1".into());
        }
        if self.neighbours.len() != self.n_agents {
            return invalid(format!(
                "neighbours has {} entries for {} agents",
                self.neighbours.len(),
                self.n_agents
            ));
        }
        for (i, list) in self.neighbours.iter().enumerate() {
            let mut seen = HashSet::new();
            for &j in list {
                if j >= self.n_agents {
                    return invalid(format!("agent {i} lists unknown neighbour {j}"));
                }
                if j == i {
                    return invalid(format!("agent {i} lists itself as neighbour"));
                }
                if !seen.insert(j) {
                    return invalid(format!("agent {i} lists neighbour {j} twice"));
                }
            }
        }
        Ok(())
    }

    /// Number of agents that read the estimates of agent `j`.
    pub fn readers_of(&self, j: usize) -> usize {
        self.neighbours.iter().filter(|l| l.contains(&j)).count()
    }
}

/// Optional parts of a run's transport; every process of a run must use the same options.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LinkOptions {
    /// Carry one public key per agent to its neighbours before the first tick (the masked
    /// privacy mode).
    pub key_exchange: bool,
}

/// The error of a deadline that found `missing` agents without a report: those that did not
/// say they were waiting for a neighbour ([`AgentPort::report_waiting`]; `waiting[i]`) hold
/// the others up and are named; those that did are listed apart. If every missing agent
/// waited, all are named.
pub fn deadline_missed<E>(
    missing: impl IntoIterator<Item = usize>,
    waiting: &[bool],
) -> RoundError<E> {
    let waits = |a: &usize| waiting.get(*a).copied().unwrap_or(false);
    let (waited, agents): (Vec<usize>, Vec<usize>) = missing.into_iter().partition(waits);
    if agents.is_empty() {
        RoundError::Timeout {
            agents: waited,
            waiting: Vec::new(),
        }
    } else {
        RoundError::Timeout {
            agents,
            waiting: waited,
        }
    }
}

/// Failure of a coordinator wait ([`CoordinatorPort::wait_all_ready`],
/// [`CoordinatorPort::wait_round`]). Agents are named by their index.
#[derive(Debug, Error)]
pub enum RoundError<E> {
    /// The agent's process died (or left the run) before reporting.
    #[error("agent {agent} is dead")]
    Dead {
        /// Agent index.
        agent: usize,
    },
    /// The agent left the run before reporting: over a network, its session closed or its
    /// lease expired, so its process died or hung, or its host became unreachable.
    #[error("agent {agent} left the run")]
    Lost {
        /// Agent index.
        agent: usize,
    },
    /// The deadline passed before these agents reported.
    #[error("timed out waiting for agents {agents:?}")]
    Timeout {
        /// Indices of the agents that did not report (and, under the per-tick protocol, did
        /// not say they were waiting for a neighbour).
        agents: Vec<usize>,
        /// Indices of the agents that did not report because they were waiting for a
        /// neighbour's estimate (per-tick protocol).
        waiting: Vec<usize>,
    },
    /// The agent reported a non-zero status ([`dptco_wire::message::Done`]'s status codes).
    #[error("agent {agent} reported status {status}")]
    Reported {
        /// Agent index.
        agent: usize,
        /// Status code sent by the agent.
        status: u32,
    },
    /// The transport itself failed.
    #[error(transparent)]
    Transport(E),
}

impl<E> RoundError<E> {
    /// The agent index the error names first, if any.
    pub fn agent(&self) -> Option<usize> {
        match self {
            RoundError::Dead { agent }
            | RoundError::Lost { agent }
            | RoundError::Reported { agent, .. } => Some(*agent),
            RoundError::Timeout { agents, .. } => agents.first().copied(),
            RoundError::Transport(_) => None,
        }
    }
}

/// The larger of two error norms, NaN if either is (a non-finite estimate must reject the
/// step): how a coordinator folds the agents' reports, in any order, to the same value.
pub fn worst_norm(worst: f64, norm: f64) -> f64 {
    if worst.is_nan() || norm.is_nan() {
        f64::NAN
    } else {
        worst.max(norm)
    }
}

/// What the clock asks an agent to do next.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// Compute stage `stage` of `tick`: the round `(tick.k, stage)`.
    Round {
        /// The tick.
        tick: Tick,
        /// The stage within it.
        stage: u32,
    },
    /// Compute every stage of `tick` (the per-tick protocol): stage `j` once every
    /// neighbour's estimate tagged `(tick.k, j)` is in; report once, tagged with the last
    /// stage.
    Tick {
        /// The tick.
        tick: Tick,
    },
    /// The run ended normally after tick `k`.
    Stop {
        /// Last tick of the run.
        k: u64,
    },
}

/// The coordinator's end of a run: ticks out, done reports in. Created by
/// [`Transport::create_coordinator`] before any agent opens its end.
pub trait CoordinatorPort {
    /// The transport's failure type.
    type Error: std::error::Error + Send + Sync + 'static;

    /// Completes the start-up handshake: returns once every agent is connected, has published
    /// its initial estimate (and key) and waits for the first tick.
    fn wait_all_ready(&mut self, deadline: Instant) -> Result<(), RoundError<Self::Error>>;

    /// Sends round `(tick.k, stage)` to every agent.
    fn broadcast(&mut self, tick: &Tick, stage: u32) -> Result<(), Self::Error>;

    /// Sends every stage of `tick` to every agent at once (the per-tick protocol): agents
    /// chain the stages among themselves and report once, tagged `(tick.k, last_stage)`.
    fn broadcast_tick(&mut self, tick: &Tick, last_stage: u32) -> Result<(), Self::Error>;

    /// Returns once every agent reported round `tag`, or fails naming an agent that reported
    /// an error, died or missed `deadline`. At the deadline, agents that said they were
    /// waiting for a neighbour ([`AgentPort::report_waiting`]) are named after those that
    /// did not. Returns the largest error norm the reports carry ([`worst_norm`] over
    /// [`dptco_wire::message::Done::error_norm`]; 0 outside error-controlled ticks).
    fn wait_round(&mut self, tag: Tag, deadline: Instant) -> Result<f64, RoundError<Self::Error>>;

    /// Ends the run normally: every agent's next [`AgentPort::wait_tick`] returns
    /// [`Command::Stop`].
    fn stop(&mut self) -> Result<(), Self::Error>;

    /// Ends the run abnormally: every agent's next [`AgentPort::wait_tick`] fails.
    fn abort(&mut self) -> Result<(), Self::Error>;
}

/// One agent's end of a run. Opened by [`Transport::open_agent`], which returns once the
/// coordinator has seen every agent connected, so nothing published afterwards is missed.
pub trait AgentPort {
    /// The transport's failure type.
    type Error: std::error::Error + Send + Sync + 'static;

    /// Masked mode: sends this agent's public key to its neighbours, once, before
    /// [`Self::announce_ready`].
    fn publish_key(&mut self, key: &[u8; KEY_LEN]) -> Result<(), Self::Error>;

    /// Masked mode: every neighbour's public key, in the order of the run's neighbour list.
    /// Called at the first tick, when every key has been sent; does not block.
    fn read_neighbour_keys(&mut self) -> Result<Vec<[u8; KEY_LEN]>, Self::Error>;

    /// Sends this agent's estimate for round `tag` to the agents that read it.
    fn publish_estimate(&mut self, tag: Tag, varpi: &[f64]) -> Result<(), Self::Error>;

    /// Tells the coordinator that the initial estimate is out and the agent waits for the first
    /// tick.
    fn announce_ready(&mut self) -> Result<(), Self::Error>;

    /// Blocks until the clock's next command, failing on an abort, a dead coordinator or
    /// `deadline`.
    fn wait_tick(&mut self, deadline: Instant) -> Result<Command, Self::Error>;

    /// Fills `out[p]` with the estimate of the `p`-th neighbour tagged exactly `tag`; fails
    /// naming the first neighbour without one. Does not block: the coordinator sends a round
    /// only after every estimate it needs was published.
    fn read_neighbours(&mut self, tag: Tag, out: &mut [Vec<f64>]) -> Result<(), Self::Error>;

    /// Blocks until every neighbour's estimate tagged exactly `tag` is in, filling `out[p]`
    /// for the `p`-th neighbour (the per-tick protocol, where a neighbour may still be
    /// computing the previous stage). Returns `false` if some estimate is still missing at
    /// `deadline`. Fails on an abort from the coordinator (another agent failed), a dead
    /// coordinator, a neighbour found dead, or a bad sample. Never spins.
    fn wait_neighbours(
        &mut self,
        tag: Tag,
        out: &mut [Vec<f64>],
        deadline: Instant,
    ) -> Result<bool, Self::Error>;

    /// Tells the coordinator that this agent has been waiting a while for a neighbour's
    /// estimate tagged `tag` (per-tick protocol), so that a stage deadline names the agent
    /// that holds the others up, not those that wait on it.
    fn report_waiting(&mut self, tag: Tag) -> Result<(), Self::Error>;

    /// Reports round `tag` to the coordinator with `status` ([`dptco_wire::message::Done`]'s codes)
    /// and `error_norm` (the step's local error estimate at the last stage of an
    /// error-controlled tick, else 0).
    fn report_done(&mut self, tag: Tag, status: u32, error_norm: f64) -> Result<(), Self::Error>;
}

/// A way to connect the processes of a run: creates the coordinator's end and opens the
/// agents' ends.
pub trait Transport {
    /// The transport's failure type.
    type Error: std::error::Error + Send + Sync + 'static;
    /// The coordinator's end.
    type Coordinator: CoordinatorPort<Error = Self::Error>;
    /// An agent's end.
    type Agent: AgentPort<Error = Self::Error>;

    /// Creates everything the run needs; call before any agent opens its end.
    fn create_coordinator(
        &self,
        cfg: &RunConfig,
        options: &LinkOptions,
    ) -> Result<Self::Coordinator, Self::Error>;

    /// Opens agent `agent`'s end and waits, until `deadline`, for the start-up barrier.
    fn open_agent(
        &self,
        cfg: &RunConfig,
        agent: usize,
        deadline: Instant,
        options: &LinkOptions,
    ) -> Result<Self::Agent, Self::Error>;
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(neighbours: Vec<Vec<usize>>) -> RunConfig {
        RunConfig {
            run_id: "r1".into(),
            n_agents: neighbours.len(),
            dim: 2,
            neighbours,
        }
    }

    #[test]
    fn a_ring_is_a_valid_run() {
        let c = cfg(vec![vec![1, 2], vec![2, 0], vec![0, 1]]);
        assert_eq!(c.validate(), Ok(()));
        assert_eq!(c.readers_of(0), 2);
    }

    #[test]
    fn self_loops_duplicates_and_strangers_are_refused() {
        for (list, needle) in [
            (vec![vec![0], vec![0]], "itself"),
            (vec![vec![1, 1], vec![0]], "twice"),
            (vec![vec![5], vec![0]], "unknown neighbour 5"),
        ] {
            let err = cfg(list).validate().unwrap_err().to_string();
            assert!(err.contains(needle), "{err}");
        }
    }

    #[test]
    fn a_deadline_names_the_agents_that_do_not_wait() {
        let waiting = [true, false, true, false];
        let split =
            |missing: Vec<usize>, waiting: &[bool]| match deadline_missed::<()>(missing, waiting) {
                RoundError::Timeout { agents, waiting } => (agents, waiting),
                other => panic!("{other:?}"),
            };
        assert_eq!(split(vec![0, 1, 2, 3], &waiting), (vec![1, 3], vec![0, 2]));
        assert_eq!(split(vec![2], &waiting), (vec![2], vec![]));
        assert_eq!(split(vec![0, 5], &[]), (vec![0, 5], vec![]));
    }

    #[test]
    fn run_ids_are_checked() {
        assert!(validate_run_id("ring6-a_1").is_ok());
        for bad in ["", "a/b", "a.b", &"x".repeat(MAX_RUN_ID_LEN + 1)] {
            assert!(matches!(
                validate_run_id(bad),
                Err(ConfigError::InvalidRunId { .. })
            ));
        }
    }

    #[test]
    fn the_run_of_a_topology_lists_graph_neighbours() {
        let topo = dptco_formats::topology::ring(4).unwrap();
        let c = RunConfig::from_topology("ring", &topo, 3);
        assert_eq!(c.validate(), Ok(()));
        assert_eq!(c.n_agents, 4);
        for (i, list) in c.neighbours.iter().enumerate() {
            let expected: Vec<usize> = topo.neighbours(i).iter().map(|(j, _)| *j).collect();
            assert_eq!(list, &expected);
            assert_eq!(list.len(), 2);
        }
    }
}
