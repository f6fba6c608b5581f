//! The per-agent engine: one agent's generator, objective and tracking loop, advanced one
//! stage (one exchange round) at a time. Pure state updates: no I/O, no IPC.
//!
//! The multi-process runtime and the in-process simulator both drive this type with the same
//! [`Tick`] values and stage numbers and the same neighbour values, so they perform the same floating-point
//! operations.

use crate::clock::{NaturalClock, Tick};
use crate::controller::Controller;
use crate::generator::{DenseOutput, Generator, Scheme};
use crate::objective::Objective;
use crate::plant::Plant;
use crate::stiff::StiffOptions;
use crate::tracking::{LoopGains, LoopState, Reference, TrackingError, TrackingLoop};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use thiserror::Error;

mod snapshot;

pub use snapshot::EngineState;

/// One logged instant of an agent: the columns of its trajectory file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Time.
    pub t: f64,
    /// `mu(t)`.
    pub mu: f64,
    /// Output `y_i`.
    pub y: Vec<f64>,
    /// Generator estimate `varpi_i`.
    pub varpi: Vec<f64>,
    /// Input `u_i` (empty without a plant).
    pub u: Vec<f64>,
    /// `theta_hat_i` (Section VI only).
    pub theta_hat: Option<f64>,
    /// Generator multiplier `p_i` (private to the agent; logged in its own file only).
    pub p: Vec<f64>,
    /// Plant state blocks `x_2 .. x_m` (`x_1 = y`); empty without a plant.
    pub x: Vec<Vec<f64>>,
}

/// What a stage produced.
#[derive(Debug, Clone, PartialEq)]
pub enum StageOutcome {
    /// More stages follow in this tick.
    Continue,
    /// The tick is complete; this is the agent's state at its end.
    TickComplete(Row),
    /// Error-controlled ticks: the previous attempt was accepted (this is the row at its end)
    /// and this stage began the next one; more stages follow.
    Accepted(Row),
}

/// Why an agent stopped.
#[derive(Debug, Error)]
pub enum EngineError {
    /// A value became non-finite; the last finite row is kept.
    #[error("non-finite {what} at tick {k}, stage {stage}")]
    NonFinite {
        /// Tick.
        k: u64,
        /// Stage.
        stage: u32,
        /// Which quantity.
        what: &'static str,
    },
    /// The local loop failed.
    #[error("tracking loop failed at tick {k}: {source}")]
    Tracking {
        /// Tick.
        k: u64,
        /// Cause.
        source: TrackingError,
    },
    /// The caller passed the wrong number of neighbour values.
    #[error("expected {expected} neighbour values, got {got}")]
    NeighbourCount {
        /// Number of neighbours.
        expected: usize,
        /// Values passed.
        got: usize,
    },
    /// A mask of `p_i(t0)` was given with the wrong length or after the first stage.
    #[error("cannot mask p_i(t0): {0}")]
    Mask(String),
    /// Error-controlled ticks: a tick starts neither where the attempt in trial started (a
    /// redo) nor where it ended (the next step).
    #[error(
        "tick {k} starts at t = {t:?}, neither the start ({start:?}) nor the end ({end:?}) of \
         the step in trial"
    )]
    OutOfStep {
        /// Tick.
        k: u64,
        /// Its start.
        t: f64,
        /// Start of the step in trial.
        start: f64,
        /// End of the step in trial.
        end: f64,
    },
    /// A saved state does not fit this engine ([`AgentEngine::restore`]).
    #[error("cannot restore the saved state: {0}")]
    Restore(String),
    /// The stage number is outside the scheme.
    #[error("stage {stage} does not exist in a {stages}-stage scheme")]
    BadStage {
        /// Requested stage.
        stage: u32,
        /// Stages of the scheme.
        stages: usize,
    },
}

