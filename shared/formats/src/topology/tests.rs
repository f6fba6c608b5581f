//! Tests of topology files, validation, spectra, writing and generators.
use super::generate::{RANDOM_WEIGHT_MAX, RANDOM_WEIGHT_MIN};
use super::*;
use std::f64::consts::PI;
use std::path::Path;

const TOL: f64 = 1e-12;

fn shipped_dir() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../topologies")
}

fn assert_spectrum(topology: &Topology, mut expected: Vec<f64>) {
    expected.sort_by(f64::total_cmp);
    let spectrum = topology.spectrum();
    assert_eq!(spectrum.eigenvalues.len(), expected.len());
    for (got, want) in spectrum.eigenvalues.iter().zip(&expected) {
        assert!(
            (got - want).abs() < TOL,
            "{}: {got} vs {want}",
            topology.name()
        );
    }
    assert!((spectrum.lambda_2 - expected[1]).abs() < TOL);
    assert!((spectrum.lambda_n - expected[expected.len() - 1]).abs() < TOL);
}

/// Parses `text`, expects an error, and checks that its message names
/// the origin and `field`.
fn parse_err(text: &str, field: &str) -> TopologyError {
    let err = parse(text, "tiny.toml").expect_err("input must be rejected");
    let message = err.to_string();
    assert!(message.contains("tiny.toml"), "no origin in: {message}");
    assert!(message.contains(field), "no `{field}` in: {message}");
    err
}

fn file(agents: &str, edges: &str) -> String {
    format!("name = \"t\"\nagents = {agents}\nedges = {edges}\n")
}

#[test]
fn ring_spectrum_matches_closed_form() {
    for n in [3, 4, 5, 6, 7, 10, 13, 24, 50] {
        let expected = (0..n)
            .map(|k| 2.0 - 2.0 * (2.0 * PI * k as f64 / n as f64).cos())
            .collect();
        assert_spectrum(&ring(n).unwrap(), expected);
    }
}

#[test]
fn path_spectrum_matches_closed_form() {
    for n in [2, 3, 6, 11, 30] {
        let expected = (0..n)
            .map(|k| 2.0 - 2.0 * (PI * k as f64 / n as f64).cos())
            .collect();
        assert_spectrum(&path(n).unwrap(), expected);
    }
}

#[test]
fn star_spectrum_is_zero_ones_and_n() {
    for n in [2, 3, 6, 17] {
        let mut expected = vec![0.0, n as f64];
        expected.extend(std::iter::repeat_n(1.0, n - 2));
        assert_spectrum(&star(n).unwrap(), expected);
    }
}

#[test]
fn complete_spectrum_is_zero_and_n() {
    for n in [2, 3, 6, 20] {
        let mut expected = vec![0.0];
        expected.extend(std::iter::repeat_n(n as f64, n - 1));
        assert_spectrum(&complete(n).unwrap(), expected);
    }
}

#[test]
fn weighted_laplacian_is_degree_minus_adjacency() {
    let t = parse(
        &file(
            "[7, 3, 5]",
            "[[7, 3], { between = [5, 3], weight = 0.25 }, { between = [5, 7], weight = 2 }]",
        ),
        "w.toml",
    )
    .unwrap();
    let l = t.laplacian();
    let expected = DMatrix::from_row_slice(
        3,
        3,
        &[3.0, -1.0, -2.0, -1.0, 1.25, -0.25, -2.0, -0.25, 2.25],
    );
    assert_eq!(l, expected);
    assert!((t.weighted_degree(2) - 2.25).abs() < TOL);
    // Two-agent weighted graph: eigenvalues 0 and 2w.
    let two = parse(
        &file("[1, 2]", "[{ between = [1, 2], weight = 0.75 }]"),
        "x",
    )
    .unwrap();
    assert_spectrum(&two, vec![0.0, 1.5]);
}

#[test]
fn accessors_use_file_order() {
    let t = parse(
        &file(
            "[10, 20, 30, 40]",
            "[[40, 10], [10, 20], [30, 20], [30, 10]]",
        ),
        "a",
    )
    .unwrap();
    assert_eq!(t.n(), 4);
    assert_eq!(t.agents(), &[10, 20, 30, 40]);
    assert_eq!(t.index_of(30), Some(2));
    assert_eq!(t.index_of(99), None);
    assert_eq!(t.id_of(3), Some(40));
    assert_eq!(t.id_of(4), None);
    assert_eq!(t.neighbours(0), &[(1, 1.0), (2, 1.0), (3, 1.0)]);
    assert_eq!(t.neighbours(2), &[(0, 1.0), (1, 1.0)]);
    assert!(t.neighbours(9).is_empty());
    assert_eq!(t.degree(0), 3);
    assert_eq!(t.degree(3), 1);
    assert_eq!(t.degree(9), 0);
    assert_eq!(t.edges().len(), 4);
    assert_eq!(
        t.edges()[0],
        Edge {
            a: 40,
            b: 10,
            weight: 1.0
        }
    );
    assert!(t.is_connected());
    assert_eq!(t.name(), "t");
    assert_eq!(t.description(), "");
}

