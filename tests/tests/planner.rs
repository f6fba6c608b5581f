//! The accuracy planner against measured runs: `coordinator plan`'s predicted generator error
//! at `t_end` next to `coordinator simulate`'s `max_varpi_error`, on the paper's two examples
//! and on scaffolded graphs (shipped ones, weighted random ones with small `lambda_2`, and the
//! issue's case of 9 agents, dimension 3, `alpha = 30 mu`). Whenever the measured error is
//! above the `f64` floor the two must agree within a factor of 10.
//!
//! `cargo test --release -p dptco-tests --test planner -- --nocapture` prints the table of
//! docs/PLANNER.md.

use dptco_formats::topology;
use dptco_tests::{bin, coordinator, scenario, scratch, simulate, summary};
use std::path::{Path, PathBuf};

/// Measured errors at or below this are rounding, not the generator's decay (the runs'
/// `z*` are of order 1 to 400).
const FLOOR: f64 = 1e-12;

/// A number after `key` in the planner's text.
fn number_after(text: &str, key: &str) -> f64 {
    let start = text
        .find(key)
        .unwrap_or_else(|| panic!("{key:?} not in:\n{text}"))
        + key.len();
    let word: String = text[start..]
        .trim_start()
        .chars()
        .take_while(|c| !c.is_whitespace() && !matches!(c, ',' | ';' | ')'))
        .collect();
    word.parse()
        .unwrap_or_else(|e| panic!("{word:?} after {key:?}: {e}"))
}

