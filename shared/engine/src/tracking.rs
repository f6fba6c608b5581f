//! Local prescribed-time tracking loops: plant + controller of one agent, integrated between
//! two ticks with the stiff integrator, following the generator's dense output.
//!
//! # Coordinates
//!
//! Both loops are integrated in coordinates that stay bounded and carry no cancellation:
//! the output error `e1 = x1 - r` (with `r = varpi_i + offset` the reference) instead of `x1`,
//! so that `y = r + e1` keeps full relative precision as `e1 -> 0`, and, for Section V, the
//! sliding variable `s~` (eq. til_s^i-2) instead of the last plant state `x_m`, which is
//! recovered exactly as `x_m = alpha_x^{m-1} (k1 (s~ - e1) - sum_{j=2}^{m-1} k_j alpha_x^{1-j} x_j)`.
//! The plant's physics is unchanged: `e1' = x2 - r'`, and `s~' = B (x_m' + pi) - r'`
//! (eq. dot_omega-2 divided by `alpha_s`).
//!
//! # Quasi-steady state of the sliding loop (Section V)
//!
//! With `alpha_s = exp(mu)` the `s~` loop relaxes at a rate
//! `A ~ lambda_min(input gain) (v + psi^2 + 1) alpha_s B`, which passes `1e300` before `T`.
//! Once `A / mu^2` exceeds `qss_ratio` (default `1e20`) the loop is faster than `f64` can
//! resolve over any step, and `s~` is replaced by its quasi-steady state: `s~' = 0`, i.e. the
//! input is the equivalent control that keeps `x_m' + pi = r'/B`, and `s~ = -(u + pi) /
//! ((v + psi^2 + 1) sign(k1) alpha_s + B^{-1} delta_s)`. The neglected term is `s~'` itself,
//! whose relative size is `O(mu^2 / A) <= 1/qss_ratio`; a test bounds the difference against
//! the full integration where both are possible. Values below
//! [`crate::controller::MIN_QSS_RATIO`] (`1e18`) are refused: there `1/qss_ratio` would not be
//! far below `f64` resolution (`epsilon = 2.2e-16`), and the switch would visibly change the
//! closed loop (at `qss_ratio = 1` the relative change of `u` reaches 6.5).
//!
//! # Held reference near `T` (Section VI)
//!
//! The generator converges exponentially in `s`; in `f64` it lands on a point a few ulps from
//! `z*` and then moves by rounding only, a few ulps back and forth each tick. Its dense output's
//! slope `r' = alpha d varpi/ds` is then noise of size `alpha ulp / h_s` per tick, and the
//! adaptive law `theta_hat' = sum_q alpha_xi^(2 L_q) x~_q x_q - sigma alpha_xi theta_hat`
//! integrates the squares of what that noise excites, with weights that grow like `mu^9` for
//! Example 2: fed one ulp per tick, the loop grows instead of decaying from about `0.995 T`
//! (`theta_hat` to `-1e-3`, and the stiff solver's step below its floor before `T (1 - 1e-4)`).
//! The exact loop fed a constant reference decays (`||x2|| ~ 1e-39` at `T - t = 3e-4`).
//!
//! So once the generator is at rest in `f64` — `varpi_i` moved by at most 4 ulps of its
//! update's scale `max(|varpi|, h_s |p|)` over the last 32 ticks (`engine::at_rest`) — the
//! loop follows the reference held at that value (`r' = 0`) for the rest of the run; the
//! generator itself goes on, since its neighbours read it. Over 32 ticks the deterministic
//! part of the generator's motion shrinks by `exp(-32 lambda h_s)`, so at rest its distance
//! to its limit is a few ulps, not the `ulp / (lambda h_s)` that a one-tick test would leave
//! (Example 2: output error 1.5e-15 instead of 9.6e-15). What is neglected is the generator's
//! motion below its own `f64` resolution, which carries no information about `z*`. Section V
//! does not hold: its equivalent control follows `r'` without an integrator of its square.
//!
//! From the hold on, the Radau tolerances of a Section VI loop are weighted per tick by the
//! powers of
//! `alpha_xi(mu)` of the paper's bounds (`atol / alpha_xi^{L_q}` for `x~_q`, `x_q` and the
//! filters, `atol / alpha_xi` for `theta_hat`, from `|theta_hat| <= eps / alpha_xi`): the error
//! control then works on the scaled states of Section VI, whose errors the adaptive law's
//! weights multiply. With an unscaled `atol` the integrator's own error (up to `1e-16` on
//! states that are `1e-19` and smaller there) excites the loop the same way, and the run
//! stopped at `T - t = 1.3e-6` with the step below its floor. Before the hold the tolerances
//! are the scenario's, so every tick before it is the same computation as without the hold.
//!
//! With both, `paper-example2` runs to `T (1 - 1e-6)`: past `0.99 T` the output error stays
//! below `2e-15`, `alpha_xi |theta_hat|` below `2e-7` and `||u||` decays (to `1e-26` at
//! `T (1 - 1e-6)`); `shared/protocol/tests/example2_near_t.rs` checks it. What limits it
//! further is the tick count (ticks are uniform in `s ~ 20 (T - t)^(-1/2)` for Example 2's
//! `alpha = 10 mu^(3/2)`: 2e5 ticks to `T (1 - 1e-6)`, at a constant cost per tick); runs past
//! `T (1 - 1e-6)` have not been tried.

