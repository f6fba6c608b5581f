//! Bad topology, scenario and private files through the real `coordinator launch` binary:
//! each is refused with a message that names the file, the field and the problem, with exit
//! code 2, before any process of the run starts and before anything is created (no output
//! directory, no shared memory of the run, no iceoryx2 files, no forwarded child log).
//!
//! The library-level messages are unit-tested in `shared` (`topology` tests,
//! `shared/formats/tests/scenario_validation.rs`); these tests check what a user of the binary sees.

use dptco_tests::*;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

/// Launch `scenario` with `extra` flags; it must be refused as bad input, with a message that
/// contains every one of `words` (the file, the field, the problem).
fn refused(case: &str, scenario: &Path, extra: &[&str], words: &[&str]) -> String {
    let out = scratch("bad-input").join("out");
    let run = run_id("bad");
    let mut flags = extra.to_vec();
    flags.push("--quiet");
    let o = launch(scenario, &out, &run, &flags);
    assert_refused(&o, case, &out, &run, words)
}

/// A scratch topology file with `text`.
fn topology_file(text: &str) -> PathBuf {
    let file = scratch("bad-topology").join("topology.toml");
    std::fs::write(&file, text).unwrap();
    file
}

/// The ring of six, with extra edges appended, as topology text.
fn ring6_with(edges: &str) -> String {
    format!("name = \"x\"\nagents = [1, 2, 3, 4, 5, 6]\nedges = [[1, 2], [2, 3], [3, 4], [4, 5], [5, 6], [6, 1]{edges}]\n")
}

/// The path of six (1-2-3-4-5-6) with a last edge `last` from agent 6, as topology text.
fn path6_and(last: &str) -> String {
    format!("name = \"x\"\nagents = [1, 2, 3, 4, 5, 6]\nedges = [[1, 2], [2, 3], [3, 4], [4, 5], {last}]\n")
}

/// A ring of `n` agents, as topology text.
fn ring_text(n: usize) -> String {
    let agents: Vec<String> = (1..=n).map(|i| i.to_string()).collect();
    let edges: Vec<String> = (1..=n).map(|i| format!("[{i}, {}]", i % n + 1)).collect();
    format!(
        "name = \"ring{n}\"\nagents = [{}]\nedges = [{}]\n",
        agents.join(", "),
        edges.join(", ")
    )
}

/// Each topology case through `--topology` on the quadratic ring scenario.
fn topology_refused(case: &str, text: &str, words: &[&str]) {
    let file = topology_file(text);
    let name = file.to_str().unwrap().to_string();
    let mut all = vec![name.as_str()];
    all.extend_from_slice(words);
    refused(
        case,
        &scenario("quadratic-ring6"),
        &["--topology", &name],
        &all,
    );
}

#[test]
fn malformed_topology_toml_and_missing_or_mistyped_fields_are_refused() {
    let cases: &[(&str, &str, &[&str])] = &[
        (
            "malformed TOML",
            "name = \"x\"\nagents = [1, 2\n",
            &["invalid topology TOML", "agents", "expected"],
        ),
        (
            "missing edges",
            "name = \"x\"\nagents = [1, 2]\n",
            &["missing field `edges`"],
        ),
        (
            "missing agents",
            "name = \"x\"\nedges = [[1, 2]]\n",
            &["missing field `agents`"],
        ),
        (
            "missing name",
            "agents = [1, 2]\nedges = [[1, 2]]\n",
            &["missing field `name`"],
        ),
        (
            "mistyped agents",
            "name = \"x\"\nagents = \"1,2\"\nedges = [[1, 2]]\n",
            &["agents", "invalid type"],
        ),
        (
            "mistyped name",
            "name = 5\nagents = [1, 2]\nedges = [[1, 2]]\n",
            &["name", "invalid type"],
        ),
        (
            "mistyped agent id",
            "name = \"x\"\nagents = [1, \"two\"]\nedges = [[1, 2]]\n",
            &["agents[1]", "expected an integer agent id"],
        ),
        (
            "mistyped endpoint",
            "name = \"x\"\nagents = [1, 2]\nedges = [[1, \"2\"]]\n",
            &["edges[0]", "integer agent ids"],
        ),
        (
            "edge of three agents",
            "name = \"x\"\nagents = [1, 2, 3]\nedges = [[1, 2, 3]]\n",
            &["edges[0]", "exactly two agents"],
        ),
        (
            "mistyped weight",
            "name = \"x\"\nagents = [1, 2]\nedges = [{ between = [1, 2], weight = \"heavy\" }]\n",
            &["edges[0].weight", "expected a number"],
        ),
        (
            "unknown top-level field",
            "name = \"x\"\ncolour = \"red\"\nagents = [1, 2]\nedges = [[1, 2]]\n",
            &["unknown field `colour`"],
        ),
        (
            "unknown edge field",
            "name = \"x\"\nagents = [1, 2]\nedges = [{ between = [1, 2], colour = \"red\" }]\n",
            &["edges[0].colour", "unknown field"],
        ),
    ];
    for (case, text, words) in cases {
        topology_refused(case, text, words);
    }
}

