//! Faults only the zenoh transport has (real sessions over TCP on loopback): a foreign
//! session on the run's key expressions, a wrong endpoint, a port in use, a peer of another
//! wire version. Each stops the run or the process with a clear error within a stated bound,
//! and leaves nothing behind (no process, no session on the run's port). No line of zenoh's
//! own reaches the launcher's output while sessions break off mid-run (the foreign sessions).

use dptco_tests::*;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

/// The schedule of these runs: long enough to be caught mid-run.
const SLOW: [&str; 2] = ["--max-step", "0.002"];

/// A launch over zenoh listening on `endpoint`, slow enough to be caught mid-run.
fn zenoh_launch(scenario: &Path, out: &Path, run: &str, endpoint: &str) -> Proc {
    let mut flags = SLOW.to_vec();
    flags.extend(["--transport", "zenoh", "--listen", endpoint]);
    let mut command = launch_command(scenario, out, run, &flags);
    // Its processes log what a user sees by default.
    command.env_remove("RUST_LOG");
    Proc::spawn(command)
}

/// The zenoh link of `endpoint` with the run key `key`.
fn link(endpoint: &str, key: &Path) -> Link {
    Link::Zenoh {
        endpoint: endpoint.to_owned(),
        key: key.to_path_buf(),
    }
}

/// A foreign session, connected to the run's endpoint without the run key, publishes on
/// agent 1's `varpi` key (a well-formed estimate under another key), on the clock (a
/// well-formed tick under another key), or bytes that are no dptco message at all: the
/// agents that receive them refuse them, naming the key expression, and the run stops. Never
/// a silently wrong result.
#[test]
fn foreign_sessions_on_varpi_or_the_clock_stop_the_run() {
    let _serial = serial();
    let quad = scenario("quadratic-ring6");
    for (case, key_of, kind, words) in [
        (
            "forged estimate",
            "varpi/0",
            "forged-estimate",
            "not authenticated by the run key",
        ),
        (
            "forged tick",
            "clock",
            "forged-tick",
            "not authenticated by the run key",
        ),
        ("garbage", "varpi/0", "garbage", "not a dptco message"),
    ] {
        let out = scratch("zforeign");
        let run = run_id("zforeign");
        let (endpoint, _) = free_endpoint();
        let _guard = RunGuard(run.clone());
        let mut launcher = zenoh_launch(&quad, &out, &run, &endpoint);
        assert!(
            wait_until(LIMIT, || rows_written(&out, 1) > 100),
            "{case}: the run did not start: {}",
            launcher.stderr()
        );
        let key = format!("dptco/{run}/{key_of}");
        let mut intruder = Command::new(bin("zenoh-intruder"));
        intruder.args([&endpoint, &key, kind]);
        let intruder = Proc::spawn(intruder);
        let started = Instant::now();
        let Some(status) = launcher.wait_for(Duration::from_secs(5)) else {
            panic!("{case}: the run went on with a foreign publisher on {key}");
        };
        eprintln!(
            "{case}: the run stopped {:?} after the intruder started",
            started.elapsed()
        );
        drop(intruder);
        let (_, stderr) = launcher.finish(LIMIT, "launcher");
        assert!(!status.success(), "{case}: the launcher must fail");
        assert!(
            stderr.contains(&format!("a sample on {key} was refused")) && stderr.contains(words),
            "{case}: the refusal must name {key} and say why: {stderr}"
        );
        // What the launcher forwards of its processes is dptco's, not zenoh's own lines.
        let zenoh_lines = zenoh_internal_lines(&format!("{}{stderr}", launcher.stdout()));
        assert!(
            zenoh_lines.is_empty(),
            "{case}: zenoh's own lines reached the launcher's output: {zenoh_lines:#?}"
        );
        let s = summary(&out);
        assert!(s["failure"].is_object(), "{case}: no failure recorded");
        assert!(
            s["ticks"].as_u64() < s["scheduled_ticks"].as_u64(),
            "{case}: the run must not have finished"
        );
        assert_nothing_left_over(&run, &link(&endpoint, Path::new("")), case);
    }
}

