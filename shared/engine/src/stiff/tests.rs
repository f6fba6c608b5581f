//! Unit tests of the stiff integrator: the tableau, order and stability, accuracy on stiff
//! and prescribed-time problems, reproducibility, and the reporting of failures.

use super::radau::{A, C, E, GAMMA};
use super::*;
use nalgebra::{Complex, Matrix3, Vector3};

fn options(rtol: f64, atol: f64) -> StiffOptions {
    StiffOptions {
        rtol: rtol.into(),
        atol: atol.into(),
        ..StiffOptions::default()
    }
}

fn integrate_ok(
    integ: &mut StiffIntegrator,
    sys: &impl StiffSystem,
    t0: f64,
    t1: f64,
    x: &mut [f64],
) -> StepStats {
    integ
        .integrate(sys, t0, t1, x, &mut |_, _| {})
        .expect("integration failed")
}

/// x1' = cos(t) x1, x2' = -x2^2 / (1 + t): x1 = exp(sin t), x2 = 1 / (1 + ln(1 + t)).
struct Smooth;

impl StiffSystem for Smooth {
    fn dim(&self) -> usize {
        2
    }
    fn rhs(&self, t: f64, x: &[f64], dx: &mut [f64]) {
        dx[0] = t.cos() * x[0];
        dx[1] = -x[1] * x[1] / (1.0 + t);
    }
}

fn smooth_exact(t: f64) -> [f64; 2] {
    [t.sin().exp(), 1.0 / (1.0 + (1.0 + t).ln())]
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).fold(0.0, |m, (x, y)| m.max((x - y).abs()))
}

/// x' = -lambda (x - cos t) - sin t, exact x = cos t + (x0 - 1) exp(-lambda t).
struct CosineRelax {
    lambda: f64,
}

impl StiffSystem for CosineRelax {
    fn dim(&self) -> usize {
        1
    }
    fn rhs(&self, t: f64, x: &[f64], dx: &mut [f64]) {
        dx[0] = -self.lambda * (x[0] - t.cos()) - t.sin();
    }
    fn jacobian(&self, _t: f64, _x: &[f64], jac: &mut DMatrix<f64>) {
        jac[(0, 0)] = -self.lambda;
    }
}

/// x_k' = lambda_k x_k with lambda_k = -10^k, k = 0..=15 (finite-difference Jacobian).
struct Diagonal;

impl StiffSystem for Diagonal {
    fn dim(&self) -> usize {
        16
    }
    fn rhs(&self, _t: f64, x: &[f64], dx: &mut [f64]) {
        for (k, (d, v)) in dx.iter_mut().zip(x).enumerate() {
            *d = -(10f64.powi(k as i32)) * v;
        }
    }
}

/// Van der Pol oscillator y1' = y2, y2' = mu (1 - y1^2) y2 - y1.
struct VanDerPol {
    mu: f64,
}

impl StiffSystem for VanDerPol {
    fn dim(&self) -> usize {
        2
    }
    fn rhs(&self, _t: f64, y: &[f64], dy: &mut [f64]) {
        dy[0] = y[1];
        dy[1] = self.mu * (1.0 - y[0] * y[0]) * y[1] - y[0];
    }
    fn jacobian(&self, _t: f64, y: &[f64], jac: &mut DMatrix<f64>) {
        jac[(0, 0)] = 0.0;
        jac[(0, 1)] = 1.0;
        jac[(1, 0)] = -2.0 * self.mu * y[0] * y[1] - 1.0;
        jac[(1, 1)] = self.mu * (1.0 - y[0] * y[0]);
    }
}

/// Robertson's chemical kinetics.
struct Robertson;

