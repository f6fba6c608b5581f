//! Inter-process transport of a dptco run over iceoryx2 shared memory.
//!
//! One run is one coordinator process and `N` agent processes. Every run lives in its own
//! iceoryx2 domain (the config prefix derived from the run id, see [`iceoryx_config`]), so runs
//! never see each other's nodes or services.
//!
//! # Services
//!
//! The coordinator creates every service of the run, with limits sized for `N` agents, before
//! any agent starts; agents only open them.
//!
//! | service                 | pattern                                 | writers               | readers         |
//! |-------------------------|-----------------------------------------|-----------------------|-----------------|
//! | `dptco/<run>/clock`     | pub/sub [`Tick`]                        | coordinator (1)       | all agents      |
//! | `dptco/<run>/clock`     | event (wakes agents)                    | coordinator           | all agents      |
//! | `dptco/<run>/done`      | pub/sub [`Done`]                        | all agents            | coordinator (1) |
//! | `dptco/<run>/done`      | event (wakes the coordinator)           | all agents            | coordinator     |
//! | `dptco/<run>/varpi/<j>` | pub/sub `[f64]` + [`EstimateHeader`]    | agent `j` only (1)    | agents that list `j` as neighbour |
//! | `dptco/<run>/key/<j>`   | pub/sub [`PublicKey`] (masked mode only)| agent `j` only (1)    | agents that list `j` as neighbour |
//!
//! The key services exist only when the run is created with [`LinkOptions::key_exchange`] (the
//! masked privacy mode, [`dptco_privacy::masks`]); each carries exactly one sample, the agent's
//! X25519 public key.
//!
//! An estimate service admits exactly one publisher and exactly as many subscribers as agents
//! that read it plus [`OBSERVER_SLOTS`] read-only observers, so a foreign publisher (or a
//! subscriber beyond those) is refused by iceoryx2. The clock likewise admits one publisher.
//!
//! # Start-up handshake
//!
//! 1. [`CoordinatorLink::create`] removes what a previous run with the same id left behind and
//!    creates all services; then the agent processes are started.
//! 2. [`AgentLink::open`] opens the services, creates its ports, sends [`DoneKind::Hello`] and
//!    blocks until the coordinator has a hello from every agent and broadcasts
//!    [`TickKind::Connected`]. At that point every subscriber of the run exists, so no estimate
//!    published afterwards can be missed.
//! 3. In the masked mode the agent publishes its public key ([`AgentLink::publish_key`]). The
//!    agent publishes its initial estimate ([`AgentLink::publish_estimate`]) and calls
//!    [`AgentLink::announce_ready`]. Every key is therefore sent before the first tick, and an
//!    agent reads its neighbours' keys ([`AgentLink::read_neighbour_keys`]) when the first tick
//!    arrives, without waiting: the key exchange adds no round.
//! 4. [`CoordinatorLink::wait_all_ready`] returns once every agent is ready; the coordinator
//!    then drives rounds with [`CoordinatorLink::broadcast`] and [`CoordinatorLink::wait_round`].
//!
//! # Rounds and tags
//!
//! For a tick `(k, stage)` an agent reads its neighbours' estimates tagged exactly `(k, stage)`
//! with [`AgentLink::read_neighbours`], publishes its next estimate under the tag of the next
//! round and reports [`AgentLink::report_done`]. Because the coordinator sends the next tick only
//! after every agent reported the current one, each estimate a round needs is already in the
//! reader's buffer when the tick arrives. A fast neighbour may already have published a later
//! tag; such samples are kept aside for the next read, older ones are dropped.
//!
//! # Waiting and liveness
//!
//! All waits block on an iceoryx2 listener. The listener also wakes up every
//! [`LIVENESS_PERIOD`] so that the peer processes can be checked with `Node::list`: the
//! coordinator checks every agent node (`agent-<index>`), an agent checks the coordinator node
//! (`coordinator`). A node found dead has its stale resources removed and is reported; a process
//! killed with `SIGKILL` is therefore reported within about [`LIVENESS_PERIOD`]. Each wait takes
//! an absolute deadline.
//!
//! # Cleanup
//!
//! Ports, services and nodes are released on drop. iceoryx2 keeps a per-domain management
//! segment after the last process exits, and a killed process leaves its resources behind until
//! someone removes them: call [`cleanup_run`] before a run starts with a reused id and after all
//! its processes have exited. [`leftover_files`] lists what is left of a run on disk.
//!
//! The links install no signal handlers; signal handling is left to the binaries.
//!
//! # Observers
//!
//! Every service keeps [`OBSERVER_SLOTS`] extra subscriber or listener ports. An [`Observer`]
//! enumerates the run's services with iceoryx2's service listing, opens each one read-only
//! (subscribers and listeners only, it never publishes or notifies) and hands out every sample
//! with its round tag and the node of its publisher. iceoryx2 delivers a sample only to the
//! subscribers that exist when it is sent, so an observer must attach after the coordinator
//! created the services and before the agents start. Because each estimate is followed by a
//! `done` notification of the same agent and each tick by a `clock` notification, waiting on the
//! two event services and draining every subscriber on wake misses nothing.

use std::collections::HashSet;
use std::fmt::Debug;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use iceoryx2::config::Config;
use iceoryx2::node::{NodeState, NodeView};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::EventOpenError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use iceoryx2::service::port_factory::event::PortFactory as EventService;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubService;

use dptco_protocol::wire::{Done, DoneKind, EstimateHeader, PublicKey, Tick, TickKind};

/// The iceoryx2 service variant of every link and of anything else that opens a run's
/// services: inter-process, with ports used from the thread that made them. Every process of
/// a run is single-threaded on the round path, and the thread-safe variant's lock around each
/// port operation costs about 10 us per round at N = 6 (`BENCHMARKS.md`).
pub type Svc = ipc::Service;
type EstimateService = PubSubService<Svc, [f64], EstimateHeader>;
type EstimatePublisher = Publisher<Svc, [f64], EstimateHeader>;
type EstimateSubscriber = Subscriber<Svc, [f64], EstimateHeader>;
type KeyService = PubSubService<Svc, PublicKey, ()>;
/// Round tag `(k, stage)`, ordered lexicographically.
type Tag = (u64, u32);

/// Period of the liveness checks done while a link waits.
pub const LIVENESS_PERIOD: Duration = Duration::from_millis(150);

/// Maximum length of a run id.
pub const MAX_RUN_ID_LEN: usize = 32;

/// Name of the coordinator's iceoryx2 node.
pub const COORDINATOR_NODE_NAME: &str = "coordinator";

/// Name of an [`Observer`]'s iceoryx2 node.
pub const OBSERVER_NODE_NAME: &str = "observer";

/// Read-only ports that every service of a run keeps free for observers ([`Observer`]: a test
/// spy, a recorder of the wire) beyond the ports of the run's own processes: one more
/// subscriber on each pub/sub service, one more listener on each event service. Publisher limits
/// stay exact, so an observer can read the wire but not write to it.
pub const OBSERVER_SLOTS: usize = 1;

/// Samples an observer's subscriber buffers per publisher. An observer takes no part in the
/// lockstep, so it may fall this many rounds behind the run before the oldest samples are
/// dropped for it (safe overflow: publishers never wait for an observer). This sets only the
/// services' `subscriber_max_buffer_size`; the run's own subscribers keep their small buffers.
pub const OBSERVER_BUFFER: usize = 1024;

/// Directory where iceoryx2 places its POSIX shared-memory objects on this platform.
pub const SHM_DIR: &str = "/dev/shm";

/// How long an opener waits for a service that another process is still creating.
const CREATION_TIMEOUT: Duration = Duration::from_secs(5);
/// Samples a subscriber buffers per publisher connection.
const CLOCK_BUFFER: usize = 4;
const DONE_BUFFER: usize = 8;
const ESTIMATE_BUFFER: usize = 4;
const KEY_BUFFER: usize = 1;
/// Extra nodes and notifiers per service, used by the processes that clean up a dead node and
/// signal its death to the listeners.
const NODE_SLACK: usize = 4;
const NOTIFIER_SLACK: usize = 2;
/// Event ids: a new sample is available / a peer node was found dead and removed.
const EVENT_SAMPLE: EventId = EventId::new(0);
const EVENT_PEER_DEAD: EventId = EventId::new(1);
const EVENT_ID_MAX: usize = 1;
/// Bounded back-off between attempts to open a service that does not exist yet.
const OPEN_BACKOFF_MIN: Duration = Duration::from_millis(1);
const OPEN_BACKOFF_MAX: Duration = Duration::from_millis(50);

/// Failures of the transport. Every message names the service, agent or file concerned.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// The run id is not 1 to [`MAX_RUN_ID_LEN`] characters from `[A-Za-z0-9_-]`.
    #[error(
        "invalid run id {run_id:?}: expected 1 to {MAX_RUN_ID_LEN} characters from [A-Za-z0-9_-]"
    )]
    InvalidRunId {
        /// The rejected run id.
        run_id: String,
    },
    /// The [`RunConfig`] is inconsistent.
    #[error("invalid run configuration: {0}")]
    InvalidConfig(String),
    /// A call received an argument that does not fit the run (index, length).
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
    /// An iceoryx2 node could not be created.
    #[error("cannot create iceoryx2 node {node:?}: {reason}")]
    Node {
        /// Node name.
        node: String,
        /// iceoryx2 error.
        reason: String,
    },
    /// A service could not be created.
    #[error("cannot create service {service:?}: {reason}")]
    CreateService {
        /// Service name.
        service: String,
        /// iceoryx2 error.
        reason: String,
    },
    /// A service could not be opened before the deadline, or cannot be opened at all.
    #[error("cannot open service {service:?}: {reason}")]
    OpenService {
        /// Service name.
        service: String,
        /// iceoryx2 error.
        reason: String,
    },
    /// A port (publisher, subscriber, notifier, listener) could not be created.
    #[error("cannot create {port} on service {service:?}: {reason}")]
    Port {
        /// Service name.
        service: String,
        /// Kind of port.
        port: &'static str,
        /// iceoryx2 error.
        reason: String,
    },
    /// Loaning, sending or notifying failed.
    #[error("cannot send on service {service:?}: {reason}")]
    Send {
        /// Service name.
        service: String,
        /// iceoryx2 error.
        reason: String,
    },
    /// Receiving or waiting failed.
    #[error("cannot receive on service {service:?}: {reason}")]
    Receive {
        /// Service name.
        service: String,
        /// iceoryx2 error.
        reason: String,
    },
    /// Listing the nodes of the run failed.
    #[error("cannot list the iceoryx2 nodes of run {run:?}: {reason}")]
    NodeList {
        /// Run id.
        run: String,
        /// iceoryx2 error.
        reason: String,
    },
    /// The coordinator's node is dead or gone.
    #[error("coordinator of run {run:?} is {state}")]
    CoordinatorDead {
        /// Run id.
        run: String,
        /// `"dead"` (process died) or `"gone"` (node no longer exists).
        state: &'static str,
    },
    /// The coordinator sent [`TickKind::Abort`] (or stopped the run during start-up).
    #[error("run {run:?} was aborted by the coordinator at k={k}")]
    Aborted {
        /// Run id.
        run: String,
        /// Iteration of the abort tick.
        k: u64,
    },
    /// Nothing arrived before the deadline.
    #[error("timed out waiting for {what}")]
    Timeout {
        /// What was awaited.
        what: String,
    },
    /// A neighbour's estimate for the requested round is not available.
    #[error(
        "no estimate of neighbour agent {neighbour} tagged (k={k}, stage={stage}); latest seen: {latest:?}"
    )]
    MissingEstimate {
        /// Index of the neighbour.
        neighbour: usize,
        /// Requested iteration.
        k: u64,
        /// Requested stage.
        stage: u32,
        /// Tag of the latest sample received from this neighbour, if any.
        latest: Option<(u64, u32)>,
    },
    /// A neighbour's public key (masked mode) had not arrived when it was needed.
    #[error("no public key of neighbour agent {neighbour} before the first tick")]
    MissingKey {
        /// Index of the neighbour.
        neighbour: usize,
    },
    /// A received sample does not match the protocol (wrong sender, length or kind).
    #[error("malformed sample on service {service:?}: {reason}")]
    BadSample {
        /// Service name.
        service: String,
        /// What is wrong.
        reason: String,
    },
    /// The run still has live nodes, so its resources cannot be removed.
    #[error("run {run:?} is still in use by live iceoryx2 nodes {nodes:?}")]
    RunInUse {
        /// Run id.
        run: String,
        /// Names of the live nodes.
        nodes: Vec<String>,
    },
    /// A leftover file could not be removed.
    #[error("cannot remove {path:?}: {source}")]
    Remove {
        /// File concerned.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
}