#[test]
fn invalid_graphs_are_refused() {
    let cases: Vec<(&str, String, &[&str])> = vec![
        (
            "self-loop",
            ring6_with(", [3, 3]"),
            &["edges[6]", "self-loop on agent 3"],
        ),
        (
            "duplicate edge",
            ring6_with(", [2, 1]"),
            &["edges[6]", "duplicate edge [2, 1]", "edges[0]"],
        ),
        (
            "asymmetric edge",
            ring6_with(", { between = [2, 1], weight = 2.0 }"),
            &["edges[6]", "asymmetric", "edges[0] gives it weight 1"],
        ),
        (
            "zero weight",
            path6_and("{ between = [5, 6], weight = 0.0 }"),
            &["edges[4].weight", "weight 0 must be finite and greater than 0"],
        ),
        (
            "negative weight",
            path6_and("{ between = [5, 6], weight = -1.5 }"),
            &["edges[4].weight", "weight -1.5 must be finite"],
        ),
        (
            "NaN weight",
            path6_and("{ between = [5, 6], weight = nan }"),
            &["edges[4].weight", "weight NaN must be finite"],
        ),
        (
            "infinite weight",
            path6_and("{ between = [5, 6], weight = inf }"),
            &["edges[4].weight", "weight inf must be finite"],
        ),
        (
            "unknown id",
            path6_and("[5, 7]"),
            &["edges[4]", "agent 7 is not listed in `agents`"],
        ),
        (
            "id zero",
            "name = \"x\"\nagents = [0, 1]\nedges = [[0, 1]]\n".into(),
            &["agents[0]", "agent id 0"],
        ),
        (
            "duplicate agent id",
            "name = \"x\"\nagents = [1, 2, 2]\nedges = [[1, 2]]\n".into(),
            &["agents[2]", "duplicate agent id 2"],
        ),
        (
            "no agents",
            "name = \"x\"\nagents = []\nedges = []\n".into(),
            &["agents", "empty"],
        ),
        (
            "isolated agent",
            "name = \"x\"\nagents = [1, 2, 3, 4, 5, 6]\nedges = [[1, 2], [2, 3], [3, 4], [4, 5], [5, 1]]\n".into(),
            &["agents[5]", "agent 6 has no edge (isolated agent)"],
        ),
        (
            "disconnected graph",
            "name = \"x\"\nagents = [1, 2, 3, 4, 5, 6]\nedges = [[1, 2], [2, 3], [3, 1], [4, 5], [5, 6], [6, 4]]\n".into(),
            &["edges", "the graph is disconnected", "2 components"],
        ),
    ];
    for (case, text, words) in &cases {
        topology_refused(case, text, words);
    }
}

#[test]
fn more_agents_than_the_topology_format_supports_are_refused() {
    let n = dptco_formats::topology::MAX_AGENTS + 1;
    let count = format!("{n} agents declared, at most {} are supported", n - 1);
    topology_refused(
        "more than MAX_AGENTS agents",
        &ring_text(n),
        &["agents", &count],
    );
}

