//! Local tracking-controller designs and their constants, as written in a private agent file.
//!
//! - [`Controller::RobustSliding`]: Section V, eq. (u^i):
//!   `u = -(v + psi^2 + 1) sign(k1) e~_s - pi(x) - B(mu)^{-1} delta_s(mu) s~`.
//! - [`Controller::AdaptiveBackstepping`]: Section VI, eqs. (til_x), (dot_xi_qf),
//!   (adaptive_law), (tau_q), `u = xi_m`.
//!
//! The gain functions `alpha_x`, `alpha_s`, `alpha_xi` are public scenario data; the
//! constants here are private to the agent.

use serde::{Deserialize, Serialize};

/// A controller design, `design = "..."`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "design", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Controller {
    /// No controller (only with `model = "none"`).
    None,
    /// Section V robust sliding-mode design for chain integrators.
    RobustSliding {
        /// `K = [k1, ..., k_{m-1}]`, making `Lambda` (eq. Lambda) Hurwitz.
        k: Vec<f64>,
        /// The gain `v > 0` of eq. (u^i) (the paper's Example 1 "c = 6").
        v: f64,
        /// The known bound `psi(x)`, here a constant (Example 1: 1).
        #[serde(default = "one")]
        psi: f64,
        /// Switch the `s~` loop to its quasi-steady state once its rate exceeds
        /// `qss_ratio * mu^2` (see `tracking`). Default `1e20`, at least
        /// [`MIN_QSS_RATIO`].
        #[serde(default = "default_qss_ratio")]
        qss_ratio: f64,
    },
    /// Section VI adaptive backstepping design for strict-feedback plants.
    AdaptiveBackstepping {
        /// `c_1, ..., c_m > 0`.
        c: Vec<f64>,
        /// `upsilon_2, ..., upsilon_m > 0`.
        upsilon: Vec<f64>,
        /// `sigma > 0` of the adaptive law.
        sigma: f64,
        /// `l > 0`, with `L_q = m + l + 1 - q`.
        l: f64,
        /// `theta_hat(t0)`.
        theta_hat0: f64,
    },
}

fn one() -> f64 {
    1.0
}

fn default_qss_ratio() -> f64 {
    1e20
}

/// The smallest `qss_ratio` accepted. The quasi-steady switch neglects `s~'`, a term of
/// relative size `O(mu^2 / A) <= 1 / qss_ratio` against the loop's restoring term (see
/// `tracking`); it must stay far below `f64` resolution (`f64::EPSILON = 2.2e-16`, half an
/// ulp is `1.1e-16`) for the switch to be invisible in the results: `1 / 1e18 = 1e-18` is
/// about `EPSILON / 220`.
pub const MIN_QSS_RATIO: f64 = 1e18;

/// What is wrong with a controller: the field and the problem.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerProblem {
    /// Field inside `[controller]`.
    pub field: &'static str,
    /// What is wrong.
    pub problem: String,
}

fn problem(field: &'static str, text: impl Into<String>) -> ControllerProblem {
    ControllerProblem {
        field,
        problem: text.into(),
    }
}

/// Whether the companion matrix `Lambda` of `K` (eq. Lambda) is Hurwitz (Routh-Hurwitz on
/// `s^{m-1} + k_{m-1} s^{m-2} + ... + k1`).
pub fn lambda_is_hurwitz(k: &[f64]) -> bool {
    let d = k.len();
    if d == 0 {
        return false;
    }
    // Companion matrix: last row [-k1, ..., -k_{d}].
    let mut a = nalgebra::DMatrix::<f64>::zeros(d, d);
    for i in 0..d.saturating_sub(1) {
        a[(i, i + 1)] = 1.0;
    }
    for (j, kj) in k.iter().enumerate() {
        a[(d - 1, j)] = -kj;
    }
    a.complex_eigenvalues().iter().all(|e| e.re < 0.0)
}

