//! Local objectives `f_i` with value, gradient and Hessian, for any dimension `m >= 1`.
//!
//! Each family is strongly convex by construction once its matrices are checked positive
//! definite ([`Objective::validate`]). The data here is private to its agent: it never leaves
//! the agent process except through `grad f_i` inside the agent's own generator update.
//!
//! The formula families are written in the private file itself; the data families
//! (`least-squares`, `logistic`) hold the agent's samples ([`DataFit`]), which the file layer
//! reads from the data file that the private file names.

use crate::data_fit::DataFit;
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// A local objective, as written in a private agent file (`family = "..."`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "family", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Objective {
    /// `(z - b)' A (z - b)` with symmetric positive-definite `A`.
    Quadratic {
        /// Symmetric positive-definite matrix, as rows.
        a: Vec<Vec<f64>>,
        /// Minimiser of this agent's objective.
        b: Vec<f64>,
    },
    /// Example 1's heat-source/formation objective
    /// `iota1 ||z + omega - d*||^2 + iota2 ||z + omega - y(t0)||^2`.
    Formation {
        /// Weight of the distance to the heat source.
        iota1: f64,
        /// Weight of the displacement from the initial position.
        iota2: f64,
        /// Heat-source position `d*`.
        source: Vec<f64>,
        /// Formation offset `omega_i`.
        offset: Vec<f64>,
        /// The robot's initial position `y_i(t0)`. Left out of a private file, it is the
        /// plant's `x0[0]` (the file layer fills it in and refuses a written value that
        /// differs from `x0[0]`).
        #[serde(default)]
        initial_output: Vec<f64>,
    },
    /// Example 2's `exp((z - zd2)' P (z - zd2)) + (z - zd1)' Q (z - zd1) + delta`.
    ExpQuadratic {
        /// Symmetric positive-definite `P`, as rows.
        p: Vec<Vec<f64>>,
        /// Centre of the exponential term.
        zd2: Vec<f64>,
        /// Symmetric positive-definite `Q`, as rows.
        q: Vec<Vec<f64>>,
        /// Centre of the quadratic term.
        zd1: Vec<f64>,
        /// Constant offset.
        #[serde(default)]
        delta: f64,
    },
    /// `1/2 ||X z - y||^2 + lambda/2 ||z||^2` on the agent's samples. Not written in TOML:
    /// the file layer builds it from the data file a private file names.
    #[serde(skip)]
    LeastSquares(DataFit),
    /// `sum_k log(1 + exp(-l_k x_k' z)) + lambda/2 ||z||^2` with labels in `{-1, 1}`. Not
    /// written in TOML, like [`Objective::LeastSquares`].
    #[serde(skip)]
    Logistic(DataFit),
}

/// What is wrong with an objective: the field and the problem.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectiveProblem {
    /// Field inside `[objective]`, e.g. `a` or `b`.
    pub field: &'static str,
    /// What is wrong.
    pub problem: String,
}

fn matrix(rows: &[Vec<f64>]) -> DMatrix<f64> {
    let n = rows.len();
    DMatrix::from_fn(n, n, |i, j| rows[i][j])
}

fn quad_form(m: &[Vec<f64>], v: &[f64]) -> f64 {
    let mut acc = 0.0;
    for (i, row) in m.iter().enumerate() {
        for (j, mij) in row.iter().enumerate() {
            acc += v[i] * mij * v[j];
        }
    }
    acc
}

/// `out += scale * M v`.
fn add_mat_vec(m: &[Vec<f64>], v: &[f64], scale: f64, out: &mut [f64]) {
    for (o, row) in out.iter_mut().zip(m) {
        let mut acc = 0.0;
        for (mij, vj) in row.iter().zip(v) {
            acc += mij * vj;
        }
        *o += scale * acc;
    }
}

fn check_vector(field: &'static str, v: &[f64], m: usize) -> Result<(), ObjectiveProblem> {
    if v.len() != m {
        return Err(ObjectiveProblem {
            field,
            problem: format!("has length {}, expected the dimension {m}", v.len()),
        });
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(ObjectiveProblem {
            field,
            problem: format!("entry {i} is not finite"),
        });
    }
    Ok(())
}