/// Failure of a coordinator wait ([`CoordinatorLink::wait_all_ready`],
/// [`CoordinatorLink::wait_round`]).
#[derive(Debug, thiserror::Error)]
pub enum RoundError {
    /// The agent's process died (or its node disappeared) before reporting.
    #[error("agent {agent} is dead")]
    Dead {
        /// Agent index.
        agent: usize,
    },
    /// The deadline passed before these agents reported.
    #[error("timed out waiting for agents {agents:?}")]
    Timeout {
        /// Indices of the agents that did not report.
        agents: Vec<usize>,
    },
    /// The agent reported a non-zero status.
    #[error("agent {agent} reported status {status}")]
    Reported {
        /// Agent index.
        agent: usize,
        /// Status code sent by the agent.
        status: u32,
    },
    /// The transport itself failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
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
    /// Checks the run id and that `neighbours` has one entry per agent, with indices in range,
    /// no self-loops and no duplicates.
    pub fn validate(&self) -> Result<(), IpcError> {
        validate_run_id(&self.run_id)?;
        let invalid = |msg: String| Err(IpcError::InvalidConfig(msg));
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
    fn readers_of(&self, j: usize) -> usize {
        self.neighbours.iter().filter(|l| l.contains(&j)).count()
    }
}

/// Optional parts of a run's transport; every process of a run must use the same options.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LinkOptions {
    /// Create (coordinator) or use (agents) one key service per agent, for the masked privacy
    /// mode's public keys.
    pub key_exchange: bool,
}

/// Checks that `run_id` is 1 to [`MAX_RUN_ID_LEN`] characters from `[A-Za-z0-9_-]`.
pub fn validate_run_id(run_id: &str) -> Result<(), IpcError> {
    let ok = !run_id.is_empty()
        && run_id.len() <= MAX_RUN_ID_LEN
        && run_id
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if ok {
        Ok(())
    } else {
        Err(IpcError::InvalidRunId {
            run_id: run_id.to_owned(),
        })
    }
}

/// File-name prefix of everything iceoryx2 creates for the run. The terminating `.` cannot
/// occur in a run id, so no run's prefix is a prefix of another's.
fn run_prefix(run_id: &str) -> String {
    format!("dptco.{run_id}.")
}

/// The iceoryx2 configuration of a run: defaults, with the run's own prefix and a creation
/// timeout suited to a crowded start-up. Independent of any iceoryx2 config file.
pub fn iceoryx_config(run_id: &str) -> Result<Config, IpcError> {
    validate_run_id(run_id)?;
    let mut config = Config::default();
    config.global.prefix =
        FileName::new(run_prefix(run_id).as_bytes()).map_err(|e| IpcError::InvalidRunId {
            run_id: format!("{run_id} ({e:?})"),
        })?;
    config.global.creation_timeout = CREATION_TIMEOUT;
    Ok(config)
}

/// Node name of agent `index`.
pub fn agent_node_name(index: usize) -> String {
    format!("agent-{index}")
}

fn clock_service_name(run: &str) -> String {
    format!("dptco/{run}/clock")
}

fn done_service_name(run: &str) -> String {
    format!("dptco/{run}/done")
}

fn estimate_service_name(run: &str, agent: usize) -> String {
    format!("dptco/{run}/varpi/{agent}")
}

fn key_service_name(run: &str, agent: usize) -> String {
    format!("dptco/{run}/key/{agent}")
}

fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name)
        .map_err(|e| IpcError::InvalidConfig(format!("service name {name:?}: {e:?}")))
}

fn create_error(service: &str, e: impl Debug) -> IpcError {
    IpcError::CreateService {
        service: service.to_owned(),
        reason: format!("{e:?}"),
    }
}

fn port_error(service: &str, port: &'static str, e: impl Debug) -> IpcError {
    IpcError::Port {
        service: service.to_owned(),
        port,
        reason: format!("{e:?}"),
    }
}

fn send_error(service: &str, e: impl Debug) -> IpcError {
    IpcError::Send {
        service: service.to_owned(),
        reason: format!("{e:?}"),
    }
}

fn receive_error(service: &str, e: impl Debug) -> IpcError {
    IpcError::Receive {
        service: service.to_owned(),
        reason: format!("{e:?}"),
    }
}

fn create_node(config: &Config, name: &str) -> Result<Node<Svc>, IpcError> {
    let err = |reason: String| IpcError::Node {
        node: name.to_owned(),
        reason,
    };
    let node_name = NodeName::new(name).map_err(|e| err(format!("{e:?}")))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| err(format!("{e:?}")))
}

/// Retries `attempt` with a bounded back-off while `retry` says the failure is transient (the
/// service does not exist yet or is being created), until `deadline`.
fn open_with_retry<T, E: Debug>(
    service: &str,
    deadline: Instant,
    retry: impl Fn(&E) -> bool,
    mut attempt: impl FnMut() -> Result<T, E>,
) -> Result<T, IpcError> {
    let mut backoff = OPEN_BACKOFF_MIN;
    loop {
        match attempt() {
            Ok(v) => return Ok(v),
            Err(e) => {
                let now = Instant::now();
                if !retry(&e) || now >= deadline {
                    return Err(IpcError::OpenService {
                        service: service.to_owned(),
                        reason: format!("{e:?}"),
                    });
                }
                std::thread::sleep(backoff.min(deadline - now));
                backoff = (backoff * 2).min(OPEN_BACKOFF_MAX);
            }
        }
    }
}

fn pubsub_open_retryable(e: &PublishSubscribeOpenError) -> bool {
    use PublishSubscribeOpenError as E;
    matches!(
        e,
        E::DoesNotExist
            | E::HangsInCreation
            | E::IsMarkedForDestruction
            | E::ServiceInCorruptedState
            | E::InternalFailure
            | E::Interrupt
    )
}

fn event_open_retryable(e: &EventOpenError) -> bool {
    use EventOpenError as E;
    matches!(
        e,
        E::DoesNotExist
            | E::HangsInCreation
            | E::IsMarkedForDestruction
            | E::ServiceInCorruptedState
            | E::InternalFailure
            | E::Interrupt
    )
}

/// State of a named node, as seen by `Node::list`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Liveness {
    Alive,
    Dead,
    Absent,
}

/// Lists the run's nodes and returns the state of each name in `names`. Dead nodes of those
/// names have their stale resources removed, which also wakes listeners with the
/// peer-dead event.
fn liveness_of(config: &Config, run: &str, names: &[String]) -> Result<Vec<Liveness>, IpcError> {
    liveness_and_pids(config, run, names).map(|(states, _)| states)
}