impl StiffSystem for Robertson {
    fn dim(&self) -> usize {
        3
    }
    fn rhs(&self, _t: f64, y: &[f64], dy: &mut [f64]) {
        let r1 = 0.04 * y[0];
        let r2 = 1e4 * y[1] * y[2];
        let r3 = 3e7 * y[1] * y[1];
        dy[0] = -r1 + r2;
        dy[1] = r1 - r2 - r3;
        dy[2] = r3;
    }
    fn jacobian(&self, _t: f64, y: &[f64], jac: &mut DMatrix<f64>) {
        jac.fill(0.0);
        jac[(0, 0)] = -0.04;
        jac[(0, 1)] = 1e4 * y[2];
        jac[(0, 2)] = 1e4 * y[1];
        jac[(1, 0)] = 0.04;
        jac[(1, 1)] = -1e4 * y[2] - 6e7 * y[1];
        jac[(1, 2)] = -1e4 * y[1];
        jac[(2, 1)] = 6e7 * y[1];
    }
}

/// Prescribed-time loop with mu = 1/(1 - t):
/// x1' = -mu^3 (x1 - cos t) - sin t, x2' = -3 mu x2.
/// Exact: x1 = cos t + exp(-(mu^2 - 1)/2) for x1(0) = 2, x2 = (1 - t)^3 for x2(0) = 1.
struct PrescribedTime;

impl StiffSystem for PrescribedTime {
    fn dim(&self) -> usize {
        2
    }
    fn rhs(&self, t: f64, x: &[f64], dx: &mut [f64]) {
        let mu = 1.0 / (1.0 - t);
        dx[0] = -mu * mu * mu * (x[0] - t.cos()) - t.sin();
        dx[1] = -3.0 * mu * x[1];
    }
}

fn prescribed_exact(t: f64) -> [f64; 2] {
    let s = 1.0 - t;
    let mu = 1.0 / s;
    [t.cos() + (-(mu * mu - 1.0) / 2.0).exp(), s * s * s]
}

/// x' = -exp(mu) (x - sin t) + cos t with mu = 1/(1 - t); exact x -> sin t.
struct ExponentialGain;

impl StiffSystem for ExponentialGain {
    fn dim(&self) -> usize {
        1
    }
    fn rhs(&self, t: f64, x: &[f64], dx: &mut [f64]) {
        let gain = (1.0 / (1.0 - t)).exp();
        dx[0] = -gain * (x[0] - t.sin()) + t.cos();
    }
}

/// x' = -1e3 exp(10 t) (x - cos t) - sin t, exact x = cos t; the Jacobian
/// changes by orders of magnitude over the interval, optionally NaN for t > 0.5.
struct GrowingStiffness {
    nan_jacobian_after_half: bool,
}

impl StiffSystem for GrowingStiffness {
    fn dim(&self) -> usize {
        1
    }
    fn rhs(&self, t: f64, x: &[f64], dx: &mut [f64]) {
        dx[0] = -1e3 * (10.0 * t).exp() * (x[0] - t.cos()) - t.sin();
    }
    fn jacobian(&self, t: f64, _x: &[f64], jac: &mut DMatrix<f64>) {
        jac[(0, 0)] = if self.nan_jacobian_after_half && t > 0.5 {
            f64::NAN
        } else {
            -1e3 * (10.0 * t).exp()
        };
    }
}

/// Geometric ticks t_k = 1 - 10^(-digits k / count), k = 0..=count.
fn ticks(digits: f64, count: usize) -> Vec<f64> {
    (0..=count)
        .map(|k| 1.0 - 10f64.powf(-digits * k as f64 / count as f64))
        .collect()
}

