//! The in-process transport: every port of a run in one process.
//!
//! Messages go into per-reader queues exactly as a publish/subscribe transport delivers them:
//! every tick to every agent, every estimate to each agent that lists its publisher as a
//! neighbour, every report to the coordinator. It has two modes:
//!
//! - [`Memory::new`]: one thread, nothing blocks. On one thread a message that is not there
//!   when it is read can never arrive, so a missing message is an error at once (a protocol
//!   bug, or an agent that stopped), never a wait. The simulator drives this mode with the
//!   same loops as the processes ([`crate::drive`]), stage by stage.
//! - [`Memory::threaded`]: the coordinator and every agent on threads of their own, as the
//!   processes of a run. Each reader (every agent, and the coordinator) has its own wake-up
//!   (a [`Condvar`] on the run's lock), notified when something is queued for it; a wait
//!   blocks until what it needs is in or its deadline, measured on the given [`Clock`],
//!   passes. The per-tick protocol, pacing and deadlines then run in one process.

use crate::clock::{real_deadline, Clock};
use crate::neighbours::{Missing, NeighbourBuffer, Offered};
use crate::transport::{
    deadline_missed, worst_norm, AgentPort, Command, ConfigError, CoordinatorPort, LinkOptions,
    RoundError, RunConfig, Transport, KEY_LEN,
};
use dptco_engine::clock::Tick;
use dptco_wire::message::{Done, DoneKind, TickKind, WireTick};
use dptco_wire::tag::Tag;
use std::collections::VecDeque;
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::time::Instant;
use thiserror::Error;

/// Estimates of later rounds a reader keeps per neighbour (as the shared-memory transport).
const AHEAD: usize = 4;

/// Failures of the in-process transport.
#[derive(Debug, Error, PartialEq)]
pub enum MemoryError {
    /// The run's shape is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// An agent was opened before the coordinator created the run.
    #[error("no run exists yet: create the coordinator's end first")]
    NoRun,
    /// An agent index is out of range.
    #[error("agent index {agent} out of range for {n} agents")]
    UnknownAgent {
        /// The index.
        agent: usize,
        /// Agents in the run.
        n: usize,
    },
    /// An agent waited for a tick that had not been sent (one thread).
    #[error("agent {agent}: no tick was sent")]
    NoTick {
        /// Agent index.
        agent: usize,
    },
    /// An agent's wait for the next tick reached its deadline (threads).
    #[error("agent {agent}: no tick came before the deadline")]
    TickDeadline {
        /// Agent index.
        agent: usize,
    },
    /// The coordinator aborted the run.
    #[error("the run was aborted by the coordinator at k={k}")]
    Aborted {
        /// Tick of the abort.
        k: u64,
    },
    /// A neighbour's estimate or key that a round needs is not there.
    #[error(transparent)]
    Missing(#[from] Missing),
    /// A call does not fit the run (length, mode).
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
}

/// Estimates in flight from one neighbour to one reader, oldest first.
type Inbox = VecDeque<(Tag, Vec<f64>)>;

/// Everything in flight in a run.
#[derive(Debug)]
struct Board {
    cfg: RunConfig,
    key_exchange: bool,
    /// Ticks not yet taken, per agent.
    ticks: Vec<VecDeque<WireTick>>,
    /// Reports not yet taken by the coordinator.
    done: VecDeque<Done>,
    /// Estimates not yet taken, per reader and neighbour position: `(tag, values)`.
    estimates: Vec<Vec<Inbox>>,
    /// Public keys sent so far, per agent.
    keys: Vec<Option<[u8; KEY_LEN]>>,
    last_k: u64,
}

impl Board {
    fn send_done(&mut self, agent: usize, kind: DoneKind, tag: Tag, status: u32, error_norm: f64) {
        self.done.push_back(Done {
            k: tag.k,
            stage: tag.stage,
            agent: agent as u32,
            status,
            kind: kind as u32,
            error_norm,
        });
    }

    fn broadcast(&mut self, tick: WireTick) {
        self.last_k = tick.k;
        for queue in &mut self.ticks {
            queue.push_back(tick);
        }
    }

