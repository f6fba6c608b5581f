//! Property-based tests of the topology and scenario parsers over generated inputs.
//!
//! * Neither parser panics, on arbitrary text or on generated near-valid files.
//! * The topology parser accepts exactly the graphs an independent oracle calls valid (ids in
//!   range and unique, known endpoints, no self-loop, finite positive weights, every pair
//!   listed once, no isolated agent, connected), and every accepted graph is connected and
//!   symmetric, its Laplacian has zero row sums, and it round-trips through `to_toml`.
//! * Every accepted public scenario has finite positive `T`, `eps` in (0, 1), a dimension in
//!   range, a class K-infinity `alpha` and a schedule of at most `MAX_TICKS` ticks; every
//!   accepted private file has finite vectors of the scenario's dimension and symmetric
//!   positive-definite matrices.
//!
//! `PROPTEST_CASES` sets the number of cases (default 256 per property).

#[allow(dead_code)]
#[path = "../../../tests/src/files.rs"]
mod files;

use dptco_engine::objective::Objective;
use dptco_formats::scenario::{self, Overrides, PrivateSpec, PublicSpec, Scenario, MAX_TICKS};
use dptco_formats::topology::{self, Topology, MAX_AGENTS};
use files::{scenario, scenario_copy, topology, TempDir};
use nalgebra::DMatrix;
use proptest::prelude::*;
use proptest::test_runner::FileFailurePersistence;
use std::collections::{HashMap, HashSet};
use std::path::Path;

// ---------------------------------------------------------------------------------------------
// Topologies
// ---------------------------------------------------------------------------------------------

/// How an edge is written.
#[derive(Debug, Clone)]
enum EdgeForm {
    /// `[a, b]`.
    Pair,
    /// `{ between = [a, b] }`, with a weight written as given (a TOML number or `nan`/`inf`).
    Table(Option<String>),
}

/// A generated topology file: agent ids and edges as written (possibly invalid).
#[derive(Debug, Clone)]
struct GenTopology {
    agents: Vec<i64>,
    edges: Vec<(i64, i64, EdgeForm)>,
    /// Write the edges as `[[edges]]` sections rather than an inline array.
    sections: bool,
}

impl GenTopology {
    fn to_toml(&self) -> String {
        let agents: Vec<String> = self.agents.iter().map(|a| a.to_string()).collect();
        let mut text = format!("name = \"generated\"\nagents = [{}]\n", agents.join(", "));
        let table = |a: i64, b: i64, w: &Option<String>| match w {
            Some(w) => format!("between = [{a}, {b}], weight = {w}"),
            None => format!("between = [{a}, {b}]"),
        };
        if self.sections && !self.edges.is_empty() {
            for (a, b, form) in &self.edges {
                let body = match form {
                    EdgeForm::Pair => table(*a, *b, &None),
                    EdgeForm::Table(w) => table(*a, *b, w),
                };
                text.push_str(&format!(
                    "\n[[edges]]\n{}\n",
                    body.replace(", weight", "\nweight")
                ));
            }
        } else {
            let edges: Vec<String> = self
                .edges
                .iter()
                .map(|(a, b, form)| match form {
                    EdgeForm::Pair => format!("[{a}, {b}]"),
                    EdgeForm::Table(w) => format!("{{ {} }}", table(*a, *b, w)),
                })
                .collect();
            text.push_str(&format!("edges = [{}]\n", edges.join(", ")));
        }
        text
    }

    /// The weight an edge has, if it can be read as a number.
    fn weight(form: &EdgeForm) -> f64 {
        match form {
            EdgeForm::Pair | EdgeForm::Table(None) => 1.0,
            EdgeForm::Table(Some(w)) => match w.as_str() {
                "nan" | "+nan" | "-nan" => f64::NAN,
                "inf" | "+inf" => f64::INFINITY,
                "-inf" => f64::NEG_INFINITY,
                other => other.parse().expect("generated weights are numbers"),
            },
        }
    }