#[test]
fn tableau_matches_closed_forms_and_order_conditions() {
    let s6 = 6f64.sqrt();
    let c = [(4.0 - s6) / 10.0, (4.0 + s6) / 10.0, 1.0];
    let a = [
        [
            (88.0 - 7.0 * s6) / 360.0,
            (296.0 - 169.0 * s6) / 1800.0,
            (-2.0 + 3.0 * s6) / 225.0,
        ],
        [
            (296.0 + 169.0 * s6) / 1800.0,
            (88.0 + 7.0 * s6) / 360.0,
            (-2.0 - 3.0 * s6) / 225.0,
        ],
        [(16.0 - s6) / 36.0, (16.0 + s6) / 36.0, 1.0 / 9.0],
    ];
    for i in 0..3 {
        assert!((C[i] - c[i]).abs() < 4e-16);
        for j in 0..3 {
            assert!((A[i][j] - a[i][j]).abs() < 4e-16, "A[{i}][{j}]");
        }
    }
    // Simplifying condition C(3): sum_j a_ij c_j^(k-1) = c_i^k / k.
    for i in 0..3 {
        for k in 1..=3 {
            let lhs: f64 = (0..3).map(|j| A[i][j] * C[j].powi(k - 1)).sum();
            assert!(
                (lhs - C[i].powi(k) / k as f64).abs() < 1e-15,
                "C({k}) row {i}"
            );
        }
    }
    // Quadrature B(5) with b = last row of A.
    for k in 1..=5 {
        let lhs: f64 = (0..3).map(|j| A[2][j] * C[j].powi(k - 1)).sum();
        assert!((lhs - 1.0 / k as f64).abs() < 1e-15, "B({k})");
    }
    // Closed form and eigenvalue property of gamma.
    assert!((GAMMA - (3.0 + 9f64.cbrt() - 3f64.cbrt())).abs() < 1e-15);
    let am = Matrix3::from_fn(|i, j| A[i][j]);
    let det = (am - Matrix3::identity() / GAMMA).determinant();
    assert!(
        det.abs() < 1e-15,
        "1/gamma is not an eigenvalue of A: {det}"
    );
    // The error weights annihilate polynomials of degree <= 3.
    let e = [
        -(13.0 + 7.0 * s6) / 3.0,
        (-13.0 + 7.0 * s6) / 3.0,
        -1.0 / 3.0,
    ];
    for i in 0..3 {
        assert!((E[i] - e[i]).abs() < 1e-14);
    }
    let moment = |k: i32| -> f64 { (0..3).map(|i| E[i] * C[i].powi(k)).sum() };
    assert!((1.0 + moment(1)).abs() < 1e-14);
    assert!(moment(2).abs() < 1e-14 && moment(3).abs() < 1e-14);
    assert!(moment(4).abs() > 1e-2, "estimate must see degree 4");
}

/// Stability function R(z) = 1 + z b^T (I - z A)^(-1) 1.
fn stability(z: Complex<f64>) -> Complex<f64> {
    let am = Matrix3::from_fn(|i, j| Complex::new(A[i][j], 0.0));
    let m = Matrix3::identity() - am * z;
    let ones = Vector3::repeat(Complex::new(1.0, 0.0));
    let w = m.lu().solve(&ones).expect("regular");
    let b = Vector3::from_fn(|j, _| Complex::new(A[2][j], 0.0));
    Complex::new(1.0, 0.0) + z * b.dot(&w)
}

#[test]
fn stability_function_is_l_stable_and_of_order_five() {
    for k in 0..60 {
        let y = 10f64.powf(-3.0 + 0.15 * k as f64);
        assert!(
            stability(Complex::new(0.0, y)).norm() <= 1.0 + 1e-13,
            "iy = {y}"
        );
        assert!(stability(Complex::new(-y, 0.0)).norm() < 1.0, "z = -{y}");
    }
    for z in [-1e6, -1e10, -1e14] {
        let r = stability(Complex::new(z, 0.0)).norm();
        assert!(r < 10.0 / z.abs(), "R({z}) = {r}");
    }
    let err = |z: f64| (stability(Complex::new(z, 0.0)).re - z.exp()).abs();
    let order = (err(0.2) / err(0.1)).log2();
    assert!((order - 6.0).abs() < 0.2, "local order {order}");
}

#[test]
fn fixed_steps_converge_with_order_five() {
    let integ = StiffIntegrator::new(options(1e-3, 1e-6));
    let x0 = [1.0, 1.0];
    let exact = smooth_exact(2.0);
    let errors: Vec<f64> = [8, 16, 32]
        .iter()
        .map(|&steps| {
            let mut x = x0;
            integ
                .integrate_fixed(&Smooth, 0.0, 2.0, &mut x, steps)
                .unwrap();
            max_abs_diff(&x, &exact)
        })
        .collect();
    for w in errors.windows(2) {
        let order = (w[0] / w[1]).log2();
        assert!(
            (4.6..=5.6).contains(&order),
            "errors {errors:?}, order {order}"
        );
    }
}

