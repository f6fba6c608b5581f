//! Section VI: the adaptive backstepping controller of strict-feedback plants, with its command
//! filters and the estimate `theta_hat`, and the tolerance weights it integrates with once the
//! reference is held (see the parent module's documentation).

use super::{Design, LoopEval, LoopGains, TrackingError, TrackingLoop};
use crate::gains::GainFn;
use crate::plant::Plant;
use crate::stiff::Tolerance;

/// Section VI constants resolved for integration.
#[derive(Debug, Clone)]
pub(super) struct Adaptive {
    c: Vec<f64>,
    upsilon: Vec<f64>,
    sigma: f64,
    l: f64,
    alpha_xi: GainFn,
}

impl Adaptive {
    /// The constants of an `adaptive-backstepping` controller with gains `c`, `upsilon`,
    /// `sigma` and `l`, and the gain function `alpha_xi` of `[gains]`.
    pub(super) fn new(
        c: &[f64],
        upsilon: &[f64],
        sigma: f64,
        l: f64,
        gains: &LoopGains,
    ) -> Result<Self, TrackingError> {
        Ok(Adaptive {
            c: c.to_vec(),
            upsilon: upsilon.to_vec(),
            sigma,
            l,
            alpha_xi: gains.alpha_xi.ok_or(TrackingError::MissingGain {
                design: "adaptive-backstepping",
                gain: "alpha_xi",
            })?,
        })
    }

    /// The integration state `(x~_1, x_2 .. x_m, x_{2,f} .. x_{m,f}, theta_hat)` of the plant's
    /// initial blocks `x0` (`m` of them) for the reference `r0`: the filters start at zero.
    pub(super) fn initial_state(x0: &[Vec<f64>], r0: &[f64], theta_hat0: f64) -> Vec<f64> {
        let (n, order) = (r0.len(), x0.len());
        let mut st = Vec::with_capacity((2 * order - 1) * n + 1);
        st.extend(x0[0].iter().zip(r0).map(|(x, r)| x - r));
        for block in &x0[1..] {
            st.extend_from_slice(block);
        }
        st.extend(std::iter::repeat_n(0.0, (order - 1) * n));
        st.push(theta_hat0);
        st
    }
}

impl TrackingLoop {
    /// Section VI: the absolute tolerance of each state, divided by the power of
    /// `alpha_xi(mu(t))` that the paper's bounds weigh it with (`x~_q`, `x_q` and the filter
    /// `x_{q,f}` with `alpha_xi^{L_q}`, `L_q = m + l + 1 - q`; `theta_hat` with `alpha_xi`,
    /// from `|theta_hat| <= eps / alpha_xi`). The tolerance then bounds the error of the
    /// scaled states, which the adaptive law's weights `alpha_xi^{2 L_q}` multiply; an
    /// unscaled `atol` would let the integrator's own error feed that law near `T`.
    pub(super) fn scale_tolerances(&mut self, t: f64) {
        let Design::Adaptive(p) = &self.design else {
            return;
        };
        if !self.held {
            return;
        }
        let a = p.alpha_xi.value(self.gain_mu(t));
        let (n, m) = (self.n, self.order);
        let dim = self.state.len();
        let base = match &self.atol {
            Tolerance::Scalar(v) => vec![*v; dim],
            Tolerance::PerComponent(v) => v.clone(),
        };
        if base.len() != dim || !(a.is_finite() && a > 0.0) {
            return;
        }
        let weight = |q: usize| a.powf(-(m as f64 + p.l + 1.0 - q as f64));
        let scaled: Vec<f64> = base
            .iter()
            .enumerate()
            .map(|(j, atol)| {
                let w = if j == dim - 1 {
                    1.0 / a
                } else if j < m * n {
                    weight(j / n + 1)
                } else {
                    weight((j - m * n) / n + 2)
                };
                (atol * w).max(f64::MIN_POSITIVE)
            })
            .collect();
        self.integrator.options.atol = Tolerance::PerComponent(scaled);
    }