    /// Independent check of the rules the parser must enforce.
    fn oracle_valid(&self) -> bool {
        let n = self.agents.len();
        if n == 0 || n > MAX_AGENTS {
            return false;
        }
        let mut index = HashMap::new();
        for (i, &id) in self.agents.iter().enumerate() {
            if !(1..=u32::MAX as i64).contains(&id) || index.insert(id, i).is_some() {
                return false;
            }
        }
        let mut pairs = HashSet::new();
        let mut parent: Vec<usize> = (0..n).collect();
        fn find(p: &mut [usize], mut i: usize) -> usize {
            while p[i] != i {
                p[i] = p[p[i]];
                i = p[i];
            }
            i
        }
        let mut degree = vec![0usize; n];
        for (a, b, form) in &self.edges {
            let (Some(&i), Some(&j)) = (index.get(a), index.get(b)) else {
                return false;
            };
            let w = Self::weight(form);
            if i == j || !(w.is_finite() && w > 0.0) || !pairs.insert((i.min(j), i.max(j))) {
                return false;
            }
            degree[i] += 1;
            degree[j] += 1;
            let (ri, rj) = (find(&mut parent, i), find(&mut parent, j));
            parent[ri] = rj;
        }
        if degree.contains(&0) {
            return false;
        }
        let root = find(&mut parent, 0);
        (0..n).all(|i| find(&mut parent, i) == root)
    }
}

/// Weights as written: mostly valid, some zero, negative, non-finite, tiny or huge.
fn weight_text() -> impl Strategy<Value = Option<String>> {
    prop_oneof![
        3 => Just(None),
        3 => (1u32..400).prop_map(|w| Some(format!("{:?}", w as f64 / 100.0))),
        1 => (1i64..5).prop_map(|w| Some(w.to_string())),
        1 => prop::sample::select(vec![
            "0.0", "-0.0", "-1.5", "nan", "inf", "-inf", "1e-300", "1e300", "0",
        ])
        .prop_map(|w| Some(w.to_string())),
    ]
}

fn edge_form() -> impl Strategy<Value = EdgeForm> {
    prop_oneof![2 => Just(EdgeForm::Pair), 1 => weight_text().prop_map(EdgeForm::Table)]
}

/// Edge forms with valid weights only.
fn valid_edge_form() -> impl Strategy<Value = EdgeForm> {
    prop_oneof![
        2 => Just(EdgeForm::Pair),
        1 => Just(EdgeForm::Table(None)),
        2 => (1u32..400).prop_map(|w| EdgeForm::Table(Some(format!("{:?}", w as f64 / 100.0)))),
        1 => (1i64..5).prop_map(|w| EdgeForm::Table(Some(w.to_string()))),
    ]
}

/// A connected graph on `n` agents (a random spanning tree plus extra edges), written with
/// random ids; then, with some probability, one mutation that may make it invalid.
fn near_valid_topology() -> impl Strategy<Value = GenTopology> {
    (2usize..12)
        .prop_flat_map(|n| {
            (
                Just(n),
                prop::collection::vec(any::<prop::sample::Index>(), n - 1),
                prop::collection::vec((0..n, 0..n), 0..n),
                prop::collection::vec(valid_edge_form(), 2 * n),
                Just((1..=n as i64).collect::<Vec<i64>>()).prop_shuffle(),
                // Spread the ids over the whole id range.
                any::<bool>(),
                any::<bool>(),
                0u8..14,
                any::<prop::sample::Index>(),
                prop::sample::select(vec!["0.0", "-0.0", "-2.5", "nan", "-inf", "inf"]),
            )
        })
        .prop_map(
            |(n, parents, extra, forms, ids, spread, sections, mutation, at, bad_weight)| {
                let ids: Vec<i64> = if spread {
                    ids.iter().map(|id| id * (u32::MAX as i64 / 16)).collect()
                } else {
                    ids
                };
                let mut edges = Vec::new();
                let mut seen = HashSet::new();
                for (i, p) in parents.iter().enumerate() {
                    let child = i + 1;
                    let parent = p.index(child);
                    seen.insert((parent.min(child), parent.max(child)));
                    edges.push((ids[parent], ids[child]));
                }
                for (a, b) in extra {
                    if a != b && seen.insert((a.min(b), a.max(b))) {
                        edges.push((ids[a], ids[b]));
                    }
                }
                let mut g = GenTopology {
                    agents: ids.clone(),
                    edges: edges
                        .into_iter()
                        .zip(forms.into_iter().cycle())
                        .map(|((a, b), f)| (a, b, f))
                        .collect(),
                    sections,
                };
                let e = at.index(g.edges.len());
                match mutation {
                    0 => g.edges.push((g.edges[e].0, g.edges[e].0, EdgeForm::Pair)),
                    9 => g.edges[e].2 = EdgeForm::Table(Some(bad_weight.to_string())),
                    1 => {
                        let (a, b, _) = g.edges[e].clone();
                        g.edges.push((b, a, EdgeForm::Pair));
                    }
                    2 => {
                        let (a, b, _) = g.edges[e].clone();
                        g.edges.push((b, a, EdgeForm::Table(Some("7.5".into()))));
                    }
                    3 => g.edges[e].0 = 0,
                    4 => g.edges[e].1 = u32::MAX as i64 + 1,
                    5 => g.agents.push(*g.agents.iter().max().unwrap() + 1),
                    6 => {
                        g.edges.remove(e);
                    }
                    7 => {
                        let dup = g.agents[at.index(n)];
                        g.agents.push(dup);
                    }
                    8 => g.agents[at.index(n)] = -3,
                    _ => {}
                }
                g
            },
        )
}

