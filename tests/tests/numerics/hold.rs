//! The `hold` end policy on both paper examples, in-process and as processes (iceoryx2; for
//! Example 1 also zenoh), bit-identically: after `t_end` the generator stands still, the reference stays at the last
//! estimate and each tracking loop keeps its plant there with its gains frozen at
//! `mu(t_end)`.
//!
//! Example 1 runs with Section V's bounded disturbance switched on (a torque
//! `d(t) = (2, 1) sin(5 t)` on every arm; the shipped example has none). At `mu(t_end) = 1e4`
//! its loop runs on the sliding surface's quasi-steady state (`alpha_s = exp(mu)` overflows),
//! where the matched disturbance is rejected exactly and `e1' = -k1 alpha_x(mu(t_end)) e1`: the
//! stated bound is that each output error stays at or below its value at `t_end` (plus
//! `1e-12` of rounding). The input stays within `(theta_5 + theta_6) g + |d|` (gravity and the
//! disturbance it cancels, plus 1 for the rest). Example 2 holds with `theta_hat` bounded by
//! its value at `t_end` (the leakage `-sigma alpha_xi theta_hat` decays it).

use dptco_tests::*;
use std::path::{Path, PathBuf};

/// Rounding allowed on top of the error at `t_end`.
const ROUNDING: f64 = 1e-12;

/// A copy of a shipped scenario with `[end] policy = "hold"`, `hold_until`, `hold_step`, its
/// topology by absolute path, and `plant_line` added under each agent's `[plant]`.
fn hold_copy(name: &str, until: f64, step: f64, plant_line: Option<&str>) -> PathBuf {
    let src = scenario(name);
    let dir = scratch(&format!("hold-{name}")).join(name);
    std::fs::create_dir_all(dir.join("private")).unwrap();
    let text = std::fs::read_to_string(src.join("scenario.toml")).unwrap();
    let ring = topology("ring6");
    let text: Vec<String> = text
        .lines()
        .map(|l| {
            if l.starts_with("topology = ") {
                format!("topology = {:?}", ring.to_str().unwrap())
            } else if l.starts_with("policy = ") {
                format!("policy = \"hold\"\nhold_until = {until:?}\nhold_step = {step:?}")
            } else {
                l.to_string()
            }
        })
        .collect();
    std::fs::write(dir.join("scenario.toml"), text.join("\n") + "\n").unwrap();
    for e in std::fs::read_dir(src.join("private")).unwrap() {
        let path = e.unwrap().path();
        let mut text = std::fs::read_to_string(&path).unwrap();
        if let Some(line) = plant_line {
            text = text.replace("[plant]\n", &format!("[plant]\n{line}\n"));
            assert!(text.contains(line), "{}", path.display());
        }
        std::fs::write(dir.join("private").join(path.file_name().unwrap()), text).unwrap();
    }
    dir
}

/// Column index of `name` in a header.
fn col(header: &[String], name: &str) -> usize {
    header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name} in {header:?}"))
}

/// What the hold phase of one run showed.
struct Held {
    /// Per agent: output error at `t_end`, largest output error after it.
    errors: Vec<(f64, f64)>,
    /// Per agent: largest `|u|` after `t_end`.
    u_hold: Vec<f64>,
    /// Per agent: `|theta_hat|` at `t_end`, largest after it (Section VI only).
    theta_hat: Vec<(f64, f64)>,
    /// Rows after `t_end` of agent 1.
    hold_rows: usize,
}

