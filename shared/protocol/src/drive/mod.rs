//! The round protocol's two loops, written once and generic over the transport:
//! [`run_clock`] for the coordinator and [`AgentDriver`] for an agent.
//!
//! The coordinator process, the agent process and the in-process simulator all call this code,
//! so the rounds they run, the values each agent reads and the floating-point operations each
//! engine performs are the same by construction: a multi-process run is bit-identical to the
//! simulator.
//!
//! A round `(k, stage)` is: the coordinator broadcasts it; every agent reads its neighbours'
//! estimates tagged `(k, stage)` (published during the previous round), computes the stage,
//! publishes its estimate tagged with the next round ([`Tag::next`]) and reports done; the
//! coordinator waits for every report, with a deadline and dead-peer detection, before it
//! sends the next round. At the last stage of a tick each agent also advances its plant and
//! hands one trajectory row to its sink.
//!
//! Under [`Protocol::PerTick`] the coordinator sends each tick once ([`Command::Tick`]) and
//! waits for one report per agent: each agent computes stage `j` as soon as every neighbour's
//! estimate tagged `(k, j)` is in ([`AgentPort::wait_neighbours`]) and reports once, tagged with
//! the tick's last stage. Both protocols compute a stage in one place
//! (`AgentDriver::compute_stage`), from the same inputs, so their values are bit-identical.
//!
//! Paced in real time ([`ClockPlan::pace`]), the coordinator releases tick `k` no earlier
//! than `(t_k - t0) / speed` wall seconds after the start-up barrier (it sleeps until then)
//! and logs when each tick was released and completed ([`ClockOutcome::timings`]); with
//! [`LatePolicy::Deadline`] the first tick that completes after its deadline stops the run.
//!
//! With error-controlled ticks (an adaptive [`Schedule`]) each agent reports its local error
//! norm with the last stage's [`Done`]; the coordinator hands the largest to
//! [`AdaptiveTicks`], which accepts or rejects the step and makes the next tick (a redo starts
//! where the rejected attempt started). The engine saves and restores its own state and
//! gives a step's row once the next tick (or the stop) shows that it was accepted.

use crate::transport::{AgentPort, Command, CoordinatorPort, RoundError, KEY_LEN};
use dptco_engine::clock::{Schedule, Tick};
use dptco_engine::engine::{AgentEngine, EngineError, Row, StageOutcome};
use dptco_engine::step_control::{AdaptiveTicks, StepError};
use dptco_privacy::masks::{self, KeyPair, PrivacyError};
use dptco_wire::failure::Failure;
use dptco_wire::message::Done;
use dptco_wire::pace::{LatePolicy, Pace, TickTiming};
use dptco_wire::protocol::Protocol;
use dptco_wire::tag::Tag;
use std::time::{Duration, Instant};
use thiserror::Error;

/// What the coordinator's loop needs to know of a run: public data only.
#[derive(Debug, Clone, Copy)]
pub struct ClockPlan<'a> {
    /// The ticks, uniform in the natural clock.
    pub schedule: &'a Schedule,
    /// Rounds per tick (the Runge-Kutta scheme's stages).
    pub stages: u32,
    /// How long every agent may take to connect and announce itself ready.
    pub connect_timeout: Duration,
    /// How long a stage may take: a per-stage round, or each of a tick's stages under the
    /// per-tick protocol (a tick may then take `stages` times this).
    pub stage_timeout: Duration,
    /// One coordinator round per stage, or one per tick.
    pub protocol: Protocol,
    /// Agent ids by index, to name agents in messages.
    pub agent_ids: &'a [u32],
    /// How fast ticks are released: at full speed, or paced in real time.
    pub pace: Pace,
    /// Paced runs: what a tick that completes after its deadline does.
    pub on_late: LatePolicy,
}

