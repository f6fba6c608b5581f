//! Error-controlled implicit integrator for the stiff local loops of the agents.
//!
//! Every agent integrates its plant together with its prescribed-time tracking
//! controller between two clock ticks. The controller gains grow like powers of
//! `mu(t) = 1/(T - t)` or like `exp(mu)`, so the Jacobian has eigenvalues from
//! `O(1)` to `1e20` and beyond, while the states that decay towards zero must
//! still be tracked with relative errors of about `1e-10`.
//!
//! # Method: Radau IIA, three stages, order 5
//!
//! One step from `(t, x)` with size `h` solves the collocation equations for the
//! stage increments `z_i = X_i - x`, `i = 1, 2, 3`,
//!
//! ```text
//! z_i = h * sum_j a_ij f(t + c_j h, x + z_j),        x_new = x + z_3,
//! ```
//!
//! with the Radau right nodes `c = ((4 - sqrt6)/10, (4 + sqrt6)/10, 1)` and the
//! collocation matrix
//!
//! ```text
//!     | (88 - 7 sqrt6)/360       (296 - 169 sqrt6)/1800   (-2 + 3 sqrt6)/225 |
//! A = | (296 + 169 sqrt6)/1800   (88 + 7 sqrt6)/360       (-2 - 3 sqrt6)/225 |
//!     | (16 - sqrt6)/36          (16 + sqrt6)/36          1/9                |
//! ```
//!
//! (Hairer and Wanner, *Solving Ordinary Differential Equations II*, Sect. IV.5).
//! The entries follow from the collocation conditions `sum_j a_ij c_j^(k-1) =
//! c_i^k / k`, `k = 1, 2, 3`; the unit tests check these conditions, the
//! quadrature conditions of order 5 and L-stability numerically.
//!
//! Properties that motivate the choice:
//!
//! * order 5 and stage order 3, so a relative accuracy of `1e-10` costs a
//!   moderate number of steps, and the order reduction that low-stage-order
//!   methods (SDIRK, Rosenbrock) show on stiff problems with time-dependent
//!   coefficients such as `mu(t)^k` stays mild;
//! * A-stable and L-stable (`R(infinity) = 0`) and stiffly accurate (`b` is the
//!   last row of `A`): a component with `h * lambda = -1e20` is projected onto
//!   its slow manifold instead of oscillating, which is what the tracking loops
//!   need when the gains explode near the prescribed time;
//! * unlike Rosenbrock methods, the order does not depend on an exact Jacobian:
//!   the Jacobian only drives the Newton iteration and may be frozen or come from
//!   finite differences.
//!
//! # Nonlinear solve
//!
//! Simplified Newton iteration on the stage equations with Jacobians that are
//! kept fixed during the iteration: the real `3n x 3n` matrix with blocks
//! `delta_ij I - h a_ij J_j` is factorised once by LU with partial pivoting
//! (nalgebra). For the small dimensions of the agents (`n <= 20`) this is cheap
//! and, unlike the usual complex eigen-transformation of the stage system, does
//! not force a single Jacobian for all stages. By default
//! ([`StiffOptions::stage_jacobians`]) `J_j` is the Jacobian at the stage time
//! `(t + c_j h, x)`, so that Newton is exact for linear time-varying systems and
//! the rapidly changing gains `mu(t)^k` near the prescribed time do not slow the
//! iteration down; otherwise one Jacobian at `(t, x)` serves all stages.
//!
//! The stages start from the collocation polynomial of the previous step,
//! extrapolated. The contraction rate `theta` (ratio of successive increments)
//! is monitored; the iteration is abandoned when `theta >= 0.99`, when the
//! predicted error after the remaining iterations is too large (both judged
//! from the third iteration on, since the first correction of a stiff system
//! with a stale Jacobian may overshoot and be undone by the second), or when the
//! right-hand side returns a non-finite value. After a failure with Jacobians
//! from an earlier step the step is retried with fresh ones; otherwise it is
//! shrunk. Convergence after a single iteration is accepted only when the
//! previous contraction rate was measured with Jacobians of the same age.
//! Jacobians are re-evaluated only when Newton converged slowly (`theta` above
//! [`StiffOptions::jacobian_reuse_rate`]) or after a failed step; the LU factors
//! are kept while the step size stays in a narrow band.
//!
//! # Error estimate and step size
//!
//! The embedded estimate of Hairer and Wanner (Sect. IV.8) is
//!
//! ```text
//! err = (gamma/h I - J)^(-1) (f(t, x) + (e_1 z_1 + e_2 z_2 + e_3 z_3)/h),
//! e = (-(13 + 7 sqrt6)/3, (-13 + 7 sqrt6)/3, -1/3),
//! ```
//!
//! where `gamma = 3 + 3^(2/3) - 3^(1/3)` is the real eigenvalue of `A^(-1)`. The
//! weights `e` make the bracket vanish for polynomial solutions of degree 3, so
//! the estimate is `O(h^4)`; the filter `(gamma/h I - J)^(-1)` keeps it bounded
//! for stiff components. On the first step of a call and after a rejection a
//! second filtered evaluation `f(t, x + err)` replaces `f(t, x)`, which removes
//! the spurious `O(1)` estimate of very stiff transients. The error is measured
//! in the root-mean-square norm with weights `atol_i + rtol_i max(|x_i|,
//! |x_new_i|)`. The new step is `h / quot` with `quot = err^(1/4) / fac`, `fac`
//! decreasing with the number of Newton iterations, bounded by the ratios in
//! [`StiffOptions`], combined with Gustafsson's predictive controller after
//! accepted steps. The tolerances are used as given; since the estimate is of
//! lower order than the method, the global error is typically of the order of
//! the tolerance or below.
//!
//! # Small intervals and reproducibility
//!
//! All thresholds are relative: the smallest admissible step is
//! `max(h_min, 10 eps |t|)`, the last step is clipped so that the integration
//! lands exactly on `t1`, and every step size is rounded so that `t + h` is
//! representable, which keeps the time grid free of drift when `t` is close to
//! `1` and `h` is `1e-9`. The step size proposed at the end of a call is
//! carried to the next one, so a tick-by-tick integration starts every interval
//! with a good step. The code is single-threaded and uses no randomness, hashing
//! or parallel reductions: the same inputs and the same sequence of calls on an
//! integrator give bit-identical outputs.

use nalgebra::{DMatrix, DVector, Dyn, LU};
use std::ops::AddAssign;
use thiserror::Error;

/// Collocation nodes of the three-stage Radau IIA method, `(4 -+ sqrt6)/10` and `1`
/// (nearest doubles, checked against the closed forms in the tests).
const C: [f64; 3] = [0.1550510257216822, 0.6449489742783178, 1.0];

/// Collocation matrix of the three-stage Radau IIA method (see the module doc).
const A: [[f64; 3]; 3] = [
    [
        0.1968154772236604,
        -0.06553542585019839,
        0.02377097434822015,
    ],
    [0.3944243147390873, 0.2920734116652285, -0.04154875212599793],
    [0.37640306270046725, 0.5124858261884216, 1.0 / 9.0],
];

/// Real eigenvalue of the inverse collocation matrix, `3 + 3^(2/3) - 3^(1/3)`.
const GAMMA: f64 = 3.637834252744496;

/// Weights of the stage increments in the embedded error estimate,
/// `(-(13 + 7 sqrt6)/3, (-13 + 7 sqrt6)/3, -1/3)`.
const E: [f64; 3] = [-10.048809399827416, 1.382142733160749, -1.0 / 3.0];

/// Exponent of the step-size controller: the estimate behaves like `h^4`.
const ERROR_EXPONENT: f64 = 0.25;

/// A last step may be stretched by this factor to avoid a tiny leftover step.
const STRETCH: f64 = 1.05;

/// Growth of the Newton increment tolerated in the second iteration. A frozen
/// Jacobian of a stiff system with fast-changing gains can overshoot the slow
/// components in the first iteration and undo that in the second, so the
/// convergence rate is judged (and failure predicted) from the third iteration on.
const SECOND_ITERATION_GROWTH: f64 = 4.0;

/// Error-reduction factor assumed while the contraction rate is unknown or
/// above one: only a negligible increment then counts as converged.
const UNCONVERGED_FACCON: f64 = 1e3;

/// Relative difference of step sizes below which existing LU factors are kept.
const LU_REUSE_REL: f64 = 1e-6;

/// An ordinary differential equation `x' = f(t, x)` to be integrated.
pub trait StiffSystem {
    /// Dimension of the state vector.
    fn dim(&self) -> usize;

    /// Writes `f(t, x)` into `dx` (both of length [`StiffSystem::dim`]).
    fn rhs(&self, t: f64, x: &[f64], dx: &mut [f64]);

    /// Writes the Jacobian `df/dx` at `(t, x)` into the `dim x dim` matrix `jac`.
    ///
    /// The default uses forward differences, see [`finite_difference_jacobian`].
    fn jacobian(&self, t: f64, x: &[f64], jac: &mut DMatrix<f64>) {
        finite_difference_jacobian(self, t, x, jac);
    }
}

/// The smallest finite-difference increment, `sqrt(f64::MIN_POSITIVE)`: the increment and
/// the differences of the right-hand side stay normal numbers.
const MIN_INCREMENT: f64 = 1.4916681462400413e-154;

