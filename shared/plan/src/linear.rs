//! The accuracy planner's mathematics: the generator linearised at its equilibrium, its
//! spectrum, and the error its Runge-Kutta scheme leaves after a given number of ticks.
//!
//! # The linearisation
//!
//! In the natural clock `s` the generator of all agents is
//!
//! ```text
//! varpi' = -(L varpi + grad f(varpi) + p),     p' = L varpi,
//! ```
//!
//! with `L` the weighted Laplacian (Kronecker `I_m`). Its equilibrium is `varpi_i = z*`,
//! `p_i* = -grad f_i(z*)`. With `H = diag(H_i)`, the Hessians at `z*`, the error
//! `(a, b) = (varpi - z*, p - p*)` obeys, to first order (exactly for quadratics),
//!
//! ```text
//! a' = -(L + H) a - b,     b' = L a.
//! ```
//!
//! That `2 N m x 2 N m` matrix has `m` zero eigenvalues: `sum_i b_i` is invariant
//! (`1' L = 0`), and the right eigenvectors `(1 (x) c, -H (1 (x) c))` are equilibria of other
//! sums of `p`. A run starts with `sum_i p_i(t0) = 0` (the scenario requires it, and the masks
//! of the masked mode sum to zero), and `sum_i p_i* = -sum_i grad f_i(z*) = 0`, so the error
//! stays in the invariant subspace `sum_i b_i = 0`. The planner works there: with `Q` an
//! orthonormal basis of `1`'s complement in `R^N` (the Laplacian's other eigenvectors),
//! `b = (Q (x) I) q` and the reduced `(2N - 1) m` square system
//!
//! ```text
//! a' = -(L + H) a - (Q (x) I) q,     q' = (Q' L (x) I) a
//! ```
//!
//! has exactly the other eigenvalues. Its slowest rate `r = min -Re z` gives the decay
//! `exp(-r s)`; its largest `|z|` and the direction of every eigenvalue give the largest step
//! the scheme keeps stable.
//!
//! # The prediction
//!
//! The scheme applied to a linear system is the map `x -> R(h A) x`, `R` the scheme's stability
//! polynomial. The planner propagates the initial error `x0` with exactly that map, tick by
//! tick for unequal steps and by repeated squaring for equal ones, and reports
//! `max_i |a_i|`, the quantity `summary.json` calls `max_varpi_error`. For quadratic
//! objectives this is the run's own arithmetic up to rounding; for the others the Hessians
//! differ from those at `z*` while the error is large, so it is a prediction. It is better than
//! `|x0| exp(-r s_end)`, which ignores the initial error's direction, the other modes and the
//! scheme's own decay per step, and is reported next to it.

use dptco_engine::generator::Scheme;
use nalgebra::{Complex, DMatrix, DVector, SymmetricEigen};

/// Why the generator cannot be planned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlannerError {
    /// The inputs do not fit together.
    #[error("planner: {0}")]
    Shape(String),
    /// An entry of the Laplacian or a Hessian is not finite.
    #[error("planner: the linearisation has an entry that is not finite")]
    NotFinite,
    /// The eigenvalue solver did not converge.
    #[error("planner: the eigenvalues of the linearisation did not converge")]
    NoEigenvalues,
    /// The linearisation does not decay (e.g. the Hessians' sum is singular).
    #[error("planner: the linearised generator does not decay (slowest rate {0:e})")]
    NotDecaying(f64),
}

/// The generator linearised at its equilibrium, on the invariant subspace `sum_i b_i = 0`.
#[derive(Debug, Clone, PartialEq)]
pub struct Linearisation {
    /// Agents `N`.
    pub n: usize,
    /// Dimension `m`.
    pub m: usize,
    /// The reduced `(2N - 1) m` square matrix (see the module documentation).
    pub matrix: DMatrix<f64>,
    /// `Q`: an orthonormal basis of the complement of `1` in `R^N`, `N x (N - 1)`.
    pub basis: DMatrix<f64>,
}

/// The spectrum of a [`Linearisation`].
#[derive(Debug, Clone, PartialEq)]
pub struct Spectrum {
    /// Every eigenvalue.
    pub eigenvalues: Vec<Complex<f64>>,
    /// Slowest rate `r = min -Re z`.
    pub slowest_rate: f64,
    /// Fastest magnitude `max |z|`.
    pub fastest_magnitude: f64,
}

