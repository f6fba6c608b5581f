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
    /// Bogacki-Shampine 3(2): 4 stages, order 3 with an embedded order-2 error estimate (its
    /// last stage is the slope at the step's end); dense output: the cubic Hermite
    /// interpolant.
    Bs32,
    /// Dormand-Prince 5(4): 7 stages, order 5 with an embedded order-4 error estimate (its
    /// last stage is the slope at the step's end); dense output: Dormand and Prince's
    /// continuous extension of order 4.
    Dp54,
}

/// The most stages of any scheme (Dormand-Prince 5(4)).
pub const MAX_STAGES: usize = 7;

/// Bogacki-Shampine 3(2): `a` (row by row), `b`, `b - b_hat`.
const BS32_A: [[f64; 3]; 4] = [
    [0.0, 0.0, 0.0],
    [0.5, 0.0, 0.0],
    [0.0, 0.75, 0.0],
    [2.0 / 9.0, 1.0 / 3.0, 4.0 / 9.0],
];
const BS32_B: [f64; 4] = [2.0 / 9.0, 1.0 / 3.0, 4.0 / 9.0, 0.0];
const BS32_E: [f64; 4] = [
    2.0 / 9.0 - 7.0 / 24.0,
    1.0 / 3.0 - 0.25,
    4.0 / 9.0 - 1.0 / 3.0,
    -0.125,
];

