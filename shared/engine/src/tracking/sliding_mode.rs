//! Section V: the robust sliding-mode controller of chain integrators and of the 2-link
//! Euler-Lagrange arm, in the coordinates `(e1, x_2 .. x_{m-1}, s~)`, with the switch to the
//! quasi-steady state of `s~` once the loop is faster than `f64` resolves (see the parent
//! module's documentation).

use super::{Design, LoopEval, LoopGains, TrackingError, TrackingLoop};
use crate::gains::{GainFn, Horizon};
use crate::plant::{arm_matrices, Plant};

/// Section V constants resolved for integration.
#[derive(Debug, Clone)]
pub(super) struct Robust {
    k: Vec<f64>,
    /// `(v + psi^2 + 1) sign(k1)`.
    gain: f64,
    qss_ratio: f64,
    alpha_x: GainFn,
    alpha_s: GainFn,
}

impl Robust {
    /// The constants of a `robust-sliding` controller with gains `k`, `v`, `psi` and
    /// `qss_ratio`, and the gain functions `alpha_x`, `alpha_s` of `[gains]`.
    pub(super) fn new(
        k: &[f64],
        v: f64,
        psi: f64,
        qss_ratio: f64,
        gains: &LoopGains,
    ) -> Result<Self, TrackingError> {
        let need = |g: Option<GainFn>, gain| {
            g.ok_or(TrackingError::MissingGain {
                design: "robust-sliding",
                gain,
            })
        };
        Ok(Robust {
            k: k.to_vec(),
            gain: (v + psi * psi + 1.0) * k[0].signum(),
            qss_ratio,
            alpha_x: need(gains.alpha_x, "alpha_x")?,
            alpha_s: need(gains.alpha_s, "alpha_s")?,
        })
    }

    /// The integration state `(e1, x_2 .. x_{m-1}, s~)` of the plant's initial blocks `x0`
    /// (`m` of them) for the reference `r0`, with `alpha_x` at the horizon's start.
    pub(super) fn initial_state(&self, x0: &[Vec<f64>], r0: &[f64], horizon: Horizon) -> Vec<f64> {
        let (n, order) = (r0.len(), x0.len());
        let mu = horizon.mu(horizon.t0);
        let ax = self.alpha_x.value(mu);
        let mut st = Vec::with_capacity(order * n);
        st.extend(x0[0].iter().zip(r0).map(|(x, r)| x - r));
        for block in &x0[1..order - 1] {
            st.extend_from_slice(block);
        }
        // s~ = k1^{-1} (sum_{j<m} k_j ax^{-(j-1)} x_j + ax^{-(m-1)} x_m) - r.
        for i in 0..n {
            let mut acc = 0.0;
            for (j, kj) in self.k.iter().enumerate() {
                acc += kj * ax.powi(-(j as i32)) * x0[j][i];
            }
            acc += ax.powi(-((order - 1) as i32)) * x0[order - 1][i];
            st.push(acc / self.k[0] - r0[i]);
        }
        st
    }
}

impl TrackingLoop {
    /// Switch Section V to the quasi-steady state once its rate passes `qss_ratio * mu^2`.
    pub(super) fn update_mode(&mut self, t: f64) {
        let Design::Robust(p) = &self.design else {
            return;
        };
        if self.quasi_steady {
            return;
        }
        let mu = self.gain_mu(t);
        let binv = p.k[0] * p.alpha_x.value(mu).powi(self.order as i32 - 1);
        let min_gain = match &self.plant {
            // lambda_max(M) <= trace(M) <= theta1 + theta2 + 2 |theta3| + theta4 for every x1.
            Plant::EulerLagrange2Link { theta, .. } => {
                1.0 / (theta[0] + theta[1] + 2.0 * theta[2].abs() + theta[3])
            }
            _ => 1.0,
        };
        let ln_rate = min_gain.ln() + p.gain.abs().ln() + p.alpha_s.ln_value(mu) - binv.ln();
        if ln_rate - 2.0 * mu.ln() > p.qss_ratio.ln() || !p.alpha_s.value(mu).is_finite() {
            self.quasi_steady = true;
        }
    }

    /// Plant state blocks `x_1..x_m` from `(e1, x_2..x_{m-1}, s~)`.
    fn robust_states(
        &self,
        p: &Robust,
        ax: f64,
        z: &[f64],
        s_tilde: &[f64],
        r: &[f64],
        x: &mut [f64],
    ) {
        let (n, m) = (self.n, self.order);
        for i in 0..n {
            x[i] = r[i] + z[i];
        }
        x[n..(m - 1) * n].copy_from_slice(&z[n..(m - 1) * n]);
        let scale = ax.powi(m as i32 - 1);
        for i in 0..n {
            let mut acc = p.k[0] * (s_tilde[i] - z[i]);
            for j in 2..m {
                acc -= p.k[j - 1] * ax.powi(1 - j as i32) * x[(j - 1) * n + i];
            }
            x[(m - 1) * n + i] = scale * acc;
        }
    }

