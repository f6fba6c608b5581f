//! Accuracy of the optimum-seeking generator with the shipped scenarios' objectives.
//!
//! The generator does not depend on the plants, so these runs use scratch copies whose private
//! files keep only the objective and the initial generator state (`closed_loop.rs` checks that
//! the closed loop's estimates are the same numbers).

mod common;

use common::*;
use dptco_engine::engine::Row;
use std::path::{Path, PathBuf};

const HORIZONS: [f64; 3] = [0.5, 1.0, 2.0];

const EXAMPLE2_ALPHA: &str = "alpha = { family = \"power\", k = 10.0, p = 1.5 }";

/// A scratch copy of a shipped scenario with the plants and controllers removed.
fn objectives_only(name: &str) -> PathBuf {
    let dir = scenario_copy(name, "objectives-only");
    strip_plants(&dir);
    dir
}

/// Example 2's objectives with the generator gain `alpha = k mu`.
fn example2_with_linear_alpha(k: f64) -> PathBuf {
    let dir = objectives_only("paper-example2");
    edit(
        &dir.join("scenario.toml"),
        EXAMPLE2_ALPHA,
        &format!("alpha = {{ family = \"linear\", k = {k:?} }}"),
    );
    dir
}

/// Largest `varpi` error at `t0 + T (1 - eps)`, after checking the run got there.
fn varpi_error(label: &str, dir: &Path, big_t: f64, eps: f64) -> f64 {
    let r = run(dir, &at(big_t, eps));
    assert!(r.sim.failure.is_none(), "{:?}", r.sim.failure);
    let t_end = big_t * (1.0 - eps);
    assert!(
        (r.summary.t_reached - t_end).abs() <= 1e-12 * big_t,
        "reached {} instead of {t_end}",
        r.summary.t_reached
    );
    println!(
        "{label}, T = {big_t}, eps = {eps:e}: varpi error {:e}",
        r.summary.max_varpi_error
    );
    r.summary.max_varpi_error
}

#[test]
fn example1_objective_is_within_1e_10_at_0_99_t() {
    let dir = objectives_only("paper-example1");
    for big_t in HORIZONS {
        let e = varpi_error("paper-example1", &dir, big_t, 1e-2);
        assert!(e <= 1e-10, "T = {big_t}: varpi error {e:e} at 0.99 T");
    }
}

#[test]
fn both_examples_are_within_1e_12_at_0_999_t() {
    for name in ["paper-example1", "paper-example2"] {
        let dir = objectives_only(name);
        for big_t in HORIZONS {
            let e = varpi_error(name, &dir, big_t, 1e-3);
            assert!(
                e <= 1e-12,
                "{name}, T = {big_t}: varpi error {e:e} at 0.999 T"
            );
        }
    }
}

/// With `alpha = 10 mu`, `s(T (1 - eps)) = 10 ln(1/eps)` is only 46 at 0.99 T and 69 at
/// 0.999 T, and the slowest mode of Example 2's generator (ring6, Hessians about 5) decays at
/// about 0.16 per unit of `s`: the exact solution is still about 1e-7 away at 0.999 T. The
/// test pins that down (the error is the ODE's, not the integrator's, and decays at the
/// linearisation's slowest rate), then checks that a gain sized for that rate reaches 1e-12.
#[test]
fn example2_objectives_with_a_linear_alpha() {
    let dir = example2_with_linear_alpha(10.0);
    let e2 = varpi_error("example 2, alpha = 10 mu", &dir, 1.0, 1e-2);
    let e3 = varpi_error("example 2, alpha = 10 mu", &dir, 1.0, 1e-3);
    for big_t in HORIZONS {
        let e = varpi_error("example 2, alpha = 10 mu", &dir, big_t, 1e-3);
        assert!(
            (e - e3).abs() <= 1e-12,
            "alpha = k mu: the error at 0.999 T must not depend on T ({big_t}: {e:e} vs {e3:e})"
        );
    }
    // A four times smaller step gives the same error: it is the exact solution's.
    let fine = run(
        &dir,
        &dptco_formats::scenario::Overrides {
            eps: Some(1e-3),
            max_step: Some(0.025),
            ..Default::default()
        },
    );
    let ef = fine.summary.max_varpi_error;
    assert!(
        (ef - e3).abs() <= 0.01 * e3,
        "step 0.1: {e3:e}, step 0.025: {ef:e}"
    );
    // From 0.99 T to 0.999 T the clock advances by 10 ln 10 and the error shrinks at the
    // slowest rate of the generator's linearisation at z*.
    let rate = slowest_rate(&fine.scenario, &fine.privates, &fine.summary.z_star);
    let measured = (e2 / e3).ln() / (10.0 * 10f64.ln());
    assert!(
        (measured / rate - 1.0).abs() <= 0.15,
        "decay rate in s: measured {measured}, linearisation {rate}"
    );
    // A gain with k ln(1e3) * rate well above ln(1e12) reaches 1e-12 at 0.999 T.
    let k = 30.0;
    assert!(k * 1e3f64.ln() * rate > 30.0);
    let dir = example2_with_linear_alpha(k);
    for big_t in HORIZONS {
        let e = varpi_error(&format!("example 2, alpha = {k} mu"), &dir, big_t, 1e-3);
        assert!(
            e <= 1e-12,
            "alpha = {k} mu, T = {big_t}: varpi error {e:e} at 0.999 T"
        );
    }
}

/// Every row of every agent, against the same run for another `T`: the same fraction of `T`
/// and the same estimate.
fn assert_same_trajectory(name: &str, a: &[Vec<Row>], ta: f64, b: &[Vec<Row>], tb: f64) {
    assert_eq!(a.len(), b.len());
    for (i, (ra, rb)) in a.iter().zip(b).enumerate() {
        assert_eq!(ra.len(), rb.len(), "{name}: agent {i}: tick counts differ");
        for (x, y) in ra.iter().zip(rb) {
            assert!(
                (x.t / ta - y.t / tb).abs() <= 1e-12,
                "{name}: fractions of T differ: {} vs {}",
                x.t / ta,
                y.t / tb
            );
            let d = distance(&x.varpi, &y.varpi);
            assert!(
                d <= 1e-12,
                "{name}: agent {i} at t/T = {}: varpi differs by {d:e} between T = {ta} and {tb}",
                x.t / ta
            );
        }
    }
}

#[test]
fn linear_alpha_error_does_not_depend_on_t() {
    for name in ["paper-example1", "quadratic-ring6"] {
        let dir = objectives_only(name);
        for eps in [1e-1, 1e-2, 1e-3] {
            let base = run(&dir, &at(1.0, eps));
            assert!(matches!(
                base.scenario.spec.gains.alpha,
                dptco_engine::gains::GainFn::Linear { .. }
            ));
            for big_t in [0.5, 2.0] {
                let other = run(&dir, &at(big_t, eps));
                let (ea, eb) = (base.summary.max_varpi_error, other.summary.max_varpi_error);
                assert!(
                    (ea - eb).abs() <= 1e-12,
                    "{name}, eps = {eps}: varpi error {ea:e} for T = 1, {eb:e} for T = {big_t}"
                );
                assert_same_trajectory(name, &base.sim.rows, 1.0, &other.sim.rows, big_t);
            }
        }
    }
}