use crate::clock::NaturalClock;
use crate::controller::Controller;
use crate::gains::{GainFn, Horizon};
use crate::generator::DenseOutput;
use crate::plant::{arm_matrices, Plant};
use crate::stiff::{StiffError, StiffIntegrator, StiffOptions, StiffSystem, Tolerance};
use thiserror::Error;

/// The public gain functions of the tracking loops.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopGains {
    /// `alpha_x` (Section V).
    pub alpha_x: Option<GainFn>,
    /// `alpha_s` (Section V).
    pub alpha_s: Option<GainFn>,
    /// `alpha_xi` (Section VI).
    pub alpha_xi: Option<GainFn>,
}

/// The reference `r(t) = varpi_i(t) + offset` over one tick, from the generator's dense output.
pub struct Reference<'a> {
    /// The generator's dense output over the tick.
    pub dense: &'a DenseOutput,
    /// The natural clock, to map `t` to the dense output's `theta`.
    pub clock: &'a NaturalClock,
    /// Tick start time.
    pub t0: f64,
    /// The agent's formation offset.
    pub offset: &'a [f64],
    /// The hold phase: `r` stays at the dense output's start (the last estimate), `r' = 0`.
    pub frozen: bool,
}

impl Reference<'_> {
    /// `r(t)` and `r'(t)`.
    pub fn at(&self, t: f64, r: &mut [f64], rdot: &mut [f64]) {
        let theta = if self.dense.h > 0.0 {
            self.clock.s_between(self.t0, t) / self.dense.h
        } else {
            0.0
        };
        self.dense.eval(theta, r, rdot);
        let rate = if self.frozen { 0.0 } else { self.clock.rate(t) };
        for i in 0..r.len() {
            r[i] += self.offset[i];
            rdot[i] *= rate;
        }
    }
}

/// Why a tracking loop stopped.
#[derive(Debug, Error)]
pub enum TrackingError {
    /// The stiff integrator failed (non-finite value, step underflow, too many steps).
    #[error("local integration failed: {0}")]
    Integration(#[from] StiffError),
    /// A gain function the design needs is missing from the scenario's `[gains]`.
    #[error("the {design} controller needs the gain function `{gain}` in [gains]")]
    MissingGain {
        /// Controller design.
        design: &'static str,
        /// Missing gain.
        gain: &'static str,
    },
    /// The plant and controller do not fit together.
    #[error("plant `{plant}` cannot be driven by controller `{controller}`")]
    Mismatch {
        /// Plant model.
        plant: &'static str,
        /// Controller design.
        controller: &'static str,
    },
}

/// The output, input and adaptive estimate of a loop at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Output `y`.
    pub y: Vec<f64>,
    /// Input `u` (empty without a plant).
    pub u: Vec<f64>,
    /// `theta_hat` (Section VI only).
    pub theta_hat: Option<f64>,
    /// Plant state blocks `x_1 .. x_m`.
    pub x: Vec<Vec<f64>>,
}

/// Section V constants resolved for integration.
#[derive(Debug, Clone)]
struct Robust {
    k: Vec<f64>,
    /// `(v + psi^2 + 1) sign(k1)`.
    gain: f64,
    qss_ratio: f64,
    alpha_x: GainFn,
    alpha_s: GainFn,
}