impl Controller {
    /// Check constants against the plant order `m`.
    pub fn validate(&self, order: usize) -> Result<(), ControllerProblem> {
        match self {
            Controller::None => Ok(()),
            Controller::RobustSliding {
                k,
                v,
                psi,
                qss_ratio,
            } => {
                if k.len() + 1 != order {
                    return Err(problem(
                        "k",
                        format!(
                            "needs m - 1 = {} entries for a plant of order {order}",
                            order.saturating_sub(1)
                        ),
                    ));
                }
                if k.iter().any(|x| !x.is_finite()) || !lambda_is_hurwitz(k) {
                    return Err(problem("k", "must be finite and make the companion matrix Lambda Hurwitz (all k > 0 for m = 2)"));
                }
                if !(v.is_finite() && *v > 0.0) {
                    return Err(problem("v", "must be finite and positive"));
                }
                if !psi.is_finite() {
                    return Err(problem("psi", "must be finite"));
                }
                if !(qss_ratio.is_finite() && *qss_ratio >= MIN_QSS_RATIO) {
                    return Err(problem(
                        "qss_ratio",
                        format!(
                            "is {qss_ratio:e}, below {MIN_QSS_RATIO:e}: the quasi-steady switch neglects a term of relative size O(1/qss_ratio), which must stay far below f64 resolution (epsilon = 2.2e-16); use qss_ratio >= {MIN_QSS_RATIO:e} (neglected term <= 1e-18, about epsilon / 220)"
                        ),
                    ));
                }
                Ok(())
            }
            Controller::AdaptiveBackstepping {
                c,
                upsilon,
                sigma,
                l,
                theta_hat0,
            } => {
                if c.len() != order {
                    return Err(problem("c", format!("needs m = {order} entries")));
                }
                if upsilon.len() + 1 != order {
                    return Err(problem(
                        "upsilon",
                        format!("needs m - 1 = {} entries", order.saturating_sub(1)),
                    ));
                }
                if c.iter()
                    .chain(upsilon.iter())
                    .any(|x| !(x.is_finite() && *x > 0.0))
                {
                    return Err(problem("c", "c and upsilon must be finite and positive"));
                }
                if !(sigma.is_finite() && *sigma > 0.0) {
                    return Err(problem("sigma", "must be finite and positive"));
                }
                if !(l.is_finite() && *l > 0.0) {
                    return Err(problem("l", "must be finite and positive"));
                }
                if !theta_hat0.is_finite() {
                    return Err(problem("theta_hat0", "must be finite"));
                }
                Ok(())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hurwitz_check() {
        assert!(lambda_is_hurwitz(&[2.0]));
        assert!(!lambda_is_hurwitz(&[-2.0]));
        assert!(lambda_is_hurwitz(&[2.0, 3.0]));
        assert!(!lambda_is_hurwitz(&[2.0, -3.0]));
        // s^2 + 1 s + 6 with k = [6, 1, ...]: s^3 + 1 s^2 + 1 s + 6 is not Hurwitz (1*1 < 6).
        assert!(!lambda_is_hurwitz(&[6.0, 1.0, 1.0]));
        assert!(lambda_is_hurwitz(&[1.0, 3.0, 3.0]));
    }

    #[test]
    fn validation_names_the_field() {
        let c = Controller::RobustSliding {
            k: vec![2.0, 1.0],
            v: 6.0,
            psi: 1.0,
            qss_ratio: 1e20,
        };
        assert_eq!(c.validate(2).unwrap_err().field, "k");
        let a = Controller::AdaptiveBackstepping {
            c: vec![10.0; 3],
            upsilon: vec![15.0, 20.0],
            sigma: -1.0,
            l: 1.0,
            theta_hat0: 1.0,
        };
        assert_eq!(a.validate(3).unwrap_err().field, "sigma");
    }

    #[test]
    fn a_quasi_steady_ratio_that_f64_would_resolve_is_refused() {
        let with = |q: f64| Controller::RobustSliding {
            k: vec![2.0],
            v: 6.0,
            psi: 1.0,
            qss_ratio: q,
        };
        for q in [1.0, 1e12, 1e17, 9.99e17, f64::NAN, f64::INFINITY] {
            let e = with(q).validate(2).unwrap_err();
            assert_eq!(e.field, "qss_ratio", "{q}");
            assert!(e.problem.contains("O(1/qss_ratio)"), "{}", e.problem);
            assert!(e.problem.contains("2.2e-16"), "{}", e.problem);
        }
        for q in [MIN_QSS_RATIO, 1e20, 1e30] {
            assert!(with(q).validate(2).is_ok(), "{q}");
        }
        assert_eq!(default_qss_ratio(), 1e20);
    }
}
