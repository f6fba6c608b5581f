//! The distributed optimum-seeking generator (eqs. dot_varpi_i-1, dot_p_i) of one agent, in the
//! natural clock `s`:
//!
//! `d varpi_i/ds = -(sum_j a_ij (varpi_i - varpi_j) + grad f_i(varpi_i) + p_i)`,
//! `d p_i/ds = sum_j a_ij (varpi_i - varpi_j)`.
//!
//! It is integrated with an explicit Runge-Kutta scheme, one stage at a time: every stage needs
//! only the neighbours' `varpi` at the current stage point, so one stage is one exchange round
//! of the distributed runtime. The in-process simulator calls exactly the same code, so both
//! perform the same floating-point operations.

use crate::objective::Objective;
use serde::{Deserialize, Serialize};

/// Explicit Runge-Kutta scheme of the generator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Scheme {
    /// Forward Euler (1 stage).
    Euler,
    /// Heun's method (2 stages, order 2).
    Heun,
    /// Classic Runge-Kutta (4 stages, order 4); the default.
    #[default]
    Rk4,
}

impl Scheme {
    /// The scheme's name as written in `schedule.scheme` (its serde form).
    pub fn name(self) -> &'static str {
        match self {
            Scheme::Euler => "euler",
            Scheme::Heun => "heun",
            Scheme::Rk4 => "rk4",
        }
    }

    /// Number of stages, i.e. exchange rounds per tick.
    pub fn stages(self) -> usize {
        match self {
            Scheme::Euler => 1,
            Scheme::Heun => 2,
            Scheme::Rk4 => 4,
        }
    }

    /// Coefficient `a[stage][l]` of the Butcher tableau (explicit: `l < stage`).
    pub fn a(self, stage: usize, l: usize) -> f64 {
        match (self, stage, l) {
            (Scheme::Heun, 1, 0) => 1.0,
            (Scheme::Rk4, 1, 0) | (Scheme::Rk4, 2, 1) => 0.5,
            (Scheme::Rk4, 3, 2) => 1.0,
            _ => 0.0,
        }
    }

    /// Weight `b[l]`.
    pub fn b(self, l: usize) -> f64 {
        match (self, l) {
            (Scheme::Euler, _) => 1.0,
            (Scheme::Heun, _) => 0.5,
            (Scheme::Rk4, 0) | (Scheme::Rk4, 3) => 1.0 / 6.0,
            (Scheme::Rk4, _) => 1.0 / 3.0,
        }
    }

    /// The scheme's stability interval on the negative real axis: a step `h` is stable on the
    /// test equation `y' = -r y` (`r >= 0`) exactly when `h r <= stability_bound()`. Euler and
    /// Heun: 2; RK4: 2.785..., the real root of `24 + 12 x + 4 x^2 + x^3 = 0` (where its
    /// stability polynomial [`Scheme::amplification`] equals 1), negated.
    ///
    /// For each of the three schemes the disk `|z + b/2| <= b/2` (`b` this bound) lies inside
    /// the whole stability region in the complex plane as well (tested below): a step whose
    /// `h z` stays in that disk for every eigenvalue `z` of the linearisation is stable.
    pub fn stability_bound(self) -> f64 {
        match self {
            Scheme::Euler | Scheme::Heun => 2.0,
            #[allow(clippy::excessive_precision)]
            Scheme::Rk4 => 2.785_293_563_405_282,
        }
    }

    /// The stability polynomial `R(z)`: one step of size `h` multiplies a solution of
    /// `y' = lambda y` by `R(h lambda)` (real `z` here). These schemes have as many stages as
    /// their order, so `R` is the Taylor polynomial of `exp` of that degree.
    pub fn amplification(self, z: f64) -> f64 {
        let mut term = 1.0;
        let mut sum = 1.0;
        for j in 1..=self.stages() {
            term *= z / j as f64;
            sum += term;
        }
        sum
    }

    /// Node `c[stage]`: the stage point is `s + c h`.
    pub fn c(self, stage: usize) -> f64 {
        match (self, stage) {
            (Scheme::Heun, 1) | (Scheme::Rk4, 3) => 1.0,
            (Scheme::Rk4, 1) | (Scheme::Rk4, 2) => 0.5,
            _ => 0.0,
        }
    }

    /// Continuous-extension weights `b_l(theta)` and their derivatives `b_l'(theta)`, for the
    /// dense output `y(s + theta h) = y(s) + h sum_l b_l(theta) k_l` (order 3 for RK4).
    pub fn dense_weights(self, theta: f64) -> ([f64; 4], [f64; 4]) {
        let t = theta;
        match self {
            Scheme::Euler => ([t, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]),
            Scheme::Heun => (
                [t - 0.5 * t * t, 0.5 * t * t, 0.0, 0.0],
                [1.0 - t, t, 0.0, 0.0],
            ),
            Scheme::Rk4 => {
                let (t2, t3) = (t * t, t * t * t);
                let mid = t2 - 2.0 * t3 / 3.0;
                let dmid = 2.0 * t - 2.0 * t2;
                (
                    [
                        t - 1.5 * t2 + 2.0 * t3 / 3.0,
                        mid,
                        mid,
                        -0.5 * t2 + 2.0 * t3 / 3.0,
                    ],
                    [1.0 - 3.0 * t + 2.0 * t2, dmid, dmid, -t + 2.0 * t2],
                )
            }
        }
    }
}

