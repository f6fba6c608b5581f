//! [`AgentLink`], one agent's end of a run: its estimate (and key) publisher, a subscriber
//! to each neighbour's estimates (and key), the clock subscriber and the done publisher, with
//! the start-up handshake and the checks on the coordinator's node while it waits. Under the
//! per-tick protocol it also waits for its neighbours' estimates: on its own wake-up listener
//! (which the agents it reads notify after publishing) and the clock's listener together, so
//! that an abort ends the wait, checking its neighbours' processes as well.

use crate::error::{receive_error, send_error, IpcError};
use crate::names::{agent_node_name, iceoryx_config, Svc, COORDINATOR_NODE_NAME, LIVENESS_PERIOD};
use crate::ports::{Reader, Writer};
use crate::services::WakeService;
use crate::services::{
    create_node, Access, EstimateSubscriber, HeldServices, KeyService, RunServices, ESTIMATE_BUFFER,
};
use crate::sweep::{remove_dead_nodes, LastOut};
use crate::wait::{liveness_and_pids, wait_on_any, Liveness};
use dptco_os::process::exists as process_exists;
use dptco_protocol::neighbours::{Missing, NeighbourBuffer, Offered};
use dptco_protocol::transport::{AgentPort, Command, LinkOptions, RunConfig, KEY_LEN};
use dptco_wire::message::{Done, DoneKind, EstimateHeader, PublicKey, TickKind, WireTick};
use dptco_wire::tag::Tag;
use iceoryx2::config::Config;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::fmt::Debug;
use std::time::{Duration, Instant};

/// How long an agent that found a neighbour dead keeps waiting for the coordinator's abort
/// before it fails by itself: the coordinator, which checks every agent each
/// [`LIVENESS_PERIOD`], should be the one to name the dead agent.
const NEIGHBOUR_GRACE: Duration = Duration::from_secs(1);

/// Subscription to one neighbour's estimates: the samples are checked here, matched to
/// rounds by the [`NeighbourBuffer`].
struct NeighbourPort {
    service: String,
    subscriber: EstimateSubscriber,
    buffer: NeighbourBuffer,
}

impl NeighbourPort {
    /// Copies the estimate tagged `want` into `out`, looking first among the estimates kept
    /// from earlier reads, then in the subscriber buffer; returns whether it was found.
    fn take(&mut self, want: Tag, dim: usize, out: &mut Vec<f64>) -> Result<bool, IpcError> {
        if self.buffer.take_kept(want, out) {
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
            let agent = self.buffer.neighbour();
            if header.agent as usize != agent || values.len() != dim {
                return Err(IpcError::BadSample {
                    service: self.service.clone(),
                    reason: format!(
                        "expected {dim} values from agent {agent}, got {} values from agent {}",
                        values.len(),
                        header.agent
                    ),
                });
            }
            if self.buffer.offer(header.tag(), values, want, out) == Offered::Matched {
                return Ok(true);
            }
        }
    }
}

/// Subscription to one neighbour's public key (masked mode).
struct KeyPort {
    agent: usize,
    service: String,
    subscriber: Subscriber<Svc, PublicKey, ()>,
    key: Option<[u8; KEY_LEN]>,
}

/// An agent's key-exchange ports (masked mode): the publisher on its own key service and a
/// subscriber on each neighbour's, with the services (its own first); none without the
/// exchange.
struct KeyLinks {
    publisher: Option<(String, Publisher<Svc, PublicKey, ()>)>,
    ports: Vec<KeyPort>,
    services: Vec<KeyService>,
}

impl KeyLinks {
    /// The ports of agent `agent`, which reads `read`, if the run has a key exchange.
    fn open(
        services: &RunServices<'_>,
        agent: usize,
        read: &[usize],
        key_exchange: bool,
    ) -> Result<Self, IpcError> {
        let mut keys = KeyLinks {
            publisher: None,
            ports: Vec::new(),
            services: Vec::new(),
        };
        if !key_exchange {
            return Ok(keys);
        }
        let service = services.key(agent)?;
        keys.publisher = Some((service.name.clone(), service.publisher()?));
        keys.services.push(service);
        for &j in read {
            let service = services.key(j)?;
            keys.ports.push(KeyPort {
                agent: j,
                service: service.name.clone(),
                subscriber: service.subscriber()?,
                key: None,
            });
            keys.services.push(service);
        }
        Ok(keys)
    }
}

