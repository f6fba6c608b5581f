//! The paper's sufficient design conditions, evaluated for a scenario and reported as
//! warnings (the paper's own examples violate some of them and still converge, so a violation
//! never stops a run).
//!
//! - eq. (par_alpha): `d alpha/d mu <= c* mu^-2 alpha^2 / 2`, with `c*` from eq. (c_1);
//! - DC1: `d alpha_x/d mu <= v1/(2 v2) mu^-2 alpha_x^2` and `alpha_x <= c*/v1 alpha`, with
//!   `v1`, `v2` of eq. (c^i_1) for the Lyapunov pair `P Lambda + Lambda' P = -Q`, `Q = I`;
//! - DC2: `alpha_s = alpha_x^m exp(v1/2 int_0^mu tau^-2 alpha_x(tau) dtau)`;
//! - DC_xi: `d alpha_xi/d mu <= mu^-2 alpha_xi^2` and `alpha_xi <= c* alpha / (2 L_2)`.
//!
//! Each is checked on a logarithmic grid of `mu` from `mu(t0)` to `mu(t_end)`.

use dptco_engine::controller::Controller;
use dptco_engine::gains::GainFn;
use dptco_formats::scenario::{PrivateSpec, Scenario};
use nalgebra::DMatrix;

/// The constants of Theorem the:auxi_genera for a scenario.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeneratorConstants {
    /// Smallest strong-convexity constant over the agents.
    pub rho_c: f64,
    /// Largest gradient Lipschitz constant over the agents (near the run's region).
    pub varrho_c: f64,
    /// `lambda_2` of the Laplacian.
    pub lambda_2: f64,
    /// `lambda_N` of the Laplacian.
    pub lambda_n: f64,
    /// `c*` of eq. (c_1).
    pub c_star: f64,
}