impl ClockPlan<'_> {
    /// The id of agent `index` (`u32::MAX` if the index is unknown).
    pub fn id_of(&self, index: usize) -> u32 {
        self.agent_ids.get(index).copied().unwrap_or(u32::MAX)
    }

    /// A message that names agents by their ids.
    pub fn describe<E: std::fmt::Display>(&self, e: &RoundError<E>) -> String {
        match e {
            RoundError::Dead { agent } => {
                format!("agent {} died (its process is gone)", self.id_of(*agent))
            }
            RoundError::Lost { agent } => format!(
                "agent {} left the run: its session closed or its lease expired (the process \
                 died or hung, or its host is unreachable)",
                self.id_of(*agent)
            ),
            RoundError::Timeout { agents, waiting } => {
                let ids = |list: &[usize]| {
                    let ids: Vec<String> =
                        list.iter().map(|a| self.id_of(*a).to_string()).collect();
                    ids.join(", ")
                };
                let mut text = format!("agent {} missed the stage deadline", ids(agents));
                if !waiting.is_empty() {
                    text += &format!(
                        " (agent {} waited for its neighbours' estimates)",
                        ids(waiting)
                    );
                }
                text
            }
            RoundError::Reported { agent, status } => format!(
                "agent {} reported {} (status {status})",
                self.id_of(*agent),
                Done::status_text(*status)
            ),
            RoundError::Transport(e) => format!("transport failure: {e}"),
        }
    }
}

/// How the coordinator's loop ended, when it got past the start-up.
#[derive(Debug, Clone, PartialEq)]
pub struct ClockOutcome {
    /// Completed ticks (with error-controlled ticks: every attempt, accepted or rejected).
    pub ticks: usize,
    /// Ticks whose step was kept (all of them with a fixed schedule).
    pub accepted_steps: u64,
    /// Error-controlled ticks whose step was rejected and redone.
    pub rejected_steps: u64,
    /// Completed stage rounds (ticks times stages, under either protocol: under the per-tick
    /// protocol the agents run a tick's rounds among themselves).
    pub rounds: usize,
    /// Wall time from the start-up barrier to the end of the last round, in seconds.
    pub wall_seconds: f64,
    /// Set when an agent stopped the run (it reported an error, died or missed a deadline),
    /// or when a paced tick was late under [`LatePolicy::Deadline`] (agent `u32::MAX`).
    pub failure: Option<Failure>,
    /// When each completed tick was due, released and completed (the tick log).
    pub timings: Vec<TickTiming>,
}

/// Why the coordinator's loop could not run.
#[derive(Debug, Error)]
pub enum ClockError<E: std::error::Error + 'static> {
    /// Not every agent connected and announced itself ready in time.
    #[error("agents did not connect: {message}")]
    NotReady {
        /// What happened, naming agents by id.
        message: String,
    },
    /// The transport failed outside a round wait.
    #[error("transport failure: {0}")]
    Transport(#[source] E),
}

/// The ticks the coordinator runs: the schedule's list, or those an adaptive schedule makes
/// from the error norms the agents report.
enum Ticks<'a> {
    Fixed(std::slice::Iter<'a, Tick>),
    Adaptive(AdaptiveTicks),
}

impl Ticks<'_> {
    fn next(&mut self) -> Result<Option<Tick>, StepError> {
        match self {
            Ticks::Fixed(list) => Ok(list.next().copied()),
            Ticks::Adaptive(a) => a.next_tick(),
        }
    }

    /// The largest error norm the agents reported for the tick just run.
    fn report(&mut self, error_norm: f64) {
        if let Ticks::Adaptive(a) = self {
            a.report(error_norm);
        }
    }

    fn counts(&self, ticks: usize) -> (u64, u64) {
        match self {
            Ticks::Fixed(_) => (ticks as u64, 0),
            Ticks::Adaptive(a) => (a.accepted(), a.rejected()),
        }
    }
}

