//! The three-stage Radau IIA method: its tableau, one step attempt (starting values from the
//! previous step, the stage evaluations, the Newton residual) and the embedded error estimate.

use super::control::Attempt;
use super::error::Cause;
use super::integrator::{first_non_finite, weighted_rms, Run};
use super::newton::Newton;
use super::StiffSystem;
use nalgebra::DVector;

/// Collocation nodes of the three-stage Radau IIA method, `(4 -+ sqrt6)/10` and `1`
/// (nearest doubles, checked against the closed forms in the tests).
pub(super) const C: [f64; 3] = [0.1550510257216822, 0.6449489742783178, 1.0];

/// Collocation matrix of the three-stage Radau IIA method (see the module doc).
pub(super) const A: [[f64; 3]; 3] = [
    [
        0.1968154772236604,
        -0.06553542585019839,
        0.02377097434822015,
    ],
    [0.3944243147390873, 0.2920734116652285, -0.04154875212599793],
    [0.37640306270046725, 0.5124858261884216, 1.0 / 9.0],
];

/// Real eigenvalue of the inverse collocation matrix, `3 + 3^(2/3) - 3^(1/3)`.
pub(super) const GAMMA: f64 = 3.637834252744496;

/// Weights of the stage increments in the embedded error estimate,
/// `(-(13 + 7 sqrt6)/3, (-13 + 7 sqrt6)/3, -1/3)`.
pub(super) const E: [f64; 3] = [-10.048809399827416, 1.382142733160749, -1.0 / 3.0];

/// Exponent of the step-size controller: the estimate behaves like `h^4`.
pub(super) const ERROR_EXPONENT: f64 = 0.25;

/// Stage increments and size of the last accepted step, for extrapolation.
pub(super) struct Previous {
    pub(super) h: f64,
    pub(super) z: Vec<f64>,
}

impl<'a, S: StiffSystem + ?Sized> Run<'a, S> {
    /// Attempts one step of size `h` from the current state.
    pub(super) fn attempt(&mut self, h: f64) -> Attempt {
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

    /// Starting values of the stage increments for a step of size `h`: the
    /// collocation polynomial of the previous step, extrapolated, or zero.
    pub(super) fn predict(&mut self, h: f64) {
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

    /// Evaluates the right-hand side at the three stages; returns the time and
    /// component of the first non-finite value.
    pub(super) fn eval_stages(&mut self, h: f64) -> Option<Cause> {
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
    pub(super) fn residual(&self, h: f64, out: &mut DVector<f64>) {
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