/// Section VI constants resolved for integration.
#[derive(Debug, Clone)]
struct Adaptive {
    c: Vec<f64>,
    upsilon: Vec<f64>,
    sigma: f64,
    l: f64,
    alpha_xi: GainFn,
}

#[derive(Debug, Clone)]
enum Design {
    None,
    Robust(Robust),
    Adaptive(Adaptive),
}

/// One agent's plant and controller, integrated tick by tick. `Clone` saves the whole state
/// (the integrator's step history included), so that a rejected error-controlled step is redone
/// from exactly where it started.
#[derive(Debug, Clone)]
pub struct TrackingLoop {
    design: Design,
    plant: Plant,
    horizon: Horizon,
    n: usize,
    order: usize,
    state: Vec<f64>,
    quasi_steady: bool,
    integrator: StiffIntegrator,
    /// The absolute tolerance as configured (Section VI scales it per tick, see
    /// [`TrackingLoop::scale_tolerances`]).
    atol: Tolerance,
    /// Whether the reference is held (Section VI near `T`, see the module documentation).
    held: bool,
    peak_u: f64,
    /// The hold phase: the gains' `mu`, constant from then on.
    frozen_mu: Option<f64>,
}

/// Everything the closed loop needs at one `(t, state)`.
struct LoopEval {
    x: Vec<f64>,
    u: Vec<f64>,
    s_tilde: Vec<f64>,
    deriv: Vec<f64>,
}

struct System<'a> {
    lp: &'a TrackingLoop,
    reference: &'a Reference<'a>,
    dim: usize,
}

impl StiffSystem for System<'_> {
    fn dim(&self) -> usize {
        self.dim
    }

    fn rhs(&self, t: f64, x: &[f64], dx: &mut [f64]) {
        let n = self.lp.n;
        let (mut r, mut rdot) = (vec![0.0; n], vec![0.0; n]);
        self.reference.at(t, &mut r, &mut rdot);
        let ev = self.lp.evaluate(t, x, &r, &rdot);
        dx.copy_from_slice(&ev.deriv);
    }
}

impl TrackingLoop {
    /// Build the loop for a plant and controller. `r0` is the reference at `t0`.
    pub fn new(
        plant: &Plant,
        controller: &Controller,
        gains: &LoopGains,
        horizon: Horizon,
        r0: &[f64],
        options: StiffOptions,
    ) -> Result<Self, TrackingError> {
        let n = r0.len();
        let order = plant.order();
        let design = match (plant, controller) {
            (Plant::None, Controller::None) => Design::None,
            (
                Plant::Chain { .. } | Plant::EulerLagrange2Link { .. },
                Controller::RobustSliding {
                    k,
                    v,
                    psi,
                    qss_ratio,
                },
            ) => {
                let need = |g: Option<GainFn>, gain| {
                    g.ok_or(TrackingError::MissingGain {
                        design: "robust-sliding",
                        gain,
                    })
                };
                Design::Robust(Robust {
                    k: k.clone(),
                    gain: (v + psi * psi + 1.0) * k[0].signum(),
                    qss_ratio: *qss_ratio,
                    alpha_x: need(gains.alpha_x, "alpha_x")?,
                    alpha_s: need(gains.alpha_s, "alpha_s")?,
                })
            }
            (
                Plant::StrictFeedback { .. },
                Controller::AdaptiveBackstepping {
                    c,
                    upsilon,
                    sigma,
                    l,
                    ..
                },
            ) => Design::Adaptive(Adaptive {
                c: c.clone(),
                upsilon: upsilon.clone(),
                sigma: *sigma,
                l: *l,
                alpha_xi: gains.alpha_xi.ok_or(TrackingError::MissingGain {
                    design: "adaptive-backstepping",
                    gain: "alpha_xi",
                })?,
            }),
            _ => {
                return Err(TrackingError::Mismatch {
                    plant: plant_name(plant),
                    controller: controller_name(controller),
                })
            }
        };
        let x0 = plant.x0();
        let state = match &design {
            Design::None => Vec::new(),
            Design::Robust(p) => {
                let mu = horizon.mu(horizon.t0);
                let ax = p.alpha_x.value(mu);
                let mut st = Vec::with_capacity(order * n);
                st.extend(x0[0].iter().zip(r0).map(|(x, r)| x - r));
                for block in &x0[1..order - 1] {
                    st.extend_from_slice(block);
                }
                // s~ = k1^{-1} (sum_{j<m} k_j ax^{-(j-1)} x_j + ax^{-(m-1)} x_m) - r.
                for i in 0..n {
                    let mut acc = 0.0;
                    for (j, kj) in p.k.iter().enumerate() {
                        acc += kj * ax.powi(-(j as i32)) * x0[j][i];
                    }
                    acc += ax.powi(-((order - 1) as i32)) * x0[order - 1][i];
                    st.push(acc / p.k[0] - r0[i]);
                }
                st
            }
            Design::Adaptive(_) => {
                let theta_hat0 = match controller {
                    Controller::AdaptiveBackstepping { theta_hat0, .. } => *theta_hat0,
                    _ => 0.0,
                };
                let mut st = Vec::with_capacity((2 * order - 1) * n + 1);
                st.extend(x0[0].iter().zip(r0).map(|(x, r)| x - r));
                for block in &x0[1..] {
                    st.extend_from_slice(block);
                }
                st.extend(std::iter::repeat_n(0.0, (order - 1) * n));
                st.push(theta_hat0);
                st
            }
        };
        let mut lp = TrackingLoop {
            design,
            plant: plant.clone(),
            horizon,
            n,
            order,
            state,
            quasi_steady: false,
            atol: options.atol.clone(),
            held: false,
            integrator: StiffIntegrator::new(options),
            peak_u: 0.0,
            frozen_mu: None,
        };
        let r0dot = vec![0.0; n];
        let s = lp.sample(horizon.t0, r0, &r0dot);
        lp.peak_u = max_abs(&s.u);
        Ok(lp)
    }

