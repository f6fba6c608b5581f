//! The in-process transport: every port of a run in one process, on one thread.
//!
//! Messages go into per-reader queues exactly as a publish/subscribe transport delivers them:
//! every tick to every agent, every estimate to each agent that lists its publisher as a
//! neighbour, every report to the coordinator. Nothing blocks: on one thread a message that
//! is not there when it is read can never arrive, so a missing message is an error at once
//! (a protocol bug, or an agent that stopped), never a wait. The simulator drives this
//! transport with the same loops as the processes ([`crate::drive`]).

use crate::neighbours::{Missing, NeighbourBuffer, Offered};
use crate::transport::{
    deadline_missed, worst_norm, AgentPort, Command, ConfigError, CoordinatorPort, LinkOptions,
    RoundError, RunConfig, Transport, KEY_LEN,
};
use dptco_engine::clock::Tick;
use dptco_wire::message::{Done, DoneKind, TickKind, WireTick};
use dptco_wire::tag::Tag;
use std::cell::RefCell;
use std::collections::VecDeque;
use std::rc::Rc;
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
    /// An agent waited for a tick that had not been sent.
    #[error("agent {agent}: no tick was sent")]
    NoTick {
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
}

/// The in-process transport: [`Transport::create_coordinator`] makes a fresh run, then
/// [`Transport::open_agent`] opens each agent's end of it.
#[derive(Debug, Clone, Default)]
pub struct Memory {
    board: Rc<RefCell<Option<Board>>>,
}

impl Memory {
    /// A transport with no run yet.
    pub fn new() -> Self {
        Self::default()
    }
}

/// The coordinator's end of an in-process run.
#[derive(Debug)]
pub struct MemoryCoordinator {
    board: Rc<RefCell<Option<Board>>>,
}

/// One agent's end of an in-process run.
#[derive(Debug)]
pub struct MemoryAgent {
    board: Rc<RefCell<Option<Board>>>,
    agent: usize,
    buffers: Vec<NeighbourBuffer>,
}

fn with_board<T>(board: &Rc<RefCell<Option<Board>>>, f: impl FnOnce(&mut Board) -> T) -> T {
    let mut guard = board.borrow_mut();
    f(guard
        .as_mut()
        .expect("a port exists only for a created run"))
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
        *self.board.borrow_mut() = Some(Board {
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
        });
        Ok(MemoryCoordinator {
            board: self.board.clone(),
        })
    }

    fn open_agent(
        &self,
        cfg: &RunConfig,
        agent: usize,
        _deadline: Instant,
        _options: &LinkOptions,
    ) -> Result<MemoryAgent, MemoryError> {
        let guard = self.board.borrow();
        let board = guard.as_ref().ok_or(MemoryError::NoRun)?;
        if board.cfg != *cfg {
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
        drop(guard);
        Ok(MemoryAgent {
            board: self.board.clone(),
            agent,
            buffers,
        })
    }
}

impl MemoryCoordinator {
    /// Takes every pending report and checks that each agent sent one `kind` tagged `tag`;
    /// returns the largest error norm among them.
    fn collect(&mut self, kind: DoneKind, tag: Tag) -> Result<f64, RoundError<MemoryError>> {
        with_board(&self.board, |b| {
            let mut got = vec![false; b.cfg.n_agents];
            let mut worst = 0.0;
            let mut waiting = vec![false; b.cfg.n_agents];
            while let Some(done) = b.done.pop_front() {
                let agent = done.agent as usize;
                if done.status != Done::STATUS_OK {
                    return Err(RoundError::Reported {
                        agent,
                        status: done.status,
                    });
                }
                if done.kind() == Some(kind) && done.tag() == tag {
                    got[agent] = true;
                    worst = worst_norm(worst, done.error_norm);
                }
                if done.kind() == Some(DoneKind::Waiting) && done.k == tag.k {
                    waiting[agent] = true;
                }
            }
            if got.iter().all(|&g| g) {
                Ok(worst)
            } else {
                Err(deadline_missed(
                    (0..got.len()).filter(|&i| !got[i]),
                    &waiting,
                ))
            }
        })
    }
}

impl CoordinatorPort for MemoryCoordinator {
    type Error = MemoryError;

    fn wait_all_ready(&mut self, _deadline: Instant) -> Result<(), RoundError<MemoryError>> {
        self.collect(DoneKind::Ready, Tag::START).map(|_| ())
    }

    fn broadcast(&mut self, tick: &Tick, stage: u32) -> Result<(), MemoryError> {
        with_board(&self.board, |b| b.broadcast(WireTick::round(tick, stage)));
        Ok(())
    }