fn held(out: &Path) -> Held {
    let s = summary(out);
    let t_end = s["t_end"].as_f64().unwrap();
    let mut h = Held {
        errors: Vec::new(),
        u_hold: Vec::new(),
        theta_hat: Vec::new(),
        hold_rows: 0,
    };
    for a in s["per_agent"].as_array().unwrap() {
        let id = a["id"].as_u64().unwrap() as u32;
        let target: Vec<f64> = a["target"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let (header, rows) = csv(out, id);
        let (t, y1) = (col(&header, "t"), col(&header, "y1"));
        let u1 = col(&header, "u1");
        let error = |r: &Vec<f64>| {
            (0..target.len())
                .map(|c| (r[y1 + c] - target[c]).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        let at_end = rows.iter().find(|r| r[t] == t_end).expect("a row at t_end");
        let after: Vec<&Vec<f64>> = rows.iter().filter(|r| r[t] > t_end).collect();
        if id == 1 {
            h.hold_rows = after.len();
        }
        h.errors.push((
            error(at_end),
            after.iter().map(|r| error(r)).fold(0.0, f64::max),
        ));
        h.u_hold.push(
            after
                .iter()
                .flat_map(|r| r[u1..u1 + target.len()].iter())
                .fold(0.0f64, |m, x| m.max(x.abs())),
        );
        if let Some(th) = header.iter().position(|c| c == "theta_hat") {
            h.theta_hat.push((
                at_end[th].abs(),
                after.iter().map(|r| r[th].abs()).fold(0.0, f64::max),
            ));
        }
    }
    h
}

/// Simulate and launch a hold scenario; both bit-identical; the summary records the policy.
fn run_both(dir: &Path, name: &str, until: f64) -> (PathBuf, PathBuf) {
    let sim = scratch(&format!("{name}-sim"));
    let procs = scratch(&format!("{name}-procs"));
    simulate(dir, &sim, &[]);
    let o = launch(dir, &procs, &run_id(name), &["--quiet"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_bit_identical(&sim, &procs);
    for out in [&sim, &procs] {
        let s = summary(out);
        assert_eq!(s["end_policy"], "hold", "{s}");
        assert_eq!(s["hold_until"].as_f64(), Some(until));
        let hold_ticks = s["hold_ticks"].as_u64().unwrap();
        assert!(hold_ticks >= 50, "{hold_ticks}");
        assert_eq!(s["ticks"], s["scheduled_ticks"]);
        assert_eq!(s["t_reached"].as_f64(), Some(until));
        assert!(s["t_end"].as_f64().unwrap() < 1.0);
    }
    (sim, procs)
}

#[test]
fn example1_holds_its_outputs_under_a_bounded_disturbance() {
    let until = 1.2;
    let dir = hold_copy(
        "paper-example1",
        until,
        0.002,
        Some("disturbance = { amplitude = [2.0, 1.0], frequency = 5.0 }"),
    );
    let (sim, _) = run_both(&dir, "hold-ex1", until);
    // Over zenoh as well.
    let zenoh = scratch("hold-ex1-zenoh");
    let o = launch(
        &dir,
        &zenoh,
        &run_id("holdz"),
        &["--quiet", "--transport", "zenoh"],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_bit_identical(&sim, &zenoh);
    let h = held(&sim);
    assert!(h.hold_rows >= 100, "{}", h.hold_rows);
    for (i, (at_end, after)) in h.errors.iter().enumerate() {
        // The disturbance leaves about 1e-7 at t_end (none: 1e-15).
        assert!(*at_end < 1e-5, "agent {}: {at_end:e} at t_end", i + 1);
        assert!(
            *after <= at_end + ROUNDING,
            "agent {}: {after:e} after t_end against {at_end:e} at t_end",
            i + 1
        );
    }
    // (theta_5 + theta_6) g + |d| + 1.
    let bound = (2.0 + 1.2) * 9.8 + 2.0 + 1.0;
    for (i, u) in h.u_hold.iter().enumerate() {
        assert!(
            u.is_finite() && *u <= bound,
            "agent {}: |u| = {u} > {bound}",
            i + 1
        );
        assert!(*u > 0.0, "agent {}: no input while holding", i + 1);
    }
}

#[test]
fn example1_with_a_disturbance_and_no_hold_still_converges() {
    // The disturbance itself does not break the run before t_end (the stop policy's outputs).
    let dir = hold_copy(
        "paper-example1",
        1.2,
        0.002,
        Some("disturbance = { amplitude = [2.0, 1.0], frequency = 5.0 }"),
    );
    let text = std::fs::read_to_string(dir.join("scenario.toml")).unwrap();
    let stop: String = text
        .lines()
        .filter(|l| !l.starts_with("hold_"))
        .map(|l| {
            if l.starts_with("policy = ") {
                "policy = \"stop\"\n".to_string()
            } else {
                format!("{l}\n")
            }
        })
        .collect();
    std::fs::write(dir.join("scenario.toml"), stop).unwrap();
    let out = scratch("hold-ex1-stop");
    simulate(&dir, &out, &[]);
    let s = summary(&out);
    assert_eq!(s["end_policy"], "stop");
    assert!(s.get("hold_until").is_none());
    assert!(s["max_output_error"].as_f64().unwrap() < 1e-5, "{s}");
}

#[test]
fn example2_holds_its_outputs_with_theta_hat_bounded() {
    let until = 1.5;
    let dir = hold_copy("paper-example2", until, 0.005, None);
    let (sim, _) = run_both(&dir, "hold-ex2", until);
    let h = held(&sim);
    assert!(h.hold_rows >= 100, "{}", h.hold_rows);
    for (i, (at_end, after)) in h.errors.iter().enumerate() {
        assert!(*at_end < 1e-9, "agent {}: {at_end:e} at t_end", i + 1);
        assert!(
            *after <= at_end + ROUNDING,
            "agent {}: {after:e} after t_end against {at_end:e}",
            i + 1
        );
    }
    assert_eq!(h.theta_hat.len(), 6);
    for (i, (at_end, after)) in h.theta_hat.iter().enumerate() {
        assert!(
            after.is_finite() && *after <= at_end + ROUNDING,
            "agent {}: |theta_hat| {after} after t_end against {at_end}",
            i + 1
        );
    }
    // The report draws the hold phase (shaded) on a time axis that reaches hold_until.
    let o = coordinator(&["report", "--quiet", sim.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let svg = std::fs::read_to_string(sim.join("report").join("fig5-adaptive-states.svg")).unwrap();
    assert!(
        svg.lines().any(|l| l.trim() == "hold"),
        "no hold label in the figure"
    );
    let md = std::fs::read_to_string(sim.join("report").join("report.md")).unwrap();
    let captions = md.matches("is the hold phase").count();
    assert!(
        captions >= 3,
        "the captions of the figures against t should name the hold phase, {captions} do"
    );
    let s = summary(&sim);
    for (i, u) in h.u_hold.iter().enumerate() {
        let peak = s["per_agent"][i]["max_abs_u"].as_f64().unwrap();
        assert!(
            u.is_finite() && *u <= peak,
            "agent {}: |u| {u} in the hold phase above the run's peak {peak}",
            i + 1
        );
    }
}