/// Everything one agent's engine is built from, as plain values.
#[derive(Debug, Clone)]
pub struct AgentParams {
    /// Agent id.
    pub id: u32,
    /// The agent's index in the topology.
    pub index: usize,
    /// Neighbour indices and edge weights, in the order [`AgentEngine::stage`] takes their
    /// values.
    pub neighbours: Vec<(usize, f64)>,
    /// Runge-Kutta scheme of the generator.
    pub scheme: Scheme,
    /// The private objective `f_i`.
    pub objective: Objective,
    /// `varpi_i(t0)`.
    pub varpi0: Vec<f64>,
    /// `p_i(t0)` before any mask.
    pub p0: Vec<f64>,
    /// The agent's plant.
    pub plant: Plant,
    /// The agent's tracking controller.
    pub controller: Controller,
    /// The tracking loop's gain functions.
    pub loop_gains: LoopGains,
    /// The generator's natural clock (gain and horizon).
    pub clock: NaturalClock,
    /// Initial time.
    pub t0: f64,
    /// `end.policy = "hold"`: the generator's `t_end`. Ticks from there on are hold ticks:
    /// the reference stays at the last estimate (`r' = 0`) and the tracking loop's gains stay
    /// at `mu(t_end)`.
    pub hold_from: Option<f64>,
    /// Tolerances of the local stiff integrator.
    pub stiff: StiffOptions,
    /// `spacing = "adaptive"`: the tolerance of the generator's error estimate. Each step is
    /// then tried first and kept only once the coordinator accepts it.
    pub step_tolerance: Option<StepTolerance>,
}

/// The tolerance of error-controlled ticks (`schedule.rtol`, `schedule.atol`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepTolerance {
    /// Relative tolerance.
    pub rtol: f64,
    /// Absolute tolerance.
    pub atol: f64,
}

/// What a tick mutates, saved at the start of a step in trial so that a rejected step is
/// redone from exactly the same state.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Saved {
    generator: Generator,
    tracking: LoopState,
    hold: ReferenceHold,
    last_row: Row,
}

/// A step in trial (error-controlled ticks): tried, not yet accepted or rejected.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Trial {
    /// The attempt's tick.
    tick: Tick,
    /// The state at its start.
    saved: Saved,
    /// The neighbours' values its stage 0 read: the same values a redo's stage 0 needs, since
    /// the state at the step's start is unchanged.
    inputs0: Vec<Vec<f64>>,
    /// The row at its end, once its last stage has run.
    row: Option<Row>,
}

/// One agent's complete private state.
pub struct AgentEngine {
    id: u32,
    started: bool,
    index: usize,
    neighbours: Vec<(usize, f64)>,
    objective: Objective,
    offset: Vec<f64>,
    generator: Generator,
    tracking: TrackingLoop,
    clock: NaturalClock,
    hold_from: Option<f64>,
    last_row: Row,
    hold: ReferenceHold,
    step_tolerance: Option<StepTolerance>,
    trial: Option<Trial>,
    error_norm: f64,
}

/// The window, in ticks, over which a Section VI agent's generator must stay still in `f64`
/// before its loop's reference is held (see [`ReferenceHold`]).
pub const QUIET_WINDOW: usize = 32;

/// How many units of `f64::EPSILON` (of the update's own scale, see [`at_rest`]) the
/// generator's estimate may move over [`QUIET_WINDOW`] ticks and still count as at rest.
const RESOLUTION_ULPS: f64 = 4.0;

/// The reference hold of a Section VI loop. Below the generator's `f64` noise floor its
/// `varpi_i` moves by rounding only (a few ulps back and forth), and `d varpi/dt` is noise
/// that the adaptive law's `alpha_xi^(2 L_q)` weights amplify without bound. Once `varpi_i`
/// has moved by no more than [`RESOLUTION_ULPS`] ulps over the last [`QUIET_WINDOW`] ticks,
/// the reference is held at the generator's value from then on (`r' = 0`); the generator
/// itself goes on (its neighbours still read it).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct ReferenceHold {
    /// `varpi_i` at the ends of the last ticks, oldest first (at most `QUIET_WINDOW + 1`).
    history: VecDeque<Vec<f64>>,
    /// The held `varpi_i`, once held.
    value: Option<Vec<f64>>,
    /// The time from which the reference is held.
    since: Option<f64>,
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