/// The coordinator's loop: waits for every agent, drives every round of the schedule, then
/// stops the run (or aborts it after a failure).
///
/// `on_tick(ticks_done, tick)` runs after each completed tick. `between(tag)` runs after round
/// `tag` is broadcast and before its reports are awaited: nothing for a transport between
/// processes; the in-process simulator steps its agents there.
pub fn run_clock<P: CoordinatorPort>(
    port: &mut P,
    plan: &ClockPlan<'_>,
    mut on_tick: impl FnMut(usize, &Tick),
    mut between: impl FnMut(Tag),
) -> Result<ClockOutcome, ClockError<P::Error>> {
    if let Err(e) = port.wait_all_ready(Instant::now() + plan.connect_timeout) {
        let _ = port.abort();
        let message = match &e {
            RoundError::Timeout { agents, .. } => {
                let ids: Vec<String> = agents.iter().map(|a| plan.id_of(*a).to_string()).collect();
                format!(
                    "agent {} did not connect and report ready within the connect timeout ({} ms)",
                    ids.join(", "),
                    plan.connect_timeout.as_millis()
                )
            }
            _ => plan.describe(&e),
        };
        return Err(ClockError::NotReady { message });
    }
    tracing::info!("all agents connected");
    let started = Instant::now();
    let (mut ticks, mut rounds) = (0usize, 0usize);
    let mut failure = None;
    let mut timings = Vec::with_capacity(plan.schedule.ticks.len());
    let t0 = match &plan.schedule.adaptive {
        Some(a) => a.start(),
        None => plan.schedule.ticks.first().map_or(0.0, |x| x.t),
    };
    let mut source = match &plan.schedule.adaptive {
        Some(a) => Ticks::Adaptive(a.clone()),
        None => Ticks::Fixed(plan.schedule.ticks.iter()),
    };
    let mut next_k = 0;
    'run: loop {
        let tick = match source.next() {
            Ok(Some(tick)) => tick,
            Ok(None) => break,
            Err(e) => {
                let message = e.to_string();
                tracing::error!(tick = next_k, "{message}; stopping the run for everyone");
                failure = Some(Failure {
                    agent: u32::MAX,
                    tick: next_k,
                    stage: 0,
                    message,
                });
                break;
            }
        };
        let tick = &tick;
        next_k = tick.k + 1;
        let mut error_norm = 0.0;
        let due_s = plan.pace.speed().map(|speed| (tick.t - t0) / speed);
        if let Some(due) = due_s {
            // Sleep, never spin: the kernel wakes the coordinator no earlier than asked.
            let due = started + Duration::from_secs_f64(due);
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
        }
        let release_s = started.elapsed().as_secs_f64();
        // Per-stage: one coordinator round per stage. Per-tick: one round, tagged with the
        // last stage, that completes every stage and has every stage's deadline.
        let (first_stage, timeout, stage_rounds) = match plan.protocol {
            Protocol::PerStage => (0, plan.stage_timeout, 1),
            Protocol::PerTick => (
                plan.stages.saturating_sub(1),
                plan.stage_timeout * plan.stages.max(1),
                plan.stages as usize,
            ),
        };
        for stage in first_stage..plan.stages {
            let tag = Tag::new(tick.k, stage);
            match plan.protocol {
                Protocol::PerStage => port.broadcast(tick, stage),
                Protocol::PerTick => port.broadcast_tick(tick, stage),
            }
            .map_err(ClockError::Transport)?;
            between(tag);
            match port.wait_round(tag, Instant::now() + timeout) {
                Ok(norm) => error_norm = norm,
                Err(e) => {
                    let message = plan.describe(&e);
                    tracing::error!(
                        tick = tick.k,
                        stage,
                        "{message}; stopping the run for everyone"
                    );
                    failure = Some(Failure {
                        agent: e.agent().map(|a| plan.id_of(a)).unwrap_or(u32::MAX),
                        tick: tick.k,
                        stage,
                        message,
                    });
                    break 'run;
                }
            }
            rounds += stage_rounds;
        }
        source.report(error_norm);
        let done_s = started.elapsed().as_secs_f64();
        let timing = TickTiming {
            k: tick.k,
            t: tick.t,
            t_next: tick.t_next,
            due_s,
            release_s,
            done_s,
            lateness_s: plan
                .pace
                .speed()
                .map(|speed| done_s - (tick.t_next - t0) / speed),
        };
        timings.push(timing);
        ticks += 1;
        on_tick(ticks, tick);
        if timing.is_late() && plan.on_late == LatePolicy::Deadline {
            let message = format!(
                "tick {} (t = {:?} to {:?}) completed {:.3} ms after its real-time deadline \
                 (pace {}); runtime.on_late = \"deadline\" stops the run",
                tick.k,
                tick.t,
                tick.t_next,
                1e3 * timing.lateness_s.unwrap_or(0.0),
                plan.pace
            );
            tracing::error!(tick = tick.k, "{message}");
            failure = Some(Failure {
                agent: u32::MAX,
                tick: tick.k,
                stage: plan.stages.saturating_sub(1),
                message,
            });
            break;
        }
    }
    let wall_seconds = started.elapsed().as_secs_f64();
    let (accepted_steps, rejected_steps) = source.counts(ticks);
    if failure.is_some() {
        let _ = port.abort();
    } else {
        port.stop().map_err(ClockError::Transport)?;
    }
    Ok(ClockOutcome {
        ticks,
        accepted_steps,
        rejected_steps,
        rounds,
        wall_seconds,
        failure,
        timings,
    })
}

