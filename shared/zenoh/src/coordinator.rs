//! [`ZenohCoordinator`], the coordinator's end of a networked run: the hub session, the clock
//! publisher, one subscription to every agent's reports and one to every agent's liveliness
//! token.

use crate::error::ZenohError;
use crate::keys;
use crate::session::{
    open_session, stop_lingering, Feed, Inbox, Incoming, Outlet, Role, SessionSpec,
};
use crate::transport::ZenohLink;
use dptco_engine::clock::Tick;
use dptco_protocol::transport::{
    deadline_missed, worst_norm, CoordinatorPort, RoundError, RunConfig,
};
use dptco_wire::envelope::{open, NetMessage};
use dptco_wire::message::{Done, DoneKind, TickKind, WireTick};
use dptco_wire::tag::Tag;
use std::time::{Duration, Instant};
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;
use zenoh::{Session, Wait};

/// A coordinator wait's failure.
type WaitError = RoundError<ZenohError>;

/// How often start-up messages are repeated until they are answered: a sample published
/// before its subscription reached the publisher's side is lost, so the barrier repeats
/// itself instead of trusting the first send.
pub(crate) const REPEAT: Duration = Duration::from_millis(100);

/// After `Stop`, how long the coordinator waits for the agents to leave before it closes its
/// session (which would otherwise cut the message off).
const LINGER: Duration = Duration::from_secs(3);

/// After `Abort`, the same, shorter: an agent that misses the abort still sees the
/// coordinator's token go. (After a partition the agents cut off cannot answer, so the wait
/// ends when their tokens go; `session::stop_lingering` says what once stalled it instead.)
const LINGER_AFTER_ABORT: Duration = Duration::from_secs(1);

/// Where each agent is in the run, as the coordinator saw it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
struct Member {
    /// Its liveliness token exists.
    alive: bool,
    /// Its token existed and went away.
    gone: bool,
    /// It said it leaves (after `Stop` or `Abort`).
    leaving: bool,
}

/// The coordinator's end of a networked run.
pub struct ZenohCoordinator {
    cfg: RunConfig,
    done_prefix: String,
    alive_prefix: String,
    link: ZenohLink,
    members: Vec<Member>,
    inbox: Inbox,
    clock: Outlet,
    last_k: u64,
    stopped: bool,
    _subscriptions: Vec<Subscriber<()>>,
    _token: LivelinessToken,
    session: Session,
}

impl ZenohCoordinator {
    /// Opens the hub session listening on the link's endpoint, its token, the clock and the
    /// subscriptions. Call before starting any agent.
    pub fn create(cfg: &RunConfig, link: &ZenohLink) -> Result<Self, ZenohError> {
        cfg.validate()?;
        let run = &cfg.run_id;
        let session = open_session(&SessionSpec {
            role: Role::Hub,
            endpoint: &link.endpoint,
            lease: link.lease,
            timeout: link.connect_timeout,
        })?;
        let inbox = Inbox::new();
        let subscriptions = vec![
            inbox.subscribe(&session, &keys::every_done(run), Feed::Done)?,
            inbox.watch(&session, &keys::every_agent_alive(run))?,
        ];
        let token_key = keys::coordinator_alive(run);
        let token = session
            .liveliness()
            .declare_token(token_key.clone())
            .wait()
            .map_err(ZenohError::declare("the liveliness token", &token_key))?;
        let clock = Outlet::declare(&session, keys::clock(run), &link.run_key, link.version)?;
        Ok(ZenohCoordinator {
            cfg: cfg.clone(),
            done_prefix: format!("{}/done", keys::root(run)),
            alive_prefix: format!("{}/alive/agent", keys::root(run)),
            link: link.clone(),
            members: vec![Member::default(); cfg.n_agents],
            inbox,
            clock,
            last_k: 0,
            stopped: false,
            _subscriptions: subscriptions,
            _token: token,
            session,
        })
    }

    fn send(&mut self, tick: WireTick) -> Result<(), ZenohError> {
        self.clock.send(&NetMessage::Tick(tick))?;
        self.last_k = tick.k;
        if matches!(tick.kind(), Some(TickKind::Stop | TickKind::Abort)) {
            self.stopped = true;
        }
        Ok(())
    }

    /// Takes one event (waiting until `deadline`): a report is returned, a liveliness change
    /// is recorded.
    fn next_report(&mut self, deadline: Instant) -> Result<Option<Done>, WaitError> {
        let event = self
            .inbox
            .next(deadline, &self.cfg.run_id)
            .map_err(RoundError::Transport)?;
        match event {
            None => Ok(None),
            Some(Incoming::Liveliness { key, alive }) => {
                if let Some(agent) = keys::index_after(&key, &self.alive_prefix) {
                    if let Some(m) = self.members.get_mut(agent) {
                        // An agent's token comes over its link, which exists by now.
                        if alive && !m.alive {
                            stop_lingering("coordinator");
                        }
                        m.gone |= m.alive && !alive;
                        m.alive = alive;
                    }
                }
                Ok(None)
            }
            Some(Incoming::Sample { key, bytes, .. }) => self.report_of(&key, &bytes).map(Some),
        }
    }