    /// `pi(x)` of eq. (dot_omega-2).
    fn robust_pi(&self, p: &Robust, ax: f64, dx: f64, x: &[f64], pi: &mut [f64]) {
        let (n, m) = (self.n, self.order);
        let scale = ax.powi(m as i32 - 1);
        for i in 0..n {
            let mut acc = p.k[0] * x[n + i];
            for j in 2..m {
                let xj = x[(j - 1) * n + i];
                let xj1 = x[j * n + i];
                acc += p.k[j - 1] * ax.powi(1 - j as i32) * (xj1 - (j - 1) as f64 * dx * xj);
            }
            pi[i] = scale * acc - (m - 1) as f64 * dx * x[(m - 1) * n + i];
        }
    }

    /// `x_m'` for input `u`.
    fn accel(&self, t: f64, x: &[f64], u: &[f64], out: &mut [f64]) {
        let (n, m) = (self.n, self.order);
        match &self.plant {
            Plant::EulerLagrange2Link {
                theta,
                g,
                disturbance,
                ..
            } => {
                let a = arm_matrices(theta, *g, &x[0..2], &x[2..4]);
                let d = |i| disturbance.as_ref().map_or(0.0, |d| d.at(t, i));
                let w = [
                    u[0] + d(0) - a.c_x2[0] - a.g[0],
                    u[1] + d(1) - a.c_x2[1] - a.g[1],
                ];
                out.copy_from_slice(&a.solve(w));
            }
            Plant::Chain { disturbance, .. } => {
                for i in 0..n {
                    out[i] = u[i] + disturbance.as_ref().map_or(0.0, |d| d.at(t, i));
                }
            }
            _ => {
                let _ = m;
                out.copy_from_slice(u)
            }
        }
    }

    /// The input that produces `x_m' = w` (the plant's own inverse input map).
    fn input_for_accel(&self, t: f64, x: &[f64], w: &[f64], out: &mut [f64]) {
        match &self.plant {
            Plant::EulerLagrange2Link {
                theta,
                g,
                disturbance,
                ..
            } => {
                let a = arm_matrices(theta, *g, &x[0..2], &x[2..4]);
                let d = |i| disturbance.as_ref().map_or(0.0, |d| d.at(t, i));
                let mw = a.apply([w[0], w[1]]);
                out[0] = mw[0] + a.c_x2[0] + a.g[0] - d(0);
                out[1] = mw[1] + a.c_x2[1] + a.g[1] - d(1);
            }
            Plant::Chain { disturbance, .. } => {
                for i in 0..w.len() {
                    out[i] = w[i] - disturbance.as_ref().map_or(0.0, |d| d.at(t, i));
                }
            }
            _ => out.copy_from_slice(w),
        }
    }

    pub(super) fn evaluate_robust(
        &self,
        p: &Robust,
        t: f64,
        z: &[f64],
        r: &[f64],
        rdot: &[f64],
    ) -> LoopEval {
        let (n, m) = (self.n, self.order);
        let mu = self.gain_mu(t);
        let ax = p.alpha_x.value(mu);
        // Frozen gains do not change: no time-derivative terms.
        let (dx, ds) = if self.frozen_mu.is_some() {
            (0.0, 0.0)
        } else {
            (p.alpha_x.delta(mu), p.alpha_s.delta(mu))
        };
        let binv = p.k[0] * ax.powi(m as i32 - 1);
        let a_s = p.alpha_s.value(mu);
        let mut x = vec![0.0; m * n];
        let mut pi = vec![0.0; n];
        let mut u = vec![0.0; n];
        let mut s_tilde = z[(m - 1) * n..].to_vec();
        if self.quasi_steady {
            // Equivalent control: x_m' + pi = r'/B, then s~ from eq. (u^i); two passes settle the
            // dependence of x_m on s~, which is exponentially weak.
            s_tilde.iter_mut().for_each(|s| *s = 0.0);
            let mut w = vec![0.0; n];
            for _ in 0..2 {
                self.robust_states(p, ax, z, &s_tilde, r, &mut x);
                self.robust_pi(p, ax, dx, &x, &mut pi);
                for i in 0..n {
                    w[i] = rdot[i] * binv - pi[i];
                }
                self.input_for_accel(t, &x, &w, &mut u);
                let denom = p.gain * a_s + binv * ds;
                for i in 0..n {
                    s_tilde[i] = if denom.is_finite() {
                        -(u[i] + pi[i]) / denom
                    } else {
                        0.0
                    };
                }
            }
            self.robust_states(p, ax, z, &s_tilde, r, &mut x);
        } else {
            self.robust_states(p, ax, z, &s_tilde, r, &mut x);
            self.robust_pi(p, ax, dx, &x, &mut pi);
            for i in 0..n {
                u[i] = -p.gain * a_s * s_tilde[i] - pi[i] - binv * ds * s_tilde[i];
            }
        }
        let mut deriv = vec![0.0; m * n];
        // e1' = x2 - r'.
        for i in 0..n {
            deriv[i] = x[n + i] - rdot[i];
        }
        // x_j' = x_{j+1} for j = 2..m-1.
        for j in 2..m {
            for i in 0..n {
                deriv[(j - 1) * n + i] = x[j * n + i];
            }
        }
        if !self.quasi_steady {
            let mut acc = vec![0.0; n];
            self.accel(t, &x, &u, &mut acc);
            for i in 0..n {
                deriv[(m - 1) * n + i] = (acc[i] + pi[i]) / binv - rdot[i];
            }
        }
        LoopEval {
            x,
            u,
            s_tilde,
            deriv,
        }
    }
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)] // the hand formulas index several arrays at once
mod tests {
    use super::*;
    use crate::controller::Controller;
    use crate::stiff::StiffOptions;

