//! The agent's loop: [`AgentDriver`], one agent's side of the protocol around its engine.

use crate::checkpoint::{AgentState, CheckpointPlan};
use crate::clock::{Clock, SystemClock};
use crate::masking::Masking;
use crate::transport::{AgentPort, Command};
use dptco_engine::clock::Tick;
use dptco_engine::engine::{AgentEngine, EngineError, Row, StageOutcome};
use dptco_formats::scenario::Scenario;
use dptco_privacy::masks::PrivacyError;
use dptco_wire::message::Done;
use dptco_wire::pace::Pace;
use dptco_wire::tag::Tag;
use std::sync::Arc;
use std::time::{Duration, Instant};
use thiserror::Error;

/// How long an agent waits for its neighbours' estimates of one stage before it tells the
/// coordinator that it is waiting ([`AgentPort::report_waiting`]); a normal stage is far
/// shorter.
pub const WAITING_AFTER: Duration = Duration::from_millis(100);

/// A failed trajectory sink, as the sink reports it.
pub type SinkError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Where an agent's results go: its trajectory rows and, with checkpoints, its state at each
/// checkpoint boundary. A closure over rows is a sink without checkpoints.
pub trait AgentSink {
    /// One trajectory row.
    fn row(&mut self, row: &Row) -> Result<(), SinkError>;

    /// The driver's state at a checkpoint boundary, to be made durable before this returns
    /// (the agent then confirms it by reporting the tick). Nothing by default.
    fn checkpoint(&mut self, state: &AgentState) -> Result<(), SinkError> {
        let _ = state;
        Ok(())
    }
}

impl<F: FnMut(&Row) -> Result<(), SinkError>> AgentSink for F {
    fn row(&mut self, row: &Row) -> Result<(), SinkError> {
        self(row)
    }
}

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
    /// The masked mode's mask could not be made (the privacy crate's error, quoted in the
    /// message).
    #[error("cannot mask p_i(t0): {cause}")]
    Mask {
        /// Why the mask could not be made.
        cause: PrivacyError,
    },
    /// The masked mode's mask could not be applied to the engine's initial state.
    #[error("cannot mask p_i(t0): {cause}")]
    MaskApply {
        /// The engine's refusal.
        cause: EngineError,
    },
    /// The trajectory sink failed.
    #[error("cannot write the trajectory: {0}")]
    Sink(#[source] SinkError),
    /// The checkpoint could not be made durable (a full disk, a directory it cannot write).
    #[error("cannot write the checkpoint after {ticks} ticks: {cause}")]
    Checkpoint {
        /// The boundary.
        ticks: u64,
        /// The sink's error, which names the file.
        cause: SinkError,
    },
    /// The state to resume from does not fit this agent's engine.
    #[error("cannot resume: {cause}")]
    Resume {
        /// The engine's refusal.
        cause: EngineError,
    },
}

impl<E: std::error::Error + 'static> AgentError<E> {
    fn transport(during: &'static str) -> impl FnOnce(E) -> Self {
        move |source| AgentError::Transport { during, source }
    }
}

impl<E: std::error::Error + 'static> From<PrivacyError> for AgentError<E> {
    fn from(e: PrivacyError) -> Self {
        AgentError::Mask { cause: e }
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
/// command. Rows go to a sink ([`AgentSink`]): the initial state first (in the masked mode once the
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
    /// The time of its deadlines.
    clock: Arc<dyn Clock>,
    /// When to checkpoint, if at all.
    checkpoints: Option<CheckpointPlan>,
    /// Resumed from a checkpoint: the ticks completed at its boundary.
    resumed_at: Option<u64>,
}

