//! The judge against optima known by construction: for every objective family, problems are
//! drawn whose minimiser `z_true` is exact, and the centralised solver must land on it to
//! `|z* - z_true| <= 1e-15 (1 + |z_true|)` (max norm), from a start point drawn away from it.
//!
//! How the optimum is made exact: every datum is a dyadic rational with few bits (an integer
//! over a power of two), so the sums and products that the constructions below need are exact
//! in `f64`. The last agent's datum is then shifted so that the summed gradient vanishes at
//! `z_true` exactly, dividing only by powers of two:
//!
//! - quadratic: agents `1..N-1` arbitrary; the last has `A = diag(2^k)` and
//!   `b = z_true + g / (2 A)`, `g` the others' summed gradient at `z_true`;
//! - formation: the last agent's heat source absorbs the others' gradient (`iota1 = 2^k`);
//! - exp-quadratic: the exponential terms come in pairs with the same `P` and centres
//!   `z_true +- d`, whose gradients at `z_true` cancel exactly (in exact arithmetic and
//!   bit for bit in `f64`: both exponents are the same rounded number); the quadratic terms
//!   are made to cancel as for the quadratic family;
//! - least squares: the last agent's samples are `c I` (`c = 2^k`) and its targets absorb the
//!   others' gradient;
//! - logistic: the only margin at which the sigmoid is an exact binary number is 0
//!   (`sigmoid(0) = 1/2`), so `z_true = 0`: every margin vanishes there and the gradient is
//!   `-1/2 sum_k l_k x_k`; the last agent's last sample is `-sum` of the others' `l_k x_k`.
//!   The Hessian still varies with `z`, and the start point is away from 0, so the solver does
//!   real damped Newton on it.

use dptco_engine::data_fit::DataFit;
use dptco_engine::objective::Objective;
use dptco_engine::solver::solve;
use nalgebra::DMatrix;
use proptest::prelude::*;
use proptest::test_runner::FileFailurePersistence;

/// Draws dyadic numbers from a pool of small integers that proptest generated (and shrinks).
struct Draw {
    pool: Vec<i32>,
    next: usize,
}

impl Draw {
    fn new(pool: Vec<i32>) -> Self {
        Draw { pool, next: 0 }
    }

    /// The next integer of the pool (in `-16..=16`), cycling.
    fn int(&mut self) -> i32 {
        let v = self.pool[self.next % self.pool.len()];
        self.next += 1;
        v
    }

    /// `int / denom` with `denom` a power of two: exact.
    fn dyadic(&mut self, denom: f64) -> f64 {
        self.int() as f64 / denom
    }

    fn vector(&mut self, m: usize, denom: f64) -> Vec<f64> {
        (0..m).map(|_| self.dyadic(denom)).collect()
    }

    /// A power of two in `2^-2 ..= 2^2`.
    fn power_of_two(&mut self) -> f64 {
        2f64.powi(self.int().rem_euclid(5) - 2)
    }

    /// `B'B + I/2` with dyadic `B`: symmetric positive definite, entries exact.
    fn spd(&mut self, m: usize) -> Vec<Vec<f64>> {
        let b: Vec<Vec<f64>> = (0..m).map(|_| self.vector(m, 8.0)).collect();
        (0..m)
            .map(|i| {
                (0..m)
                    .map(|j| {
                        let mut acc = if i == j { 0.5 } else { 0.0 };
                        for row in &b {
                            acc += row[i] * row[j];
                        }
                        acc
                    })
                    .collect()
            })
            .collect()
    }
}

fn gradient_sum(fs: &[Objective], z: &[f64]) -> Vec<f64> {
    let mut total = vec![0.0; z.len()];
    let mut g = vec![0.0; z.len()];
    for f in fs {
        f.gradient(z, &mut g);
        for (t, gi) in total.iter_mut().zip(&g) {
            *t += gi;
        }
    }
    total
}

fn quadratic_problem(m: usize, n: usize, d: &mut Draw) -> (Vec<Objective>, Vec<f64>) {
    let z = d.vector(m, 4.0);
    let mut fs: Vec<Objective> = (1..n)
        .map(|_| Objective::Quadratic {
            a: d.spd(m),
            b: d.vector(m, 4.0),
        })
        .collect();
    let g = gradient_sum(&fs, &z);
    let diag: Vec<f64> = (0..m).map(|_| d.power_of_two()).collect();
    let a = (0..m)
        .map(|i| (0..m).map(|j| if i == j { diag[i] } else { 0.0 }).collect())
        .collect();
    let b = (0..m).map(|i| z[i] + g[i] / (2.0 * diag[i])).collect();
    fs.push(Objective::Quadratic { a, b });
    (fs, z)
}

