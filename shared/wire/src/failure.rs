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
    /// Whether a process or a link failed (a process died or hung, a link dropped), which a
    /// restart from the last checkpoint can clear; `false` for a failure of the computation
    /// or its limits (a non-finite value, a late tick under `on_late = "deadline"`, a step
    /// the controller cannot make, a checkpoint that cannot be written), which would recur.
    #[serde(default)]
    pub transient: bool,
}