/// Forward-difference approximation of the Jacobian of `sys` at `(t, x)`.
///
/// Column `j` uses the increment `sqrt(eps) * max(|x_j|, 1e-3 max_k |x_k|)`
/// (with `1` in place of the bracket when `x = 0`, and at least [`MIN_INCREMENT`]),
/// rounded so that `x_j + d` is exact. The floor relative to the largest component keeps the rounding
/// error of small components from swamping the column. Costs `dim + 1`
/// evaluations of the right-hand side; `jac` is resized if needed.
pub fn finite_difference_jacobian<S: StiffSystem + ?Sized>(
    sys: &S,
    t: f64,
    x: &[f64],
    jac: &mut DMatrix<f64>,
) {
    let n = x.len();
    if jac.nrows() != n || jac.ncols() != n {
        *jac = DMatrix::zeros(n, n);
    }
    let mut f0 = vec![0.0; n];
    let mut f1 = vec![0.0; n];
    sys.rhs(t, x, &mut f0);
    let largest = x.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    let floor = if largest > 0.0 { 1e-3 * largest } else { 1.0 };
    let sqrt_eps = f64::EPSILON.sqrt();
    let mut xp = x.to_vec();
    for j in 0..n {
        // A state that has decayed into the subnormal range would give an increment that
        // rounds to nothing; keep it in the normal range, where the difference is exact.
        let step = (sqrt_eps * x[j].abs().max(floor)).max(MIN_INCREMENT);
        xp[j] = x[j] + step;
        let d = xp[j] - x[j];
        sys.rhs(t, &xp, &mut f1);
        for (i, (a, b)) in f1.iter().zip(&f0).enumerate() {
            jac[(i, j)] = (a - b) / d;
        }
        xp[j] = x[j];
    }
}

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

/// Settings of [`StiffIntegrator`].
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
    fn validate(&self) -> Result<(), StiffError> {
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
    fn tolerances(&self, n: usize) -> Result<(Vec<f64>, Vec<f64>), StiffError> {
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

/// Work counters of one or more calls to [`StiffIntegrator::integrate`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StepStats {
    /// Accepted steps.
    pub accepted_steps: usize,
    /// Steps rejected by the error test.
    pub rejected_steps: usize,
    /// Steps abandoned because Newton diverged, converged too slowly, met a
    /// non-finite value or a singular matrix.
    pub newton_failures: usize,
    /// Newton iterations over all attempted steps.
    pub newton_iterations: usize,
    /// Right-hand side evaluations made by the integrator itself (those made
    /// inside [`StiffSystem::jacobian`] are not counted).
    pub rhs_evals: usize,
    /// Jacobian evaluations.
    pub jacobian_evals: usize,
    /// LU factorisations (the `3n x 3n` Newton matrix and the `n x n` matrix of
    /// the error estimate count separately).
    pub lu_decompositions: usize,
}

impl AddAssign for StepStats {
    fn add_assign(&mut self, o: Self) {
        self.accepted_steps += o.accepted_steps;
        self.rejected_steps += o.rejected_steps;
        self.newton_failures += o.newton_failures;
        self.newton_iterations += o.newton_iterations;
        self.rhs_evals += o.rhs_evals;
        self.jacobian_evals += o.jacobian_evals;
        self.lu_decompositions += o.lu_decompositions;
    }
}

/// Failures of [`StiffIntegrator::integrate`].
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
    /// The call attempted [`StiffOptions::max_steps`] steps without reaching `t1`.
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

/// Radau IIA integrator with step-size memory across calls.
#[derive(Clone, Debug, Default)]
pub struct StiffIntegrator {
    /// Settings used by every call.
    pub options: StiffOptions,
    /// Step size proposed at the end of the previous successful call; the next
    /// call starts with it (clipped to its interval). `None` after an error or
    /// before the first call.
    pub last_h: Option<f64>,
    last_stats: StepStats,
}

impl StiffIntegrator {
    /// A new integrator with the given settings and no step-size memory.
    pub fn new(options: StiffOptions) -> Self {
        Self {
            options,
            last_h: None,
            last_stats: StepStats::default(),
        }
    }

    /// Forgets the carried step size, e.g. after a discontinuity of the system.
    pub fn reset(&mut self) {
        self.last_h = None;
    }

    /// Work counters of the most recent call, whether it succeeded or not.
    pub fn last_stats(&self) -> StepStats {
        self.last_stats
    }

    /// Advances `x` from `t0` to exactly `t1 >= t0`.
    ///
    /// `observer(t, x)` is called after each accepted step; the last call has
    /// `t == t1`. On error `x` holds the last accepted state (see [`StiffError`]).
    pub fn integrate(
        &mut self,
        sys: &impl StiffSystem,
        t0: f64,
        t1: f64,
        x: &mut [f64],
        observer: &mut dyn FnMut(f64, &[f64]),
    ) -> Result<StepStats, StiffError> {
        self.last_stats = StepStats::default();
        let mut run = Self::prepare(&self.options, sys, t0, t1, x)?;
        let result = run
            .start(self.last_h)
            .and_then(|h| run.advance(h, observer));
        x.copy_from_slice(&run.x);
        let stats = run.stats;
        self.last_stats = stats;
        match &result {
            Ok(Some(h)) => self.last_h = Some(*h),
            Ok(None) => {}
            Err(_) => self.last_h = None,
        }
        result.map(|_| stats)
    }

    /// Validates the arguments and builds the state of one call.
    fn prepare<'a, S: StiffSystem>(
        options: &'a StiffOptions,
        sys: &'a S,
        t0: f64,
        t1: f64,
        x: &[f64],
    ) -> Result<Run<'a, S>, StiffError> {
        options.validate()?;
        let n = sys.dim();
        if x.len() != n {
            return Err(StiffError::InvalidInput(format!(
                "state has {} components, the system has {n}",
                x.len()
            )));
        }
        if !(t0.is_finite() && t1.is_finite() && t1 >= t0) {
            return Err(StiffError::InvalidInput(format!(
                "need finite t0 <= t1, got t0 = {t0}, t1 = {t1}"
            )));
        }
        let (rtol, atol) = options.tolerances(n)?;
        if let Some(component) = first_non_finite(x) {
            return Err(StiffError::NonFiniteState { t: t0, component });
        }
        Ok(Run::new(sys, options, rtol, atol, t0, t1, x))
    }

    /// Fixed-step integration with fully converged Newton iterations.
    #[cfg(test)]
    fn integrate_fixed(
        &self,
        sys: &impl StiffSystem,
        t0: f64,
        t1: f64,
        x: &mut [f64],
        steps: usize,
    ) -> Result<(), StiffError> {
        let options = StiffOptions {
            max_newton_iters: 40,
            ..self.options.clone()
        };
        let mut run = Self::prepare(&options, sys, t0, t1, x)?;
        run.fnewt = 1e-8;
        run.eval_f0()?;
        let h = (t1 - t0) / steps as f64;
        for k in 0..steps {
            let h_step = if k + 1 == steps { t1 - run.t } else { h };
            run.jac_valid = false;
            run.faccon = 1.0;
            assert!(
                run.ensure_jacobian(h_step)?.is_none(),
                "non-finite Jacobian"
            );
            assert!(run.ensure_lu(h_step), "singular Newton matrix");
            run.predict(h_step);
            match run.newton(h_step) {
                Newton::Converged { .. } => {}
                Newton::Failed { .. } => panic!("Newton failed in fixed-step mode"),
            }
            let (n, last) = (run.n, k + 1 == steps);
            let (x_old, z3) = (run.x.clone(), &run.z[2 * n..]);
            for ((xi, xo), zi) in run.x_new.iter_mut().zip(&x_old).zip(z3) {
                *xi = xo + zi;
            }
            run.commit_step(h_step, last);
            if !last {
                run.eval_f0()?;
            }
        }
        x.copy_from_slice(&run.x);
        Ok(())
    }
}

/// Index of the first non-finite entry of `v`.
fn first_non_finite(v: &[f64]) -> Option<usize> {
    v.iter().position(|a| !a.is_finite())
}

/// Root-mean-square norm of `v_i / w_i`.
fn weighted_rms<'a>(v: impl Iterator<Item = &'a f64>, w: &[f64], len: usize) -> f64 {
    let sum: f64 = v
        .zip(w.iter().cycle())
        .map(|(a, b)| {
            let q = a / b;
            q * q
        })
        .sum();
    (sum / len as f64).sqrt()
}

/// Outcome of the Newton iteration of one step.
enum Newton {
    /// Converged after `iters` iterations.
    Converged { iters: usize },
    /// Abandoned; retry with the step multiplied by `factor`. `nonfinite` names
    /// a non-finite right-hand side, if that was the cause.
    Failed {
        factor: f64,
        nonfinite: Option<Cause>,
    },
}

/// Outcome of one attempted step.
enum Attempt {
    /// Accepted; the controller proposes `h_next`.
    Accepted { h_next: f64 },
    /// Rejected by the error test; retry with `h_next`.
    Rejected { h_next: f64 },
    /// Newton failed; see [`Newton::Failed`].
    NewtonFailed {
        factor: f64,
        nonfinite: Option<Cause>,
    },
    /// A Jacobian at a stage time was not finite; retry with half the step.
    JacobianFailed { cause: Cause },
}

/// A non-finite value met during a step attempt.
#[derive(Clone, Copy, Debug)]
enum Cause {
    /// Right-hand side component `component` at time `t_eval`.
    Rhs { t_eval: f64, component: usize },
    /// Jacobian entry `(row, col)` at time `t_eval`.
    Jacobian { t_eval: f64, row: usize, col: usize },
}