/// How long an agent of `scenario` waits for the clock's next command when the coordinator
/// keeps `pace`: the next tick may wait for every other agent's stage (twice the stage
/// deadline), and a paced clock sleeps until a tick is due (at most the longest tick
/// spacing; an adaptive run's ticks are not known beforehand: at most the whole run).
pub fn tick_wait(scenario: &Scenario, pace: Pace) -> Duration {
    let spec = &scenario.spec;
    let mut wait = Duration::from_millis(spec.runtime.stage_timeout_ms) * 2;
    if let Some(speed) = pace.speed() {
        let schedule = scenario.schedule();
        let longest = if schedule.is_adaptive() {
            schedule.t_end - spec.t0
        } else {
            schedule
                .ticks
                .iter()
                .map(|x| x.t_next - x.t)
                .fold(0.0, f64::max)
        };
        wait += Duration::from_secs_f64((longest / speed).min(1e6));
    }
    wait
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
            clock: Arc::new(SystemClock),
            checkpoints: None,
            resumed_at: None,
        }
    }

    /// The same driver, checkpointing to its sink as `plan` says.
    pub fn with_checkpoints(mut self, plan: CheckpointPlan) -> Self {
        self.checkpoints = Some(plan);
        self
    }

    /// The driver's state after `ticks` completed ticks (see [`AgentState`]).
    pub fn state(&self, ticks: u64) -> AgentState {
        AgentState {
            ticks,
            engine: self.engine.snapshot(),
            first_row_given: self.first_row_given,
            per_tick: self.per_tick,
            mask_secret: self.masking.as_ref().map(|m| m.keys.secret_bytes()),
        }
    }

    /// Puts back `state`, saved by an agent built from the same files: [`Self::start`] then
    /// joins the run at its boundary. In the masked mode before the mask, the driver must have
    /// been built with the saved secret key (`state.mask_secret`).
    pub fn restore(&mut self, state: AgentState) -> Result<(), EngineError> {
        if state.mask_secret.is_some() != self.masking.is_some() {
            return Err(EngineError::Restore(
                "the saved state and the driver disagree on whether the mask is still to be                  applied"
                    .into(),
            ));
        }
        self.engine.restore(state.engine)?;
        self.first_row_given = state.first_row_given;
        self.per_tick = state.per_tick;
        self.resumed_at = Some(state.ticks);
        Ok(())
    }

    /// The driver of `engine` in a run of `scenario` whose coordinator keeps `pace`: the
    /// scenario's dimension and stages, and [`tick_wait`].
    pub fn for_scenario(
        engine: AgentEngine,
        scenario: &Scenario,
        pace: Pace,
        masking: Option<Masking>,
    ) -> Self {
        let spec = &scenario.spec;
        let stages = spec.schedule.scheme.stages() as u32;
        let wait = tick_wait(scenario, pace);
        AgentDriver::new(engine, spec.dimension, stages, wait, masking)
    }

    /// The same driver with its deadlines on `clock` (the operating system's by default).
    pub fn with_clock(mut self, clock: Arc<dyn Clock>) -> Self {
        self.clock = clock;
        self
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

    /// Start-up on an opened port: the public key (masked mode), the estimate of the first
    /// round (the initial one, or a resumed agent's at its boundary), the checkpoint before
    /// the first tick (a new run with checkpoints), ready. In the plain mode the initial row
    /// goes to the sink here.
    pub fn start<P: AgentPort>(
        &mut self,
        port: &mut P,
        sink: &mut dyn AgentSink,
    ) -> Result<(), AgentError<P::Error>> {
        if self.masking.is_none() {
            self.give_first_row(sink).map_err(AgentError::Sink)?;
        }
        if let Some(m) = &self.masking {
            port.publish_key(&m.keys.public_key())
                .map_err(AgentError::transport("publishing the public key"))?;
        }
        let first = Tag::new(self.resumed_at.unwrap_or(0), 0);
        port.publish_estimate(first, self.engine.published())
            .map_err(AgentError::transport("publishing the initial estimate"))?;
        if self.resumed_at.is_none() && self.checkpoints.is_some() {
            self.checkpoint(0, sink)?;
        }
        port.announce_ready()
            .map_err(AgentError::transport("announcing ready"))
    }

    /// Hands the state after `ticks` ticks to the sink, if the boundary is a checkpoint.
    fn checkpoint<E: std::error::Error + 'static>(
        &mut self,
        ticks: u64,
        sink: &mut dyn AgentSink,
    ) -> Result<(), AgentError<E>> {
        match self.checkpoints {
            Some(plan) if plan.due(ticks) => sink
                .checkpoint(&self.state(ticks))
                .map_err(|cause| AgentError::Checkpoint { ticks, cause }),
            _ => Ok(()),
        }
    }

    /// Waits for the clock's next command and carries it out: one stage ([`Command::Round`]),
    /// or every stage of a tick ([`Command::Tick`]).
    pub fn step<P: AgentPort>(
        &mut self,
        port: &mut P,
        sink: &mut dyn AgentSink,
    ) -> Result<Step, AgentError<P::Error>> {
        // Under the per-tick protocol the next tick comes once the slowest agent finished
        // every stage of this one.
        let tick_wait = if self.per_tick {
            self.tick_wait * self.stages.max(1)
        } else {
            self.tick_wait
        };
        let command = port
            .wait_tick(self.clock.now() + tick_wait)
            .map_err(AgentError::transport("waiting for the clock"))?;
        if let Some(m) = self.masking.take() {
            if matches!(command, Command::Round { .. } | Command::Tick { .. }) {
                self.apply_mask(port, &m)?;
            }
        }
        self.give_first_row(sink).map_err(AgentError::Sink)?;
        match command {
            Command::Stop { k } => {
                // Error-controlled ticks: the last step tried was accepted.
                if let Some(row) = self.engine.conclude() {
                    sink.row(&row).map_err(AgentError::Sink)?;
                }
                Ok(Step::Stopped { k })
            }
            Command::Round { tick, stage } => {
                let tag = Tag::new(tick.k, stage);
                port.read_neighbours(tag, &mut self.inputs)
                    .map_err(AgentError::transport("reading the neighbours' estimates"))?;
                self.compute_stage(port, &tick, stage, sink)?;
                if tag.ends_tick(self.stages) {
                    self.checkpoint(tick.k + 1, sink)?;
                }
                port.report_done(tag, Done::STATUS_OK, self.error_norm_of(tag))
                    .map_err(AgentError::transport("reporting to the coordinator"))?;
                Ok(Step::Round(tag))
            }
            Command::Tick { tick } => {
                self.per_tick = true;
                // Longer than the coordinator's deadline for the tick, so that a neighbour
                // that hangs is named by the coordinator, which then aborts the run.
                let deadline = self.clock.now() + self.tick_wait * self.stages.max(1);
                for stage in 0..self.stages {
                    self.wait_neighbours(port, Tag::new(tick.k, stage), deadline)?;
                    self.compute_stage(port, &tick, stage, sink)?;
                }
                self.checkpoint(tick.k + 1, sink)?;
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
        sink: &mut dyn AgentSink,
    ) -> Result<(), AgentError<P::Error>> {
        let tag = Tag::new(tick.k, stage);
        let refs: Vec<&[f64]> = self.inputs.iter().map(Vec::as_slice).collect();
        match self.engine.stage(tick, stage, &refs) {
            Ok(StageOutcome::Continue) => {}
            Ok(StageOutcome::TickComplete(row) | StageOutcome::Accepted(row)) => {
                sink.row(&row).map_err(AgentError::Sink)?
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
        let soon = (self.clock.now() + WAITING_AFTER).min(deadline);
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
        sink: &mut dyn AgentSink,
    ) -> Result<u64, AgentError<P::Error>> {
        self.start(port, sink)?;
        loop {
            if let Step::Stopped { k } = self.step(port, sink)? {
                return Ok(k);
            }
        }
    }

    fn give_first_row(&mut self, sink: &mut dyn AgentSink) -> Result<(), SinkError> {
        if !self.first_row_given {
            sink.row(self.engine.last_row())?;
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
        let dim = self.engine.last_row().p.len();
        let mask = m.mask(self.engine.id(), theirs, dim)?;
        self.engine
            .mask_initial_p(&mask)
            .map_err(|cause| AgentError::MaskApply { cause })
    }
}