    fn arm_loop(t0_mu: f64) -> TrackingLoop {
        let plant = Plant::EulerLagrange2Link {
            theta: [7.0, 0.96, 1.2, 5.96, 2.0, 1.2],
            g: 9.8,
            x0: vec![vec![1.0, 1.0]; 2],
            disturbance: None,
        };
        let controller = Controller::RobustSliding {
            k: vec![2.0],
            v: 6.0,
            psi: 1.0,
            qss_ratio: 1e20,
        };
        let gains = LoopGains {
            alpha_x: Some(GainFn::Linear { k: 1.0 }),
            alpha_s: Some(GainFn::Exp { c: 1.0, k: 1.0 }),
            alpha_xi: None,
        };
        let horizon = Horizon {
            big_t: 1.0 / t0_mu,
            t0: 0.0,
        };
        TrackingLoop::new(
            &plant,
            &controller,
            &gains,
            horizon,
            &[1.0, 1.0],
            StiffOptions::default(),
        )
        .unwrap()
    }

    /// Eq. (u^i) for m = 2, alpha_x = mu, alpha_s = exp(mu), written out by hand:
    /// `u = -(v + psi^2 + 1) e^mu s~ - (k1 - 1) mu x2 - k1 mu * mu^2 s~`, `x2 = k1 mu (s~ - e1)`.
    #[test]
    fn robust_control_matches_the_hand_formula() {
        for mu in [1.0, 2.5] {
            let lp = arm_loop(mu);
            let z = [0.5, -0.25, 0.1, 0.2];
            let (r, rdot) = ([1.0, 1.0], [0.0, 0.0]);
            let ev = lp.evaluate(0.0, &z, &r, &rdot);
            let (k1, gain) = (2.0, 8.0);
            for i in 0..2 {
                let (e1, s) = (z[i], z[2 + i]);
                let x2 = k1 * mu * (s - e1);
                let u = -gain * mu.exp() * s - (k1 - 1.0) * mu * x2 - k1 * mu * mu * mu * s;
                assert!((ev.x[2 + i] - x2).abs() < 1e-12, "x2[{i}]");
                assert!(
                    (ev.u[i] - u).abs() < 1e-12 * u.abs().max(1.0),
                    "u[{i}] = {} vs {u}",
                    ev.u[i]
                );
                assert!((ev.deriv[i] - x2).abs() < 1e-12, "e1' = x2 - r'");
            }
            // s~' = B (x2' + pi) - r' with the arm's own x2' = M^-1 (u - C x2 - G).
            let arm = arm_matrices(
                &[7.0, 0.96, 1.2, 5.96, 2.0, 1.2],
                9.8,
                &ev.x[0..2],
                &ev.x[2..4],
            );
            let acc = arm.solve([
                ev.u[0] - arm.c_x2[0] - arm.g[0],
                ev.u[1] - arm.c_x2[1] - arm.g[1],
            ]);
            for i in 0..2 {
                let pi = (k1 - 1.0) * mu * ev.x[2 + i];
                let sdot = (acc[i] + pi) / (k1 * mu);
                assert!((ev.deriv[2 + i] - sdot).abs() < 1e-12 * sdot.abs().max(1.0));
            }
        }
    }

    /// In the quasi-steady state the sliding variable's derivative from the full equations
    /// vanishes to rounding: the equivalent control is the exact algebraic root.
    #[test]
    fn quasi_steady_state_is_the_root_of_the_sliding_dynamics() {
        let mut lp = arm_loop(30.0);
        let z = [0.01, -0.02, 0.0, 0.0];
        let (r, rdot) = ([1.2, 0.4], [1e-3, -2e-3]);
        lp.quasi_steady = true;
        let qss = lp.evaluate(0.0, &z, &r, &rdot);
        lp.quasi_steady = false;
        let full_z = [z[0], z[1], qss.s_tilde[0], qss.s_tilde[1]];
        let full = lp.evaluate(0.0, &full_z, &r, &rdot);
        for i in 0..2 {
            assert!((full.u[i] - qss.u[i]).abs() < 1e-9 * qss.u[i].abs().max(1.0));
            // r' is the scale of the slow terms in s~' = B (x2' + pi) - r'.
            assert!(
                full.deriv[2 + i].abs() < 1e-9 * rdot[i].abs().max(1e-3),
                "s~' = {}",
                full.deriv[2 + i]
            );
        }
    }
}
