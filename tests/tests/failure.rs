//! SIGKILL of one agent in the middle of a run: the coordinator detects the dead node and
//! exits non-zero within 2 s naming that agent, every other process exits, nothing of the run
//! is left in shared memory, and the same run id then runs again.

use dptco_tests::*;
use std::time::Duration;

#[test]
fn killed_agent_stops_the_run_cleanly_and_the_run_id_is_reusable() {
    let quad = scenario("quadratic-ring6");
    let out = scratch("kill");
    let run = run_id("kill");
    // A long schedule so the kill lands mid-run.
    let slow = ["--max-step", "0.002"];
    let launcher = spawn_launch(&quad, &out, &run, &slow);
    assert!(
        wait_until(Duration::from_secs(60), || rows_written(&out, 3) > 200),
        "run did not start"
    );
    let victim = pids_with(&["--id", "3", "--run", &run]);
    assert_eq!(victim.len(), 1, "exactly one agent 3 process");
    let coordinator = pids_with(&["run", "--run", &run]);
    assert_eq!(coordinator.len(), 1, "exactly one coordinator process");
    let others: Vec<i32> = [1u32, 2, 4, 5, 6]
        .iter()
        .flat_map(|id| pids_with(&["--id", &id.to_string(), "--run", &run]))
        .collect();
    assert_eq!(others.len(), 5);
    let rows_before = rows_written(&out, 3);

    signal(victim[0], libc::SIGKILL);
    // Dead-node detection, not only a timeout: the stage deadline of the scenario is 5 s.
    assert!(
        wait_until(Duration::from_secs(2), || !alive(coordinator[0])),
        "coordinator still running 2 s after the kill"
    );
    let o = launcher.wait_with_output().unwrap();
    assert!(!o.status.success(), "the launcher must fail");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("agent 3 died"),
        "the error must name agent 3: {stderr}"
    );
    for pid in &others {
        assert!(!alive(*pid), "agent process {pid} still alive");
    }
    let s = summary(&out);
    assert_eq!(s["failure"]["agent"], 3);
    assert_eq!(s["mode"], "processes");
    // Every completed tick of agent 3 is in its file, and no line is half-written.
    let (header, rows) = csv(&out, 3);
    assert!(rows.len() >= rows_before);
    assert!(rows.iter().all(|r| r.len() == header.len()));
    assert!(
        dptco_iox::leftover_files(&run).is_empty(),
        "leftovers: {:?}",
        dptco_iox::leftover_files(&run)
    );

    let again = scratch("kill-again");
    let o = launch(&quad, &again, &run, &[]);
    assert!(
        o.status.success(),
        "same run id again: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(summary(&again)["max_varpi_error"].as_f64().unwrap() <= 1e-10);
    assert!(dptco_iox::leftover_files(&run).is_empty());
}