    fn broadcast_tick(&mut self, tick: &Tick, last_stage: u32) -> Result<(), MemoryError> {
        with_board(&self.board, |b| {
            b.broadcast(WireTick::whole_tick(tick, last_stage))
        });
        Ok(())
    }

    fn wait_round(&mut self, tag: Tag, _deadline: Instant) -> Result<f64, RoundError<MemoryError>> {
        self.collect(DoneKind::Round, tag)
    }

    fn stop(&mut self) -> Result<(), MemoryError> {
        with_board(&self.board, |b| b.broadcast(WireTick::stop(b.last_k)));
        Ok(())
    }

    fn abort(&mut self) -> Result<(), MemoryError> {
        with_board(&self.board, |b| b.broadcast(WireTick::abort(b.last_k)));
        Ok(())
    }
}

impl AgentPort for MemoryAgent {
    type Error = MemoryError;

    fn publish_key(&mut self, key: &[u8; KEY_LEN]) -> Result<(), MemoryError> {
        with_board(&self.board, |b| {
            if !b.key_exchange {
                return Err(MemoryError::InvalidArgument(format!(
                    "agent {}: the run has no key exchange",
                    self.agent
                )));
            }
            b.keys[self.agent] = Some(*key);
            Ok(())
        })
    }

    fn read_neighbour_keys(&mut self) -> Result<Vec<[u8; KEY_LEN]>, MemoryError> {
        with_board(&self.board, |b| {
            b.cfg.neighbours[self.agent]
                .iter()
                .map(|&j| b.keys[j].ok_or(Missing::Key { neighbour: j }.into()))
                .collect()
        })
    }

    fn publish_estimate(&mut self, tag: Tag, varpi: &[f64]) -> Result<(), MemoryError> {
        let me = self.agent;
        with_board(&self.board, |b| {
            if varpi.len() != b.cfg.dim {
                return Err(MemoryError::InvalidArgument(format!(
                    "agent {me} published {} values, the run dimension is {}",
                    varpi.len(),
                    b.cfg.dim
                )));
            }
            for (reader, list) in b.cfg.neighbours.iter().enumerate() {
                if let Some(pos) = list.iter().position(|&j| j == me) {
                    b.estimates[reader][pos].push_back((tag, varpi.to_vec()));
                }
            }
            Ok(())
        })
    }

    fn announce_ready(&mut self) -> Result<(), MemoryError> {
        let me = self.agent;
        with_board(&self.board, |b| {
            b.send_done(me, DoneKind::Ready, Tag::START, Done::STATUS_OK, 0.0)
        });
        Ok(())
    }

    fn wait_tick(&mut self, _deadline: Instant) -> Result<Command, MemoryError> {
        let me = self.agent;
        let tick = with_board(&self.board, |b| b.ticks[me].pop_front())
            .ok_or(MemoryError::NoTick { agent: me })?;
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
        match self.take_neighbours(tag, out)? {
            None => Ok(()),
            Some(pos) => Err(self.buffers[pos].missing(tag).into()),
        }
    }

    /// Does not block: on one thread an estimate that is not there cannot arrive, so a
    /// missing one returns `false` at once, whatever the deadline.
    fn wait_neighbours(
        &mut self,
        tag: Tag,
        out: &mut [Vec<f64>],
        _deadline: Instant,
    ) -> Result<bool, MemoryError> {
        Ok(self.take_neighbours(tag, out)?.is_none())
    }

    fn report_waiting(&mut self, tag: Tag) -> Result<(), MemoryError> {
        let me = self.agent;
        with_board(&self.board, |b| {
            b.send_done(me, DoneKind::Waiting, tag, Done::STATUS_OK, 0.0)
        });
        Ok(())
    }

    fn report_done(&mut self, tag: Tag, status: u32, error_norm: f64) -> Result<(), MemoryError> {
        let me = self.agent;
        with_board(&self.board, |b| {
            b.send_done(me, DoneKind::Round, tag, status, error_norm)
        });
        Ok(())
    }
}

impl MemoryAgent {
    /// Fills `out` with every neighbour's estimate tagged `tag` that is there; returns the
    /// position of the first neighbour without one.
    fn take_neighbours(
        &mut self,
        tag: Tag,
        out: &mut [Vec<f64>],
    ) -> Result<Option<usize>, MemoryError> {
        if out.len() != self.buffers.len() {
            return Err(MemoryError::InvalidArgument(format!(
                "agent {} has {} neighbours but {} output vectors were given",
                self.agent,
                self.buffers.len(),
                out.len()
            )));
        }
        let me = self.agent;
        with_board(&self.board, |b| {
            for (pos, (buffer, slot)) in self.buffers.iter_mut().zip(out).enumerate() {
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
                    return Ok(Some(pos));
                }
            }
            Ok(None)
        })
    }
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
