//! [`ZenohAgent`], one agent's end of a networked run: a member session connected to the
//! coordinator, its liveliness token, publishers for its reports, estimates and key, and
//! subscriptions to the clock, to each neighbour's estimates and keys and to the coordinator's
//! token.

use crate::coordinator::REPEAT;
use crate::error::ZenohError;
use crate::keys;
use crate::session::{
    open_session, stop_lingering, Feed, Inbox, Incoming, Outlet, Role, SessionSpec,
};
use crate::transport::ZenohLink;
use dptco_protocol::neighbours::{Missing, NeighbourBuffer, Offered};
use dptco_protocol::transport::{AgentPort, Command, RunConfig, KEY_LEN};
use dptco_wire::envelope::{open, NetMessage};
use dptco_wire::message::{Done, DoneKind, EstimateHeader, PublicKey, TickKind, WireTick};
use dptco_wire::tag::Tag;
use std::collections::VecDeque;
use std::time::{Duration, Instant};
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;
use zenoh::{Session, Wait};

/// How long an agent that saw a neighbour's token go away keeps waiting for the
/// coordinator's abort before it fails by itself, so that the coordinator names the agent.
const NEIGHBOUR_GRACE: Duration = Duration::from_secs(1);

/// Estimates of a later round kept per neighbour.
const KEPT_ESTIMATES: usize = 64;

/// One neighbour's estimates and key as they arrive.
struct Neighbour {
    agent: usize,
    buffer: NeighbourBuffer,
    /// Received and not yet offered to the buffer, in arrival order.
    arrived: VecDeque<(Tag, Vec<f64>)>,
    /// An estimate of it has arrived at least once (the start-up barrier's proof).
    heard: bool,
    /// Its liveliness key.
    alive_key: String,
    /// When its liveliness token went away, if it did.
    gone_since: Option<Instant>,
    key: Option<[u8; KEY_LEN]>,
}

impl Neighbour {
    /// Neighbour `j` of run `run`, nothing heard yet.
    fn new(run: &str, j: usize) -> Self {
        Neighbour {
            agent: j,
            buffer: NeighbourBuffer::new(j, KEPT_ESTIMATES),
            arrived: VecDeque::new(),
            heard: false,
            alive_key: keys::agent_alive(run, j),
            gone_since: None,
            key: None,
        }
    }

    /// Moves the estimate tagged `want` into `out`, if it has arrived.
    fn take(&mut self, want: Tag, out: &mut Vec<f64>) -> bool {
        if self.buffer.take_kept(want, out) {
            return true;
        }
        while let Some((tag, values)) = self.arrived.pop_front() {
            if self.buffer.offer(tag, &values, want, out) == Offered::Matched {
                return true;
            }
        }
        false
    }
}

/// The subscriptions of an agent of run `run` that reads `read`, delivering into `inbox`: the
/// coordinator's liveliness token and the clock, then for each neighbour its token, its
/// estimates and (with the key exchange) its key.
fn subscribe(
    inbox: &Inbox,
    session: &Session,
    run: &str,
    read: &[usize],
    key_exchange: bool,
) -> Result<Vec<Subscriber<()>>, ZenohError> {
    let mut subscriptions = vec![
        inbox.watch(session, &keys::coordinator_alive(run))?,
        inbox.subscribe(session, &keys::clock(run), Feed::Clock)?,
    ];
    for (p, &j) in read.iter().enumerate() {
        subscriptions.push(inbox.watch(session, &keys::agent_alive(run, j))?);
        subscriptions.push(inbox.subscribe(session, &keys::varpi(run, j), Feed::Estimate(p))?);
        if key_exchange {
            let key = keys::public_key(run, j);
            subscriptions.push(inbox.subscribe(session, &key, Feed::Key(p))?);
        }
    }
    Ok(subscriptions)
}

/// Where the agent is in the start-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// Until its neighbours' initial estimates (and keys) are in.
    Gathering,
    /// Ready sent; its own initial estimate is repeated until the first tick.
    Ready,
    /// The first tick came.
    Running,
}

/// One agent's end of a networked run.
pub struct ZenohAgent {
    cfg: RunConfig,
    agent: usize,
    link: ZenohLink,
    connect_deadline: Instant,
    coordinator_alive: String,
    inbox: Inbox,
    ticks: VecDeque<WireTick>,
    neighbours: Vec<Neighbour>,
    done: Outlet,
    estimates: Outlet,
    keys: Option<Outlet>,
    own_key: Option<[u8; KEY_LEN]>,
    /// Its first estimate and the round it is for (the run's first round, or a resumed run's
    /// boundary), repeated until the first tick.
    initial: Option<(Tag, Vec<f64>)>,
    phase: Phase,
    /// The last round the clock asked for.
    last: Option<Tag>,
    _subscriptions: Vec<Subscriber<()>>,
    _token: LivelinessToken,
    session: Session,
}

