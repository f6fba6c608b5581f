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
//!
//! # Layout
//!
//! This module holds the loop itself and what both designs share: the reference
//! (`reference`), the error-coordinate state, the integration between ticks, the frozen gains
//! of the hold phase and the dispatch to the design. Each design has its own file: Section V's
//! sliding mode on chain integrators and Euler-Lagrange arms (`sliding_mode`: the constants,
//! the initial state in error coordinates, the quasi-steady switch, the closed loop) and
//! Section VI's adaptive backstepping on strict-feedback plants (`backstepping`: the
//! constants, the initial state with its filters and `theta_hat`, the tolerance weights of the
//! held reference, the closed loop).

mod backstepping;
mod reference;
mod sliding_mode;

pub use reference::Reference;

use crate::controller::Controller;
use crate::gains::{GainFn, Horizon};
use crate::plant::Plant;
use crate::stiff::{StepStats, StiffError, StiffIntegrator, StiffOptions, StiffSystem, Tolerance};
use backstepping::Adaptive;
use sliding_mode::Robust;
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

/// The controller design of a loop, with its constants resolved for integration.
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

/// What a tracking loop changes as it runs: everything of it but its design, plant and
/// settings (which its parameters rebuild). [`TrackingLoop::snapshot`] takes it and
/// [`TrackingLoop::restore`] puts it back, bit for bit: a redone error-controlled step and a
/// resumed checkpoint both continue exactly where it was taken.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LoopState {
    state: Vec<f64>,
    quasi_steady: bool,
    held: bool,
    peak_u: f64,
    frozen_mu: Option<f64>,
    /// The integrator's step-size memory and its last call's counters.
    last_h: Option<f64>,
    last_stats: StepStats,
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
        let x0 = plant.x0();
        let (design, state) = match (plant, controller) {
            (Plant::None, Controller::None) => (Design::None, Vec::new()),
            (
                Plant::Chain { .. } | Plant::EulerLagrange2Link { .. },
                Controller::RobustSliding {
                    k,
                    v,
                    psi,
                    qss_ratio,
                },
            ) => {
                let p = Robust::new(k, *v, *psi, *qss_ratio, gains)?;
                let state = p.initial_state(x0, r0, horizon);
                (Design::Robust(p), state)
            }
            (
                Plant::StrictFeedback { .. },
                Controller::AdaptiveBackstepping {
                    c,
                    upsilon,
                    sigma,
                    l,
                    theta_hat0,
                },
            ) => {
                let p = Adaptive::new(c, upsilon, *sigma, *l, gains)?;
                let state = Adaptive::initial_state(x0, r0, *theta_hat0);
                (Design::Adaptive(p), state)
            }
            _ => {
                return Err(TrackingError::Mismatch {
                    plant: plant_name(plant),
                    controller: controller_name(controller),
                })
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

    /// What the loop has changed so far (see [`LoopState`]).
    pub fn snapshot(&self) -> LoopState {
        LoopState {
            state: self.state.clone(),
            quasi_steady: self.quasi_steady,
            held: self.held,
            peak_u: self.peak_u,
            frozen_mu: self.frozen_mu,
            last_h: self.integrator.last_h,
            last_stats: self.integrator.last_stats(),
        }
    }

    /// Puts back a state [`Self::snapshot`] took of a loop built from the same parameters.
    /// Refuses, and changes nothing, if its integration state has another length.
    pub fn restore(&mut self, saved: &LoopState) -> Result<(), String> {
        if saved.state.len() != self.state.len() {
            return Err(format!(
                "the tracking loop's state has {} components, the saved one {}",
                self.state.len(),
                saved.state.len()
            ));
        }
        self.state.clone_from(&saved.state);
        self.quasi_steady = saved.quasi_steady;
        self.held = saved.held;
        self.peak_u = saved.peak_u;
        self.frozen_mu = saved.frozen_mu;
        self.integrator
            .restore_memory(saved.last_h, saved.last_stats);
        Ok(())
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
mod tests {
    use super::*;
    use crate::stiff::StiffOptions;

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