/// Dormand-Prince 5(4): `a` (row by row), `b`, `b - b_hat`, and the weights `d` of the
/// continuous extension's last term.
const DP54_A: [[f64; 6]; 7] = [
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.2, 0.0, 0.0, 0.0, 0.0, 0.0],
    [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
    [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
    [
        19372.0 / 6561.0,
        -25360.0 / 2187.0,
        64448.0 / 6561.0,
        -212.0 / 729.0,
        0.0,
        0.0,
    ],
    [
        9017.0 / 3168.0,
        -355.0 / 33.0,
        46732.0 / 5247.0,
        49.0 / 176.0,
        -5103.0 / 18656.0,
        0.0,
    ],
    [
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
    ],
];
const DP54_B: [f64; 7] = [
    35.0 / 384.0,
    0.0,
    500.0 / 1113.0,
    125.0 / 192.0,
    -2187.0 / 6784.0,
    11.0 / 84.0,
    0.0,
];
const DP54_E: [f64; 7] = [
    71.0 / 57600.0,
    0.0,
    -71.0 / 16695.0,
    71.0 / 1920.0,
    -17253.0 / 339200.0,
    22.0 / 525.0,
    -1.0 / 40.0,
];
const DP54_C: [f64; 7] = [0.0, 0.2, 0.3, 0.8, 8.0 / 9.0, 1.0, 1.0];
#[allow(clippy::excessive_precision)]
const DP54_D: [f64; 7] = [
    -12715105075.0 / 11282082432.0,
    0.0,
    87487479700.0 / 32700410799.0,
    -10690763975.0 / 1880347072.0,
    701980252875.0 / 199316789632.0,
    -1453857185.0 / 822651844.0,
    69997945.0 / 29380423.0,
];

impl Scheme {
    /// The scheme's name as written in `schedule.scheme` (its serde form).
    pub fn name(self) -> &'static str {
        match self {
            Scheme::Euler => "euler",
            Scheme::Heun => "heun",
            Scheme::Rk4 => "rk4",
            Scheme::Bs32 => "bs32",
            Scheme::Dp54 => "dp54",
        }
    }

    /// Every scheme, in the order of its file names.
    pub const ALL: [Scheme; 5] = [
        Scheme::Euler,
        Scheme::Heun,
        Scheme::Rk4,
        Scheme::Bs32,
        Scheme::Dp54,
    ];

    /// Whether the scheme carries an embedded error estimate (what `spacing = "adaptive"`
    /// needs).
    pub fn has_error_estimate(self) -> bool {
        matches!(self, Scheme::Bs32 | Scheme::Dp54)
    }

    /// The order `q` of the embedded error estimate (the lower order of the pair): the local
    /// error estimate scales like `h^(q + 1)`. Zero for a scheme without one.
    pub fn error_order(self) -> u32 {
        match self {
            Scheme::Bs32 => 2,
            Scheme::Dp54 => 4,
            _ => 0,
        }
    }

    /// Weight `e[l] = b[l] - b_hat[l]`: the local error estimate of a step is
    /// `h sum_l e[l] k_l` (zero for a scheme without an embedded pair).
    pub fn error_weight(self, l: usize) -> f64 {
        match self {
            Scheme::Bs32 => BS32_E.get(l).copied().unwrap_or(0.0),
            Scheme::Dp54 => DP54_E.get(l).copied().unwrap_or(0.0),
            _ => 0.0,
        }
    }

    /// The degree of the Taylor polynomial of `exp` in the stability polynomial: `R(z)` is
    /// that polynomial plus [`Scheme::stability_tail`].
    pub fn taylor_degree(self) -> usize {
        match self {
            Scheme::Euler => 1,
            Scheme::Heun => 2,
            Scheme::Rk4 => 4,
            Scheme::Bs32 => 3,
            Scheme::Dp54 => 5,
        }
    }

    /// The term of the stability polynomial past its Taylor part, `(power, coefficient)`:
    /// `z^6 / 600` for Dormand-Prince 5(4), none for the others.
    pub fn stability_tail(self) -> Option<(i32, f64)> {
        match self {
            Scheme::Dp54 => Some((6, 1.0 / 600.0)),
            _ => None,
        }
    }

    /// How far from 0 the stability region reaches along any ray, at most (a bound for the
    /// planner's scan).
    pub fn stability_reach(self) -> f64 {
        match self {
            Scheme::Dp54 => 4.0,
            _ => 3.0,
        }
    }

    /// Number of stages, i.e. exchange rounds per tick.
    pub fn stages(self) -> usize {
        match self {
            Scheme::Euler => 1,
            Scheme::Heun => 2,
            Scheme::Rk4 => 4,
            Scheme::Bs32 => 4,
            Scheme::Dp54 => 7,
        }
    }

    /// Coefficient `a[stage][l]` of the Butcher tableau (explicit: `l < stage`).
    pub fn a(self, stage: usize, l: usize) -> f64 {
        match (self, stage, l) {
            (Scheme::Heun, 1, 0) => 1.0,
            (Scheme::Rk4, 1, 0) | (Scheme::Rk4, 2, 1) => 0.5,
            (Scheme::Rk4, 3, 2) => 1.0,
            (Scheme::Bs32, st, l) if st < 4 && l < st => BS32_A[st][l],
            (Scheme::Dp54, st, l) if st < 7 && l < st => DP54_A[st][l],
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
            (Scheme::Bs32, l) => BS32_B.get(l).copied().unwrap_or(0.0),
            (Scheme::Dp54, l) => DP54_B.get(l).copied().unwrap_or(0.0),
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
            #[allow(clippy::excessive_precision)]
            Scheme::Bs32 => 2.512_745_326_618_328_6,
            #[allow(clippy::excessive_precision)]
            Scheme::Dp54 => 3.306_567_892_634_946_5,
        }
    }

    /// The stability polynomial `R(z)`: one step of size `h` multiplies a solution of
    /// `y' = lambda y` by `R(h lambda)` (real `z` here). Euler, Heun and RK4 have as many
    /// stages as their order, so `R` is the Taylor polynomial of `exp` of that degree; the
    /// pairs' last stage does not enter their solution, and Dormand-Prince's `R` has a term
    /// past its Taylor part ([`Scheme::stability_tail`]).
    pub fn amplification(self, z: f64) -> f64 {
        let mut term = 1.0;
        let mut sum = 1.0;
        for j in 1..=self.taylor_degree() {
            term *= z / j as f64;
            sum += term;
        }
        if let Some((power, c)) = self.stability_tail() {
            sum += c * z.powi(power);
        }
        sum
    }

    /// Node `c[stage]`: the stage point is `s + c h`.
    pub fn c(self, stage: usize) -> f64 {
        match (self, stage) {
            (Scheme::Heun, 1) | (Scheme::Rk4, 3) => 1.0,
            (Scheme::Rk4, 1) | (Scheme::Rk4, 2) => 0.5,
            (Scheme::Bs32, 1) => 0.5,
            (Scheme::Bs32, 2) => 0.75,
            (Scheme::Bs32, 3) => 1.0,
            (Scheme::Dp54, st) if st < 7 => DP54_C[st],
            _ => 0.0,
        }
    }

    /// Continuous-extension weights `b_l(theta)` and their derivatives `b_l'(theta)`, for the
    /// dense output `y(s + theta h) = y(s) + h sum_l b_l(theta) k_l` (order 3 for RK4; for the
    /// pairs, whose last stage is the slope at the step's end: the cubic Hermite interpolant
    /// for Bogacki-Shampine, order 3, and Dormand-Prince's extension of order 4, which adds
    /// `theta^2 (1 - theta)^2 h sum_l d_l k_l` to it).
    pub fn dense_weights(self, theta: f64) -> ([f64; MAX_STAGES], [f64; MAX_STAGES]) {
        let t = theta;
        let pad = |b: [f64; 4]| {
            let mut out = [0.0; MAX_STAGES];
            out[..4].copy_from_slice(&b);
            out
        };
        match self {
            Scheme::Euler => (pad([t, 0.0, 0.0, 0.0]), pad([1.0, 0.0, 0.0, 0.0])),
            Scheme::Heun => (
                pad([t - 0.5 * t * t, 0.5 * t * t, 0.0, 0.0]),
                pad([1.0 - t, t, 0.0, 0.0]),
            ),
            Scheme::Bs32 => hermite_weights(t, &BS32_B, None),
            Scheme::Dp54 => hermite_weights(t, &DP54_B, Some(&DP54_D)),
            Scheme::Rk4 => {
                let (t2, t3) = (t * t, t * t * t);
                let mid = t2 - 2.0 * t3 / 3.0;
                let dmid = 2.0 * t - 2.0 * t2;
                (
                    pad([
                        t - 1.5 * t2 + 2.0 * t3 / 3.0,
                        mid,
                        mid,
                        -0.5 * t2 + 2.0 * t3 / 3.0,
                    ]),
                    pad([1.0 - 3.0 * t + 2.0 * t2, dmid, dmid, -t + 2.0 * t2]),
                )
            }
        }
    }
}