/// Anything: short id lists and edges over a small id range, so that duplicates, unknown
/// ids, self-loops and disconnection are common.
fn arbitrary_topology() -> impl Strategy<Value = GenTopology> {
    (
        prop::collection::vec(-1i64..9, 0..9),
        prop::collection::vec((-1i64..9, -1i64..9, edge_form()), 0..14),
        any::<bool>(),
    )
        .prop_map(|(agents, edges, sections)| GenTopology {
            agents,
            edges,
            sections,
        })
}

/// The properties every accepted topology has.
fn check_accepted(t: &Topology, g: &GenTopology) {
    let n = t.n();
    assert_eq!(n, g.agents.len());
    assert!((1..=MAX_AGENTS).contains(&n));
    assert!(t.is_connected(), "accepted but disconnected: {g:?}");
    for i in 0..n {
        assert_eq!(t.id_of(i).map(i64::from), Some(g.agents[i]), "file order");
        assert!(!t.neighbours(i).is_empty(), "isolated agent accepted");
        for &(j, w) in t.neighbours(i) {
            assert_ne!(i, j, "self-loop accepted");
            assert!(w.is_finite() && w > 0.0, "weight {w} accepted");
            let back = t.neighbours(j).iter().find(|(k, _)| *k == i);
            assert_eq!(back.map(|(_, v)| *v), Some(w), "asymmetric neighbours");
        }
    }
    let l = t.laplacian();
    assert_eq!(l, l.transpose(), "the Laplacian must be symmetric");
    for i in 0..n {
        let row: f64 = l.row(i).iter().sum();
        let scale: f64 = l.row(i).iter().map(|x| x.abs()).sum();
        assert!(row.abs() <= 1e-12 * scale.max(1.0), "row sum {row}");
    }
    let again = topology::parse(&t.to_toml(), "round trip").expect("to_toml parses back");
    assert_eq!(&again, t, "to_toml round trip");
}

fn check_topology(g: &GenTopology) {
    let text = g.to_toml();
    match topology::parse(&text, "generated.toml") {
        Ok(t) => {
            assert!(g.oracle_valid(), "accepted an invalid topology:\n{text}");
            check_accepted(&t, g);
        }
        Err(e) => {
            assert!(!g.oracle_valid(), "refused a valid topology ({e}):\n{text}");
            let message = e.to_string();
            assert!(
                message.starts_with("generated.toml: "),
                "the message must name the origin: {message}"
            );
        }
    }
}