    pub(super) fn evaluate_adaptive(
        &self,
        p: &Adaptive,
        t: f64,
        z: &[f64],
        r: &[f64],
        rdot: &[f64],
    ) -> LoopEval {
        let (n, m) = (self.n, self.order);
        let theta = match self.plant {
            Plant::StrictFeedback { theta, .. } => theta,
            _ => 0.0,
        };
        let mu = self.gain_mu(t);
        let a = p.alpha_xi.value(mu);
        let theta_hat = z[(2 * m - 1) * n];
        let mut x = vec![0.0; m * n];
        for i in 0..n {
            x[i] = r[i] + z[i];
        }
        x[n..].copy_from_slice(&z[n..m * n]);
        let filters = &z[m * n..(2 * m - 1) * n];
        let mut deriv = vec![0.0; z.len()];
        // xi_1 = -c1 a x~_1.
        let mut prev: Vec<f64> = z[..n].iter().map(|e| -p.c[0] * a * e).collect();
        let mut tau = 0.0;
        for q in 2..=m {
            let xq = &x[(q - 1) * n..q * n];
            let xf = &filters[(q - 2) * n..(q - 1) * n];
            let lq = m as f64 + p.l + 1.0 - q as f64;
            let weight = a.powf(2.0 * lq);
            let mut next = vec![0.0; n];
            for i in 0..n {
                let x_tilde = xq[i] - xf[i];
                let xi_tilde = xf[i] - prev[i];
                // phi_q(x) = x.
                next[i] =
                    -p.c[q - 1] * a * x_tilde - theta_hat * xq[i] - p.upsilon[q - 2] * a * xi_tilde;
                deriv[m * n + (q - 2) * n + i] = p.upsilon[q - 2] * a * (-xf[i] + prev[i]);
                tau += weight * x_tilde * xq[i];
            }
            prev = next;
        }
        let u = prev;
        for i in 0..n {
            deriv[i] = x[n + i] - rdot[i];
        }
        for q in 2..m {
            for i in 0..n {
                deriv[(q - 1) * n + i] = x[q * n + i] + theta * x[(q - 1) * n + i];
            }
        }
        for i in 0..n {
            deriv[(m - 1) * n + i] = u[i] + theta * x[(m - 1) * n + i];
        }
        deriv[(2 * m - 1) * n] = tau - p.sigma * a * theta_hat;
        LoopEval {
            x,
            u,
            s_tilde: Vec::new(),
            deriv,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::Controller;
    use crate::gains::Horizon;
    use crate::stiff::StiffOptions;

    /// Eqs. (til_x), (dot_xi_qf), (adaptive_law), (tau_q), u = xi_m for m = 3, n = 1, l = 1
    /// (L_2 = 3, L_3 = 2), evaluated by hand at mu = 1 and mu = 2.
    #[test]
    fn adaptive_control_matches_the_hand_formula() {
        let plant = Plant::StrictFeedback {
            theta: 2.0,
            x0: vec![vec![0.0]; 3],
        };
        let controller = Controller::AdaptiveBackstepping {
            c: vec![10.0; 3],
            upsilon: vec![15.0, 20.0],
            sigma: 10.0,
            l: 1.0,
            theta_hat0: 0.5,
        };
        let gains = LoopGains {
            alpha_x: None,
            alpha_s: None,
            alpha_xi: Some(GainFn::Power { k: 1.0, p: 1.5 }),
        };
        for mu in [1.0f64, 2.0] {
            let horizon = Horizon {
                big_t: 1.0 / mu,
                t0: 0.0,
            };
            let lp = TrackingLoop::new(
                &plant,
                &controller,
                &gains,
                horizon,
                &[1.0],
                StiffOptions::default(),
            )
            .unwrap();
            // [x~1, x2, x3, xi_2f, xi_3f, theta_hat].
            let z = [0.1, 0.2, -0.3, 0.05, -0.1, 0.5];
            let ev = lp.evaluate(0.0, &z, &[1.0], &[0.0]);
            let a = mu.powf(1.5);
            let xi1 = -10.0 * a * 0.1;
            let (xt2, xit2) = (0.2 - 0.05, 0.05 - xi1);
            let xi2 = -10.0 * a * xt2 - 0.5 * 0.2 - 15.0 * a * xit2;
            let (xt3, xit3) = (-0.3 - (-0.1), -0.1 - xi2);
            let xi3 = -10.0 * a * xt3 - 0.5 * (-0.3) - 20.0 * a * xit3;
            let tau = a.powi(6) * xt2 * 0.2 + a.powi(4) * xt3 * (-0.3);
            let expect = [
                0.2,
                -0.3 + 2.0 * 0.2,
                xi3 + 2.0 * (-0.3),
                15.0 * a * (-0.05 + xi1),
                20.0 * a * (0.1 + xi2),
                tau - 10.0 * a * 0.5,
            ];
            assert!((ev.u[0] - xi3).abs() < 1e-12 * xi3.abs());
            for (j, (d, e)) in ev.deriv.iter().zip(expect).enumerate() {
                assert!(
                    (d - e).abs() < 1e-12 * e.abs().max(1.0),
                    "mu {mu}, component {j}: {d} vs {e}"
                );
            }
        }
    }
}
