//! Objectives fitted to one agent's private samples: regularised least squares and logistic
//! regression on an in-memory design matrix.
//!
//! `X` has one row per sample (an intercept, if any, is already one of its columns), `y` one
//! target per sample. Least squares is `1/2 ||X z - y||^2 + lambda/2 ||z||^2`; logistic
//! regression is `sum_k log(1 + exp(-l_k x_k' z)) + lambda/2 ||z||^2` with labels `l_k` in
//! `{-1, 1}`. The logistic terms are evaluated in forms that neither overflow nor lose
//! precision at large margins ([`softplus`], [`sigmoid`], [`sigmoid_slope`]). Reading the
//! samples from a file is the file layer's job; nothing here does I/O.

use nalgebra::{DMatrix, SymmetricEigen};

/// One agent's samples and its ridge weight.
#[derive(Debug, Clone, PartialEq)]
pub struct DataFit {
    /// The design matrix `X`: one row per sample, one column per coordinate of `z`.
    pub features: DMatrix<f64>,
    /// The targets `y` (least squares) or the labels in `{-1, 1}` (logistic regression), one
    /// per row of `features`.
    pub targets: Vec<f64>,
    /// The ridge weight `lambda >= 0`.
    pub lambda: f64,
}

/// What is wrong with a data objective (see [`crate::objective::ObjectiveProblem`]).
#[derive(Debug, Clone, PartialEq)]
pub struct DataProblem {
    /// The field: `data` for the samples, `lambda` for the ridge weight.
    pub field: &'static str,
    /// What is wrong.
    pub problem: String,
}

/// `log(1 + exp(t))`, exact to rounding for every finite `t` (no overflow for large `t`, no
/// cancellation for very negative `t`).
pub fn softplus(t: f64) -> f64 {
    t.max(0.0) + (-t.abs()).exp().ln_1p()
}

/// `1 / (1 + exp(-t))`, without overflow for any `t`.
pub fn sigmoid(t: f64) -> f64 {
    if t >= 0.0 {
        1.0 / (1.0 + (-t).exp())
    } else {
        let e = t.exp();
        e / (1.0 + e)
    }
}

/// `sigmoid(t) sigmoid(-t)`, the slope of the sigmoid, without cancellation at large `|t|`.
pub fn sigmoid_slope(t: f64) -> f64 {
    let e = (-t.abs()).exp();
    e / ((1.0 + e) * (1.0 + e))
}

fn dot_row(x: &DMatrix<f64>, k: usize, z: &[f64]) -> f64 {
    let mut acc = 0.0;
    for (c, zc) in z.iter().enumerate() {
        acc += x[(k, c)] * zc;
    }
    acc
}

fn half_norm2(z: &[f64]) -> f64 {
    0.5 * z.iter().map(|v| v * v).sum::<f64>()
}

impl DataFit {
    /// Number of samples.
    pub fn samples(&self) -> usize {
        self.features.nrows()
    }

    /// Dimension of `z` (the number of columns of `X`).
    pub fn dim(&self) -> usize {
        self.features.ncols()
    }

    /// `X'X`, the Gram matrix of the samples.
    pub fn gram(&self) -> DMatrix<f64> {
        self.features.transpose() * &self.features
    }

    /// Smallest and largest eigenvalue of `X'X` (both 0 without samples).
    pub fn gram_spectrum(&self) -> (f64, f64) {
        if self.samples() == 0 {
            return (0.0, 0.0);
        }
        let eig = SymmetricEigen::new(self.gram()).eigenvalues;
        (eig.min().max(0.0), eig.max().max(0.0))
    }

    /// Checks shared by both families: shape, finite entries, `lambda`.
    fn check_common(&self, m: usize) -> Result<(), DataProblem> {
        let problem = |field, problem: String| Err(DataProblem { field, problem });
        if self.dim() != m {
            return problem(
                "data",
                format!(
                    "has {} columns (features and intercept), expected the dimension {m}",
                    self.dim()
                ),
            );
        }
        if self.targets.len() != self.samples() {
            return problem(
                "data",
                format!(
                    "has {} targets for {} samples",
                    self.targets.len(),
                    self.samples()
                ),
            );
        }
        if let Some(i) = self.features.iter().position(|x| !x.is_finite()) {
            let (r, c) = (i % self.samples(), i / self.samples());
            return problem("data", format!("sample {r}, column {c} is not finite"));
        }
        if let Some(r) = self.targets.iter().position(|x| !x.is_finite()) {
            return problem("data", format!("target {r} is not finite"));
        }
        if !(self.lambda.is_finite() && self.lambda >= 0.0) {
            return problem(
                "lambda",
                format!("must be finite and >= 0, got {}", self.lambda),
            );
        }
        Ok(())
    }