/// One neighbour as the generator sees it: its graph weight.
pub type Weight = f64;

/// The generator state of one agent over one tick.
#[derive(Debug, Clone)]
pub struct Generator {
    scheme: Scheme,
    /// `varpi_i` at the tick start.
    varpi: Vec<f64>,
    /// `p_i` at the tick start.
    p: Vec<f64>,
    /// `varpi_i` at the current stage point (the value published for this stage).
    stage_varpi: Vec<f64>,
    /// `p_i` at the current stage point.
    stage_p: Vec<f64>,
    /// Stage slopes `d varpi/ds` (one per stage).
    k_varpi: Vec<Vec<f64>>,
    /// Stage slopes `d p/ds`.
    k_p: Vec<Vec<f64>>,
    grad: Vec<f64>,
}

/// The polynomial that describes `varpi_i` over the tick just completed.
#[derive(Debug, Clone)]
pub struct DenseOutput {
    scheme: Scheme,
    /// `varpi_i` at the tick start.
    pub varpi0: Vec<f64>,
    /// Step in `s`.
    pub h: f64,
    /// Stage slopes `d varpi/ds`.
    pub k: Vec<Vec<f64>>,
}

impl DenseOutput {
    /// A constant `value` over a step of `h` (zero slopes): the held reference of a loop whose
    /// generator has come to rest in `f64` (see `engine`).
    pub fn constant(scheme: Scheme, value: Vec<f64>, h: f64) -> Self {
        let m = value.len();
        DenseOutput {
            scheme,
            varpi0: value,
            h,
            k: vec![vec![0.0; m]; scheme.stages()],
        }
    }

    /// `varpi_i(s0 + theta h)` and `d varpi_i/ds` there.
    pub fn eval(&self, theta: f64, value: &mut [f64], ds_slope: &mut [f64]) {
        let (b, db) = self.scheme.dense_weights(theta);
        for i in 0..value.len() {
            let mut v = 0.0;
            let mut d = 0.0;
            for (l, k) in self.k.iter().enumerate() {
                v += b[l] * k[i];
                d += db[l] * k[i];
            }
            value[i] = self.varpi0[i] + self.h * v;
            ds_slope[i] = d;
        }
    }
}

impl Generator {
    /// A generator at `varpi(t0)`, `p(t0)`.
    pub fn new(scheme: Scheme, varpi0: Vec<f64>, p0: Vec<f64>) -> Self {
        let m = varpi0.len();
        let stages = scheme.stages();
        Generator {
            scheme,
            stage_varpi: varpi0.clone(),
            stage_p: p0.clone(),
            varpi: varpi0,
            p: p0,
            k_varpi: vec![vec![0.0; m]; stages],
            k_p: vec![vec![0.0; m]; stages],
            grad: vec![0.0; m],
        }
    }

    /// The scheme in use.
    pub fn scheme(&self) -> Scheme {
        self.scheme
    }

    /// `varpi_i` at the start of the current tick.
    pub fn varpi(&self) -> &[f64] {
        &self.varpi
    }

    /// `p_i` at the start of the current tick (private: never published).
    pub fn p(&self) -> &[f64] {
        &self.p
    }

