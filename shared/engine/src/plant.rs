//! Agent plants: the physics each agent simulates privately.
//!
//! - [`Plant::None`]: no plant, the output is the generator's `varpi` (plus the formation offset).
//! - [`Plant::Chain`]: chain integrator of order `m`, `x_m' = u + d(t)` with an optional bounded
//!   disturbance (Section V).
//! - [`Plant::EulerLagrange2Link`]: the 2-link arm of Example 1, `x1' = x2`,
//!   `x2' = M(x1)^{-1} (u + d(t) - C(x1, x2) x2 - G(x1))`, with `M`, `C`, `G` exactly as printed
//!   and an optional bounded disturbance torque `d` (none in the paper's example).
//! - [`Plant::StrictFeedback`]: `x1' = x2`, `x_q' = x_{q+1} + theta x_q`, `x_m' = u + theta x_m`
//!   (Section VI with `phi_q(x) = x`).

use serde::{Deserialize, Serialize};

/// A bounded sinusoidal disturbance `d(t) = amplitude * sin(frequency t + phase)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Disturbance {
    /// Per-component amplitude.
    pub amplitude: Vec<f64>,
    /// Angular frequency (rad per time unit).
    pub frequency: f64,
    /// Phase (rad).
    #[serde(default)]
    pub phase: f64,
}

impl Disturbance {
    /// `d(t)` component `i`.
    pub fn at(&self, t: f64, i: usize) -> f64 {
        self.amplitude[i] * (self.frequency * t + self.phase).sin()
    }
}

/// A plant model, as written in a private agent file (`model = "..."`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Plant {
    /// No plant: the output is `varpi` plus the objective's output offset.
    None,
    /// Chain integrator of order `x0.len()` with an optional disturbance.
    Chain {
        /// Initial state, one block of the problem dimension per derivative order.
        x0: Vec<Vec<f64>>,
        /// Optional bounded disturbance on the last derivative.
        #[serde(default)]
        disturbance: Option<Disturbance>,
    },
    /// The paper's 2-link Euler-Lagrange arm (dimension 2, order 2).
    #[serde(rename = "euler-lagrange-2link")]
    EulerLagrange2Link {
        /// `theta_1 .. theta_6`.
        theta: [f64; 6],
        /// Gravity.
        g: f64,
        /// Initial state `[x1, x2]`.
        x0: Vec<Vec<f64>>,
        /// Optional bounded disturbance torque: `M x2' = u + d(t) - C x2 - G`.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        disturbance: Option<Disturbance>,
    },
    /// Strict-feedback plant of order `x0.len()` with unknown parameter `theta`.
    StrictFeedback {
        /// The true parameter `theta` (unknown to the controller).
        theta: f64,
        /// Initial state, one block per order.
        x0: Vec<Vec<f64>>,
    },
}

/// What is wrong with a plant: the field and the problem.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantProblem {
    /// Field inside `[plant]`.
    pub field: &'static str,
    /// What is wrong.
    pub problem: String,
}

impl Plant {
    /// Order `m` of the chain (number of state blocks); 0 for no plant.
    pub fn order(&self) -> usize {
        match self {
            Plant::None => 0,
            Plant::Chain { x0, .. }
            | Plant::EulerLagrange2Link { x0, .. }
            | Plant::StrictFeedback { x0, .. } => x0.len(),
        }
    }

    /// Initial state blocks.
    pub fn x0(&self) -> &[Vec<f64>] {
        match self {
            Plant::None => &[],
            Plant::Chain { x0, .. }
            | Plant::EulerLagrange2Link { x0, .. }
            | Plant::StrictFeedback { x0, .. } => x0,
        }
    }

    /// Check dimensions and finiteness against the problem dimension `n`.
    pub fn validate(&self, n: usize) -> Result<(), PlantProblem> {
        let x0 = self.x0();
        if !matches!(self, Plant::None) {
            if x0.len() < 2 {
                return Err(PlantProblem {
                    field: "x0",
                    problem: "needs at least two blocks (relative degree >= 2)".into(),
                });
            }
            for (q, block) in x0.iter().enumerate() {
                if block.len() != n {
                    return Err(PlantProblem {
                        field: "x0",
                        problem: format!(
                            "block {q} has length {}, expected the dimension {n}",
                            block.len()
                        ),
                    });
                }
                if block.iter().any(|x| !x.is_finite()) {
                    return Err(PlantProblem {
                        field: "x0",
                        problem: format!("block {q} has a non-finite entry"),
                    });
                }
            }
        }
        match self {
            Plant::EulerLagrange2Link {
                theta,
                g,
                x0,
                disturbance,
            } => {
                if n != 2 || x0.len() != 2 {
                    return Err(PlantProblem {
                        field: "x0",
                        problem: "the 2-link arm needs dimension 2 and order 2".into(),
                    });
                }
                if theta.iter().any(|x| !x.is_finite()) || !g.is_finite() {
                    return Err(PlantProblem {
                        field: "theta",
                        problem: "must be finite".into(),
                    });
                }
                let worst = (theta[0] + theta[1] - 2.0 * theta[2].abs()) * theta[3]
                    - (theta[1] + theta[2].abs()).powi(2);
                if theta[3] <= 0.0 || worst <= 0.0 {
                    return Err(PlantProblem {
                        field: "theta",
                        problem: "the inertia matrix M(x1) is not positive definite for every x1"
                            .into(),
                    });
                }
                check_disturbance(disturbance.as_ref(), n)
            }
            Plant::Chain { disturbance, .. } => check_disturbance(disturbance.as_ref(), n),
            Plant::StrictFeedback { theta, .. } if !theta.is_finite() => Err(PlantProblem {
                field: "theta",
                problem: "must be finite".into(),
            }),
            _ => Ok(()),
        }
    }
}

