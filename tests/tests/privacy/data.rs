//! What an observer of the wire learns of an agent's private data, on real recorded
//! multi-process runs of the data scenarios (`launch --record`). The property measured is the
//! agent's local minimiser `argmin f_i`, a function of its samples that no other party holds;
//! the truth comes from the private files, which no observer reads.
//!
//! * Plain mode: the global observer (c) reconstructs `grad f_i` along the run to 1e-6
//!   relative. For least squares (`diabetes-ring6`) the gradient is affine, so the minimiser of
//!   the fitted quadratic model is `argmin f_i` to 1e-6 relative; for logistic regression
//!   (`breast-cancer-ring6`) the same model is only an approximation, and its error is printed;
//!   for both, the error is within what strong convexity certifies from the true gradient at
//!   the estimate (`||grad f_i(b)|| / rho_i`).
//!   The coordinator (a) has no data (its estimate is zero) and one ring neighbour (b) misses
//!   the target's other neighbour: its best estimate of `argmin f_i` is off by more than 10 %.
//! * Masked mode (least squares): the global observer's estimate is shifted by exactly
//!   `-H_i^-1 p_i(t0)`, the mask seen through the agent's curvature, by more than the spread of
//!   the agents' minimisers.
//!
//! `diabetes-ring6` runs to `--eps 0.5` here (6708 ticks instead of 66850): least squares'
//! gradient is affine, so any stretch of the run with enough points gives the same answer,
//! and the recording stays small. Run with `--nocapture` to see the numbers.

use dptco_formats::recording::{Recording, FILE_NAME};
use dptco_formats::scenario::{Overrides, PrivateSpec, Scenario};
use dptco_privacy::attack::{self, Score, StandIn, View};
use dptco_tests::*;
use std::path::{Path, PathBuf};

fn load(name: &str) -> (Scenario, Vec<PrivateSpec>) {
    load_all(&scenario(name), &Overrides::default())
}