impl Cause {
    /// The error reported when the step size underflows because of this cause.
    fn into_error(self, t: f64) -> StiffError {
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

/// Stage increments and size of the last accepted step, for extrapolation.
struct Previous {
    h: f64,
    z: Vec<f64>,
}

/// Memory of the step-size controller within one call.
struct Controller {
    first: bool,
    reject: bool,
    h_acc: f64,
    err_acc: f64,
}

/// State of one call of [`StiffIntegrator::integrate`].
struct Run<'a, S: StiffSystem + ?Sized> {
    sys: &'a S,
    opts: &'a StiffOptions,
    rtol: Vec<f64>,
    atol: Vec<f64>,
    n: usize,
    t: f64,
    t_end: f64,
    x: Vec<f64>,
    f0: Vec<f64>,
    x_new: Vec<f64>,
    z: Vec<f64>,
    stage_f: Vec<f64>,
    scratch: Vec<f64>,
    scal: Vec<f64>,
    jac: [DMatrix<f64>; 3],
    jac_valid: bool,
    jac_fresh: bool,
    newton_lu: Option<LU<f64, Dyn, Dyn>>,
    error_lu: Option<LU<f64, Dyn, Dyn>>,
    lu_h: f64,
    prev: Option<Previous>,
    ctrl: Controller,
    faccon: f64,
    faccon_fresh: bool,
    theta: f64,
    fnewt: f64,
    nonfinite: Option<Cause>,
    stats: StepStats,
}

impl<'a, S: StiffSystem + ?Sized> Run<'a, S> {
    /// Allocates the work space of one call.
    fn new(
        sys: &'a S,
        opts: &'a StiffOptions,
        rtol: Vec<f64>,
        atol: Vec<f64>,
        t0: f64,
        t1: f64,
        x: &[f64],
    ) -> Self {
        let n = x.len();
        let rtol_min = rtol.iter().fold(f64::INFINITY, |m, r| m.min(*r));
        let rtol_ref = rtol_min.max(10.0 * f64::EPSILON);
        let fnewt = (10.0 * f64::EPSILON / rtol_ref).max(rtol_ref.sqrt().min(0.03));
        Self {
            sys,
            opts,
            rtol,
            atol,
            n,
            t: t0,
            t_end: t1,
            x: x.to_vec(),
            f0: vec![0.0; n],
            x_new: vec![0.0; n],
            z: vec![0.0; 3 * n],
            stage_f: vec![0.0; 3 * n],
            scratch: vec![0.0; n],
            scal: vec![0.0; n],
            jac: std::array::from_fn(|_| DMatrix::zeros(n, n)),
            jac_valid: false,
            jac_fresh: false,
            newton_lu: None,
            error_lu: None,
            lu_h: f64::NAN,
            prev: None,
            ctrl: Controller {
                first: true,
                reject: false,
                h_acc: 0.0,
                err_acc: 1e-2,
            },
            faccon: 1.0,
            faccon_fresh: false,
            theta: opts.jacobian_reuse_rate,
            fnewt,
            nonfinite: None,
            stats: StepStats::default(),
        }
    }

    /// Evaluates the right-hand side, counting the call.
    fn eval(&mut self, t: f64, x: &[f64], out: &mut [f64]) {
        self.stats.rhs_evals += 1;
        self.sys.rhs(t, x, out);
    }

    /// Evaluates `f0 = f(t, x)` at the current accepted state.
    fn eval_f0(&mut self) -> Result<(), StiffError> {
        let mut f0 = std::mem::take(&mut self.f0);
        let x = std::mem::take(&mut self.x);
        self.eval(self.t, &x, &mut f0);
        self.x = x;
        self.f0 = f0;
        match first_non_finite(&self.f0) {
            Some(component) => Err(StiffError::NonFiniteRhs {
                t: self.t,
                t_eval: self.t,
                component,
            }),
            None => Ok(()),
        }
    }

    /// Prepares the first step; returns `None` for an empty interval.
    fn start(&mut self, carried: Option<f64>) -> Result<Option<f64>, StiffError> {
        if self.t_end == self.t {
            return Ok(None);
        }
        self.eval_f0()?;
        let span = self.t_end - self.t;
        let h = match carried.or(self.opts.h_init) {
            Some(h) => h,
            None => self.initial_step(span),
        };
        Ok(Some(h.max(self.h_floor()).min(self.opts.h_max).min(span)))
    }

    /// Initial step from the first and second derivative estimates (Hairer,
    /// Norsett and Wanner, Sect. II.4), scaled with the interval length.
    fn initial_step(&mut self, span: f64) -> f64 {
        for i in 0..self.n {
            self.scal[i] = self.atol[i] + self.rtol[i] * self.x[i].abs();
        }
        let d0 = weighted_rms(self.x.iter(), &self.scal, self.n);
        let d1 = weighted_rms(self.f0.iter(), &self.scal, self.n);
        let h0 = if d0 < 1e-5 || d1 < 1e-5 {
            1e-6 * span
        } else {
            (0.01 * d0 / d1).min(span)
        };
        let x1: Vec<f64> = self
            .x
            .iter()
            .zip(&self.f0)
            .map(|(x, f)| x + h0 * f)
            .collect();
        let mut f1 = vec![0.0; self.n];
        self.eval(self.t + h0, &x1, &mut f1);
        if first_non_finite(&f1).is_some() {
            return h0;
        }
        let diff: Vec<f64> = f1.iter().zip(&self.f0).map(|(a, b)| a - b).collect();
        let d2 = weighted_rms(diff.iter(), &self.scal, self.n) / h0;
        let dmax = d1.max(d2);
        let h1 = if dmax <= 1e-15 {
            (1e-6 * span).max(h0 * 1e-3)
        } else {
            (0.01 / dmax).powf(ERROR_EXPONENT)
        };
        (100.0 * h0).min(h1)
    }

    /// Smallest step size the controller may use at the current time.
    fn h_floor(&self) -> f64 {
        self.opts
            .h_min
            .max(10.0 * f64::EPSILON * self.t.abs())
            .max(f64::MIN_POSITIVE)
    }

    /// Clips `h` to the remaining interval and rounds it so that `t + h` is exact.
    fn clip(&self, h: f64) -> (f64, bool) {
        let remaining = self.t_end - self.t;
        if h * STRETCH >= remaining {
            (remaining, true)
        } else {
            ((self.t + h) - self.t, false)
        }
    }

    /// The integration loop; returns the step size to carry to the next call.
    fn advance(
        &mut self,
        h0: Option<f64>,
        observer: &mut dyn FnMut(f64, &[f64]),
    ) -> Result<Option<f64>, StiffError> {
        let Some(mut h) = h0 else {
            return Ok(None);
        };
        let mut attempts = 0;
        loop {
            if attempts >= self.opts.max_steps {
                return Err(StiffError::TooManySteps {
                    t: self.t,
                    max_steps: self.opts.max_steps,
                });
            }
            attempts += 1;
            let (h_step, last) = self.clip(h);
            self.check_floor(h, last)?;
            let outcome = match self.ensure_jacobian(h_step)? {
                Some(cause) => Attempt::JacobianFailed { cause },
                None if self.ensure_lu(h_step) => self.attempt(h_step),
                None => Attempt::NewtonFailed {
                    factor: 0.5,
                    nonfinite: None,
                },
            };
            match outcome {
                Attempt::Accepted { h_next } => {
                    self.commit_step(h_step, last);
                    observer(self.t, &self.x);
                    if last {
                        return Ok(Some(carry_over(h, h_step, h_next)));
                    }
                    self.eval_f0()?;
                    h = self.next_step_after_accept(h_step, h_next);
                }
                Attempt::Rejected { h_next } => {
                    self.stats.rejected_steps += 1;
                    self.after_failure();
                    h = h_next;
                }
                Attempt::NewtonFailed { factor, nonfinite } => {
                    self.stats.newton_failures += 1;
                    h = self.step_after_newton_failure(h, h_step, factor, nonfinite);
                }
                Attempt::JacobianFailed { cause } => {
                    self.stats.newton_failures += 1;
                    self.nonfinite = Some(cause);
                    self.ctrl.reject = true;
                    h = 0.5 * h_step;
                }
            }
        }
    }

    /// Next step size after a failed Newton iteration: with a stale Jacobian the
    /// step is retried with fresh Jacobians, otherwise it shrinks by `factor`.
    fn step_after_newton_failure(
        &mut self,
        h: f64,
        h_step: f64,
        factor: f64,
        nonfinite: Option<Cause>,
    ) -> f64 {
        let shrink = self.jac_fresh;
        if nonfinite.is_some() {
            self.nonfinite = nonfinite;
        }
        self.ctrl.reject = true;
        self.after_failure();
        if shrink {
            h_step * factor
        } else {
            h
        }
    }

    /// Fails if the controller asks for a step below the admissible floor.
    fn check_floor(&self, h: f64, last: bool) -> Result<(), StiffError> {
        let floor = self.h_floor();
        if last || h >= floor {
            return Ok(());
        }
        Err(match self.nonfinite {
            Some(cause) => cause.into_error(self.t),
            None => StiffError::StepSizeUnderflow {
                t: self.t,
                h,
                h_min: floor,
            },
        })
    }

    /// After a failed attempt a stale Jacobian is discarded; stage Jacobians
    /// belong to the failed step size and are always discarded.
    fn after_failure(&mut self) {
        if self.opts.stage_jacobians || !self.jac_fresh {
            self.jac_valid = false;
        }
    }