/// [`liveness_of`], plus the process id of each name's live node.
///
/// Listing costs a few file operations per node of the run, so a check of one peer grows with
/// `N`; [`AgentLink`] lists only until it knows the coordinator's process id.
fn liveness_and_pids(
    config: &Config,
    run: &str,
    names: &[String],
) -> Result<(Vec<Liveness>, Vec<Option<i32>>), IpcError> {
    let mut states = vec![Liveness::Absent; names.len()];
    let mut pids = vec![None; names.len()];
    let mut dead = Vec::new();
    Node::<Svc>::list(config, |state| {
        match &state {
            NodeState::Alive(view) => {
                if let Some((i, d)) = view
                    .details()
                    .as_ref()
                    .and_then(|d| Some((index_of(names, d.name())?, d)))
                {
                    states[i] = Liveness::Alive;
                    pids[i] = Some(d.process_id().value());
                }
            }
            NodeState::Dead(view) => {
                if let Some(i) = view
                    .details()
                    .as_ref()
                    .and_then(|d| index_of(names, d.name()))
                {
                    if states[i] != Liveness::Alive {
                        states[i] = Liveness::Dead;
                    }
                    dead.push(view.clone());
                }
            }
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => (),
        }
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::NodeList {
        run: run.to_owned(),
        reason: format!("{e:?}"),
    })?;
    for view in dead {
        if let Err(e) = view.try_remove_stale_resources() {
            tracing::debug!(run, "stale resources of a dead node not removed: {e:?}");
        }
    }
    Ok((states, pids))
}

/// Whether process `pid` exists (a zombie counts; its parent reaps it at once).
fn process_exists(pid: i32) -> bool {
    // SAFETY: signal 0 only checks that the process exists and may be signalled.
    let rc = unsafe { libc::kill(pid, 0) };
    rc == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

fn index_of(names: &[String], name: &NodeName) -> Option<usize> {
    names.iter().position(|n| n == name.as_str())
}

/// Waits on `listener` for at most `timeout`; returns whether the peer-dead event was seen.
/// A return without any activation is normal (notifications are coalesced).
///
/// iceoryx2's own `Listener::timed_wait` puts the socket into blocking mode, sets its receive
/// timeout and puts it back into non-blocking mode on every call, seven system calls per wait.
/// This wait makes four: it takes pending notifications without blocking, and only if there
/// were none it blocks in `ppoll` on the listener's socket, then takes what woke it. The first
/// step is needed for correctness: a notifier sends a datagram only when the listener's
/// notification state is idle, and a take that races with a notifier can leave the state
/// "notified" with the datagram already consumed; later notifications then send nothing until
/// the next take resets the state. A take that finds no activation leaves the state idle or a
/// datagram on its way (iceoryx2 0.10, `iceoryx2_cal::event::common`), so blocking is safe.
fn wait_on(listener: &Listener<Svc>, service: &str, timeout: Duration) -> Result<bool, IpcError> {
    let receive_error = |reason: String| IpcError::Receive {
        service: service.to_owned(),
        reason,
    };
    let mut peer_dead = false;
    let mut take = || match listener.try_wait(|activation| {
        if activation.id == EVENT_PEER_DEAD {
            peer_dead = true;
        }
    }) {
        Ok(n) => Ok(n),
        Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(0),
        Err(e) => Err(receive_error(format!("{e:?}"))),
    };
    if take()? > 0 {
        return Ok(peer_dead);
    }
    poll_listener(listener, timeout).map_err(|e| receive_error(format!("ppoll: {e}")))?;
    take()?;
    Ok(peer_dead)
}

/// Blocks until `listener`'s socket is readable or `timeout` passes; a signal (`EINTR`) ends
/// the wait early without an error. Only safe to call after a take that found nothing (see
/// [`wait_on`]).
pub fn poll_listener<S: iceoryx2::service::Service>(
    listener: &Listener<S>,
    timeout: Duration,
) -> std::io::Result<()>
where
    Listener<S>: FileDescriptorBased,
{
    // SAFETY: the descriptor belongs to `listener`, which outlives this call.
    let fd = unsafe { listener.file_descriptor().native_handle() };
    let mut pollfd = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    let timeout = libc::timespec {
        tv_sec: timeout.as_secs().min(i32::MAX as u64) as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: one valid `pollfd`, a valid `timespec`, and no signal mask to install.
    if unsafe { libc::ppoll(&mut pollfd, 1, &timeout, std::ptr::null()) } < 0 {
        let e = std::io::Error::last_os_error();
        if e.kind() != std::io::ErrorKind::Interrupted {
            return Err(e);
        }
    }
    Ok(())
}

/// The coordinator's end of a run: owns every service, broadcasts ticks and collects reports.
pub struct CoordinatorLink {
    cfg: RunConfig,
    config: Config,
    clock_name: String,
    done_name: String,
    agent_names: Vec<String>,
    clock_publisher: Publisher<Svc, Tick, ()>,
    clock_notifier: Notifier<Svc>,
    done_subscriber: Subscriber<Svc, Done, ()>,
    done_listener: Listener<Svc>,
    /// Publisher id of each agent's done port, learned from its hello.
    origins: Vec<Option<u128>>,
    last_k: u64,
    stopped: bool,
    _clock: PubSubService<Svc, Tick, ()>,
    _clock_event: EventService<Svc>,
    _done: PubSubService<Svc, Done, ()>,
    _done_event: EventService<Svc>,
    _estimates: Vec<EstimateService>,
    _keys: Vec<KeyService>,
    _node: Node<Svc>,
}

impl Debug for CoordinatorLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CoordinatorLink")
            .field("run_id", &self.cfg.run_id)
            .field("n_agents", &self.cfg.n_agents)
            .field("last_k", &self.last_k)
            .field("stopped", &self.stopped)
            .finish_non_exhaustive()
    }
}

impl CoordinatorLink {
    /// Removes the leftovers of a previous run with the same id ([`cleanup_run`]), then creates
    /// the coordinator node and every service of the run. Fails with [`IpcError::RunInUse`] if
    /// processes of a run with that id are still alive. Call before starting any agent.
    pub fn create(cfg: &RunConfig) -> Result<Self, IpcError> {
        Self::create_with(cfg, &LinkOptions::default())
    }

    /// [`CoordinatorLink::create`] with optional services: with
    /// [`LinkOptions::key_exchange`] also one key service per agent.
    pub fn create_with(cfg: &RunConfig, options: &LinkOptions) -> Result<Self, IpcError> {
        cfg.validate()?;
        cleanup_run(&cfg.run_id)?;
        let config = iceoryx_config(&cfg.run_id)?;
        let node = create_node(&config, COORDINATOR_NODE_NAME)?;
        let n = cfg.n_agents;
        let run = cfg.run_id.as_str();
        let clock_name = clock_service_name(run);
        let done_name = done_service_name(run);

        // Node limits: the run's processes, the observers and the slack for cleanup.
        let max_nodes = n + 1 + OBSERVER_SLOTS + NODE_SLACK;
        let clock = node
            .service_builder(&service_name(&clock_name)?)
            .publish_subscribe::<Tick>()
            .max_publishers(1)
            .max_subscribers(n + OBSERVER_SLOTS)
            .max_nodes(max_nodes)
            .subscriber_max_buffer_size(CLOCK_BUFFER.max(OBSERVER_BUFFER))
            .history_size(0)
            .enable_safe_overflow(true)
            .create()
            .map_err(|e| create_error(&clock_name, e))?;
        let clock_event = node
            .service_builder(&service_name(&clock_name)?)
            .event()
            .max_listeners(n + OBSERVER_SLOTS)
            .max_notifiers(1 + NOTIFIER_SLACK)
            .max_nodes(max_nodes)
            .event_id_max_value(EVENT_ID_MAX)
            .notifier_dead_event(EVENT_PEER_DEAD)
            .create()
            .map_err(|e| create_error(&clock_name, e))?;
        let done = node
            .service_builder(&service_name(&done_name)?)
            .publish_subscribe::<Done>()
            .max_publishers(n)
            .max_subscribers(1 + OBSERVER_SLOTS)
            .max_nodes(max_nodes)
            .subscriber_max_buffer_size(DONE_BUFFER.max(OBSERVER_BUFFER))
            .history_size(0)
            .enable_safe_overflow(true)
            .create()
            .map_err(|e| create_error(&done_name, e))?;
        let done_event = node
            .service_builder(&service_name(&done_name)?)
            .event()
            .max_listeners(1 + OBSERVER_SLOTS)
            .max_notifiers(n + NOTIFIER_SLACK)
            .max_nodes(max_nodes)
            .event_id_max_value(EVENT_ID_MAX)
            .notifier_dead_event(EVENT_PEER_DEAD)
            .create()
            .map_err(|e| create_error(&done_name, e))?;
        let mut estimates = Vec::with_capacity(n);
        for j in 0..n {
            let name = estimate_service_name(run, j);
            let readers = cfg.readers_of(j);
            let service = node
                .service_builder(&service_name(&name)?)
                .publish_subscribe::<[f64]>()
                .user_header::<EstimateHeader>()
                .max_publishers(1)
                .max_subscribers((readers + OBSERVER_SLOTS).max(1))
                .max_nodes(readers + 2 + OBSERVER_SLOTS + NODE_SLACK)
                .subscriber_max_buffer_size(ESTIMATE_BUFFER.max(OBSERVER_BUFFER))
                .history_size(0)
                .enable_safe_overflow(true)
                .create()
                .map_err(|e| create_error(&name, e))?;
            estimates.push(service);
        }
        let mut keys = Vec::new();
        for j in (0..n).filter(|_| options.key_exchange) {
            let name = key_service_name(run, j);
            let readers = cfg.readers_of(j);
            let service = node
                .service_builder(&service_name(&name)?)
                .publish_subscribe::<PublicKey>()
                .max_publishers(1)
                .max_subscribers((readers + OBSERVER_SLOTS).max(1))
                .max_nodes(readers + 2 + OBSERVER_SLOTS + NODE_SLACK)
                .subscriber_max_buffer_size(KEY_BUFFER.max(OBSERVER_BUFFER))
                .history_size(0)
                .enable_safe_overflow(true)
                .create()
                .map_err(|e| create_error(&name, e))?;
            keys.push(service);
        }

        let clock_publisher = clock
            .publisher_builder()
            .create()
            .map_err(|e| port_error(&clock_name, "publisher", e))?;
        let clock_notifier = clock_event
            .notifier_builder()
            .default_event_id(EVENT_SAMPLE)
            .create()
            .map_err(|e| port_error(&clock_name, "notifier", e))?;
        let done_subscriber = done
            .subscriber_builder()
            .buffer_size(DONE_BUFFER)
            .create()
            .map_err(|e| port_error(&done_name, "subscriber", e))?;
        let done_listener = done_event
            .listener_builder()
            .create()
            .map_err(|e| port_error(&done_name, "listener", e))?;

        Ok(Self {
            cfg: cfg.clone(),
            config,
            clock_name,
            done_name,
            agent_names: (0..n).map(agent_node_name).collect(),
            clock_publisher,
            clock_notifier,
            done_subscriber,
            done_listener,
            origins: vec![None; n],
            last_k: 0,
            stopped: false,
            _clock: clock,
            _clock_event: clock_event,
            _done: done,
            _done_event: done_event,
            _estimates: estimates,
            _keys: keys,
            _node: node,
        })
    }

    /// The run this link belongs to.
    pub fn run_config(&self) -> &RunConfig {
        &self.cfg
    }

    /// Completes the start-up handshake: waits for a hello from every agent, broadcasts
    /// [`TickKind::Connected`], then waits until every agent has published its initial estimate
    /// and announced itself ready. Errors name the dead, failing or missing agents.
    pub fn wait_all_ready(&mut self, deadline: Instant) -> Result<(), RoundError> {
        self.collect(DoneKind::Hello, (0, 0), deadline)?;
        self.broadcast(&Tick::control(TickKind::Connected, 0))?;
        self.collect(DoneKind::Ready, (0, 0), deadline)
    }

    /// Publishes `tick` to every agent and wakes them. A [`TickKind::Stop`] or
    /// [`TickKind::Abort`] tick marks the run as stopped.
    pub fn broadcast(&mut self, tick: &Tick) -> Result<(), IpcError> {
        let svc = &self.clock_name;
        self.clock_publisher
            .send_copy(*tick)
            .map_err(|e| send_error(svc, e))?;
        self.clock_notifier
            .notify()
            .map_err(|e| send_error(svc, e))?;
        self.last_k = tick.k;
        if matches!(tick.kind(), Some(TickKind::Stop | TickKind::Abort)) {
            self.stopped = true;
        }
        Ok(())
    }

    /// Blocks until every agent reported round `(k, stage)` or `deadline` passes. Fails with
    /// [`RoundError::Reported`] on the first non-zero status, [`RoundError::Dead`] when an agent
    /// process is found dead, [`RoundError::Timeout`] listing the agents still missing.
    pub fn wait_round(&mut self, k: u64, stage: u32, deadline: Instant) -> Result<(), RoundError> {
        self.collect(DoneKind::Round, (k, stage), deadline)
    }

    /// Ends the run normally: broadcasts [`TickKind::Stop`].
    pub fn stop(&mut self) -> Result<(), IpcError> {
        self.broadcast(&Tick::stop(self.last_k))
    }

    /// Ends the run abnormally: broadcasts [`TickKind::Abort`].
    pub fn abort(&mut self) -> Result<(), IpcError> {
        self.broadcast(&Tick::abort(self.last_k))
    }

    /// Waits for a `kind` message tagged `tag` from every agent.
    fn collect(&mut self, kind: DoneKind, tag: Tag, deadline: Instant) -> Result<(), RoundError> {
        let n = self.cfg.n_agents;
        let mut got = vec![false; n];
        let mut remaining = n;
        let mut next_check = Instant::now() + LIVENESS_PERIOD;
        let mut check_now = false;
        loop {
            remaining -= self.drain_done(kind, tag, &mut got)?;
            if remaining == 0 {
                return Ok(());
            }
            let now = Instant::now();
            if check_now || now >= next_check || now >= deadline {
                self.check_agents(&got)?;
                next_check = now + LIVENESS_PERIOD;
            }
            if now >= deadline {
                // Reports that arrived during the last check still count.
                remaining -= self.drain_done(kind, tag, &mut got)?;
                if remaining == 0 {
                    return Ok(());
                }
                let agents = (0..n).filter(|&i| !got[i]).collect();
                return Err(RoundError::Timeout { agents });
            }
            let timeout = deadline.min(next_check).saturating_duration_since(now);
            check_now = wait_on(&self.done_listener, &self.done_name, timeout)?;
        }
    }

    /// Takes every pending report; returns how many agents newly matched.
    fn drain_done(
        &mut self,
        kind: DoneKind,
        tag: Tag,
        got: &mut [bool],
    ) -> Result<usize, RoundError> {
        let mut newly = 0;
        loop {
            let sample = self
                .done_subscriber
                .receive()
                .map_err(|e| receive_error(&self.done_name, e))?;
            let Some(sample) = sample else {
                return Ok(newly);
            };
            let done = *sample.payload();
            let origin = sample.origin().value();
            drop(sample);
            let bad = |reason: String| {
                RoundError::Ipc(IpcError::BadSample {
                    service: self.done_name.clone(),
                    reason,
                })
            };
            let agent = done.agent as usize;
            if agent >= self.cfg.n_agents {
                return Err(bad(format!("report from unknown agent {agent}")));
            }
            let Some(done_kind) = done.kind() else {
                return Err(bad(format!(
                    "agent {agent} sent unknown kind {}",
                    done.kind
                )));
            };
            match (done_kind, self.origins[agent]) {
                (DoneKind::Hello, None) => self.origins[agent] = Some(origin),
                (_, Some(known)) if known == origin => (),
                _ => {
                    return Err(bad(format!(
                    "{done_kind:?} for agent {agent} from a publisher that is not agent {agent}'s"
                )))
                }
            }
            if done.status != Done::STATUS_OK {
                return Err(RoundError::Reported {
                    agent,
                    status: done.status,
                });
            }
            if done_kind == kind && done.tag() == tag && !got[agent] {
                got[agent] = true;
                newly += 1;
            } else {
                tracing::debug!(
                    agent,
                    ?done,
                    ?kind,
                    ?tag,
                    "ignoring report of another round"
                );
            }
        }
    }

    /// Fails with [`RoundError::Dead`] naming the lowest-indexed agent, among those whose report
    /// is still missing, whose node is dead, or gone after it said hello. An agent that dies
    /// after reporting is caught by the next wait, where its report is missing.
    fn check_agents(&self, got: &[bool]) -> Result<(), RoundError> {
        let states = liveness_of(&self.config, &self.cfg.run_id, &self.agent_names)?;
        for (agent, state) in states.iter().enumerate() {
            let gone = *state == Liveness::Absent && self.origins[agent].is_some();
            if !got[agent] && (*state == Liveness::Dead || gone) {
                return Err(RoundError::Dead { agent });
            }
        }
        Ok(())
    }
}

impl Drop for CoordinatorLink {
    fn drop(&mut self) {
        if !self.stopped {
            if let Err(e) = self.abort() {
                tracing::warn!(run = %self.cfg.run_id, "abort on drop failed: {e}");
            }
        }
    }
}

/// Subscription to one neighbour's estimates.
struct NeighbourPort {
    agent: usize,
    service: String,
    subscriber: EstimateSubscriber,
    /// Estimates received ahead of the round that needs them, oldest first.
    ahead: Vec<(Tag, Vec<f64>)>,
    /// Tag of the latest estimate received.
    latest: Option<Tag>,
}

impl NeighbourPort {
    /// Copies the estimate tagged `want` into `out`, looking first among the estimates kept
    /// from earlier reads, then in the subscriber buffer; returns whether it was found.
    fn take(&mut self, want: Tag, dim: usize, out: &mut Vec<f64>) -> Result<bool, IpcError> {
        self.ahead.retain(|(tag, _)| *tag >= want);
        if let Some(pos) = self.ahead.iter().position(|(tag, _)| *tag == want) {
            let (_, values) = self.ahead.remove(pos);
            out.clear();
            out.extend_from_slice(&values);
            return Ok(true);
        }
        loop {
            let sample = self
                .subscriber
                .receive()
                .map_err(|e| receive_error(&self.service, e))?;
            let Some(sample) = sample else {
                return Ok(false);
            };
            let header = *sample.user_header();
            let values = sample.payload();
            if header.agent as usize != self.agent || values.len() != dim {
                return Err(IpcError::BadSample {
                    service: self.service.clone(),
                    reason: format!(
                        "expected {dim} values from agent {}, got {} values from agent {}",
                        self.agent,
                        values.len(),
                        header.agent
                    ),
                });
            }
            let tag = header.tag();
            self.latest = Some(tag);
            match tag.cmp(&want) {
                std::cmp::Ordering::Equal => {
                    out.clear();
                    out.extend_from_slice(values);
                    return Ok(true);
                }
                std::cmp::Ordering::Greater => {
                    if self.ahead.len() >= ESTIMATE_BUFFER {
                        self.ahead.remove(0);
                    }
                    self.ahead.push((tag, values.to_vec()));
                }
                std::cmp::Ordering::Less => (),
            }
        }
    }
}

/// Subscription to one neighbour's public key (masked mode).
struct KeyPort {
    agent: usize,
    service: String,
    subscriber: Subscriber<Svc, PublicKey, ()>,
    key: Option<[u8; 32]>,
}

/// An agent's end of a run: its estimate publisher, its neighbours' subscribers and the clock.
pub struct AgentLink {
    cfg: RunConfig,
    config: Config,
    agent: usize,
    agent_u32: u32,
    clock_name: String,
    done_name: String,
    estimate_name: String,
    coordinator_names: [String; 1],
    /// Process id of the coordinator, once a node listing has found it alive.
    coordinator_pid: std::cell::Cell<Option<i32>>,
    estimate_publisher: EstimatePublisher,
    neighbours: Vec<NeighbourPort>,
    clock_subscriber: Subscriber<Svc, Tick, ()>,
    clock_listener: Listener<Svc>,
    done_publisher: Publisher<Svc, Done, ()>,
    done_notifier: Notifier<Svc>,
    key_publisher: Option<(String, Publisher<Svc, PublicKey, ()>)>,
    key_ports: Vec<KeyPort>,
    _services: AgentServices,
    _node: Node<Svc>,
}

struct AgentServices {
    _clock: PubSubService<Svc, Tick, ()>,
    _clock_event: EventService<Svc>,
    _done: PubSubService<Svc, Done, ()>,
    _done_event: EventService<Svc>,
    _own: EstimateService,
    _neighbours: Vec<EstimateService>,
    _keys: Vec<KeyService>,
}

impl Debug for AgentLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AgentLink")
            .field("run_id", &self.cfg.run_id)
            .field("agent", &self.agent)
            .finish_non_exhaustive()
    }
}

