//! The simplified Newton iteration on the stage equations: Jacobians (evaluated, reused or
//! approximated by forward differences), the LU factors of the Newton and error matrices, and
//! the contraction-rate tests that abandon an iteration.

use super::error::Cause;
use super::integrator::{first_non_finite, weighted_rms, Run};
use super::radau::{A, C, GAMMA};
use super::{StiffError, StiffSystem};
use nalgebra::{DMatrix, DVector, Dyn, LU};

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

/// Outcome of the Newton iteration of one step.
pub(super) enum Newton {
    /// Converged after `iters` iterations.
    Converged { iters: usize },
    /// Abandoned; retry with the step multiplied by `factor`. `nonfinite` names
    /// a non-finite right-hand side, if that was the cause.
    Failed {
        factor: f64,
        nonfinite: Option<Cause>,
    },
}

impl<'a, S: StiffSystem + ?Sized> Run<'a, S> {
    /// Evaluates the Jacobian(s) for a step of size `h` unless valid ones exist.
    ///
    /// Returns the cause if a stage Jacobian is not finite (the step is then
    /// retried with a smaller size); a non-finite Jacobian at the accepted
    /// state itself is an error.
    pub(super) fn ensure_jacobian(&mut self, h: f64) -> Result<Option<Cause>, StiffError> {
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
    pub(super) fn ensure_lu(&mut self, h: f64) -> bool {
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

    /// Simplified Newton iteration for the stage increments of a step of size `h`.
    pub(super) fn newton(&mut self, h: f64) -> Newton {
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
}

/// Whether an LU factorisation has finite, non-zero pivots.
fn regular(lu: &LU<f64, Dyn, Dyn>) -> bool {
    lu.is_invertible() && lu.u().diagonal().iter().all(|d| d.is_finite())
}