    /// Chooses the next step after an accepted one and decides on Jacobian reuse.
    fn next_step_after_accept(&mut self, h_step: f64, h_next: f64) -> f64 {
        let keep_jac = self.theta <= self.opts.jacobian_reuse_rate;
        if !keep_jac {
            self.jac_valid = false;
        }
        let ratio = h_next / h_step;
        if keep_jac && (1.0..=self.opts.step_hold_ratio).contains(&ratio) {
            h_step
        } else {
            h_next
        }
    }

    /// Moves the accepted state `x_new` into `x` and records the step.
    fn commit_step(&mut self, h: f64, last: bool) {
        self.stats.accepted_steps += 1;
        self.t = if last { self.t_end } else { self.t + h };
        std::mem::swap(&mut self.x, &mut self.x_new);
        self.jac_fresh = false;
        self.nonfinite = None;
        match &mut self.prev {
            Some(p) => {
                p.h = h;
                p.z.copy_from_slice(&self.z);
            }
            None => {
                self.prev = Some(Previous {
                    h,
                    z: self.z.clone(),
                })
            }
        }
    }

    /// Evaluates the Jacobian(s) for a step of size `h` unless valid ones exist.
    ///
    /// Returns the cause if a stage Jacobian is not finite (the step is then
    /// retried with a smaller size); a non-finite Jacobian at the accepted
    /// state itself is an error.
    fn ensure_jacobian(&mut self, h: f64) -> Result<Option<Cause>, StiffError> {
        if self.jac_valid {
            return Ok(None);
        }
        let times: &[f64] = if self.opts.stage_jacobians {
            &C
        } else {
            &[0.0]
        };
        for (j, c) in times.iter().enumerate() {
            let t_eval = if *c == 0.0 { self.t } else { self.t + c * h };
            self.stats.jacobian_evals += 1;
            self.sys.jacobian(t_eval, &self.x, &mut self.jac[j]);
            if self.jac[j].nrows() != self.n || self.jac[j].ncols() != self.n {
                return Err(StiffError::InvalidInput(
                    "jacobian changed the matrix dimensions".into(),
                ));
            }
            if let Some(k) = self.jac[j].iter().position(|v| !v.is_finite()) {
                let cause = self.jacobian_failure(t_eval, k % self.n, k / self.n);
                if t_eval == self.t {
                    return Err(cause.into_error(self.t));
                }
                return Ok(Some(cause));
            }
        }
        self.jac_valid = true;
        self.jac_fresh = true;
        self.newton_lu = None;
        self.error_lu = None;
        Ok(None)
    }

    /// Names the cause of a non-finite Jacobian entry `(row, col)` at `t_eval`:
    /// the right-hand side itself if it is not finite there.
    fn jacobian_failure(&mut self, t_eval: f64, row: usize, col: usize) -> Cause {
        let mut f = vec![0.0; self.n];
        let x = std::mem::take(&mut self.x);
        self.eval(t_eval, &x, &mut f);
        self.x = x;
        match first_non_finite(&f) {
            Some(component) => Cause::Rhs { t_eval, component },
            None => Cause::Jacobian { t_eval, row, col },
        }
    }

    /// Factorises the Newton and error matrices for step `h` unless factors for
    /// (nearly) the same step and the current Jacobian exist. Returns `false`
    /// if a matrix is singular.
    fn ensure_lu(&mut self, h: f64) -> bool {
        let same_h = (h - self.lu_h).abs() <= LU_REUSE_REL * h;
        if same_h && self.newton_lu.is_some() && self.error_lu.is_some() {
            return true;
        }
        self.stats.lu_decompositions += 2;
        let newton = self.newton_matrix(h).lu();
        let error = self.error_matrix(h).lu();
        let ok = regular(&newton) && regular(&error);
        self.newton_lu = ok.then_some(newton);
        self.error_lu = ok.then_some(error);
        self.lu_h = if ok { h } else { f64::NAN };
        ok
    }

    /// The stage matrix of size `3n` with blocks `delta_ij I - h a_ij J_j`,
    /// where `J_j` is the Jacobian of stage `j` (or the single frozen one).
    fn newton_matrix(&self, h: f64) -> DMatrix<f64> {
        let n = self.n;
        let mut m = DMatrix::identity(3 * n, 3 * n);
        for (bi, row) in A.iter().enumerate() {
            for (bj, a) in row.iter().enumerate() {
                let s = -h * a;
                let jac = &self.jac[if self.opts.stage_jacobians { bj } else { 0 }];
                for c in 0..n {
                    for r in 0..n {
                        m[(bi * n + r, bj * n + c)] += s * jac[(r, c)];
                    }
                }
            }
        }
        m
    }

    /// The matrix `gamma/h I - J` of the error estimate, with the frozen
    /// Jacobian or that of the first stage.
    fn error_matrix(&self, h: f64) -> DMatrix<f64> {
        let mut m = -self.jac[0].clone();
        for i in 0..self.n {
            m[(i, i)] += GAMMA / h;
        }
        m
    }

    /// Attempts one step of size `h` from the current state.
    fn attempt(&mut self, h: f64) -> Attempt {
        self.predict(h);
        let iters = match self.newton(h) {
            Newton::Converged { iters } => iters,
            Newton::Failed { factor, nonfinite } => {
                return Attempt::NewtonFailed { factor, nonfinite }
            }
        };
        let n = self.n;
        for ((xn, x), z) in self.x_new.iter_mut().zip(&self.x).zip(&self.z[2 * n..]) {
            *xn = x + z;
        }
        if first_non_finite(&self.x_new).is_some() {
            return Attempt::NewtonFailed {
                factor: 0.5,
                nonfinite: None,
            };
        }
        let err = self.error_norm(h);
        self.control(h, err, iters)
    }

    /// Step-size control after a converged Newton iteration with error `err`.
    fn control(&mut self, h: f64, err: f64, iters: usize) -> Attempt {
        let o = self.opts;
        let nit = o.max_newton_iters as f64;
        let fac = o
            .safety
            .min(o.safety * (1.0 + 2.0 * nit) / (iters as f64 + 2.0 * nit));
        let (q_min, q_max) = (1.0 / o.max_step_ratio, 1.0 / o.min_step_ratio);
        let mut quot = (err.powf(ERROR_EXPONENT) / fac).clamp(q_min, q_max);
        if err >= 1.0 {
            self.ctrl.reject = true;
            let h_next = if self.ctrl.first { 0.1 * h } else { h / quot };
            return Attempt::Rejected { h_next };
        }
        if !self.ctrl.first {
            let gus = (self.ctrl.h_acc / h) * (err * err / self.ctrl.err_acc).powf(ERROR_EXPONENT)
                / o.safety;
            quot = quot.max(gus.clamp(q_min, q_max));
        }
        self.ctrl.h_acc = h;
        self.ctrl.err_acc = err.max(1e-2);
        let mut h_next = (h / quot).min(o.h_max);
        if self.ctrl.reject {
            h_next = h_next.min(h);
        }
        self.ctrl.first = false;
        self.ctrl.reject = false;
        Attempt::Accepted { h_next }
    }

    /// Starting values of the stage increments for a step of size `h`: the
    /// collocation polynomial of the previous step, extrapolated, or zero.
    fn predict(&mut self, h: f64) {
        let n = self.n;
        let Some(prev) = &self.prev else {
            self.z.fill(0.0);
            return;
        };
        let r = h / prev.h;
        for (i, ci) in C.iter().enumerate() {
            let w = lagrange_weights(1.0 + ci * r);
            for j in 0..n {
                let q = w[0] * prev.z[j] + w[1] * prev.z[n + j] + w[2] * prev.z[2 * n + j];
                self.z[i * n + j] = q - prev.z[2 * n + j];
            }
        }
    }

    /// Simplified Newton iteration for the stage increments of a step of size `h`.
    fn newton(&mut self, h: f64) -> Newton {
        let n = self.n;
        let nit = self.opts.max_newton_iters;
        for i in 0..n {
            self.scal[i] = self.atol[i] + self.rtol[i] * self.x[i].abs();
        }
        self.faccon = if self.faccon_fresh && !self.jac_fresh {
            1.0
        } else {
            self.faccon.max(f64::EPSILON).powf(0.8)
        };
        self.faccon_fresh = self.jac_fresh;
        self.theta = self.opts.jacobian_reuse_rate;
        let (mut dyno_old, mut thq_old) = (1.0, 1.0);
        let mut delta = DVector::zeros(3 * n);
        for newt in 1..=nit {
            if let Some(cause) = self.eval_stages(h) {
                return Newton::Failed {
                    factor: 0.5,
                    nonfinite: Some(cause),
                };
            }
            self.stats.newton_iterations += 1;
            self.residual(h, &mut delta);
            let solved = self
                .newton_lu
                .as_ref()
                .is_some_and(|lu| lu.solve_mut(&mut delta));
            let dyno = weighted_rms(delta.iter(), &self.scal, 3 * n);
            if !solved || !dyno.is_finite() {
                return Newton::Failed {
                    factor: 0.5,
                    nonfinite: None,
                };
            }
            if newt > 1 && newt < nit {
                let thq = dyno / dyno_old;
                self.theta = if newt == 2 {
                    thq
                } else {
                    (thq * thq_old).sqrt()
                };
                thq_old = thq;
                if let Some(factor) = self.slow_convergence(dyno, newt) {
                    return Newton::Failed {
                        factor,
                        nonfinite: None,
                    };
                }
            }
            dyno_old = dyno.max(f64::EPSILON);
            for (z, d) in self.z.iter_mut().zip(delta.iter()) {
                *z += d;
            }
            if self.faccon * dyno <= self.fnewt {
                return Newton::Converged { iters: newt };
            }
        }
        Newton::Failed {
            factor: 0.5,
            nonfinite: None,
        }
    }

