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
//!
//! # Layout
//!
//! [`StiffIntegrator`] and the state of one call live in `integrator`; the call's steps are
//! cut along the method: `options` (tolerances and settings, their checks), `control` (the
//! integration loop, step-size control and the bookkeeping of accepted steps), `radau` (the
//! tableau, one step attempt, the stage evaluations and the error estimate), `newton` (the
//! simplified Newton iteration, Jacobians and LU factors) and `error` (what a call reports).

mod control;
mod error;
mod integrator;
mod newton;
mod options;
mod radau;

pub use error::StiffError;
pub use integrator::{StepStats, StiffIntegrator};
pub use newton::finite_difference_jacobian;
pub use options::{StiffOptions, Tolerance};

use nalgebra::DMatrix;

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

#[cfg(test)]
mod tests;
