//! The integrator's settings: tolerances, step limits and Newton parameters, and their checks.

use super::StiffError;

/// A tolerance that is either shared by all components or given per component.
#[derive(Clone, Debug, PartialEq)]
pub enum Tolerance {
    /// The same value for every component.
    Scalar(f64),
    /// One value per component; the length must equal the dimension.
    PerComponent(Vec<f64>),
}

impl Tolerance {
    /// The tolerance of component `i`.
    ///
    /// # Panics
    /// If the tolerance is per component and `i` is out of range.
    pub fn get(&self, i: usize) -> f64 {
        match self {
            Tolerance::Scalar(v) => *v,
            Tolerance::PerComponent(v) => v[i],
        }
    }

    /// Expands the tolerance to a vector of length `n`, checking its length.
    fn expand(&self, n: usize, name: &str) -> Result<Vec<f64>, StiffError> {
        match self {
            Tolerance::Scalar(v) => Ok(vec![*v; n]),
            Tolerance::PerComponent(v) if v.len() == n => Ok(v.clone()),
            Tolerance::PerComponent(v) => Err(StiffError::InvalidInput(format!(
                "{name} has {} components, the system has {n}",
                v.len()
            ))),
        }
    }
}

impl From<f64> for Tolerance {
    fn from(v: f64) -> Self {
        Tolerance::Scalar(v)
    }
}

impl From<Vec<f64>> for Tolerance {
    fn from(v: Vec<f64>) -> Self {
        Tolerance::PerComponent(v)
    }
}

/// Settings of [`StiffIntegrator`](super::StiffIntegrator).
#[derive(Clone, Debug, PartialEq)]
pub struct StiffOptions {
    /// Relative tolerance (each value `>= 0`; values below `10 eps` act as `10 eps`
    /// in the Newton stopping test).
    pub rtol: Tolerance,
    /// Absolute tolerance (each value `> 0`).
    pub atol: Tolerance,
    /// First step size of a call when no step is carried over; estimated if `None`.
    pub h_init: Option<f64>,
    /// Smallest step size the controller may choose. The effective floor is
    /// `max(h_min, 10 eps |t|)`; a clipped last step may be smaller.
    pub h_min: f64,
    /// Largest step size.
    pub h_max: f64,
    /// Maximum number of attempted steps (accepted or not) per call.
    pub max_steps: usize,
    /// Maximum number of Newton iterations per step.
    pub max_newton_iters: usize,
    /// Safety factor of the step-size controller, in `(0, 1]`.
    pub safety: f64,
    /// Smallest ratio `h_new / h` after an error-test failure or acceptance, in `(0, 1)`.
    pub min_step_ratio: f64,
    /// Largest ratio `h_new / h`, `> 1`.
    pub max_step_ratio: f64,
    /// Newton contraction rate below which the Jacobian is kept for the next step.
    pub jacobian_reuse_rate: f64,
    /// Step-size ratios `h_new / h` in `[1, step_hold_ratio]` keep the old step
    /// and its LU factors.
    pub step_hold_ratio: f64,
    /// Evaluate the Jacobian at the three stage times `(t + c_j h, x)` instead of
    /// once at `(t, x)`. Newton then converges in one iteration on linear
    /// time-varying systems, which keeps steps long when the gains change fast
    /// within a step; each refresh costs three Jacobian evaluations.
    pub stage_jacobians: bool,
}

impl Default for StiffOptions {
    fn default() -> Self {
        Self {
            rtol: Tolerance::Scalar(1e-8),
            atol: Tolerance::Scalar(1e-12),
            h_init: None,
            h_min: 0.0,
            h_max: f64::INFINITY,
            max_steps: 100_000,
            max_newton_iters: 7,
            safety: 0.9,
            min_step_ratio: 0.2,
            max_step_ratio: 8.0,
            jacobian_reuse_rate: 1e-3,
            step_hold_ratio: 1.2,
            stage_jacobians: true,
        }
    }
}

impl StiffOptions {
    /// Checks the scalar settings for consistency.
    pub(super) fn validate(&self) -> Result<(), StiffError> {
        let bad = |what: &str| Err(StiffError::InvalidInput(what.to_string()));
        if !(self.h_min >= 0.0 && self.h_min.is_finite()) {
            return bad("h_min must be finite and >= 0");
        }
        if self.h_max.is_nan() || self.h_max <= 0.0 || self.h_max < self.h_min {
            return bad("h_max must be > 0 and >= h_min");
        }
        if let Some(h) = self.h_init {
            if !(h > 0.0 && h.is_finite()) {
                return bad("h_init must be finite and > 0");
            }
        }
        if self.max_steps == 0 || self.max_newton_iters == 0 {
            return bad("max_steps and max_newton_iters must be >= 1");
        }
        if !(self.safety > 0.0 && self.safety <= 1.0) {
            return bad("safety must lie in (0, 1]");
        }
        if !(self.min_step_ratio > 0.0 && self.min_step_ratio < 1.0) {
            return bad("min_step_ratio must lie in (0, 1)");
        }
        if !(self.max_step_ratio > 1.0 && self.max_step_ratio.is_finite()) {
            return bad("max_step_ratio must be finite and > 1");
        }
        if !(self.jacobian_reuse_rate >= 0.0 && self.step_hold_ratio >= 1.0) {
            return bad("jacobian_reuse_rate must be >= 0 and step_hold_ratio >= 1");
        }
        Ok(())
    }

    /// Expands and checks the tolerances for a system of dimension `n`.
    pub(super) fn tolerances(&self, n: usize) -> Result<(Vec<f64>, Vec<f64>), StiffError> {
        let rtol = self.rtol.expand(n, "rtol")?;
        let atol = self.atol.expand(n, "atol")?;
        if rtol.iter().any(|r| !(r.is_finite() && *r >= 0.0)) {
            return Err(StiffError::InvalidInput(
                "rtol must be finite and >= 0".into(),
            ));
        }
        if atol.iter().any(|a| !(a.is_finite() && *a > 0.0)) {
            return Err(StiffError::InvalidInput(
                "atol must be finite and > 0".into(),
            ));
        }
        Ok((rtol, atol))
    }
}