#[test]
fn adaptive_error_follows_tolerance() {
    let exact = smooth_exact(5.0);
    let mut errors = Vec::new();
    for tol in [1e-6, 1e-9, 1e-12] {
        let mut integ = StiffIntegrator::new(options(tol, tol));
        let mut x = [1.0, 1.0];
        integrate_ok(&mut integ, &Smooth, 0.0, 5.0, &mut x);
        let err = max_abs_diff(&x, &exact);
        assert!(err < 10.0 * tol, "tol {tol}: error {err}");
        errors.push(err);
    }
    assert!(
        errors[0] > 30.0 * errors[1] && errors[1] > 30.0 * errors[2],
        "{errors:?}"
    );
}

/// Integrates `CosineRelax` over `[0, 10]` from `x0`; returns the largest error against
/// the closed form over the observed points, and the statistics. Checks on the way that
/// the observer's last point is the end of the interval with the state handed back, and
/// that the final state matches the closed form at `t = 10` on its own.
fn cosine_case(lambda: f64, x0: f64) -> (f64, StepStats) {
    let sys = CosineRelax { lambda };
    let exact = |t: f64| t.cos() + (x0 - 1.0) * (-lambda * t).exp();
    let mut integ = StiffIntegrator::new(options(1e-10, 1e-12));
    let mut x = [x0];
    let mut worst = 0.0_f64;
    let mut last = (f64::NAN, f64::NAN);
    let stats = integ
        .integrate(&sys, 0.0, 10.0, &mut x, &mut |t, x| {
            worst = worst.max((x[0] - exact(t)).abs());
            last = (t, x[0]);
        })
        .unwrap();
    assert_eq!(last.0.to_bits(), 10f64.to_bits(), "the last point is t1");
    assert_eq!(last.1.to_bits(), x[0].to_bits(), "the state handed back");
    // By t = 10 the transient exp(-lambda t) is far below roundoff: x(10) = cos 10.
    assert!(
        (x[0] - 10f64.cos()).abs() < 1e-9,
        "x(10) = {}, cos 10 = {}",
        x[0],
        10f64.cos()
    );
    (worst, stats)
}

#[test]
fn linear_stiff_relaxation_to_cosine() {
    for lambda in [1e6, 1e12] {
        for x0 in [1.0, 2.0] {
            let (worst, stats) = cosine_case(lambda, x0);
            println!("lambda {lambda:e}, x0 {x0}: max error {worst:e}, {stats:?}");
            assert!(worst < 1e-9, "lambda {lambda}, x0 {x0}: error {worst}");
            assert!(stats.accepted_steps < 1500, "{stats:?}");
        }
    }
}

#[test]
fn diagonal_spectrum_from_one_to_1e15() {
    let mut integ = StiffIntegrator::new(options(1e-10, 1e-14));
    let mut x = [1.0; 16];
    let mut worst = 0.0_f64;
    let stats = integ
        .integrate(&Diagonal, 0.0, 2.0, &mut x, &mut |t, x| {
            for (k, v) in x.iter().enumerate() {
                let exact = (-(10f64.powi(k as i32)) * t).exp();
                worst = worst.max((v - exact).abs());
            }
        })
        .unwrap();
    println!("diagonal: max error {worst:e}, {stats:?}");
    assert!(worst < 1e-9, "max error {worst}");
    assert!(((x[0] - (-2f64).exp()) / x[0]).abs() < 1e-9);
    assert!(((x[1] - (-20f64).exp()) / x[1]).abs() < 1e-4);
    assert!(x[2..].iter().all(|v| v.abs() < 1e-30));
    assert!(stats.accepted_steps < 20_000, "{stats:?}");
}

#[test]
fn van_der_pol_mu_1000_matches_reference() {
    // Reference y(2000) from the Test Set for IVP Solvers (problem VDPOL).
    let sys = VanDerPol { mu: 1000.0 };
    let mut integ = StiffIntegrator::new(options(1e-11, 1e-11));
    let mut y = [2.0, 0.0];
    let stats = integrate_ok(&mut integ, &sys, 0.0, 2000.0, &mut y);
    println!("vdp: y = {y:?}, {stats:?}");
    assert!((y[0] - 1.706_167_732_170_469).abs() < 1e-7, "y1 = {}", y[0]);
    assert!(
        (y[1] + 8.928_097_010_248_125e-4).abs() < 1e-7,
        "y2 = {}",
        y[1]
    );
}