fn formation_problem(m: usize, n: usize, d: &mut Draw) -> (Vec<Objective>, Vec<f64>) {
    let z = d.vector(m, 4.0);
    let formation = |d: &mut Draw, iota1: f64, source: Vec<f64>| Objective::Formation {
        iota1,
        iota2: (d.int().rem_euclid(8) + 1) as f64 / 8.0,
        source,
        offset: d.vector(m, 4.0),
        initial_output: d.vector(m, 4.0),
    };
    let mut fs: Vec<Objective> = (1..n)
        .map(|_| {
            let iota1 = d.int().rem_euclid(9) as f64 / 8.0;
            let source = d.vector(m, 4.0);
            formation(d, iota1, source)
        })
        .collect();
    let g = gradient_sum(&fs, &z);
    let iota1 = d.power_of_two();
    let mut last = formation(d, iota1, vec![0.0; m]);
    if let Objective::Formation {
        iota2,
        source,
        offset,
        initial_output,
        ..
    } = &mut last
    {
        for i in 0..m {
            let w = z[i] + offset[i];
            let rest = g[i] + 2.0 * *iota2 * (w - initial_output[i]);
            source[i] = w + rest / (2.0 * iota1);
        }
    }
    fs.push(last);
    (fs, z)
}

fn exp_quadratic_problem(m: usize, pairs: usize, d: &mut Draw) -> (Vec<Objective>, Vec<f64>) {
    let z = d.vector(m, 4.0);
    let mut fs = Vec::new();
    for _ in 0..pairs {
        // Keep the exponent moderate: d' P d <= m * 16 * (1/16)^2 * ... a few units.
        let p: Vec<Vec<f64>> = d
            .spd(m)
            .into_iter()
            .map(|r| r.into_iter().map(|x| x / 8.0).collect())
            .collect();
        let dir = d.vector(m, 16.0);
        for sign in [1.0, -1.0] {
            fs.push(Objective::ExpQuadratic {
                p: p.clone(),
                zd2: (0..m).map(|i| z[i] + sign * dir[i]).collect(),
                q: d.spd(m),
                zd1: d.vector(m, 4.0),
                delta: d.dyadic(4.0),
            });
        }
    }
    // The exponential terms cancel at z (exactly); the last agent's quadratic term absorbs
    // the other quadratic terms' gradient, which is exact in dyadic arithmetic.
    let last = fs.len() - 1;
    let quadratic_part = |f: &Objective| match f {
        Objective::ExpQuadratic { q, zd1, .. } => Objective::Quadratic {
            a: q.clone(),
            b: zd1.clone(),
        },
        _ => unreachable!(),
    };
    let others: Vec<Objective> = fs[..last].iter().map(quadratic_part).collect();
    let g = gradient_sum(&others, &z);
    let diag: Vec<f64> = (0..m).map(|_| d.power_of_two()).collect();
    if let Objective::ExpQuadratic { q, zd1, .. } = &mut fs[last] {
        *q = (0..m)
            .map(|i| (0..m).map(|j| if i == j { diag[i] } else { 0.0 }).collect())
            .collect();
        *zd1 = (0..m).map(|i| z[i] + g[i] / (2.0 * diag[i])).collect();
    }
    (fs, z)
}

fn least_squares_problem(m: usize, n: usize, d: &mut Draw) -> (Vec<Objective>, Vec<f64>) {
    let z = d.vector(m, 4.0);
    let mut fs: Vec<Objective> = (1..n)
        .map(|_| {
            let rows = (d.int().rem_euclid(4)) as usize;
            let x: Vec<f64> = (0..rows * m).map(|_| d.dyadic(4.0)).collect();
            Objective::LeastSquares(DataFit {
                features: DMatrix::from_row_slice(rows, m, &x),
                targets: d.vector(rows, 4.0),
                lambda: (d.int().rem_euclid(3) + 1) as f64 / 4.0,
            })
        })
        .collect();
    let g = gradient_sum(&fs, &z);
    let c = d.power_of_two();
    let lambda = d.int().rem_euclid(3) as f64 / 4.0;
    // Gradient of the last at z: c^2 z - c y + lambda z = -g.
    let targets = (0..m)
        .map(|i| (c * c * z[i] + lambda * z[i] + g[i]) / c)
        .collect();
    fs.push(Objective::LeastSquares(DataFit {
        features: DMatrix::identity(m, m) * c,
        targets,
        lambda,
    }));
    (fs, z)
}

fn logistic_problem(m: usize, n: usize, d: &mut Draw) -> (Vec<Objective>, Vec<f64>) {
    let mut signed_sum = vec![0.0; m];
    let mut fs = Vec::new();
    for agent in 0..n {
        let rows = 1 + d.int().rem_euclid(4) as usize;
        let mut x: Vec<f64> = (0..rows * m).map(|_| d.dyadic(4.0)).collect();
        let mut labels: Vec<f64> = (0..rows)
            .map(|_| if d.int() >= 0 { 1.0 } else { -1.0 })
            .collect();
        let last_row = if agent + 1 == n { rows - 1 } else { rows };
        for r in 0..last_row {
            for c in 0..m {
                signed_sum[c] += labels[r] * x[r * m + c];
            }
        }
        if agent + 1 == n {
            // The last sample balances every other: sum_k l_k x_k = 0.
            labels[rows - 1] = 1.0;
            for c in 0..m {
                x[(rows - 1) * m + c] = -signed_sum[c];
            }
        }
        fs.push(Objective::Logistic(DataFit {
            features: DMatrix::from_row_slice(rows, m, &x),
            targets: labels,
            lambda: (d.int().rem_euclid(4) + 1) as f64 / 8.0,
        }));
    }
    (fs, vec![0.0; m])
}

