//! Gradients in double-double precision, for the judge's iterative refinement.
//!
//! The centralised solver ([`crate::solver`]) must be more accurate than what it judges. In
//! `f64` the summed gradient `sum_i grad f_i(z)` has a rounding error of order
//! `eps sum_i ||grad f_i(z)||`, which can hide a displacement of `z` by several ulps once the
//! agents' gradients are large against the Hessian. Evaluated here in double-double
//! arithmetic (a pair `hi + lo`, about 106 bits; error-free sums and products with `mul_add`),
//! the residual resolves `z` to its last bit, and Newton steps with the `f64` Hessian
//! converge to the `f64` point nearest the optimum (classical mixed-precision refinement).
//! `exp` and the sigmoid are evaluated in double-double too (argument reduction by `ln 2` and
//! a Taylor series), so every family is covered.

use crate::data_fit::DataFit;
use crate::objective::Objective;

/// A double-double number `hi + lo` with `|lo| <= ulp(hi) / 2`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dd {
    /// The leading part, the `f64` nearest the value.
    pub hi: f64,
    /// The trailing part.
    pub lo: f64,
}

fn two_sum(a: f64, b: f64) -> (f64, f64) {
    let s = a + b;
    let bb = s - a;
    (s, (a - (s - bb)) + (b - bb))
}

fn quick_two_sum(a: f64, b: f64) -> Dd {
    let s = a + b;
    Dd {
        hi: s,
        lo: b - (s - a),
    }
}

/// `ln 2` as a double-double.
const LN2: Dd = Dd {
    hi: std::f64::consts::LN_2,
    lo: 2.319_046_813_846_299_6e-17,
};

impl Dd {
    /// Zero.
    pub const ZERO: Dd = Dd { hi: 0.0, lo: 0.0 };

    /// An `f64` as a double-double.
    pub fn of(x: f64) -> Dd {
        Dd { hi: x, lo: 0.0 }
    }

    /// The nearest `f64`.
    pub fn value(self) -> f64 {
        self.hi + self.lo
    }

    /// `self + other`.
    pub fn plus(self, other: Dd) -> Dd {
        let (s, e) = two_sum(self.hi, other.hi);
        let (t, f) = two_sum(self.lo, other.lo);
        let r = quick_two_sum(s, e + t);
        quick_two_sum(r.hi, r.lo + f)
    }

    /// `self - other`.
    pub fn minus(self, other: Dd) -> Dd {
        self.plus(other.negated())
    }

    /// `-self`.
    pub fn negated(self) -> Dd {
        Dd {
            hi: -self.hi,
            lo: -self.lo,
        }
    }

    /// `self * other`.
    pub fn times(self, other: Dd) -> Dd {
        let p = self.hi * other.hi;
        let e = self.hi.mul_add(other.hi, -p);
        quick_two_sum(p, e + (self.hi * other.lo + self.lo * other.hi))
    }

    /// `self * x`.
    pub fn scale(self, x: f64) -> Dd {
        self.times(Dd::of(x))
    }

    /// `self / other`.
    pub fn over(self, other: Dd) -> Dd {
        let q1 = self.hi / other.hi;
        let r = self.minus(other.scale(q1));
        let q2 = r.hi / other.hi;
        let r = r.minus(other.scale(q2));
        let q3 = r.hi / other.hi;
        quick_two_sum(q1, q2).plus(Dd::of(q3))
    }

    /// `exp(self)`: `2^k exp(r)` with `r = self - k ln 2`, `|r| <= ln 2 / 2`, by its Taylor
    /// series (27 terms: the remainder is below `1e-33`).
    pub fn exp(self) -> Dd {
        if self.hi < -745.2 {
            return Dd::ZERO;
        }
        if self.hi > 709.8 {
            return Dd::of(f64::INFINITY);
        }
        let k = (self.hi / LN2.hi).round();
        let r = self.minus(LN2.scale(k));
        let mut term = Dd::of(1.0);
        let mut sum = Dd::of(1.0);
        for n in 1..=27 {
            term = term.times(r).over(Dd::of(n as f64));
            sum = sum.plus(term);
        }
        let k = k as i32;
        let (a, b) = (k / 2, k - k / 2);
        sum.scale(2f64.powi(a)).scale(2f64.powi(b))
    }
}

/// `sum_j m_ij v_j` for each row, in double-double.
fn mat_vec(m: &[Vec<f64>], v: &[Dd]) -> Vec<Dd> {
    m.iter()
        .map(|row| {
            row.iter()
                .zip(v)
                .fold(Dd::ZERO, |acc, (mij, vj)| acc.plus(vj.scale(*mij)))
        })
        .collect()
}

fn diff(z: &[f64], c: &[f64]) -> Vec<Dd> {
    z.iter()
        .zip(c)
        .map(|(z, c)| Dd::of(*z).minus(Dd::of(*c)))
        .collect()
}