impl AgentLink {
    /// Creates node `agent-<agent>`, opens the run's services (retrying while the coordinator
    /// has not created them yet), creates the ports, says hello and blocks until the
    /// coordinator reports every agent connected. Then publish the initial estimate and call
    /// [`AgentLink::announce_ready`]. Everything must happen before `deadline`.
    pub fn open(cfg: &RunConfig, agent: usize, deadline: Instant) -> Result<Self, IpcError> {
        Self::open_with(cfg, agent, deadline, &LinkOptions::default())
    }

    /// [`AgentLink::open`] with the coordinator's options: with [`LinkOptions::key_exchange`]
    /// the agent also gets a publisher on its own key service and a subscriber on each
    /// neighbour's, all created before it says hello.
    pub fn open_with(
        cfg: &RunConfig,
        agent: usize,
        deadline: Instant,
        options: &LinkOptions,
    ) -> Result<Self, IpcError> {
        cfg.validate()?;
        if agent >= cfg.n_agents {
            return Err(IpcError::InvalidArgument(format!(
                "agent index {agent} out of range for {} agents",
                cfg.n_agents
            )));
        }
        let config = iceoryx_config(&cfg.run_id)?;
        let node = create_node(&config, &agent_node_name(agent))?;
        let run = cfg.run_id.as_str();
        let clock_name = clock_service_name(run);
        let done_name = done_service_name(run);
        let estimate_name = estimate_service_name(run, agent);

        let open_estimates = |name: &str| {
            let service = service_name(name)?;
            open_with_retry(name, deadline, pubsub_open_retryable, || {
                node.service_builder(&service)
                    .publish_subscribe::<[f64]>()
                    .user_header::<EstimateHeader>()
                    .open()
            })
        };
        let clock = {
            let service = service_name(&clock_name)?;
            open_with_retry(&clock_name, deadline, pubsub_open_retryable, || {
                node.service_builder(&service)
                    .publish_subscribe::<Tick>()
                    .open()
            })?
        };
        let clock_event = {
            let service = service_name(&clock_name)?;
            open_with_retry(&clock_name, deadline, event_open_retryable, || {
                node.service_builder(&service).event().open()
            })?
        };
        let done = {
            let service = service_name(&done_name)?;
            open_with_retry(&done_name, deadline, pubsub_open_retryable, || {
                node.service_builder(&service)
                    .publish_subscribe::<Done>()
                    .open()
            })?
        };
        let done_event = {
            let service = service_name(&done_name)?;
            open_with_retry(&done_name, deadline, event_open_retryable, || {
                node.service_builder(&service).event().open()
            })?
        };
        let own = open_estimates(&estimate_name)?;
        let mut neighbour_services = Vec::new();
        let mut neighbour_names = Vec::new();
        for &j in &cfg.neighbours[agent] {
            let name = estimate_service_name(run, j);
            neighbour_services.push(open_estimates(&name)?);
            neighbour_names.push(name);
        }

        let open_key = |name: &str| {
            let service = service_name(name)?;
            open_with_retry(name, deadline, pubsub_open_retryable, || {
                node.service_builder(&service)
                    .publish_subscribe::<PublicKey>()
                    .open()
            })
        };
        let mut key_services = Vec::new();
        let mut key_publisher = None;
        let mut key_ports = Vec::new();
        if options.key_exchange {
            let name = key_service_name(run, agent);
            let service = open_key(&name)?;
            let publisher = service
                .publisher_builder()
                .create()
                .map_err(|e| port_error(&name, "publisher", e))?;
            key_publisher = Some((name, publisher));
            key_services.push(service);
            for &j in &cfg.neighbours[agent] {
                let name = key_service_name(run, j);
                let service = open_key(&name)?;
                let subscriber = service
                    .subscriber_builder()
                    .buffer_size(KEY_BUFFER)
                    .create()
                    .map_err(|e| port_error(&name, "subscriber", e))?;
                key_ports.push(KeyPort {
                    agent: j,
                    service: name,
                    subscriber,
                    key: None,
                });
                key_services.push(service);
            }
        }

        let estimate_publisher = own
            .publisher_builder()
            .initial_max_slice_len(cfg.dim)
            .create()
            .map_err(|e| port_error(&estimate_name, "publisher", e))?;
        let mut neighbours = Vec::new();
        for ((&j, service), name) in cfg.neighbours[agent]
            .iter()
            .zip(&neighbour_services)
            .zip(neighbour_names)
        {
            let subscriber = service
                .subscriber_builder()
                .buffer_size(ESTIMATE_BUFFER)
                .create()
                .map_err(|e| port_error(&name, "subscriber", e))?;
            neighbours.push(NeighbourPort {
                agent: j,
                service: name,
                subscriber,
                ahead: Vec::new(),
                latest: None,
            });
        }
        let clock_subscriber = clock
            .subscriber_builder()
            .buffer_size(CLOCK_BUFFER)
            .create()
            .map_err(|e| port_error(&clock_name, "subscriber", e))?;
        let clock_listener = clock_event
            .listener_builder()
            .create()
            .map_err(|e| port_error(&clock_name, "listener", e))?;
        let done_publisher = done
            .publisher_builder()
            .create()
            .map_err(|e| port_error(&done_name, "publisher", e))?;
        let done_notifier = done_event
            .notifier_builder()
            .default_event_id(EVENT_SAMPLE)
            .create()
            .map_err(|e| port_error(&done_name, "notifier", e))?;

        let link = Self {
            cfg: cfg.clone(),
            config,
            agent,
            agent_u32: agent as u32,
            clock_name,
            done_name,
            estimate_name,
            coordinator_names: [COORDINATOR_NODE_NAME.to_owned()],
            coordinator_pid: std::cell::Cell::new(None),
            estimate_publisher,
            neighbours,
            clock_subscriber,
            clock_listener,
            done_publisher,
            done_notifier,
            key_publisher,
            key_ports,
            _services: AgentServices {
                _clock: clock,
                _clock_event: clock_event,
                _done: done,
                _done_event: done_event,
                _own: own,
                _neighbours: neighbour_services,
                _keys: key_services,
            },
            _node: node,
        };
        link.send_done(DoneKind::Hello, 0, 0, Done::STATUS_OK)?;
        let tick = link.next_tick(deadline, "the start-up barrier")?;
        match tick.kind() {
            Some(TickKind::Connected) => Ok(link),
            Some(TickKind::Stop | TickKind::Abort) => Err(IpcError::Aborted {
                run: link.cfg.run_id.clone(),
                k: tick.k,
            }),
            _ => Err(IpcError::BadSample {
                service: link.clock_name.clone(),
                reason: format!("expected the start-up barrier, got {tick:?}"),
            }),
        }
    }

    /// Index of this agent.
    pub fn agent(&self) -> usize {
        self.agent
    }

    /// The run this link belongs to.
    pub fn run_config(&self) -> &RunConfig {
        &self.cfg
    }

    /// Publishes this agent's estimate `varpi` (exactly `dim` values) tagged `(k, stage)`.
    pub fn publish_estimate(&self, k: u64, stage: u32, varpi: &[f64]) -> Result<(), IpcError> {
        if varpi.len() != self.cfg.dim {
            return Err(IpcError::InvalidArgument(format!(
                "agent {} published {} values, the run dimension is {}",
                self.agent,
                varpi.len(),
                self.cfg.dim
            )));
        }
        let svc = &self.estimate_name;
        let mut sample = self
            .estimate_publisher
            .loan_slice_uninit(varpi.len())
            .map_err(|e| send_error(svc, e))?;
        *sample.user_header_mut() = EstimateHeader {
            k,
            stage,
            agent: self.agent_u32,
        };
        sample
            .write_from_slice(varpi)
            .send()
            .map_err(|e| send_error(svc, e))?;
        Ok(())
    }

    /// Masked mode: publishes this agent's public key, once, after the start-up barrier and
    /// before [`AgentLink::announce_ready`].
    pub fn publish_key(&self, key: &[u8; 32]) -> Result<(), IpcError> {
        let Some((svc, publisher)) = &self.key_publisher else {
            return Err(IpcError::InvalidArgument(format!(
                "agent {}: the run has no key exchange",
                self.agent
            )));
        };
        publisher
            .send_copy(PublicKey {
                agent: self.agent_u32,
                key: *key,
            })
            .map_err(|e| send_error(svc, e))?;
        Ok(())
    }

    /// Masked mode: the public key of each neighbour, in the order of `neighbours[agent]`.
    /// Call once the first tick has arrived: every key was sent before it. Does not block; fails
    /// with [`IpcError::MissingKey`] naming the first neighbour whose key is not there.
    pub fn read_neighbour_keys(&mut self) -> Result<Vec<[u8; 32]>, IpcError> {
        if self.key_publisher.is_none() {
            return Err(IpcError::InvalidArgument(format!(
                "agent {}: the run has no key exchange",
                self.agent
            )));
        }
        let mut keys = Vec::with_capacity(self.key_ports.len());
        for port in &mut self.key_ports {
            while let Some(sample) = port
                .subscriber
                .receive()
                .map_err(|e| receive_error(&port.service, e))?
            {
                let key = *sample.payload();
                if key.agent as usize != port.agent {
                    return Err(IpcError::BadSample {
                        service: port.service.clone(),
                        reason: format!(
                            "expected the key of agent {}, got one from agent {}",
                            port.agent, key.agent
                        ),
                    });
                }
                if port.key.is_some_and(|k| k != key.key) {
                    return Err(IpcError::BadSample {
                        service: port.service.clone(),
                        reason: format!("agent {} sent a second, different key", port.agent),
                    });
                }
                port.key = Some(key.key);
            }
            keys.push(port.key.ok_or(IpcError::MissingKey {
                neighbour: port.agent,
            })?);
        }
        Ok(keys)
    }

    /// Tells the coordinator that the initial estimate is published and the agent waits for the
    /// first tick.
    pub fn announce_ready(&self) -> Result<(), IpcError> {
        self.send_done(DoneKind::Ready, 0, 0, Done::STATUS_OK)
    }