/// `coordinator plan` with extra flags: its whole text.
fn plan(dir: &Path, extra: &[&str]) -> String {
    let mut args = vec!["plan", "--scenario", dir.to_str().unwrap()];
    args.extend_from_slice(extra);
    let o = coordinator(&args);
    assert!(
        o.status.success(),
        "plan failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout).unwrap()
}

/// Scaffold a scenario for a topology file.
fn scaffold(topology_file: &Path, dimension: usize, seed: u64, name: &str) -> PathBuf {
    let out = scratch(name).join("scenario");
    let o = coordinator(&[
        "scaffold",
        "--topology",
        topology_file.to_str().unwrap(),
        "--seed",
        &seed.to_string(),
        "--dimension",
        &dimension.to_string(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

/// A weighted random connected topology written to a file.
fn random_topology(n: usize, p: f64, seed: u64) -> PathBuf {
    let topo = topology::random_connected(n, p, seed, true).unwrap();
    let file = scratch(&format!("topology-random{n}-{seed}")).join("topology.toml");
    std::fs::write(&file, topo.to_toml()).unwrap();
    file
}

/// A path of `n` agents with weights from 0.6 up in steps of 0.15 (small `lambda_2`).
fn weighted_path(n: usize) -> PathBuf {
    let edges: Vec<String> = (1..n)
        .map(|i| {
            format!(
                "{{ between = [{i}, {}], weight = {:?} }}",
                i + 1,
                0.6 + 0.15 * (i - 1) as f64
            )
        })
        .collect();
    let ids: Vec<String> = (1..=n).map(|i| i.to_string()).collect();
    let text = format!(
        "name = \"wpath{n}\"\nagents = [{}]\nedges = [{}]\n",
        ids.join(", "),
        edges.join(", ")
    );
    let file = scratch(&format!("topology-wpath{n}")).join("topology.toml");
    std::fs::write(&file, text).unwrap();
    file
}

/// Replace the `alpha = ...` line of a scenario with `alpha = k mu`.
fn set_linear_alpha(dir: &Path, k: f64) {
    let file = dir.join("scenario.toml");
    let text = std::fs::read_to_string(&file).unwrap();
    let replaced: Vec<String> = text
        .lines()
        .map(|l| {
            if l.trim_start().starts_with("alpha = ") {
                format!("alpha = {{ family = \"linear\", k = {k:?} }}")
            } else {
                l.to_string()
            }
        })
        .collect();
    std::fs::write(&file, replaced.join("\n") + "\n").unwrap();
}

/// A scaffolded case: name, topology file, dimension, seed, `k` of `alpha = k mu` to set
/// instead of the scaffold's, `--eps`.
type Scaffolded = (String, PathBuf, usize, u64, Option<f64>, &'static str);

struct Row {
    case: String,
    lambda_2: f64,
    predicted: f64,
    measured: f64,
    ticks: u64,
}

/// Plan and simulate one case.
fn measure(case: &str, dir: &Path, extra: &[&str]) -> Row {
    let text = plan(dir, extra);
    let out = scratch(&format!("planner-{}", case.replace([' ', '=', ','], "")));
    simulate(dir, &out, extra);
    let s = summary(&out);
    Row {
        case: case.to_string(),
        lambda_2: number_after(&text, "lambda_2 ="),
        predicted: number_after(&text, "predicted error at t_end:"),
        measured: s["max_varpi_error"].as_f64().unwrap(),
        ticks: s["ticks"].as_u64().unwrap(),
    }
}

#[test]
fn predictions_match_measured_runs_within_a_factor_of_ten() {
    let _ = bin("coordinator");
    let mut rows = measure_the_paper_examples();
    for (case, topo, m, seed, k, eps) in &scaffolded_cases() {
        let dir = scaffold(topo, *m, *seed, "planner-scaffold");
        if let Some(k) = k {
            set_linear_alpha(&dir, *k);
        }
        rows.push(measure(case, &dir, &["--eps", eps]));
    }
    print_the_table(&rows);
    check_the_rows(&rows);
}

/// The paper's two examples, each at its own `eps` and at two others, planned and simulated.
fn measure_the_paper_examples() -> Vec<Row> {
    let mut rows = Vec::new();
    for (example, eps) in [
        ("paper-example1", None),
        ("paper-example1", Some("0.3")),
        ("paper-example1", Some("0.05")),
        ("paper-example2", None),
        ("paper-example2", Some("0.5")),
        ("paper-example2", Some("0.05")),
    ] {
        let extra: Vec<&str> = eps.map(|e| vec!["--eps", e]).unwrap_or_default();
        let case = match eps {
            Some(e) => format!("{example}, eps = {e}"),
            None => example.to_string(),
        };
        rows.push(measure(&case, &scenario(example), &extra));
    }
    rows
}

/// The scaffolded cases: shipped graphs, weighted random ones and the weighted path.
fn scaffolded_cases() -> Vec<Scaffolded> {
    let shipped = |name: &str| dptco_tests::topology(name);
    let mut scaffolds: Vec<Scaffolded> = vec![
        ("ring6, m = 2".into(), shipped("ring6"), 2, 1, None, "0.1"),
        ("path6, m = 3".into(), shipped("path6"), 3, 2, None, "0.1"),
        ("star6, m = 2".into(), shipped("star6"), 2, 3, None, "0.05"),
        (
            "complete6, m = 4".into(),
            shipped("complete6"),
            4,
            4,
            None,
            "0.1",
        ),
        (
            "random10, m = 2".into(),
            shipped("random10"),
            2,
            5,
            None,
            "0.1",
        ),
        ("ring24, m = 1".into(), shipped("ring24"), 1, 6, None, "0.2"),
        (
            "weighted random tree 20, m = 2".into(),
            random_topology(20, 0.0, 7),
            2,
            7,
            None,
            "0.1",
        ),
        (
            "weighted random 16 (sparse), m = 2".into(),
            random_topology(16, 0.02, 8),
            2,
            8,
            None,
            "0.2",
        ),
    ];
    // The kind of graph: 9 agents, dimension 3, a weighted sparse graph, scaffold
    // objectives, alpha = k mu for several k at the scaffold's eps.
    for k in [30.0, 60.0, 100.0, 200.0] {
        scaffolds.push((
            format!("weighted path 9, m = 3, alpha = {k} mu"),
            weighted_path(9),
            3,
            9,
            Some(k),
            "0.001",
        ));
    }
    scaffolds
}

/// Prints the table of docs/PLANNER.md.
fn print_the_table(rows: &[Row]) {
    println!("| case | lambda_2 | ticks | predicted | measured | measured / predicted |");
    println!("|---|---|---|---|---|---|");
    for r in rows {
        println!(
            "| {} | {:.3} | {} | {:.2e} | {:.2e} | {} |",
            r.case,
            r.lambda_2,
            r.ticks,
            r.predicted,
            r.measured,
            if r.measured > FLOOR {
                format!("{:.3}", r.measured / r.predicted)
            } else {
                "(floor)".into()
            }
        );
    }
}

/// Checks that enough cases, weighted small-`lambda_2` ones among them, are above the floor,
/// that each of them is predicted within a factor of 10, and that the others are predicted
/// at the floor too.
fn check_the_rows(rows: &[Row]) {
    let compared: Vec<&Row> = rows.iter().filter(|r| r.measured > FLOOR).collect();
    assert!(
        compared.len() >= 12,
        "only {} cases above the floor",
        compared.len()
    );
    // Weighted random graphs with small lambda_2 are among them.
    assert!(
        compared
            .iter()
            .any(|r| r.case.starts_with("weighted") && r.lambda_2 < 0.1),
        "no weighted graph with lambda_2 < 0.1 above the floor"
    );
    for r in compared {
        let ratio = r.measured / r.predicted;
        assert!(
            (0.1..=10.0).contains(&ratio),
            "{}: predicted {:e}, measured {:e}",
            r.case,
            r.predicted,
            r.measured
        );
    }
    // At the floor the prediction says so too.
    for r in rows.iter().filter(|r| r.measured <= FLOOR) {
        assert!(
            r.predicted <= 100.0 * FLOOR,
            "{}: {:e}",
            r.case,
            r.predicted
        );
    }
}

#[test]
fn the_preflight_warns_and_its_gain_reaches_the_goal() {
    // The case: 9 agents on a weighted graph, dimension 3, alpha = 30 mu.
    let topo = weighted_path(9);
    let dir = scaffold(&topo, 3, 9, "planner-warn");
    set_linear_alpha(&dir, 30.0);
    let out = scratch("planner-warn-run");
    let o = coordinator(&[
        "simulate",
        "--scenario",
        dir.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--log-format",
        "json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let log = String::from_utf8_lossy(&o.stderr).to_string();
    let warning = log
        .lines()
        .find(|l| l.contains("the planner predicts a generator error of"))
        .unwrap_or_else(|| panic!("no planner warning in:\n{log}"));
    assert!(warning.contains("WARN"), "{warning}");
    assert!(s_measured(&out) > 1e-6, "the warned run is accurate");
    // The warning's k with the same max_step reaches 1e-10 (to within the factor of 10).
    let k = number_after(warning, "(k =");
    assert!(k > 30.0, "{warning}");
    set_linear_alpha(&dir, k);
    let again = scratch("planner-warn-rerun");
    let o = coordinator(&[
        "simulate",
        "--scenario",
        dir.to_str().unwrap(),
        "--out",
        again.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        !String::from_utf8_lossy(&o.stderr).contains("the planner predicts"),
        "the recommended gain still warns"
    );
    let measured = s_measured(&again);
    assert!(measured <= 1e-9, "alpha = {k} mu: measured {measured:e}");
}

fn s_measured(out: &Path) -> f64 {
    summary(out)["max_varpi_error"].as_f64().unwrap()
}

#[test]
fn launch_warns_in_its_preflight_and_not_without_it_and_plan_says_what_it_reads() {
    let help = coordinator(&["plan", "--help"]);
    assert!(
        String::from_utf8_lossy(&help.stdout).contains("reads every private file"),
        "{}",
        String::from_utf8_lossy(&help.stdout)
    );
    let dir = scaffold(&weighted_path(9), 3, 9, "planner-launch");
    set_linear_alpha(&dir, 30.0);
    for (flags, warns) in [(vec![], true), (vec!["--no-preflight"], false)] {
        let out = scratch("planner-launch-run");
        let run = dptco_tests::run_id("plan");
        let mut extra = vec!["--quiet"];
        extra.extend(flags.iter().copied());
        let o = dptco_tests::launch(&dir, &out, &run, &extra);
        let log = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{log}");
        assert_eq!(
            log.contains("the planner predicts a generator error of"),
            warns,
            "{flags:?}: {log}"
        );
    }
}
