//! The integrator's entry point ([`StiffIntegrator::integrate`]), its work counters, and the
//! state of one call (`Run`), whose steps the sibling modules implement: step control in
//! `control`, the Radau IIA step in `radau`, the Newton iteration and its matrices in `newton`.

use super::control::Controller;
use super::error::Cause;
#[cfg(test)]
use super::newton::Newton;
use super::radau::Previous;
use super::{StiffError, StiffOptions, StiffSystem};
use nalgebra::{DMatrix, Dyn, LU};
use std::ops::AddAssign;

/// Work counters of one or more calls to [`StiffIntegrator::integrate`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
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

    /// Sets what the integrator carries from call to call (the step-size memory and the
    /// counters of the last call), as [`Self::last_h`] and [`Self::last_stats`] gave them: a
    /// restored checkpoint continues exactly as the integrator it was taken from.
    pub fn restore_memory(&mut self, last_h: Option<f64>, last_stats: StepStats) {
        self.last_h = last_h;
        self.last_stats = last_stats;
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
    pub(super) fn integrate_fixed(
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
pub(super) fn first_non_finite(v: &[f64]) -> Option<usize> {
    v.iter().position(|a| !a.is_finite())
}

/// Root-mean-square norm of `v_i / w_i`.
pub(super) fn weighted_rms<'a>(v: impl Iterator<Item = &'a f64>, w: &[f64], len: usize) -> f64 {
    let sum: f64 = v
        .zip(w.iter().cycle())
        .map(|(a, b)| {
            let q = a / b;
            q * q
        })
        .sum();
    (sum / len as f64).sqrt()
}

/// State of one call of [`StiffIntegrator::integrate`].
pub(super) struct Run<'a, S: StiffSystem + ?Sized> {
    pub(super) sys: &'a S,
    pub(super) opts: &'a StiffOptions,
    pub(super) rtol: Vec<f64>,
    pub(super) atol: Vec<f64>,
    pub(super) n: usize,
    pub(super) t: f64,
    pub(super) t_end: f64,
    pub(super) x: Vec<f64>,
    pub(super) f0: Vec<f64>,
    pub(super) x_new: Vec<f64>,
    pub(super) z: Vec<f64>,
    pub(super) stage_f: Vec<f64>,
    pub(super) scratch: Vec<f64>,
    pub(super) scal: Vec<f64>,
    pub(super) jac: [DMatrix<f64>; 3],
    pub(super) jac_valid: bool,
    pub(super) jac_fresh: bool,
    pub(super) newton_lu: Option<LU<f64, Dyn, Dyn>>,
    pub(super) error_lu: Option<LU<f64, Dyn, Dyn>>,
    pub(super) lu_h: f64,
    pub(super) prev: Option<Previous>,
    pub(super) ctrl: Controller,
    pub(super) faccon: f64,
    pub(super) faccon_fresh: bool,
    pub(super) theta: f64,
    pub(super) fnewt: f64,
    pub(super) nonfinite: Option<Cause>,
    pub(super) stats: StepStats,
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
    pub(super) fn eval(&mut self, t: f64, x: &[f64], out: &mut [f64]) {
        self.stats.rhs_evals += 1;
        self.sys.rhs(t, x, out);
    }

    /// Evaluates `f0 = f(t, x)` at the current accepted state.
    pub(super) fn eval_f0(&mut self) -> Result<(), StiffError> {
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
}