impl ZenohAgent {
    /// Connects to the coordinator, declares everything this agent publishes and reads, and
    /// says hello until the coordinator answers that every agent is connected. Then publish
    /// the initial estimate (and key) and call [`AgentPort::announce_ready`], all before
    /// `deadline`.
    pub fn open(
        cfg: &RunConfig,
        agent: usize,
        deadline: Instant,
        link: &ZenohLink,
    ) -> Result<Self, ZenohError> {
        cfg.validate()?;
        if agent >= cfg.n_agents {
            return Err(ZenohError::InvalidArgument(format!(
                "agent index {agent} out of range for {} agents",
                cfg.n_agents
            )));
        }
        let run = &cfg.run_id;
        let session = open_session(&SessionSpec {
            role: Role::Member,
            endpoint: &link.endpoint,
            lease: link.lease,
            timeout: deadline.saturating_duration_since(Instant::now()),
        })?;
        // A client's session is open once its link to the coordinator is up.
        stop_lingering("agent");
        let inbox = Inbox::new();
        let read = &cfg.neighbours[agent];
        let subscriptions = subscribe(&inbox, &session, run, read, link.key_exchange)?;
        let token_key = keys::agent_alive(run, agent);
        let token = session
            .liveliness()
            .declare_token(token_key.clone())
            .wait()
            .map_err(ZenohError::declare("the liveliness token", &token_key))?;
        let outlet = |key: String| Outlet::declare(&session, key, &link.run_key, link.version);
        let done = outlet(keys::done(run, agent))?;
        let estimates = outlet(keys::varpi(run, agent))?;
        let key_outlet = if link.key_exchange {
            Some(outlet(keys::public_key(run, agent))?)
        } else {
            None
        };
        let mut port = ZenohAgent {
            cfg: cfg.clone(),
            agent,
            link: link.clone(),
            connect_deadline: deadline,
            coordinator_alive: keys::coordinator_alive(run),
            inbox,
            ticks: VecDeque::new(),
            neighbours: read.iter().map(|&j| Neighbour::new(run, j)).collect(),
            done,
            estimates,
            keys: key_outlet,
            own_key: None,
            initial: None,
            phase: Phase::Gathering,
            last: None,
            _subscriptions: subscriptions,
            _token: token,
            session,
        };
        port.await_connected(deadline)?;
        Ok(port)
    }

    /// Says hello every [`REPEAT`] until the coordinator's `Connected` arrives.
    fn await_connected(&mut self, deadline: Instant) -> Result<(), ZenohError> {
        loop {
            self.send_done(DoneKind::Hello, Tag::START, Done::STATUS_OK)?;
            let wake = (Instant::now() + REPEAT).min(deadline);
            while Instant::now() < wake {
                self.pump(wake)?;
                if let Some(tick) = self.ticks.pop_front() {
                    return match tick.kind() {
                        Some(TickKind::Connected) => Ok(()),
                        Some(TickKind::Abort | TickKind::Stop) => Err(self.aborted(tick.k)),
                        _ => {
                            Err(self
                                .bad_clock(format!("expected the start-up barrier, got {tick:?}")))
                        }
                    };
                }
            }
            if Instant::now() >= deadline {
                return Err(self.timeout("the start-up barrier"));
            }
        }
    }

    fn aborted(&self, k: u64) -> ZenohError {
        ZenohError::Aborted {
            run: self.cfg.run_id.clone(),
            k,
        }
    }

    fn bad_clock(&self, reason: String) -> ZenohError {
        ZenohError::BadSample {
            key: keys::clock(&self.cfg.run_id),
            reason,
        }
    }

    fn timeout(&self, what: &str) -> ZenohError {
        ZenohError::Timeout {
            what: format!("{what} (agent {}, run {:?})", self.agent, self.cfg.run_id),
        }
    }

    fn send_done(&self, kind: DoneKind, tag: Tag, status: u32) -> Result<(), ZenohError> {
        self.send_report(kind, tag, status, 0.0)
    }