/// The arm's matrices at `x1` (positions) and `x2` (velocities).
pub struct ArmMatrices {
    /// Inertia `M(x1)` (symmetric): `[m11, m12, m22]`.
    pub m: [f64; 3],
    /// Coriolis term `C(x1, x2) x2`.
    pub c_x2: [f64; 2],
    /// Gravity `G(x1)`.
    pub g: [f64; 2],
}

/// `M`, `C x2` and `G` of the 2-link arm, exactly as printed in Example 1.
pub fn arm_matrices(theta: &[f64; 6], g: f64, x1: &[f64], x2: &[f64]) -> ArmMatrices {
    let (c2, s2) = (x1[1].cos(), x1[1].sin());
    let m11 = theta[0] + theta[1] + 2.0 * theta[2] * c2;
    let m12 = theta[1] + theta[2] * c2;
    let m22 = theta[3];
    let c11 = -theta[2] * s2 * x2[0];
    let c12 = -2.0 * theta[2] * s2 * x2[0];
    let c22 = theta[2] * s2 * x2[1];
    let c_x2 = [c11 * x2[0] + c12 * x2[1], c22 * x2[1]];
    let g1 = theta[4] * g * x1[0].cos() + theta[5] * g * (x1[0] + x1[1]).cos();
    let g2 = theta[5] * g * (x1[0] + x1[1]).cos();
    ArmMatrices {
        m: [m11, m12, m22],
        c_x2,
        g: [g1, g2],
    }
}

impl ArmMatrices {
    /// `M^{-1} w`.
    pub fn solve(&self, w: [f64; 2]) -> [f64; 2] {
        let [a, b, d] = self.m;
        let det = a * d - b * b;
        [(d * w[0] - b * w[1]) / det, (a * w[1] - b * w[0]) / det]
    }

    /// `M w`.
    pub fn apply(&self, w: [f64; 2]) -> [f64; 2] {
        let [a, b, d] = self.m;
        [a * w[0] + b * w[1], b * w[0] + d * w[1]]
    }

    /// Smallest eigenvalue of `M^{-1}`, i.e. `1 / lambda_max(M)`.
    pub fn min_input_gain(&self) -> f64 {
        let [a, b, d] = self.m;
        let mean = 0.5 * (a + d);
        let rad = (0.25 * (a - d).powi(2) + b * b).sqrt();
        1.0 / (mean + rad)
    }
}

/// A disturbance must have `n` finite amplitudes and a finite frequency and phase.
fn check_disturbance(d: Option<&Disturbance>, n: usize) -> Result<(), PlantProblem> {
    let Some(d) = d else { return Ok(()) };
    if d.amplitude.len() != n
        || d.amplitude.iter().any(|a| !a.is_finite())
        || !d.frequency.is_finite()
        || !d.phase.is_finite()
    {
        return Err(PlantProblem {
            field: "disturbance",
            problem: format!("amplitude must have {n} finite entries; frequency and phase finite"),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arm_matrices_at_a_hand_checked_state() {
        let theta = [7.0, 0.96, 1.2, 5.96, 2.0, 1.2];
        let a = arm_matrices(&theta, 9.8, &[0.0, 0.0], &[1.0, 1.0]);
        // cos 0 = 1, sin 0 = 0.
        assert_eq!(a.m, [7.0 + 0.96 + 2.4, 0.96 + 1.2, 5.96]);
        assert_eq!(a.c_x2, [0.0, 0.0]);
        assert!((a.g[0] - (2.0 * 9.8 + 1.2 * 9.8)).abs() < 1e-12);
        assert!((a.g[1] - 1.2 * 9.8).abs() < 1e-12);
        let w = [0.3, -0.7];
        let back = a.apply(a.solve(w));
        assert!((back[0] - w[0]).abs() < 1e-14 && (back[1] - w[1]).abs() < 1e-14);
        let half_pi = std::f64::consts::FRAC_PI_2;
        let b = arm_matrices(&theta, 9.8, &[0.0, half_pi], &[2.0, 3.0]);
        // sin = 1: C x2 = [-1.2*2*2 - 2*1.2*2*3, 1.2*3*3].
        assert!((b.c_x2[0] - (-4.8 - 14.4)).abs() < 1e-12);
        assert!((b.c_x2[1] - 10.8).abs() < 1e-12);
    }

    #[test]
    fn validation_catches_dimension_and_inertia_problems() {
        let bad = Plant::EulerLagrange2Link {
            theta: [1.0, 1.0, 5.0, 1.0, 1.0, 1.0],
            g: 9.8,
            x0: vec![vec![0.0; 2]; 2],
            disturbance: None,
        };
        assert_eq!(bad.validate(2).unwrap_err().field, "theta");
        let short = Plant::Chain {
            x0: vec![vec![0.0; 2]],
            disturbance: None,
        };
        assert_eq!(short.validate(2).unwrap_err().field, "x0");
        let wrong = Plant::StrictFeedback {
            theta: 1.0,
            x0: vec![vec![0.0; 3]; 3],
        };
        assert!(wrong.validate(2).unwrap_err().problem.contains("dimension"));
    }
}