/// Whether the generator's estimate is at rest in `f64`: from `before` (some ticks ago) to
/// `now` every component moved by at most [`RESOLUTION_ULPS`] units of `f64::EPSILON` times
/// the scale at which its update is computed, `max(|varpi|, h |p|)` (the slope sums `p`
/// and the gradient, which cancel at the optimum; `h` is the step in `s`).
pub fn at_rest(before: &[f64], now: &[f64], p: &[f64], h: f64) -> bool {
    let tol = RESOLUTION_ULPS * f64::EPSILON * max_abs(now).max(h * max_abs(p));
    before.iter().zip(now).all(|(a, b)| (a - b).abs() <= tol)
}

impl AgentEngine {
    /// Build one agent's engine from plain parameter values (the file formats crate builds
    /// them from a scenario and a private file).
    pub fn new(params: AgentParams) -> Result<Self, EngineError> {
        let AgentParams {
            id,
            index,
            neighbours,
            scheme,
            objective,
            varpi0,
            p0,
            plant,
            controller,
            loop_gains,
            clock,
            t0,
            hold_from,
            stiff,
            step_tolerance,
        } = params;
        let offset = objective.output_offset();
        let generator = Generator::new(scheme, varpi0.clone(), p0.clone());
        let r0: Vec<f64> = varpi0.iter().zip(&offset).map(|(v, o)| v + o).collect();
        let tracking =
            TrackingLoop::new(&plant, &controller, &loop_gains, clock.horizon, &r0, stiff)
                .map_err(|source| EngineError::Tracking { k: 0, source })?;
        let sample = tracking.sample(t0, &r0, &vec![0.0; r0.len()]);
        let last_row = Row {
            t: t0,
            mu: clock.horizon.mu(t0),
            y: sample.y,
            varpi: varpi0,
            u: sample.u,
            theta_hat: sample.theta_hat,
            p: p0,
            x: sample.x.iter().skip(1).cloned().collect(),
        };
        Ok(AgentEngine {
            id,
            started: false,
            index,
            neighbours,
            objective,
            offset,
            generator,
            tracking,
            clock,
            hold_from,
            last_row,
            hold: ReferenceHold::default(),
            step_tolerance,
            trial: None,
            error_norm: 0.0,
        })
    }

    /// Error-controlled ticks: the local error norm of the step whose last stage ran last
    /// (at most 1: within tolerance); 0 with a fixed schedule.
    pub fn error_norm(&self) -> f64 {
        self.error_norm
    }

    /// Error-controlled ticks, at the end of the run: the row of the last step tried, which
    /// the coordinator accepted (it stops only after an accepted step). `None` with a fixed
    /// schedule (every row was given at its tick) or when no step was tried.
    pub fn conclude(&mut self) -> Option<Row> {
        let row = self.trial.take()?.row?;
        self.last_row = row.clone();
        Some(row)
    }

    /// Stage 0 of an error-controlled tick: settle the step in trial (accepted if `tick`
    /// starts at its end, rejected if at its start: then restore the saved state and read the
    /// saved inputs), then save the state for this one. Returns the accepted row, if any.
    fn begin_trial(
        &mut self,
        tick: &Tick,
        neighbour_varpi: &[&[f64]],
    ) -> Result<(Option<Row>, Vec<Vec<f64>>), EngineError> {
        let mut accepted = None;
        let mut inputs0: Vec<Vec<f64>> = neighbour_varpi.iter().map(|v| v.to_vec()).collect();
        if let Some(trial) = self.trial.take() {
            let end = trial.row.as_ref().map(|r| r.t);
            if tick.t == trial.tick.t && tick.k > trial.tick.k {
                // Rejected: every agent restores the same state and redoes the step.
                let Saved {
                    generator,
                    tracking,
                    hold,
                    last_row,
                } = trial.saved;
                self.generator = generator;
                self.tracking
                    .restore(&tracking)
                    .expect("saved from this loop");
                self.hold = hold;
                self.last_row = last_row;
                inputs0 = trial.inputs0;
            } else if Some(tick.t) == end && tick.t == trial.tick.t_next {
                accepted = trial.row;
            } else {
                return Err(EngineError::OutOfStep {
                    k: tick.k,
                    t: tick.t,
                    start: trial.tick.t,
                    end: trial.tick.t_next,
                });
            }
        }
        self.trial = Some(Trial {
            tick: *tick,
            saved: Saved {
                generator: self.generator.clone(),
                tracking: self.tracking.snapshot(),
                hold: self.hold.clone(),
                last_row: self.last_row.clone(),
            },
            inputs0: inputs0.clone(),
            row: None,
        });
        Ok((accepted, inputs0))
    }