    /// The tick of an abort waiting in agent `agent`'s queue, if there is one.
    fn abort_for(&self, agent: usize) -> Option<u64> {
        self.ticks[agent]
            .iter()
            .find(|t| t.kind() == Some(TickKind::Abort))
            .map(|t| t.k)
    }
}

/// One created run: its board, one wake-up per reader, and (threads) the clock of its
/// deadlines.
struct Run {
    board: Mutex<Board>,
    /// Agent `i` waits on `wakes[i]`, the coordinator on the last one.
    wakes: Vec<Condvar>,
    /// Set in the threaded mode: waits block, with deadlines on this clock.
    clock: Option<Arc<dyn Clock>>,
}

impl std::fmt::Debug for Run {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Run")
            .field("board", &self.board)
            .field("threaded", &self.clock.is_some())
            .finish()
    }
}

impl Run {
    fn lock(&self) -> MutexGuard<'_, Board> {
        // A thread that panicked holding the lock left the queues consistent (every change
        // is one push or pop): carry on.
        self.board.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// The coordinator's wake-up.
    fn coordinator(&self) -> usize {
        self.wakes.len() - 1
    }

    /// Changes the board with `f`, then wakes the readers `f` names.
    fn change<T>(&self, f: impl FnOnce(&mut Board) -> (T, Wake)) -> T {
        let (value, wake) = f(&mut self.lock());
        match wake {
            Wake::Nobody => {}
            Wake::Coordinator => self.wakes[self.coordinator()].notify_all(),
            Wake::Agents(list) => list.into_iter().for_each(|i| self.wakes[i].notify_all()),
            Wake::AllAgents => self.wakes[..self.coordinator()]
                .iter()
                .for_each(Condvar::notify_all),
        }
        value
    }

    /// Runs `ready` on the board until it gives a value. One thread: once. Threads: again
    /// each time reader `who` is woken, until `deadline` on the run's clock (then `None`).
    fn wait_for<T>(
        &self,
        who: usize,
        deadline: Instant,
        mut ready: impl FnMut(&mut Board) -> Option<T>,
    ) -> Option<T> {
        let mut board = self.lock();
        let Some(clock) = &self.clock else {
            return ready(&mut board);
        };
        let until = real_deadline(clock.as_ref(), deadline);
        loop {
            if let Some(value) = ready(&mut board) {
                return Some(value);
            }
            let left = until.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return None;
            }
            board = self.wakes[who]
                .wait_timeout(board, left)
                .unwrap_or_else(PoisonError::into_inner)
                .0;
        }
    }
}

/// Whom a change of the board concerns.
enum Wake {
    Nobody,
    Coordinator,
    Agents(Vec<usize>),
    AllAgents,
}

/// The in-process transport: [`Transport::create_coordinator`] makes a fresh run, then
/// [`Transport::open_agent`] opens each agent's end of it.
#[derive(Clone, Default)]
pub struct Memory {
    run: Arc<Mutex<Option<Arc<Run>>>>,
    clock: Option<Arc<dyn Clock>>,
}

impl std::fmt::Debug for Memory {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Memory")
            .field("threaded", &self.clock.is_some())
            .finish()
    }
}

impl Memory {
    /// A transport for one thread (nothing blocks), with no run yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// A transport whose ports run on threads of their own (waits block until what they need
    /// is in or their deadline on `clock` passes), with no run yet.
    pub fn threaded(clock: Arc<dyn Clock>) -> Self {
        Memory {
            run: Arc::default(),
            clock: Some(clock),
        }
    }

    fn current(&self) -> Option<Arc<Run>> {
        self.run
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }
}

/// The coordinator's end of an in-process run.
#[derive(Debug)]
pub struct MemoryCoordinator {
    run: Arc<Run>,
}

/// One agent's end of an in-process run.
#[derive(Debug)]
pub struct MemoryAgent {
    run: Arc<Run>,
    agent: usize,
    buffers: Vec<NeighbourBuffer>,
}

impl Transport for Memory {
    type Error = MemoryError;
    type Coordinator = MemoryCoordinator;
    type Agent = MemoryAgent;