/// The default configuration (`PROPTEST_CASES` cases), with failures saved next to this file
/// in `parser_properties.proptest-regressions` and replayed first on every run.
fn config() -> ProptestConfig {
    ProptestConfig {
        failure_persistence: Some(Box::new(FileFailurePersistence::WithSource(
            "proptest-regressions",
        ))),
        ..ProptestConfig::default()
    }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn topology_parser_never_panics_on_arbitrary_text(text in any::<String>()) {
        let _ = topology::parse(&text, "arbitrary");
    }

    #[test]
    fn topology_parser_never_panics_on_toml_like_text(
        text in "(name = \"[a-z]{0,3}\"\n)?(agents = \\[[-0-9, ]{0,16}\\]\n)?(edges = \\[[-0-9\\[\\], .a-z={}]{0,40}\\]\n)?([a-z]{1,6} = [0-9\"]{1,4}\n)?"
    ) {
        let _ = topology::parse(&text, "toml-like");
    }

    #[test]
    fn near_valid_topologies_are_accepted_exactly_when_valid(g in near_valid_topology()) {
        check_topology(&g);
    }

    #[test]
    fn arbitrary_topologies_are_accepted_exactly_when_valid(g in arbitrary_topology()) {
        check_topology(&g);
    }
}

// ---------------------------------------------------------------------------------------------
// Scenarios
// ---------------------------------------------------------------------------------------------

/// Ordinary finite numbers as written in a TOML file.
fn plain_number() -> impl Strategy<Value = String> {
    prop_oneof![
        2 => (-300i32..300).prop_map(|x| format!("{:?}", x as f64 / 10.0)),
        1 => (1u32..1000).prop_map(|x| format!("{:?}", x as f64 / 100.0)),
    ]
}

/// Numbers as written in a TOML file: mostly ordinary, some degenerate.
fn number_text() -> impl Strategy<Value = String> {
    prop_oneof![
        6 => plain_number(),
        1 => prop::sample::select(vec![
            "0.0", "-0.0", "nan", "inf", "-inf", "1e-300", "1e300", "1e-9", "0.999999", "2",
        ])
        .prop_map(str::to_string),
    ]
}

fn gain_text() -> impl Strategy<Value = String> {
    prop_oneof![
        number_text().prop_map(|k| format!("{{ family = \"linear\", k = {k} }}")),
        (number_text(), number_text())
            .prop_map(|(k, p)| format!("{{ family = \"power\", k = {k}, p = {p} }}")),
        (number_text(), number_text())
            .prop_map(|(a, b)| format!("{{ family = \"linear-exp\", k1 = {a}, k2 = {b} }}")),
        (number_text(), number_text())
            .prop_map(|(c, k)| format!("{{ family = \"exp\", c = {c}, k = {k} }}")),
        Just("{ family = \"cubic\", k = 1.0 }".to_string()),
        Just("{ k = 1.0 }".to_string()),
    ]
}

/// A generated public scenario file on the ring of six (its `topology` line is filled in by
/// the caller).
fn public_text() -> impl Strategy<Value = String> {
    (
        prop_oneof![
            4 => prop::sample::select(vec!["1", "2", "3", "64"]),
            1 => prop::sample::select(vec!["0", "65", "\"two\"", "-1"]),
        ],
        prop_oneof![3 => Just("1.0".to_string()), 1 => number_text()],
        prop_oneof![3 => Just("0.0".to_string()), 1 => number_text()],
        prop_oneof![2 => Just("{ family = \"linear\", k = 30.0 }".to_string()), 3 => gain_text()],
        prop_oneof![2 => Just("0.1".to_string()), 1 => number_text()],
        prop_oneof![
            6 => prop::sample::select(vec!["euler", "heun", "rk4"]),
            1 => Just("rk5"),
        ],
        prop::sample::select(vec!["uniform-s", "uniform-t"]),
        prop_oneof![2 => Just("1e-3".to_string()), 1 => number_text()],
        prop::option::of(number_text()),
        prop::option::of(prop::sample::select(vec!["0", "1000", "-5"])),
    )
        .prop_map(
            |(dim, big_t, t0, alpha, step, scheme, spacing, eps, mu_max, stage_ms)| {
                let mut text = format!(
                    "name = \"generated\"\ntopology = \"TOPOLOGY\"\ndimension = {dim}\nT = {big_t}\nt0 = {t0}\n\n[gains]\nalpha = {alpha}\n\n[schedule]\nscheme = \"{scheme}\"\nmax_step = {step}\nspacing = \"{spacing}\"\n\n[end]\neps = {eps}\n"
                );
                if let Some(m) = mu_max {
                    text.push_str(&format!("mu_max = {m}\n"));
                }
                if let Some(ms) = stage_ms {
                    text.push_str(&format!("\n[runtime]\nstage_timeout_ms = {ms}\n"));
                }
                text
            },
        )
}