#[test]
fn van_der_pol_long_run_in_ticks_agrees_with_tight_run() {
    let sys = VanDerPol { mu: 1000.0 };
    let mut tight = [2.0, 0.0];
    integrate_ok(
        &mut StiffIntegrator::new(options(1e-13, 1e-13)),
        &sys,
        0.0,
        3000.0,
        &mut tight,
    );
    let mut integ = StiffIntegrator::new(options(1e-9, 1e-9));
    let mut y = [2.0, 0.0];
    let mut total = StepStats::default();
    for k in 0..300 {
        let (a, b) = (10.0 * k as f64, 10.0 * (k + 1) as f64);
        total += integrate_ok(&mut integ, &sys, a, b, &mut y);
    }
    println!("vdp ticks: y = {y:?}, tight = {tight:?}, {total:?}");
    assert!(
        (y[0] - tight[0]).abs() < 1e-5 * tight[0].abs(),
        "{y:?} vs {tight:?}"
    );
    assert!(
        (y[1] - tight[1]).abs() < 1e-5 * tight[1].abs(),
        "{y:?} vs {tight:?}"
    );
    assert!(total.accepted_steps < 20_000, "{total:?}");
}

#[test]
fn robertson_reference_values_and_mass_conservation() {
    for stage_jacobians in [true, false] {
        check_robertson(stage_jacobians);
    }
}

fn check_robertson(stage_jacobians: bool) {
    let opts = StiffOptions {
        rtol: 1e-10.into(),
        atol: vec![1e-16, 1e-20, 1e-16].into(),
        stage_jacobians,
        ..StiffOptions::default()
    };
    let mut integ = StiffIntegrator::new(opts);
    let mut y = [1.0, 0.0, 0.0];
    let mut drift = 0.0_f64;
    let mut check = |_: f64, y: &[f64]| drift = drift.max((y.iter().sum::<f64>() - 1.0).abs());
    let s40 = integ
        .integrate(&Robertson, 0.0, 40.0, &mut y, &mut check)
        .unwrap();
    // Hairer and Wanner, Solving ODEs II, Sect. IV.10.
    let reference = [
        0.715_827_068_719_3,
        0.918_553_476_452_9e-5,
        0.284_163_745_746_2,
    ];
    for (v, r) in y.iter().zip(&reference) {
        assert!(((v - r) / r).abs() < 1e-9, "y(40) = {y:?}");
    }
    let s1e4 = integ
        .integrate(&Robertson, 40.0, 1e4, &mut y, &mut check)
        .unwrap();
    println!("robertson (stage jacobians {stage_jacobians}): {s40:?} then {s1e4:?}, drift {drift:e}, y = {y:?}");
    assert!(drift < 1e-13, "mass drift {drift}");
    let mut tight = [1.0, 0.0, 0.0];
    let tight_opts = StiffOptions {
        rtol: 1e-13.into(),
        atol: vec![1e-19, 1e-23, 1e-19].into(),
        ..StiffOptions::default()
    };
    integrate_ok(
        &mut StiffIntegrator::new(tight_opts),
        &Robertson,
        0.0,
        1e4,
        &mut tight,
    );
    for (v, r) in y.iter().zip(&tight) {
        assert!(
            ((v - r) / r).abs() < 1e-8,
            "y(1e4) = {y:?}, tight {tight:?}"
        );
    }
    assert!((y[0] - 0.1).abs() < 0.05, "y1(1e4) = {}", y[0]);
}