    /// Blocks until the next tick arrives and returns it ([`TickKind::Run`] or
    /// [`TickKind::Stop`]). Fails with [`IpcError::Aborted`] on an abort tick,
    /// [`IpcError::CoordinatorDead`] if the coordinator process died, [`IpcError::Timeout`] at
    /// `deadline`.
    pub fn wait_tick(&self, deadline: Instant) -> Result<Tick, IpcError> {
        let tick = self.next_tick(deadline, "the next tick")?;
        match tick.kind() {
            Some(TickKind::Run | TickKind::Stop) => Ok(tick),
            Some(TickKind::Abort) => Err(IpcError::Aborted {
                run: self.cfg.run_id.clone(),
                k: tick.k,
            }),
            _ => Err(IpcError::BadSample {
                service: self.clock_name.clone(),
                reason: format!("unexpected tick {tick:?}"),
            }),
        }
    }

    /// Fills `out[p]` with the estimate of neighbour `neighbours[agent][p]` tagged exactly
    /// `(k, stage)`. Estimates with later tags are kept for later calls, earlier ones dropped.
    /// Fails with [`IpcError::MissingEstimate`] naming the first neighbour without such an
    /// estimate. Does not block.
    pub fn read_neighbours(
        &mut self,
        k: u64,
        stage: u32,
        out: &mut [Vec<f64>],
    ) -> Result<(), IpcError> {
        if out.len() != self.neighbours.len() {
            return Err(IpcError::InvalidArgument(format!(
                "agent {} has {} neighbours but {} output vectors were given",
                self.agent,
                self.neighbours.len(),
                out.len()
            )));
        }
        let dim = self.cfg.dim;
        for (port, slot) in self.neighbours.iter_mut().zip(out) {
            if !port.take((k, stage), dim, slot)? {
                return Err(IpcError::MissingEstimate {
                    neighbour: port.agent,
                    k,
                    stage,
                    latest: port.latest,
                });
            }
        }
        Ok(())
    }

    /// Reports round `(k, stage)` to the coordinator with `status` ([`Done::STATUS_OK`] or an
    /// error code) and wakes it.
    pub fn report_done(&self, k: u64, stage: u32, status: u32) -> Result<(), IpcError> {
        self.send_done(DoneKind::Round, k, stage, status)
    }

    fn send_done(&self, kind: DoneKind, k: u64, stage: u32, status: u32) -> Result<(), IpcError> {
        let svc = &self.done_name;
        let done = Done {
            k,
            stage,
            agent: self.agent_u32,
            status,
            kind: kind as u32,
        };
        self.done_publisher
            .send_copy(done)
            .map_err(|e| send_error(svc, e))?;
        self.done_notifier
            .notify()
            .map_err(|e| send_error(svc, e))?;
        Ok(())
    }

    /// Blocks until a tick arrives, checking the coordinator's node on every periodic wake.
    fn next_tick(&self, deadline: Instant, what: &str) -> Result<Tick, IpcError> {
        let mut next_check = Instant::now() + LIVENESS_PERIOD;
        let mut check_now = false;
        loop {
            let sample = self
                .clock_subscriber
                .receive()
                .map_err(|e| receive_error(&self.clock_name, e))?;
            if let Some(sample) = sample {
                return Ok(*sample.payload());
            }
            let now = Instant::now();
            if check_now || now >= next_check {
                self.check_coordinator()?;
                next_check = now + LIVENESS_PERIOD;
            }
            if now >= deadline {
                return Err(IpcError::Timeout {
                    what: format!("{what} (agent {}, run {:?})", self.agent, self.cfg.run_id),
                });
            }
            let timeout = deadline.min(next_check).saturating_duration_since(now);
            check_now = wait_on(&self.clock_listener, &self.clock_name, timeout)?;
        }
    }

    /// Checks that the coordinator lives. Once a node listing has found it alive, a check is
    /// a signal-0 probe of its process; only when that process is gone does the agent list the
    /// run's nodes again, to tell "dead" from "gone" and to remove a dead node's resources.
    /// Every agent listing the `N + 1` nodes at every check would cost `O(N^2)` file
    /// operations per check period, which on one core at `N = 96` takes longer than the
    /// period itself.
    fn check_coordinator(&self) -> Result<(), IpcError> {
        if let Some(pid) = self.coordinator_pid.get() {
            if process_exists(pid) {
                return Ok(());
            }
        }
        let (states, pids) =
            liveness_and_pids(&self.config, &self.cfg.run_id, &self.coordinator_names)?;
        self.coordinator_pid.set(pids[0]);
        let state = match states[0] {
            Liveness::Alive => return Ok(()),
            Liveness::Dead => "dead",
            Liveness::Absent => "gone",
        };
        Err(IpcError::CoordinatorDead {
            run: self.cfg.run_id.clone(),
            state,
        })
    }
}

/// Messaging pattern of a service, from its static configuration.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum ServicePattern {
    /// Publish/subscribe.
    PublishSubscribe,
    /// Event (notifiers wake listeners).
    Event,
    /// Any other iceoryx2 pattern (request/response, blackboard), by name.
    Other(String),
}

impl std::fmt::Display for ServicePattern {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::PublishSubscribe => f.write_str("publish_subscribe"),
            Self::Event => f.write_str("event"),
            Self::Other(name) => f.write_str(name),
        }
    }
}

/// One part of a pub/sub message (iceoryx2 header, user header or payload) as declared in the
/// service's static configuration.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TypeInfo {
    /// The type name the service was created with.
    pub name: String,
    /// `size_of` the type (of one element for a slice).
    pub size: usize,
    /// `align_of` the type.
    pub alignment: usize,
    /// Whether the part is a slice of elements of this type.
    pub slice: bool,
}

impl TypeInfo {
    fn of(detail: &iceoryx2::service::static_config::message_type_details::TypeDetail) -> Self {
        use iceoryx2::service::static_config::message_type_details::TypeVariant;
        Self {
            name: detail.type_name().to_string(),
            size: detail.size(),
            alignment: detail.alignment(),
            slice: detail.variant() == TypeVariant::Dynamic,
        }
    }
}

/// Static facts about one service of a run, as listed by iceoryx2.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceInfo {
    /// Service name, e.g. `dptco/<run>/varpi/3`.
    pub name: String,
    /// Messaging pattern.
    pub pattern: ServicePattern,
    /// Message layout (pub/sub only): iceoryx2's own header.
    pub header: Option<TypeInfo>,
    /// Message layout (pub/sub only): the user header.
    pub user_header: Option<TypeInfo>,
    /// Message layout (pub/sub only): the payload.
    pub payload: Option<TypeInfo>,
    /// Maximum number of publishers (pub/sub) or notifiers (event).
    pub max_writers: usize,
    /// Maximum number of subscribers (pub/sub) or listeners (event).
    pub max_readers: usize,
    /// Maximum number of nodes that may open the service.
    pub max_nodes: usize,
    /// Whether the observer holds a reader port on the service (false for a service whose
    /// message types it does not know).
    pub observed: bool,
}

/// A node of a run, as listed by iceoryx2.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeInfo {
    /// iceoryx2 node id.
    pub id: u128,
    /// Node name (`coordinator`, `agent-<index>`, [`OBSERVER_NODE_NAME`], ...).
    pub name: String,
    /// Process id of the node's owner.
    pub pid: u32,
    /// Whether the owner process was alive when the node was listed.
    pub alive: bool,
}

/// Kind of a port.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PortRole {
    /// Pub/sub writer.
    Publisher,
    /// Pub/sub reader.
    Subscriber,
    /// Event writer.
    Notifier,
    /// Event reader.
    Listener,
}

impl std::fmt::Display for PortRole {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Publisher => "publisher",
            Self::Subscriber => "subscriber",
            Self::Notifier => "notifier",
            Self::Listener => "listener",
        })
    }
}

/// One port of a service, from the service's dynamic configuration.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PortInfo {
    /// Service name.
    pub service: String,
    /// Pattern of the service.
    pub pattern: ServicePattern,
    /// Kind of port.
    pub role: PortRole,
    /// iceoryx2 port id (for a publisher: the origin carried by its samples).
    pub id: u128,
    /// The node that owns the port; `None` if it is no longer listed.
    pub node: Option<NodeInfo>,
    /// Publishers only: the longest slice the publisher can send, in elements.
    pub max_slice_len: Option<usize>,
}

/// The content of an observed sample, decoded with the wire types.
#[derive(Debug, Clone, PartialEq)]
pub enum WireMessage {
    /// A sample of the clock service.
    Tick(Tick),
    /// A sample of the done service.
    Done(Done),
    /// A sample of an estimate service: its header and its `varpi` values.
    Estimate {
        /// Round tag and sender index.
        header: EstimateHeader,
        /// The estimate.
        varpi: Vec<f64>,
    },
    /// A sample of a key service (masked mode): an agent's public key.
    PublicKey(PublicKey),
}

/// A sample seen by an [`Observer`].
#[derive(Debug, Clone, PartialEq)]
pub struct ObservedSample {
    /// Index of the service in [`Observer::services`].
    pub service: usize,
    /// Port id of the publisher that sent it (see [`Observer::publishers`]).
    pub origin: u128,
    /// The decoded sample.
    pub message: WireMessage,
}

/// A read-only reader port on one pub/sub service.
enum Feed {
    Tick(PubSubService<Svc, Tick, ()>, Subscriber<Svc, Tick, ()>),
    Done(PubSubService<Svc, Done, ()>, Subscriber<Svc, Done, ()>),
    Estimate(EstimateService, EstimateSubscriber),
    Key(KeyService, Subscriber<Svc, PublicKey, ()>),
}

struct FeedPort {
    service: usize,
    feed: Feed,
    /// Number of publishers when they were last listed.
    listed: usize,
}

impl FeedPort {
    fn publisher_count(&self) -> usize {
        match &self.feed {
            Feed::Tick(f, _) => f.dynamic_config().number_of_publishers(),
            Feed::Done(f, _) => f.dynamic_config().number_of_publishers(),
            Feed::Estimate(f, _) => f.dynamic_config().number_of_publishers(),
            Feed::Key(f, _) => f.dynamic_config().number_of_publishers(),
        }
    }
}

struct EventPort {
    service: usize,
    factory: EventService<Svc>,
    listener: Listener<Svc>,
}

/// A read-only observer of a whole run, in the run's [`OBSERVER_SLOTS`].
///
/// [`Observer::attach`] lists every service of the run's iceoryx2 domain, opens the ones whose
/// message types it knows (the wire types of [`dptco_protocol::wire`]) and creates one subscriber or
/// listener on each; it never creates a publisher or a notifier. Then alternate
/// [`Observer::wait`] and [`Observer::drain`]. The publishers, and thereby the sender of every
/// sample, are resolved to their nodes while they are connected ([`Observer::publishers`]).
pub struct Observer {
    run_id: String,
    config: Config,
    services: Vec<ServiceInfo>,
    feeds: Vec<FeedPort>,
    events: Vec<EventPort>,
    waitset: WaitSet<Svc>,
    publishers: Vec<PortInfo>,
    node: Node<Svc>,
}

impl Debug for Observer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Observer")
            .field("run_id", &self.run_id)
            .field("services", &self.services.len())
            .finish_non_exhaustive()
    }
}

impl Observer {
    /// Creates node [`OBSERVER_NODE_NAME`] in the run's domain and attaches to every service
    /// the run has now. Call after the coordinator created the services and before the agents
    /// start, so that no sample is sent before the observer's subscribers exist. Fails if a
    /// known service cannot be opened or its observer slot is taken.
    pub fn attach(run_id: &str) -> Result<Self, IpcError> {
        let config = iceoryx_config(run_id)?;
        let node = create_node(&config, OBSERVER_NODE_NAME)?;
        let mut listed = Vec::new();
        <Svc as iceoryx2::service::Service>::list(&config, |details| {
            listed.push(details.static_details);
            CallbackProgression::Continue
        })
        .map_err(|e| IpcError::OpenService {
            service: format!("dptco/{run_id}/*"),
            reason: format!("service listing failed: {e:?}"),
        })?;
        listed.sort_by(|a, b| {
            (a.name().as_str(), a.messaging_pattern().to_string())
                .cmp(&(b.name().as_str(), b.messaging_pattern().to_string()))
        });
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(|e| IpcError::Node {
                node: OBSERVER_NODE_NAME.to_owned(),
                reason: format!("cannot create a wait set: {e:?}"),
            })?;
        let mut observer = Self {
            run_id: run_id.to_owned(),
            config,
            services: Vec::new(),
            feeds: Vec::new(),
            events: Vec::new(),
            waitset,
            publishers: Vec::new(),
            node,
        };
        for config in &listed {
            observer.open(config)?;
        }
        Ok(observer)
    }