/// The properties every accepted public scenario has.
fn check_public(spec: &PublicSpec) {
    assert!(
        spec.big_t.is_finite() && spec.big_t > 0.0,
        "T = {}",
        spec.big_t
    );
    assert!(spec.t0.is_finite());
    assert!(
        spec.end.eps > 0.0 && spec.end.eps < 1.0,
        "eps = {}",
        spec.end.eps
    );
    assert!((1..=dptco_engine::MAX_DIMENSION).contains(&spec.dimension));
    assert!(spec.gains.alpha.is_class_k_infinity());
    assert!(spec.schedule.max_step.is_finite() && spec.schedule.max_step > 0.0);
    assert!(spec.runtime.stage_timeout_ms > 0);
}

/// A matrix as written: rows of numbers, sometimes of the wrong shape.
fn matrix_text(m: usize) -> impl Strategy<Value = String> {
    let row = |len: usize| prop::collection::vec(number_text(), len);
    prop_oneof![
        // Symmetric with a dominant diagonal: positive definite unless a number degenerates.
        6 => (prop::collection::vec(1u32..50, m), prop::collection::vec(-9i32..10, m * m)).prop_map(
            move |(diag, off)| {
                let mut a = vec![vec![0.0; m]; m];
                for i in 0..m {
                    for j in 0..m {
                        a[i][j] = if i == j {
                            diag[i] as f64 / 10.0 + m as f64
                        } else {
                            off[i.min(j) * m + i.max(j)] as f64 / 10.0
                        };
                    }
                }
                rows_text(&a.iter().map(|r| r.iter().map(|x| format!("{x:?}")).collect()).collect::<Vec<Vec<String>>>())
            }
        ),
        1 => prop::collection::vec(row(m), m).prop_map(|r| rows_text(&r)),
        1 => prop::collection::vec(prop::collection::vec(number_text(), 0..4), 0..4)
            .prop_map(|r| rows_text(&r)),
    ]
}

fn rows_text(rows: &[Vec<String>]) -> String {
    let rows: Vec<String> = rows.iter().map(|r| format!("[{}]", r.join(", "))).collect();
    format!("[{}]", rows.join(", "))
}

fn vector_text(m: usize) -> impl Strategy<Value = String> {
    prop_oneof![
        6 => prop::collection::vec(plain_number(), m),
        2 => prop::collection::vec(number_text(), m),
        1 => prop::collection::vec(number_text(), 0..5),
    ]
    .prop_map(|v| format!("[{}]", v.join(", ")))
}

/// A generated private file for agent 1 of a two-dimensional scenario.
fn private_text() -> impl Strategy<Value = String> {
    let m = 2;
    (
        prop_oneof![
            8 => Just("1"),
            1 => prop::sample::select(vec!["2", "0", "-1", "\"one\""]),
        ],
        prop_oneof![
            (matrix_text(m), vector_text(m)).prop_map(|(a, b)| format!(
                "family = \"quadratic\"\na = {a}\nb = {b}"
            )),
            (matrix_text(m), vector_text(m), matrix_text(m), vector_text(m), number_text())
                .prop_map(|(p, zd2, q, zd1, d)| format!(
                    "family = \"exp-quadratic\"\np = {p}\nzd2 = {zd2}\nq = {q}\nzd1 = {zd1}\ndelta = {d}"
                )),
            (number_text(), number_text(), vector_text(m), vector_text(m), vector_text(m)).prop_map(
                |(i1, i2, s, o, y)| format!(
                    "family = \"formation\"\niota1 = {i1}\niota2 = {i2}\nsource = {s}\noffset = {o}\ninitial_output = {y}"
                )
            ),
            Just("family = \"cubic\"\na = [[1.0]]".to_string()),
        ],
        vector_text(m),
        vector_text(m),
    )
        .prop_map(|(id, objective, varpi0, p0)| {
            format!("id = {id}\n\n[objective]\n{objective}\n\n[generator]\nvarpi0 = {varpi0}\np0 = {p0}\n")
        })
}