/// Integrates the prescribed-time loop tick by tick; returns the final
/// state, all observed points and the accumulated statistics.
fn prescribed_time_run(stage_jacobians: bool) -> (Vec<f64>, Vec<(f64, f64, f64)>, StepStats) {
    let opts = StiffOptions {
        rtol: 1e-10.into(),
        atol: vec![1e-14, 1e-30].into(),
        stage_jacobians,
        ..StiffOptions::default()
    };
    let mut integ = StiffIntegrator::new(opts);
    let mut x = vec![2.0, 1.0];
    let mut seen = Vec::new();
    let mut total = StepStats::default();
    let grid = ticks(6.0, 600);
    for w in grid.windows(2) {
        let mut obs = |t: f64, x: &[f64]| seen.push((t, x[0], x[1]));
        total += integ
            .integrate(&PrescribedTime, w[0], w[1], &mut x, &mut obs)
            .unwrap();
        assert_eq!(
            seen.last().unwrap().0.to_bits(),
            w[1].to_bits(),
            "must land on t1"
        );
    }
    (x, seen, total)
}

#[test]
fn prescribed_time_loop_in_small_ticks() {
    for stage_jacobians in [true, false] {
        check_prescribed_time(stage_jacobians);
    }
}

fn check_prescribed_time(stage_jacobians: bool) {
    let (x, seen, total) = prescribed_time_run(stage_jacobians);
    let t_end = *ticks(6.0, 600).last().unwrap();
    println!("prescribed time (stage jacobians {stage_jacobians}): x = {x:?}, {total:?}");
    let mut worst = [0.0_f64; 2];
    for &(t, a, b) in &seen {
        let e = prescribed_exact(t);
        worst[0] = worst[0].max((a - e[0]).abs());
        worst[1] = worst[1].max(((b - e[1]) / e[1]).abs());
    }
    println!(
        "prescribed time: worst abs error x1 {:e}, rel error x2 {:e}",
        worst[0], worst[1]
    );
    assert!(x.iter().all(|v| v.is_finite()));
    assert!(worst[0] < 1e-9, "x1 error {}", worst[0]);
    assert!(worst[1] < 1e-8, "x2 relative error {}", worst[1]);
    let e = prescribed_exact(t_end);
    assert!(
        (x[1] - e[1]).abs() < 1e-8 * e[1],
        "x2 = {} vs {}",
        x[1],
        e[1]
    );
    assert!(total.accepted_steps < 20_000, "{total:?}");
}

#[test]
fn exponential_gain_up_to_1e21() {
    let mut integ = StiffIntegrator::new(options(1e-10, 1e-14));
    let mut x = [1.0];
    let t_end = 1.0 - 1.0 / 50.0;
    let mut total = StepStats::default();
    let n = 400;
    for k in 0..n {
        let a = t_end * k as f64 / n as f64;
        let b = if k + 1 == n {
            t_end
        } else {
            t_end * (k + 1) as f64 / n as f64
        };
        total += integrate_ok(&mut integ, &ExponentialGain, a, b, &mut x);
    }
    println!("exponential gain: x = {x:?}, {total:?}");
    assert!((x[0] - t_end.sin()).abs() < 1e-10, "x = {}", x[0]);
}

#[test]
fn single_tiny_interval_near_the_prescribed_time() {
    let t0 = 1.0 - 1e-6;
    let t1 = t0 + 1e-8;
    let mut x = prescribed_exact(t0);
    let mut integ = StiffIntegrator::new(StiffOptions {
        rtol: 1e-10.into(),
        atol: vec![1e-14, 1e-30].into(),
        ..StiffOptions::default()
    });
    let mut last_t = f64::NAN;
    let stats = integ
        .integrate(&PrescribedTime, t0, t1, &mut x, &mut |t, _| last_t = t)
        .unwrap();
    assert_eq!(last_t.to_bits(), t1.to_bits());
    let e = prescribed_exact(t1);
    assert!((x[0] - e[0]).abs() < 1e-12, "{x:?} vs {e:?}");
    assert!(((x[1] - e[1]) / e[1]).abs() < 1e-9, "{x:?} vs {e:?}");
    assert!(integ.last_h.is_some_and(|h| h > 0.0 && h.is_finite()));
    let again = integrate_ok(&mut integ, &PrescribedTime, t1, t1 + 1e-8, &mut x);
    assert!(
        again.accepted_steps <= stats.accepted_steps,
        "{again:?} vs {stats:?}"
    );
}