    /// Opens one listed service and creates the reader port if its types are known.
    fn open(
        &mut self,
        config: &iceoryx2::service::static_config::StaticConfig,
    ) -> Result<(), IpcError> {
        use iceoryx2::service::static_config::messaging_pattern::MessagingPattern as Pattern;
        let name = config.name().as_str().to_owned();
        let index = self.services.len();
        let open_error = |e: &dyn Debug| IpcError::OpenService {
            service: name.clone(),
            reason: format!("{e:?}"),
        };
        let service = config.name();
        let mut info = ServiceInfo {
            name: name.clone(),
            pattern: ServicePattern::Other(config.messaging_pattern().to_string()),
            header: None,
            user_header: None,
            payload: None,
            max_writers: 0,
            max_readers: 0,
            max_nodes: 0,
            observed: false,
        };
        match config.messaging_pattern() {
            Pattern::PublishSubscribe(ps) => {
                let types = ps.message_type_details();
                info.pattern = ServicePattern::PublishSubscribe;
                info.header = Some(TypeInfo::of(&types.header));
                info.user_header = Some(TypeInfo::of(&types.user_header));
                let payload = TypeInfo::of(&types.payload);
                info.max_writers = ps.max_publishers();
                info.max_readers = ps.max_subscribers();
                info.max_nodes = ps.max_nodes();
                // SAFETY: `type_name` only returns the names the types were declared with.
                let (tick, done, header, key) = unsafe {
                    (
                        <Tick as ZeroCopySend>::type_name(),
                        <Done as ZeroCopySend>::type_name(),
                        <EstimateHeader as ZeroCopySend>::type_name(),
                        <PublicKey as ZeroCopySend>::type_name(),
                    )
                };
                let user = info.user_header.as_ref().map(|t| t.name.as_str());
                let node = &self.node;
                let feed = if !payload.slice && payload.name == tick {
                    let (f, s) = observer_feed::<Tick>(node, service, &name)?;
                    Some(Feed::Tick(f, s))
                } else if !payload.slice && payload.name == done {
                    let (f, s) = observer_feed::<Done>(node, service, &name)?;
                    Some(Feed::Done(f, s))
                } else if payload.slice && user == Some(header) {
                    let factory = node
                        .service_builder(service)
                        .publish_subscribe::<[f64]>()
                        .user_header::<EstimateHeader>()
                        .open()
                        .map_err(|e| open_error(&e))?;
                    let (f, s) = observer_subscriber(factory, &name)?;
                    Some(Feed::Estimate(f, s))
                } else if !payload.slice && payload.name == key {
                    let (f, s) = observer_feed::<PublicKey>(node, service, &name)?;
                    Some(Feed::Key(f, s))
                } else {
                    None
                };
                info.payload = Some(payload);
                if let Some(feed) = feed {
                    info.observed = true;
                    self.feeds.push(FeedPort {
                        service: index,
                        feed,
                        listed: 0,
                    });
                }
            }
            Pattern::Event(ev) => {
                info.pattern = ServicePattern::Event;
                info.max_writers = ev.max_notifiers();
                info.max_readers = ev.max_listeners();
                info.max_nodes = ev.max_nodes();
                let factory = self
                    .node
                    .service_builder(service)
                    .event()
                    .open()
                    .map_err(|e| open_error(&e))?;
                let listener = factory
                    .listener_builder()
                    .create()
                    .map_err(|e| port_error(&name, "observer listener", e))?;
                info.observed = true;
                self.events.push(EventPort {
                    service: index,
                    factory,
                    listener,
                });
            }
            _ => (),
        }
        self.services.push(info);
        Ok(())
    }

    /// The run observed.
    pub fn run_id(&self) -> &str {
        &self.run_id
    }

    /// Every service the run had when the observer attached, sorted by name and pattern.
    pub fn services(&self) -> &[ServiceInfo] {
        &self.services
    }

    /// Every publisher seen on the observed pub/sub services, with its node as listed when the
    /// observer first saw it: at the first [`Observer::drain`] after the service's number of
    /// publishers changed, or at the first drain of one of its samples. A publisher already
    /// gone by then has no node. Sample origins ([`ObservedSample::origin`]) are ids of these.
    pub fn publishers(&self) -> &[PortInfo] {
        &self.publishers
    }

    /// Blocks until a notifier of the run signals an event service, or `timeout` passes; then
    /// consumes the pending event notifications. Never notifies. Call [`Observer::drain`] next.
    pub fn wait(&self, timeout: Duration) -> Result<(), IpcError> {
        let wait_error = |e: &dyn Debug| IpcError::Receive {
            service: format!("dptco/{}/* (events)", self.run_id),
            reason: format!("{e:?}"),
        };
        if !self.events.is_empty() {
            let mut guards = Vec::with_capacity(self.events.len());
            for port in &self.events {
                guards.push(
                    self.waitset
                        .attach_notification(&port.listener)
                        .map_err(|e| wait_error(&e))?,
                );
            }
            self.waitset
                .wait_and_process_once_with_timeout(|_| CallbackProgression::Stop, timeout)
                .map_err(|e| wait_error(&e))?;
        } else {
            std::thread::sleep(timeout);
        }
        for port in &self.events {
            port.listener
                .try_wait(|_| ())
                .map_err(|e| receive_error(&self.services[port.service].name, e))?;
        }
        Ok(())
    }

    /// Appends every sample waiting in the observer's subscribers to `out`, service by
    /// service in the order of [`Observer::services`] and in sending order within a service;
    /// returns how many were appended.
    pub fn drain(&mut self, out: &mut Vec<ObservedSample>) -> Result<usize, IpcError> {
        // A publisher connects before it sends: list the newcomers while they are connected.
        if self.feeds.iter().any(|f| f.publisher_count() != f.listed) {
            self.register_publishers()?;
        }
        let before = out.len();
        for port in &self.feeds {
            let name = &self.services[port.service].name;
            loop {
                let received = match &port.feed {
                    Feed::Tick(_, s) => s
                        .receive()
                        .map(|o| o.map(|x| (x.origin().value(), WireMessage::Tick(*x.payload())))),
                    Feed::Done(_, s) => s
                        .receive()
                        .map(|o| o.map(|x| (x.origin().value(), WireMessage::Done(*x.payload())))),
                    Feed::Estimate(_, s) => s.receive().map(|o| {
                        o.map(|x| {
                            let message = WireMessage::Estimate {
                                header: *x.user_header(),
                                varpi: x.payload().to_vec(),
                            };
                            (x.origin().value(), message)
                        })
                    }),
                    Feed::Key(_, s) => s.receive().map(|o| {
                        o.map(|x| (x.origin().value(), WireMessage::PublicKey(*x.payload())))
                    }),
                };
                let Some((origin, message)) = received.map_err(|e| receive_error(name, e))? else {
                    break;
                };
                out.push(ObservedSample {
                    service: port.service,
                    origin,
                    message,
                });
            }
        }
        let known = |publishers: &[PortInfo], s: &ObservedSample| {
            publishers.iter().any(|p| p.id == s.origin)
        };
        if !out[before..].iter().all(|s| known(&self.publishers, s)) {
            self.register_publishers()?;
            for s in &out[before..] {
                if !known(&self.publishers, s) {
                    // Already gone: its node can no longer be listed.
                    self.publishers.push(PortInfo {
                        service: self.services[s.service].name.clone(),
                        pattern: ServicePattern::PublishSubscribe,
                        role: PortRole::Publisher,
                        id: s.origin,
                        node: None,
                        max_slice_len: None,
                    });
                }
            }
        }
        Ok(out.len() - before)
    }

    /// Adds the publishers now connected to the observed services to [`Observer::publishers`].
    fn register_publishers(&mut self) -> Result<(), IpcError> {
        let counts: Vec<usize> = self.feeds.iter().map(FeedPort::publisher_count).collect();
        for port in self.ports()? {
            let new = !self.publishers.iter().any(|p| p.id == port.id);
            if port.role == PortRole::Publisher && new {
                self.publishers.push(port);
            }
        }
        for (feed, count) in self.feeds.iter_mut().zip(counts) {
            feed.listed = count;
        }
        Ok(())
    }

    /// Every port now connected to the observed services (the observer's own included), with
    /// its node, service by service.
    pub fn ports(&self) -> Result<Vec<PortInfo>, IpcError> {
        let nodes = self.nodes()?;
        let node_of = |id: u128| nodes.iter().find(|n| n.id == id).cloned();
        let mut ports = Vec::new();
        for port in &self.feeds {
            let name = &self.services[port.service].name;
            match &port.feed {
                Feed::Tick(f, _) => pubsub_ports(f, name, &node_of, &mut ports),
                Feed::Done(f, _) => pubsub_ports(f, name, &node_of, &mut ports),
                Feed::Estimate(f, _) => pubsub_ports(f, name, &node_of, &mut ports),
                Feed::Key(f, _) => pubsub_ports(f, name, &node_of, &mut ports),
            }
        }
        for port in &self.events {
            let name = &self.services[port.service].name;
            let dynamic = port.factory.dynamic_config();
            let mut push = |role, id: u128, node: u128| {
                ports.push(PortInfo {
                    service: name.clone(),
                    pattern: ServicePattern::Event,
                    role,
                    id,
                    node: node_of(node),
                    max_slice_len: None,
                })
            };
            dynamic.list_notifiers(|d| {
                push(PortRole::Notifier, d.notifier_id.value(), d.node_id.value());
                CallbackProgression::Continue
            });
            dynamic.list_listeners(|d| {
                push(PortRole::Listener, d.listener_id.value(), d.node_id.value());
                CallbackProgression::Continue
            });
        }
        ports.sort_by(|a, b| {
            let key = |p: &PortInfo| (p.service.clone(), p.pattern.to_string(), p.role as u8);
            key(a).cmp(&key(b))
        });
        Ok(ports)
    }

    /// Every node of the run's domain that iceoryx2 lists with its details (the observer's
    /// own included).
    pub fn nodes(&self) -> Result<Vec<NodeInfo>, IpcError> {
        let mut nodes = Vec::new();
        Node::<Svc>::list(&self.config, |state| {
            let (id, details, alive) = match &state {
                NodeState::Alive(v) => (v.id(), v.details(), true),
                NodeState::Dead(v) => (v.id(), v.details(), false),
                NodeState::Inaccessible(_) | NodeState::Undefined(_) => {
                    return CallbackProgression::Continue
                }
            };
            if let Some(details) = details {
                nodes.push(NodeInfo {
                    id: id.value(),
                    name: details.name().as_str().to_owned(),
                    pid: details.process_id().value() as u32,
                    alive,
                });
            }
            CallbackProgression::Continue
        })
        .map_err(|e| IpcError::NodeList {
            run: self.run_id.clone(),
            reason: format!("{e:?}"),
        })?;
        Ok(nodes)
    }
}

/// A pub/sub service the observer opened and its subscriber on it.
type ObserverPort<P, H> = (PubSubService<Svc, P, H>, Subscriber<Svc, P, H>);

/// Opens `service` as a pub/sub service of the single-value payload `P` and creates the
/// observer's subscriber on it (`name` is the service's name, for errors).
fn observer_feed<P: Debug + ZeroCopySend>(
    node: &Node<Svc>,
    service: &ServiceName,
    name: &str,
) -> Result<ObserverPort<P, ()>, IpcError> {
    let factory = node
        .service_builder(service)
        .publish_subscribe::<P>()
        .open()
        .map_err(|e| IpcError::OpenService {
            service: name.to_owned(),
            reason: format!("{e:?}"),
        })?;
    observer_subscriber(factory, name)
}

/// The observer's subscriber on a pub/sub service it opened.
fn observer_subscriber<P: Debug + IceoryxSend + ?Sized, H: Debug + ZeroCopySend>(
    factory: PubSubService<Svc, P, H>,
    name: &str,
) -> Result<ObserverPort<P, H>, IpcError> {
    let subscriber = factory
        .subscriber_builder()
        .buffer_size(OBSERVER_BUFFER)
        .create()
        .map_err(|e| port_error(name, "observer subscriber", e))?;
    Ok((factory, subscriber))
}