/// Compute `c*` from the objectives and the graph.
pub fn generator_constants(
    scenario: &Scenario,
    privates: &[PrivateSpec],
    centre: &[f64],
) -> GeneratorConstants {
    let spec = scenario.topology.spectrum();
    let rho_c = privates
        .iter()
        .map(|p| p.objective.strong_convexity())
        .fold(f64::INFINITY, f64::min);
    let radius = privates
        .iter()
        .map(|p| {
            p.generator
                .varpi0
                .iter()
                .zip(centre)
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .fold(0.0, f64::max)
        .max(1e-3);
    let varrho_c = privates
        .iter()
        .map(|p| p.objective.lipschitz_near(centre, radius))
        .fold(0.0, f64::max);
    let (l2, ln) = (spec.lambda_2, spec.lambda_n);
    let c1 = (1.0 / l2).max((1.0 + 2.0 * varrho_c * varrho_c) / (2.0 * rho_c));
    let c3 = c1 * 1f64.max(1.0 / l2) + 1.0;
    GeneratorConstants {
        rho_c,
        varrho_c,
        lambda_2: l2,
        lambda_n: ln,
        c_star: 1.0 / (4.0 * c3),
    }
}

fn grid(mu0: f64, mu1: f64) -> impl Iterator<Item = f64> {
    let (a, b) = (mu0.ln(), mu1.max(mu0 * 1.0001).ln());
    (0..=400).map(move |j| (a + (b - a) * j as f64 / 400.0).exp())
}

/// The first grid point where `holds` fails, if any.
fn first_violation(mu0: f64, mu1: f64, holds: impl Fn(f64) -> bool) -> Option<f64> {
    grid(mu0, mu1).find(|&mu| !holds(mu))
}

/// `v1`, `v2` of eq. (c^i_1) for `K`, with `Q = I`.
pub fn lyapunov_constants(k: &[f64]) -> Option<(f64, f64)> {
    let d = k.len();
    let mut lam = DMatrix::<f64>::zeros(d, d);
    for i in 0..d.saturating_sub(1) {
        lam[(i, i + 1)] = 1.0;
    }
    for (j, kj) in k.iter().enumerate() {
        lam[(d - 1, j)] = -kj;
    }
    // vec(P Lambda + Lambda' P) = (Lambda' kron I + I kron Lambda') vec(P) = -vec(I).
    let eye = DMatrix::<f64>::identity(d, d);
    let op = lam.transpose().kronecker(&eye) + eye.kronecker(&lam.transpose());
    let rhs =
        -DMatrix::<f64>::identity(d, d).reshape_generic(nalgebra::Dyn(d * d), nalgebra::Const::<1>);
    let p = op
        .lu()
        .solve(&rhs)?
        .reshape_generic(nalgebra::Dyn(d), nalgebra::Dyn(d));
    let p = (&p + p.transpose()) * 0.5;
    let eig = p.symmetric_eigen().eigenvalues;
    let (lo, hi) = (eig.min(), eig.max());
    if lo <= 0.0 {
        return None;
    }
    let m = (d + 1) as f64;
    Some((1.0 / hi, 2.0 * m * hi / lo))
}

/// Every design-condition warning for a scenario.
pub fn warnings(
    scenario: &Scenario,
    privates: &[PrivateSpec],
    constants: &GeneratorConstants,
) -> Vec<String> {
    let mut out = Vec::new();
    let g = &scenario.spec.gains;
    let mu0 = scenario.horizon().mu0();
    let mu1 = scenario.horizon().mu(scenario.t_end());
    let c_star = constants.c_star;
    let alpha = g.alpha;
    if let Some(mu) = first_violation(mu0, mu1, |mu| {
        alpha.derivative(mu) <= c_star * alpha.value(mu).powi(2) / (2.0 * mu * mu)
    }) {
        out.push(format!(
            "eq. (par_alpha) fails for alpha = {} from mu = {mu:.4} on (c* = {c_star:.3e}; alpha = k mu needs k >= 2/c* = {:.1})",
            alpha.describe(),
            2.0 / c_star
        ));
    }
    for (id, private) in scenario.topology.agents().iter().zip(privates) {
        match &private.controller {
            Controller::RobustSliding { k, .. } => {
                let order = k.len() + 1;
                let Some((v1, v2)) = lyapunov_constants(k) else {
                    continue;
                };
                if let Some(ax) = g.alpha_x {
                    if let Some(mu) = first_violation(mu0, mu1, |mu| {
                        ax.derivative(mu) <= v1 / (2.0 * v2) * ax.value(mu).powi(2) / (mu * mu)
                            && ax.value(mu) <= c_star / v1 * alpha.value(mu)
                    }) {
                        out.push(format!("agent {id}: DC1 fails for alpha_x = {} from mu = {mu:.4} on (v1 = {v1:.3}, v2 = {v2:.3})", ax.describe()));
                    }
                    if diverges_at_zero(ax) {
                        out.push(format!(
                            "agent {id}: DC2 cannot hold: int_0 tau^-2 alpha_x(tau) dtau diverges for alpha_x = {}; alpha_s = {} is used as given (order {order})",
                            ax.describe(),
                            g.alpha_s.map(|a| a.describe()).unwrap_or_default()
                        ));
                    }
                }
            }
            Controller::AdaptiveBackstepping { l, .. } => {
                let order = private.plant.order() as f64;
                let l2 = order + l - 1.0;
                if let Some(axi) = g.alpha_xi {
                    if let Some(mu) = first_violation(mu0, mu1, |mu| {
                        axi.derivative(mu) <= axi.value(mu).powi(2) / (mu * mu)
                            && axi.value(mu) <= c_star * alpha.value(mu) / (2.0 * l2)
                    }) {
                        out.push(format!("agent {id}: DC_xi fails for alpha_xi = {} from mu = {mu:.4} on (L_2 = {l2})", axi.describe()));
                    }
                }
            }
            Controller::None => {}
        }
    }
    out
}

/// Whether `int_0^mu tau^-2 g(tau) dtau` diverges (families behaving like `mu^p`, `p <= 1`, at 0).
fn diverges_at_zero(g: GainFn) -> bool {
    match g {
        GainFn::Linear { .. } | GainFn::LinearExp { .. } => true,
        GainFn::Power { p, .. } => p <= 1.0,
        GainFn::Exp { .. } => true,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lyapunov_constants_for_second_order() {
        // m = 2: Lambda = -k1, P = 1/(2 k1), v1 = 2 k1, v2 = 2 m = 4.
        let (v1, v2) = lyapunov_constants(&[2.0]).unwrap();
        assert!((v1 - 4.0).abs() < 1e-12 && (v2 - 4.0).abs() < 1e-12);
        assert!(lyapunov_constants(&[-1.0]).is_none());
    }
}