#[test]
fn edge_sections_and_mixed_forms_parse() {
    let sections = "name = \"s\"\nagents = [1, 2, 3]\n\n[[edges]]\nbetween = [1, 2]\n\
                    weight = 0.5\n\n[[edges]]\nbetween = [2, 3]\n";
    let t = parse(sections, "s.toml").unwrap();
    assert_eq!(t.neighbours(1), &[(0, 0.5), (2, 1.0)]);
    let mixed = file("[1, 2, 3]", "[[1, 2], { between = [2, 3], weight = 3.5 }]");
    assert_eq!(parse(&mixed, "m").unwrap().neighbours(2), &[(1, 3.5)]);
}

#[test]
fn malformed_toml_is_rejected_with_file_name() {
    let err = parse_err("name = \"t\"\nagents = [1, 2\n", "line 2");
    // The parser's error is kept; the message quotes it without its trailing newline.
    let TopologyError::Toml { origin, cause } = &err else {
        panic!("expected a TOML error, got {err:?}");
    };
    let expected = format!(
        "{origin}: invalid topology TOML: {}",
        cause.to_string().trim_end()
    );
    assert_eq!(err.to_string(), expected);
    let err = parse_err("name = \"t\"\nedges = [[1, 2]]\n", "agents");
    assert!(matches!(err, TopologyError::Toml { .. }), "missing field");
    let err = parse_err("name = 5\nagents = [1, 2]\nedges = [[1, 2]]\n", "name");
    assert!(matches!(err, TopologyError::Toml { .. }), "mistyped field");
    let err = parse_err("name = \"t\"\nagents = 3\nedges = [[1, 2]]\n", "agents");
    assert!(matches!(err, TopologyError::Toml { .. }), "mistyped list");
    let text = "name = \"t\"\ncolour = \"red\"\nagents = [1, 2]\nedges = [[1, 2]]\n";
    let err = parse_err(text, "colour");
    assert!(matches!(err, TopologyError::Toml { .. }), "unknown field");
}

#[test]
fn unknown_edge_key_is_rejected() {
    let text = file("[1, 2]", "[{ between = [1, 2], colour = 1 }]");
    let err = parse_err(&text, "edges[0].colour");
    assert!(matches!(err, TopologyError::UnknownField { .. }));
}

#[test]
fn agent_list_errors() {
    let err = parse_err(&file("[]", "[]"), "agents");
    assert!(matches!(err, TopologyError::EmptyAgents { .. }));
    let err = parse_err(&file("[1, \"two\"]", "[[1, 2]]"), "agents[1]");
    assert!(matches!(err, TopologyError::MalformedAgent { .. }));
    let err = parse_err(&file("[1, 0]", "[[1, 0]]"), "agents[1]");
    assert!(matches!(err, TopologyError::InvalidId { id: 0, .. }));
    let err = parse_err(&file("[-3, 1]", "[[1, -3]]"), "agents[0]");
    assert!(matches!(err, TopologyError::InvalidId { id: -3, .. }));
    let err = parse_err(&file("[1, 4294967296]", "[]"), "agents[1]");
    assert!(matches!(err, TopologyError::InvalidId { .. }));
    let err = parse_err(&file("[1, 2, 1]", "[[1, 2]]"), "agents[2]");
    match err {
        TopologyError::DuplicateAgent {
            id, first_field, ..
        } => {
            assert_eq!((id, first_field.as_str()), (1, "agents[0]"));
        }
        other => panic!("unexpected {other:?}"),
    }
}

#[test]
fn too_many_agents_is_rejected() {
    let ids: Vec<String> = (1..=MAX_AGENTS + 1).map(|i| i.to_string()).collect();
    let text = file(&format!("[{}]", ids.join(", ")), "[[1, 2]]");
    let err = parse_err(&text, "agents");
    assert!(
        matches!(err, TopologyError::TooManyAgents { count, max, .. }
        if count == MAX_AGENTS + 1 && max == MAX_AGENTS)
    );
    assert!(ring(MAX_AGENTS + 1).is_err());
}

#[test]
fn malformed_edges_are_rejected() {
    let cases = [
        ("[[1, 2], [1, 2, 3]]", "edges[1]"),
        ("[[1, 2], [1]]", "edges[1]"),
        ("[[1, 2.0]]", "edges[0]"),
        ("[\"1-2\"]", "edges[0]"),
        ("[{ weight = 2.0 }]", "edges[0]"),
        ("[{ between = 1 }]", "edges[0].between"),
        ("[{ between = [1, \"2\"] }]", "edges[0].between"),
        (
            "[{ between = [1, 2], weight = \"heavy\" }]",
            "edges[0].weight",
        ),
    ];
    for (edges, field) in cases {
        let err = parse_err(&file("[1, 2]", edges), field);
        assert!(
            matches!(err, TopologyError::MalformedEdge { .. }),
            "{edges}: {err:?}"
        );
    }
}