/// Appends the publishers and subscribers of a pub/sub service to `out`.
fn pubsub_ports<P: Debug + IceoryxSend + ?Sized, H: Debug + ZeroCopySend>(
    factory: &PubSubService<Svc, P, H>,
    service: &str,
    node_of: &dyn Fn(u128) -> Option<NodeInfo>,
    out: &mut Vec<PortInfo>,
) {
    let dynamic = factory.dynamic_config();
    dynamic.list_publishers(|d| {
        out.push(PortInfo {
            service: service.to_owned(),
            pattern: ServicePattern::PublishSubscribe,
            role: PortRole::Publisher,
            id: d.publisher_id.value(),
            node: node_of(d.node_id.value()),
            max_slice_len: Some(d.max_slice_len),
        });
        CallbackProgression::Continue
    });
    dynamic.list_subscribers(|d| {
        out.push(PortInfo {
            service: service.to_owned(),
            pattern: ServicePattern::PublishSubscribe,
            role: PortRole::Subscriber,
            id: d.subscriber_id.value(),
            node: node_of(d.node_id.value()),
            max_slice_len: None,
        });
        CallbackProgression::Continue
    });
}

/// What [`cleanup_run`] removed.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CleanupReport {
    /// Dead nodes of the run whose stale resources were removed.
    pub dead_nodes_removed: usize,
    /// Dead nodes whose stale resources could not be removed.
    pub dead_nodes_failed: usize,
    /// Leftover files and directories of the run that were deleted.
    pub files_removed: Vec<PathBuf>,
}