    /// Whether the loop follows a held reference once the generator has come to rest in `f64`
    /// (Section VI; see the module documentation).
    pub fn holds_converged_reference(&self) -> bool {
        matches!(self.design, Design::Adaptive(_))
    }

    /// From now on the reference is held (the engine passes a constant one): a Section VI
    /// loop weighs its tolerances with the powers of `alpha_xi` of the scaled states.
    pub fn hold_reference(&mut self) {
        self.held = true;
    }

    /// Whether the Section V loop has switched to the quasi-steady state of `s~`.
    pub fn is_quasi_steady(&self) -> bool {
        self.quasi_steady
    }

    /// Freeze the gains at `mu` for the rest of the run (the hold phase after `t_end`): every
    /// gain is evaluated at `mu` and, being constant, has no time derivative (the `delta`
    /// terms of Section V vanish).
    pub fn freeze_gains(&mut self, mu: f64) {
        self.frozen_mu.get_or_insert(mu);
    }

    /// `mu` for the gains at `t`.
    fn gain_mu(&self, t: f64) -> f64 {
        self.frozen_mu.unwrap_or_else(|| self.horizon.mu(t))
    }

    /// Largest `|u_i|` seen at accepted integration points so far.
    pub fn peak_u(&self) -> f64 {
        self.peak_u
    }

    /// The integration state (error coordinates), for diagnostics.
    pub fn state(&self) -> &[f64] {
        &self.state
    }

    /// Advance from `t0` to `t1` along `reference`.
    pub fn advance(
        &mut self,
        reference: &Reference,
        t0: f64,
        t1: f64,
    ) -> Result<(), TrackingError> {
        if matches!(self.design, Design::None) {
            return Ok(());
        }
        self.update_mode(t0);
        self.scale_tolerances(t1);
        let mut state = std::mem::take(&mut self.state);
        let mut integrator = std::mem::replace(
            &mut self.integrator,
            StiffIntegrator::new(StiffOptions::default()),
        );
        let mut peak = self.peak_u;
        let result = {
            let sys = System {
                lp: self,
                reference,
                dim: state.len(),
            };
            let n = self.n;
            let mut observer = |t: f64, x: &[f64]| {
                let (mut r, mut rdot) = (vec![0.0; n], vec![0.0; n]);
                reference.at(t, &mut r, &mut rdot);
                let ev = self.evaluate(t, x, &r, &rdot);
                peak = peak.max(max_abs(&ev.u));
            };
            integrator.integrate(&sys, t0, t1, &mut state, &mut observer)
        };
        self.state = state;
        self.integrator = integrator;
        self.peak_u = peak;
        result?;
        if self.quasi_steady {
            // Keep the stored s~ equal to its quasi-steady value for diagnostics.
            let (mut r, mut rdot) = (vec![0.0; self.n], vec![0.0; self.n]);
            reference.at(t1, &mut r, &mut rdot);
            let ev = self.evaluate(t1, &self.state, &r, &rdot);
            let at = (self.order - 1) * self.n;
            self.state[at..].copy_from_slice(&ev.s_tilde);
        }
        Ok(())
    }