/// The masked privacy mode's material of one agent: its key pair (drawn by the caller) and
/// what the mask depends on.
pub struct Masking {
    /// This agent's X25519 key pair.
    pub keys: KeyPair,
    /// The neighbours' ids, in the order of the run's neighbour list.
    pub neighbour_ids: Vec<u32>,
    /// Entries of a pairwise mask lie in `[-scale, scale]`.
    pub scale: f64,
}

/// How long an agent waits for its neighbours' estimates of one stage before it tells the
/// coordinator that it is waiting ([`AgentPort::report_waiting`]); a normal stage is far
/// shorter.
pub const WAITING_AFTER: Duration = Duration::from_millis(100);

/// A failed trajectory sink, as the sink reports it.
pub type SinkError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Why an agent's loop stopped with an error.
#[derive(Debug, Error)]
pub enum AgentError<E: std::error::Error + 'static> {
    /// The transport failed while the agent was doing `during`.
    #[error("{during}")]
    Transport {
        /// What the agent was doing.
        during: &'static str,
        /// The transport's error.
        source: E,
    },
    /// The engine failed; the agent reported it to the coordinator before stopping.
    #[error("tick {} stage {}: {source}; last finite state at t = {last_t}", tag.k, tag.stage)]
    Engine {
        /// The round.
        tag: Tag,
        /// The engine's error.
        source: EngineError,
        /// Time of the agent's last finite state.
        last_t: f64,
    },
    /// The masked mode's mask could not be made or applied.
    #[error("cannot mask p_i(t0): {0}")]
    Mask(String),
    /// The trajectory sink failed.
    #[error("cannot write the trajectory: {0}")]
    Sink(#[source] SinkError),
}

impl<E: std::error::Error + 'static> AgentError<E> {
    fn transport(during: &'static str) -> impl FnOnce(E) -> Self {
        move |source| AgentError::Transport { during, source }
    }
}

impl<E: std::error::Error + 'static> From<PrivacyError> for AgentError<E> {
    fn from(e: PrivacyError) -> Self {
        AgentError::Mask(e.to_string())
    }
}

/// What one [`AgentDriver::step`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    /// A round was computed; more follow.
    Round(Tag),
    /// The coordinator ended the run after tick `k`.
    Stopped {
        /// Last tick of the run.
        k: u64,
    },
}

/// One agent's side of the protocol around its engine: start-up, then one round per clock
/// command. Rows go to a sink (`on_row`): the initial state first (in the masked mode once the
/// mask is applied, at the first tick), then one row per completed tick.
pub struct AgentDriver {
    engine: AgentEngine,
    stages: u32,
    tick_wait: Duration,
    masking: Option<Masking>,
    inputs: Vec<Vec<f64>>,
    first_row_given: bool,
    /// Set by the first [`Command::Tick`]: a tick may then take `stages` stage deadlines.
    per_tick: bool,
}

impl AgentDriver {
    /// A driver for `engine` in a scheme of `stages` stages per tick, waiting at most
    /// `tick_wait` for each clock command; `masking` in the masked privacy mode.
    pub fn new(
        engine: AgentEngine,
        dim: usize,
        stages: u32,
        tick_wait: Duration,
        masking: Option<Masking>,
    ) -> Self {
        let inputs = vec![vec![0.0; dim]; engine.neighbours().len()];
        AgentDriver {
            engine,
            stages,
            tick_wait,
            masking,
            inputs,
            first_row_given: false,
            per_tick: false,
        }
    }

