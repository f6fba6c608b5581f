//! [`CoordinatorLink`], the coordinator's end of a run: it creates every service of the run,
//! broadcasts the clock's ticks and collects the agents' reports, checking on the agents'
//! nodes while it waits.

use crate::error::IpcError;
use crate::names::{agent_node_name, iceoryx_config, Svc, COORDINATOR_NODE_NAME, LIVENESS_PERIOD};
use crate::ports::{Reader, Writer};
use crate::services::{create_node, Access, HeldServices, RunServices};
use crate::sweep::{prepare_for_coordinator, LastOut};
use crate::wait::{liveness_of, Liveness};
use dptco_engine::clock::Tick;
use dptco_protocol::transport::{
    deadline_missed, worst_norm, CoordinatorPort, LinkOptions, RoundError, RunConfig,
};
use dptco_wire::message::{Done, DoneKind, TickKind, WireTick};
use dptco_wire::tag::Tag;
use iceoryx2::config::Config;
use iceoryx2::prelude::*;
use std::fmt::Debug;
use std::time::Instant;

/// A coordinator wait's failure.
type WaitError = RoundError<IpcError>;

/// The coordinator's end of a run: owns every service, broadcasts ticks and collects reports.
/// Its round methods are those of [`CoordinatorPort`].
pub struct CoordinatorLink {
    cfg: RunConfig,
    config: Config,
    agent_names: Vec<String>,
    // Ports first: fields drop in order, ports before their services, services before the node.
    clock: Writer<WireTick>,
    done: Reader<Done>,
    /// Publisher id of each agent's done port, learned from its hello.
    origins: Vec<Option<u128>>,
    last_k: u64,
    stopped: bool,
    /// The largest error norm of the reports collected by the last wait.
    round_norm: f64,
    _services: HeldServices,
    _node: Node<Svc>,
    /// Last: the node is gone when it drops.
    _last_out: LastOut,
}

impl CoordinatorLink {
    /// Creates the coordinator node and every service of the run, with its own ports on them.
    /// Agents may have started before: their live nodes are accepted, and they open the
    /// services as they appear. First removes what a previous run with the same id left (the
    /// stale resources of dead nodes; its files when nothing of the run is alive or starting,
    /// see the `sweep` module). Fails with [`IpcError::RunInUse`] if a node of the run other
    /// than its agents is alive: another coordinator, a live run with this id.
    pub fn create(cfg: &RunConfig) -> Result<Self, IpcError> {
        Self::create_with(cfg, &LinkOptions::default())
    }

    /// [`CoordinatorLink::create`] with optional services: with
    /// [`LinkOptions::key_exchange`] also one key service per agent.
    pub fn create_with(cfg: &RunConfig, options: &LinkOptions) -> Result<Self, IpcError> {
        cfg.validate()?;
        let config = iceoryx_config(&cfg.run_id)?;
        let prepared = prepare_for_coordinator(cfg, &config)?;
        if !prepared.waiting.is_empty() {
            tracing::info!(run = %cfg.run_id, agents = ?prepared.waiting, "agents are waiting for the run's services");
        }
        let node = create_node(&config, COORDINATOR_NODE_NAME)?;
        let n = cfg.n_agents;
        let services = RunServices::new(&node, cfg, Access::Create);
        // The coordinator's ports on the clock and done services exist before any other
        // service: an agent says hello on `done` only once it has opened every service it
        // uses, the last of which (its wake-up service) is created below, so its hello
        // always finds the coordinator's subscriber, whichever process started first.
        let clock = services.clock()?;
        let clock_writer = clock.writer()?;
        let done = services.done()?;
        let done_reader = done.reader()?;
        let estimates = (0..n)
            .map(|j| services.estimate(j))
            .collect::<Result<Vec<_>, _>>()?;
        let keys = (0..n)
            .filter(|_| options.key_exchange)
            .map(|j| services.key(j))
            .collect::<Result<Vec<_>, _>>()?;
        let wakes = (0..n)
            .map(|i| services.wake(i))
            .collect::<Result<Vec<_>, _>>()?;

        Ok(Self {
            cfg: cfg.clone(),
            agent_names: (0..n).map(agent_node_name).collect(),
            clock: clock_writer,
            done: done_reader,
            origins: vec![None; n],
            last_k: 0,
            stopped: false,
            round_norm: 0.0,
            _services: HeldServices::new(clock, done, estimates, keys, wakes),
            _node: node,
            _last_out: LastOut::new(&cfg.run_id, &config),
            config,
        })
    }

    /// The run this link belongs to.
    pub fn run_config(&self) -> &RunConfig {
        &self.cfg
    }

