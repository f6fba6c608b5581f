//! `coordinator launch --no-preflight`: the launcher reads no private file (for a deployment in
//! which no single machine holds them all). Each agent still validates its own file: a bad one
//! makes that agent exit with code 2 and a clear message, and the whole run stops naming it,
//! leaving nothing behind. A good run gives the same trajectories as a normal launch, and its
//! public summary is completed by `coordinator summarize` where the files are.

use dptco_tests::*;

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

#[test]
fn without_preflight_a_good_run_matches_a_normal_launch_and_summarize_completes_it() {
    let scenario = scenario("quadratic-ring6");
    let full = scratch("nopre-full").join("out");
    let o = launch(&scenario, &full, &run_id("nopre-full"), &["--quiet"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let bare = scratch("nopre-bare").join("out");
    let o = launch(
        &scenario,
        &bare,
        &run_id("nopre-bare"),
        &["--no-preflight", "--quiet"],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for id in 1..=6 {
        let name = format!("agent-{id}.csv");
        assert_eq!(
            std::fs::read(full.join(&name)).unwrap(),
            std::fs::read(bare.join(&name)).unwrap(),
            "{name}"
        );
    }
    // Only the coordinator's public record: no optimum, no per-agent errors.
    let public = summary(&bare);
    assert!(public.get("z_star").is_none(), "{public}");
    assert!(public.get("per_agent").is_none(), "{public}");
    assert_eq!(public["ticks"], summary(&full)["ticks"]);
    // Where every private file is, `summarize` completes it to the normal launch's summary.
    let scenario_arg = scenario.to_str().unwrap();
    let out_arg = bare.to_str().unwrap();
    let o = coordinator(&["summarize", "--scenario", scenario_arg, "--out", out_arg]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let completed = summary(&bare);
    let normal = summary(&full);
    assert_eq!(completed["z_star"], normal["z_star"]);
    assert_eq!(completed["max_output_error"], normal["max_output_error"]);
    assert_eq!(completed["per_agent"], normal["per_agent"]);
}