/// An agent's wake-up ports: the listener on its own wake-up service and a notifier on the
/// service of each agent that reads it, with the services (its own first).
struct WakeLinks {
    own: (String, Listener<Svc>),
    readers: Vec<(String, Notifier<Svc>)>,
    services: Vec<WakeService>,
}

impl WakeLinks {
    /// The ports of agent `agent` in run `cfg`.
    fn open(services: &RunServices<'_>, cfg: &RunConfig, agent: usize) -> Result<Self, IpcError> {
        let readers: Vec<usize> = (0..cfg.n_agents)
            .filter(|&r| cfg.neighbours[r].contains(&agent))
            .collect();
        let wakes: Vec<WakeService> = std::iter::once(&agent)
            .chain(&readers)
            .map(|&i| services.wake(i))
            .collect::<Result<_, _>>()?;
        let own = (wakes[0].name.clone(), wakes[0].listener()?);
        let readers = wakes[1..]
            .iter()
            .map(|w| Ok((w.name.clone(), w.notifier()?)))
            .collect::<Result<Vec<_>, IpcError>>()?;
        Ok(WakeLinks {
            own,
            readers,
            services: wakes,
        })
    }
}

/// An agent's end of a run: its estimate publisher, its neighbours' subscribers and the clock.
/// Its round methods are those of [`AgentPort`].
pub struct AgentLink {
    cfg: RunConfig,
    config: Config,
    agent: usize,
    agent_u32: u32,
    /// Name of this agent's estimate service.
    estimate_name: String,
    coordinator_names: [String; 1],
    /// Process id of the coordinator, once a node listing has found it alive.
    coordinator_pid: Option<i32>,
    // Ports first: fields drop in order, ports before their services, services before the node.
    estimate_publisher: Publisher<Svc, [f64], EstimateHeader>,
    neighbours: Vec<NeighbourPort>,
    clock: Reader<WireTick>,
    done: Writer<Done>,
    key_publisher: Option<(String, Publisher<Svc, PublicKey, ()>)>,
    key_ports: Vec<KeyPort>,
    /// This agent's wake-up listener and its service's name.
    wake: (String, Listener<Svc>),
    /// A notifier on the wake-up service of each agent that reads this one.
    reader_wakes: Vec<(String, Notifier<Svc>)>,
    /// Whether estimates wake their readers: set by the first per-tick command.
    notify_readers: bool,
    /// A tick that arrived while the agent waited for its neighbours.
    pending_tick: Option<WireTick>,
    /// Node names and, once listed alive, process ids of the neighbours.
    neighbour_names: Vec<String>,
    neighbour_pids: Vec<Option<i32>>,
    /// A neighbour found dead: its index, its state and when.
    dead_neighbour: Option<(usize, &'static str, Instant)>,
    _services: HeldServices,
    _node: Node<Svc>,
    /// Last: the node is gone when it drops.
    _last_out: LastOut,
}

impl AgentLink {
    /// Creates node `agent-<agent>`, opens the run's services, creates the ports, says hello
    /// and blocks until the coordinator reports every agent connected. Then publish the
    /// initial estimate and call [`AgentPort::announce_ready`]. Everything must happen before
    /// `deadline`. The agent may start before the coordinator: until `deadline` it waits for
    /// each service to appear, sleeping between attempts (a bounded back-off). Before its node
    /// exists it removes the stale resources of the run's dead nodes, so that a crashed run's
    /// services are not mistaken for the coordinator's.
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
        remove_dead_nodes(&config, &cfg.run_id);
        let node = create_node(&config, &agent_node_name(agent))?;
        let services = RunServices::new(&node, cfg, Access::Open(deadline));
        let read = &cfg.neighbours[agent];
        let clock = services.clock()?;
        let done = services.done()?;
        // Its own first, then its neighbours'.
        let estimates = std::iter::once(&agent)
            .chain(read)
            .map(|&j| services.estimate(j))
            .collect::<Result<Vec<_>, _>>()?;
        let keys = KeyLinks::open(&services, agent, read, options.key_exchange)?;
        let wakes = WakeLinks::open(&services, cfg, agent)?;
        let estimate_publisher = estimates[0].estimate_publisher(cfg.dim)?;
        let mut neighbours = Vec::with_capacity(read.len());
        for (&j, service) in read.iter().zip(&estimates[1..]) {
            neighbours.push(NeighbourPort {
                service: service.name.clone(),
                subscriber: service.subscriber()?,
                buffer: NeighbourBuffer::new(j, ESTIMATE_BUFFER),
            });
        }
        let link = Self {
            cfg: cfg.clone(),
            _last_out: LastOut::new(&cfg.run_id, &config),
            config,
            agent,
            agent_u32: agent as u32,
            coordinator_names: [COORDINATOR_NODE_NAME.to_owned()],
            coordinator_pid: None,
            estimate_publisher,
            neighbours,
            clock: clock.reader()?,
            done: done.writer()?,
            key_publisher: keys.publisher,
            key_ports: keys.ports,
            estimate_name: estimates[0].name.clone(),
            wake: wakes.own,
            reader_wakes: wakes.readers,
            notify_readers: false,
            pending_tick: None,
            neighbour_names: read.iter().map(|&j| agent_node_name(j)).collect(),
            neighbour_pids: vec![None; read.len()],
            dead_neighbour: None,
            _services: HeldServices::new(clock, done, estimates, keys.services, wakes.services),
            _node: node,
        };
        link.pass_barrier(deadline)
    }