#[test]
fn runs_are_bit_identical() {
    let (xa, seen_a, stats_a) = prescribed_time_run(true);
    let (xb, seen_b, stats_b) = prescribed_time_run(true);
    assert_eq!(stats_a, stats_b);
    assert_eq!(seen_a.len(), seen_b.len());
    let bits = |v: &[(f64, f64, f64)]| -> Vec<[u64; 3]> {
        v.iter()
            .map(|p| [p.0.to_bits(), p.1.to_bits(), p.2.to_bits()])
            .collect()
    };
    assert_eq!(bits(&seen_a), bits(&seen_b));
    assert_eq!(xa[0].to_bits(), xb[0].to_bits());
    assert_eq!(xa[1].to_bits(), xb[1].to_bits());
}

/// x' = -sqrt(0.5 - t) x: the right-hand side is NaN for t > 0.5.
struct NanAfterHalf;

impl StiffSystem for NanAfterHalf {
    fn dim(&self) -> usize {
        1
    }
    fn rhs(&self, t: f64, x: &[f64], dx: &mut [f64]) {
        dx[0] = -(0.5 - t).sqrt() * x[0];
    }
}

#[test]
fn nan_rhs_is_reported_and_last_state_kept() {
    let mut integ = StiffIntegrator::new(options(1e-8, 1e-12));
    let mut x = [1.0];
    let mut last = (f64::NAN, f64::NAN);
    let err = integ
        .integrate(&NanAfterHalf, 0.0, 1.0, &mut x, &mut |t, x| {
            last = (t, x[0])
        })
        .unwrap_err();
    println!("nan: {err} / {:?}", integ.last_stats());
    let StiffError::NonFiniteRhs {
        t,
        t_eval,
        component,
    } = err
    else {
        panic!("unexpected error {err:?}");
    };
    assert_eq!(component, 0);
    assert!(
        t <= 0.5 && t > 0.49 && t_eval > 0.5,
        "t = {t}, t_eval = {t_eval}"
    );
    assert!(x[0].is_finite());
    assert_eq!(
        (t.to_bits(), x[0].to_bits()),
        (last.0.to_bits(), last.1.to_bits())
    );
    let exact = (-(2.0 / 3.0) * (0.5f64.powf(1.5) - (0.5 - t).powf(1.5))).exp();
    assert!((x[0] - exact).abs() < 1e-6, "x = {}, exact {exact}", x[0]);
    assert_eq!(integ.last_h, None);
}

#[test]
fn non_finite_inputs_are_reported() {
    let mut integ = StiffIntegrator::default();
    let mut x = [1.0, f64::NAN];
    let err = integ
        .integrate(&Smooth, 0.0, 1.0, &mut x, &mut |_, _| {})
        .unwrap_err();
    assert_eq!(
        err,
        StiffError::NonFiniteState {
            t: 0.0,
            component: 1
        }
    );
    let mut x = [1.0];
    let err = integ
        .integrate(&NanAfterHalf, 0.75, 1.0, &mut x, &mut |_, _| {})
        .unwrap_err();
    assert_eq!(
        err,
        StiffError::NonFiniteRhs {
            t: 0.75,
            t_eval: 0.75,
            component: 0
        }
    );
    assert_eq!(x[0], 1.0);
    let mut x = [1.0];
    let err = integ
        .integrate(&Smooth, 0.0, 1.0, &mut x, &mut |_, _| {})
        .unwrap_err();
    assert!(matches!(err, StiffError::InvalidInput(_)));
    let mut x = [1.0, 1.0];
    let err = integ
        .integrate(&Smooth, 1.0, 0.0, &mut x, &mut |_, _| {})
        .unwrap_err();
    assert!(matches!(err, StiffError::InvalidInput(_)));
    integ.options.atol = vec![1e-9; 3].into();
    let err = integ
        .integrate(&Smooth, 0.0, 1.0, &mut x, &mut |_, _| {})
        .unwrap_err();
    assert!(matches!(err, StiffError::InvalidInput(_)));
    assert_eq!(x, [1.0, 1.0]);
}