fn recorded_run(name: &str, label: &str, extra: &[&str]) -> (PathBuf, Recording) {
    let out = scratch(label);
    let mut flags = vec!["--record", "--quiet"];
    flags.extend_from_slice(extra);
    let o = launch(&scenario(name), &out, &run_id("dattack"), &flags);
    assert!(
        o.status.success(),
        "{label}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let rec = Recording::read(&out.join(FILE_NAME)).expect("recording");
    (out, rec)
}

fn score(scn: &Scenario, rec: &Recording, view: View, p: &PrivateSpec, stand_in: StandIn) -> Score {
    let seen = attack::restrict(rec, view, &scn.topology).unwrap();
    let recon = attack::reconstruct(
        &seen,
        &scn.topology,
        scn.spec.schedule.scheme,
        p.id,
        stand_in,
    )
    .unwrap();
    attack::score(&recon, rec, &p.objective)
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn diff(a: &[f64], b: &[f64]) -> Vec<f64> {
    a.iter().zip(b).map(|(x, y)| x - y).collect()
}

/// `||b_estimate - b_true|| / ||b_true||`.
fn minimiser_error(s: &Score) -> f64 {
    let (t, e) = (s.b_true.as_ref().unwrap(), s.b_estimate.as_ref().unwrap());
    norm(&diff(e, t)) / norm(t)
}

/// The largest distance between two agents' local minimisers, relative to the largest norm.
fn spread(privates: &[PrivateSpec]) -> f64 {
    let b: Vec<Vec<f64>> = privates
        .iter()
        .map(|p| attack::local_minimiser(&p.objective).unwrap())
        .collect();
    let mut worst: f64 = 0.0;
    for x in &b {
        for y in &b {
            worst = worst.max(norm(&diff(x, y)));
        }
    }
    worst / b.iter().map(|x| norm(x)).fold(0.0, f64::max)
}

/// What strong convexity (constant `rho_i`) certifies of an estimate `b` of `argmin f_i`
/// from the true gradient there, relative to `||argmin f_i||`: `||b - argmin f_i|| <=
/// ||grad f_i(b)|| / rho_i`, whatever `b` is.
fn certified_error(p: &PrivateSpec, s: &Score) -> f64 {
    let (t, e) = (s.b_true.as_ref().unwrap(), s.b_estimate.as_ref().unwrap());
    let mut g = vec![0.0; e.len()];
    p.objective.gradient(e, &mut g);
    let rho = p.objective.strong_convexity();
    assert!(rho > 0.0, "agent {}: not strongly convex", p.id);
    norm(&g) / rho / norm(t)
}

/// One agent's column group (`p`, `varpi`) at row `row` of its trajectory.
fn group(out: &Path, id: u32, prefix: &str, row: usize) -> Vec<f64> {
    let (header, rows) = csv(out, id);
    header
        .iter()
        .enumerate()
        .filter(|(_, h)| {
            h.strip_prefix(prefix)
                .is_some_and(|r| !r.is_empty() && r.bytes().all(|b| b.is_ascii_digit()))
        })
        .map(|(j, _)| rows[row][j])
        .collect()
}

/// The plain-mode checks of one data scenario; `exact`: the objective is least squares, whose
/// affine gradient gives the global observer `argmin f_i` exactly.
fn plain(name: &str, extra: &[&str], exact: bool) {
    let _serial = serial();
    let (scn, privates) = load(name);
    let (_, rec) = recorded_run(name, &format!("data-attack-{name}"), extra);
    println!(
        "plain mode, {name}: spread of the local minimisers {:.3} (relative)",
        spread(&privates)
    );
    println!(" agent | (c) gradient error | (c) argmin f_i error (certified bound) | (a) gradient, argmin error | (b) best neighbour by argmin error: gradient, argmin error");
    for p in &privates {
        let c = score(&scn, &rec, View::All, p, StandIn::SeenMean);
        assert!(c.gradient_error < 1e-6, "agent {}: {c:?}", p.id);
        let c_min = minimiser_error(&c);
        // Exact or not, the estimate is no further from argmin f_i than strong convexity
        // allows for the true gradient there.
        let certified = certified_error(p, &c);
        assert!(
            c_min <= certified * (1.0 + 1e-9) + 1e-12,
            "agent {}: argmin f_i error {c_min:e} above {certified:e}",
            p.id
        );
        if exact {
            assert!(c_min < 1e-6, "agent {}: argmin f_i error {c_min:e}", p.id);
        }
        let a = score(&scn, &rec, View::Coordinator, p, StandIn::SeenMean);
        assert!(a.gradient_error >= 0.99, "agent {}: {a:?}", p.id);
        // Without data the estimate is zero: the error is the whole minimiser.
        assert!((minimiser_error(&a) - 1.0).abs() < 1e-12);
        let j = scn.topology.index_of(p.id).unwrap();
        let mut best: Option<(f64, f64, u32)> = None;
        for (n, _) in scn.topology.neighbours(j) {
            let nid = scn.topology.agents()[*n];
            for stand_in in [StandIn::SeenMean, StandIn::Target] {
                let b = score(&scn, &rec, View::Neighbour(nid), p, stand_in);
                // Its gradient estimate can come close (within 1 % at some stand-ins), but
                // not the minimiser: that needs the gradient exactly.
                let e = (b.gradient_error, minimiser_error(&b), nid);
                assert!(e.1 > 0.1, "agent {} seen by {nid}: {b:?}", p.id);
                if best.is_none_or(|x| e.1 < x.1) {
                    best = Some(e);
                }
            }
        }
        let best = best.unwrap();
        println!(
            " {} | {:.1e} | {:.2e} ({certified:.2e}) | {:.2}, {:.2} | {:.2}, {:.2} (agent {})",
            p.id,
            c.gradient_error,
            c_min,
            a.gradient_error,
            minimiser_error(&a),
            best.0,
            best.1,
            best.2
        );
    }
}

#[test]
fn plain_mode_the_global_observer_recovers_a_least_squares_minimiser_exactly() {
    plain("diabetes-ring6", &["--eps", "0.5"], true);
}

#[test]
fn plain_mode_the_global_observer_gets_logistic_gradients_but_only_a_model_of_the_minimiser() {
    plain("breast-cancer-ring6", &[], false);
}

#[test]
fn masked_mode_shifts_the_least_squares_minimiser_by_the_mask_through_the_curvature() {
    let _serial = serial();
    let name = "diabetes-ring6";
    let (scn, privates) = load(name);
    let scale = 1000.0;
    let (out, rec) = recorded_run(
        name,
        "data-attack-masked",
        &[
            "--eps",
            "0.5",
            "--privacy",
            "masked",
            "--mask-scale",
            "1000",
        ],
    );
    let spread = spread(&privates);
    println!(
        "masked mode (S = {scale}), {name}: spread of the local minimisers {spread:.3} (relative)"
    );
    println!(
        " agent | ||p_i(t0)|| | (c) argmin f_i error | predicted shift H^-1 p_i(t0) agrees to"
    );
    for p in &privates {
        let p0 = group(&out, p.id, "p", 0);
        assert!(norm(&p0) > 0.0 && p0.iter().all(|x| x.abs() <= scale * 6.0));
        let c = score(&scn, &rec, View::All, p, StandIn::SeenMean);
        let (t, e) = (c.b_true.as_ref().unwrap(), c.b_estimate.as_ref().unwrap());
        // grad f_i + p_i(t0) = H (z - b) + p vanishes at b - H^-1 p.
        let h = p.objective.hessian(t);
        let shift = h
            .cholesky()
            .unwrap()
            .solve(&nalgebra::DVector::from_column_slice(&p0));
        let predicted: Vec<f64> = t.iter().zip(shift.iter()).map(|(b, s)| b - s).collect();
        let agreement = norm(&diff(e, &predicted)) / norm(&diff(&predicted, t));
        assert!(agreement < 1e-6, "agent {}: {agreement:e}", p.id);
        let err = minimiser_error(&c);
        assert!(
            err > spread,
            "agent {}: the mask hides less than the spread",
            p.id
        );
        println!(
            " {} | {:.3e} | {:.2} | {:.1e}",
            p.id,
            norm(&p0),
            err,
            agreement
        );
    }
}