/// Check that `rows` is an `m x m` symmetric positive-definite matrix; returns its extreme
/// eigenvalues.
pub fn check_spd(
    field: &'static str,
    rows: &[Vec<f64>],
    m: usize,
) -> Result<(f64, f64), ObjectiveProblem> {
    if rows.len() != m || rows.iter().any(|r| r.len() != m) {
        return Err(ObjectiveProblem {
            field,
            problem: format!("must be a {m}x{m} matrix (the problem dimension)"),
        });
    }
    for (i, row) in rows.iter().enumerate() {
        for (j, x) in row.iter().enumerate() {
            if !x.is_finite() {
                return Err(ObjectiveProblem {
                    field,
                    problem: format!("entry [{i}][{j}] is not finite"),
                });
            }
            let xt = rows[j][i];
            if (x - xt).abs() > 1e-12 * x.abs().max(xt.abs()).max(1.0) {
                return Err(ObjectiveProblem {
                    field,
                    problem: format!("is not symmetric: [{i}][{j}] = {x} but [{j}][{i}] = {xt}"),
                });
            }
        }
    }
    let eig = nalgebra::SymmetricEigen::new(matrix(rows)).eigenvalues;
    let lo = eig.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = eig.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    if lo <= 0.0 {
        return Err(ObjectiveProblem {
            field,
            problem: format!("is not positive definite (smallest eigenvalue {lo:e}): the objective would not be strongly convex"),
        });
    }
    Ok((lo, hi))
}

impl Objective {
    /// Check dimensions, finiteness and positive definiteness against the problem dimension.
    pub fn validate(&self, m: usize) -> Result<(), ObjectiveProblem> {
        match self {
            Objective::Quadratic { a, b } => {
                check_spd("a", a, m)?;
                check_vector("b", b, m)
            }
            Objective::Formation {
                iota1,
                iota2,
                source,
                offset,
                initial_output,
            } => {
                if !(iota1.is_finite() && iota2.is_finite() && *iota1 >= 0.0 && *iota2 >= 0.0) {
                    return Err(ObjectiveProblem {
                        field: "iota1",
                        problem: "iota1 and iota2 must be finite and non-negative".into(),
                    });
                }
                if iota1 + iota2 <= 0.0 {
                    return Err(ObjectiveProblem {
                        field: "iota1",
                        problem: "iota1 + iota2 must be positive for strong convexity".into(),
                    });
                }
                check_vector("source", source, m)?;
                check_vector("offset", offset, m)?;
                check_vector("initial_output", initial_output, m)
            }
            Objective::ExpQuadratic {
                p,
                zd2,
                q,
                zd1,
                delta,
            } => {
                check_spd("p", p, m)?;
                check_vector("zd2", zd2, m)?;
                check_spd("q", q, m)?;
                check_vector("zd1", zd1, m)?;
                if !delta.is_finite() {
                    return Err(ObjectiveProblem {
                        field: "delta",
                        problem: "is not finite".into(),
                    });
                }
                Ok(())
            }
            Objective::LeastSquares(fit) => fit.validate_least_squares(m).map_err(data_problem),
            Objective::Logistic(fit) => fit.validate_logistic(m).map_err(data_problem),
        }
    }

    /// Dimension `m` of the decision variable.
    pub fn dim(&self) -> usize {
        match self {
            Objective::Quadratic { b, .. } => b.len(),
            Objective::Formation { offset, .. } => offset.len(),
            Objective::ExpQuadratic { zd1, .. } => zd1.len(),
            Objective::LeastSquares(fit) | Objective::Logistic(fit) => fit.dim(),
        }
    }

    /// The formation offset the agent's output adds to the common decision variable
    /// (zero except for the formation family).
    pub fn output_offset(&self) -> Vec<f64> {
        match self {
            Objective::Formation { offset, .. } => offset.clone(),
            _ => vec![0.0; self.dim()],
        }
    }

    /// `f(z)`.
    pub fn value(&self, z: &[f64]) -> f64 {
        match self {
            Objective::Quadratic { a, b } => {
                let d: Vec<f64> = z.iter().zip(b).map(|(z, b)| z - b).collect();
                quad_form(a, &d)
            }
            Objective::Formation {
                iota1,
                iota2,
                source,
                offset,
                initial_output,
            } => {
                let mut acc = 0.0;
                for i in 0..z.len() {
                    let w = z[i] + offset[i];
                    acc +=
                        iota1 * (w - source[i]).powi(2) + iota2 * (w - initial_output[i]).powi(2);
                }
                acc
            }
            Objective::ExpQuadratic {
                p,
                zd2,
                q,
                zd1,
                delta,
            } => {
                let d2: Vec<f64> = z.iter().zip(zd2).map(|(z, c)| z - c).collect();
                let d1: Vec<f64> = z.iter().zip(zd1).map(|(z, c)| z - c).collect();
                quad_form(p, &d2).exp() + quad_form(q, &d1) + delta
            }
            Objective::LeastSquares(fit) => fit.least_squares_value(z),
            Objective::Logistic(fit) => fit.logistic_value(z),
        }
    }