    /// The agent's id.
    pub fn id(&self) -> u32 {
        self.id
    }

    /// The agent's index in the topology.
    pub fn index(&self) -> usize {
        self.index
    }

    /// Neighbour indices and weights, in the order [`Self::stage`] expects their values.
    pub fn neighbours(&self) -> &[(usize, f64)] {
        &self.neighbours
    }

    /// The value to publish for the coming round: `varpi_i` at the next stage point.
    pub fn published(&self) -> &[f64] {
        self.generator.stage_varpi()
    }

    /// Masked privacy mode: add `mask` to `p_i(t0)` (and to the logged initial row). Allowed
    /// only before the first stage.
    pub fn mask_initial_p(&mut self, mask: &[f64]) -> Result<(), EngineError> {
        if self.started {
            return Err(EngineError::Mask(
                "the generator has already started".into(),
            ));
        }
        let m = self.generator.p().len();
        if mask.len() != m || mask.iter().any(|x| !x.is_finite()) {
            return Err(EngineError::Mask(format!(
                "expected {m} finite values, got {}",
                mask.len()
            )));
        }
        self.generator.shift_p(mask);
        self.last_row.p = self.generator.p().to_vec();
        Ok(())
    }

    /// The most recent logged row (initially the state at `t0`).
    pub fn last_row(&self) -> &Row {
        &self.last_row
    }

    /// Largest `|u|` seen at the local integrator's accepted points.
    pub fn peak_u(&self) -> f64 {
        self.tracking.peak_u()
    }

    /// The agent's tracking loop (plant and controller state), for diagnostics.
    pub fn tracking(&self) -> &TrackingLoop {
        &self.tracking
    }

    /// Whether the Section V loop runs on the quasi-steady state of its sliding variable.
    pub fn is_quasi_steady(&self) -> bool {
        self.tracking.is_quasi_steady()
    }

    /// Compute stage `stage` of `tick` from the neighbours' values at this stage point (in the
    /// order of [`Self::neighbours`]).
    pub fn stage(
        &mut self,
        tick: &Tick,
        stage: u32,
        neighbour_varpi: &[&[f64]],
    ) -> Result<StageOutcome, EngineError> {
        if neighbour_varpi.len() != self.neighbours.len() {
            return Err(EngineError::NeighbourCount {
                expected: self.neighbours.len(),
                got: neighbour_varpi.len(),
            });
        }
        let stages = self.generator.scheme().stages();
        if stage as usize >= stages {
            return Err(EngineError::BadStage { stage, stages });
        }
        self.started = true;
        let mut accepted = None;
        let saved_inputs;
        let mut neighbour_varpi = neighbour_varpi;
        let redo_refs: Vec<&[f64]>;
        if self.step_tolerance.is_some() && stage == 0 {
            (accepted, saved_inputs) = self.begin_trial(tick, neighbour_varpi)?;
            redo_refs = saved_inputs.iter().map(Vec::as_slice).collect();
            neighbour_varpi = &redo_refs;
        }
        let inputs: Vec<(&[f64], f64)> = neighbour_varpi
            .iter()
            .zip(&self.neighbours)
            .map(|(v, (_, w))| (*v, *w))
            .collect();
        let done = self
            .generator
            .stage(stage as usize, tick.h, &inputs, &self.objective);
        if !self.generator.is_finite() {
            return Err(EngineError::NonFinite {
                k: tick.k,
                stage,
                what: "generator state",
            });
        }
        if !done {
            return Ok(match accepted {
                Some(row) => StageOutcome::Accepted(row),
                None => StageOutcome::Continue,
            });
        }
        if let Some(tol) = self.step_tolerance {
            self.error_norm = self.generator.error_norm(tick.h, tol.rtol, tol.atol);
        }
        let dense = self.generator.finish_step(tick.h);
        let row = match &self.hold.value {
            Some(v) => {
                let held = DenseOutput::constant(self.generator.scheme(), v.clone(), tick.h);
                self.complete_tick(tick, stage, &held)?
            }
            None => self.complete_tick(tick, stage, &dense)?,
        };
        self.update_hold(tick);
        self.last_row = row.clone();
        if let Some(trial) = &mut self.trial {
            // In trial: the row is given once the coordinator accepts the step.
            trial.row = Some(row);
            return Ok(StageOutcome::Continue);
        }
        Ok(StageOutcome::TickComplete(row))
    }