/// `x_k' z` for sample `k`.
fn margin(fit: &DataFit, k: usize, z: &[f64]) -> Dd {
    z.iter().enumerate().fold(Dd::ZERO, |acc, (c, zc)| {
        acc.plus(Dd::of(fit.features[(k, c)]).scale(*zc))
    })
}

/// `1 / (1 + exp(-t))`, without overflow.
fn sigmoid(t: Dd) -> Dd {
    let one = Dd::of(1.0);
    if t.hi >= 0.0 {
        one.over(one.plus(t.negated().exp()))
    } else {
        let e = t.exp();
        e.over(one.plus(e))
    }
}

/// `grad f(z)` in double-double precision (the same formulas as
/// [`Objective::gradient`]).
pub fn gradient(f: &Objective, z: &[f64]) -> Vec<Dd> {
    let m = z.len();
    match f {
        Objective::Quadratic { a, b } => mat_vec(a, &diff(z, b))
            .into_iter()
            .map(|x| x.scale(2.0))
            .collect(),
        Objective::Formation {
            iota1,
            iota2,
            source,
            offset,
            initial_output,
        } => (0..m)
            .map(|i| {
                let w = Dd::of(z[i]).plus(Dd::of(offset[i]));
                let a = w.minus(Dd::of(source[i])).scale(2.0 * iota1);
                let b = w.minus(Dd::of(initial_output[i])).scale(2.0 * iota2);
                a.plus(b)
            })
            .collect(),
        Objective::ExpQuadratic { p, zd2, q, zd1, .. } => {
            let d2 = diff(z, zd2);
            let d1 = diff(z, zd1);
            let pd2 = mat_vec(p, &d2);
            let exponent = d2
                .iter()
                .zip(&pd2)
                .fold(Dd::ZERO, |acc, (d, pd)| acc.plus(d.times(*pd)));
            let e2 = exponent.exp().scale(2.0);
            let qd1 = mat_vec(q, &d1);
            pd2.iter()
                .zip(&qd1)
                .map(|(pd, qd)| pd.times(e2).plus(qd.scale(2.0)))
                .collect()
        }
        Objective::LeastSquares(fit) => {
            let mut out: Vec<Dd> = z.iter().map(|zc| Dd::of(fit.lambda).scale(*zc)).collect();
            for k in 0..fit.samples() {
                let r = margin(fit, k, z).minus(Dd::of(fit.targets[k]));
                for (c, o) in out.iter_mut().enumerate() {
                    *o = o.plus(r.scale(fit.features[(k, c)]));
                }
            }
            out
        }
        Objective::Logistic(fit) => {
            let mut out: Vec<Dd> = z.iter().map(|zc| Dd::of(fit.lambda).scale(*zc)).collect();
            for k in 0..fit.samples() {
                let l = fit.targets[k];
                let w = sigmoid(margin(fit, k, z).scale(-l)).scale(-l);
                for (c, o) in out.iter_mut().enumerate() {
                    *o = o.plus(w.scale(fit.features[(k, c)]));
                }
            }
            out
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_is_accurate_beyond_f64() {
        // exp(1) = 2.718281828459045 + 1.4456468917292502e-16 (e to 32 digits:
        // 2.7182818284590452353602874713527).
        let e = Dd::of(1.0).exp();
        assert_eq!(e.hi, std::f64::consts::E);
        assert!((e.lo - 1.445_646_891_729_250_2e-16).abs() < 1e-31);
        // exp(a) exp(-a) = 1 to double-double accuracy.
        for a in [-30.0, -1.5, 0.3, 7.25, 40.0] {
            let p = Dd::of(a).exp().times(Dd::of(-a).exp());
            assert!((p.minus(Dd::of(1.0))).value().abs() < 1e-30, "{a}: {p:?}");
        }
    }

    #[test]
    fn gradients_agree_with_the_f64_ones() {
        let fs = [
            Objective::Quadratic {
                a: vec![vec![2.0, 0.3], vec![0.3, 1.0]],
                b: vec![1.0, -2.0],
            },
            Objective::ExpQuadratic {
                p: vec![vec![1.1, 0.05], vec![0.05, 0.9]],
                zd2: vec![0.5, 0.5],
                q: vec![vec![1.0, 0.05], vec![0.05, 1.2]],
                zd1: vec![1.0, 1.0],
                delta: 1.0,
            },
            Objective::Logistic(DataFit {
                features: nalgebra::DMatrix::from_row_slice(2, 2, &[1.0, 2.0, -0.5, 3.0]),
                targets: vec![1.0, -1.0],
                lambda: 0.5,
            }),
        ];
        let z = [0.3, -0.7];
        for f in &fs {
            let mut g = [0.0; 2];
            f.gradient(&z, &mut g);
            for (a, b) in gradient(f, &z).iter().zip(g) {
                assert!((a.value() - b).abs() <= 1e-14 * b.abs().max(1.0), "{f:?}");
            }
        }
    }
}