    fn create_coordinator(
        &self,
        cfg: &RunConfig,
        options: &LinkOptions,
    ) -> Result<MemoryCoordinator, MemoryError> {
        cfg.validate()?;
        let n = cfg.n_agents;
        let board = Board {
            cfg: cfg.clone(),
            key_exchange: options.key_exchange,
            ticks: vec![VecDeque::new(); n],
            done: VecDeque::new(),
            estimates: cfg
                .neighbours
                .iter()
                .map(|list| vec![VecDeque::new(); list.len()])
                .collect(),
            keys: vec![None; n],
            last_k: 0,
        };
        let run = Arc::new(Run {
            board: Mutex::new(board),
            wakes: (0..=n).map(|_| Condvar::new()).collect(),
            clock: self.clock.clone(),
        });
        *self.run.lock().unwrap_or_else(PoisonError::into_inner) = Some(run.clone());
        Ok(MemoryCoordinator { run })
    }

    fn open_agent(
        &self,
        cfg: &RunConfig,
        agent: usize,
        _deadline: Instant,
        _options: &LinkOptions,
    ) -> Result<MemoryAgent, MemoryError> {
        let run = self.current().ok_or(MemoryError::NoRun)?;
        if run.lock().cfg != *cfg {
            return Err(MemoryError::InvalidArgument(
                "the agent's run configuration differs from the coordinator's".into(),
            ));
        }
        if agent >= cfg.n_agents {
            return Err(MemoryError::UnknownAgent {
                agent,
                n: cfg.n_agents,
            });
        }
        let buffers = cfg.neighbours[agent]
            .iter()
            .map(|&j| NeighbourBuffer::new(j, AHEAD))
            .collect();
        Ok(MemoryAgent {
            run,
            agent,
            buffers,
        })
    }
}

impl MemoryCoordinator {
    /// Takes the reports as they come and checks that each agent sent one `kind` tagged `tag`
    /// by `deadline`; returns the largest error norm among them. A failure report ends the
    /// wait at once.
    fn collect(
        &mut self,
        kind: DoneKind,
        tag: Tag,
        deadline: Instant,
    ) -> Result<f64, RoundError<MemoryError>> {
        let n = self.run.coordinator();
        let mut got = vec![false; n];
        let mut waiting = vec![false; n];
        let mut worst = 0.0;
        let end = self.run.wait_for(self.run.coordinator(), deadline, |b| {
            while let Some(done) = b.done.pop_front() {
                let agent = done.agent as usize;
                if done.status != Done::STATUS_OK {
                    return Some(Err(RoundError::Reported {
                        agent,
                        status: done.status,
                    }));
                }
                if done.kind() == Some(kind) && done.tag() == tag {
                    got[agent] = true;
                    worst = worst_norm(worst, done.error_norm);
                }
                if done.kind() == Some(DoneKind::Waiting) && done.k == tag.k {
                    waiting[agent] = true;
                }
            }
            got.iter().all(|&g| g).then_some(Ok(()))
        });
        match end {
            Some(Ok(())) => Ok(worst),
            Some(Err(e)) => Err(e),
            None => Err(deadline_missed((0..n).filter(|&i| !got[i]), &waiting)),
        }
    }
}

impl CoordinatorPort for MemoryCoordinator {
    type Error = MemoryError;

    fn wait_all_ready(&mut self, deadline: Instant) -> Result<(), RoundError<MemoryError>> {
        self.collect(DoneKind::Ready, Tag::START, deadline)
            .map(|_| ())
    }

    fn broadcast(&mut self, tick: &Tick, stage: u32) -> Result<(), MemoryError> {
        self.run.change(|b| {
            b.broadcast(WireTick::round(tick, stage));
            ((), Wake::AllAgents)
        });
        Ok(())
    }

    fn broadcast_tick(&mut self, tick: &Tick, last_stage: u32) -> Result<(), MemoryError> {
        self.run.change(|b| {
            b.broadcast(WireTick::whole_tick(tick, last_stage));
            ((), Wake::AllAgents)
        });
        Ok(())
    }

    fn wait_round(&mut self, tag: Tag, deadline: Instant) -> Result<f64, RoundError<MemoryError>> {
        self.collect(DoneKind::Round, tag, deadline)
    }

    fn stop(&mut self) -> Result<(), MemoryError> {
        self.run.change(|b| {
            b.broadcast(WireTick::stop(b.last_k));
            ((), Wake::AllAgents)
        });
        Ok(())
    }

    fn abort(&mut self) -> Result<(), MemoryError> {
        self.run.change(|b| {
            b.broadcast(WireTick::abort(b.last_k));
            ((), Wake::AllAgents)
        });
        Ok(())
    }
}