/// Removes everything a run left behind: first the stale resources of its dead nodes
/// (`Node::list` + `DeadNodeView::try_remove_stale_resources`), then every remaining file of
/// the run's prefix in the shared-memory directory and the iceoryx2 directories. Refuses with
/// [`IpcError::RunInUse`] while any node of the run is alive. Safe to call when nothing is left.
pub fn cleanup_run(run_id: &str) -> Result<CleanupReport, IpcError> {
    let config = iceoryx_config(run_id)?;
    let mut report = CleanupReport::default();
    let mut alive = Vec::new();
    let mut dead = Vec::new();
    Node::<Svc>::list(&config, |state| {
        match state {
            NodeState::Alive(view) => alive.push(
                view.details()
                    .as_ref()
                    .map(|d| d.name().as_str().to_owned())
                    .unwrap_or_else(|| view.id().value().to_string()),
            ),
            NodeState::Dead(view) => dead.push(view),
            NodeState::Inaccessible(id) | NodeState::Undefined(id) => {
                tracing::debug!(run_id, "node {} of the run is not accessible", id.value());
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::NodeList {
        run: run_id.to_owned(),
        reason: format!("{e:?}"),
    })?;
    for view in dead {
        match view.try_remove_stale_resources() {
            Ok(()) => report.dead_nodes_removed += 1,
            Err(e) => {
                tracing::warn!(run_id, "stale resources of a dead node not removed: {e:?}");
                report.dead_nodes_failed += 1;
            }
        }
    }
    if !alive.is_empty() {
        return Err(IpcError::RunInUse {
            run: run_id.to_owned(),
            nodes: alive,
        });
    }
    let node_dir = path_of(&config.global.node_dir());
    for path in leftover_files(run_id) {
        match std::fs::remove_file(&path) {
            Ok(()) => report.files_removed.push(path.clone()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => (),
            Err(source) => return Err(IpcError::Remove { path, source }),
        }
        // A node directory holds only files of its node, hence of this run.
        if let Some(dir) = path.parent() {
            if dir.parent() == Some(node_dir.as_path()) && std::fs::remove_dir(dir).is_ok() {
                report.files_removed.push(dir.to_path_buf());
            }
        }
    }
    Ok(report)
}

/// Files of the run's prefix that exist in the shared-memory directory and in the iceoryx2
/// directories. Empty for an invalid run id.
pub fn leftover_files(run_id: &str) -> Vec<PathBuf> {
    let Ok(config) = iceoryx_config(run_id) else {
        return Vec::new();
    };
    let prefix = run_prefix(run_id);
    let mut found = Vec::new();
    collect_prefixed(Path::new(SHM_DIR), &prefix, 0, &mut found);
    collect_prefixed(&path_of(config.global.root_path()), &prefix, 2, &mut found);
    found.sort();
    found
}

fn path_of(path: &iceoryx2::prelude::Path) -> PathBuf {
    PathBuf::from(String::from_utf8_lossy(path.as_bytes()).into_owned())
}

/// Adds the non-directory entries of `dir` whose name starts with `prefix`, descending into
/// subdirectories up to `depth` levels.
fn collect_prefixed(dir: &Path, prefix: &str, depth: usize, found: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let is_dir = entry.file_type().map(|t| t.is_dir()).unwrap_or(false);
        if is_dir {
            if depth > 0 {
                collect_prefixed(&path, prefix, depth - 1, found);
            }
        } else if entry.file_name().to_string_lossy().starts_with(prefix) {
            found.push(path);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    fn unique_run_id(tag: &str) -> String {
        static NEXT: AtomicUsize = AtomicUsize::new(0);
        format!(
            "t{}-{tag}-{}",
            std::process::id(),
            NEXT.fetch_add(1, Ordering::Relaxed)
        )
    }

    fn ring(run_id: String, n: usize, dim: usize) -> RunConfig {
        RunConfig {
            run_id,
            n_agents: n,
            dim,
            neighbours: (0..n).map(|i| vec![(i + n - 1) % n, (i + 1) % n]).collect(),
        }
    }

    fn deadline(secs: u64) -> Instant {
        Instant::now() + Duration::from_secs(secs)
    }

    #[test]
    fn run_ids_are_validated() {
        assert!(validate_run_id("run_01-A").is_ok());
        assert!(validate_run_id(&"x".repeat(MAX_RUN_ID_LEN)).is_ok());
        for bad in [
            "",
            "a.b",
            "a/b",
            "dé",
            " a",
            &"x".repeat(MAX_RUN_ID_LEN + 1),
        ] {
            let err = validate_run_id(bad).unwrap_err();
            assert!(err.to_string().contains("invalid run id"), "{err}");
        }
    }

    #[test]
    fn run_configs_are_validated() {
        let mut cfg = ring("cfg".into(), 3, 2);
        assert!(cfg.validate().is_ok());
        cfg.neighbours[1].push(1);
        assert!(cfg.validate().is_err());
        cfg.neighbours[1] = vec![0, 0];
        assert!(cfg.validate().is_err());
        cfg.neighbours[1] = vec![3];
        assert!(cfg.validate().is_err());
        cfg.neighbours.pop();
        assert!(cfg.validate().is_err());
    }

    #[test]
    fn lockstep_rounds_between_threads_then_nothing_is_left() {
        const N: usize = 4;
        const ROUNDS: u64 = 50;
        let cfg = ring(unique_run_id("ring"), N, 2);
        let mut coordinator = CoordinatorLink::create(&cfg).unwrap();
        let agents: Vec<_> = (0..N)
            .map(|i| {
                let cfg = cfg.clone();
                std::thread::spawn(move || -> Result<Vec<f64>, IpcError> {
                    let mut link = AgentLink::open(&cfg, i, deadline(20))?;
                    let mut x = vec![i as f64, -(i as f64)];
                    link.publish_estimate(0, 0, &x)?;
                    link.announce_ready()?;
                    let mut nb = vec![Vec::new(); cfg.neighbours[i].len()];
                    loop {
                        let tick = link.wait_tick(deadline(20))?;
                        if tick.kind() == Some(TickKind::Stop) {
                            return Ok(x);
                        }
                        link.read_neighbours(tick.k, tick.stage, &mut nb)?;
                        for d in 0..x.len() {
                            let sum: f64 = nb.iter().map(|v| v[d]).sum();
                            x[d] = (x[d] + sum) / (nb.len() + 1) as f64;
                        }
                        link.publish_estimate(tick.k + 1, tick.stage, &x)?;
                        link.report_done(tick.k, tick.stage, Done::STATUS_OK)?;
                    }
                })
            })
            .collect();
        coordinator.wait_all_ready(deadline(20)).unwrap();
        for k in 0..ROUNDS {
            let tick = Tick {
                kind: TickKind::Run as u32,
                k,
                ..Tick::default()
            };
            coordinator.broadcast(&tick).unwrap();
            coordinator.wait_round(k, 0, deadline(20)).unwrap();
        }
        coordinator.stop().unwrap();
        let mean = (0..N).map(|i| i as f64).sum::<f64>() / N as f64;
        for agent in agents {
            let x = agent.join().unwrap().unwrap();
            assert!(
                (x[0] - mean).abs() < 1e-6 && (x[1] + mean).abs() < 1e-6,
                "{x:?}"
            );
        }
        drop(coordinator);
        assert!(!leftover_files(&cfg.run_id).is_empty());
        cleanup_run(&cfg.run_id).unwrap();
        assert_eq!(leftover_files(&cfg.run_id), Vec::<PathBuf>::new());
    }

    #[test]
    fn failures_are_reported_with_the_agent() {
        let cfg = ring(unique_run_id("fail"), 3, 1);
        let mut coordinator = CoordinatorLink::create(&cfg).unwrap();
        assert!(matches!(
            cleanup_run(&cfg.run_id),
            Err(IpcError::RunInUse { .. })
        ));
        let agents: Vec<_> = (0..3)
            .map(|i| {
                let cfg = cfg.clone();
                std::thread::spawn(move || -> Result<(), IpcError> {
                    let mut link = AgentLink::open(&cfg, i, deadline(20))?;
                    link.publish_estimate(0, 0, &[1.0])?;
                    link.announce_ready()?;
                    let tick = link.wait_tick(deadline(20))?;
                    let mut nb = vec![Vec::new(); 2];
                    link.read_neighbours(tick.k, tick.stage, &mut nb)?;
                    let err = link.read_neighbours(tick.k + 5, 0, &mut nb).unwrap_err();
                    assert!(matches!(err, IpcError::MissingEstimate { .. }), "{err}");
                    if i != 1 {
                        link.report_done(tick.k, tick.stage, Done::STATUS_OK)?;
                    } else {
                        link.report_done(tick.k, tick.stage, 42)?;
                    }
                    match link.wait_tick(deadline(20)) {
                        Err(IpcError::Aborted { .. }) => Ok(()),
                        other => panic!("expected an abort, got {other:?}"),
                    }
                })
            })
            .collect();
        coordinator.wait_all_ready(deadline(20)).unwrap();
        coordinator
            .broadcast(&Tick::control(TickKind::Run, 0))
            .unwrap();
        match coordinator.wait_round(0, 0, deadline(20)) {
            Err(RoundError::Reported {
                agent: 1,
                status: 42,
            }) => (),
            other => panic!("expected agent 1 to report 42, got {other:?}"),
        }
        let start = Instant::now();
        match coordinator.wait_round(1, 0, Instant::now() + Duration::from_millis(300)) {
            Err(RoundError::Timeout { agents }) => assert_eq!(agents, vec![0, 1, 2]),
            other => panic!("expected a timeout, got {other:?}"),
        }
        assert!(start.elapsed() >= Duration::from_millis(300));
        coordinator.abort().unwrap();
        for agent in agents {
            agent.join().unwrap().unwrap();
        }
        drop(coordinator);
        cleanup_run(&cfg.run_id).unwrap();
        assert_eq!(leftover_files(&cfg.run_id), Vec::<PathBuf>::new());
    }

    #[test]
    fn opening_without_a_coordinator_times_out_naming_the_service() {
        let cfg = ring(unique_run_id("nocoord"), 3, 1);
        let start = Instant::now();
        let err =
            AgentLink::open(&cfg, 0, Instant::now() + Duration::from_millis(200)).unwrap_err();
        assert!(start.elapsed() < Duration::from_secs(2));
        match &err {
            IpcError::OpenService { service, reason } => {
                assert_eq!(service, &clock_service_name(&cfg.run_id));
                assert!(reason.contains("DoesNotExist"), "{reason}");
            }
            other => panic!("unexpected {other:?}"),
        }
        cleanup_run(&cfg.run_id).unwrap();
        assert_eq!(leftover_files(&cfg.run_id), Vec::<PathBuf>::new());
    }

    #[test]
    fn dropping_the_coordinator_aborts_the_agents() {
        let cfg = ring(unique_run_id("drop"), 3, 1);
        let mut coordinator = CoordinatorLink::create(&cfg).unwrap();
        let agents: Vec<_> = (0..3)
            .map(|i| {
                let cfg = cfg.clone();
                std::thread::spawn(move || {
                    let link = AgentLink::open(&cfg, i, deadline(20)).unwrap();
                    link.publish_estimate(0, 0, &[0.5]).unwrap();
                    link.announce_ready().unwrap();
                    link.wait_tick(deadline(20))
                })
            })
            .collect();
        coordinator.wait_all_ready(deadline(20)).unwrap();
        drop(coordinator);
        for agent in agents {
            let result = agent.join().unwrap();
            assert!(
                matches!(result, Err(IpcError::Aborted { k: 0, .. })),
                "{result:?}"
            );
        }
        cleanup_run(&cfg.run_id).unwrap();
        assert_eq!(leftover_files(&cfg.run_id), Vec::<PathBuf>::new());
    }

    #[test]
    fn estimates_are_matched_by_tag() {
        let cfg = RunConfig {
            run_id: unique_run_id("tags"),
            n_agents: 2,
            dim: 2,
            neighbours: vec![vec![1], vec![]],
        };
        let coordinator = CoordinatorLink::create(&cfg).unwrap();
        let config = iceoryx_config(&cfg.run_id).unwrap();
        let node = create_node(&config, &agent_node_name(1)).unwrap();
        let name = estimate_service_name(&cfg.run_id, 1);
        let service = node
            .service_builder(&service_name(&name).unwrap())
            .publish_subscribe::<[f64]>()
            .user_header::<EstimateHeader>()
            .open()
            .unwrap();
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(2)
            .create()
            .unwrap();
        let mut port = NeighbourPort {
            agent: 1,
            service: name,
            subscriber: service.subscriber_builder().create().unwrap(),
            ahead: Vec::new(),
            latest: None,
        };
        let publish = |k: u64, agent: u32, len: usize| {
            let mut sample = publisher.loan_slice_uninit(len).unwrap();
            *sample.user_header_mut() = EstimateHeader { k, stage: 0, agent };
            sample
                .write_from_fn(|d| k as f64 + d as f64)
                .send()
                .unwrap();
        };
        let mut out = Vec::new();
        publish(0, 1, 2);
        publish(2, 1, 2);
        assert!(!port.take((1, 0), 2, &mut out).unwrap());
        assert_eq!(port.latest, Some((2, 0)));
        assert!(port.take((2, 0), 2, &mut out).unwrap());
        assert_eq!(out, vec![2.0, 3.0]);
        assert!(!port.take((2, 0), 2, &mut out).unwrap());
        publish(3, 0, 2);
        assert!(matches!(
            port.take((3, 0), 2, &mut out),
            Err(IpcError::BadSample { .. })
        ));
        publish(4, 1, 1);
        assert!(matches!(
            port.take((4, 0), 2, &mut out),
            Err(IpcError::BadSample { .. })
        ));
        drop((port, publisher, service, node, coordinator));
        cleanup_run(&cfg.run_id).unwrap();
        assert_eq!(leftover_files(&cfg.run_id), Vec::<PathBuf>::new());
    }

    #[test]
    fn an_observer_sees_every_sample_and_only_reads() {
        const N: usize = 3;
        const ROUNDS: u64 = 6;
        let cfg = ring(unique_run_id("observe"), N, 2);
        // Links stay on the thread that made them: the clock thread makes the coordinator's
        // and says when its services exist.
        let (created, services_exist) = std::sync::mpsc::channel::<()>();
        let (go, start_rounds) = std::sync::mpsc::channel::<()>();
        let clock_cfg = cfg.clone();
        let clock = std::thread::spawn(move || -> Result<(), RoundError> {
            let mut coordinator = CoordinatorLink::create(&clock_cfg)?;
            created.send(()).unwrap();
            coordinator.wait_all_ready(deadline(20))?;
            start_rounds.recv().unwrap();
            for k in 0..ROUNDS {
                coordinator.broadcast(&Tick::control(TickKind::Run, k))?;
                coordinator.wait_round(k, 0, deadline(20))?;
            }
            coordinator.stop()?;
            Ok(())
        });
        services_exist.recv().unwrap();
        let mut observer = Observer::attach(&cfg.run_id).unwrap();
        assert_eq!(observer.services().len(), 4 + N);
        assert!(observer.services().iter().all(|s| s.observed));
        // The observer slot is taken.
        assert!(matches!(
            Observer::attach(&cfg.run_id),
            Err(IpcError::Port { .. })
        ));
        let agents: Vec<_> = (0..N)
            .map(|i| {
                let cfg = cfg.clone();
                std::thread::spawn(move || -> Result<(), IpcError> {
                    let mut link = AgentLink::open(&cfg, i, deadline(20))?;
                    link.publish_estimate(0, 0, &[i as f64, 0.5])?;
                    link.announce_ready()?;
                    let mut nb = vec![Vec::new(); 2];
                    loop {
                        let tick = link.wait_tick(deadline(20))?;
                        if tick.kind() == Some(TickKind::Stop) {
                            return Ok(());
                        }
                        link.read_neighbours(tick.k, tick.stage, &mut nb)?;
                        link.publish_estimate(tick.k + 1, 0, &[i as f64, tick.k as f64])?;
                        link.report_done(tick.k, tick.stage, Done::STATUS_OK)?;
                    }
                })
            })
            .collect();
        // The rounds start once the observer has seen every agent ready, so that its port
        // listing below finds every process connected, however the threads are scheduled.
        let mut samples = Vec::new();
        let mut ports = None;
        let end = Instant::now() + Duration::from_secs(20);
        let is_ready = |s: &ObservedSample| matches!(&s.message, WireMessage::Done(d) if d.kind() == Some(DoneKind::Ready));
        let is_stop = |s: &ObservedSample| matches!(&s.message, WireMessage::Tick(t) if t.kind() == Some(TickKind::Stop));
        while !samples.iter().any(is_stop) {
            assert!(Instant::now() < end, "no stop tick observed");
            observer.wait(LIVENESS_PERIOD).unwrap();
            observer.drain(&mut samples).unwrap();
            if ports.is_none() && samples.iter().filter(|s| is_ready(s)).count() == N {
                ports = Some(observer.ports().unwrap());
                go.send(()).unwrap();
            }
        }
        clock.join().unwrap().unwrap();
        for agent in agents {
            agent.join().unwrap().unwrap();
        }
        let r = ROUNDS as usize;
        assert_eq!(samples.len(), N * (r + 1) + (r + 2) + N * (r + 2));
        for sample in &samples {
            let service = &observer.services()[sample.service];
            let publisher = observer
                .publishers()
                .iter()
                .find(|p| p.id == sample.origin && p.service == service.name)
                .unwrap();
            let node = publisher.node.as_ref().unwrap().name.as_str();
            match &sample.message {
                WireMessage::Tick(_) => assert_eq!(node, COORDINATOR_NODE_NAME),
                WireMessage::Done(d) => assert_eq!(node, agent_node_name(d.agent as usize)),
                WireMessage::Estimate { header, varpi } => {
                    let j = header.agent as usize;
                    assert_eq!(service.name, estimate_service_name(&cfg.run_id, j));
                    assert_eq!(node, agent_node_name(j));
                    assert_eq!(varpi[0], j as f64);
                }
                WireMessage::PublicKey(k) => panic!("a plain run sent a key: {k:?}"),
            }
        }
        let ports = ports.unwrap();
        for role in [PortRole::Publisher, PortRole::Notifier] {
            assert!(ports
                .iter()
                .filter(|p| p.role == role)
                .all(|p| p.node.as_ref().unwrap().name != OBSERVER_NODE_NAME));
        }
        let observer_ports = ports
            .iter()
            .filter(|p| p.node.as_ref().unwrap().name == OBSERVER_NODE_NAME)
            .count();
        assert_eq!(observer_ports, 4 + N);
        drop(observer);
        cleanup_run(&cfg.run_id).unwrap();
        assert_eq!(leftover_files(&cfg.run_id), Vec::<PathBuf>::new());
    }

    /// With the key exchange, each agent publishes its key after the start-up barrier and
    /// before it is ready; at the first tick every neighbour's key is already there (read
    /// without waiting), so the exchange adds no round. The observer reads the key services too.
    #[test]
    fn keys_are_exchanged_before_the_first_tick() {
        const N: usize = 4;
        let cfg = ring(unique_run_id("keys"), N, 1);
        let options = LinkOptions { key_exchange: true };
        let mut coordinator = CoordinatorLink::create_with(&cfg, &options).unwrap();
        let mut observer = Observer::attach(&cfg.run_id).unwrap();
        assert_eq!(observer.services().len(), 4 + 2 * N);
        assert!(observer.services().iter().all(|s| s.observed));
        let key_of = |i: usize| [i as u8 + 1; 32];
        let agents: Vec<_> = (0..N)
            .map(|i| {
                let cfg = cfg.clone();
                std::thread::spawn(move || -> Result<Vec<[u8; 32]>, IpcError> {
                    let mut link = AgentLink::open_with(&cfg, i, deadline(20), &options)?;
                    link.publish_key(&key_of(i))?;
                    link.publish_estimate(0, 0, &[0.0])?;
                    link.announce_ready()?;
                    let tick = link.wait_tick(deadline(20))?;
                    let keys = link.read_neighbour_keys()?;
                    assert_eq!(link.read_neighbour_keys()?, keys, "keys are kept");
                    let mut nb = vec![Vec::new(); 2];
                    link.read_neighbours(tick.k, tick.stage, &mut nb)?;
                    link.publish_estimate(1, 0, &[0.0])?;
                    link.report_done(tick.k, tick.stage, Done::STATUS_OK)?;
                    link.wait_tick(deadline(20))?;
                    Ok(keys)
                })
            })
            .collect();
        coordinator.wait_all_ready(deadline(20)).unwrap();
        // Every key was sent before its agent was ready: the observer has them all now.
        let mut samples = Vec::new();
        observer.drain(&mut samples).unwrap();
        coordinator
            .broadcast(&Tick::control(TickKind::Run, 0))
            .unwrap();
        coordinator.wait_round(0, 0, deadline(20)).unwrap();
        coordinator.stop().unwrap();
        for (i, agent) in agents.into_iter().enumerate() {
            let keys = agent.join().unwrap().unwrap();
            let expected: Vec<[u8; 32]> = cfg.neighbours[i].iter().map(|&j| key_of(j)).collect();
            assert_eq!(keys, expected, "agent {i}");
        }
        let keys: Vec<PublicKey> = samples
            .iter()
            .filter_map(|s| match &s.message {
                WireMessage::PublicKey(k) => Some(*k),
                _ => None,
            })
            .collect();
        assert_eq!(keys.len(), N, "one key per agent");
        for k in &keys {
            assert_eq!(k.key, key_of(k.agent as usize));
        }
        drop((observer, coordinator));
        cleanup_run(&cfg.run_id).unwrap();
        assert_eq!(leftover_files(&cfg.run_id), Vec::<PathBuf>::new());
    }

    #[test]
    fn foreign_ports_are_refused() {
        let cfg = RunConfig {
            run_id: unique_run_id("foreign"),
            n_agents: 2,
            dim: 3,
            neighbours: vec![vec![1], vec![]],
        };
        let coordinator = CoordinatorLink::create(&cfg).unwrap();
        let config = iceoryx_config(&cfg.run_id).unwrap();
        let intruder = create_node(&config, "intruder").unwrap();
        let name = service_name(&estimate_service_name(&cfg.run_id, 1)).unwrap();
        let service = intruder
            .service_builder(&name)
            .publish_subscribe::<[f64]>()
            .user_header::<EstimateHeader>()
            .open()
            .unwrap();
        let first = service
            .publisher_builder()
            .initial_max_slice_len(3)
            .create()
            .unwrap();
        assert!(service
            .publisher_builder()
            .initial_max_slice_len(3)
            .create()
            .is_err());
        // One slot for the only reader (agent 0), one for an observer, no more.
        let reader = service.subscriber_builder().create().unwrap();
        let observer = service.subscriber_builder().create().unwrap();
        assert!(service.subscriber_builder().create().is_err());
        // The clock has one publisher, the coordinator's.
        let clock = intruder
            .service_builder(&service_name(&clock_service_name(&cfg.run_id)).unwrap())
            .publish_subscribe::<Tick>()
            .open()
            .unwrap();
        assert!(clock.publisher_builder().create().is_err());
        let wrong_type = intruder
            .service_builder(&name)
            .publish_subscribe::<[f32]>()
            .user_header::<EstimateHeader>()
            .open();
        assert!(matches!(
            wrong_type,
            Err(PublishSubscribeOpenError::IncompatibleTypes)
        ));
        drop((
            first,
            reader,
            observer,
            clock,
            service,
            intruder,
            coordinator,
        ));
        cleanup_run(&cfg.run_id).unwrap();
        assert_eq!(leftover_files(&cfg.run_id), Vec::<PathBuf>::new());
    }
}
