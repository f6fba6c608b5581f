//! Time-varying gains: `mu(t) = 1/(T + t0 - t)` and the gain-function families.
//!
//! Every gain of the paper is a function of `mu`. [`GainFn`] is the one type for all of them
//! (`alpha`, `alpha_x`, `alpha_s`, `alpha_xi`); it gives the value, the derivative with respect
//! to `mu`, and the log-derivative `delta(mu) = mu^2 g'(mu) / g(mu)` used by Section V.

use serde::{Deserialize, Serialize};

/// The horizon of a run: prescribed time `T` and initial time `t0`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Horizon {
    /// Prescribed-time scale `T > 0`.
    pub big_t: f64,
    /// Initial time `t0`.
    pub t0: f64,
}

impl Horizon {
    /// `mu(t) = 1 / (T + t0 - t)`; infinite at and after the prescribed time.
    pub fn mu(&self, t: f64) -> f64 {
        let left = self.big_t + self.t0 - t;
        if left <= 0.0 {
            f64::INFINITY
        } else {
            1.0 / left
        }
    }

    /// The time at which `mu` takes the value `mu`.
    pub fn t_of_mu(&self, mu: f64) -> f64 {
        self.t0 + self.big_t - 1.0 / mu
    }

    /// `mu(t0) = 1 / T`.
    pub fn mu0(&self) -> f64 {
        1.0 / self.big_t
    }
}

/// A gain function of `mu`, as written in a scenario file (`family = "..."`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "family", rename_all = "kebab-case", deny_unknown_fields)]
pub enum GainFn {
    /// `k mu`.
    Linear {
        /// Coefficient `k > 0`.
        k: f64,
    },
    /// `k mu^p`.
    Power {
        /// Coefficient `k > 0`.
        k: f64,
        /// Exponent `p > 0`.
        p: f64,
    },
    /// `k1 mu exp(k2 mu)`.
    LinearExp {
        /// Coefficient `k1 > 0`.
        k1: f64,
        /// Exponent rate `k2 >= 0`.
        k2: f64,
    },
    /// `c exp(k mu)`: the paper's `alpha_s(mu) = exp(mu)` (not zero at zero, so not class
    /// K-infinity; allowed only where the paper uses it).
    Exp {
        /// Factor `c > 0` (default 1).
        #[serde(default = "one")]
        c: f64,
        /// Rate `k > 0`.
        k: f64,
    },
}

fn one() -> f64 {
    1.0
}

impl GainFn {
    /// Value at `mu`.
    pub fn value(&self, mu: f64) -> f64 {
        match *self {
            GainFn::Linear { k } => k * mu,
            GainFn::Power { k, p } => k * mu.powf(p),
            GainFn::LinearExp { k1, k2 } => k1 * mu * (k2 * mu).exp(),
            GainFn::Exp { c, k } => c * (k * mu).exp(),
        }
    }

    /// Natural logarithm of the value at `mu` (finite where `value` overflows).
    pub fn ln_value(&self, mu: f64) -> f64 {
        match *self {
            GainFn::Linear { k } => k.ln() + mu.ln(),
            GainFn::Power { k, p } => k.ln() + p * mu.ln(),
            GainFn::LinearExp { k1, k2 } => k1.ln() + mu.ln() + k2 * mu,
            GainFn::Exp { c, k } => c.ln() + k * mu,
        }
    }

    /// Derivative with respect to `mu`.
    pub fn derivative(&self, mu: f64) -> f64 {
        match *self {
            GainFn::Linear { k } => k,
            GainFn::Power { k, p } => k * p * mu.powf(p - 1.0),
            GainFn::LinearExp { k1, k2 } => k1 * (1.0 + k2 * mu) * (k2 * mu).exp(),
            GainFn::Exp { c, k } => c * k * (k * mu).exp(),
        }
    }

    /// `delta(mu) = mu^2 g'(mu) / g(mu)`, the paper's `delta_x` / `delta_s`, computed without
    /// forming `g` (so it stays finite where `g` overflows).
    pub fn delta(&self, mu: f64) -> f64 {
        let mu2 = mu * mu;
        match *self {
            GainFn::Linear { .. } => mu,
            GainFn::Power { p, .. } => p * mu,
            GainFn::LinearExp { k2, .. } => mu * (1.0 + k2 * mu),
            GainFn::Exp { k, .. } => k * mu2,
        }
    }

