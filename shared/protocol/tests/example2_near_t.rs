//! Example 2 (Section VI adaptive backstepping) to `T (1 - 1e-4)` and `T (1 - 1e-6)`.
//!
//! Below the generator's `f64` noise floor `d varpi/dt` is rounding noise, which the adaptive
//! law's `alpha_xi^(2 L_q)` weights would amplify without bound. Once an agent's generator
//! update over a tick is below its `f64` resolution for a few ticks in a row, its loop follows
//! the generator's value held from then on (`r' = 0`; see `tracking` and `engine`). Checked at
//! every logged tick past `0.99 T`: the output error is at most `1e-14`, `|theta_hat| <=
//! 1e-6 / alpha_xi(mu)`, and `||u||` at `t_end` is no larger than at `T (1 - 1e-2)`.

mod common;

use common::*;
use dptco_engine::engine::Row;

struct NearT {
    t_end: f64,
    held_since: Vec<Option<f64>>,
    rows: Vec<Vec<Row>>,
    targets: Vec<Vec<f64>>,
    errors: Vec<f64>,
}

fn run_to(eps_end: f64) -> NearT {
    let scenario = load(&scenario("paper-example2"), &eps(eps_end));
    let privates = scenario.load_all_private().expect("private files");
    let driven = drive(&scenario, &privates, |_| {});
    assert!(
        driven.failure.is_none(),
        "eps = {eps_end:e}: {:?}",
        driven.failure
    );
    let summary = driven.summary(&scenario, &privates);
    NearT {
        t_end: summary.run.t_end,
        held_since: driven
            .engines
            .iter()
            .map(|e| e.reference_held_since())
            .collect(),
        targets: summary.per_agent.iter().map(|a| a.target.clone()).collect(),
        errors: summary.per_agent.iter().map(|a| a.output_error).collect(),
        rows: driven.rows,
    }
}

/// `alpha_xi(mu) = mu^{3/2}` of the scenario.
fn alpha_xi(mu: f64) -> f64 {
    mu.powf(1.5)
}

fn check(eps_end: f64) {
    let r = run_to(eps_end);
    let big_t = 1.0;
    assert!(
        (r.t_end - big_t * (1.0 - eps_end)).abs() <= 1e-12,
        "the run must reach T (1 - {eps_end:e}), ended at {}",
        r.t_end
    );
    for (i, rows) in r.rows.iter().enumerate() {
        let since = r.held_since[i].unwrap_or_else(|| {
            panic!("agent {i}: the generator must come to rest in f64 before T (1 - {eps_end:e})")
        });
        assert!(since < r.t_end, "agent {i}: held from {since}");
        let mut u_at_0_99 = None;
        let mut worst_theta: f64 = 0.0;
        for row in rows.iter().filter(|row| row.t >= 0.99 * big_t) {
            let err = distance(&row.y, &r.targets[i]);
            assert!(
                err <= 1e-14,
                "agent {i}, t = {}: output error {err:e} > 1e-14",
                row.t
            );
            let theta = row.theta_hat.expect("Section VI has theta_hat");
            let bound = 1e-6 / alpha_xi(row.mu);
            assert!(
                theta.abs() <= bound,
                "agent {i}, t = {}: |theta_hat| = {:e} > 1e-6 / alpha_xi(mu) = {bound:e}",
                row.t,
                theta.abs()
            );
            worst_theta = worst_theta.max(theta.abs() * alpha_xi(row.mu));
            if u_at_0_99.is_none() {
                u_at_0_99 = Some(norm(&row.u));
            }
        }
        let u_start = u_at_0_99.expect("ticks past 0.99 T");
        let u_end = norm(&rows.last().unwrap().u);
        println!(
            "eps = {eps_end:e}, agent {i}: held from T - t = {:e}; output error {:e}; max alpha_xi |theta_hat| past 0.99 T {worst_theta:e}; ||u|| {u_start:e} at 0.99 T, {u_end:e} at t_end",
            big_t - since,
            r.errors[i]
        );
        assert!(
            u_end <= u_start,
            "agent {i}: ||u(t_end)|| = {u_end:e} > ||u(0.99 T)|| = {u_start:e}"
        );
    }
}

#[test]
fn example2_runs_to_t_times_1_minus_1e_4() {
    check(1e-4);
}

#[test]
fn example2_runs_to_t_times_1_minus_1e_6() {
    check(1e-6);
}