    /// The engine.
    pub fn engine(&self) -> &AgentEngine {
        &self.engine
    }

    /// The engine, once the driver is done with it.
    pub fn into_engine(self) -> AgentEngine {
        self.engine
    }

    /// Whether the masked mode is on.
    pub fn is_masked(&self) -> bool {
        self.masking.is_some()
    }

    /// Start-up on an opened port: the public key (masked mode), the initial estimate, ready.
    /// In the plain mode the initial row goes to the sink here.
    pub fn start<P: AgentPort>(
        &mut self,
        port: &mut P,
        on_row: &mut dyn FnMut(&Row) -> Result<(), SinkError>,
    ) -> Result<(), AgentError<P::Error>> {
        if self.masking.is_none() {
            self.give_first_row(on_row).map_err(AgentError::Sink)?;
        }
        if let Some(m) = &self.masking {
            port.publish_key(&m.keys.public_key())
                .map_err(AgentError::transport("publishing the public key"))?;
        }
        port.publish_estimate(Tag::START, self.engine.published())
            .map_err(AgentError::transport("publishing the initial estimate"))?;
        port.announce_ready()
            .map_err(AgentError::transport("announcing ready"))
    }

    /// Waits for the clock's next command and carries it out: one stage ([`Command::Round`]),
    /// or every stage of a tick ([`Command::Tick`]).
    pub fn step<P: AgentPort>(
        &mut self,
        port: &mut P,
        on_row: &mut dyn FnMut(&Row) -> Result<(), SinkError>,
    ) -> Result<Step, AgentError<P::Error>> {
        // Under the per-tick protocol the next tick comes once the slowest agent finished
        // every stage of this one.
        let tick_wait = if self.per_tick {
            self.tick_wait * self.stages.max(1)
        } else {
            self.tick_wait
        };
        let command = port
            .wait_tick(Instant::now() + tick_wait)
            .map_err(AgentError::transport("waiting for the clock"))?;
        if let Some(m) = self.masking.take() {
            if matches!(command, Command::Round { .. } | Command::Tick { .. }) {
                self.apply_mask(port, &m)?;
            }
        }
        self.give_first_row(on_row).map_err(AgentError::Sink)?;
        match command {
            Command::Stop { k } => {
                // Error-controlled ticks: the last step tried was accepted.
                if let Some(row) = self.engine.conclude() {
                    on_row(&row).map_err(AgentError::Sink)?;
                }
                Ok(Step::Stopped { k })
            }
            Command::Round { tick, stage } => {
                let tag = Tag::new(tick.k, stage);
                port.read_neighbours(tag, &mut self.inputs)
                    .map_err(AgentError::transport("reading the neighbours' estimates"))?;
                self.compute_stage(port, &tick, stage, on_row)?;
                port.report_done(tag, Done::STATUS_OK, self.error_norm_of(tag))
                    .map_err(AgentError::transport("reporting to the coordinator"))?;
                Ok(Step::Round(tag))
            }
            Command::Tick { tick } => {
                self.per_tick = true;
                // Longer than the coordinator's deadline for the tick, so that a neighbour
                // that hangs is named by the coordinator, which then aborts the run.
                let deadline = Instant::now() + self.tick_wait * self.stages.max(1);
                for stage in 0..self.stages {
                    self.wait_neighbours(port, Tag::new(tick.k, stage), deadline)?;
                    self.compute_stage(port, &tick, stage, on_row)?;
                }
                let tag = Tag::new(tick.k, self.stages.saturating_sub(1));
                port.report_done(tag, Done::STATUS_OK, self.error_norm_of(tag))
                    .map_err(AgentError::transport("reporting to the coordinator"))?;
                Ok(Step::Round(tag))
            }
        }
    }