/// `coordinator launch` with `RLIMIT_NOFILE` set to `soft`/`hard` before it starts.
fn launch_with_open_file_limit(out: &Path, run: &str, soft: u64, hard: u64) -> Output {
    let mut command = Command::new(bin("coordinator"));
    command
        .args(["launch", "--scenario"])
        .arg(scenario("quadratic-ring6"))
        .arg("--out")
        .arg(out)
        .args(["--run", run, "--quiet"])
        .stdin(Stdio::null());
    // SAFETY: the closure only calls setrlimit, which is async-signal-safe.
    unsafe {
        command.pre_exec(move || {
            let limit = libc::rlimit {
                rlim_cur: soft,
                rlim_max: hard,
            };
            if libc::setrlimit(libc::RLIMIT_NOFILE, &limit) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    command.output().expect("start coordinator launch")
}

/// The runtime's other limit: the coordinator needs about 8 open files per agent. A hard
/// limit below what the topology needs is refused before anything starts; a soft limit below
/// it is raised by the launcher, and the run succeeds.
#[test]
fn more_agents_than_the_open_file_limit_allows_are_refused_before_starting() {
    let out = scratch("nofile").join("out");
    let run = run_id("nofile");
    let o = launch_with_open_file_limit(&out, &run, 100, 100);
    assert_refused(
        &o,
        "hard open-file limit 100",
        &out,
        &run,
        &[
            "ring6.toml",
            "field `agents`",
            "6 agents need about 112 open files",
            "RLIMIT_NOFILE",
        ],
    );
    // The coordinator of six agents holds some 66 files: a soft limit of 24 must be raised.
    let o = launch_with_open_file_limit(&out, &run, 24, 4096);
    assert!(
        o.status.success(),
        "a low soft limit must be raised: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(summary(&out)["max_varpi_error"].as_f64().unwrap() <= 1e-10);
    assert!(dptco_iox::leftover_files(&run).is_empty());
}

#[test]
fn missing_files_and_unknown_objective_families_are_refused() {
    let dir = scenario_copy("quadratic-ring6", "bad-missing");
    let file = dir.join("private/agent-4.toml");
    std::fs::remove_file(&file).unwrap();
    refused(
        "missing private file",
        &dir,
        &[],
        &[file.to_str().unwrap(), "cannot read", "No such file"],
    );

    let dir = scratch("bad-no-scenario").join("nothing-here");
    refused(
        "missing scenario directory",
        &dir,
        &[],
        &[dir.join("scenario.toml").to_str().unwrap(), "cannot read"],
    );

    let missing = scratch("bad-no-topology").join("none.toml");
    refused(
        "missing topology file",
        &scenario("quadratic-ring6"),
        &["--topology", missing.to_str().unwrap()],
        &[missing.to_str().unwrap(), "cannot read topology file"],
    );

    let dir = scenario_copy("quadratic-ring6", "bad-family");
    let file = dir.join("private/agent-2.toml");
    edit(&file, "family = \"quadratic\"", "family = \"cubic\"");
    refused(
        "unknown objective family",
        &dir,
        &[],
        &[
            file.to_str().unwrap(),
            "family",
            "unknown variant `cubic`",
            "quadratic",
        ],
    );

    let dir = scenario_copy("quadratic-ring6", "bad-generator");
    let file = dir.join("private/agent-6.toml");
    let text = std::fs::read_to_string(&file).unwrap();
    let cut = text.find("[generator]").unwrap();
    std::fs::write(&file, &text[..cut]).unwrap();
    refused(
        "missing private section",
        &dir,
        &[],
        &[file.to_str().unwrap(), "missing field `generator`"],
    );
}

#[test]
fn matrices_that_are_not_positive_definite_or_symmetric_are_refused() {
    let dir = scenario_copy("quadratic-ring6", "bad-pd");
    let file = dir.join("private/agent-1.toml");
    edit(
        &file,
        "a = [[2.0, 0.3], [0.3, 1.0]]",
        "a = [[1.0, 2.0], [2.0, 1.0]]",
    );
    refused(
        "not positive definite",
        &dir,
        &[],
        &[
            file.to_str().unwrap(),
            "field `objective.a`",
            "not positive definite",
        ],
    );

    let dir = scenario_copy("paper-example2", "bad-sym");
    let file = dir.join("private/agent-1.toml");
    edit(
        &file,
        "p = [[0.8, -0.1], [-0.1, 1.2]]",
        "p = [[0.8, -0.1], [0.1, 1.2]]",
    );
    refused(
        "not symmetric",
        &dir,
        &[],
        &[file.to_str().unwrap(), "field `objective.p`", "symmetric"],
    );
}

#[test]
fn dimension_mismatches_between_agents_or_with_the_topology_are_refused() {
    let cases: &[(&str, &str, &str, &str, &[&str])] = &[
        (
            "agent 5's varpi0 has three entries",
            "private/agent-5.toml",
            "varpi0 = [0.5, 0.5]",
            "varpi0 = [0.5, 0.5, 0.5]",
            &[
                "field `generator.varpi0`",
                "has length 3, expected the dimension 2",
            ],
        ),
        (
            "agent 5's b has one entry",
            "private/agent-5.toml",
            "b = [-2.0, -2.0]",
            "b = [-2.0]",
            &["field `objective.b`", "has length 1"],
        ),
        (
            "agent 2's p0 has three entries",
            "private/agent-2.toml",
            "p0 = [0.0, 0.0]",
            "p0 = [0.0, 0.0, 0.0]",
            &["field `generator.p0`", "has length 3"],
        ),
        (
            "agent 1's matrix is 3x3",
            "private/agent-1.toml",
            "a = [[2.0, 0.3], [0.3, 1.0]]",
            "a = [[2.0, 0.3, 0.0], [0.3, 1.0, 0.0], [0.0, 0.0, 1.0]]",
            &["field `objective.a`", "2x2"],
        ),
        (
            "private file of another agent",
            "private/agent-1.toml",
            "id = 1",
            "id = 2",
            &["field `id`", "is 2 but the file belongs to agent 1"],
        ),
    ];
    for (case, rel, from, to, words) in cases {
        let dir = scenario_copy("quadratic-ring6", "bad-dim");
        let file = dir.join(rel);
        edit(&file, from, to);
        let mut all = vec![file.to_str().unwrap()];
        all.extend_from_slice(words);
        refused(case, &dir, &[], &all);
    }
    the_public_dimension_must_be_the_agents();
    the_agent_count_must_be_the_topologys();
}

/// The public dimension disagrees with every agent.
fn the_public_dimension_must_be_the_agents() {
    let dir = scenario_copy("quadratic-ring6", "bad-dim-public");
    edit(&dir.join("scenario.toml"), "dimension = 2", "dimension = 3");
    let file = dir.join("private/agent-1.toml");
    refused(
        "public dimension 3",
        &dir,
        &[],
        &[file.to_str().unwrap(), "field `objective.a`", "3x3"],
    );
}

/// The scenario is written for another number of agents than the topology has, or the
/// topology has an agent without a private file.
fn the_agent_count_must_be_the_topologys() {
    let dir = scenario_copy("quadratic-ring6", "bad-count");
    edit(&dir.join("scenario.toml"), "agents = 6", "agents = 7");
    refused(
        "agents = 7 on a ring of six",
        &dir,
        &[],
        &[
            "ring6.toml",
            "field `agents`",
            "the topology has 6 agents but scenario",
            "is written for 7",
        ],
    );
    let seven = topology_file(&ring_text(7));
    refused(
        "a ring of seven for six agents",
        &scenario("quadratic-ring6"),
        &["--topology", seven.to_str().unwrap()],
        &[seven.to_str().unwrap(), "field `agents`", "has 7 agents"],
    );
    // Without the `agents` field the seventh agent's private file is missing.
    let dir = scenario_copy("quadratic-ring6", "bad-count-free");
    edit(&dir.join("scenario.toml"), "agents = 6\n", "");
    refused(
        "a ring of seven, no agents field",
        &dir,
        &["--topology", seven.to_str().unwrap()],
        &[
            dir.join("private/agent-7.toml").to_str().unwrap(),
            "cannot read",
        ],
    );
}

#[test]
fn non_finite_numbers_are_refused() {
    let cases: &[(&str, &str, &str, &str, &[&str])] = &[
        (
            "NaN in b",
            "private/agent-1.toml",
            "b = [1.0, -1.0]",
            "b = [nan, -1.0]",
            &["field `objective.b`", "entry 0 is not finite"],
        ),
        (
            "infinity in A",
            "private/agent-1.toml",
            "a = [[2.0, 0.3], [0.3, 1.0]]",
            "a = [[inf, 0.3], [0.3, 1.0]]",
            &["field `objective.a`", "not finite"],
        ),
        (
            "infinity in varpi0",
            "private/agent-3.toml",
            "varpi0 = [-1.0, 2.0]",
            "varpi0 = [-inf, 2.0]",
            &["field `generator.varpi0`", "not finite"],
        ),
        (
            "NaN in p0",
            "private/agent-3.toml",
            "p0 = [0.0, 0.0]",
            "p0 = [nan, 0.0]",
            &["field `generator.p0`", "not finite"],
        ),
        (
            "infinite T",
            "scenario.toml",
            "T = 1.0",
            "T = inf",
            &["field `T`", "must be finite and positive"],
        ),
        (
            "NaN t0",
            "scenario.toml",
            "t0 = 0.0",
            "t0 = nan",
            &["field `t0`", "must be finite"],
        ),
        (
            "NaN max_step",
            "scenario.toml",
            "max_step = 0.1",
            "max_step = nan",
            &["field `schedule.max_step`", "finite"],
        ),
        (
            "NaN gain",
            "scenario.toml",
            "k = 30.0",
            "k = nan",
            &["field `gains.alpha`", "not a class K-infinity function"],
        ),
    ];
    for (case, rel, from, to, words) in cases {
        let dir = scenario_copy("quadratic-ring6", "bad-finite");
        let file = dir.join(rel);
        edit(&file, from, to);
        let mut all = vec![file.to_str().unwrap()];
        all.extend_from_slice(words);
        refused(case, &dir, &[], &all);
    }
}

#[test]
fn a_non_positive_prescribed_time_is_refused() {
    for (case, value) in [("T = 0", "T = 0.0"), ("T < 0", "T = -1.0")] {
        let dir = scenario_copy("quadratic-ring6", "bad-t");
        let file = dir.join("scenario.toml");
        edit(&file, "T = 1.0", value);
        refused(
            case,
            &dir,
            &[],
            &[file.to_str().unwrap(), "field `T`", "positive"],
        );
    }
    let dir = scenario_copy("quadratic-ring6", "bad-t-flag");
    refused(
        "--prescribed-time=-1",
        &dir,
        &["--prescribed-time=-1"],
        &[
            dir.join("scenario.toml").to_str().unwrap(),
            "field `T`",
            "positive",
        ],
    );
}

#[test]
fn an_end_fraction_outside_zero_one_is_refused() {
    for value in ["0.0", "1.0", "-0.5", "1.5", "nan"] {
        let dir = scenario_copy("quadratic-ring6", "bad-eps");
        let file = dir.join("scenario.toml");
        edit(&file, "eps = 1e-3", &format!("eps = {value}"));
        refused(
            &format!("eps = {value}"),
            &dir,
            &[],
            &[
                file.to_str().unwrap(),
                "field `end.eps`",
                "must lie in (0, 1)",
            ],
        );
    }
    for flag in ["--eps=0", "--eps=1"] {
        let dir = scenario_copy("quadratic-ring6", "bad-eps-flag");
        refused(
            flag,
            &dir,
            &[flag],
            &[
                dir.join("scenario.toml").to_str().unwrap(),
                "field `end.eps`",
                "must lie in (0, 1)",
            ],
        );
    }
}

#[test]
fn gain_functions_that_are_not_class_k_infinity_are_refused() {
    let alpha = "alpha = { family = \"linear\", k = 30.0 }";
    for (case, gain) in [
        (
            "negative slope",
            "alpha = { family = \"linear\", k = -30.0 }",
        ),
        ("zero slope", "alpha = { family = \"linear\", k = 0.0 }"),
        (
            "constant power",
            "alpha = { family = \"power\", k = 1.0, p = 0.0 }",
        ),
        (
            "exponential",
            "alpha = { family = \"exp\", c = 1.0, k = 1.0 }",
        ),
    ] {
        let dir = scenario_copy("quadratic-ring6", "bad-gain");
        let file = dir.join("scenario.toml");
        edit(&file, alpha, gain);
        refused(
            case,
            &dir,
            &[],
            &[
                file.to_str().unwrap(),
                "field `gains.alpha`",
                "is not a class K-infinity function",
            ],
        );
    }
    // A tracking-loop gain of Section VI.
    let dir = scenario_copy("paper-example2", "bad-gain-xi");
    let file = dir.join("scenario.toml");
    edit(
        &file,
        "alpha_xi = { family = \"power\", k = 1.0, p = 1.5 }",
        "alpha_xi = { family = \"power\", k = -1.0, p = 1.5 }",
    );
    refused(
        "negative alpha_xi",
        &dir,
        &[],
        &[
            file.to_str().unwrap(),
            "field `gains.alpha_xi`",
            "is not a class K-infinity function",
        ],
    );
}

#[test]
fn initial_multipliers_that_do_not_sum_to_zero_are_refused() {
    let dir = scenario_copy("quadratic-ring6", "bad-p0");
    edit(
        &dir.join("private/agent-1.toml"),
        "p0 = [0.0, 0.0]",
        "p0 = [1.0, 0.0]",
    );
    refused(
        "sum of p0 is 1",
        &dir,
        &[],
        &[
            dir.join("private").to_str().unwrap(),
            "field `generator.p0[0]`",
            "must sum to zero over all agents",
        ],
    );
}

/// A quasi-steady ratio at which `f64` would resolve the neglected term, and a formation
/// objective whose `initial_output` is not the plant's `x0[0]`.
#[test]
fn a_resolvable_quasi_steady_ratio_and_an_initial_output_off_the_plant_are_refused() {
    let dir = scenario_copy("paper-example1", "bad-qss");
    let file = dir.join("private/agent-3.toml");
    edit(&file, "psi = 1.0", "psi = 1.0\nqss_ratio = 1e12");
    refused(
        "qss_ratio = 1e12",
        &dir,
        &[],
        &[
            file.to_str().unwrap(),
            "field `controller.qss_ratio`",
            "O(1/qss_ratio)",
            "2.2e-16",
        ],
    );

    let dir = scenario_copy("paper-example1", "bad-y0");
    let file = dir.join("private/agent-2.toml");
    edit(
        &file,
        "initial_output = [2.0, 2.0]",
        "initial_output = [2.0, 2.5]",
    );
    refused(
        "initial_output != x0[0]",
        &dir,
        &[],
        &[
            file.to_str().unwrap(),
            "field `objective.initial_output`",
            "plant.x0[0]",
            "[2.0, 2.5]",
        ],
    );
}

#[test]
fn other_bad_public_fields_and_flags_are_refused() {
    let cases: &[(&str, &str, &str, &[&str])] = &[
        (
            "missing dimension",
            "dimension = 2\n",
            "",
            &["missing field `dimension`"],
        ),
        (
            "mistyped dimension",
            "dimension = 2",
            "dimension = \"two\"",
            &["dimension", "invalid type"],
        ),
        (
            "unknown field",
            "t0 = 0.0",
            "t0 = 0.0\ncolour = \"red\"",
            &["unknown field `colour`"],
        ),
        (
            "zero stage deadline",
            "[end]",
            "[runtime]\nstage_timeout_ms = 0\n\n[end]",
            &["field `runtime.stage_timeout_ms`", "positive"],
        ),
        (
            "a schedule too long to hold",
            "max_step = 0.1",
            "max_step = 1e-9",
            &[
                "field `schedule.max_step`",
                "at most 10000000 are supported",
            ],
        ),
    ];
    for (case, from, to, words) in cases {
        let dir = scenario_copy("quadratic-ring6", "bad-public");
        let file = dir.join("scenario.toml");
        edit(&file, from, to);
        let mut all = vec![file.to_str().unwrap()];
        all.extend_from_slice(words);
        refused(case, &dir, &[], &all);
    }
    refused(
        "--max-step 1e-9",
        &scenario("quadratic-ring6"),
        &["--max-step", "1e-9"],
        &["field `schedule.max_step`", "ticks"],
    );
    let out = scratch("bad-run-id").join("out");
    let o = launch(&scenario("quadratic-ring6"), &out, "a.b", &["--quiet"]);
    assert_refused(
        &o,
        "invalid run id",
        &out,
        "a.b",
        &["invalid run id \"a.b\"", "[A-Za-z0-9_-]"],
    );
}

/// The process kinds that `launch` starts refuse bad input the same way when started alone.
#[test]
fn agent_and_clock_processes_refuse_bad_input_with_exit_code_2() {
    let dir = scenario_copy("quadratic-ring6", "bad-direct");
    let file = dir.join("private/agent-2.toml");
    edit(&file, "family = \"quadratic\"", "family = \"cubic\"");
    let out = scratch("bad-direct-out").join("out");
    let run = run_id("baddirect");
    let o = Command::new(bin("agent"))
        .arg("--scenario")
        .arg(&dir)
        .args(["--id", "2", "--run", &run, "--out"])
        .arg(&out)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let words = [file.to_str().unwrap(), "unknown variant `cubic`"];
    assert_refused(&o, "agent with a bad private file", &out, &run, &words);

    edit(&dir.join("scenario.toml"), "T = 1.0", "T = -1.0");
    let o = Command::new(bin("coordinator"))
        .arg("run")
        .arg("--scenario")
        .arg(&dir)
        .args(["--run", &run, "--out"])
        .arg(&out)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let words = [dir.join("scenario.toml"), PathBuf::from("field `T`")];
    let words: Vec<&str> = words.iter().map(|p| p.to_str().unwrap()).collect();
    assert_refused(&o, "coordinator run with T < 0", &out, &run, &words);
}

/// Small things a new user meets, each bad input with exit code 2 and a message that says
/// what to do: a run key file that exists (its cause said once), `--record` over zenoh,
/// `coordinator run` over zenoh without `--listen` (no usage line that makes `--run` and
/// `--out` look required), a scaffold over an existing scenario (`--force` replaces it), a
/// misspelt scenario directory (the shipped scenarios are named).
#[test]
fn flags_that_cannot_go_together_and_misspelt_names_are_refused_with_what_to_do() {
    an_existing_key_file_is_kept_and_its_cause_said_once();
    refused(
        "--record over zenoh",
        &scenario("quadratic-ring6"),
        &["--transport", "zenoh", "--record"],
        &["--record", "not available with --transport zenoh"],
    );
    coordinator_run_over_zenoh_needs_listen();
    a_scaffold_over_a_scenario_needs_force();
    let misspelt = root().join("scenarios/paper-exmple1");
    let words = [
        "there is no scenario directory",
        misspelt.to_str().unwrap(),
        "did you mean one of: paper-example1, paper-example2",
        "quadratic-ring6",
    ];
    refused("a misspelt scenario directory", &misspelt, &[], &words);
}

/// `coordinator keygen` over an existing file is refused, names the file, says its cause
/// once and leaves the file as it was.
fn an_existing_key_file_is_kept_and_its_cause_said_once() {
    let dir = scratch("bad-keygen");
    let key = dir.join("run.key");
    std::fs::write(&key, "already here\n").unwrap();
    let o = coordinator(&["keygen", "--out", key.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains(key.to_str().unwrap()), "{stderr}");
    assert_eq!(stderr.matches("File exists").count(), 1, "{stderr}");
    assert_eq!(std::fs::read_to_string(&key).unwrap(), "already here\n");
}

/// `coordinator run` over zenoh without `--listen` is refused saying so, with no usage line
/// that makes `--run` and `--out` look required.
fn coordinator_run_over_zenoh_needs_listen() {
    let out = scratch("bad-listen").join("out");
    let run = run_id("badlisten");
    let o = coordinator(&[
        "run",
        "--scenario",
        scenario("quadratic-ring6").to_str().unwrap(),
        "--transport",
        "zenoh",
        "--run",
        &run,
        "--out",
        out.to_str().unwrap(),
    ]);
    let stderr = assert_refused(
        &o,
        "coordinator run over zenoh without --listen",
        &out,
        &run,
        &["--transport zenoh needs --listen ENDPOINT"],
    );
    assert!(!stderr.contains("--run <RUN>"), "{stderr}");
}

/// A scaffold over an existing scenario is refused naming `--force`; with it, every private
/// file is replaced, other files are kept, and the result runs.
fn a_scaffold_over_a_scenario_needs_force() {
    let sc = scratch("bad-scaffold").join("scenario");
    let scaffold = |topology_name: &str, force: bool| {
        let mut args = vec![
            "scaffold",
            "--seed",
            "3",
            "--out",
            sc.to_str().unwrap(),
            "--topology",
        ];
        let file = topology(topology_name);
        args.push(file.to_str().unwrap());
        if force {
            args.push("--force");
        }
        coordinator(&args)
    };
    assert!(scaffold("ring24", false).status.success());
    std::fs::write(sc.join("notes.txt"), "mine\n").unwrap();
    let o = scaffold("ring6", false);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("already holds a scenario") && stderr.contains("--force"),
        "{stderr}"
    );
    let o = scaffold("ring6", true);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut private: Vec<String> = std::fs::read_dir(sc.join("private"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    private.sort();
    assert_eq!(
        private,
        (1..=6)
            .map(|i| format!("agent-{i}.toml"))
            .collect::<Vec<_>>(),
        "--force replaces every private file of the scenario that was there"
    );
    assert_eq!(
        std::fs::read_to_string(sc.join("notes.txt")).unwrap(),
        "mine\n"
    );
    let sim = scratch("bad-scaffold-sim");
    simulate(&sc, &sim, &["--eps", "0.1"]);
    assert_eq!(summary(&sim)["agents"], 6);
}
