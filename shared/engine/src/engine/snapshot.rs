//! [`EngineState`]: everything an [`AgentEngine`] changes as it runs, taken at a tick boundary
//! and put back into an engine built from the same parameters, bit for bit.
//!
//! A checkpoint stores it (`dptco_formats::checkpoint` writes it as exact bits with postcard),
//! and a resumed engine then computes exactly what the one it was taken from would have: the
//! parameters (the private objective, the plant, the gains) are rebuilt from the agent's files,
//! the state comes from here. Its fields are the engine's own; nothing outside this crate reads
//! them.

use super::{AgentEngine, EngineError, ReferenceHold, Row, Trial};
use crate::generator::Generator;
use crate::tracking::LoopState;
use serde::{Deserialize, Serialize};

/// The state of an [`AgentEngine`] at a tick boundary (see the module documentation).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EngineState {
    started: bool,
    generator: Generator,
    tracking: LoopState,
    last_row: Row,
    hold: ReferenceHold,
    trial: Option<Trial>,
    error_norm: f64,
}

impl EngineState {
    /// The time of the engine's last row: where a resumed run continues.
    pub fn t(&self) -> f64 {
        self.last_row.t
    }
}

impl AgentEngine {
    /// The engine's state, to be put back later with [`Self::restore`].
    pub fn snapshot(&self) -> EngineState {
        EngineState {
            started: self.started,
            generator: self.generator.clone(),
            tracking: self.tracking.snapshot(),
            last_row: self.last_row.clone(),
            hold: self.hold.clone(),
            trial: self.trial.clone(),
            error_norm: self.error_norm,
        }
    }

    /// Puts back `state`, taken by [`Self::snapshot`] of an engine built from the same
    /// parameters. Refuses a state of another shape (another dimension, scheme or plant), and
    /// then changes nothing.
    pub fn restore(&mut self, state: EngineState) -> Result<(), EngineError> {
        let refuse = |what: String| Err(EngineError::Restore(what));
        let (mine, theirs) = (&self.generator, &state.generator);
        if mine.scheme() != theirs.scheme() {
            return refuse(format!(
                "the scheme is {}, the saved state's {}",
                mine.scheme().name(),
                theirs.scheme().name()
            ));
        }
        if mine.varpi().len() != theirs.varpi().len() || !theirs.is_consistent() {
            return refuse(format!(
                "the estimate has {} components, the saved state's {}",
                mine.varpi().len(),
                theirs.varpi().len()
            ));
        }
        let mut tracking = self.tracking.clone();
        tracking.restore(&state.tracking).or_else(refuse)?;
        self.tracking = tracking;
        self.started = state.started;
        self.generator = state.generator;
        self.last_row = state.last_row;
        self.hold = state.hold;
        self.trial = state.trial;
        self.error_norm = state.error_norm;
        Ok(())
    }
}
