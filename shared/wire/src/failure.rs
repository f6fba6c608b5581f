//! [`Failure`]: which agent stopped a run, at which round, and why.

use serde::{Deserialize, Serialize};

/// An agent failure: which agent stopped the run, at which round, and why. The one failure
/// type of the system: the coordinator, the simulator and `summary.json` all use it.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Failure {
    /// Agent id.
    pub agent: u32,
    /// Tick.
    pub tick: u64,
    /// Stage.
    pub stage: u32,
    /// What happened.
    pub message: String,
}