/// The dense-output weights of a pair whose last stage is the slope at the step's end, in
/// Hairer, Norsett and Wanner's form of the cubic Hermite interpolant and of Dormand-Prince's
/// extension: with `D = h sum b_l k_l`, `y(theta) = y0 + theta D + theta (1 - theta) (h k_0 -
/// D) + theta^2 (1 - theta) (2 D - h k_0 - h k_last)`, plus `theta^2 (1 - theta)^2 h sum d_l
/// k_l` for Dormand-Prince.
fn hermite_weights(
    t: f64,
    b: &[f64],
    d: Option<&[f64; 7]>,
) -> ([f64; MAX_STAGES], [f64; MAX_STAGES]) {
    let last = b.len() - 1;
    let u = 1.0 - t;
    // The polynomials in front of b_l, of k_0, of k_last and of d_l, and their derivatives.
    let (p1, dp1) = (3.0 * t * t - 2.0 * t * t * t, 6.0 * t - 6.0 * t * t);
    let (p2, dp2) = (t * u * u, 1.0 - 4.0 * t + 3.0 * t * t);
    let (p3, dp3) = (-t * t * u, 3.0 * t * t - 2.0 * t);
    let (p4, dp4) = (t * t * u * u, 2.0 * t * u * (1.0 - 2.0 * t));
    let (mut w, mut dw) = ([0.0; MAX_STAGES], [0.0; MAX_STAGES]);
    for l in 0..b.len() {
        w[l] = p1 * b[l];
        dw[l] = dp1 * b[l];
        if let Some(d) = d {
            w[l] += p4 * d[l];
            dw[l] += dp4 * d[l];
        }
    }
    w[0] += p2;
    dw[0] += dp2;
    w[last] += p3;
    dw[last] += dp3;
    (w, dw)
}