    /// Whether this family is class K-infinity on `mu >= 0` (zero at zero, strictly
    /// increasing, unbounded) given its parameters.
    pub fn is_class_k_infinity(&self) -> bool {
        match *self {
            GainFn::Linear { k } => k > 0.0 && k.is_finite(),
            GainFn::Power { k, p } => k > 0.0 && p > 0.0 && k.is_finite() && p.is_finite(),
            GainFn::LinearExp { k1, k2 } => {
                k1 > 0.0 && k2 >= 0.0 && k1.is_finite() && k2.is_finite()
            }
            GainFn::Exp { .. } => false,
        }
    }

    /// Check the parameters: finite, and positive where the family needs it.
    pub fn check_parameters(&self) -> Result<(), GainError> {
        let ok = match *self {
            GainFn::Linear { k } => k > 0.0 && k.is_finite(),
            GainFn::Power { k, p } => k > 0.0 && p > 0.0 && k.is_finite() && p.is_finite(),
            GainFn::LinearExp { k1, k2 } => {
                k1 > 0.0 && k2 >= 0.0 && k1.is_finite() && k2.is_finite()
            }
            GainFn::Exp { c, k } => c > 0.0 && k > 0.0 && c.is_finite() && k.is_finite(),
        };
        if ok {
            Ok(())
        } else {
            Err(GainError::Parameters(self.describe()))
        }
    }

    /// A human-readable formula, e.g. `10 mu^1.5`.
    pub fn describe(&self) -> String {
        match *self {
            GainFn::Linear { k } => format!("{k} mu"),
            GainFn::Power { k, p } => format!("{k} mu^{p}"),
            GainFn::LinearExp { k1, k2 } => format!("{k1} mu exp({k2} mu)"),
            GainFn::Exp { c, k } => {
                if c == 1.0 {
                    format!("exp({k} mu)")
                } else {
                    format!("{c} exp({k} mu)")
                }
            }
        }
    }
}

/// A gain function that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GainError {
    /// A parameter is not finite, or not positive where the family needs it.
    #[error("gain function {0} needs finite positive parameters")]
    Parameters(String),
}

#[cfg(test)]
mod tests {
    use super::*;

    fn families() -> Vec<GainFn> {
        vec![
            GainFn::Linear { k: 10.0 },
            GainFn::Power { k: 10.0, p: 1.5 },
            GainFn::LinearExp { k1: 2.0, k2: 0.3 },
            GainFn::Exp { c: 1.0, k: 1.0 },
        ]
    }

    #[test]
    fn derivative_matches_finite_difference() {
        for g in families() {
            for &mu in &[0.5, 1.0, 3.0, 10.0] {
                let h = 1e-6 * mu;
                let fd = (g.value(mu + h) - g.value(mu - h)) / (2.0 * h);
                let d = g.derivative(mu);
                assert!((fd - d).abs() <= 1e-6 * d.abs().max(1.0), "{g:?} at {mu}");
                let delta = mu * mu * d / g.value(mu);
                assert!((delta - g.delta(mu)).abs() <= 1e-12 * delta.abs());
                assert!(
                    (g.ln_value(mu) - g.value(mu).ln()).abs()
                        <= 1e-12 * g.ln_value(mu).abs().max(1.0)
                );
            }
        }
    }

    #[test]
    fn mu_is_the_inverse_time_to_go() {
        let h = Horizon {
            big_t: 2.0,
            t0: 1.0,
        };
        assert_eq!(h.mu(1.0), 0.5);
        assert_eq!(h.mu(2.5), 2.0);
        assert!(h.mu(3.0).is_infinite());
        assert!((h.t_of_mu(h.mu(2.9)) - 2.9).abs() < 1e-14);
    }

    #[test]
    fn class_k_infinity_and_parameters() {
        assert!(GainFn::Linear { k: 1.0 }.is_class_k_infinity());
        assert!(!GainFn::Exp { c: 1.0, k: 1.0 }.is_class_k_infinity());
        assert!(GainFn::Linear { k: -1.0 }.check_parameters().is_err());
        assert!(GainFn::Power { k: 1.0, p: 0.0 }.check_parameters().is_err());
        assert!(GainFn::Power {
            k: 1.0,
            p: f64::NAN
        }
        .check_parameters()
        .is_err());
        let parsed: GainFn = toml::from_str("family = \"power\"\nk = 10.0\np = 1.5").unwrap();
        assert_eq!(parsed, GainFn::Power { k: 10.0, p: 1.5 });
    }
}