    /// Opens and checks a report that arrived on `key`.
    fn report_of(&self, key: &str, bytes: &[u8]) -> Result<Done, WaitError> {
        let bad = |reason: String| {
            RoundError::Transport(ZenohError::BadSample {
                key: key.to_owned(),
                reason,
            })
        };
        let Some(agent) = keys::index_after(key, &self.done_prefix) else {
            return Err(bad("not a report key of this run".into()));
        };
        if agent >= self.cfg.n_agents {
            return Err(bad(format!("report key of unknown agent {agent}")));
        }
        let message = open(&self.link.run_key, key, bytes).map_err(|refusal| {
            RoundError::Transport(ZenohError::Envelope {
                key: key.to_owned(),
                refusal,
            })
        })?;
        let NetMessage::Done(done) = message else {
            return Err(bad(format!("expected a report, got {message:?}")));
        };
        if done.agent as usize != agent {
            return Err(bad(format!(
                "a report for agent {} on agent {agent}'s key",
                done.agent
            )));
        }
        if done.kind().is_none() {
            return Err(bad(format!("unknown report kind {}", done.kind)));
        }
        if done.status != Done::STATUS_OK {
            return Err(RoundError::Reported {
                agent,
                status: done.status,
            });
        }
        Ok(done)
    }

    /// Waits for a `kind` report tagged `tag` from every agent; `repeat`, if given, is sent
    /// again every [`REPEAT`] while waiting. Fails naming the first agent whose report is
    /// missing and whose token went away, or the agents missing at `deadline`. Returns the
    /// largest error norm of the reports.
    fn collect(
        &mut self,
        kind: DoneKind,
        tag: Tag,
        deadline: Instant,
        repeat: Option<WireTick>,
    ) -> Result<f64, WaitError> {
        let n = self.cfg.n_agents;
        let mut got = vec![false; n];
        let mut worst = 0.0;
        let mut waiting = vec![false; n];
        let mut remaining = n;
        let mut next_repeat = Instant::now() + REPEAT;
        while remaining > 0 {
            if let Some(agent) = (0..n).find(|&a| !got[a] && self.members[a].gone) {
                return Err(RoundError::Lost { agent });
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(deadline_missed((0..n).filter(|&a| !got[a]), &waiting));
            }
            let wake = match repeat {
                Some(tick) if now >= next_repeat => {
                    self.send(tick).map_err(RoundError::Transport)?;
                    next_repeat = now + REPEAT;
                    next_repeat.min(deadline)
                }
                Some(_) => next_repeat.min(deadline),
                None => deadline,
            };
            if let Some(done) = self.next_report(wake)? {
                let agent = done.agent as usize;
                if done.kind() == Some(kind) && done.tag() == tag && !got[agent] {
                    got[agent] = true;
                    remaining -= 1;
                    worst = worst_norm(worst, done.error_norm);
                } else if done.kind() == Some(DoneKind::Waiting) && done.k == tag.k {
                    waiting[agent] = true;
                } else {
                    tracing::trace!(
                        agent,
                        ?done,
                        ?kind,
                        ?tag,
                        "ignoring a report of another round"
                    );
                }
            }
        }
        Ok(worst)
    }

    /// After `Stop` or `Abort`: waits, at most `limit`, until every agent that joined has
    /// said it leaves or is gone, so that closing this session does not cut the message off.
    /// (An agent's own leave report, not its token, ends the wait for it: after a partition
    /// the hub may remove the tokens of agents that already left only when it closes.)
    fn linger(&mut self, limit: Duration) {
        let until = Instant::now() + limit;
        while self.members.iter().any(|m| m.alive && !m.leaving) && Instant::now() < until {
            match self.next_report(until) {
                Ok(Some(done)) if done.kind() == Some(DoneKind::Leaving) => {
                    self.members[done.agent as usize].leaving = true;
                }
                Ok(_) | Err(RoundError::Reported { .. }) => {}
                Err(_) => break,
            }
        }
    }
}

impl CoordinatorPort for ZenohCoordinator {
    type Error = ZenohError;

    /// Waits for a hello from every agent, then repeats [`TickKind::Connected`] until every
    /// agent is ready. An agent is ready once it has received every neighbour's initial
    /// estimate (and key), so every route of the run has carried a message before the first
    /// tick.
    fn wait_all_ready(&mut self, deadline: Instant) -> Result<(), WaitError> {
        self.collect(DoneKind::Hello, Tag::START, deadline, None)?;
        let connected = WireTick::control(TickKind::Connected, 0);
        self.send(connected).map_err(RoundError::Transport)?;
        self.collect(DoneKind::Ready, Tag::START, deadline, Some(connected))
            .map(|_| ())
    }

    fn broadcast(&mut self, tick: &Tick, stage: u32) -> Result<(), ZenohError> {
        self.send(WireTick::round(tick, stage))
    }

    fn broadcast_tick(&mut self, tick: &Tick, last_stage: u32) -> Result<(), ZenohError> {
        self.send(WireTick::whole_tick(tick, last_stage))
    }

    fn wait_round(&mut self, tag: Tag, deadline: Instant) -> Result<f64, WaitError> {
        self.collect(DoneKind::Round, tag, deadline, None)
    }

    fn stop(&mut self) -> Result<(), ZenohError> {
        self.send(WireTick::stop(self.last_k))?;
        self.linger(LINGER);
        Ok(())
    }

    fn abort(&mut self) -> Result<(), ZenohError> {
        self.send(WireTick::abort(self.last_k))?;
        self.linger(LINGER_AFTER_ABORT);
        Ok(())
    }
}

impl Drop for ZenohCoordinator {
    fn drop(&mut self) {
        if !self.stopped {
            if let Err(e) = self.abort() {
                tracing::warn!(run = %self.cfg.run_id, "abort on drop failed: {e}");
            }
        }
        stop_lingering("coordinator");
        if let Err(e) = self.session.close().wait() {
            tracing::debug!(run = %self.cfg.run_id, "closing the session: {e}");
        }
    }
}