fn is_spd(rows: &[Vec<f64>], m: usize) -> bool {
    rows.len() == m
        && rows
            .iter()
            .all(|r| r.len() == m && r.iter().all(|x| x.is_finite()))
        && {
            let a = DMatrix::from_fn(m, m, |i, j| rows[i][j]);
            (0..m).all(|i| {
                (0..m).all(|j| (a[(i, j)] - a[(j, i)]).abs() <= 1e-12 * a[(i, j)].abs().max(1.0))
            }) && a.cholesky().is_some()
        }
}

fn finite_of_len(v: &[f64], m: usize) -> bool {
    v.len() == m && v.iter().all(|x| x.is_finite())
}

/// The properties every accepted private file has (dimension `m`).
fn check_private(p: &PrivateSpec, m: usize) {
    assert_eq!(p.id, 1);
    assert!(finite_of_len(&p.generator.varpi0, m));
    assert!(finite_of_len(&p.generator.p0, m));
    match &p.objective {
        Objective::Quadratic { a, b } => {
            assert!(is_spd(a, m), "accepted a = {a:?}");
            assert!(finite_of_len(b, m));
        }
        Objective::ExpQuadratic {
            p,
            zd2,
            q,
            zd1,
            delta,
        } => {
            assert!(is_spd(p, m), "accepted p = {p:?}");
            assert!(is_spd(q, m), "accepted q = {q:?}");
            assert!(finite_of_len(zd2, m) && finite_of_len(zd1, m) && delta.is_finite());
        }
        Objective::Formation {
            iota1,
            iota2,
            source,
            offset,
            initial_output,
        } => {
            assert!(iota1.is_finite() && iota2.is_finite() && *iota1 >= 0.0 && *iota2 >= 0.0);
            assert!(iota1 + iota2 > 0.0);
            assert!(finite_of_len(source, m) && finite_of_len(offset, m));
            assert!(finite_of_len(initial_output, m));
        }
        Objective::LeastSquares(fit) | Objective::Logistic(fit) => {
            assert_eq!(fit.dim(), m);
            assert!(fit.lambda.is_finite() && fit.lambda >= 0.0);
            assert!(fit.features.iter().all(|x| x.is_finite()));
        }
    }
}

/// The checks of `accepted_public_scenarios_are_valid` on one generated public file (its
/// `topology` line reads `TOPOLOGY`): parsed on its own, then loaded whole with the ring of
/// six, it is either valid with a schedule that can be run, or refused naming its directory.
fn check_public_text(text: &str) -> Result<(), TestCaseError> {
    let file = Path::new("generated/scenario.toml");
    if let Ok(spec) = scenario::parse_public(file, text) {
        check_public(&spec);
    }
    // The whole load, with the ring of six, in a scratch directory.
    let dir = TempDir::new("prop-public");
    let topology = topology("ring6");
    let text = text.replace("TOPOLOGY", topology.to_str().unwrap());
    std::fs::write(dir.path().join("scenario.toml"), &text).unwrap();
    match Scenario::load(dir.path(), &Overrides::default()) {
        Ok(s) => {
            check_public(&s.spec);
            let ticks = dptco_engine::clock::Schedule::tick_count(
                &s.clock(),
                s.t_end(),
                s.spec.schedule.max_step,
                s.spec.schedule.spacing,
            );
            prop_assert!(
                ticks.is_finite() && ticks <= MAX_TICKS as f64,
                "{ticks} ticks"
            );
            prop_assert!(s.t_end() > s.spec.t0 && s.t_end() < s.spec.t0 + s.spec.big_t);
            if ticks <= 20_000.0 {
                let schedule = s.schedule();
                prop_assert_eq!(schedule.len() as f64, ticks);
                let last = schedule.ticks.last().unwrap();
                prop_assert_eq!(last.t_next, s.t_end());
                prop_assert!(schedule.ticks.iter().all(|k| k.t_next > k.t && k.h > 0.0));
            }
        }
        Err(e) => {
            let message = e.to_string();
            prop_assert!(
                message.contains(dir.path().to_str().unwrap()),
                "{}",
                message
            );
        }
    }
    Ok(())
}