    /// Says hello and waits until `deadline` for the coordinator's start-up barrier (every
    /// agent connected).
    fn pass_barrier(mut self, deadline: Instant) -> Result<Self, IpcError> {
        self.send_done(DoneKind::Hello, Tag::START, Done::STATUS_OK, 0.0)?;
        let tick = self.next_tick(deadline, "the start-up barrier")?;
        match tick.kind() {
            Some(TickKind::Connected) => Ok(self),
            Some(TickKind::Stop | TickKind::Abort) => Err(IpcError::Aborted {
                run: self.cfg.run_id.clone(),
                k: tick.k,
            }),
            _ => Err(IpcError::BadSample {
                service: self.clock.name().to_owned(),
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

    /// The error of a key-exchange call in a run without one.
    fn no_key_exchange(&self) -> IpcError {
        IpcError::InvalidArgument(format!("agent {}: the run has no key exchange", self.agent))
    }

    /// Sends a `kind` report tagged `tag` to the coordinator and wakes it.
    fn send_done(
        &self,
        kind: DoneKind,
        tag: Tag,
        status: u32,
        error_norm: f64,
    ) -> Result<(), IpcError> {
        self.done.send(Done {
            k: tag.k,
            stage: tag.stage,
            agent: self.agent_u32,
            status,
            kind: kind as u32,
            error_norm,
        })
    }

    /// Blocks until a tick arrives, checking the coordinator's node on every periodic wake.
    fn next_tick(&mut self, deadline: Instant, what: &str) -> Result<WireTick, IpcError> {
        if let Some(tick) = self.pending_tick.take() {
            return Ok(tick);
        }
        let mut next_check = Instant::now() + LIVENESS_PERIOD;
        let mut check_now = false;
        loop {
            if let Some(sample) = self.clock.receive()? {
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
            check_now = self.clock.wait(timeout)?;
        }
    }

    /// Checks that the coordinator lives. Once a node listing has found it alive, a check is
    /// a signal-0 probe of its process; only when that process is gone does the agent list the
    /// run's nodes again, to tell "dead" from "gone" and to remove a dead node's resources.
    /// Every agent listing the `N + 1` nodes at every check would cost `O(N^2)` file
    /// operations per check period, which on one core at `N = 96` takes longer than the
    /// period itself.
    fn check_coordinator(&mut self) -> Result<(), IpcError> {
        if let Some(pid) = self.coordinator_pid {
            if process_exists(pid) {
                return Ok(());
            }
        }
        let (states, pids) =
            liveness_and_pids(&self.config, &self.cfg.run_id, &self.coordinator_names)?;
        self.coordinator_pid = pids[0];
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

impl AgentLink {
    /// Takes the clock's pending ticks during a neighbour wait: an abort ends the wait, any
    /// other tick is kept for the next [`AgentPort::wait_tick`].
    fn check_clock(&mut self) -> Result<(), IpcError> {
        while self.pending_tick.is_none() {
            let Some(sample) = self.clock.receive()? else {
                return Ok(());
            };
            let tick = *sample.payload();
            if tick.kind() == Some(TickKind::Abort) {
                return Err(IpcError::Aborted {
                    run: self.cfg.run_id.clone(),
                    k: tick.k,
                });
            }
            self.pending_tick = Some(tick);
        }
        Ok(())
    }

    /// Moves every neighbour's estimate tagged `tag` that is in into `out`; returns whether
    /// all are.
    fn take_neighbours(&mut self, tag: Tag, out: &mut [Vec<f64>]) -> Result<bool, IpcError> {
        let dim = self.cfg.dim;
        let mut all = true;
        for (port, slot) in self.neighbours.iter_mut().zip(out) {
            // A neighbour's estimate already copied out is answered at once.
            all &= port.take(tag, dim, slot)?;
        }
        Ok(all)
    }

    /// Checks that the neighbours live, as [`Self::check_coordinator`] checks the
    /// coordinator: a signal-0 probe of each known process, a node listing only when one is
    /// gone or not known yet. A dead neighbour is remembered; the wait then goes on for
    /// [`NEIGHBOUR_GRACE`], for the coordinator's abort.
    fn check_neighbours(&mut self) -> Result<(), IpcError> {
        if self.dead_neighbour.is_some() {
            return Ok(());
        }
        let all_alive = self
            .neighbour_pids
            .iter()
            .all(|pid| pid.is_some_and(process_exists));
        if all_alive {
            return Ok(());
        }
        let (states, pids) =
            liveness_and_pids(&self.config, &self.cfg.run_id, &self.neighbour_names)?;
        self.neighbour_pids = pids;
        let dead = states
            .iter()
            .enumerate()
            .find_map(|(p, state)| match state {
                Liveness::Alive => None,
                Liveness::Dead => Some((p, "dead")),
                // Every neighbour said hello before the first tick: a node gone is a dead one
                // that another process already removed.
                Liveness::Absent => Some((p, "gone")),
            });
        if let Some((p, state)) = dead {
            let agent = self.cfg.neighbours[self.agent][p];
            tracing::warn!(
                agent = self.agent,
                neighbour = agent,
                state,
                "a neighbour is {state}; waiting for the coordinator's abort"
            );
            self.dead_neighbour = Some((agent, state, Instant::now()));
        }
        Ok(())
    }
}

impl Debug for AgentLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AgentLink")
            .field("run_id", &self.cfg.run_id)
            .field("agent", &self.agent)
            .finish_non_exhaustive()
    }
}

impl AgentPort for AgentLink {
    type Error = IpcError;

    /// Publishes this agent's public key, once, after the start-up barrier and before
    /// [`AgentPort::announce_ready`].
    fn publish_key(&mut self, key: &[u8; KEY_LEN]) -> Result<(), IpcError> {
        let Some((svc, publisher)) = &self.key_publisher else {
            return Err(self.no_key_exchange());
        };
        publisher
            .send_copy(PublicKey {
                agent: self.agent_u32,
                key: *key,
            })
            .map_err(|e| send_error(svc, e))?;
        Ok(())
    }

    /// The public key of each neighbour, in the order of `neighbours[agent]`. Call once the
    /// first tick has arrived: every key was sent before it. Does not block; fails with
    /// [`Missing::Key`] naming the first neighbour whose key is not there.
    fn read_neighbour_keys(&mut self) -> Result<Vec<[u8; KEY_LEN]>, IpcError> {
        if self.key_publisher.is_none() {
            return Err(self.no_key_exchange());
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
            keys.push(port.key.ok_or(Missing::Key {
                neighbour: port.agent,
            })?);
        }
        Ok(keys)
    }

    /// Publishes this agent's estimate `varpi` (exactly `dim` values) tagged `tag`.
    fn publish_estimate(&mut self, tag: Tag, varpi: &[f64]) -> Result<(), IpcError> {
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
            k: tag.k,
            stage: tag.stage,
            agent: self.agent_u32,
        };
        sample
            .write_from_slice(varpi)
            .send()
            .map_err(|e| send_error(svc, e))?;
        if self.notify_readers {
            for (name, notifier) in &self.reader_wakes {
                notifier.notify().map_err(|e| send_error(name, e))?;
            }
        }
        Ok(())
    }

    /// Tells the coordinator that the initial estimate is published and the agent waits for the
    /// first tick.
    fn announce_ready(&mut self) -> Result<(), IpcError> {
        self.send_done(DoneKind::Ready, Tag::START, Done::STATUS_OK, 0.0)
    }

    /// Blocks until the next tick arrives: a [`TickKind::RunTick`] tick is a [`Command::Tick`]
    /// (and from then on each estimate wakes its readers), a [`TickKind::Run`] tick is a
    /// [`Command::Round`], a [`TickKind::Stop`] tick a [`Command::Stop`]. Fails with
    /// [`IpcError::Aborted`] on an abort tick, [`IpcError::CoordinatorDead`] if the coordinator
    /// process died, [`IpcError::Timeout`] at `deadline`.
    fn wait_tick(&mut self, deadline: Instant) -> Result<Command, IpcError> {
        let tick = self.next_tick(deadline, "the next tick")?;
        match tick.kind() {
            Some(TickKind::Run) => Ok(Command::Round {
                tick: tick.tick(),
                stage: tick.stage,
            }),
            Some(TickKind::RunTick) => {
                self.notify_readers = true;
                Ok(Command::Tick { tick: tick.tick() })
            }
            Some(TickKind::Stop) => Ok(Command::Stop { k: tick.k }),
            Some(TickKind::Abort) => Err(IpcError::Aborted {
                run: self.cfg.run_id.clone(),
                k: tick.k,
            }),
            _ => Err(IpcError::BadSample {
                service: self.clock.name().to_owned(),
                reason: format!("unexpected tick {tick:?}"),
            }),
        }
    }

    /// Fills `out[p]` with the estimate of neighbour `neighbours[agent][p]` tagged exactly
    /// `tag`. Estimates with later tags are kept for later calls, earlier ones dropped. Fails
    /// with [`Missing::Estimate`] naming the first neighbour without such an estimate.
    /// Does not block.
    fn read_neighbours(&mut self, tag: Tag, out: &mut [Vec<f64>]) -> Result<(), IpcError> {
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
            if !port.take(tag, dim, slot)? {
                return Err(port.buffer.missing(tag).into());
            }
        }
        Ok(())
    }

    /// Blocks until every neighbour's estimate tagged `tag` is in or `deadline` passes: on
    /// this agent's wake-up listener and the clock's together (an abort ends the wait with
    /// [`IpcError::Aborted`]), checking the coordinator and the neighbours every
    /// [`LIVENESS_PERIOD`]. A neighbour found dead ends the wait with
    /// [`IpcError::NeighbourDead`] if no abort comes within [`NEIGHBOUR_GRACE`].
    fn wait_neighbours(
        &mut self,
        tag: Tag,
        out: &mut [Vec<f64>],
        deadline: Instant,
    ) -> Result<bool, IpcError> {
        if out.len() != self.neighbours.len() {
            return Err(IpcError::InvalidArgument(format!(
                "agent {} has {} neighbours but {} output vectors were given",
                self.agent,
                self.neighbours.len(),
                out.len()
            )));
        }
        let mut next_check = Instant::now() + LIVENESS_PERIOD;
        let mut check_now = false;
        loop {
            self.check_clock()?;
            if self.take_neighbours(tag, out)? {
                return Ok(true);
            }
            let now = Instant::now();
            if check_now || now >= next_check {
                self.check_coordinator()?;
                self.check_neighbours()?;
                next_check = now + LIVENESS_PERIOD;
            }
            let mut until = deadline;
            if let Some((agent, state, since)) = self.dead_neighbour {
                if now >= since + NEIGHBOUR_GRACE {
                    return Err(IpcError::NeighbourDead {
                        run: self.cfg.run_id.clone(),
                        agent,
                        state,
                    });
                }
                until = until.min(since + NEIGHBOUR_GRACE);
            }
            if now >= deadline {
                return Ok(false);
            }
            let timeout = until.min(next_check).saturating_duration_since(now);
            let (wake_name, wake) = &self.wake;
            check_now = wait_on_any(
                &[
                    (wake, wake_name),
                    (self.clock.listener(), self.clock.name()),
                ],
                timeout,
            )?;
        }
    }

    /// Tells the coordinator that this agent waits for a neighbour's estimate tagged `tag`.
    fn report_waiting(&mut self, tag: Tag) -> Result<(), IpcError> {
        self.send_done(DoneKind::Waiting, tag, Done::STATUS_OK, 0.0)
    }

    /// Reports round `tag` to the coordinator with `status` ([`Done::STATUS_OK`] or an error
    /// code) and wakes it.
    fn report_done(&mut self, tag: Tag, status: u32, error_norm: f64) -> Result<(), IpcError> {
        self.send_done(DoneKind::Round, tag, status, error_norm)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::IoxCause;
    use crate::names::clock_service_name;
    use crate::tests::{clean, hand_opened, ring, unique_run_id};
    use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
    use std::time::Duration;

    #[test]
    fn opening_without_a_coordinator_times_out_naming_the_service() {
        let cfg = ring(unique_run_id("nocoord"), 3, 1);
        let start = Instant::now();
        let err =
            AgentLink::open(&cfg, 0, Instant::now() + Duration::from_millis(200)).unwrap_err();
        assert!(start.elapsed() < Duration::from_secs(2));
        match &err {
            IpcError::OpenService { service, cause } => {
                assert_eq!(service, &clock_service_name(&cfg.run_id));
                assert!(
                    matches!(
                        cause,
                        IoxCause::PublishSubscribeOpen(PublishSubscribeOpenError::DoesNotExist)
                    ),
                    "{cause:?}"
                );
                // The message says the cause, once; the error has no separate source.
                assert!(err.to_string().ends_with(": DoesNotExist"), "{err}");
                assert!(std::error::Error::source(&err).is_none());
            }
            other => panic!("unexpected {other:?}"),
        }
        clean(&cfg.run_id);
    }

    #[test]
    fn estimates_are_matched_by_tag() {
        let run = hand_opened("tags", 2, &agent_node_name(1));
        let mut port = NeighbourPort {
            service: run.name.clone(),
            subscriber: run.service.subscriber_builder().create().unwrap(),
            buffer: NeighbourBuffer::new(1, ESTIMATE_BUFFER),
        };
        let publish = |k: u64, agent: u32, len: usize| {
            let mut sample = run.publisher.loan_slice_uninit(len).unwrap();
            *sample.user_header_mut() = EstimateHeader { k, stage: 0, agent };
            sample
                .write_from_fn(|d| k as f64 + d as f64)
                .send()
                .unwrap();
        };
        let t = |k: u64| Tag::new(k, 0);
        let mut out = Vec::new();
        publish(0, 1, 2);
        publish(2, 1, 2);
        assert!(!port.take(t(1), 2, &mut out).unwrap());
        assert_eq!(port.buffer.latest(), Some(t(2)));
        assert!(port.take(t(2), 2, &mut out).unwrap());
        assert_eq!(out, vec![2.0, 3.0]);
        // Asked again, the tag delivered is answered from the caller's copy.
        assert!(port.take(t(2), 2, &mut out).unwrap());
        publish(3, 0, 2);
        assert!(matches!(
            port.take(t(3), 2, &mut out),
            Err(IpcError::BadSample { .. })
        ));
        publish(4, 1, 1);
        assert!(matches!(
            port.take(t(4), 2, &mut out),
            Err(IpcError::BadSample { .. })
        ));
        let run_id = run.cfg.run_id.clone();
        drop((port, run));
        clean(&run_id);
    }
}