    /// `grad f(z)`, written into `out`.
    pub fn gradient(&self, z: &[f64], out: &mut [f64]) {
        out.iter_mut().for_each(|o| *o = 0.0);
        match self {
            Objective::Quadratic { a, b } => {
                let d: Vec<f64> = z.iter().zip(b).map(|(z, b)| z - b).collect();
                // A symmetric: grad = 2 A (z - b).
                add_mat_vec(a, &d, 2.0, out);
            }
            Objective::Formation {
                iota1,
                iota2,
                source,
                offset,
                initial_output,
            } => {
                for i in 0..z.len() {
                    let w = z[i] + offset[i];
                    out[i] = 2.0 * iota1 * (w - source[i]) + 2.0 * iota2 * (w - initial_output[i]);
                }
            }
            Objective::ExpQuadratic { p, zd2, q, zd1, .. } => {
                let d2: Vec<f64> = z.iter().zip(zd2).map(|(z, c)| z - c).collect();
                let d1: Vec<f64> = z.iter().zip(zd1).map(|(z, c)| z - c).collect();
                let e = quad_form(p, &d2).exp();
                add_mat_vec(p, &d2, 2.0 * e, out);
                add_mat_vec(q, &d1, 2.0, out);
            }
            Objective::LeastSquares(fit) => fit.least_squares_gradient(z, out),
            Objective::Logistic(fit) => fit.logistic_gradient(z, out),
        }
    }

    /// Hessian of `f` at `z`.
    pub fn hessian(&self, z: &[f64]) -> DMatrix<f64> {
        let m = z.len();
        match self {
            Objective::Quadratic { a, .. } => matrix(a) * 2.0,
            Objective::Formation { iota1, iota2, .. } => {
                DMatrix::identity(m, m) * (2.0 * (iota1 + iota2))
            }
            Objective::ExpQuadratic { p, zd2, q, .. } => {
                let pm = matrix(p);
                let d2 = DVector::from_iterator(m, z.iter().zip(zd2).map(|(z, c)| z - c));
                let e = (d2.dot(&(&pm * &d2))).exp();
                let pd = &pm * &d2;
                (&pm * 2.0 + &pd * pd.transpose() * 4.0) * e + matrix(q) * 2.0
            }
            Objective::LeastSquares(fit) => fit.least_squares_hessian(),
            Objective::Logistic(fit) => fit.logistic_hessian(z),
        }
    }

    /// A lower bound on the strong-convexity constant `rho_c` valid everywhere.
    pub fn strong_convexity(&self) -> f64 {
        let m = self.dim();
        match self {
            Objective::Quadratic { a, .. } => {
                2.0 * check_spd("a", a, m).map(|e| e.0).unwrap_or(0.0)
            }
            Objective::Formation { iota1, iota2, .. } => 2.0 * (iota1 + iota2),
            Objective::ExpQuadratic { p, q, .. } => {
                // Hessian >= 2 e^{q(z)} P + 2 Q >= 2 P + 2 Q since the exponent is >= 0.
                2.0 * (check_spd("p", p, m).map(|e| e.0).unwrap_or(0.0)
                    + check_spd("q", q, m).map(|e| e.0).unwrap_or(0.0))
            }
            Objective::LeastSquares(fit) => fit.least_squares_rho(),
            Objective::Logistic(fit) => fit.logistic_rho(),
        }
    }

    /// The Lipschitz constant `varrho_c` of the gradient over the ball of `radius` around
    /// `centre` (exact for quadratic families, a global bound for the data families; sampled
    /// Hessian norms for the exponential family, which has no global constant).
    pub fn lipschitz_near(&self, centre: &[f64], radius: f64) -> f64 {
        let m = self.dim();
        match self {
            Objective::Quadratic { a, .. } => {
                2.0 * check_spd("a", a, m).map(|e| e.1).unwrap_or(f64::INFINITY)
            }
            Objective::Formation { iota1, iota2, .. } => 2.0 * (iota1 + iota2),
            Objective::ExpQuadratic { .. } => {
                let mut worst: f64 = 0.0;
                let mut point = centre.to_vec();
                for axis in 0..m {
                    for &sign in &[-1.0, -0.5, 0.0, 0.5, 1.0] {
                        point.copy_from_slice(centre);
                        point[axis] += sign * radius;
                        let h = self.hessian(&point);
                        let norm = nalgebra::SymmetricEigen::new(h).eigenvalues.amax();
                        worst = worst.max(norm);
                    }
                }
                worst
            }
            Objective::LeastSquares(fit) => fit.least_squares_varrho(),
            Objective::Logistic(fit) => fit.logistic_varrho(),
        }
    }