    /// Validate as least squares: `lambda = 0` needs `X'X` positive definite.
    pub fn validate_least_squares(&self, m: usize) -> Result<(), DataProblem> {
        self.check_common(m)?;
        if self.lambda == 0.0 {
            let (lo, hi) = self.gram_spectrum();
            if lo <= 1e-12 * hi.max(f64::MIN_POSITIVE) {
                return Err(DataProblem {
                    field: "lambda",
                    problem: format!(
                        "is 0 but the data alone are not strongly convex (X'X is singular: smallest eigenvalue {lo:e}, largest {hi:e}); use lambda > 0"
                    ),
                });
            }
        }
        Ok(())
    }

    /// Validate as logistic regression: labels in `{-1, 1}` and `lambda > 0` (the logistic
    /// loss alone is never strongly convex: its curvature vanishes at large margins).
    pub fn validate_logistic(&self, m: usize) -> Result<(), DataProblem> {
        self.check_common(m)?;
        if let Some(r) = self.targets.iter().position(|&l| l != 1.0 && l != -1.0) {
            return Err(DataProblem {
                field: "data",
                problem: format!("label {r} is {}, not -1 or 1", self.targets[r]),
            });
        }
        if self.lambda <= 0.0 {
            return Err(DataProblem {
                field: "lambda",
                problem: format!(
                    "is {} but the logistic loss alone is not strongly convex (its curvature vanishes at large margins); use lambda > 0",
                    self.lambda
                ),
            });
        }
        Ok(())
    }

    /// Least squares `1/2 ||X z - y||^2 + lambda/2 ||z||^2`.
    pub fn least_squares_value(&self, z: &[f64]) -> f64 {
        let mut acc = 0.0;
        for k in 0..self.samples() {
            let r = dot_row(&self.features, k, z) - self.targets[k];
            acc += r * r;
        }
        0.5 * acc + self.lambda * half_norm2(z)
    }

    /// Least squares gradient `X'(X z - y) + lambda z`, written into `out`.
    pub fn least_squares_gradient(&self, z: &[f64], out: &mut [f64]) {
        for (o, zc) in out.iter_mut().zip(z) {
            *o = self.lambda * zc;
        }
        for k in 0..self.samples() {
            let r = dot_row(&self.features, k, z) - self.targets[k];
            for (c, o) in out.iter_mut().enumerate() {
                *o += self.features[(k, c)] * r;
            }
        }
    }

    /// Logistic loss `sum_k softplus(-l_k x_k' z) + lambda/2 ||z||^2`.
    pub fn logistic_value(&self, z: &[f64]) -> f64 {
        let mut acc = 0.0;
        for k in 0..self.samples() {
            acc += softplus(-self.targets[k] * dot_row(&self.features, k, z));
        }
        acc + self.lambda * half_norm2(z)
    }

    /// Logistic gradient `-sum_k l_k sigmoid(-l_k x_k' z) x_k + lambda z`, written into `out`.
    pub fn logistic_gradient(&self, z: &[f64], out: &mut [f64]) {
        for (o, zc) in out.iter_mut().zip(z) {
            *o = self.lambda * zc;
        }
        for k in 0..self.samples() {
            let l = self.targets[k];
            let w = -l * sigmoid(-l * dot_row(&self.features, k, z));
            for (c, o) in out.iter_mut().enumerate() {
                *o += self.features[(k, c)] * w;
            }
        }
    }

    /// Hessian `X' D X + lambda I`, with `D = I` for least squares and the sigmoid slopes
    /// at the margins for logistic regression.
    fn weighted_gram(&self, weight: impl Fn(usize) -> f64) -> DMatrix<f64> {
        let m = self.dim();
        let mut h = DMatrix::identity(m, m) * self.lambda;
        for k in 0..self.samples() {
            let w = weight(k);
            for a in 0..m {
                let xa = w * self.features[(k, a)];
                for b in 0..m {
                    h[(a, b)] += xa * self.features[(k, b)];
                }
            }
        }
        h
    }