impl AgentPort for MemoryAgent {
    type Error = MemoryError;

    fn publish_key(&mut self, key: &[u8; KEY_LEN]) -> Result<(), MemoryError> {
        let b = &mut self.run.lock();
        if !b.key_exchange {
            return Err(MemoryError::InvalidArgument(format!(
                "agent {}: the run has no key exchange",
                self.agent
            )));
        }
        b.keys[self.agent] = Some(*key);
        Ok(())
    }

    /// Does not block: every key was sent before the agents announced themselves ready.
    fn read_neighbour_keys(&mut self) -> Result<Vec<[u8; KEY_LEN]>, MemoryError> {
        let b = self.run.lock();
        b.cfg.neighbours[self.agent]
            .iter()
            .map(|&j| b.keys[j].ok_or(Missing::Key { neighbour: j }.into()))
            .collect()
    }

    fn publish_estimate(&mut self, tag: Tag, varpi: &[f64]) -> Result<(), MemoryError> {
        let me = self.agent;
        self.run.change(|b| {
            if varpi.len() != b.cfg.dim {
                let e = MemoryError::InvalidArgument(format!(
                    "agent {me} published {} values, the run dimension is {}",
                    varpi.len(),
                    b.cfg.dim
                ));
                return (Err(e), Wake::Nobody);
            }
            let mut readers = Vec::new();
            for (reader, list) in b.cfg.neighbours.iter().enumerate() {
                if let Some(pos) = list.iter().position(|&j| j == me) {
                    b.estimates[reader][pos].push_back((tag, varpi.to_vec()));
                    readers.push(reader);
                }
            }
            (Ok(()), Wake::Agents(readers))
        })
    }

    fn announce_ready(&mut self) -> Result<(), MemoryError> {
        self.send_done(DoneKind::Ready, Tag::START, Done::STATUS_OK, 0.0);
        Ok(())
    }

    fn wait_tick(&mut self, deadline: Instant) -> Result<Command, MemoryError> {
        let me = self.agent;
        let tick = self
            .run
            .wait_for(me, deadline, |b| b.ticks[me].pop_front())
            .ok_or(match self.run.clock {
                None => MemoryError::NoTick { agent: me },
                Some(_) => MemoryError::TickDeadline { agent: me },
            })?;
        match tick.kind() {
            Some(TickKind::Run) => Ok(Command::Round {
                tick: tick.tick(),
                stage: tick.stage,
            }),
            Some(TickKind::RunTick) => Ok(Command::Tick { tick: tick.tick() }),
            Some(TickKind::Stop) => Ok(Command::Stop { k: tick.k }),
            _ => Err(MemoryError::Aborted { k: tick.k }),
        }
    }

    fn read_neighbours(&mut self, tag: Tag, out: &mut [Vec<f64>]) -> Result<(), MemoryError> {
        self.check_outputs(out)?;
        let taken = take_neighbours(
            &mut self.run.lock(),
            self.agent,
            &mut self.buffers,
            tag,
            out,
        );
        match taken {
            None => Ok(()),
            Some(pos) => Err(self.buffers[pos].missing(tag).into()),
        }
    }

    /// One thread: does not block (an estimate that is not there cannot arrive), so a missing
    /// one returns `false` at once, whatever the deadline. Threads: waits for the estimates
    /// until `deadline`. Either way an abort sent by the coordinator ends the wait with
    /// [`MemoryError::Aborted`].
    fn wait_neighbours(
        &mut self,
        tag: Tag,
        out: &mut [Vec<f64>],
        deadline: Instant,
    ) -> Result<bool, MemoryError> {
        self.check_outputs(out)?;
        let (me, buffers) = (self.agent, &mut self.buffers);
        let end = self.run.wait_for(me, deadline, |b| {
            if let Some(k) = b.abort_for(me) {
                return Some(Err(MemoryError::Aborted { k }));
            }
            take_neighbours(b, me, buffers, tag, out)
                .is_none()
                .then_some(Ok(()))
        });
        end.map_or(Ok(false), |r| r.map(|()| true))
    }

    fn report_waiting(&mut self, tag: Tag) -> Result<(), MemoryError> {
        self.send_done(DoneKind::Waiting, tag, Done::STATUS_OK, 0.0);
        Ok(())
    }

