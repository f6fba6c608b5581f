//! Bad input that only the whole scenario reveals, refused by the pre-flight of
//! `coordinator launch` (and by `coordinator simulate`) before any process starts: a
//! generator step outside the scheme's stability region (an edge weight of `1e300`, or one
//! agent's objective too stiff), and a topology whose agent ids are not the scenario's
//! agents. An agent started alone refuses the second as well; it cannot see the first (it
//! knows neither `lambda_N` nor the other agents' Hessians), so a run without the pre-flight
//! still fails at its first tick (or, for the stiff agent, mid-run: the `non-finite` fault of
//! `faults/matrix.rs`). Without the pre-flight (`launch --no-preflight`) each agent still
//! refuses its own bad file, and the run stops naming it.

use dptco_tests::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// Removes the scratch directories of these files or directories.
fn remove_scratch(paths: &[&Path]) {
    for path in paths {
        let dir = path.parent().expect("a scratch directory");
        std::fs::remove_dir_all(dir).unwrap();
    }
}

/// A scratch topology file with `text`.
fn topology_file(text: &str) -> PathBuf {
    let file = scratch("preflight-topology").join("topology.toml");
    std::fs::write(&file, text).unwrap();
    file
}

/// The ring of six with edge 6-1 of weight `1e300`.
fn heavy_ring() -> PathBuf {
    topology_file(
        "name = \"heavy\"\nagents = [1, 2, 3, 4, 5, 6]\nedges = [[1, 2], [2, 3], [3, 4], [4, 5], [5, 6], { between = [6, 1], weight = 1e300 }]\n",
    )
}

/// A ring of six whose ids are `[1, 5, 9, 2, 3, 4]`, not the scenario's 1-6.
fn other_ids() -> PathBuf {
    topology_file(
        "name = \"other-ids\"\nagents = [1, 5, 9, 2, 3, 4]\nedges = [[1, 5], [5, 9], [9, 2], [2, 3], [3, 4], [4, 1]]\n",
    )
}