#[test]
fn reused_jacobians_keep_accuracy_under_growing_stiffness() {
    for stage_jacobians in [true, false] {
        let sys = GrowingStiffness {
            nan_jacobian_after_half: false,
        };
        let mut integ = StiffIntegrator::new(StiffOptions {
            stage_jacobians,
            ..options(1e-8, 1e-12)
        });
        let mut x = [1.0];
        let mut worst = 0.0_f64;
        let stats = integ
            .integrate(&sys, 0.0, 1.0, &mut x, &mut |t, x| {
                worst = worst.max((x[0] - t.cos()).abs())
            })
            .unwrap();
        println!("growing stiffness (stage jacobians {stage_jacobians}): {worst:e}, {stats:?}");
        assert!(worst < 1e-8, "max error {worst}");
    }
}

#[test]
fn nan_jacobian_is_reported() {
    let mut integ = StiffIntegrator::new(options(1e-8, 1e-12));
    let mut x = [1.0];
    let sys = GrowingStiffness {
        nan_jacobian_after_half: true,
    };
    let err = integ
        .integrate(&sys, 0.0, 1.0, &mut x, &mut |_, _| {})
        .unwrap_err();
    let StiffError::NonFiniteJacobian {
        t,
        t_eval,
        row,
        col,
    } = err
    else {
        panic!("unexpected error {err:?}");
    };
    assert!(t > 0.4 && t_eval > 0.5 && (row, col) == (0, 0), "{err:?}");
    assert!((x[0] - t.cos()).abs() < 1e-7, "x = {} at t = {t}", x[0]);
}

#[test]
fn step_limits_are_reported_with_last_state() {
    let sys = VanDerPol { mu: 1000.0 };
    let mut integ = StiffIntegrator::new(StiffOptions {
        max_steps: 5,
        ..options(1e-8, 1e-8)
    });
    let mut y = [2.0, 0.0];
    let mut last = (0.0, [2.0, 0.0]);
    let err = integ
        .integrate(&sys, 0.0, 2000.0, &mut y, &mut |t, y| {
            last = (t, [y[0], y[1]])
        })
        .unwrap_err();
    assert_eq!(
        err,
        StiffError::TooManySteps {
            t: last.0,
            max_steps: 5
        }
    );
    assert_eq!(y, last.1);

    let mut integ = StiffIntegrator::new(StiffOptions {
        h_min: 0.5,
        ..options(1e-10, 1e-12)
    });
    let mut x = [2.0];
    let err = integ
        .integrate(
            &CosineRelax { lambda: 1e6 },
            0.0,
            10.0,
            &mut x,
            &mut |_, _| {},
        )
        .unwrap_err();
    let StiffError::StepSizeUnderflow { t, h, h_min } = err else {
        panic!("unexpected error {err:?}");
    };
    assert!(
        h < h_min && h_min == 0.5 && t == 0.0 && x[0] == 2.0,
        "{err:?}"
    );
}

#[test]
fn empty_interval_keeps_state_and_step_memory() {
    let mut integ = StiffIntegrator::default();
    let mut x = [1.0, 1.0];
    integrate_ok(&mut integ, &Smooth, 0.0, 0.5, &mut x);
    let h = integ.last_h;
    let copy = x;
    let stats = integrate_ok(&mut integ, &Smooth, 0.5, 0.5, &mut x);
    assert_eq!((stats, x, integ.last_h), (StepStats::default(), copy, h));
}

#[test]
fn finite_difference_jacobian_matches_analytic() {
    let sys = VanDerPol { mu: 10.0 };
    let y = [1.3, -0.7];
    let mut fd = DMatrix::zeros(2, 2);
    finite_difference_jacobian(&sys, 0.0, &y, &mut fd);
    let mut exact = DMatrix::zeros(2, 2);
    sys.jacobian(0.0, &y, &mut exact);
    for (a, b) in fd.iter().zip(exact.iter()) {
        assert!((a - b).abs() <= 1e-6 * b.abs().max(1.0), "{fd} vs {exact}");
    }
}