    /// Whether the Hessian is the same everywhere (quadratic, formation, least squares).
    pub fn has_constant_hessian(&self) -> bool {
        !matches!(
            self,
            Objective::ExpQuadratic { .. } | Objective::Logistic(_)
        )
    }

    /// The agent's samples, for the data families.
    pub fn data(&self) -> Option<&DataFit> {
        match self {
            Objective::LeastSquares(fit) | Objective::Logistic(fit) => Some(fit),
            _ => None,
        }
    }
}

fn data_problem(p: crate::data_fit::DataProblem) -> ObjectiveProblem {
    ObjectiveProblem {
        field: p.field,
        problem: p.problem,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn samples() -> Vec<Objective> {
        vec![
            Objective::Quadratic {
                a: vec![
                    vec![2.0, 0.3, 0.0],
                    vec![0.3, 1.0, 0.1],
                    vec![0.0, 0.1, 0.5],
                ],
                b: vec![1.0, -2.0, 0.5],
            },
            Objective::Formation {
                iota1: 0.5,
                iota2: 0.1,
                source: vec![0.0, 0.0],
                offset: vec![0.5, 0.8],
                initial_output: vec![2.0, 2.0],
            },
            Objective::ExpQuadratic {
                p: vec![vec![1.1, 0.05], vec![0.05, 0.9]],
                zd2: vec![0.5, 0.5],
                q: vec![vec![1.0, 0.05], vec![0.05, 1.2]],
                zd1: vec![1.0, 1.0],
                delta: 1.0,
            },
        ]
    }

    #[test]
    fn gradients_match_finite_differences() {
        for f in samples() {
            f.validate(f.dim()).unwrap();
            let m = f.dim();
            let z: Vec<f64> = (0..m).map(|i| 0.3 + 0.2 * i as f64).collect();
            let mut g = vec![0.0; m];
            f.gradient(&z, &mut g);
            for i in 0..m {
                let h = 1e-6;
                let mut zp = z.clone();
                let mut zm = z.clone();
                zp[i] += h;
                zm[i] -= h;
                let fd = (f.value(&zp) - f.value(&zm)) / (2.0 * h);
                assert!(
                    (fd - g[i]).abs() <= 1e-7 * g[i].abs().max(1.0),
                    "{f:?} {i}: {fd} vs {}",
                    g[i]
                );
            }
            let hess = f.hessian(&z);
            for i in 0..m {
                let h = 1e-6;
                let mut zp = z.clone();
                let mut zm = z.clone();
                zp[i] += h;
                zm[i] -= h;
                let (mut gp, mut gm) = (vec![0.0; m], vec![0.0; m]);
                f.gradient(&zp, &mut gp);
                f.gradient(&zm, &mut gm);
                for j in 0..m {
                    let fd = (gp[j] - gm[j]) / (2.0 * h);
                    assert!((fd - hess[(j, i)]).abs() <= 1e-6 * fd.abs().max(1.0));
                }
            }
        }
    }

    #[test]
    fn validation_rejects_bad_matrices() {
        let not_pd = Objective::Quadratic {
            a: vec![vec![1.0, 2.0], vec![2.0, 1.0]],
            b: vec![0.0, 0.0],
        };
        let e = not_pd.validate(2).unwrap_err();
        assert_eq!(e.field, "a");
        assert!(e.problem.contains("positive definite"));
        let asym = Objective::Quadratic {
            a: vec![vec![1.0, 0.2], vec![0.0, 1.0]],
            b: vec![0.0, 0.0],
        };
        assert!(asym.validate(2).unwrap_err().problem.contains("symmetric"));
        let wrong_dim = Objective::Quadratic {
            a: vec![vec![1.0]],
            b: vec![0.0],
        };
        assert!(wrong_dim.validate(2).is_err());
        let nan_b = Objective::Quadratic {
            a: vec![vec![1.0]],
            b: vec![f64::NAN],
        };
        assert_eq!(nan_b.validate(1).unwrap_err().field, "b");
        let unknown: Result<Objective, _> = toml::from_str("family = \"cubic\"\nb = [1.0]");
        assert!(unknown.is_err());
    }

    #[test]
    fn strong_convexity_bounds_the_hessian() {
        for f in samples() {
            let m = f.dim();
            let z = vec![0.1; m];
            let eig = nalgebra::SymmetricEigen::new(f.hessian(&z)).eigenvalues;
            assert!(eig.min() >= f.strong_convexity() - 1e-12);
        }
    }
}