    /// Stage `stage` of `tick` from the neighbours' values in `self.inputs`: the one place a
    /// stage is computed, under either protocol. Hands a completed tick's row to the sink,
    /// publishes the estimate tagged with the next round, and on an engine failure reports
    /// it to the coordinator before returning the error.
    fn compute_stage<P: AgentPort>(
        &mut self,
        port: &mut P,
        tick: &Tick,
        stage: u32,
        on_row: &mut dyn FnMut(&Row) -> Result<(), SinkError>,
    ) -> Result<(), AgentError<P::Error>> {
        let tag = Tag::new(tick.k, stage);
        let refs: Vec<&[f64]> = self.inputs.iter().map(Vec::as_slice).collect();
        match self.engine.stage(tick, stage, &refs) {
            Ok(StageOutcome::Continue) => {}
            Ok(StageOutcome::TickComplete(row) | StageOutcome::Accepted(row)) => {
                on_row(&row).map_err(AgentError::Sink)?
            }
            Err(source) => {
                port.report_done(tag, Done::status_of(&source), 0.0)
                    .map_err(AgentError::transport("reporting the failure"))?;
                return Err(AgentError::Engine {
                    tag,
                    source,
                    last_t: self.engine.last_row().t,
                });
            }
        }
        port.publish_estimate(tag.next(self.stages), self.engine.published())
            .map_err(AgentError::transport("publishing the estimate"))
    }

    /// Waits until `deadline` for every neighbour's estimate tagged `tag` (per-tick
    /// protocol), telling the coordinator once it has waited [`WAITING_AFTER`].
    fn wait_neighbours<P: AgentPort>(
        &mut self,
        port: &mut P,
        tag: Tag,
        deadline: Instant,
    ) -> Result<(), AgentError<P::Error>> {
        let during = "waiting for the neighbours' estimates";
        let soon = (Instant::now() + WAITING_AFTER).min(deadline);
        if port
            .wait_neighbours(tag, &mut self.inputs, soon)
            .map_err(AgentError::transport(during))?
        {
            return Ok(());
        }
        port.report_waiting(tag)
            .map_err(AgentError::transport("telling the coordinator it waits"))?;
        if port
            .wait_neighbours(tag, &mut self.inputs, deadline)
            .map_err(AgentError::transport(during))?
        {
            return Ok(());
        }
        // The deadline passed: the transport's own read names the neighbour that is missing.
        port.read_neighbours(tag, &mut self.inputs)
            .map_err(AgentError::transport(during))
    }

    /// The error norm a report of round `tag` carries: the step's local error estimate at the
    /// last stage of a tick (0 outside error-controlled ticks), 0 at every other stage.
    fn error_norm_of(&self, tag: Tag) -> f64 {
        if tag.ends_tick(self.stages) {
            self.engine.error_norm()
        } else {
            0.0
        }
    }

    /// [`Self::start`], then [`Self::step`] until the coordinator stops the run; returns the
    /// last tick.
    pub fn run<P: AgentPort>(
        &mut self,
        port: &mut P,
        on_row: &mut dyn FnMut(&Row) -> Result<(), SinkError>,
    ) -> Result<u64, AgentError<P::Error>> {
        self.start(port, on_row)?;
        loop {
            if let Step::Stopped { k } = self.step(port, on_row)? {
                return Ok(k);
            }
        }
    }

    fn give_first_row(
        &mut self,
        on_row: &mut dyn FnMut(&Row) -> Result<(), SinkError>,
    ) -> Result<(), SinkError> {
        if !self.first_row_given {
            on_row(self.engine.last_row())?;
            self.first_row_given = true;
        }
        Ok(())
    }

    fn apply_mask<P: AgentPort>(
        &mut self,
        port: &mut P,
        m: &Masking,
    ) -> Result<(), AgentError<P::Error>> {
        let theirs = port
            .read_neighbour_keys()
            .map_err(AgentError::transport("reading the neighbours' public keys"))?;
        let neighbours: Vec<(u32, [u8; KEY_LEN])> =
            m.neighbour_ids.iter().copied().zip(theirs).collect();
        let dim = self.engine.last_row().p.len();
        let mask = masks::agent_mask(&m.keys, self.engine.id(), &neighbours, dim, m.scale)?;
        self.engine
            .mask_initial_p(&mask)
            .map_err(|e| AgentError::Mask(e.to_string()))
    }
}
