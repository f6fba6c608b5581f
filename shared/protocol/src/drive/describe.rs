//! The coordinator's failure texts: every agent named by its id, every failure logged once
//! where it is made.

use super::ClockPlan;
use crate::transport::RoundError;
use dptco_engine::clock::Tick;
use dptco_engine::step_control::StepError;
use dptco_wire::failure::Failure;
use dptco_wire::message::Done;
use dptco_wire::pace::TickTiming;

impl ClockPlan<'_> {
    /// The id of agent `index` (`u32::MAX` if the index is unknown).
    pub fn id_of(&self, index: usize) -> u32 {
        self.agent_ids.get(index).copied().unwrap_or(u32::MAX)
    }

    /// The ids of agents `list`, comma-separated.
    fn ids(&self, list: &[usize]) -> String {
        let ids: Vec<String> = list.iter().map(|a| self.id_of(*a).to_string()).collect();
        ids.join(", ")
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
                let mut text = format!("agent {} missed the stage deadline", self.ids(agents));
                if !waiting.is_empty() {
                    text += &format!(
                        " (agent {} waited for its neighbours' estimates)",
                        self.ids(waiting)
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

    /// Why the start-up failed: the agents that did not connect in time, or what else
    /// happened.
    pub(super) fn not_ready<E: std::fmt::Display>(&self, e: &RoundError<E>) -> String {
        match e {
            RoundError::Timeout { agents, .. } => format!(
                "agent {} did not connect and report ready within the connect timeout ({} ms)",
                self.ids(agents),
                self.connect_timeout.as_millis()
            ),
            _ => self.describe(e),
        }
    }

    /// The failure of round `(tick.k, stage)`: the agent the error names first stopped the run.
    pub(super) fn round_failure<E: std::fmt::Display>(
        &self,
        tick: &Tick,
        stage: u32,
        e: &RoundError<E>,
    ) -> Failure {
        let message = self.describe(e);
        tracing::error!(
            tick = tick.k,
            stage,
            "{message}; stopping the run for everyone"
        );
        Failure {
            agent: e.agent().map(|a| self.id_of(a)).unwrap_or(u32::MAX),
            tick: tick.k,
            stage,
            message,
            transient: !matches!(e, RoundError::Reported { .. }),
        }
    }

    /// The failure of a paced tick that completed after its deadline under
    /// `on_late = "deadline"` (agent `u32::MAX`: no agent is to blame).
    pub(super) fn late_failure(&self, tick: &Tick, timing: &TickTiming) -> Failure {
        let message = format!(
            "tick {} (t = {:?} to {:?}) completed {:.3} ms after its real-time deadline \
             (pace {}); runtime.on_late = \"deadline\" stops the run",
            tick.k,
            tick.t,
            tick.t_next,
            1e3 * timing.lateness_s.unwrap_or(0.0),
            self.pace
        );
        tracing::error!(tick = tick.k, "{message}");
        Failure {
            agent: u32::MAX,
            tick: tick.k,
            stage: self.stages.saturating_sub(1),
            message,
            transient: false,
        }
    }
}

/// The failure of an adaptive tick source that cannot make tick `k` (agent `u32::MAX`).
pub(super) fn step_failure(k: u64, e: &StepError) -> Failure {
    let message = e.to_string();
    tracing::error!(tick = k, "{message}; stopping the run for everyone");
    Failure {
        agent: u32::MAX,
        tick: k,
        stage: 0,
        message,
        transient: false,
    }
}

/// The failure of the coordinator's checkpoint after `tick`, the `ticks`-th (agent
/// `u32::MAX`); `cause` names the file.
pub(super) fn checkpoint_failure(tick: &Tick, ticks: usize, cause: String) -> Failure {
    let message = format!("cannot write the checkpoint after {ticks} ticks: {cause}");
    tracing::error!(tick = tick.k, "{message}; stopping the run for everyone");
    Failure {
        agent: u32::MAX,
        tick: tick.k,
        stage: 0,
        message,
        transient: false,
    }
}