    /// Least squares Hessian `X'X + lambda I` (constant).
    pub fn least_squares_hessian(&self) -> DMatrix<f64> {
        self.weighted_gram(|_| 1.0)
    }

    /// Logistic Hessian `sum_k sigmoid_slope(x_k' z) x_k x_k' + lambda I`.
    pub fn logistic_hessian(&self, z: &[f64]) -> DMatrix<f64> {
        self.weighted_gram(|k| sigmoid_slope(dot_row(&self.features, k, z)))
    }

    /// Least squares strong convexity `lambda + lambda_min(X'X)`.
    pub fn least_squares_rho(&self) -> f64 {
        self.lambda + self.gram_spectrum().0
    }

    /// Least squares gradient Lipschitz constant `lambda + lambda_max(X'X)`.
    pub fn least_squares_varrho(&self) -> f64 {
        self.lambda + self.gram_spectrum().1
    }

    /// Logistic strong convexity valid everywhere: `lambda` (the data's curvature vanishes
    /// at large margins).
    pub fn logistic_rho(&self) -> f64 {
        self.lambda
    }

    /// Logistic gradient Lipschitz constant `lambda + lambda_max(X'X) / 4` (the sigmoid's
    /// slope is at most 1/4).
    pub fn logistic_varrho(&self) -> f64 {
        self.lambda + self.gram_spectrum().1 / 4.0
    }

    /// The residual norm `||X z - y||` over these samples.
    pub fn residual_norm(&self, z: &[f64]) -> f64 {
        (0..self.samples())
            .map(|k| (dot_row(&self.features, k, z) - self.targets[k]).powi(2))
            .sum::<f64>()
            .sqrt()
    }

