//! Failures of a call, and the non-finite values met during a step attempt that explain them.

use thiserror::Error;

/// Failures of [`StiffIntegrator::integrate`](super::StiffIntegrator::integrate).
///
/// In every case except [`StiffError::InvalidInput`] the state passed in holds
/// the last accepted (finite) state, and `t` is its time.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum StiffError {
    /// Inconsistent arguments or options.
    #[error("invalid input: {0}")]
    InvalidInput(String),
    /// The initial state has a non-finite component (computed states that are not
    /// finite make the step fail and be retried with a smaller size).
    #[error("state component {component} is not finite at t = {t}")]
    NonFiniteState {
        /// Time of the offending state.
        t: f64,
        /// Index of the first non-finite component.
        component: usize,
    },
    /// The right-hand side returned a non-finite value and no smaller step helped.
    #[error(
        "right-hand side component {component} is not finite at t = {t_eval} \
         (last accepted t = {t})"
    )]
    NonFiniteRhs {
        /// Time of the last accepted state.
        t: f64,
        /// Time at which the right-hand side was evaluated.
        t_eval: f64,
        /// Index of the first non-finite component.
        component: usize,
    },
    /// The Jacobian has a non-finite entry and no smaller step helped.
    #[error(
        "Jacobian entry ({row}, {col}) is not finite at t = {t_eval} \
         (last accepted t = {t})"
    )]
    NonFiniteJacobian {
        /// Time of the last accepted state.
        t: f64,
        /// Time at which the Jacobian was evaluated.
        t_eval: f64,
        /// Row of the first non-finite entry.
        row: usize,
        /// Column of the first non-finite entry.
        col: usize,
    },
    /// The step size chosen by the controller fell below the admissible floor.
    #[error("step size {h} fell below the minimum {h_min} at t = {t}")]
    StepSizeUnderflow {
        /// Time of the last accepted state.
        t: f64,
        /// Rejected step size.
        h: f64,
        /// Effective floor `max(h_min, 10 eps |t|)`.
        h_min: f64,
    },
    /// The call attempted [`StiffOptions::max_steps`](super::StiffOptions::max_steps) steps without reaching `t1`.
    #[error("{max_steps} steps attempted without reaching the end; stopped at t = {t}")]
    TooManySteps {
        /// Time of the last accepted state.
        t: f64,
        /// The limit that was reached.
        max_steps: usize,
    },
}

impl StiffError {
    /// Time of the last accepted state, if the error arose during integration.
    pub fn t(&self) -> Option<f64> {
        match self {
            StiffError::InvalidInput(_) => None,
            StiffError::NonFiniteState { t, .. }
            | StiffError::NonFiniteRhs { t, .. }
            | StiffError::NonFiniteJacobian { t, .. }
            | StiffError::StepSizeUnderflow { t, .. }
            | StiffError::TooManySteps { t, .. } => Some(*t),
        }
    }
}

/// A non-finite value met during a step attempt.
#[derive(Clone, Copy, Debug)]
pub(super) enum Cause {
    /// Right-hand side component `component` at time `t_eval`.
    Rhs { t_eval: f64, component: usize },
    /// Jacobian entry `(row, col)` at time `t_eval`.
    Jacobian { t_eval: f64, row: usize, col: usize },
}

impl Cause {
    /// The error reported when the step size underflows because of this cause.
    pub(super) fn into_error(self, t: f64) -> StiffError {
        match self {
            Cause::Rhs { t_eval, component } => StiffError::NonFiniteRhs {
                t,
                t_eval,
                component,
            },
            Cause::Jacobian { t_eval, row, col } => StiffError::NonFiniteJacobian {
                t,
                t_eval,
                row,
                col,
            },
        }
    }
}