    /// Checks the contraction rate; returns a step factor if the iteration
    /// diverges or is predicted not to converge within the remaining iterations.
    fn slow_convergence(&mut self, dyno: f64, newt: usize) -> Option<f64> {
        let theta = self.theta;
        if theta >= 0.99 {
            if newt == 2 && theta < SECOND_ITERATION_GROWTH {
                self.faccon = UNCONVERGED_FACCON;
                return None;
            }
            return Some(0.5);
        }
        self.faccon = theta / (1.0 - theta);
        if newt == 2 {
            return None;
        }
        let left = (self.opts.max_newton_iters - 1 - newt) as i32;
        let dyth = self.faccon * dyno * theta.powi(left) / self.fnewt;
        if dyth < 1.0 {
            return None;
        }
        let qnewt = dyth.clamp(1e-4, 20.0);
        Some(0.8 * qnewt.powf(-1.0 / (4.0 + f64::from(left))))
    }

    /// Evaluates the right-hand side at the three stages; returns the time and
    /// component of the first non-finite value.
    fn eval_stages(&mut self, h: f64) -> Option<Cause> {
        let n = self.n;
        let mut stage_f = std::mem::take(&mut self.stage_f);
        let mut xs = std::mem::take(&mut self.scratch);
        let mut bad = None;
        for (i, ci) in C.iter().enumerate() {
            let ts = self.t + ci * h;
            for ((s, x), z) in xs.iter_mut().zip(&self.x).zip(&self.z[i * n..(i + 1) * n]) {
                *s = x + z;
            }
            let out = &mut stage_f[i * n..(i + 1) * n];
            self.eval(ts, &xs, out);
            if let Some(component) = first_non_finite(out) {
                bad = Some(Cause::Rhs {
                    t_eval: ts,
                    component,
                });
                break;
            }
        }
        self.stage_f = stage_f;
        self.scratch = xs;
        bad
    }

    /// Newton right-hand side `-z + h (A (x) I) F` into `out`.
    fn residual(&self, h: f64, out: &mut DVector<f64>) {
        let n = self.n;
        for (i, row) in A.iter().enumerate() {
            for j in 0..n {
                let f = &self.stage_f;
                let s = row[0] * f[j] + row[1] * f[n + j] + row[2] * f[2 * n + j];
                out[i * n + j] = h * s - self.z[i * n + j];
            }
        }
    }

    /// Embedded error estimate of the step just computed, in the weighted norm.
    fn error_norm(&mut self, h: f64) -> f64 {
        let n = self.n;
        let ze: Vec<f64> = (0..n)
            .map(|j| (E[0] * self.z[j] + E[1] * self.z[n + j] + E[2] * self.z[2 * n + j]) / h)
            .collect();
        for i in 0..n {
            self.scal[i] = self.atol[i] + self.rtol[i] * self.x[i].abs().max(self.x_new[i].abs());
        }
        let mut err = DVector::from_iterator(n, self.f0.iter().zip(&ze).map(|(f, e)| f + e));
        let mut norm = self.filtered_norm(&mut err);
        let refine = self.ctrl.first || self.ctrl.reject;
        if refine && norm.is_finite() && norm >= 1.0 {
            let xe: Vec<f64> = self.x.iter().zip(err.iter()).map(|(x, e)| x + e).collect();
            let mut fe = vec![0.0; n];
            self.eval(self.t, &xe, &mut fe);
            err = DVector::from_iterator(n, fe.iter().zip(&ze).map(|(f, e)| f + e));
            norm = self.filtered_norm(&mut err);
        }
        if norm.is_nan() {
            f64::INFINITY
        } else {
            norm
        }
    }

    /// Applies `(gamma/h I - J)^(-1)` to `v` in place and returns its weighted norm.
    fn filtered_norm(&self, v: &mut DVector<f64>) -> f64 {
        let solved = self.error_lu.as_ref().is_some_and(|lu| lu.solve_mut(v));
        if !solved {
            return f64::INFINITY;
        }
        weighted_rms(v.iter(), &self.scal, self.n)
    }
}

/// Step size to carry to the next call: a clipped last step does not shrink
/// the memory when the controller wanted to grow.
fn carry_over(h_proposed: f64, h_step: f64, h_next: f64) -> f64 {
    if h_step < h_proposed && h_next >= h_step {
        h_next.max(h_proposed)
    } else {
        h_next
    }
}

/// Lagrange weights at `s` for the values at the nodes `c_1, c_2, 1` of a
/// cubic that vanishes at `0`.
fn lagrange_weights(s: f64) -> [f64; 3] {
    let mut w = [0.0; 3];
    for (k, wk) in w.iter_mut().enumerate() {
        let mut v = s / C[k];
        for m in (0..3).filter(|&m| m != k) {
            v *= (s - C[m]) / (C[k] - C[m]);
        }
        *wk = v;
    }
    w
}

/// Whether an LU factorisation has finite, non-zero pivots.
fn regular(lu: &LU<f64, Dyn, Dyn>) -> bool {
    lu.is_invertible() && lu.u().diagonal().iter().all(|d| d.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Complex, Matrix3, Vector3};

    fn options(rtol: f64, atol: f64) -> StiffOptions {
        StiffOptions {
            rtol: rtol.into(),
            atol: atol.into(),
            ..StiffOptions::default()
        }
    }

    fn integrate_ok(
        integ: &mut StiffIntegrator,
        sys: &impl StiffSystem,
        t0: f64,
        t1: f64,
        x: &mut [f64],
    ) -> StepStats {
        integ
            .integrate(sys, t0, t1, x, &mut |_, _| {})
            .expect("integration failed")
    }

    /// x1' = cos(t) x1, x2' = -x2^2 / (1 + t): x1 = exp(sin t), x2 = 1 / (1 + ln(1 + t)).
    struct Smooth;

    impl StiffSystem for Smooth {
        fn dim(&self) -> usize {
            2
        }
        fn rhs(&self, t: f64, x: &[f64], dx: &mut [f64]) {
            dx[0] = t.cos() * x[0];
            dx[1] = -x[1] * x[1] / (1.0 + t);
        }
    }

    fn smooth_exact(t: f64) -> [f64; 2] {
        [t.sin().exp(), 1.0 / (1.0 + (1.0 + t).ln())]
    }

    fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
        a.iter().zip(b).fold(0.0, |m, (x, y)| m.max((x - y).abs()))
    }

    /// x' = -lambda (x - cos t) - sin t, exact x = cos t + (x0 - 1) exp(-lambda t).
    struct CosineRelax {
        lambda: f64,
    }

    impl StiffSystem for CosineRelax {
        fn dim(&self) -> usize {
            1
        }
        fn rhs(&self, t: f64, x: &[f64], dx: &mut [f64]) {
            dx[0] = -self.lambda * (x[0] - t.cos()) - t.sin();
        }
        fn jacobian(&self, _t: f64, _x: &[f64], jac: &mut DMatrix<f64>) {
            jac[(0, 0)] = -self.lambda;
        }
    }

    /// x_k' = lambda_k x_k with lambda_k = -10^k, k = 0..=15 (finite-difference Jacobian).
    struct Diagonal;

    impl StiffSystem for Diagonal {
        fn dim(&self) -> usize {
            16
        }
        fn rhs(&self, _t: f64, x: &[f64], dx: &mut [f64]) {
            for (k, (d, v)) in dx.iter_mut().zip(x).enumerate() {
                *d = -(10f64.powi(k as i32)) * v;
            }
        }
    }

    /// Van der Pol oscillator y1' = y2, y2' = mu (1 - y1^2) y2 - y1.
    struct VanDerPol {
        mu: f64,
    }

    impl StiffSystem for VanDerPol {
        fn dim(&self) -> usize {
            2
        }
        fn rhs(&self, _t: f64, y: &[f64], dy: &mut [f64]) {
            dy[0] = y[1];
            dy[1] = self.mu * (1.0 - y[0] * y[0]) * y[1] - y[0];
        }
        fn jacobian(&self, _t: f64, y: &[f64], jac: &mut DMatrix<f64>) {
            jac[(0, 0)] = 0.0;
            jac[(0, 1)] = 1.0;
            jac[(1, 0)] = -2.0 * self.mu * y[0] * y[1] - 1.0;
            jac[(1, 1)] = self.mu * (1.0 - y[0] * y[0]);
        }
    }

    /// Robertson's chemical kinetics.
    struct Robertson;

    impl StiffSystem for Robertson {
        fn dim(&self) -> usize {
            3
        }
        fn rhs(&self, _t: f64, y: &[f64], dy: &mut [f64]) {
            let r1 = 0.04 * y[0];
            let r2 = 1e4 * y[1] * y[2];
            let r3 = 3e7 * y[1] * y[1];
            dy[0] = -r1 + r2;
            dy[1] = r1 - r2 - r3;
            dy[2] = r3;
        }
        fn jacobian(&self, _t: f64, y: &[f64], jac: &mut DMatrix<f64>) {
            jac.fill(0.0);
            jac[(0, 0)] = -0.04;
            jac[(0, 1)] = 1e4 * y[2];
            jac[(0, 2)] = 1e4 * y[1];
            jac[(1, 0)] = 0.04;
            jac[(1, 1)] = -1e4 * y[2] - 6e7 * y[1];
            jac[(1, 2)] = -1e4 * y[1];
            jac[(2, 1)] = 6e7 * y[1];
        }
    }

