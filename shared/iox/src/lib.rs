//! dptco over iceoryx2: the same-host transport of the round protocol (zero-copy shared
//! memory), an observer of the wire and the cleanup of a run.
//!
//! One run is one coordinator process and `N` agent processes. Every run lives in its own
//! iceoryx2 domain (the config prefix derived from the run id, see [`iceoryx_config`]), so runs
//! never see each other's nodes or services. [`Iceoryx2`] is the round protocol's
//! [`Transport`](dptco_protocol::transport::Transport): its coordinator end is a
//! [`CoordinatorLink`]
//! ([`CoordinatorPort`](dptco_protocol::transport::CoordinatorPort)), its agent ends are
//! [`AgentLink`]s ([`AgentPort`](dptco_protocol::transport::AgentPort)).
//!
//! # Services
//!
//! The coordinator creates every service of the run, with limits sized for `N` agents; agents
//! only open them, and may start before or after the coordinator (they wait for each service
//! to appear). Each service is described once (name, types, limits) and the same description
//! serves to create and to open it.
//!
//! | service                 | pattern                                 | writers               | readers         |
//! |-------------------------|-----------------------------------------|-----------------------|-----------------|
//! | `dptco/<run>/clock`     | pub/sub [`WireTick`]                    | coordinator (1)       | all agents      |
//! | `dptco/<run>/clock`     | event (wakes agents)                    | coordinator           | all agents      |
//! | `dptco/<run>/done`      | pub/sub [`Done`]                        | all agents            | coordinator (1) |
//! | `dptco/<run>/done`      | event (wakes the coordinator)           | all agents            | coordinator     |
//! | `dptco/<run>/varpi/<j>` | pub/sub `[f64]` + [`EstimateHeader`]    | agent `j` only (1)    | agents that list `j` as neighbour |
//! | `dptco/<run>/key/<j>`   | pub/sub [`PublicKey`] (masked mode only)| agent `j` only (1)    | agents that list `j` as neighbour |
//! | `dptco/<run>/wake/<i>`  | event (wakes agent `i`, per-tick protocol) | the agents `i` reads | agent `i` only (1) |
//!
//! The key services exist only when the run is created with [`LinkOptions::key_exchange`] (the
//! masked privacy mode, `dptco_privacy::masks`); each carries exactly one sample, the agent's
//! X25519 public key.
//!
//! An estimate service admits exactly one publisher and exactly as many subscribers as agents
//! that read it plus [`OBSERVER_SLOTS`] read-only observers, so a foreign publisher (or a
//! subscriber beyond those) is refused by iceoryx2. The clock likewise admits one publisher.
//!
//! # Start-up handshake
//!
//! The processes start in any order, within the agents' deadline (`[runtime]
//! connect_timeout_ms` in the binaries):
//!
//! 1. [`CoordinatorLink::create`] removes what a previous run with the same id left behind
//!    (never a file that a live or starting process of the run may own), refuses a run in
//!    which another coordinator lives, accepts the nodes of agents already waiting, and
//!    creates all services, its own ports on the clock and done services first.
//! 2. [`AgentLink::open`] removes the stale resources of the run's dead nodes, opens the
//!    services (retrying with a bounded back-off until they exist), creates its ports, sends
//!    [`DoneKind::Hello`] and blocks until the coordinator has a hello from every agent and
//!    broadcasts [`TickKind::Connected`]. A hello is never lost: an agent sends it only after
//!    it opened its wake-up service, which the coordinator creates after its done subscriber.
//!    At the barrier every subscriber of the run exists, so no estimate published afterwards
//!    can be missed.
//! 3. In the masked mode the agent publishes its public key ([`AgentPort::publish_key`]). The
//!    agent publishes its initial estimate ([`AgentPort::publish_estimate`]) and calls
//!    [`AgentPort::announce_ready`]. Every key is therefore sent before the first tick, and an
//!    agent reads its neighbours' keys ([`AgentPort::read_neighbour_keys`]) when the first tick
//!    arrives, without waiting: the key exchange adds no round.
//! 4. [`CoordinatorPort::wait_all_ready`] returns once every agent is ready; the coordinator
//!    then drives rounds with [`CoordinatorPort::broadcast`] and
//!    [`CoordinatorPort::wait_round`].
//!
//! # Rounds and tags
//!
//! For a round [`Tag`] `(k, stage)` an agent reads its neighbours' estimates tagged exactly
//! `(k, stage)` with [`AgentPort::read_neighbours`], publishes its next estimate under the tag
//! of the next round and reports [`AgentPort::report_done`]. Because the coordinator sends the
//! next tick only after every agent reported the current one, each estimate a round needs is
//! already in the reader's buffer when the tick arrives. A fast neighbour may already have
//! published a later tag; the protocol's [`NeighbourBuffer`] keeps such samples aside for the
//! next read and drops older ones. The transport only checks each sample (sender, length)
//! before handing it to the buffer.
//!
//! # Waiting and liveness
//!
//! Under the per-tick protocol ([`TickKind::RunTick`]) an agent computes a tick's stages one
//! after the other without a coordinator round between them: after each estimate it publishes
//! it notifies the wake-up service of every agent that reads it, and
//! [`AgentPort::wait_neighbours`] blocks on the agent's own wake-up listener and the clock's
//! listener together (one `ppoll` on both sockets, after a take on both), so that a neighbour's
//! estimate and the coordinator's abort both end the wait. It checks the coordinator and its
//! neighbours every [`LIVENESS_PERIOD`]: a signal-0 probe of each process it knows, a node
//! listing only when one is gone or not known yet, `O(1)` per neighbour per check.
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
//! someone removes them. Every link (and the observer) removes the run's files when it is the
//! last of the run to leave, once its node is gone; the coordinator removes a previous run's
//! leftovers when it starts (the `sweep` module argues why neither removes a file that a
//! process of the run still needs). So a run started by hand leaves nothing, whether it
//! succeeds or fails, unless all its processes are killed. A launcher calls [`cleanup_run`]
//! after all its processes have exited. [`leftover_files`] lists what is left of a run on
//! disk.
//! [`runs_with_files`] lists every run that has files on this machine, and [`clean_dead_runs`]
//! removes the leftovers of each one whose processes are all gone (a launcher killed with
//! SIGKILL cleans nothing), never touching a live run.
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
//!
//! # Modules
//!
//! Every module is private; its public items are re-exported here.
//!
//! - `names`: the run's domain, the service variant [`Svc`], node and service names, sizes;
//! - `error`: [`IpcError`];
//! - `services`: each service of a run described once, created or opened;
//! - `ports`: the writing and the reading end of the clock and done services;
//! - `wait`: the listener wait ([`poll_listener`]) and the liveness checks;
//! - `coordinator`: [`CoordinatorLink`];
//! - `agent`: [`AgentLink`];
//! - `transport`: [`Iceoryx2`];
//! - `listing` and `observer`: [`Observer`] and what it reports;
//! - `cleanup`: [`cleanup_run`], [`leftover_files`];
//! - `sweep`: what each process removes when it joins a run and when it leaves it;
//! - `runs`: [`runs_with_files`], [`clean_dead_runs`].
//!
//! [`WireTick`]: dptco_wire::message::WireTick
//! [`Done`]: dptco_wire::message::Done
//! [`EstimateHeader`]: dptco_wire::message::EstimateHeader
//! [`PublicKey`]: dptco_wire::message::PublicKey
//! [`DoneKind::Hello`]: dptco_wire::message::DoneKind::Hello
//! [`TickKind::Connected`]: dptco_wire::message::TickKind::Connected
//! [`LinkOptions::key_exchange`]: dptco_protocol::transport::LinkOptions::key_exchange
//! [`Tag`]: dptco_wire::tag::Tag
//! [`NeighbourBuffer`]: dptco_protocol::neighbours::NeighbourBuffer
//! [`AgentPort::publish_key`]: dptco_protocol::transport::AgentPort::publish_key
//! [`AgentPort::publish_estimate`]: dptco_protocol::transport::AgentPort::publish_estimate
//! [`AgentPort::announce_ready`]: dptco_protocol::transport::AgentPort::announce_ready
//! [`AgentPort::read_neighbour_keys`]: dptco_protocol::transport::AgentPort::read_neighbour_keys
//! [`AgentPort::read_neighbours`]: dptco_protocol::transport::AgentPort::read_neighbours
//! [`AgentPort::report_done`]: dptco_protocol::transport::AgentPort::report_done
//! [`AgentPort::wait_neighbours`]: dptco_protocol::transport::AgentPort::wait_neighbours
//! [`TickKind::RunTick`]: dptco_wire::message::TickKind::RunTick
//! [`CoordinatorPort::wait_all_ready`]: dptco_protocol::transport::CoordinatorPort::wait_all_ready
//! [`CoordinatorPort::broadcast`]: dptco_protocol::transport::CoordinatorPort::broadcast
//! [`CoordinatorPort::wait_round`]: dptco_protocol::transport::CoordinatorPort::wait_round

mod agent;
mod cleanup;
mod coordinator;
mod error;
mod listing;
mod names;
mod observer;
mod ports;
mod runs;
mod services;
mod sweep;
mod transport;
mod wait;

#[cfg(test)]
mod tests;

pub use agent::AgentLink;
pub use cleanup::{cleanup_run, leftover_files, CleanupReport};
pub use coordinator::CoordinatorLink;
pub use error::{IoxCause, IpcError};
pub use listing::{
    NodeInfo, ObservedSample, PortInfo, PortRole, ServiceInfo, ServicePattern, TypeInfo,
};
pub use names::{
    agent_node_name, iceoryx_config, Svc, COORDINATOR_NODE_NAME, LIVENESS_PERIOD, OBSERVER_BUFFER,
    OBSERVER_NODE_NAME, OBSERVER_SLOTS, SHM_DIR,
};
pub use observer::Observer;
pub use runs::{clean_dead_runs, runs_with_files, CleanedRun, DeadRunsReport, LiveRun};
pub use transport::Iceoryx2;
pub use wait::{poll_listener, poll_listeners};