    fn send_report(
        &self,
        kind: DoneKind,
        tag: Tag,
        status: u32,
        error_norm: f64,
    ) -> Result<(), ZenohError> {
        self.done.send(&NetMessage::Done(Done {
            k: tag.k,
            stage: tag.stage,
            agent: self.agent as u32,
            status,
            kind: kind as u32,
            error_norm,
        }))
    }

    /// Reports a transport failure of the current round to the coordinator, so that the run
    /// stops naming this agent, and returns the error.
    fn failed(&self, e: ZenohError) -> ZenohError {
        let tag = self.last.unwrap_or(Tag::START);
        let kind = if self.last.is_some() {
            DoneKind::Round
        } else {
            DoneKind::Ready
        };
        if !matches!(
            e,
            ZenohError::CoordinatorGone { .. } | ZenohError::Aborted { .. }
        ) {
            let _ = self.send_done(kind, tag, Done::STATUS_TRANSPORT);
        }
        e
    }

    /// Takes one event, waiting until `deadline`, and files it: a tick in the tick queue, an
    /// estimate or key with its neighbour. Fails on a sample that does not open or does not
    /// fit, and when the coordinator's token goes away.
    fn pump(&mut self, deadline: Instant) -> Result<(), ZenohError> {
        let Some(event) = self.inbox.next(deadline, &self.cfg.run_id)? else {
            return Ok(());
        };
        let (feed, key, bytes) = match event {
            Incoming::Liveliness { key, alive } => {
                if key == self.coordinator_alive && !alive {
                    return Err(ZenohError::CoordinatorGone {
                        run: self.cfg.run_id.clone(),
                    });
                }
                if !alive {
                    if let Some(n) = self.neighbours.iter_mut().find(|n| n.alive_key == key) {
                        n.gone_since.get_or_insert_with(Instant::now);
                    }
                }
                return Ok(());
            }
            Incoming::Sample { feed, key, bytes } => (feed, key, bytes),
        };
        let message =
            open(&self.link.run_key, &key, &bytes).map_err(|refusal| ZenohError::Envelope {
                key: key.clone(),
                refusal,
            })?;
        let bad = |reason: String| ZenohError::BadSample {
            key: key.clone(),
            reason,
        };
        match (feed, message) {
            (Feed::Clock, NetMessage::Tick(tick)) => self.ticks.push_back(tick),
            (Feed::Estimate(p), NetMessage::Estimate { header, varpi }) => {
                let n = &mut self.neighbours[p];
                if header.agent as usize != n.agent || varpi.len() != self.cfg.dim {
                    return Err(bad(format!(
                        "expected {} values from agent {}, got {} values from agent {}",
                        self.cfg.dim,
                        n.agent,
                        varpi.len(),
                        header.agent
                    )));
                }
                // Any estimate proves the route (a resumed run's first one is tagged with its
                // boundary, not the run's first round).
                n.heard = true;
                n.arrived.push_back((header.tag(), varpi));
            }
            (Feed::Key(p), NetMessage::Key(PublicKey { agent, key: value })) => {
                let n = &mut self.neighbours[p];
                if agent as usize != n.agent {
                    return Err(bad(format!(
                        "expected the key of agent {}, got one from agent {agent}",
                        n.agent
                    )));
                }
                if n.key.is_some_and(|k| k != value) {
                    return Err(bad(format!("agent {agent} sent a second, different key")));
                }
                n.key = Some(value);
            }
            (_, message) => return Err(bad(format!("unexpected message {message:?}"))),
        }
        Ok(())
    }

    /// Tells the coordinator that this agent has the run's end and leaves.
    fn leave(&self) {
        let tag = self.last.unwrap_or(Tag::START);
        if let Err(e) = self.send_done(DoneKind::Leaving, tag, Done::STATUS_OK) {
            tracing::debug!(agent = self.agent, "cannot say it leaves: {e}");
        }
    }

    /// Whether every neighbour's initial estimate (and key) has arrived.
    fn gathered(&self) -> bool {
        self.neighbours
            .iter()
            .all(|n| n.heard && (!self.link.key_exchange || n.key.is_some()))
    }

    /// Sends the initial estimate (and key) again, for neighbours whose subscription reached
    /// this agent's side after the first send.
    fn repeat_start(&self) -> Result<(), ZenohError> {
        if let (Some(outlet), Some(key)) = (&self.keys, self.own_key) {
            outlet.send(&NetMessage::Key(PublicKey {
                agent: self.agent as u32,
                key,
            }))?;
        }
        if let Some((tag, initial)) = &self.initial {
            self.send_estimate(*tag, initial)?;
        }
        Ok(())
    }