/// Solve from a start `start_offset` away from `z_true` and compare.
fn check(fs: &[Objective], z_true: &[f64], start_offset: &[f64]) -> Result<(), TestCaseError> {
    let m = z_true.len();
    for f in fs {
        prop_assert!(f.validate(m).is_ok(), "{:?}", f.validate(m));
    }
    let g = gradient_sum(fs, z_true);
    if !fs
        .iter()
        .any(|f| matches!(f, Objective::ExpQuadratic { .. }))
    {
        // Every term is dyadic: the construction is exact in f64 too. (The exponential
        // terms cancel in exact arithmetic; their f64 sum depends on the order.)
        prop_assert!(
            g.iter().all(|&x| x == 0.0),
            "the construction must make the summed gradient vanish exactly: {g:?}"
        );
    }
    let start: Vec<f64> = z_true
        .iter()
        .zip(start_offset)
        .map(|(z, o)| z + o)
        .collect();
    let opt = solve(fs, &start);
    prop_assert!(opt.is_some(), "the solver failed from {start:?} on {fs:?}");
    let opt = opt.unwrap();
    let scale = 1.0 + z_true.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    let err = z_true
        .iter()
        .zip(&opt.z)
        .fold(0.0f64, |a, (t, z)| a.max((t - z).abs()));
    prop_assert!(
        err <= 1e-15 * scale,
        "|z* - z_true| = {err:e} > 1e-15 (1 + |z_true|) = {:e}; z* = {:?}, z_true = {z_true:?}, {} iterations",
        1e-15 * scale,
        opt.z,
        opt.iterations
    );
    Ok(())
}

fn config() -> ProptestConfig {
    ProptestConfig {
        failure_persistence: Some(Box::new(FileFailurePersistence::WithSource(
            "proptest-regressions",
        ))),
        ..ProptestConfig::default()
    }
}

fn offset(m: usize, d: &mut Draw, denom: f64) -> Vec<f64> {
    d.vector(m, denom)
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn quadratic_optima_are_exact(
        m in 1usize..=4, n in 2usize..=5, pool in prop::collection::vec(-16i32..=16, 64..128)
    ) {
        let mut d = Draw::new(pool);
        let (fs, z) = quadratic_problem(m, n, &mut d);
        let o = offset(m, &mut d, 1.0);
        check(&fs, &z, &o)?;
    }

    #[test]
    fn formation_optima_are_exact(
        m in 1usize..=3, n in 2usize..=6, pool in prop::collection::vec(-16i32..=16, 64..128)
    ) {
        let mut d = Draw::new(pool);
        let (fs, z) = formation_problem(m, n, &mut d);
        let o = offset(m, &mut d, 1.0);
        check(&fs, &z, &o)?;
    }

    #[test]
    fn exp_quadratic_optima_are_exact(
        m in 1usize..=3, pairs in 1usize..=3, pool in prop::collection::vec(-16i32..=16, 64..160)
    ) {
        let mut d = Draw::new(pool);
        let (fs, z) = exp_quadratic_problem(m, pairs, &mut d);
        let o = offset(m, &mut d, 8.0);
        check(&fs, &z, &o)?;
    }

    #[test]
    fn least_squares_optima_are_exact(
        m in 1usize..=4, n in 2usize..=5, pool in prop::collection::vec(-16i32..=16, 64..160)
    ) {
        let mut d = Draw::new(pool);
        let (fs, z) = least_squares_problem(m, n, &mut d);
        let o = offset(m, &mut d, 1.0);
        check(&fs, &z, &o)?;
    }

    #[test]
    fn logistic_optima_are_exact(
        m in 1usize..=4, n in 2usize..=5, pool in prop::collection::vec(-16i32..=16, 64..160)
    ) {
        let mut d = Draw::new(pool);
        let (fs, z) = logistic_problem(m, n, &mut d);
        let o = offset(m, &mut d, 4.0);
        check(&fs, &z, &o)?;
    }
}

/// The case: Example 2's family with `Q_i` chosen so that the optimum is a chosen
/// point; `z*` used to be off by about 1e-11 there.
#[test]
fn example2_like_exp_quadratic_lands_on_its_constructed_optimum() {
    let mut d = Draw::new((-16..=16).collect());
    let (fs, z) = exp_quadratic_problem(2, 3, &mut d);
    let opt = solve(&fs, &[0.0, 0.0]).unwrap();
    for (a, b) in opt.z.iter().zip(&z) {
        assert!(
            (a - b).abs() <= 1e-15 * (1.0 + b.abs()),
            "{:?} vs {z:?}",
            opt.z
        );
    }
}