#[test]
fn a_step_outside_the_stability_region_is_refused_with_the_stable_max_step() {
    let quad = scenario("quadratic-ring6");
    let topology = heavy_ring();
    let topology = topology.to_str().unwrap();
    let file = quad.join("scenario.toml");
    let words = [
        file.to_str().unwrap(),
        "field `schedule.max_step`",
        "0.1 puts the generator's rk4 step outside its stability region",
        "the largest eigenvalue of L + H, 2.000e300",
        topology,
        "exceeds rk4's stability bound 2.7853",
        "max_step <= 1.390e-300 would be stable",
        "more than the 10000000 supported",
    ];

    let out = scratch("preflight-unstable").join("out");
    let run = run_id("unstable");
    let o = launch(&quad, &out, &run, &["--topology", topology, "--quiet"]);
    assert_refused(&o, "launch, weight 1e300", &out, &run, &words);

    let o = coordinator(&[
        "simulate",
        "--scenario",
        quad.to_str().unwrap(),
        "--topology",
        topology,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_refused(&o, "simulate, weight 1e300", &out, &run, &words);

    // On the shipped ring the largest stable max_step is 0.394 (RK4's 2.785 over
    // lambda_max(L + H) = 7.06): 0.4 is refused, 0.39 runs.
    let o = launch(&quad, &out, &run, &["--max-step", "0.4", "--quiet"]);
    assert_refused(
        &o,
        "launch, max_step 0.4 on the ring",
        &out,
        &run,
        &[
            "field `schedule.max_step`",
            "max_step <= 3.940e-1 would be stable",
        ],
    );
    let o = launch(&quad, &out, &run, &["--max-step", "0.39", "--quiet"]);
    assert!(
        o.status.success(),
        "max_step 0.39 is stable: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(summary(&out)["max_varpi_error"].as_f64().unwrap() < 1e-9);
    remove_scratch(&[&out, Path::new(topology)]);
}

/// Without the pre-flight no process knows `lambda_N`: the agents start and the run fails at
/// its first tick with a non-finite state, naming the agents, as before the check existed.
#[test]
fn without_the_preflight_the_unstable_step_fails_at_the_first_tick() {
    let quad = scenario("quadratic-ring6");
    let topology = heavy_ring();
    let out = scratch("preflight-unstable-alone").join("out");
    let run = run_id("unstablealone");
    let o = launch(
        &quad,
        &out,
        &run,
        &[
            "--topology",
            topology.to_str().unwrap(),
            "--no-preflight",
            "--quiet",
        ],
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("error: tick 0 stage 1: non-finite generator state at tick 0, stage 1"),
        "an agent says where its state stopped being finite: {stderr}"
    );
    assert!(
        stderr.contains("reported a non-finite state"),
        "the coordinator names the agent: {stderr}"
    );
    assert!(run_pids(&run).is_empty());
    assert_eq!(shm_entries(&run), Vec::<String>::new());
    assert_eq!(dptco_iox::leftover_files(&run), Vec::<PathBuf>::new());
    remove_scratch(&[&out, &topology]);
}

#[test]
fn topology_ids_that_are_not_the_scenarios_agents_are_named_with_both_lists() {
    let quad = scenario("quadratic-ring6");
    let topology = other_ids();
    let missing = quad.join("private/agent-9.toml");
    let listing = format!("{} lists [1, 5, 9, 2, 3, 4]", topology.display());
    let present = format!(
        "{} has private files for [1, 2, 3, 4, 5, 6]",
        quad.join("private").display()
    );
    let words = [
        missing.to_str().unwrap(),
        "cannot read",
        "the topology's agent ids and the scenario's agents differ",
        &listing,
        &present,
        "only in the topology: [9]; only in the scenario: [6]",
    ];
    let out = scratch("preflight-ids").join("out");
    let run = run_id("ids");
    let o = launch(
        &quad,
        &out,
        &run,
        &["--topology", topology.to_str().unwrap(), "--quiet"],
    );
    assert_refused(&o, "launch, ids [1, 5, 9, 2, 3, 4]", &out, &run, &words);

    // Agent 9 started alone reads only its own file, and says the same.
    let o = Command::new(bin("agent"))
        .arg("--scenario")
        .arg(&quad)
        .arg("--topology")
        .arg(&topology)
        .args(["--id", "9", "--run", &run, "--out"])
        .arg(&out)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let stderr = assert_refused(&o, "agent 9 alone", &out, &run, &words);
    assert!(stderr.starts_with("agent 9: error: "), "{stderr}");
    remove_scratch(&[&out, &topology]);
}

/// Agent 3's objective too stiff for the step ([`stiff_scenario`]): the pre-flight refuses the
/// step, naming `schedule.max_step` and the stability region, before any process starts.
#[test]
fn an_objective_too_stiff_for_the_step_is_refused_by_the_preflight() {
    let dir = stiff_scenario("preflight-stiff");
    let out = scratch("preflight-stiff").join("out");
    let run = run_id("stiff");
    let o = launch(&dir, &out, &run, &["--quiet"]);
    assert_refused(
        &o,
        "agent 3 too stiff",
        &out,
        &run,
        &["field `schedule.max_step`", "stability region"],
    );
}

#[test]
fn without_preflight_an_agent_refuses_its_own_bad_file_and_the_run_stops_naming_it() {
    let dir = scenario_copy("quadratic-ring6", "nopre-bad");
    let file = dir.join("private/agent-4.toml");
    edit(&file, "family = \"quadratic\"", "family = \"cubic\"");
    let out = scratch("nopre-bad-out").join("out");
    let run = run_id("nopre-bad");
    let o = launch(&dir, &out, &run, &["--no-preflight", "--quiet"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "the run must fail: {stderr}");
    // The agent itself refused its file, as bad input, naming the file and the problem.
    let agent_line = format!("[agent 4] agent 4: error: {}", file.display());
    assert!(stderr.contains(&agent_line), "{stderr}");
    assert!(stderr.contains("unknown variant `cubic`"), "{stderr}");
    assert!(
        stderr.contains("agent 4 failed (exit status: 2)"),
        "{stderr}"
    );
    // The pre-flight really was skipped: the coordinator and the other agents had started.
    assert!(stderr.contains("[coordinator]"), "{stderr}");
    // Nothing is left: no process, no shared memory, no iceoryx2 files.
    assert_nothing_left(&run, "after the refused agent");
}