    /// Add `delta` to `p_i` at the start of the current tick (before its first stage): the
    /// masked privacy mode's offset of `p_i(t0)`.
    pub fn shift_p(&mut self, delta: &[f64]) {
        for ((p, sp), d) in self.p.iter_mut().zip(&mut self.stage_p).zip(delta) {
            *p += d;
            *sp = *p;
        }
    }

    /// The value this agent publishes for the current stage point.
    pub fn stage_varpi(&self) -> &[f64] {
        &self.stage_varpi
    }

    /// Evaluate stage `stage` of a step of size `h`, given the neighbours' `varpi` at this
    /// stage point with their weights. Returns `true` when the step is complete (the tick
    /// start has moved to `s + h`). Afterwards [`Self::stage_varpi`] is the value to publish
    /// for the next round.
    pub fn stage(
        &mut self,
        stage: usize,
        h: f64,
        neighbours: &[(&[f64], Weight)],
        objective: &Objective,
    ) -> bool {
        let m = self.varpi.len();
        objective.gradient(&self.stage_varpi, &mut self.grad);
        for i in 0..m {
            let mut lap = 0.0;
            for (varpi_j, w) in neighbours {
                lap += w * (self.stage_varpi[i] - varpi_j[i]);
            }
            self.k_varpi[stage][i] = -(lap + self.grad[i] + self.stage_p[i]);
            self.k_p[stage][i] = lap;
        }
        let stages = self.scheme.stages();
        if stage + 1 < stages {
            let next = stage + 1;
            for i in 0..m {
                let (mut dv, mut dp) = (0.0, 0.0);
                for l in 0..next {
                    let a = self.scheme.a(next, l);
                    dv += a * self.k_varpi[l][i];
                    dp += a * self.k_p[l][i];
                }
                self.stage_varpi[i] = self.varpi[i] + h * dv;
                self.stage_p[i] = self.p[i] + h * dp;
            }
            false
        } else {
            for i in 0..m {
                let (mut dv, mut dp) = (0.0, 0.0);
                for l in 0..stages {
                    let b = self.scheme.b(l);
                    dv += b * self.k_varpi[l][i];
                    dp += b * self.k_p[l][i];
                }
                self.stage_varpi[i] = self.varpi[i] + h * dv;
                self.stage_p[i] = self.p[i] + h * dp;
            }
            true
        }
    }

    /// After a completed step: the dense output of the step, and move the tick start to its end.
    pub fn finish_step(&mut self, h: f64) -> DenseOutput {
        let dense = DenseOutput {
            scheme: self.scheme,
            varpi0: std::mem::replace(&mut self.varpi, self.stage_varpi.clone()),
            h,
            k: self.k_varpi.clone(),
        };
        self.p.clone_from(&self.stage_p);
        dense
    }