impl Linearisation {
    /// Build the reduced matrix from the `N x N` Laplacian and the `m x m` Hessians at `z*`.
    pub fn new(laplacian: &DMatrix<f64>, hessians: &[DMatrix<f64>]) -> Result<Self, PlannerError> {
        let n = laplacian.nrows();
        if laplacian.ncols() != n || hessians.len() != n || n < 2 {
            return Err(PlannerError::Shape(format!(
                "a {}x{} Laplacian and {} Hessians (at least 2 agents)",
                laplacian.nrows(),
                laplacian.ncols(),
                hessians.len()
            )));
        }
        let m = hessians[0].nrows();
        if hessians.iter().any(|h| h.nrows() != m || h.ncols() != m) {
            return Err(PlannerError::Shape("Hessians of different sizes".into()));
        }
        let finite = |a: &DMatrix<f64>| a.iter().all(|x| x.is_finite());
        if !finite(laplacian) || !hessians.iter().all(finite) {
            return Err(PlannerError::NotFinite);
        }
        // The Laplacian's eigenvectors, without the one of the smallest eigenvalue (`1`).
        let eigen = SymmetricEigen::new(laplacian.clone());
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&i, &j| eigen.eigenvalues[i].total_cmp(&eigen.eigenvalues[j]));
        let mut basis = DMatrix::zeros(n, n - 1);
        for (col, &e) in order[1..].iter().enumerate() {
            basis.set_column(col, &eigen.eigenvectors.column(e));
        }
        let qt_l = basis.transpose() * laplacian;
        let (na, nq) = (n * m, (n - 1) * m);
        let mut a = DMatrix::zeros(na + nq, na + nq);
        for i in 0..n {
            for j in 0..n {
                for c in 0..m {
                    a[(i * m + c, j * m + c)] = -laplacian[(i, j)];
                }
            }
            for c in 0..m {
                for d in 0..m {
                    a[(i * m + c, i * m + d)] -= hessians[i][(c, d)];
                }
            }
            for k in 0..n - 1 {
                for c in 0..m {
                    a[(i * m + c, na + k * m + c)] = -basis[(i, k)];
                    a[(na + k * m + c, i * m + c)] = qt_l[(k, i)];
                }
            }
        }
        Ok(Linearisation {
            n,
            m,
            matrix: a,
            basis,
        })
    }

    /// The reduced state of an error `(varpi_i - z*, p_i - p_i*)`, one row per agent. The part
    /// of `b` along `1` (zero for a valid run) is dropped.
    pub fn reduce(&self, varpi_error: &[Vec<f64>], p_error: &[Vec<f64>]) -> DVector<f64> {
        let (n, m) = (self.n, self.m);
        let mut x = DVector::zeros((2 * n - 1) * m);
        for i in 0..n {
            for c in 0..m {
                x[i * m + c] = varpi_error[i][c];
            }
        }
        for k in 0..n - 1 {
            for c in 0..m {
                x[n * m + k * m + c] = (0..n).map(|i| self.basis[(i, k)] * p_error[i][c]).sum();
            }
        }
        x
    }

    /// `max_i |a_i|` of a reduced state: the largest estimate error over the agents.
    pub fn varpi_error(&self, x: &DVector<f64>) -> f64 {
        (0..self.n)
            .map(|i| {
                (0..self.m)
                    .map(|c| x[i * self.m + c].powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .fold(0.0, f64::max)
    }

    /// The eigenvalues, the slowest rate and the fastest magnitude.
    pub fn spectrum(&self) -> Result<Spectrum, PlannerError> {
        let eigenvalues = eigenvalues(&self.matrix).ok_or(PlannerError::NoEigenvalues)?;
        let slowest_rate = eigenvalues
            .iter()
            .map(|z| -z.re)
            .fold(f64::INFINITY, f64::min);
        let fastest_magnitude = eigenvalues.iter().map(|z| z.norm()).fold(0.0, f64::max);
        if slowest_rate.is_nan() || slowest_rate <= 0.0 {
            return Err(PlannerError::NotDecaying(slowest_rate));
        }
        Ok(Spectrum {
            eigenvalues,
            slowest_rate,
            fastest_magnitude,
        })
    }

    /// `R(h A)`: one step of the scheme on the linearisation.
    pub fn step_matrix(&self, scheme: Scheme, h: f64) -> DMatrix<f64> {
        let size = self.matrix.nrows();
        let ha = &self.matrix * h;
        // Horner: I + hA (I + hA/2 (I + hA/3 (I + hA/4))).
        let mut r = DMatrix::identity(size, size);
        for j in (1..=scheme.taylor_degree()).rev() {
            r = DMatrix::identity(size, size) + &ha * r / j as f64;
        }
        if let Some((power, c)) = scheme.stability_tail() {
            let mut tail = DMatrix::identity(size, size);
            for _ in 0..power {
                tail = &ha * tail;
            }
            r += tail * c;
        }
        r
    }

    /// The error after one step of size `h` from `x` (the stages applied to a vector).
    pub fn step(&self, scheme: Scheme, h: f64, x: &DVector<f64>) -> DVector<f64> {
        let mut acc = x.clone();
        for j in (1..=scheme.taylor_degree()).rev() {
            acc = x + &self.matrix * acc * (h / j as f64);
        }
        if let Some((power, c)) = scheme.stability_tail() {
            let mut tail = x.clone();
            for _ in 0..power {
                tail = &self.matrix * tail * h;
            }
            acc += tail * c;
        }
        acc
    }
}

/// The eigenvalues of a real square matrix: reduction to Hessenberg form, then the complex
/// QR iteration with Wilkinson shifts, Givens rotations and deflation, with an exceptional
/// shift every tenth iteration without deflation (the linearisations of symmetric graphs
/// with equal Hessians have eigenvalues of high multiplicity, on which the double-shift
/// iteration without exceptional shifts stalls). `None` if it does not converge.
pub fn eigenvalues(a: &DMatrix<f64>) -> Option<Vec<Complex<f64>>> {
    let n = a.nrows();
    if n == 0 {
        return Some(Vec::new());
    }
    let hess = nalgebra::linalg::Hessenberg::new(a.clone()).h();
    let mut h: DMatrix<Complex<f64>> = hess.map(|x| Complex::new(x, 0.0));
    let mut out = vec![Complex::new(0.0, 0.0); n];
    let scale = h
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    let small = |h: &DMatrix<Complex<f64>>, k: usize| {
        let s = h[(k, k)].norm() + h[(k - 1, k - 1)].norm();
        let s = if s == 0.0 { scale } else { s };
        h[(k, k - 1)].norm() <= f64::EPSILON * s
    };
    let mut hi = n - 1;
    let mut stalled = 0usize;
    let mut total = 0usize;
    while hi > 0 {
        if small(&h, hi) {
            out[hi] = h[(hi, hi)];
            hi -= 1;
            stalled = 0;
            continue;
        }
        let mut lo = hi - 1;
        while lo > 0 && !small(&h, lo) {
            lo -= 1;
        }
        stalled += 1;
        total += 1;
        if total > 100 * n + 1000 {
            return None;
        }
        let shift = if stalled.is_multiple_of(10) {
            h[(hi, hi)] + Complex::new(0.75, 0.43) * h[(hi, hi - 1)].norm()
        } else {
            // The eigenvalue of the trailing 2 x 2 block nearer its last diagonal entry.
            let (p, q, r, d) = (
                h[(hi - 1, hi - 1)],
                h[(hi - 1, hi)],
                h[(hi, hi - 1)],
                h[(hi, hi)],
            );
            let half = (p - d) * 0.5;
            let root = (half * half + q * r).sqrt();
            let (e1, e2) = (d + half + root, d + half - root);
            if (e1 - d).norm() <= (e2 - d).norm() {
                e1
            } else {
                e2
            }
        };
        qr_step(&mut h, lo, hi, shift);
    }
    out[0] = h[(0, 0)];
    out.iter()
        .all(|z| z.re.is_finite() && z.im.is_finite())
        .then_some(out)
}

/// One explicit shifted QR step `H - shift I = Q R`, `H <- R Q + shift I` on the active
/// Hessenberg block `lo..=hi`, with Givens rotations.
fn qr_step(h: &mut DMatrix<Complex<f64>>, lo: usize, hi: usize, shift: Complex<f64>) {
    for k in lo..=hi {
        h[(k, k)] -= shift;
    }
    let mut rotations = Vec::with_capacity(hi - lo);
    for k in lo..hi {
        let (a, b) = (h[(k, k)], h[(k + 1, k)]);
        let r = (a.norm_sqr() + b.norm_sqr()).sqrt();
        // G = [[conj(a), conj(b)], [-b, a]] / r maps (a, b) to (r, 0).
        let (g11, g12, g21, g22) = if r == 0.0 {
            let one = Complex::new(1.0, 0.0);
            let zero = Complex::new(0.0, 0.0);
            (one, zero, zero, one)
        } else {
            (a.conj() / r, b.conj() / r, -b / r, a / r)
        };
        for j in k..=hi {
            let (x, y) = (h[(k, j)], h[(k + 1, j)]);
            h[(k, j)] = g11 * x + g12 * y;
            h[(k + 1, j)] = g21 * x + g22 * y;
        }
        rotations.push((g11, g12, g21, g22));
    }
    for (offset, &(g11, g12, g21, g22)) in rotations.iter().enumerate() {
        let k = lo + offset;
        // Columns k, k + 1 times G^H.
        for i in lo..=(k + 2).min(hi) {
            let (x, y) = (h[(i, k)], h[(i, k + 1)]);
            h[(i, k)] = x * g11.conj() + y * g12.conj();
            h[(i, k + 1)] = x * g21.conj() + y * g22.conj();
        }
    }
    for k in lo..=hi {
        h[(k, k)] += shift;
    }
}

/// `|R(w)|` for a complex `w`.
pub fn amplification_abs(scheme: Scheme, w: Complex<f64>) -> f64 {
    let mut term = Complex::new(1.0, 0.0);
    let mut sum = term;
    for j in 1..=scheme.taylor_degree() {
        term *= w / j as f64;
        sum += term;
    }
    if let Some((power, c)) = scheme.stability_tail() {
        sum += w.powi(power) * c;
    }
    sum.norm()
}

/// The largest step `h` such that `h z` stays in the scheme's stability region, `|R| <= 1`,
/// for every eigenvalue `z` and every smaller step (scanned along each eigenvalue's ray).
pub fn stable_step(scheme: Scheme, eigenvalues: &[Complex<f64>]) -> f64 {
    let mut limit = f64::INFINITY;
    for &z in eigenvalues {
        let size = z.norm();
        if size == 0.0 {
            continue;
        }
        // Every region reaches no further than `stability_reach` from 0 along any ray.
        let top = scheme.stability_reach() / size;
        let grid = 3000;
        let mut last_ok = 0.0;
        let mut first_bad = None;
        for k in 1..=grid {
            let h = top * k as f64 / grid as f64;
            if amplification_abs(scheme, z * h) > 1.0 {
                first_bad = Some(h);
                break;
            }
            last_ok = h;
        }
        let Some(mut bad) = first_bad else { continue };
        let mut ok = last_ok;
        for _ in 0..60 {
            let mid = 0.5 * (ok + bad);
            if amplification_abs(scheme, z * mid) > 1.0 {
                bad = mid;
            } else {
                ok = mid;
            }
        }
        limit = limit.min(ok);
    }
    limit
}

/// The decay of the slowest mode over one step of size `h`: `-ln max_z |R(h z)|`.
pub fn decay_per_step(scheme: Scheme, eigenvalues: &[Complex<f64>], h: f64) -> f64 {
    -eigenvalues
        .iter()
        .map(|&z| amplification_abs(scheme, z * h))
        .fold(0.0, f64::max)
        .ln()
}

/// The step in `(0, cap]` that decays the error fastest per tick (fewest ticks to any
/// accuracy), with that decay per tick.
pub fn best_step(scheme: Scheme, eigenvalues: &[Complex<f64>], cap: f64) -> (f64, f64) {
    let points = 400;
    let mut best = (cap, decay_per_step(scheme, eigenvalues, cap));
    for k in 0..points {
        let h = cap * 10f64.powf(-3.0 * k as f64 / points as f64);
        let d = decay_per_step(scheme, eigenvalues, h);
        if d > best.1 {
            best = (h, d);
        }
    }
    best
}

/// Repeated squaring of one step: `powers[j] = R(h A)^(2^j)`, to apply `n` equal steps with
/// `log2 n` matrix-vector products.
#[derive(Debug, Clone)]
pub struct EqualSteps {
    powers: Vec<DMatrix<f64>>,
}

impl EqualSteps {
    /// The powers of one step of size `h`.
    pub fn new(lin: &Linearisation, scheme: Scheme, h: f64) -> Self {
        EqualSteps {
            powers: vec![lin.step_matrix(scheme, h)],
        }
    }

    /// `R(h A)^n x`.
    pub fn apply(&mut self, n: u64, x: &DVector<f64>) -> DVector<f64> {
        let mut v = x.clone();
        let mut rest = n;
        let mut j = 0;
        while rest > 0 {
            if j == self.powers.len() {
                let last = &self.powers[j - 1];
                self.powers.push(last * last);
            }
            if rest & 1 == 1 {
                v = &self.powers[j] * v;
            }
            rest >>= 1;
            j += 1;
        }
        v
    }
}

/// The error after the steps `steps` (in `s`) from `x`, one step at a time.
pub fn propagate(
    lin: &Linearisation,
    scheme: Scheme,
    steps: &[f64],
    x: &DVector<f64>,
) -> DVector<f64> {
    steps
        .iter()
        .fold(x.clone(), |v, &h| lin.step(scheme, h, &v))
}

/// The fewest equal steps of size `h` after which the predicted error `max_i |a_i|` is at most
/// `target`, searched up to `limit` steps (doubling, then bisection); `None` beyond.
pub fn steps_to_reach(
    lin: &Linearisation,
    scheme: Scheme,
    h: f64,
    x: &DVector<f64>,
    target: f64,
    limit: u64,
) -> Option<u64> {
    let mut powers = EqualSteps::new(lin, scheme, h);
    let mut error = |n: u64| lin.varpi_error(&powers.apply(n, x));
    if error(0) <= target {
        return Some(0);
    }
    let mut hi = 1;
    while error(hi) > target {
        if hi >= limit {
            return None;
        }
        hi = (hi * 2).min(limit);
    }
    let mut lo = hi / 2;
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        if error(mid) <= target {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Some(hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two agents on an edge of weight `w`, scalar Hessians.
    fn pair(w: f64, h: [f64; 2]) -> Linearisation {
        let l = DMatrix::from_row_slice(2, 2, &[w, -w, -w, w]);
        let hs = vec![
            DMatrix::from_element(1, 1, h[0]),
            DMatrix::from_element(1, 1, h[1]),
        ];
        Linearisation::new(&l, &hs).unwrap()
    }

    #[test]
    fn the_reduced_spectrum_drops_the_invariant_zero_mode() {
        // Equal Hessians h: the consensus mode decays at h; the disagreement mode of
        // lambda = 2w solves z^2 + (2w + h) z + 2w = 0.
        let (w, h) = (0.5, 3.0);
        let lin = pair(w, [h, h]);
        assert_eq!(lin.matrix.nrows(), 3);
        let spec = lin.spectrum().unwrap();
        let lambda = 2.0 * w;
        let b = lambda + h;
        let slow = (b - (b * b - 4.0 * lambda).sqrt()) / 2.0;
        let fast = (b + (b * b - 4.0 * lambda).sqrt()) / 2.0;
        let mut rates: Vec<f64> = spec.eigenvalues.iter().map(|z| -z.re).collect();
        rates.sort_by(f64::total_cmp);
        let mut want = [h, slow, fast];
        want.sort_by(f64::total_cmp);
        for (got, want) in rates.iter().zip(want) {
            assert!((got - want).abs() < 1e-12, "{rates:?}");
        }
        assert!((spec.slowest_rate - rates[0]).abs() < 1e-15);
        assert!((spec.fastest_magnitude - fast).abs() < 1e-12);
    }

    #[test]
    fn the_eigenvalues_of_a_ring_with_equal_hessians_converge() {
        // Ring of 6, H_i = 1.2 I_2 (Example 1): every Laplacian eigenvalue lambda gives the
        // roots of z^2 + (lambda + 1.2) z + lambda = 0 (m = 2 times each), and lambda = 0 the
        // consensus mode -1.2; nalgebra's Schur iteration stalls on this matrix.
        let n = 6;
        let mut l = DMatrix::zeros(n, n);
        for i in 0..n {
            let j = (i + 1) % n;
            l[(i, j)] -= 1.0;
            l[(j, i)] -= 1.0;
            l[(i, i)] += 1.0;
            l[(j, j)] += 1.0;
        }
        let lin = Linearisation::new(&l, &vec![DMatrix::identity(2, 2) * 1.2; n]).unwrap();
        let got = lin.spectrum().unwrap().eigenvalues;
        assert_eq!(got.len(), 22);
        let mut want = vec![Complex::new(-1.2, 0.0); 2];
        for lambda in [1.0, 1.0, 3.0, 3.0, 4.0] {
            let b: f64 = lambda + 1.2;
            let disc = Complex::new(b * b - 4.0 * lambda, 0.0).sqrt();
            for root in [(-b + disc) / 2.0, (-b - disc) / 2.0] {
                want.push(root);
                want.push(root);
            }
        }
        for w in &want {
            let nearest = got
                .iter()
                .map(|g| (g - w).norm())
                .fold(f64::INFINITY, f64::min);
            assert!(nearest < 1e-7, "{w} not in {got:?}");
        }
        let sum: Complex<f64> = got.iter().sum();
        assert!((sum.re - lin.matrix.trace()).abs() < 1e-10 && sum.im.abs() < 1e-10);
    }

    #[test]
    fn the_eigenvalues_of_a_rotation_block_are_complex() {
        let a = DMatrix::from_row_slice(3, 3, &[0.0, -2.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, -1.0]);
        let mut got = eigenvalues(&a).unwrap();
        got.sort_by(|x, y| x.im.total_cmp(&y.im));
        assert!((got[0] - Complex::new(0.0, -2.0)).norm() < 1e-12, "{got:?}");
        assert!((got[1] - Complex::new(-1.0, 0.0)).norm() < 1e-12, "{got:?}");
        assert!((got[2] - Complex::new(0.0, 2.0)).norm() < 1e-12, "{got:?}");
    }

    #[test]
    fn equal_steps_match_one_step_at_a_time() {
        let lin = pair(0.7, [1.0, 3.0]);
        let x = lin.reduce(&[vec![1.0], vec![-2.0]], &[vec![0.5], vec![-0.5]]);
        let mut powers = EqualSteps::new(&lin, Scheme::Rk4, 0.1);
        let fast = powers.apply(37, &x);
        let slow = propagate(&lin, Scheme::Rk4, &[0.1; 37], &x);
        assert!((&fast - &slow).norm() <= 1e-14 * x.norm(), "{fast} {slow}");
        assert!(lin.varpi_error(&slow) < lin.varpi_error(&x));
    }

    #[test]
    fn the_stable_step_of_a_real_eigenvalue_is_the_scheme_bound() {
        for scheme in [Scheme::Euler, Scheme::Heun, Scheme::Rk4] {
            let h = stable_step(scheme, &[Complex::new(-4.0, 0.0)]);
            assert!(
                (h - scheme.stability_bound() / 4.0).abs() < 1e-9,
                "{scheme:?} {h}"
            );
        }
        // A complex pair on the ray at 135 degrees: inside the region up to a point.
        let z = Complex::new(-1.0, 1.0);
        let h = stable_step(Scheme::Rk4, &[z, z.conj()]);
        assert!(amplification_abs(Scheme::Rk4, z * h) <= 1.0 + 1e-12);
        assert!(amplification_abs(Scheme::Rk4, z * (h * 1.01)) > 1.0);
    }

    #[test]
    fn steps_to_reach_is_the_first_step_below_the_target() {
        let lin = pair(1.0, [1.0, 2.0]);
        let x = lin.reduce(&[vec![1.0], vec![-1.0]], &[vec![0.0], vec![0.0]]);
        let n = steps_to_reach(&lin, Scheme::Rk4, 0.2, &x, 1e-8, 1_000_000).unwrap();
        let at = |k: usize| lin.varpi_error(&propagate(&lin, Scheme::Rk4, &vec![0.2; k], &x));
        assert!(at(n as usize) <= 1e-8 && at(n as usize - 1) > 1e-8, "{n}");
        assert_eq!(steps_to_reach(&lin, Scheme::Rk4, 0.2, &x, 1e-8, 10), None);
    }

    #[test]
    fn the_best_step_is_stable_and_beats_a_small_one() {
        let lin = pair(1.0, [1.0, 2.0]);
        let spec = lin.spectrum().unwrap();
        let cap = stable_step(Scheme::Rk4, &spec.eigenvalues);
        let (h, d) = best_step(Scheme::Rk4, &spec.eigenvalues, cap);
        assert!(h <= cap && d > 0.0);
        assert!(d >= decay_per_step(Scheme::Rk4, &spec.eigenvalues, cap / 100.0));
        // A small step decays at about the continuous slowest rate per unit s.
        let small = 1e-3;
        let per_s = decay_per_step(Scheme::Rk4, &spec.eigenvalues, small) / small;
        assert!((per_s - spec.slowest_rate).abs() < 1e-6 * spec.slowest_rate);
    }
}
