//! Tests of the scenario folder: the private files' names, the ids of topology and scenario,
//! and the field each public check names.

use super::load::agent_id_of_file_name;
use super::*;
use crate::topology;
use std::path::Path;

#[test]
fn private_file_names_give_agent_ids() {
    assert_eq!(agent_id_of_file_name("agent-1.toml"), Some(1));
    assert_eq!(
        agent_id_of_file_name("agent-4294967295.toml"),
        Some(u32::MAX)
    );
    for other in [
        "agent-01.toml",
        "agent-+1.toml",
        "agent-.toml",
        "agent-1.toml.bak",
        "agent-x.toml",
        "Agent-1.toml",
        "agent-4294967296.toml",
    ] {
        assert_eq!(agent_id_of_file_name(other), None, "{other}");
    }
}

/// A scenario for agents 1-3 under a topology with ids [1, 9, 2]: the missing file is
/// named, with both lists and their differences; the listing ignores other files.
#[test]
fn a_topology_with_other_ids_than_the_private_files_is_named() {
    let dir = std::env::temp_dir().join(format!("dptco-ids-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("private")).unwrap();
    for name in ["agent-3.toml", "agent-1.toml", "agent-2.toml", "notes.txt"] {
        std::fs::write(dir.join("private").join(name), "").unwrap();
    }
    let topology = topology::parse(
        "name = \"t\"\nagents = [1, 9, 2]\nedges = [[1, 9], [9, 2]]\n",
        "t.toml",
    )
    .unwrap();
    let text = "name = \"s\"\ntopology = \"t.toml\"\ndimension = 1\nT = 1.0\n[gains]\nalpha = { family = \"linear\", k = 10.0 }\n";
    let scenario = Scenario {
        dir: dir.clone(),
        file: dir.join(PUBLIC_FILE),
        spec: parse_public(&dir.join(PUBLIC_FILE), text).unwrap(),
        topology_file: dir.join("t.toml"),
        topology,
    };
    assert_eq!(scenario.private_ids().unwrap(), vec![1, 2, 3]);
    let err = scenario.load_private(9).unwrap_err();
    assert!(matches!(err, ScenarioError::AgentsDiffer(_)), "{err:?}");
    let text = err.to_string();
    let file = dir.join("private/agent-9.toml");
    for words in [
        format!("{}: cannot read", file.display()),
        "the topology's agent ids and the scenario's agents differ".to_owned(),
        format!("{} lists [1, 9, 2]", dir.join("t.toml").display()),
        format!(
            "{} has private files for [1, 2, 3]",
            dir.join("private").display()
        ),
        "only in the topology: [9]; only in the scenario: [3]".to_owned(),
    ] {
        assert!(text.contains(&words), "{words:?} not in {text}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A public file with the top-level lines `top`, the generator gain `alpha` and the further
/// tables `tables`.
fn public_text(top: &str, alpha: &str, tables: &str) -> String {
    format!("name = \"s\"\ntopology = \"t.toml\"\n{top}\n[gains]\nalpha = {alpha}\n{tables}")
}

/// Every check of the public file names its own field, in the order the checks run.
#[test]
fn each_public_check_names_its_field() {
    let file = Path::new("dir/scenario.toml");
    let good_top = "dimension = 1\nT = 1.0";
    let good_alpha = "{ family = \"linear\", k = 10.0 }";
    assert!(parse_public(file, &public_text(good_top, good_alpha, "")).is_ok());
    let cases = [
        ("dimension = 0\nT = 1.0", good_alpha, "", "dimension"),
        ("dimension = 1\nT = -1.0", good_alpha, "", "T"),
        ("dimension = 1\nT = 1.0\nt0 = nan", good_alpha, "", "t0"),
        (good_top, good_alpha, "[end]\neps = 1.5\n", "end.eps"),
        (good_top, good_alpha, "[end]\nmu_max = 0.5\n", "end.mu_max"),
        (
            good_top,
            good_alpha,
            "[schedule]\nmax_step = 0.0\n",
            "schedule.max_step",
        ),
        (
            good_top,
            good_alpha,
            "[schedule]\nrtol = 1e-3\n",
            "schedule.rtol",
        ),
        (
            good_top,
            "{ family = \"linear\", k = -1.0 }",
            "",
            "gains.alpha",
        ),
        (
            good_top,
            good_alpha,
            "[tracking]\nrtol = 2.0\n",
            "tracking.rtol",
        ),
        (
            good_top,
            good_alpha,
            "[privacy]\nmask_scale = 0.0\n",
            "privacy.mask_scale",
        ),
        (
            good_top,
            good_alpha,
            "[features]\nnames = [\"a\"]\nmean = []\nscale = []\n",
            "features.mean",
        ),
        (
            good_top,
            good_alpha,
            "[runtime]\nstage_timeout_ms = 0\n",
            "runtime.stage_timeout_ms",
        ),
        (
            good_top,
            good_alpha,
            "[runtime]\nzenoh_lease_ms = 50\n",
            "runtime.zenoh_lease_ms",
        ),
        // Two problems: the first check's field is named.
        (
            "dimension = 0\nT = 1.0",
            good_alpha,
            "[runtime]\nstage_timeout_ms = 0\n",
            "dimension",
        ),
    ];
    for (top, alpha, tables, expected) in cases {
        let text = public_text(top, alpha, tables);
        match parse_public(file, &text) {
            Err(ScenarioError::Invalid { file: f, field, .. }) => {
                assert_eq!(f, file, "{text}");
                assert_eq!(field, expected, "{text}");
            }
            other => panic!("{text}: expected an invalid `{expected}`, got {other:?}"),
        }
    }
}

/// A public file that does not parse keeps the parser's error, and the message is the file and
/// the parser's text without its trailing newline.
#[test]
fn a_parse_error_keeps_the_parsers_error() {
    let file = Path::new("dir/scenario.toml");
    let text = public_text(
        "dimension = \"two\"\nT = 1.0",
        "{ family = \"linear\", k = 1.0 }",
        "",
    );
    let err = parse_public(file, &text).unwrap_err();
    let ScenarioError::Parse { file: f, cause } = &err else {
        panic!("expected a parse error, got {err:?}");
    };
    assert_eq!(f, file);
    assert!(cause.message().contains("invalid type"), "{cause}");
    let message = err.to_string();
    assert_eq!(
        message,
        format!("dir/scenario.toml: {}", cause.to_string().trim_end())
    );
    assert!(message.contains("dimension"), "{message}");
    assert!(!message.ends_with('\n'), "{message:?}");
}