    /// Prescribed-time loop with mu = 1/(1 - t):
    /// x1' = -mu^3 (x1 - cos t) - sin t, x2' = -3 mu x2.
    /// Exact: x1 = cos t + exp(-(mu^2 - 1)/2) for x1(0) = 2, x2 = (1 - t)^3 for x2(0) = 1.
    struct PrescribedTime;

    impl StiffSystem for PrescribedTime {
        fn dim(&self) -> usize {
            2
        }
        fn rhs(&self, t: f64, x: &[f64], dx: &mut [f64]) {
            let mu = 1.0 / (1.0 - t);
            dx[0] = -mu * mu * mu * (x[0] - t.cos()) - t.sin();
            dx[1] = -3.0 * mu * x[1];
        }
    }

    fn prescribed_exact(t: f64) -> [f64; 2] {
        let s = 1.0 - t;
        let mu = 1.0 / s;
        [t.cos() + (-(mu * mu - 1.0) / 2.0).exp(), s * s * s]
    }

    /// x' = -exp(mu) (x - sin t) + cos t with mu = 1/(1 - t); exact x -> sin t.
    struct ExponentialGain;

    impl StiffSystem for ExponentialGain {
        fn dim(&self) -> usize {
            1
        }
        fn rhs(&self, t: f64, x: &[f64], dx: &mut [f64]) {
            let gain = (1.0 / (1.0 - t)).exp();
            dx[0] = -gain * (x[0] - t.sin()) + t.cos();
        }
    }

    /// x' = -1e3 exp(10 t) (x - cos t) - sin t, exact x = cos t; the Jacobian
    /// changes by orders of magnitude over the interval, optionally NaN for t > 0.5.
    struct GrowingStiffness {
        nan_jacobian_after_half: bool,
    }

    impl StiffSystem for GrowingStiffness {
        fn dim(&self) -> usize {
            1
        }
        fn rhs(&self, t: f64, x: &[f64], dx: &mut [f64]) {
            dx[0] = -1e3 * (10.0 * t).exp() * (x[0] - t.cos()) - t.sin();
        }
        fn jacobian(&self, t: f64, _x: &[f64], jac: &mut DMatrix<f64>) {
            jac[(0, 0)] = if self.nan_jacobian_after_half && t > 0.5 {
                f64::NAN
            } else {
                -1e3 * (10.0 * t).exp()
            };
        }
    }

    /// Geometric ticks t_k = 1 - 10^(-digits k / count), k = 0..=count.
    fn ticks(digits: f64, count: usize) -> Vec<f64> {
        (0..=count)
            .map(|k| 1.0 - 10f64.powf(-digits * k as f64 / count as f64))
            .collect()
    }

    #[test]
    fn tableau_matches_closed_forms_and_order_conditions() {
        let s6 = 6f64.sqrt();
        let c = [(4.0 - s6) / 10.0, (4.0 + s6) / 10.0, 1.0];
        let a = [
            [
                (88.0 - 7.0 * s6) / 360.0,
                (296.0 - 169.0 * s6) / 1800.0,
                (-2.0 + 3.0 * s6) / 225.0,
            ],
            [
                (296.0 + 169.0 * s6) / 1800.0,
                (88.0 + 7.0 * s6) / 360.0,
                (-2.0 - 3.0 * s6) / 225.0,
            ],
            [(16.0 - s6) / 36.0, (16.0 + s6) / 36.0, 1.0 / 9.0],
        ];
        for i in 0..3 {
            assert!((C[i] - c[i]).abs() < 4e-16);
            for j in 0..3 {
                assert!((A[i][j] - a[i][j]).abs() < 4e-16, "A[{i}][{j}]");
            }
        }
        // Simplifying condition C(3): sum_j a_ij c_j^(k-1) = c_i^k / k.
        for i in 0..3 {
            for k in 1..=3 {
                let lhs: f64 = (0..3).map(|j| A[i][j] * C[j].powi(k - 1)).sum();
                assert!(
                    (lhs - C[i].powi(k) / k as f64).abs() < 1e-15,
                    "C({k}) row {i}"
                );
            }
        }
        // Quadrature B(5) with b = last row of A.
        for k in 1..=5 {
            let lhs: f64 = (0..3).map(|j| A[2][j] * C[j].powi(k - 1)).sum();
            assert!((lhs - 1.0 / k as f64).abs() < 1e-15, "B({k})");
        }
        // Closed form and eigenvalue property of gamma.
        assert!((GAMMA - (3.0 + 9f64.cbrt() - 3f64.cbrt())).abs() < 1e-15);
        let am = Matrix3::from_fn(|i, j| A[i][j]);
        let det = (am - Matrix3::identity() / GAMMA).determinant();
        assert!(
            det.abs() < 1e-15,
            "1/gamma is not an eigenvalue of A: {det}"
        );
        // The error weights annihilate polynomials of degree <= 3.
        let e = [
            -(13.0 + 7.0 * s6) / 3.0,
            (-13.0 + 7.0 * s6) / 3.0,
            -1.0 / 3.0,
        ];
        for i in 0..3 {
            assert!((E[i] - e[i]).abs() < 1e-14);
        }
        let moment = |k: i32| -> f64 { (0..3).map(|i| E[i] * C[i].powi(k)).sum() };
        assert!((1.0 + moment(1)).abs() < 1e-14);
        assert!(moment(2).abs() < 1e-14 && moment(3).abs() < 1e-14);
        assert!(moment(4).abs() > 1e-2, "estimate must see degree 4");
    }

    /// Stability function R(z) = 1 + z b^T (I - z A)^(-1) 1.
    fn stability(z: Complex<f64>) -> Complex<f64> {
        let am = Matrix3::from_fn(|i, j| Complex::new(A[i][j], 0.0));
        let m = Matrix3::identity() - am * z;
        let ones = Vector3::repeat(Complex::new(1.0, 0.0));
        let w = m.lu().solve(&ones).expect("regular");
        let b = Vector3::from_fn(|j, _| Complex::new(A[2][j], 0.0));
        Complex::new(1.0, 0.0) + z * b.dot(&w)
    }

    #[test]
    fn stability_function_is_l_stable_and_of_order_five() {
        for k in 0..60 {
            let y = 10f64.powf(-3.0 + 0.15 * k as f64);
            assert!(
                stability(Complex::new(0.0, y)).norm() <= 1.0 + 1e-13,
                "iy = {y}"
            );
            assert!(stability(Complex::new(-y, 0.0)).norm() < 1.0, "z = -{y}");
        }
        for z in [-1e6, -1e10, -1e14] {
            let r = stability(Complex::new(z, 0.0)).norm();
            assert!(r < 10.0 / z.abs(), "R({z}) = {r}");
        }
        let err = |z: f64| (stability(Complex::new(z, 0.0)).re - z.exp()).abs();
        let order = (err(0.2) / err(0.1)).log2();
        assert!((order - 6.0).abs() < 0.2, "local order {order}");
    }

    #[test]
    fn fixed_steps_converge_with_order_five() {
        let integ = StiffIntegrator::new(options(1e-3, 1e-6));
        let x0 = [1.0, 1.0];
        let exact = smooth_exact(2.0);
        let errors: Vec<f64> = [8, 16, 32]
            .iter()
            .map(|&steps| {
                let mut x = x0;
                integ
                    .integrate_fixed(&Smooth, 0.0, 2.0, &mut x, steps)
                    .unwrap();
                max_abs_diff(&x, &exact)
            })
            .collect();
        for w in errors.windows(2) {
            let order = (w[0] / w[1]).log2();
            assert!(
                (4.6..=5.6).contains(&order),
                "errors {errors:?}, order {order}"
            );
        }
    }

    #[test]
    fn adaptive_error_follows_tolerance() {
        let exact = smooth_exact(5.0);
        let mut errors = Vec::new();
        for tol in [1e-6, 1e-9, 1e-12] {
            let mut integ = StiffIntegrator::new(options(tol, tol));
            let mut x = [1.0, 1.0];
            integrate_ok(&mut integ, &Smooth, 0.0, 5.0, &mut x);
            let err = max_abs_diff(&x, &exact);
            assert!(err < 10.0 * tol, "tol {tol}: error {err}");
            errors.push(err);
        }
        assert!(
            errors[0] > 30.0 * errors[1] && errors[1] > 30.0 * errors[2],
            "{errors:?}"
        );
    }

    /// Integrates `CosineRelax` over `[0, 10]` from `x0`; returns the largest error against
    /// the closed form over the observed points, and the statistics. Checks on the way that
    /// the observer's last point is the end of the interval with the state handed back, and
    /// that the final state matches the closed form at `t = 10` on its own.
    fn cosine_case(lambda: f64, x0: f64) -> (f64, StepStats) {
        let sys = CosineRelax { lambda };
        let exact = |t: f64| t.cos() + (x0 - 1.0) * (-lambda * t).exp();
        let mut integ = StiffIntegrator::new(options(1e-10, 1e-12));
        let mut x = [x0];
        let mut worst = 0.0_f64;
        let mut last = (f64::NAN, f64::NAN);
        let stats = integ
            .integrate(&sys, 0.0, 10.0, &mut x, &mut |t, x| {
                worst = worst.max((x[0] - exact(t)).abs());
                last = (t, x[0]);
            })
            .unwrap();
        assert_eq!(last.0.to_bits(), 10f64.to_bits(), "the last point is t1");
        assert_eq!(last.1.to_bits(), x[0].to_bits(), "the state handed back");
        // By t = 10 the transient exp(-lambda t) is far below roundoff: x(10) = cos 10.
        assert!(
            (x[0] - 10f64.cos()).abs() < 1e-9,
            "x(10) = {}, cos 10 = {}",
            x[0],
            10f64.cos()
        );
        (worst, stats)
    }