/// The shipped quadratic ring scenario, loaded once per test.
fn quadratic_ring6() -> Scenario {
    Scenario::load(&scenario("quadratic-ring6"), &Overrides::default()).expect("shipped")
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn scenario_parsers_never_panic_on_arbitrary_text(text in any::<String>()) {
        let file = Path::new("arbitrary/scenario.toml");
        let _ = scenario::parse_public(file, &text);
        let _ = quadratic_ring6().parse_private(Path::new("arbitrary/agent-1.toml"), 1, &text);
    }

    #[test]
    fn accepted_public_scenarios_are_valid(text in public_text()) {
        check_public_text(&text)?;
    }

    #[test]
    fn accepted_private_files_are_valid(text in private_text()) {
        let scenario = quadratic_ring6();
        let file = Path::new("generated/private/agent-1.toml");
        match scenario.parse_private(file, 1, &text) {
            Ok(p) => check_private(&p, scenario.spec.dimension),
            Err(e) => {
                let message = e.to_string();
                prop_assert!(message.starts_with("generated/private/agent-1.toml: "), "{}", message);
            }
        }
    }
}

/// Found by `accepted_public_scenarios_are_valid`: a gain so large that the natural clock
/// overflows before `t_end` gave a schedule with infinite steps; it is now refused.
#[test]
fn a_natural_clock_that_overflows_is_refused() {
    let dir = scenario_copy("quadratic-ring6", "properties");
    let file = dir.join("scenario.toml");
    files::edit(
        &file,
        "alpha = { family = \"linear\", k = 30.0 }",
        "alpha = { family = \"power\", k = 1e300, p = 9.3 }",
    );
    let err = Scenario::load(&dir, &Overrides::default()).expect_err("refused");
    let message = err.to_string();
    assert!(
        message.contains("field `gains.alpha`") && message.contains("overflows"),
        "{message}"
    );
}

/// An `eps` below the rounding of `t0 + T` would end the run where `mu` is infinite.
#[test]
fn an_end_that_rounds_to_the_prescribed_time_is_refused() {
    let dir = scenario_copy("quadratic-ring6", "properties");
    files::edit(&dir.join("scenario.toml"), "eps = 1e-3", "eps = 1e-300");
    let err = Scenario::load(&dir, &Overrides::default()).expect_err("refused");
    let message = err.to_string();
    assert!(
        message.contains("field `end.eps`") && message.contains("rounds to t0 + T"),
        "{message}"
    );
}

/// Found by `accepted_public_scenarios_are_valid` (the shrunk case was saved in a stray
/// `tmp_stats.proptest-regressions` that no test read): `alpha = 1e-300 mu^17.9` is so small
/// at the start (`mu(t0) = 1/18`, `alpha` about `3e-323`) that the natural-clock steps `h` of
/// the first ticks underflow to zero, and the scenario is accepted with a schedule whose
/// ticks do not all advance `s` (`h > 0`): the generator would stand still. Such a gain is now
/// refused, naming `gains.alpha`, as a clock that overflows is.
#[test]
fn a_vanishing_gain_is_refused() {
    let text = "name = \"generated\"\ntopology = \"TOPOLOGY\"\ndimension = 1\nT = 18.0\nt0 = 0.0\n\n[gains]\nalpha = { family = \"power\", k = 1e-300, p = 17.9 }\n\n[schedule]\nscheme = \"euler\"\nmax_step = 0.1\nspacing = \"uniform-t\"\n\n[end]\neps = 1e-3\n";
    if let Err(e) = check_public_text(text) {
        panic!("{e}");
    }
    let dir = TempDir::new("vanishing-gain");
    let topology = topology("ring6");
    let text = text.replace("TOPOLOGY", topology.to_str().unwrap());
    std::fs::write(dir.path().join("scenario.toml"), &text).unwrap();
    let err = Scenario::load(dir.path(), &Overrides::default())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("gains.alpha") && err.contains("does not advance"),
        "{err}"
    );
}