    /// Output, input and estimate at `t` given the reference `r(t)`, `r'(t)`.
    pub fn sample(&self, t: f64, r: &[f64], rdot: &[f64]) -> Sample {
        if matches!(self.design, Design::None) {
            return Sample {
                y: r.to_vec(),
                u: Vec::new(),
                theta_hat: None,
                x: Vec::new(),
            };
        }
        let ev = self.evaluate(t, &self.state, r, rdot);
        let n = self.n;
        let x: Vec<Vec<f64>> = ev.x.chunks(n).map(|c| c.to_vec()).collect();
        let theta_hat = match self.design {
            Design::Adaptive(_) => self.state.last().copied(),
            _ => None,
        };
        Sample {
            y: x[0].clone(),
            u: ev.u,
            theta_hat,
            x,
        }
    }

    /// Section VI: the absolute tolerance of each state, divided by the power of
    /// `alpha_xi(mu(t))` that the paper's bounds weigh it with (`x~_q`, `x_q` and the filter
    /// `x_{q,f}` with `alpha_xi^{L_q}`, `L_q = m + l + 1 - q`; `theta_hat` with `alpha_xi`,
    /// from `|theta_hat| <= eps / alpha_xi`). The tolerance then bounds the error of the
    /// scaled states, which the adaptive law's weights `alpha_xi^{2 L_q}` multiply; an
    /// unscaled `atol` would let the integrator's own error feed that law near `T`.
    fn scale_tolerances(&mut self, t: f64) {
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

    /// Switch Section V to the quasi-steady state once its rate passes `qss_ratio * mu^2`.
    fn update_mode(&mut self, t: f64) {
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

    fn evaluate(&self, t: f64, z: &[f64], r: &[f64], rdot: &[f64]) -> LoopEval {
        match &self.design {
            Design::None => LoopEval {
                x: r.to_vec(),
                u: Vec::new(),
                s_tilde: Vec::new(),
                deriv: Vec::new(),
            },
            Design::Robust(p) => self.evaluate_robust(p, t, z, r, rdot),
            Design::Adaptive(p) => self.evaluate_adaptive(p, t, z, r, rdot),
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

    fn evaluate_robust(&self, p: &Robust, t: f64, z: &[f64], r: &[f64], rdot: &[f64]) -> LoopEval {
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

    fn evaluate_adaptive(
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

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

fn plant_name(p: &Plant) -> &'static str {
    match p {
        Plant::None => "none",
        Plant::Chain { .. } => "chain",
        Plant::EulerLagrange2Link { .. } => "euler-lagrange-2link",
        Plant::StrictFeedback { .. } => "strict-feedback",
    }
}

fn controller_name(c: &Controller) -> &'static str {
    match c {
        Controller::None => "none",
        Controller::RobustSliding { .. } => "robust-sliding",
        Controller::AdaptiveBackstepping { .. } => "adaptive-backstepping",
    }
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)] // the hand formulas index several arrays at once
mod tests {
    use super::*;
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

    #[test]
    fn mismatched_plant_and_controller_are_refused() {
        let plant = Plant::StrictFeedback {
            theta: 2.0,
            x0: vec![vec![0.0]; 3],
        };
        let controller = Controller::RobustSliding {
            k: vec![2.0, 1.0],
            v: 6.0,
            psi: 1.0,
            qss_ratio: 1e20,
        };
        let gains = LoopGains {
            alpha_x: None,
            alpha_s: None,
            alpha_xi: None,
        };
        let horizon = Horizon {
            big_t: 1.0,
            t0: 0.0,
        };
        assert!(matches!(
            TrackingLoop::new(
                &plant,
                &controller,
                &gains,
                horizon,
                &[1.0],
                StiffOptions::default()
            ),
            Err(TrackingError::Mismatch { .. })
        ));
    }
}