    /// Whether every number of the state is finite.
    pub fn is_finite(&self) -> bool {
        self.stage_varpi
            .iter()
            .chain(&self.stage_p)
            .all(|x| x.is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two agents on one edge with scalar quadratics: compare with the exact linear solution's
    /// fixed point and check the order of each scheme on a smooth problem.
    fn run(scheme: Scheme, h: f64, steps: usize) -> Vec<f64> {
        let f1 = Objective::Quadratic {
            a: vec![vec![1.0]],
            b: vec![1.0],
        };
        let f2 = Objective::Quadratic {
            a: vec![vec![2.0]],
            b: vec![-1.0],
        };
        let mut g1 = Generator::new(scheme, vec![0.0], vec![0.0]);
        let mut g2 = Generator::new(scheme, vec![0.0], vec![0.0]);
        for _ in 0..steps {
            for st in 0..scheme.stages() {
                let v1 = g1.stage_varpi().to_vec();
                let v2 = g2.stage_varpi().to_vec();
                g1.stage(st, h, &[(&v2, 1.0)], &f1);
                g2.stage(st, h, &[(&v1, 1.0)], &f2);
            }
            g1.finish_step(h);
            g2.finish_step(h);
        }
        vec![g1.varpi()[0], g2.varpi()[0], g1.p()[0] + g2.p()[0]]
    }

    #[test]
    fn converges_to_the_optimum_with_zero_sum_p() {
        // Optimum of (z-1)^2 + 2(z+1)^2: z* = (1 - 2)/3 = -1/3.
        for scheme in [Scheme::Euler, Scheme::Heun, Scheme::Rk4] {
            let out = run(scheme, 0.05, 4000);
            assert!((out[0] + 1.0 / 3.0).abs() < 1e-12, "{scheme:?} {out:?}");
            assert!((out[1] + 1.0 / 3.0).abs() < 1e-12);
            assert!(out[2].abs() < 1e-14, "sum of p must stay zero");
        }
    }

    #[test]
    fn schemes_have_their_order() {
        let s_end = 2.0;
        for (scheme, order) in [
            (Scheme::Euler, 1.0),
            (Scheme::Heun, 2.0),
            (Scheme::Rk4, 4.0),
        ] {
            let reference = run(Scheme::Rk4, s_end / 4096.0, 4096);
            let coarse = run(scheme, s_end / 32.0, 32);
            let fine = run(scheme, s_end / 64.0, 64);
            let ratio = (coarse[0] - reference[0]).abs() / (fine[0] - reference[0]).abs();
            let observed = ratio.log2();
            // At least the scheme's order (a linear problem may converge faster).
            assert!(
                observed > order - 0.3,
                "{scheme:?}: observed order {observed}"
            );
        }
    }

    #[test]
    fn scheme_names_are_their_file_form() {
        #[derive(serde::Deserialize)]
        struct File {
            scheme: Scheme,
        }
        for scheme in [Scheme::Euler, Scheme::Heun, Scheme::Rk4] {
            let file: File = toml::from_str(&format!("scheme = \"{}\"", scheme.name())).unwrap();
            assert_eq!(file.scheme, scheme);
        }
    }

    #[test]
    fn stability_bounds_end_the_stable_interval_of_the_real_axis() {
        for scheme in [Scheme::Euler, Scheme::Heun, Scheme::Rk4] {
            let b = scheme.stability_bound();
            let edge = scheme.amplification(-b).abs();
            assert!((edge - 1.0).abs() < 1e-14, "{scheme:?}: |R(-b)| = {edge}");
            for j in 1..1000 {
                let z = -b * j as f64 / 1000.0;
                assert!(scheme.amplification(z).abs() <= 1.0, "{scheme:?} at {z}");
            }
            assert!(scheme.amplification(-b * 1.001).abs() > 1.0, "{scheme:?}");
        }
        // A hand check: Euler's R(z) = 1 + z; Heun's R(-2) = 1 - 2 + 2 = 1.
        assert_eq!(Scheme::Euler.amplification(-0.5), 0.5);
        assert_eq!(Scheme::Heun.amplification(-2.0), 1.0);
    }

    /// The disk `|z + b/2| <= b/2` lies inside each scheme's stability region: sampled on its
    /// boundary circle, with the complex stability polynomial.
    #[test]
    fn the_disk_on_the_stable_interval_is_stable() {
        use nalgebra::Complex;
        for scheme in [Scheme::Euler, Scheme::Heun, Scheme::Rk4] {
            let r = scheme.stability_bound() / 2.0;
            for j in 0..=4000 {
                let theta = std::f64::consts::TAU * j as f64 / 4000.0;
                let z = Complex::new(-r + r * theta.cos(), r * theta.sin());
                let (mut term, mut sum) = (Complex::new(1.0, 0.0), Complex::new(1.0, 0.0));
                for k in 1..=scheme.stages() {
                    term *= z / k as f64;
                    sum += term;
                }
                assert!(
                    sum.norm() <= 1.0 + 1e-12,
                    "{scheme:?} at {z}: {}",
                    sum.norm()
                );
            }
        }
    }

    #[test]
    fn dense_output_matches_the_step_ends() {
        for scheme in [Scheme::Euler, Scheme::Heun, Scheme::Rk4] {
            let (b0, _) = scheme.dense_weights(0.0);
            let (b1, _) = scheme.dense_weights(1.0);
            assert!(b0.iter().all(|&b| b == 0.0));
            for (l, b) in b1.iter().enumerate().take(scheme.stages()) {
                assert!((b - scheme.b(l)).abs() < 1e-15);
            }
            // Derivative weights integrate to the weights: check by a finite difference.
            let theta = 0.37;
            let (bp, _) = scheme.dense_weights(theta + 1e-6);
            let (bm, _) = scheme.dense_weights(theta - 1e-6);
            let (_, db) = scheme.dense_weights(theta);
            for l in 0..4 {
                assert!(((bp[l] - bm[l]) / 2e-6 - db[l]).abs() < 1e-8);
            }
        }
    }
}