/// One neighbour as the generator sees it: its graph weight.
pub type Weight = f64;

/// The generator state of one agent over one tick. Its serde form holds every field as exact
/// bits (a checkpoint restores it bit for bit).
#[derive(Debug, Clone, Serialize, Deserialize)]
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

    /// Whether every vector has the estimate's length and there is one slope per stage (a
    /// state read back from a checkpoint must be).
    pub fn is_consistent(&self) -> bool {
        let m = self.varpi.len();
        let stages = self.scheme.stages();
        [&self.p, &self.stage_varpi, &self.stage_p, &self.grad]
            .iter()
            .all(|v| v.len() == m)
            && [&self.k_varpi, &self.k_p]
                .iter()
                .all(|k| k.len() == stages && k.iter().all(|v| v.len() == m))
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

    /// After the last stage of a step (before [`Self::finish_step`]): the embedded pair's
    /// local error estimate in the weighted max norm, `max_i |h sum_l e_l k_{l,i}| / (atol +
    /// rtol max(|y_i(s)|, |y_i(s + h)|))` over every component of `varpi_i` and `p_i`; at most
    /// 1 means the step meets the tolerance. Zero for a scheme without an embedded pair.
    pub fn error_norm(&self, h: f64, rtol: f64, atol: f64) -> f64 {
        if !self.scheme.has_error_estimate() {
            return 0.0;
        }
        let stages = self.scheme.stages();
        let mut worst: f64 = 0.0;
        let parts = [
            (&self.varpi, &self.stage_varpi, &self.k_varpi),
            (&self.p, &self.stage_p, &self.k_p),
        ];
        for (start, end, k) in parts {
            for i in 0..start.len() {
                let mut e = 0.0;
                for (l, kl) in k.iter().enumerate().take(stages) {
                    e += self.scheme.error_weight(l) * kl[i];
                }
                let scale = atol + rtol * start[i].abs().max(end[i].abs());
                let ratio = (h * e).abs() / scale;
                // NaN is kept: a non-finite estimate must reject the step.
                if ratio.is_nan() || ratio > worst {
                    worst = ratio;
                }
            }
        }
        worst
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
            (Scheme::Bs32, 3.0),
            (Scheme::Dp54, 5.0),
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
        for scheme in Scheme::ALL {
            let file: File = toml::from_str(&format!("scheme = \"{}\"", scheme.name())).unwrap();
            assert_eq!(file.scheme, scheme);
        }
    }

    #[test]
    fn stability_bounds_end_the_stable_interval_of_the_real_axis() {
        for scheme in Scheme::ALL {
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
        for scheme in Scheme::ALL {
            let r = scheme.stability_bound() / 2.0;
            for j in 0..=4000 {
                let theta = std::f64::consts::TAU * j as f64 / 4000.0;
                let z = Complex::new(-r + r * theta.cos(), r * theta.sin());
                let (mut term, mut sum) = (Complex::new(1.0, 0.0), Complex::new(1.0, 0.0));
                for k in 1..=scheme.taylor_degree() {
                    term *= z / k as f64;
                    sum += term;
                }
                if let Some((power, c)) = scheme.stability_tail() {
                    sum += z.powi(power) * c;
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
        for scheme in Scheme::ALL {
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
            for l in 0..MAX_STAGES {
                assert!(((bp[l] - bm[l]) / 2e-6 - db[l]).abs() < 1e-8);
            }
        }
    }

    /// One step of `y' = lambda y` from `y = 1`: the stage slopes.
    fn slopes(scheme: Scheme, lambda: f64, h: f64) -> Vec<f64> {
        let mut k = Vec::new();
        for st in 0..scheme.stages() {
            let y = 1.0 + h * (0..st).map(|l| scheme.a(st, l) * k[l]).sum::<f64>();
            k.push(lambda * y);
        }
        k
    }

    #[test]
    fn tableaus_are_consistent_and_the_stability_polynomials_match_them() {
        for scheme in Scheme::ALL {
            let stages = scheme.stages();
            let b: f64 = (0..stages).map(|l| scheme.b(l)).sum();
            assert!((b - 1.0).abs() < 1e-14, "{scheme:?}: sum b = {b}");
            for st in 0..stages {
                let row: f64 = (0..st).map(|l| scheme.a(st, l)).sum();
                assert!((row - scheme.c(st)).abs() < 1e-14, "{scheme:?} row {st}");
            }
            // The error weights sum to zero (both members of a pair are consistent).
            let e: f64 = (0..stages).map(|l| scheme.error_weight(l)).sum();
            assert!(e.abs() < 1e-15, "{scheme:?}: sum e = {e}");
            // R(z) from the stages equals the closed form.
            for z in [-2.5, -1.0, -0.3, 0.7] {
                let k = slopes(scheme, z, 1.0);
                let r = 1.0 + (0..stages).map(|l| scheme.b(l) * k[l]).sum::<f64>();
                let closed = scheme.amplification(z);
                assert!(
                    (r - closed).abs() < 1e-13,
                    "{scheme:?} at {z}: {r} vs {closed}"
                );
            }
        }
    }

    /// The observed order of `err(h)` from `h` to `h / 2`.
    fn order_of(err: impl Fn(f64) -> f64) -> f64 {
        (err(0.2) / err(0.1)).log2()
    }

    #[test]
    fn the_pairs_error_estimates_and_dense_outputs_have_their_orders() {
        let lambda = -1.3;
        for (scheme, q, dense) in [(Scheme::Bs32, 2.0, 3.0), (Scheme::Dp54, 4.0, 4.0)] {
            let stages = scheme.stages();
            // The local error estimate scales like h^(q + 1).
            let estimate = |h: f64| {
                let k = slopes(scheme, lambda, h);
                (h * (0..stages)
                    .map(|l| scheme.error_weight(l) * k[l])
                    .sum::<f64>())
                .abs()
            };
            let observed = order_of(estimate);
            assert!(
                (observed - (q + 1.0)).abs() < 0.3,
                "{scheme:?}: estimate order {observed}"
            );
            // The dense output's local error at theta = 0.4 scales like h^(p* + 1), and its
            // slope is that of the solution to order p*.
            let value = |h: f64| {
                let k = slopes(scheme, lambda, h);
                let (w, _) = scheme.dense_weights(0.4);
                let y = 1.0 + h * (0..stages).map(|l| w[l] * k[l]).sum::<f64>();
                (y - (lambda * 0.4 * h).exp()).abs()
            };
            let observed = order_of(value);
            assert!(
                observed > dense + 1.0 - 0.3,
                "{scheme:?}: dense output order {observed}"
            );
        }
    }

    #[test]
    fn the_error_norm_weighs_with_the_tolerance_and_is_zero_without_a_pair() {
        let f = Objective::Quadratic {
            a: vec![vec![1.0]],
            b: vec![1.0],
        };
        let norm = |scheme: Scheme, h: f64, rtol: f64| {
            let mut g = Generator::new(scheme, vec![2.0], vec![0.5]);
            for st in 0..scheme.stages() {
                g.stage(st, h, &[(&[0.0][..], 1.0)], &f);
            }
            g.error_norm(h, rtol, rtol)
        };
        assert_eq!(norm(Scheme::Rk4, 0.5, 1e-6), 0.0);
        for scheme in [Scheme::Bs32, Scheme::Dp54] {
            let (a, b) = (norm(scheme, 0.2, 1e-6), norm(scheme, 0.2, 1e-9));
            assert!(
                a > 0.0 && (b / a - 1e3).abs() < 1e-6 * 1e3,
                "{scheme:?}: {a} {b}"
            );
            assert!(norm(scheme, 0.1, 1e-6) < a);
        }
    }
}
