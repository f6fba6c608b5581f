//! What the coordinator's loop returns: its outcome, or why it could not run.

use dptco_wire::failure::Failure;
use dptco_wire::pace::TickTiming;
use thiserror::Error;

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
    /// or when a paced tick was late under [`dptco_wire::pace::LatePolicy::Deadline`] (agent `u32::MAX`).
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
    /// The checkpoint to resume from does not fit the run, or the one before the first tick
    /// could not be written.
    #[error("checkpoint: {message}")]
    Checkpoint {
        /// What is wrong, naming the file.
        message: String,
    },
    /// The transport failed outside a round wait.
    #[error("transport failure: {0}")]
    Transport(#[source] E),
}
