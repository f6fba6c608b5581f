//! Coordinated checkpoints: what each process of a run saves at a tick boundary, and when.
//!
//! A lockstep run needs no snapshot algorithm: between two ticks every process is at the same
//! boundary. Every [`CheckpointPlan::every`] ticks (and once before the first tick) each agent
//! saves its [`AgentState`] after computing the tick's last stage and *before* it reports the
//! tick done, so the coordinator's receipt of every report of the tick is the confirmation that
//! every agent's checkpoint is on disk. The coordinator then saves its own
//! [`CoordinatorState`] and records the boundary as the run's *global checkpoint*
//! ([`ClockCheckpoints::save`]). An agent keeps its newest two checkpoints: when it writes the
//! one of tick `n`, the global checkpoint is at least its previous one (the coordinator sent
//! the ticks after it only once every agent had reported it).
//!
//! Every value is saved as exact bits, and every computation is deterministic in `f64`, so a
//! run resumed from a checkpoint computes exactly what the run it was taken from would have.

use dptco_engine::engine::EngineState;
use dptco_engine::step_control::AdaptiveTicks;
use dptco_wire::pace::TickTiming;
use serde::{Deserialize, Serialize};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// When a run checkpoints.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CheckpointPlan {
    /// A checkpoint after every this many ticks (at least 1), and one before the first.
    pub every: u64,
}

impl CheckpointPlan {
    /// Whether the boundary after `ticks` completed ticks is a checkpoint.
    pub fn due(&self, ticks: u64) -> bool {
        ticks.is_multiple_of(self.every.max(1))
    }
}

/// An agent driver's state at a boundary: its engine's, and what the driver itself carries.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct AgentState {
    /// Ticks completed at the boundary.
    pub ticks: u64,
    /// The engine's state.
    pub engine: EngineState,
    /// Whether the initial row went to the trajectory already.
    pub first_row_given: bool,
    /// Whether the coordinator runs the per-tick protocol (it sent a whole tick).
    pub per_tick: bool,
    /// The masked mode before its mask is applied (the checkpoint before the first tick):
    /// the agent's secret key, so that a resumed agent publishes the same public key and
    /// draws the same mask.
    pub mask_secret: Option<[u8; 32]>,
}

/// What an agent's checkpoint file holds: its state and the length of its trajectory file
/// at the boundary (a resumed agent cuts the file back to it).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct AgentCheckpoint {
    /// The driver's and engine's state.
    pub state: AgentState,
    /// Bytes of `agent-<id>.csv` at the boundary.
    pub trajectory_len: u64,
}

/// Where the coordinator's ticks come from at a boundary.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub enum SourceState {
    /// A fixed schedule: the next tick is the one of this index.
    Fixed {
        /// Ticks handed out so far.
        consumed: u64,
    },
    /// Error-controlled ticks: the step controller's whole state.
    Adaptive(AdaptiveTicks),
}

/// What the coordinator's checkpoint holds.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CoordinatorState {
    /// Ticks completed at the boundary.
    pub ticks: u64,
    /// The tick source.
    pub source: SourceState,
    /// Stage rounds completed.
    pub rounds: usize,
    /// The tick log so far. Not in the state's serde form: it grows with the run, so a
    /// checkpoint keeps it apart (an append-only log whose length the checkpoint records).
    #[serde(skip)]
    pub timings: Vec<TickTiming>,
    /// The wall-clock instant of the start-up barrier, in nanoseconds since the Unix epoch:
    /// a resumed run keeps its pace from it, so the time a recovery took shows as lateness.
    pub origin_unix_ns: u64,
}

impl CoordinatorState {
    /// How long ago, on the wall clock, the run's start-up barrier was (zero if the clock
    /// went back).
    pub fn since_origin(&self) -> Duration {
        let now = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .unwrap_or_default();
        now.saturating_sub(Duration::from_nanos(self.origin_unix_ns))
    }
}

/// The wall-clock instant `elapsed` ago, in nanoseconds since the Unix epoch.
pub fn unix_ns_before(elapsed: Duration) -> u64 {
    let now = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default();
    now.saturating_sub(elapsed).as_nanos() as u64
}

/// The coordinator's side of checkpoints: where its state goes.
pub trait ClockCheckpoints {
    /// When the run checkpoints.
    fn plan(&self) -> CheckpointPlan;

    /// Saves the coordinator's state at a boundary every agent has confirmed, then records
    /// it as the global checkpoint. An error (a full disk) stops the run.
    fn save(&self, state: &CoordinatorState) -> Result<(), String>;
}
