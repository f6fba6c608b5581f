//! Runs side by side: several runs with different run ids at the same time on one machine
//! never cross.

use dptco_tests::*;
use serde_json::Value;
use std::path::PathBuf;

/// Three runs with different run ids at once, on the ring, the path and the star: all three
/// finish with exactly the trajectories each gives alone, reach the optimum, which the three
/// share (the same objectives), and differ from each other (different graphs).
#[test]
fn three_concurrent_runs_on_different_topologies_match_the_runs_alone() {
    let quad = scenario("quadratic-ring6");
    let graphs = ["ring6", "path6", "star6"];
    let flags: Vec<Vec<String>> = graphs
        .iter()
        .map(|g| {
            vec![
                "--topology".to_string(),
                topology(g).to_str().unwrap().to_string(),
            ]
        })
        .collect();
    let flags: Vec<Vec<&str>> = flags
        .iter()
        .map(|f| f.iter().map(String::as_str).collect())
        .collect();
    let alone: Vec<PathBuf> = graphs
        .iter()
        .zip(&flags)
        .map(|(g, f)| {
            let out = scratch(&format!("three-alone-{g}"));
            let o = launch(&quad, &out, &run_id("threealone"), f);
            assert!(
                o.status.success(),
                "{g} alone: {}",
                String::from_utf8_lossy(&o.stderr)
            );
            out
        })
        .collect();
    let runs: Vec<String> = graphs.iter().map(|_| run_id("three")).collect();
    let _guards: Vec<RunGuard> = runs.iter().map(|r| RunGuard(r.clone())).collect();
    let outs: Vec<PathBuf> = graphs
        .iter()
        .map(|g| scratch(&format!("three-{g}")))
        .collect();
    let mut launchers: Vec<Proc> = outs
        .iter()
        .zip(&runs)
        .zip(&flags)
        .map(|((out, run), f)| Proc::spawn(launch_command(&quad, out, run, f)))
        .collect();
    for (((launcher, g), out), (alone, run)) in launchers
        .iter_mut()
        .zip(graphs)
        .zip(&outs)
        .zip(alone.iter().zip(&runs))
    {
        let (status, stderr) = launcher.finish(LIMIT, g);
        assert!(status.success(), "{g}: {stderr}");
        assert_eq!(
            trajectories(out),
            trajectories(alone),
            "{g}: differs from alone"
        );
        let (s, a): (Value, Value) = (summary(out), summary(alone));
        assert_eq!(s["topology"], g);
        for key in ["z_star", "max_varpi_error", "max_output_error", "ticks"] {
            assert_eq!(s[key], a[key], "{g}: {key}");
        }
        let bound = if g == "ring6" { 1e-10 } else { 1e-6 };
        assert!(s["max_varpi_error"].as_f64().unwrap() <= bound, "{g}: {s}");
        assert_eq!(
            s["z_star"],
            summary(&outs[0])["z_star"],
            "{g}: the same optimum"
        );
        assert_nothing_left(run, g);
    }
    let traj: Vec<Vec<String>> = outs.iter().map(|o| trajectories(o)).collect();
    assert!(
        traj[0] != traj[1] && traj[1] != traj[2] && traj[0] != traj[2],
        "different graphs must give different trajectories"
    );
}