    #[test]
    fn linear_stiff_relaxation_to_cosine() {
        for lambda in [1e6, 1e12] {
            for x0 in [1.0, 2.0] {
                let (worst, stats) = cosine_case(lambda, x0);
                println!("lambda {lambda:e}, x0 {x0}: max error {worst:e}, {stats:?}");
                assert!(worst < 1e-9, "lambda {lambda}, x0 {x0}: error {worst}");
                assert!(stats.accepted_steps < 1500, "{stats:?}");
            }
        }
    }

    #[test]
    fn diagonal_spectrum_from_one_to_1e15() {
        let mut integ = StiffIntegrator::new(options(1e-10, 1e-14));
        let mut x = [1.0; 16];
        let mut worst = 0.0_f64;
        let stats = integ
            .integrate(&Diagonal, 0.0, 2.0, &mut x, &mut |t, x| {
                for (k, v) in x.iter().enumerate() {
                    let exact = (-(10f64.powi(k as i32)) * t).exp();
                    worst = worst.max((v - exact).abs());
                }
            })
            .unwrap();
        println!("diagonal: max error {worst:e}, {stats:?}");
        assert!(worst < 1e-9, "max error {worst}");
        assert!(((x[0] - (-2f64).exp()) / x[0]).abs() < 1e-9);
        assert!(((x[1] - (-20f64).exp()) / x[1]).abs() < 1e-4);
        assert!(x[2..].iter().all(|v| v.abs() < 1e-30));
        assert!(stats.accepted_steps < 20_000, "{stats:?}");
    }

    #[test]
    fn van_der_pol_mu_1000_matches_reference() {
        // Reference y(2000) from the Test Set for IVP Solvers (problem VDPOL).
        let sys = VanDerPol { mu: 1000.0 };
        let mut integ = StiffIntegrator::new(options(1e-11, 1e-11));
        let mut y = [2.0, 0.0];
        let stats = integrate_ok(&mut integ, &sys, 0.0, 2000.0, &mut y);
        println!("vdp: y = {y:?}, {stats:?}");
        assert!((y[0] - 1.706_167_732_170_469).abs() < 1e-7, "y1 = {}", y[0]);
        assert!(
            (y[1] + 8.928_097_010_248_125e-4).abs() < 1e-7,
            "y2 = {}",
            y[1]
        );
    }

    #[test]
    fn van_der_pol_long_run_in_ticks_agrees_with_tight_run() {
        let sys = VanDerPol { mu: 1000.0 };
        let mut tight = [2.0, 0.0];
        integrate_ok(
            &mut StiffIntegrator::new(options(1e-13, 1e-13)),
            &sys,
            0.0,
            3000.0,
            &mut tight,
        );
        let mut integ = StiffIntegrator::new(options(1e-9, 1e-9));
        let mut y = [2.0, 0.0];
        let mut total = StepStats::default();
        for k in 0..300 {
            let (a, b) = (10.0 * k as f64, 10.0 * (k + 1) as f64);
            total += integrate_ok(&mut integ, &sys, a, b, &mut y);
        }
        println!("vdp ticks: y = {y:?}, tight = {tight:?}, {total:?}");
        assert!(
            (y[0] - tight[0]).abs() < 1e-5 * tight[0].abs(),
            "{y:?} vs {tight:?}"
        );
        assert!(
            (y[1] - tight[1]).abs() < 1e-5 * tight[1].abs(),
            "{y:?} vs {tight:?}"
        );
        assert!(total.accepted_steps < 20_000, "{total:?}");
    }

    #[test]
    fn robertson_reference_values_and_mass_conservation() {
        for stage_jacobians in [true, false] {
            check_robertson(stage_jacobians);
        }
    }

    fn check_robertson(stage_jacobians: bool) {
        let opts = StiffOptions {
            rtol: 1e-10.into(),
            atol: vec![1e-16, 1e-20, 1e-16].into(),
            stage_jacobians,
            ..StiffOptions::default()
        };
        let mut integ = StiffIntegrator::new(opts);
        let mut y = [1.0, 0.0, 0.0];
        let mut drift = 0.0_f64;
        let mut check = |_: f64, y: &[f64]| drift = drift.max((y.iter().sum::<f64>() - 1.0).abs());
        let s40 = integ
            .integrate(&Robertson, 0.0, 40.0, &mut y, &mut check)
            .unwrap();
        // Hairer and Wanner, Solving ODEs II, Sect. IV.10.
        let reference = [
            0.715_827_068_719_3,
            0.918_553_476_452_9e-5,
            0.284_163_745_746_2,
        ];
        for (v, r) in y.iter().zip(&reference) {
            assert!(((v - r) / r).abs() < 1e-9, "y(40) = {y:?}");
        }
        let s1e4 = integ
            .integrate(&Robertson, 40.0, 1e4, &mut y, &mut check)
            .unwrap();
        println!("robertson (stage jacobians {stage_jacobians}): {s40:?} then {s1e4:?}, drift {drift:e}, y = {y:?}");
        assert!(drift < 1e-13, "mass drift {drift}");
        let mut tight = [1.0, 0.0, 0.0];
        let tight_opts = StiffOptions {
            rtol: 1e-13.into(),
            atol: vec![1e-19, 1e-23, 1e-19].into(),
            ..StiffOptions::default()
        };
        integrate_ok(
            &mut StiffIntegrator::new(tight_opts),
            &Robertson,
            0.0,
            1e4,
            &mut tight,
        );
        for (v, r) in y.iter().zip(&tight) {
            assert!(
                ((v - r) / r).abs() < 1e-8,
                "y(1e4) = {y:?}, tight {tight:?}"
            );
        }
        assert!((y[0] - 0.1).abs() < 0.05, "y1(1e4) = {}", y[0]);
    }

    /// Integrates the prescribed-time loop tick by tick; returns the final
    /// state, all observed points and the accumulated statistics.
    fn prescribed_time_run(stage_jacobians: bool) -> (Vec<f64>, Vec<(f64, f64, f64)>, StepStats) {
        let opts = StiffOptions {
            rtol: 1e-10.into(),
            atol: vec![1e-14, 1e-30].into(),
            stage_jacobians,
            ..StiffOptions::default()
        };
        let mut integ = StiffIntegrator::new(opts);
        let mut x = vec![2.0, 1.0];
        let mut seen = Vec::new();
        let mut total = StepStats::default();
        let grid = ticks(6.0, 600);
        for w in grid.windows(2) {
            let mut obs = |t: f64, x: &[f64]| seen.push((t, x[0], x[1]));
            total += integ
                .integrate(&PrescribedTime, w[0], w[1], &mut x, &mut obs)
                .unwrap();
            assert_eq!(
                seen.last().unwrap().0.to_bits(),
                w[1].to_bits(),
                "must land on t1"
            );
        }
        (x, seen, total)
    }

    #[test]
    fn prescribed_time_loop_in_small_ticks() {
        for stage_jacobians in [true, false] {
            check_prescribed_time(stage_jacobians);
        }
    }

    fn check_prescribed_time(stage_jacobians: bool) {
        let (x, seen, total) = prescribed_time_run(stage_jacobians);
        let t_end = *ticks(6.0, 600).last().unwrap();
        println!("prescribed time (stage jacobians {stage_jacobians}): x = {x:?}, {total:?}");
        let mut worst = [0.0_f64; 2];
        for &(t, a, b) in &seen {
            let e = prescribed_exact(t);
            worst[0] = worst[0].max((a - e[0]).abs());
            worst[1] = worst[1].max(((b - e[1]) / e[1]).abs());
        }
        println!(
            "prescribed time: worst abs error x1 {:e}, rel error x2 {:e}",
            worst[0], worst[1]
        );
        assert!(x.iter().all(|v| v.is_finite()));
        assert!(worst[0] < 1e-9, "x1 error {}", worst[0]);
        assert!(worst[1] < 1e-8, "x2 relative error {}", worst[1]);
        let e = prescribed_exact(t_end);
        assert!(
            (x[1] - e[1]).abs() < 1e-8 * e[1],
            "x2 = {} vs {}",
            x[1],
            e[1]
        );
        assert!(total.accepted_steps < 20_000, "{total:?}");
    }

    #[test]
    fn exponential_gain_up_to_1e21() {
        let mut integ = StiffIntegrator::new(options(1e-10, 1e-14));
        let mut x = [1.0];
        let t_end = 1.0 - 1.0 / 50.0;
        let mut total = StepStats::default();
        let n = 400;
        for k in 0..n {
            let a = t_end * k as f64 / n as f64;
            let b = if k + 1 == n {
                t_end
            } else {
                t_end * (k + 1) as f64 / n as f64
            };
            total += integrate_ok(&mut integ, &ExponentialGain, a, b, &mut x);
        }
        println!("exponential gain: x = {x:?}, {total:?}");
        assert!((x[0] - t_end.sin()).abs() < 1e-10, "x = {}", x[0]);
    }