    /// How many samples the linear classifier `sign(x' z)` labels correctly (a zero margin
    /// counts as wrong).
    pub fn correct(&self, z: &[f64]) -> usize {
        (0..self.samples())
            .filter(|&k| self.targets[k] * dot_row(&self.features, k, z) > 0.0)
            .count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> DataFit {
        DataFit {
            features: DMatrix::from_row_slice(
                4,
                3,
                &[
                    0.5, -1.0, 1.0, //
                    1.5, 0.2, 1.0, //
                    -0.7, 0.9, 1.0, //
                    0.1, -0.3, 1.0,
                ],
            ),
            targets: vec![1.0, -1.0, 1.0, -1.0],
            lambda: 0.3,
        }
    }

    #[test]
    fn the_logistic_pieces_are_exact_at_large_margins() {
        // softplus(t) = t + log1p(exp(-t)): at t = 800 exp(t) overflows, the value does not.
        assert_eq!(softplus(800.0), 800.0);
        assert_eq!(softplus(-800.0), (-800f64).exp().ln_1p());
        assert!(softplus(-800.0) == 0.0 && softplus(-40.0) > 0.0);
        // Relative precision where the naive form cancels: log(1 + 1e-20) = 1e-20.
        let t = (1e-20f64).ln();
        assert!((softplus(t) - 1e-20).abs() <= 1e-35, "{}", softplus(t));
        assert_eq!(sigmoid(-800.0), 0.0);
        assert_eq!(sigmoid(800.0), 1.0);
        assert!((sigmoid(-40.0) - (-40f64).exp()).abs() <= 1e-16 * (-40f64).exp());
        assert!(sigmoid_slope(800.0) == 0.0 && sigmoid_slope(-800.0) == 0.0);
        assert!((sigmoid_slope(0.0) - 0.25).abs() < 1e-16);
        let f = DataFit {
            features: DMatrix::from_row_slice(2, 1, &[1.0, -1.0]),
            targets: vec![1.0, 1.0],
            lambda: 1.0,
        };
        // One margin of +1000 and one of -1000: the loss is 1000 + lambda/2 z^2, exactly.
        let z = [1000.0];
        assert_eq!(f.logistic_value(&z), 1000.0 + 0.5e6);
        let mut g = [0.0];
        f.logistic_gradient(&z, &mut g);
        assert_eq!(g[0], 1.0 + 1000.0);
        assert_eq!(f.logistic_hessian(&z)[(0, 0)], 1.0);
    }

    #[test]
    fn gradients_and_hessians_match_finite_differences() {
        let f = sample();
        let z = [0.4, -0.2, 0.7];
        type Family = (
            fn(&DataFit, &[f64]) -> f64,
            fn(&DataFit, &[f64], &mut [f64]),
            fn(&DataFit, &[f64]) -> DMatrix<f64>,
        );
        let families: [Family; 2] = [
            (
                DataFit::least_squares_value,
                DataFit::least_squares_gradient,
                |f, _| f.least_squares_hessian(),
            ),
            (
                DataFit::logistic_value,
                DataFit::logistic_gradient,
                DataFit::logistic_hessian,
            ),
        ];
        for (value, gradient, hessian) in families {
            let mut g = [0.0; 3];
            gradient(&f, &z, &mut g);
            let h = hessian(&f, &z);
            for i in 0..3 {
                let d = 1e-6;
                let (mut zp, mut zm) = (z, z);
                zp[i] += d;
                zm[i] -= d;
                let fd = (value(&f, &zp) - value(&f, &zm)) / (2.0 * d);
                assert!((fd - g[i]).abs() < 1e-7, "gradient {i}: {fd} vs {}", g[i]);
                let (mut gp, mut gm) = ([0.0; 3], [0.0; 3]);
                gradient(&f, &zp, &mut gp);
                gradient(&f, &zm, &mut gm);
                for j in 0..3 {
                    let fd = (gp[j] - gm[j]) / (2.0 * d);
                    assert!((fd - h[(j, i)]).abs() < 1e-7, "hessian {j},{i}");
                }
            }
        }
    }

    #[test]
    fn the_constants_bound_the_hessians() {
        let f = sample();
        for z in [[0.0, 0.0, 0.0], [3.0, -2.0, 1.0], [-40.0, 10.0, 5.0]] {
            for (h, rho, varrho) in [
                (
                    f.least_squares_hessian(),
                    f.least_squares_rho(),
                    f.least_squares_varrho(),
                ),
                (
                    f.logistic_hessian(&z),
                    f.logistic_rho(),
                    f.logistic_varrho(),
                ),
            ] {
                let eig = SymmetricEigen::new(h).eigenvalues;
                assert!(eig.min() >= rho - 1e-12 && eig.max() <= varrho + 1e-12);
            }
        }
    }

    #[test]
    fn validation_names_the_field() {
        let mut f = sample();
        f.validate_logistic(3).unwrap();
        f.validate_least_squares(3).unwrap();
        assert_eq!(f.validate_logistic(4).unwrap_err().field, "data");
        f.lambda = 0.0;
        let e = f.validate_logistic(3).unwrap_err();
        assert!(e.field == "lambda" && e.problem.contains("not strongly convex"));
        // Four samples in three columns of full rank: least squares needs no ridge.
        f.validate_least_squares(3).unwrap();
        f.features = DMatrix::from_row_slice(2, 3, &[1.0, 2.0, 1.0, 2.0, 4.0, 1.0]);
        f.targets = vec![1.0, -1.0];
        let e = f.validate_least_squares(3).unwrap_err();
        assert!(
            e.field == "lambda" && e.problem.contains("singular"),
            "{e:?}"
        );
        f.lambda = -1.0;
        assert_eq!(f.validate_least_squares(3).unwrap_err().field, "lambda");
        f.lambda = 1.0;
        f.targets = vec![1.0, 0.0];
        let e = f.validate_logistic(3).unwrap_err();
        assert!(e.problem.contains("label 1 is 0"), "{e:?}");
    }

    #[test]
    fn residual_and_accuracy_count_the_samples() {
        let f = sample();
        let z = [1.0, 0.0, 0.0];
        // Margins l_k x_k' z: 0.5, -1.5, -0.7, -0.1.
        assert_eq!(f.correct(&z), 1);
        let r: f64 = [0.5 - 1.0, 1.5 + 1.0, -0.7 - 1.0, 0.1 + 1.0]
            .iter()
            .map(|x: &f64| x * x)
            .sum();
        assert!((f.residual_norm(&z) - r.sqrt()).abs() < 1e-15);
    }
}