    fn send_estimate(&self, tag: Tag, varpi: &[f64]) -> Result<(), ZenohError> {
        self.estimates.send(&NetMessage::Estimate {
            header: EstimateHeader {
                k: tag.k,
                stage: tag.stage,
                agent: self.agent as u32,
            },
            varpi: varpi.to_vec(),
        })
    }

    fn next_tick(&mut self, deadline: Instant) -> Result<WireTick, ZenohError> {
        let mut next_repeat = Instant::now() + REPEAT;
        loop {
            while let Some(tick) = self.ticks.pop_front() {
                if tick.kind() != Some(TickKind::Connected) {
                    return Ok(tick);
                }
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(self.timeout("the next tick"));
            }
            // Until the first tick, the initial estimate and the ready report are repeated.
            if self.phase == Phase::Ready && now >= next_repeat {
                self.repeat_start()?;
                self.send_done(DoneKind::Ready, Tag::START, Done::STATUS_OK)?;
                next_repeat = now + REPEAT;
            }
            let wake = if self.phase == Phase::Ready {
                next_repeat.min(deadline)
            } else {
                deadline
            };
            self.pump(wake)?;
        }
    }
}

impl AgentPort for ZenohAgent {
    type Error = ZenohError;

    fn publish_key(&mut self, key: &[u8; KEY_LEN]) -> Result<(), ZenohError> {
        let Some(outlet) = &self.keys else {
            return Err(ZenohError::InvalidArgument(format!(
                "agent {}: the run has no key exchange",
                self.agent
            )));
        };
        outlet.send(&NetMessage::Key(PublicKey {
            agent: self.agent as u32,
            key: *key,
        }))?;
        self.own_key = Some(*key);
        Ok(())
    }

    /// Every neighbour's key, in the order of the run's neighbour list: they all arrived before
    /// this agent announced itself ready.
    fn read_neighbour_keys(&mut self) -> Result<Vec<[u8; KEY_LEN]>, ZenohError> {
        if self.keys.is_none() {
            return Err(ZenohError::InvalidArgument(format!(
                "agent {}: the run has no key exchange",
                self.agent
            )));
        }
        self.neighbours
            .iter()
            .map(|n| {
                n.key
                    .ok_or(ZenohError::Missing(Missing::Key { neighbour: n.agent }))
            })
            .collect()
    }

    fn publish_estimate(&mut self, tag: Tag, varpi: &[f64]) -> Result<(), ZenohError> {
        if varpi.len() != self.cfg.dim {
            return Err(ZenohError::InvalidArgument(format!(
                "agent {} published {} values, the run dimension is {}",
                self.agent,
                varpi.len(),
                self.cfg.dim
            )));
        }
        if self.phase == Phase::Gathering && self.initial.is_none() {
            self.initial = Some((tag, varpi.to_vec()));
        }
        self.send_estimate(tag, varpi)
    }

    /// Waits, repeating its own initial estimate (and key), until every neighbour's has
    /// arrived, then reports ready: every route into this agent has carried a message.
    fn announce_ready(&mut self) -> Result<(), ZenohError> {
        let deadline = self.connect_deadline;
        while !self.gathered() {
            let now = Instant::now();
            if now >= deadline {
                let missing: Vec<usize> = self
                    .neighbours
                    .iter()
                    .filter(|n| !n.heard || (self.link.key_exchange && n.key.is_none()))
                    .map(|n| n.agent)
                    .collect();
                return Err(self.failed(
                    self.timeout(&format!("the initial estimates of agents {missing:?}")),
                ));
            }
            let wake = (now + REPEAT).min(deadline);
            while Instant::now() < wake && !self.gathered() {
                if let Err(e) = self.pump(wake) {
                    return Err(self.failed(e));
                }
            }
            if !self.gathered() {
                self.repeat_start()?;
            }
        }
        self.phase = Phase::Ready;
        self.send_done(DoneKind::Ready, Tag::START, Done::STATUS_OK)
    }