    #[test]
    fn single_tiny_interval_near_the_prescribed_time() {
        let t0 = 1.0 - 1e-6;
        let t1 = t0 + 1e-8;
        let mut x = prescribed_exact(t0);
        let mut integ = StiffIntegrator::new(StiffOptions {
            rtol: 1e-10.into(),
            atol: vec![1e-14, 1e-30].into(),
            ..StiffOptions::default()
        });
        let mut last_t = f64::NAN;
        let stats = integ
            .integrate(&PrescribedTime, t0, t1, &mut x, &mut |t, _| last_t = t)
            .unwrap();
        assert_eq!(last_t.to_bits(), t1.to_bits());
        let e = prescribed_exact(t1);
        assert!((x[0] - e[0]).abs() < 1e-12, "{x:?} vs {e:?}");
        assert!(((x[1] - e[1]) / e[1]).abs() < 1e-9, "{x:?} vs {e:?}");
        assert!(integ.last_h.is_some_and(|h| h > 0.0 && h.is_finite()));
        let again = integrate_ok(&mut integ, &PrescribedTime, t1, t1 + 1e-8, &mut x);
        assert!(
            again.accepted_steps <= stats.accepted_steps,
            "{again:?} vs {stats:?}"
        );
    }

    #[test]
    fn runs_are_bit_identical() {
        let (xa, seen_a, stats_a) = prescribed_time_run(true);
        let (xb, seen_b, stats_b) = prescribed_time_run(true);
        assert_eq!(stats_a, stats_b);
        assert_eq!(seen_a.len(), seen_b.len());
        let bits = |v: &[(f64, f64, f64)]| -> Vec<[u64; 3]> {
            v.iter()
                .map(|p| [p.0.to_bits(), p.1.to_bits(), p.2.to_bits()])
                .collect()
        };
        assert_eq!(bits(&seen_a), bits(&seen_b));
        assert_eq!(xa[0].to_bits(), xb[0].to_bits());
        assert_eq!(xa[1].to_bits(), xb[1].to_bits());
    }

    /// x' = -sqrt(0.5 - t) x: the right-hand side is NaN for t > 0.5.
    struct NanAfterHalf;

    impl StiffSystem for NanAfterHalf {
        fn dim(&self) -> usize {
            1
        }
        fn rhs(&self, t: f64, x: &[f64], dx: &mut [f64]) {
            dx[0] = -(0.5 - t).sqrt() * x[0];
        }
    }

    #[test]
    fn nan_rhs_is_reported_and_last_state_kept() {
        let mut integ = StiffIntegrator::new(options(1e-8, 1e-12));
        let mut x = [1.0];
        let mut last = (f64::NAN, f64::NAN);
        let err = integ
            .integrate(&NanAfterHalf, 0.0, 1.0, &mut x, &mut |t, x| {
                last = (t, x[0])
            })
            .unwrap_err();
        println!("nan: {err} / {:?}", integ.last_stats());
        let StiffError::NonFiniteRhs {
            t,
            t_eval,
            component,
        } = err
        else {
            panic!("unexpected error {err:?}");
        };
        assert_eq!(component, 0);
        assert!(
            t <= 0.5 && t > 0.49 && t_eval > 0.5,
            "t = {t}, t_eval = {t_eval}"
        );
        assert!(x[0].is_finite());
        assert_eq!(
            (t.to_bits(), x[0].to_bits()),
            (last.0.to_bits(), last.1.to_bits())
        );
        let exact = (-(2.0 / 3.0) * (0.5f64.powf(1.5) - (0.5 - t).powf(1.5))).exp();
        assert!((x[0] - exact).abs() < 1e-6, "x = {}, exact {exact}", x[0]);
        assert_eq!(integ.last_h, None);
    }

    #[test]
    fn non_finite_inputs_are_reported() {
        let mut integ = StiffIntegrator::default();
        let mut x = [1.0, f64::NAN];
        let err = integ
            .integrate(&Smooth, 0.0, 1.0, &mut x, &mut |_, _| {})
            .unwrap_err();
        assert_eq!(
            err,
            StiffError::NonFiniteState {
                t: 0.0,
                component: 1
            }
        );
        let mut x = [1.0];
        let err = integ
            .integrate(&NanAfterHalf, 0.75, 1.0, &mut x, &mut |_, _| {})
            .unwrap_err();
        assert_eq!(
            err,
            StiffError::NonFiniteRhs {
                t: 0.75,
                t_eval: 0.75,
                component: 0
            }
        );
        assert_eq!(x[0], 1.0);
        let mut x = [1.0];
        let err = integ
            .integrate(&Smooth, 0.0, 1.0, &mut x, &mut |_, _| {})
            .unwrap_err();
        assert!(matches!(err, StiffError::InvalidInput(_)));
        let mut x = [1.0, 1.0];
        let err = integ
            .integrate(&Smooth, 1.0, 0.0, &mut x, &mut |_, _| {})
            .unwrap_err();
        assert!(matches!(err, StiffError::InvalidInput(_)));
        integ.options.atol = vec![1e-9; 3].into();
        let err = integ
            .integrate(&Smooth, 0.0, 1.0, &mut x, &mut |_, _| {})
            .unwrap_err();
        assert!(matches!(err, StiffError::InvalidInput(_)));
        assert_eq!(x, [1.0, 1.0]);
    }

    #[test]
    fn reused_jacobians_keep_accuracy_under_growing_stiffness() {
        for stage_jacobians in [true, false] {
            let sys = GrowingStiffness {
                nan_jacobian_after_half: false,
            };
            let mut integ = StiffIntegrator::new(StiffOptions {
                stage_jacobians,
                ..options(1e-8, 1e-12)
            });
            let mut x = [1.0];
            let mut worst = 0.0_f64;
            let stats = integ
                .integrate(&sys, 0.0, 1.0, &mut x, &mut |t, x| {
                    worst = worst.max((x[0] - t.cos()).abs())
                })
                .unwrap();
            println!("growing stiffness (stage jacobians {stage_jacobians}): {worst:e}, {stats:?}");
            assert!(worst < 1e-8, "max error {worst}");
        }
    }

    #[test]
    fn nan_jacobian_is_reported() {
        let mut integ = StiffIntegrator::new(options(1e-8, 1e-12));
        let mut x = [1.0];
        let sys = GrowingStiffness {
            nan_jacobian_after_half: true,
        };
        let err = integ
            .integrate(&sys, 0.0, 1.0, &mut x, &mut |_, _| {})
            .unwrap_err();
        let StiffError::NonFiniteJacobian {
            t,
            t_eval,
            row,
            col,
        } = err
        else {
            panic!("unexpected error {err:?}");
        };
        assert!(t > 0.4 && t_eval > 0.5 && (row, col) == (0, 0), "{err:?}");
        assert!((x[0] - t.cos()).abs() < 1e-7, "x = {} at t = {t}", x[0]);
    }

    #[test]
    fn step_limits_are_reported_with_last_state() {
        let sys = VanDerPol { mu: 1000.0 };
        let mut integ = StiffIntegrator::new(StiffOptions {
            max_steps: 5,
            ..options(1e-8, 1e-8)
        });
        let mut y = [2.0, 0.0];
        let mut last = (0.0, [2.0, 0.0]);
        let err = integ
            .integrate(&sys, 0.0, 2000.0, &mut y, &mut |t, y| {
                last = (t, [y[0], y[1]])
            })
            .unwrap_err();
        assert_eq!(
            err,
            StiffError::TooManySteps {
                t: last.0,
                max_steps: 5
            }
        );
        assert_eq!(y, last.1);

        let mut integ = StiffIntegrator::new(StiffOptions {
            h_min: 0.5,
            ..options(1e-10, 1e-12)
        });
        let mut x = [2.0];
        let err = integ
            .integrate(
                &CosineRelax { lambda: 1e6 },
                0.0,
                10.0,
                &mut x,
                &mut |_, _| {},
            )
            .unwrap_err();
        let StiffError::StepSizeUnderflow { t, h, h_min } = err else {
            panic!("unexpected error {err:?}");
        };
        assert!(
            h < h_min && h_min == 0.5 && t == 0.0 && x[0] == 2.0,
            "{err:?}"
        );
    }

    #[test]
    fn empty_interval_keeps_state_and_step_memory() {
        let mut integ = StiffIntegrator::default();
        let mut x = [1.0, 1.0];
        integrate_ok(&mut integ, &Smooth, 0.0, 0.5, &mut x);
        let h = integ.last_h;
        let copy = x;
        let stats = integrate_ok(&mut integ, &Smooth, 0.5, 0.5, &mut x);
        assert_eq!((stats, x, integ.last_h), (StepStats::default(), copy, h));
    }

    #[test]
    fn finite_difference_jacobian_matches_analytic() {
        let sys = VanDerPol { mu: 10.0 };
        let y = [1.3, -0.7];
        let mut fd = DMatrix::zeros(2, 2);
        finite_difference_jacobian(&sys, 0.0, &y, &mut fd);
        let mut exact = DMatrix::zeros(2, 2);
        sys.jacobian(0.0, &y, &mut exact);
        for (a, b) in fd.iter().zip(exact.iter()) {
            assert!((a - b).abs() <= 1e-6 * b.abs().max(1.0), "{fd} vs {exact}");
        }
    }
}
