//! Step-size control: the first step of a call, the integration loop with its reaction to
//! accepted, rejected and failed attempts, the bookkeeping of an accepted step, and the
//! controller that proposes the next step from the error estimate.

use super::error::Cause;
use super::integrator::{first_non_finite, weighted_rms, Run};
use super::radau::{Previous, ERROR_EXPONENT};
use super::{StiffError, StiffSystem};

/// A last step may be stretched by this factor to avoid a tiny leftover step.
const STRETCH: f64 = 1.05;

/// Outcome of one attempted step.
pub(super) enum Attempt {
    /// Accepted; the controller proposes `h_next`.
    Accepted { h_next: f64 },
    /// Rejected by the error test; retry with `h_next`.
    Rejected { h_next: f64 },
    /// Newton failed; see [`Newton::Failed`](super::newton::Newton::Failed).
    NewtonFailed {
        factor: f64,
        nonfinite: Option<Cause>,
    },
    /// A Jacobian at a stage time was not finite; retry with half the step.
    JacobianFailed { cause: Cause },
}

/// Memory of the step-size controller within one call.
pub(super) struct Controller {
    pub(super) first: bool,
    pub(super) reject: bool,
    pub(super) h_acc: f64,
    pub(super) err_acc: f64,
}

impl<'a, S: StiffSystem + ?Sized> Run<'a, S> {
    /// Prepares the first step; returns `None` for an empty interval.
    pub(super) fn start(&mut self, carried: Option<f64>) -> Result<Option<f64>, StiffError> {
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
    pub(super) fn advance(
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
    pub(super) fn commit_step(&mut self, h: f64, last: bool) {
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

    /// Step-size control after a converged Newton iteration with error `err`.
    pub(super) fn control(&mut self, h: f64, err: f64, iters: usize) -> Attempt {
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