    /// The clock's next command. Ticks must move forward: a run tick at or before the last
    /// one is refused (a replayed or foreign clock).
    fn wait_tick(&mut self, deadline: Instant) -> Result<Command, ZenohError> {
        let tick = match self.next_tick(deadline) {
            Ok(tick) => tick,
            Err(e) => return Err(self.failed(e)),
        };
        match tick.kind() {
            Some(kind @ (TickKind::Run | TickKind::RunTick)) => {
                let tag = tick.tag();
                if self.last.is_some_and(|last| tag <= last) {
                    let what = if kind == TickKind::Run {
                        "round"
                    } else {
                        "tick"
                    };
                    let e = self.bad_clock(format!(
                        "{what} {tag} after round {}: the clock went backwards",
                        self.last.unwrap_or_default()
                    ));
                    return Err(self.failed(e));
                }
                self.last = Some(tag);
                self.phase = Phase::Running;
                Ok(if kind == TickKind::Run {
                    Command::Round {
                        tick: tick.tick(),
                        stage: tick.stage,
                    }
                } else {
                    Command::Tick { tick: tick.tick() }
                })
            }
            Some(TickKind::Stop) => {
                self.leave();
                Ok(Command::Stop { k: tick.k })
            }
            Some(TickKind::Abort) => {
                self.leave();
                Err(self.aborted(tick.k))
            }
            _ => {
                let e = self.bad_clock(format!("unexpected tick {tick:?}"));
                Err(self.failed(e))
            }
        }
    }

    /// Fills `out[p]` with the `p`-th neighbour's estimate tagged `tag`, waiting for it at
    /// most the link's read timeout: across hosts, a tick and an estimate travel on different
    /// links and may arrive in either order.
    fn read_neighbours(&mut self, tag: Tag, out: &mut [Vec<f64>]) -> Result<(), ZenohError> {
        if out.len() != self.neighbours.len() {
            return Err(ZenohError::InvalidArgument(format!(
                "agent {} has {} neighbours but {} output vectors were given",
                self.agent,
                self.neighbours.len(),
                out.len()
            )));
        }
        let deadline = Instant::now() + self.link.read_timeout;
        for (p, slot) in out.iter_mut().enumerate() {
            while !self.neighbours[p].take(tag, slot) {
                if Instant::now() >= deadline {
                    let missing = self.neighbours[p].buffer.missing(tag);
                    return Err(self.failed(ZenohError::Missing(missing)));
                }
                if let Err(e) = self.pump(deadline) {
                    return Err(self.failed(e));
                }
            }
        }
        Ok(())
    }

    /// Waits until `deadline` for every neighbour's estimate tagged `tag`, filing whatever
    /// arrives meanwhile: an abort tick ends the wait, another tick is kept for
    /// [`AgentPort::wait_tick`]; a neighbour whose token went away ends it after
    /// [`NEIGHBOUR_GRACE`] without an abort.
    fn wait_neighbours(
        &mut self,
        tag: Tag,
        out: &mut [Vec<f64>],
        deadline: Instant,
    ) -> Result<bool, ZenohError> {
        if out.len() != self.neighbours.len() {
            return Err(ZenohError::InvalidArgument(format!(
                "agent {} has {} neighbours but {} output vectors were given",
                self.agent,
                self.neighbours.len(),
                out.len()
            )));
        }
        for (p, slot) in out.iter_mut().enumerate() {
            while !self.neighbours[p].take(tag, slot) {
                if let Some(k) = self
                    .ticks
                    .iter()
                    .find(|t| t.kind() == Some(TickKind::Abort))
                    .map(|t| t.k)
                {
                    self.leave();
                    return Err(self.aborted(k));
                }
                let now = Instant::now();
                let gone = self
                    .neighbours
                    .iter()
                    .filter_map(|n| n.gone_since.map(|since| (n.agent, since)))
                    .min_by_key(|(_, since)| *since);
                let mut until = deadline;
                if let Some((agent, since)) = gone {
                    if now >= since + NEIGHBOUR_GRACE {
                        return Err(ZenohError::NeighbourGone {
                            run: self.cfg.run_id.clone(),
                            agent,
                        });
                    }
                    until = until.min(since + NEIGHBOUR_GRACE);
                }
                if now >= deadline {
                    return Ok(false);
                }
                if let Err(e) = self.pump(until) {
                    return Err(self.failed(e));
                }
            }
        }
        Ok(true)
    }

    fn report_waiting(&mut self, tag: Tag) -> Result<(), ZenohError> {
        self.send_done(DoneKind::Waiting, tag, Done::STATUS_OK)
    }

    fn report_done(&mut self, tag: Tag, status: u32, error_norm: f64) -> Result<(), ZenohError> {
        self.send_report(DoneKind::Round, tag, status, error_norm)
    }
}

impl Drop for ZenohAgent {
    fn drop(&mut self) {
        stop_lingering("agent");
        if let Err(e) = self.session.close().wait() {
            tracing::debug!(agent = self.agent, "closing the session: {e}");
        }
    }
}
