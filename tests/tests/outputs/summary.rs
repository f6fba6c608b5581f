//! `summary.json` where not every private file is at hand: `coordinator launch
//! --no-preflight` reads no private file (for a deployment in which no single machine holds
//! them all) and writes the coordinator's public record only; `coordinator summarize`
//! completes it where the files are, and says which are missing where some are not.

use dptco_tests::*;

/// A good run without the pre-flight gives the same trajectories as a normal launch; its
/// public summary, completed by `summarize`, is the normal launch's.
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

/// Each host holds only its own private files: a run over zenoh with `--no-preflight`, then
/// `coordinator summarize` on a copy of the scenario without agents 3 and 4's files: it
/// succeeds, summary.json names them as missing and holds no centralised field; with every
/// file, summarize completes it.
#[test]
fn summarize_without_every_private_file_says_which_are_missing() {
    let quad = scenario("quadratic-ring6");
    let out = scratch("zsummarize");
    let o = launch(
        &quad,
        &out,
        &run_id("zsummarize"),
        &["--transport", "zenoh", "--no-preflight", "--quiet"],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(summary(&out).get("z_star").is_none());

    let partial = scenario_copy("quadratic-ring6", "zpartial");
    for id in [3, 4] {
        std::fs::remove_file(partial.join(format!("private/agent-{id}.toml"))).unwrap();
    }
    let o = coordinator(&[
        "summarize",
        "--scenario",
        partial.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("[3, 4]"), "{stdout}");
    let s = summary(&out);
    assert_eq!(s["private_files_missing"], serde_json::json!([3, 4]));
    for key in ["z_star", "per_agent", "max_output_error"] {
        assert!(s.get(key).is_none(), "{key} must be left out: {s}");
    }
    assert_eq!(s["transport"], "zenoh");

    let o = coordinator(&[
        "summarize",
        "--scenario",
        quad.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = summary(&out);
    assert!(s.get("private_files_missing").is_none());
    assert!(s["max_varpi_error"].as_f64().unwrap() <= 1e-10);
}