    /// Publishes `tick` to every agent and wakes them. A [`TickKind::Stop`] or
    /// [`TickKind::Abort`] tick marks the run as stopped.
    fn send(&mut self, tick: &WireTick) -> Result<(), IpcError> {
        self.clock.send(*tick)?;
        self.last_k = tick.k;
        if matches!(tick.kind(), Some(TickKind::Stop | TickKind::Abort)) {
            self.stopped = true;
        }
        Ok(())
    }

    /// Waits for a `kind` message tagged `tag` from every agent.
    fn collect(&mut self, kind: DoneKind, tag: Tag, deadline: Instant) -> Result<(), WaitError> {
        let n = self.cfg.n_agents;
        let mut got = vec![false; n];
        let mut waiting = vec![false; n];
        let mut remaining = n;
        self.round_norm = 0.0;
        let mut next_check = Instant::now() + LIVENESS_PERIOD;
        let mut check_now = false;
        loop {
            remaining -= self.drain_done(kind, tag, &mut got, &mut waiting)?;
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
                remaining -= self.drain_done(kind, tag, &mut got, &mut waiting)?;
                if remaining == 0 {
                    return Ok(());
                }
                return Err(deadline_missed((0..n).filter(|&i| !got[i]), &waiting));
            }
            let timeout = deadline.min(next_check).saturating_duration_since(now);
            check_now = self.done.wait(timeout).map_err(RoundError::Transport)?;
        }
    }

    /// Takes every pending report; returns how many agents newly matched. Marks in `waiting`
    /// the agents that said they wait for a neighbour during tick `tag.k`.
    fn drain_done(
        &mut self,
        kind: DoneKind,
        tag: Tag,
        got: &mut [bool],
        waiting: &mut [bool],
    ) -> Result<usize, WaitError> {
        let mut newly = 0;
        loop {
            let sample = self.done.receive().map_err(RoundError::Transport)?;
            let Some(sample) = sample else {
                return Ok(newly);
            };
            let done = *sample.payload();
            let origin = sample.origin().value();
            drop(sample);
            let bad = |reason: String| {
                RoundError::Transport(IpcError::BadSample {
                    service: self.done.name().to_owned(),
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
                self.round_norm = worst_norm(self.round_norm, done.error_norm);
            } else if done_kind == DoneKind::Waiting && done.k == tag.k {
                waiting[agent] = true;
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
    fn check_agents(&self, got: &[bool]) -> Result<(), WaitError> {
        let states = liveness_of(&self.config, &self.cfg.run_id, &self.agent_names)
            .map_err(RoundError::Transport)?;
        for (agent, state) in states.iter().enumerate() {
            let gone = *state == Liveness::Absent && self.origins[agent].is_some();
            if !got[agent] && (*state == Liveness::Dead || gone) {
                return Err(RoundError::Dead { agent });
            }
        }
        Ok(())
    }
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

impl CoordinatorPort for CoordinatorLink {
    type Error = IpcError;

    /// Waits for a hello from every agent, broadcasts [`TickKind::Connected`], then waits until
    /// every agent has published its initial estimate and announced itself ready. Errors name
    /// the dead, failing or missing agents.
    fn wait_all_ready(&mut self, deadline: Instant) -> Result<(), WaitError> {
        self.collect(DoneKind::Hello, Tag::START, deadline)?;
        self.send(&WireTick::control(TickKind::Connected, 0))
            .map_err(RoundError::Transport)?;
        self.collect(DoneKind::Ready, Tag::START, deadline)
    }

    /// Publishes round `(tick.k, stage)` to every agent and wakes them.
    fn broadcast(&mut self, tick: &Tick, stage: u32) -> Result<(), IpcError> {
        self.send(&WireTick::round(tick, stage))
    }

    /// Publishes every stage of `tick` ([`TickKind::RunTick`]) to every agent and wakes them.
    fn broadcast_tick(&mut self, tick: &Tick, last_stage: u32) -> Result<(), IpcError> {
        self.send(&WireTick::whole_tick(tick, last_stage))
    }

    /// Blocks until every agent reported round `tag` or `deadline` passes. Fails with
    /// [`RoundError::Reported`] on the first non-zero status, [`RoundError::Dead`] when an agent
    /// process is found dead, [`RoundError::Timeout`] listing the agents still missing.
    fn wait_round(&mut self, tag: Tag, deadline: Instant) -> Result<f64, WaitError> {
        self.collect(DoneKind::Round, tag, deadline)?;
        Ok(self.round_norm)
    }

    /// Broadcasts [`TickKind::Stop`].
    fn stop(&mut self) -> Result<(), IpcError> {
        self.send(&WireTick::stop(self.last_k))
    }

    /// Broadcasts [`TickKind::Abort`].
    fn abort(&mut self) -> Result<(), IpcError> {
        self.send(&WireTick::abort(self.last_k))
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