#[test]
fn unknown_endpoint_is_rejected() {
    let err = parse_err(&file("[1, 2]", "[[1, 2], [2, 3]]"), "edges[1]");
    assert!(matches!(err, TopologyError::UnknownAgent { id: 3, .. }));
    let err = parse_err(&file("[1, 2]", "[[0, 1]]"), "edges[0]");
    assert!(matches!(err, TopologyError::UnknownAgent { id: 0, .. }));
}

#[test]
fn self_loop_is_rejected() {
    let err = parse_err(&file("[1, 2]", "[[1, 2], [2, 2]]"), "edges[1]");
    assert!(matches!(err, TopologyError::SelfLoop { id: 2, .. }));
}

#[test]
fn invalid_weights_are_rejected() {
    for weight in ["0.0", "-1.5", "0", "inf", "-inf", "nan"] {
        let edges = format!("[{{ between = [1, 2], weight = {weight} }}]");
        let err = parse_err(&file("[1, 2]", &edges), "edges[0].weight");
        assert!(
            matches!(err, TopologyError::InvalidWeight { .. }),
            "{weight}"
        );
    }
}

#[test]
fn duplicate_edges_are_rejected_in_either_orientation() {
    for edges in ["[[1, 2], [2, 3], [1, 2]]", "[[1, 2], [2, 3], [2, 1]]"] {
        let err = parse_err(&file("[1, 2, 3]", edges), "edges[2]");
        match err {
            TopologyError::DuplicateEdge { first_field, .. } => {
                assert_eq!(first_field, "edges[0]");
            }
            other => panic!("unexpected {other:?}"),
        }
    }
}

#[test]
fn asymmetric_weights_are_rejected() {
    let edges = "[{ between = [1, 2], weight = 0.5 }, [2, 3], { between = [2, 1], weight = 2.0 }]";
    let err = parse_err(&file("[1, 2, 3]", edges), "edges[2]");
    assert!(err.to_string().contains("asymmetric"));
    assert!(
        matches!(err, TopologyError::AsymmetricWeight { first_weight, weight, .. }
        if first_weight == 0.5 && weight == 2.0)
    );
}

#[test]
fn isolated_agent_is_rejected() {
    let err = parse_err(&file("[1, 2, 3]", "[[1, 2]]"), "agents[2]");
    assert!(matches!(err, TopologyError::IsolatedAgent { id: 3, .. }));
    let err = parse_err(&file("[1]", "[]"), "agents[0]");
    assert!(matches!(err, TopologyError::IsolatedAgent { id: 1, .. }));
}

#[test]
fn disconnected_graph_names_components() {
    let text = file("[1, 2, 3, 4, 5]", "[[1, 2], [4, 5], [2, 3]]");
    let err = parse_err(&text, "edges");
    let message = err.to_string();
    assert!(message.contains("{1, 2, 3}"), "{message}");
    assert!(message.contains("{4, 5}"), "{message}");
    assert!(
        message.contains("agent 4 is unreachable from agent 1"),
        "{message}"
    );
    match err {
        TopologyError::Disconnected { components, .. } => {
            assert_eq!(components, vec![vec![1, 2, 3], vec![4, 5]]);
        }
        other => panic!("unexpected {other:?}"),
    }
}

#[test]
fn unreadable_file_is_an_io_error() {
    let missing = shipped_dir().join("no-such-topology.toml");
    let err = load(&missing).unwrap_err();
    assert!(matches!(err, TopologyError::Io { .. }));
    assert!(err.to_string().contains("no-such-topology.toml"));
}

#[test]
fn generator_arguments_are_checked() {
    for err in [
        ring(2).unwrap_err(),
        path(1).unwrap_err(),
        star(0).unwrap_err(),
        complete(MAX_AGENTS + 1).unwrap_err(),
        random_connected(1, 0.5, 1, true).unwrap_err(),
    ] {
        assert!(matches!(err, TopologyError::InvalidParameter { ref field, .. } if field == "n"));
    }
    for p in [-0.1, 1.5, f64::NAN] {
        let err = random_connected(5, p, 1, false).unwrap_err();
        assert!(err.to_string().contains("extra_edge_probability"));
    }
}