    fn report_done(&mut self, tag: Tag, status: u32, error_norm: f64) -> Result<(), MemoryError> {
        self.send_done(DoneKind::Round, tag, status, error_norm);
        Ok(())
    }
}

impl MemoryAgent {
    fn send_done(&self, kind: DoneKind, tag: Tag, status: u32, error_norm: f64) {
        let me = self.agent;
        self.run.change(|b| {
            b.send_done(me, kind, tag, status, error_norm);
            ((), Wake::Coordinator)
        });
    }

    /// Checks that `out` has one vector per neighbour.
    fn check_outputs(&self, out: &[Vec<f64>]) -> Result<(), MemoryError> {
        if out.len() == self.buffers.len() {
            return Ok(());
        }
        Err(MemoryError::InvalidArgument(format!(
            "agent {} has {} neighbours but {} output vectors were given",
            self.agent,
            self.buffers.len(),
            out.len()
        )))
    }
}

/// Fills `out` with every estimate tagged `tag` that reader `me`'s neighbours have sent;
/// returns the position of the first neighbour without one.
fn take_neighbours(
    b: &mut Board,
    me: usize,
    buffers: &mut [NeighbourBuffer],
    tag: Tag,
    out: &mut [Vec<f64>],
) -> Option<usize> {
    for (pos, (buffer, slot)) in buffers.iter_mut().zip(out).enumerate() {
        if buffer.take_kept(tag, slot) {
            continue;
        }
        let queue = &mut b.estimates[me][pos];
        let mut found = false;
        while let Some((got, values)) = queue.pop_front() {
            if buffer.offer(got, &values, tag, slot) == Offered::Matched {
                found = true;
                break;
            }
        }
        if !found {
            return Some(pos);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ring3() -> RunConfig {
        RunConfig {
            run_id: "mem".into(),
            n_agents: 3,
            dim: 1,
            neighbours: vec![vec![1, 2], vec![2, 0], vec![0, 1]],
        }
    }

    fn open_all(cfg: &RunConfig) -> (MemoryCoordinator, Vec<MemoryAgent>) {
        let t = Memory::new();
        let c = t.create_coordinator(cfg, &LinkOptions::default()).unwrap();
        let agents = (0..cfg.n_agents)
            .map(|i| {
                t.open_agent(cfg, i, Instant::now(), &LinkOptions::default())
                    .unwrap()
            })
            .collect();
        (c, agents)
    }

    /// [`open_all`], then every agent publishes its index as its initial estimate and the
    /// start-up completes.
    fn ready_all(cfg: &RunConfig) -> (MemoryCoordinator, Vec<MemoryAgent>) {
        let (mut c, mut agents) = open_all(cfg);
        for (i, a) in agents.iter_mut().enumerate() {
            a.publish_estimate(Tag::START, &[i as f64]).unwrap();
            a.announce_ready().unwrap();
        }
        c.wait_all_ready(Instant::now()).unwrap();
        (c, agents)
    }

    /// [`ready_all`] over the threaded mode, on the operating system's clock.
    fn ready_threaded(cfg: &RunConfig) -> (MemoryCoordinator, Vec<MemoryAgent>) {
        let t = Memory::threaded(Arc::new(crate::clock::SystemClock));
        let options = LinkOptions::default();
        let mut c = t.create_coordinator(cfg, &options).unwrap();
        let mut agents: Vec<MemoryAgent> = (0..cfg.n_agents)
            .map(|i| t.open_agent(cfg, i, Instant::now(), &options).unwrap())
            .collect();
        for (i, a) in agents.iter_mut().enumerate() {
            a.publish_estimate(Tag::START, &[i as f64]).unwrap();
            a.announce_ready().unwrap();
        }
        c.wait_all_ready(Instant::now()).unwrap();
        (c, agents)
    }

    /// Far enough away that only a message ends the wait.
    fn far() -> Instant {
        Instant::now() + std::time::Duration::from_secs(600)
    }

    #[test]
    fn threaded_waits_end_when_what_they_wait_for_comes() {
        let cfg = ring3();
        let (mut c, mut agents) = ready_threaded(&cfg);
        let tick = Tick::default();
        std::thread::scope(|s| {
            let mut a2 = agents.pop().unwrap();
            let mut a1 = agents.pop().unwrap();
            let waiter = s.spawn(move || {
                // Agent 1 waits for the tick, then for agent 2's stage-1 estimate.
                let command = a1.wait_tick(far()).unwrap();
                let mut out = vec![vec![]; 2];
                assert!(a1.wait_neighbours(Tag::new(0, 1), &mut out, far()).unwrap());
                a1.report_done(Tag::new(0, 1), Done::STATUS_OK, 0.5)
                    .unwrap();
                (command, out)
            });
            c.broadcast_tick(&tick, 1).unwrap();
            a2.publish_estimate(Tag::new(0, 1), &[12.0]).unwrap();
            agents[0].publish_estimate(Tag::new(0, 1), &[10.0]).unwrap();
            agents[0]
                .report_done(Tag::new(0, 1), Done::STATUS_OK, 0.25)
                .unwrap();
            a2.report_done(Tag::new(0, 1), Done::STATUS_OK, 0.0)
                .unwrap();
            assert_eq!(c.wait_round(Tag::new(0, 1), far()).unwrap(), 0.5);
            let (command, out) = waiter.join().unwrap();
            assert_eq!(command, Command::Tick { tick });
            // Agent 1 reads agents 2 and 0, in that order.
            assert_eq!(out, vec![vec![12.0], vec![10.0]]);
        });
    }

    #[test]
    fn a_threaded_wait_for_neighbours_ends_with_the_abort() {
        let cfg = ring3();
        let (mut c, mut agents) = ready_threaded(&cfg);
        let mut a0 = agents.remove(0);
        std::thread::scope(|s| {
            let waiter = s.spawn(move || {
                let mut out = vec![vec![]; 2];
                a0.wait_neighbours(Tag::new(0, 1), &mut out, far())
            });
            c.abort().unwrap();
            assert_eq!(waiter.join().unwrap(), Err(MemoryError::Aborted { k: 0 }));
        });
    }

    #[test]
    fn threaded_deadlines_name_who_is_missing() {
        let cfg = ring3();
        let (mut c, mut agents) = ready_threaded(&cfg);
        let soon = || Instant::now() + std::time::Duration::from_millis(20);
        agents[1].report_waiting(Tag::new(2, 0)).unwrap();
        let err = c.wait_round(Tag::new(2, 3), soon()).unwrap_err();
        assert!(
            matches!(&err, RoundError::Timeout { agents, waiting }
                if agents == &vec![0, 2] && waiting == &vec![1]),
            "{err:?}"
        );
        assert_eq!(
            agents[0].wait_tick(soon()),
            Err(MemoryError::TickDeadline { agent: 0 })
        );
        let mut out = vec![vec![]; 2];
        assert_eq!(
            agents[2].wait_neighbours(Tag::new(0, 1), &mut out, soon()),
            Ok(false)
        );
    }

    #[test]
    fn an_agent_cannot_open_before_the_run_exists() {
        let t = Memory::new();
        let err = t
            .open_agent(&ring3(), 0, Instant::now(), &LinkOptions::default())
            .unwrap_err();
        assert_eq!(err, MemoryError::NoRun);
    }

    #[test]
    fn a_round_reads_what_the_neighbours_published_for_it() {
        let cfg = ring3();
        let (mut c, mut agents) = ready_all(&cfg);
        let tick = Tick::default();
        c.broadcast(&tick, 0).unwrap();
        // Agent 0 already publishes the next round's value; agent 1 must still read round 0's.
        let mut out = vec![vec![]; 2];
        assert!(matches!(
            agents[0].wait_tick(Instant::now()),
            Ok(Command::Round { stage: 0, .. })
        ));
        agents[0].read_neighbours(Tag::START, &mut out).unwrap();
        assert_eq!(out, vec![vec![1.0], vec![2.0]]);
        agents[0].publish_estimate(Tag::new(0, 1), &[10.0]).unwrap();
        agents[0]
            .report_done(Tag::START, Done::STATUS_OK, 0.0)
            .unwrap();
        agents[1].wait_tick(Instant::now()).unwrap();
        agents[1].read_neighbours(Tag::START, &mut out).unwrap();
        assert_eq!(
            out,
            vec![vec![2.0], vec![0.0]],
            "round 0 sees agent 0's initial value"
        );
        agents[1]
            .read_neighbours(Tag::new(0, 1), &mut out)
            .unwrap_err();
        let err = c.wait_round(Tag::START, Instant::now()).unwrap_err();
        assert!(
            matches!(&err, RoundError::Timeout { agents, .. } if agents == &vec![1, 2]),
            "{err:?}"
        );
    }

    #[test]
    fn a_whole_tick_waits_for_neighbours_and_its_deadline_names_who_holds_up() {
        let cfg = ring3();
        let (mut c, mut agents) = ready_all(&cfg);
        let tick = Tick::default();
        c.broadcast_tick(&tick, 1).unwrap();
        let mut out = vec![vec![]; 2];
        for a in agents.iter_mut() {
            assert_eq!(a.wait_tick(Instant::now()), Ok(Command::Tick { tick }));
        }
        assert!(agents[0]
            .wait_neighbours(Tag::START, &mut out, Instant::now())
            .unwrap());
        assert_eq!(out, vec![vec![1.0], vec![2.0]]);
        // Stage 1 needs the neighbours' stage-0 results: agent 1's is there, agent 2's not.
        agents[1].publish_estimate(Tag::new(0, 1), &[11.0]).unwrap();
        assert!(!agents[0]
            .wait_neighbours(Tag::new(0, 1), &mut out, Instant::now())
            .unwrap());
        agents[2].publish_estimate(Tag::new(0, 1), &[12.0]).unwrap();
        assert!(agents[0]
            .wait_neighbours(Tag::new(0, 1), &mut out, Instant::now())
            .unwrap());
        assert_eq!(out, vec![vec![11.0], vec![12.0]]);
        // Agent 0 reports the tick; agent 1 waits; agent 2 is the one late.
        agents[0]
            .report_done(Tag::new(0, 1), Done::STATUS_OK, 0.0)
            .unwrap();
        agents[1].report_waiting(Tag::new(0, 1)).unwrap();
        let err = c.wait_round(Tag::new(0, 1), Instant::now()).unwrap_err();
        assert!(
            matches!(&err, RoundError::Timeout { agents, waiting }
                if agents == &vec![2] && waiting == &vec![1]),
            "{err:?}"
        );
    }

    #[test]
    fn a_failure_report_names_the_agent() {
        let cfg = ring3();
        let (mut c, mut agents) = open_all(&cfg);
        agents[2]
            .report_done(Tag::new(4, 1), Done::STATUS_NON_FINITE, 0.0)
            .unwrap();
        let err = c.wait_round(Tag::new(4, 1), Instant::now()).unwrap_err();
        assert!(matches!(
            err,
            RoundError::Reported {
                agent: 2,
                status: Done::STATUS_NON_FINITE
            }
        ));
    }

    #[test]
    fn stop_and_abort_reach_every_agent() {
        let cfg = ring3();
        let (mut c, mut agents) = open_all(&cfg);
        c.stop().unwrap();
        for a in &mut agents {
            assert_eq!(a.wait_tick(Instant::now()), Ok(Command::Stop { k: 0 }));
            assert_eq!(
                a.wait_tick(Instant::now()),
                Err(MemoryError::NoTick { agent: a.agent })
            );
        }
        c.abort().unwrap();
        assert_eq!(
            agents[1].wait_tick(Instant::now()),
            Err(MemoryError::Aborted { k: 0 })
        );
    }

    #[test]
    fn keys_need_the_key_exchange_and_reach_the_neighbours_in_order() {
        let cfg = ring3();
        let (_c, mut agents) = open_all(&cfg);
        assert!(agents[0].publish_key(&[1; KEY_LEN]).is_err());
        let t = Memory::new();
        let options = LinkOptions { key_exchange: true };
        let _c = t.create_coordinator(&cfg, &options).unwrap();
        let mut agents: Vec<MemoryAgent> = (0..3)
            .map(|i| t.open_agent(&cfg, i, Instant::now(), &options).unwrap())
            .collect();
        agents[1].publish_key(&[1; KEY_LEN]).unwrap();
        assert_eq!(
            agents[0].read_neighbour_keys(),
            Err(MemoryError::Missing(Missing::Key { neighbour: 2 }))
        );
        agents[2].publish_key(&[2; KEY_LEN]).unwrap();
        assert_eq!(
            agents[0].read_neighbour_keys().unwrap(),
            vec![[1; KEY_LEN], [2; KEY_LEN]]
        );
    }
}