    /// The time from which this agent's tracking loop follows a held reference, if it does.
    pub fn reference_held_since(&self) -> Option<f64> {
        self.hold.since
    }

    /// Hold the reference of a Section VI loop once the generator is at rest in `f64` over
    /// the last [`QUIET_WINDOW`] ticks.
    fn update_hold(&mut self, tick: &Tick) {
        if self.hold.value.is_some() || !self.tracking.holds_converged_reference() {
            return;
        }
        let h = &mut self.hold;
        h.history.push_back(self.generator.varpi().to_vec());
        if h.history.len() > QUIET_WINDOW + 1 {
            h.history.pop_front();
        }
        if h.history.len() == QUIET_WINDOW + 1
            && at_rest(
                &h.history[0],
                self.generator.varpi(),
                self.generator.p(),
                tick.h,
            )
        {
            h.value = Some(self.generator.varpi().to_vec());
            h.since = Some(tick.t_next);
            h.history.clear();
            self.tracking.hold_reference();
        }
    }

    fn complete_tick(
        &mut self,
        tick: &Tick,
        stage: u32,
        dense: &DenseOutput,
    ) -> Result<Row, EngineError> {
        let hold = self.hold_from.filter(|&t_end| tick.t >= t_end);
        if let Some(t_end) = hold {
            self.tracking.freeze_gains(self.clock.horizon.mu(t_end));
        }
        let reference = Reference {
            dense,
            clock: &self.clock,
            t0: tick.t,
            offset: &self.offset,
            frozen: hold.is_some(),
        };
        self.tracking
            .advance(&reference, tick.t, tick.t_next)
            .map_err(|source| EngineError::Tracking { k: tick.k, source })?;
        let m = self.offset.len();
        let (mut r, mut rdot) = (vec![0.0; m], vec![0.0; m]);
        reference.at(tick.t_next, &mut r, &mut rdot);
        let sample = self.tracking.sample(tick.t_next, &r, &rdot);
        let row = Row {
            t: tick.t_next,
            mu: match hold {
                Some(t_end) => self.clock.horizon.mu(t_end),
                None => self.clock.horizon.mu(tick.t_next),
            },
            y: sample.y,
            varpi: self.generator.varpi().to_vec(),
            u: sample.u,
            theta_hat: sample.theta_hat,
            p: self.generator.p().to_vec(),
            x: sample.x.iter().skip(1).cloned().collect(),
        };
        let finite = row
            .y
            .iter()
            .chain(&row.u)
            .chain(&row.varpi)
            .all(|x| x.is_finite())
            && row.theta_hat.is_none_or(f64::is_finite);
        if !finite {
            return Err(EngineError::NonFinite {
                k: tick.k,
                stage,
                what: "output or input",
            });
        }
        Ok(row)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rest_means_a_few_ulps_of_the_update_scale() {
        let v = [0.75, -0.5];
        let ulp = f64::EPSILON * 0.75;
        let moved = |d: f64| [0.75 + d, -0.5];
        // Within 4 ulps of |varpi| (p small): at rest.
        assert!(at_rest(&v, &v, &[0.01, 0.0], 0.1));
        assert!(at_rest(&moved(3.0 * ulp), &v, &[0.01, 0.0], 0.1));
        assert!(!at_rest(&moved(8.0 * ulp), &v, &[0.01, 0.0], 0.1));
        // A large p (the masked mode) raises the update's rounding scale to h |p|.
        assert!(at_rest(&moved(8.0 * ulp), &v, &[100.0, 0.0], 0.1));
        assert!(!at_rest(&moved(1e-9), &v, &[100.0, 0.0], 0.1));
    }
}