#[test]
fn constructor_validates_like_the_parser() {
    let edge = |a, b| Edge { a, b, weight: 1.0 };
    assert!(Topology::new("ok", "", &[1, 2], &[edge(1, 2)]).is_ok());
    let err = Topology::new("bad", "", &[1, 2], &[edge(1, 2), edge(2, 1)]).unwrap_err();
    assert!(matches!(err, TopologyError::DuplicateEdge { .. }));
    assert!(err.to_string().starts_with("bad: edges[1]"));
    let err = Topology::new("zero", "", &[0, 1], &[edge(0, 1)]).unwrap_err();
    assert!(matches!(err, TopologyError::InvalidId { .. }));
}

#[test]
fn to_toml_round_trips() {
    let mut topologies = vec![
        ring(6).unwrap(),
        path(5).unwrap(),
        star(4).unwrap(),
        complete(5).unwrap(),
        ring(40).unwrap(),
        random_connected(12, 0.3, 7, true).unwrap(),
        random_connected(30, 0.1, 8, false).unwrap(),
    ];
    let odd = Edge {
        a: 9,
        b: 4,
        weight: 1e-7,
    };
    let big = Edge {
        a: 4,
        b: 2,
        weight: 1.0 / 3.0,
    };
    let description = "quote \" backslash \\ tab \t newline \n bell \u{7} é";
    topologies.push(Topology::new("odd \"name\"", description, &[9, 4, 2], &[odd, big]).unwrap());
    for t in topologies {
        let text = t.to_toml();
        let back = parse(&text, "round-trip").unwrap_or_else(|e| panic!("{e}\n{text}"));
        assert_eq!(back, t, "{text}");
    }
}

#[test]
fn random_connected_is_connected_and_reproducible() {
    for seed in 0..300u64 {
        let n = 2 + (seed as usize * 7) % 40;
        let p = (seed % 5) as f64 * 0.1;
        let weighted = seed % 2 == 0;
        let t = random_connected(n, p, seed, weighted).unwrap();
        assert_eq!(t.n(), n);
        assert!(t.is_connected());
        assert!(t.edges().len() >= n - 1);
        assert!(t.spectrum().lambda_2 > 1e-9);
        for e in t.edges() {
            assert!(e.a < e.b);
            let range = RANDOM_WEIGHT_MIN..=RANDOM_WEIGHT_MAX;
            assert!(if weighted {
                range.contains(&e.weight)
            } else {
                e.weight == 1.0
            });
        }
        assert_eq!(random_connected(n, p, seed, weighted).unwrap(), t);
    }
    let tree = random_connected(20, 0.0, 3, false).unwrap();
    assert_eq!(tree.edges().len(), 19);
    assert_eq!(
        random_connected(9, 1.0, 3, false).unwrap().edges().len(),
        36
    );
    let a = random_connected(20, 0.2, 1, true).unwrap();
    let b = random_connected(20, 0.2, 2, true).unwrap();
    assert_ne!(a, b);
}

#[test]
fn shipped_topologies_load_and_are_connected() {
    let dir = shipped_dir();
    let readme = std::fs::read_to_string(dir.join("README.md")).unwrap();
    let mut names = Vec::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let t = load(&path).unwrap_or_else(|e| panic!("{e}"));
            assert!(t.is_connected());
            assert!(t.spectrum().lambda_2 > 1e-9);
            let stem = path.file_stem().unwrap().to_string_lossy().into_owned();
            assert_eq!(t.name(), stem);
            assert!(
                readme.contains(&format!("{stem}.toml")),
                "{stem} not in README"
            );
            names.push(stem);
        }
    }
    names.sort();
    let expected = ["complete6", "path6", "random10", "ring24", "ring6", "star6"];
    for name in expected {
        assert!(names.iter().any(|n| n == name), "{name}.toml missing");
    }
}

#[test]
fn shipped_topologies_match_their_generators() {
    let dir = shipped_dir();
    let ring6 = load(&dir.join("ring6.toml")).unwrap();
    assert_eq!(ring6.agents(), &[1, 2, 3, 4, 5, 6]);
    assert_eq!(ring6.laplacian(), ring(6).unwrap().laplacian());
    assert!((ring6.spectrum().lambda_2 - 1.0).abs() < TOL);
    assert!((ring6.spectrum().lambda_n - 4.0).abs() < TOL);
    let same = |file: &str, generated: Topology| {
        let shipped = load(&dir.join(file)).unwrap();
        assert_eq!(shipped.agents(), generated.agents(), "{file}");
        assert_eq!(shipped.laplacian(), generated.laplacian(), "{file}");
    };
    same("path6.toml", path(6).unwrap());
    same("star6.toml", star(6).unwrap());
    same("complete6.toml", complete(6).unwrap());
    same("ring24.toml", ring(24).unwrap());
    let random10 = load(&dir.join("random10.toml")).unwrap();
    assert!(random10.description().contains("seed 2024"));
    same(
        "random10.toml",
        random_connected(10, 0.25, 2024, true).unwrap(),
    );
}