/// The errors a user sees for a wrong endpoint, a port in use and a peer of another wire
/// version: each clear, each within the connect timeout (2 s here) and 3 s.
#[test]
fn wrong_endpoint_port_in_use_and_another_wire_version_are_clear_errors() {
    let _serial = serial();
    let dir = scenario_copy("quadratic-ring6", "zbad");
    edit(
        &dir.join("scenario.toml"),
        "[end]",
        "[runtime]\nconnect_timeout_ms = 2000\n\n[end]",
    );
    let bound = Duration::from_secs(2 + 3);
    let out = scratch("zbad");
    let key = key_file(&out);
    a_wrong_endpoint_is_named(&dir, &out, &key, bound);
    a_port_in_use_is_named(&dir, &out, &key, bound);
    another_wire_version_is_named(&dir, &out, &key, bound);
}

/// An agent whose endpoint has no coordinator behind it exits with code 1 within `bound`,
/// naming the endpoint.
fn a_wrong_endpoint_is_named(dir: &Path, out: &Path, key: &Path, bound: Duration) {
    let run = run_id("zbadep");
    let (nobody, _) = free_endpoint();
    let started = Instant::now();
    let mut agent = Proc::spawn(agent_command(dir, out, &run, 1, &link(&nobody, key), &SLOW));
    let (status, stderr) = agent.finish(bound, "agent with a wrong endpoint");
    eprintln!("wrong endpoint: refused after {:?}", started.elapsed());
    assert_eq!(status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!("cannot connect to {nobody}")),
        "the error must name the endpoint: {stderr}"
    );
    assert!(!stderr.contains(".rs:"), "no source locations: {stderr}");
}

/// A coordinator on a port another process listens on fails within `bound`, naming the
/// endpoint and the reason.
fn a_port_in_use_is_named(dir: &Path, out: &Path, key: &Path, bound: Duration) {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let busy = format!("tcp/{}", taken.local_addr().unwrap());
    let run = run_id("zbusy");
    let mut coordinator = Proc::spawn(coordinator_command(
        dir,
        out,
        &run,
        &link(&busy, key),
        &SLOW,
    ));
    let (status, stderr) = coordinator.finish(bound, "coordinator on a taken port");
    assert!(!status.success());
    assert!(
        stderr.contains(&format!("cannot listen on {busy}")) && stderr.contains("in use"),
        "the error must name the endpoint and the reason: {stderr}"
    );
    drop(taken);
}

/// Agents that write another wire version make the coordinator fail within `bound`, naming
/// both versions, and leave nothing behind.
fn another_wire_version_is_named(dir: &Path, out: &Path, key: &Path, bound: Duration) {
    let run = run_id("zwire");
    let (endpoint, _) = free_endpoint();
    let wire = link(&endpoint, key);
    let _guard = RunGuard(run.clone());
    let mut coordinator = Proc::spawn(coordinator_command(dir, out, &run, &wire, &SLOW));
    wait_ready(&coordinator);
    let started = Instant::now();
    let mut agents: Vec<Proc> = IDS
        .iter()
        .map(|&id| {
            let mut flags = SLOW.to_vec();
            flags.extend(["--wire-version", "99"]);
            Proc::spawn(agent_command(dir, out, &run, id, &wire, &flags))
        })
        .collect();
    let (status, stderr) = coordinator.finish(bound, "coordinator facing another wire version");
    eprintln!(
        "another wire version: refused after {:?}",
        started.elapsed()
    );
    assert!(!status.success());
    assert!(
        stderr.contains("speaks wire version 99") && stderr.contains("this build speaks version"),
        "the error must name both versions: {stderr}"
    );
    for agent in &mut agents {
        agent.finish(LIMIT, "agent of another wire version");
    }
    assert_nothing_left_over(&run, &wire, "after the wire version refusal");
}
