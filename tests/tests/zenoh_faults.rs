//! Faults of runs over zenoh (real `coordinator` and `agent` processes, real zenoh sessions
//! over TCP on loopback): a run either finishes correctly or stops everywhere with an error
//! that names who failed, within a stated bound, and leaves nothing behind: no process, no
//! shared memory, no session (the run's port is free again).
//!
//! | fault | test | bound |
//! |---|---|---|
//! | an agent killed with SIGKILL | `killed_agent_...` | 2 s |
//! | an agent stopped with SIGSTOP | `stopped_agent_...` | the lease (1 s here) + 2 s |
//! | the coordinator killed | `killed_coordinator_...` | 2 s |
//! | a foreign session on `varpi/<j>` or on the clock | `foreign_sessions_...` | 5 s |
//! | a wrong endpoint, a port in use, another wire version | `wrong_endpoint_...` | the connect timeout + 3 s |
//!
//! Across network namespaces (a lost host, a partition) see `zenoh_hosts.rs`. The tests of
//! this file run one at a time.

use dptco_tests::*;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// The liveness bound of the issue for a killed process.
const LIVENESS: Duration = Duration::from_secs(2);
/// Upper bound for a run to reach a point or to end; not a speed requirement.
const LIMIT: Duration = Duration::from_secs(120);

static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// An endpoint on loopback whose port was free a moment ago.
fn free_endpoint() -> (String, u16) {
    let socket = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = socket.local_addr().unwrap().port();
    (format!("tcp/127.0.0.1:{port}"), port)
}

/// Nothing of the run is left ([`assert_nothing_left`]) and no session listens on its port.
fn assert_nothing_left_over_zenoh(run: &str, port: u16, what: &str) {
    assert_nothing_left(run, what);
    assert!(
        std::net::TcpListener::bind(("127.0.0.1", port)).is_ok(),
        "{what}: something still listens on the run's port {port}"
    );
}

/// A run key file in `dir`, written by `coordinator keygen`.
fn key_file(dir: &Path) -> PathBuf {
    let path = dir.join("run.key");
    let o = coordinator(&["keygen", "--out", path.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    path
}

/// `coordinator run` over zenoh, listening on `endpoint`.
fn coordinator_run(scenario: &Path, out: &Path, run: &str, endpoint: &str, key: &Path) -> Proc {
    let mut command = Command::new(bin("coordinator"));
    command
        .arg("run")
        .arg("--scenario")
        .arg(scenario)
        .args(["--max-step", "0.002", "--run", run, "--out"])
        .arg(out)
        .args(["--transport", "zenoh", "--listen", endpoint, "--run-key"])
        .arg(key);
    Proc::spawn(command)
}

/// Waits until a `coordinator run` says its session is open; panics with its stderr if not.
fn wait_listening(coordinator: &Proc) {
    assert!(
        wait_until(LIMIT, || coordinator
            .stdout()
            .contains("dptco-services-ready")),
        "the coordinator did not open its session: {}",
        coordinator.stderr()
    );
}

/// `agent --id ID` over zenoh, connecting to `endpoint`; `extra` flags last.
fn agent_run(
    scenario: &Path,
    out: &Path,
    run: &str,
    id: u32,
    endpoint: &str,
    key: &Path,
    extra: &[&str],
) -> Proc {
    let mut command = Command::new(bin("agent"));
    command
        .args(["--id", &id.to_string()])
        .arg("--scenario")
        .arg(scenario)
        .args(["--max-step", "0.002", "--run", run, "--out"])
        .arg(out)
        .args(["--transport", "zenoh", "--connect", endpoint, "--run-key"])
        .arg(key)
        .args(extra);
    Proc::spawn(command)
}

const IDS: [u32; 6] = [1, 2, 3, 4, 5, 6];

/// A launch over zenoh on `endpoint`, slow enough to be caught mid-run.
fn zenoh_launch(scenario: &Path, out: &Path, run: &str, endpoint: &str) -> Proc {
    Proc::spawn(launch_command(
        scenario,
        out,
        run,
        &[
            "--max-step",
            "0.002",
            "--transport",
            "zenoh",
            "--listen",
            endpoint,
        ],
    ))
}

/// SIGKILL of agent 3 mid-run: its connection closes, its liveliness token goes, and the
/// coordinator stops the run within 2 s naming agent 3; every other agent exits, the launcher
/// fails naming agent 3, summary.json records it, and nothing is left.
#[test]
fn killed_agent_stops_the_run_within_2_s_naming_it() {
    let _serial = serial();
    let quad = scenario("quadratic-ring6");
    let out = scratch("zkill");
    let run = run_id("zkill");
    let (endpoint, port) = free_endpoint();
    let _guard = RunGuard(run.clone());
    let mut launcher = zenoh_launch(&quad, &out, &run, &endpoint);
    launcher.wait_for_rows(&out, 3, 200, LIMIT);
    let coordinator = coordinator_pid(&run);
    signal(agent_pid(&run, 3), libc::SIGKILL);
    let killed = Instant::now();
    assert!(
        wait_until(LIVENESS, || !alive(coordinator)),
        "the coordinator did not stop the run within 2 s"
    );
    eprintln!("coordinator gone {:?} after the kill", killed.elapsed());
    let (status, stderr) = launcher.finish(LIMIT, "launcher");
    assert!(!status.success());
    assert!(
        stderr.contains("agent 3 left the run"),
        "the error must name agent 3: {stderr}"
    );
    assert_eq!(summary(&out)["failure"]["agent"], 3);
    assert_eq!(summary(&out)["transport"], "zenoh");
    assert_nothing_left_over_zenoh(&run, port, "after the kill");
}

/// SIGSTOP of agent 4 (a hang: its connection stays open): with `zenoh_lease_ms = 1000` and
/// a stage deadline of 30 s, the lease expiry is what stops the run, within the lease and 2 s,
/// naming agent 4. Continued, agent 4 exits by itself; nothing is left.
#[test]
fn stopped_agent_is_found_when_its_lease_expires() {
    let _serial = serial();
    let dir = scenario_copy("quadratic-ring6", "zstop");
    edit(
        &dir.join("scenario.toml"),
        "[end]",
        "[runtime]\nstage_timeout_ms = 30000\nzenoh_lease_ms = 1000\n\n[end]",
    );
    let out = scratch("zstop");
    let run = run_id("zstop");
    let (endpoint, port) = free_endpoint();
    let _guard = RunGuard(run.clone());
    let mut launcher = zenoh_launch(&dir, &out, &run, &endpoint);
    launcher.wait_for_rows(&out, 4, 200, LIMIT);
    let coordinator = coordinator_pid(&run);
    let victim = agent_pid(&run, 4);
    signal(victim, libc::SIGSTOP);
    let stopped = Instant::now();
    let bound = Duration::from_millis(1000) + LIVENESS;
    assert!(
        wait_until(bound, || !alive(coordinator)),
        "the lease did not stop the run within {bound:?}"
    );
    let after = stopped.elapsed();
    eprintln!("coordinator gone {after:?} after SIGSTOP");
    assert!(
        after >= Duration::from_millis(500),
        "the run stopped before the lease could expire ({after:?}): not the lease"
    );
    signal(victim, libc::SIGCONT);
    assert!(
        wait_until(LIMIT, || !alive(victim)),
        "agent 4 still alive after SIGCONT"
    );
    let (status, stderr) = launcher.finish(LIMIT, "launcher");
    assert!(!status.success());
    assert!(
        stderr.contains("agent 4 left the run"),
        "the error must name agent 4: {stderr}"
    );
    assert!(
        stderr.contains("[agent 4] agent 4: error"),
        "agent 4 must exit by itself with an error once continued: {stderr}"
    );
    assert_eq!(summary(&out)["failure"]["agent"], 4);
    assert_nothing_left_over_zenoh(&run, port, "after SIGSTOP");
}

/// SIGKILL of the coordinator, processes started by hand: every agent exits within 2 s with
/// status 1 and a message naming the coordinator.
#[test]
fn killed_coordinator_makes_every_agent_exit_within_2_s() {
    let _serial = serial();
    let quad = scenario("quadratic-ring6");
    let out = scratch("zckill");
    let key = key_file(&out);
    let run = run_id("zckill");
    let (endpoint, port) = free_endpoint();
    let _guard = RunGuard(run.clone());
    let mut coordinator = coordinator_run(&quad, &out, &run, &endpoint, &key);
    wait_listening(&coordinator);
    let mut agents: Vec<Proc> = IDS
        .iter()
        .map(|&id| agent_run(&quad, &out, &run, id, &endpoint, &key, &[]))
        .collect();
    coordinator.wait_for_rows(&out, 1, 200, LIMIT);
    signal(coordinator.pid(), libc::SIGKILL);
    let killed = Instant::now();
    for (id, agent) in IDS.iter().zip(&mut agents) {
        let left = LIVENESS.saturating_sub(killed.elapsed());
        let Some(status) = agent.wait_for(left) else {
            panic!("agent {id} still running 2 s after the coordinator was killed");
        };
        let (_, stderr) = agent.finish(LIMIT, "agent");
        assert_eq!(status.code(), Some(1), "agent {id}: {stderr}");
        assert!(
            stderr.contains("the coordinator of run") && stderr.contains("left"),
            "agent {id} must name the coordinator: {stderr}"
        );
    }
    eprintln!("every agent gone {:?} after the kill", killed.elapsed());
    coordinator.finish(LIMIT, "coordinator");
    assert_nothing_left_over_zenoh(&run, port, "after the coordinator kill");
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
        let (endpoint, port) = free_endpoint();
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
        let s = summary(&out);
        assert!(s["failure"].is_object(), "{case}: no failure recorded");
        assert!(
            s["ticks"].as_u64() < s["scheduled_ticks"].as_u64(),
            "{case}: the run must not have finished"
        );
        assert_nothing_left_over_zenoh(&run, port, case);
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

    // An agent whose endpoint has no coordinator behind it.
    let run = run_id("zbadep");
    let (nobody, _) = free_endpoint();
    let started = Instant::now();
    let mut agent = agent_run(&dir, &out, &run, 1, &nobody, &key, &[]);
    let (status, stderr) = agent.finish(bound, "agent with a wrong endpoint");
    eprintln!("wrong endpoint: refused after {:?}", started.elapsed());
    assert_eq!(status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!("cannot connect to {nobody}")),
        "the error must name the endpoint: {stderr}"
    );
    assert!(!stderr.contains(".rs:"), "no source locations: {stderr}");

    // A coordinator on a port another process listens on.
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let busy = format!("tcp/{}", taken.local_addr().unwrap());
    let run = run_id("zbusy");
    let mut coordinator = coordinator_run(&dir, &out, &run, &busy, &key);
    let (status, stderr) = coordinator.finish(bound, "coordinator on a taken port");
    assert!(!status.success());
    assert!(
        stderr.contains(&format!("cannot listen on {busy}")) && stderr.contains("in use"),
        "the error must name the endpoint and the reason: {stderr}"
    );
    drop(taken);

    // Agents that write another wire version.
    let run = run_id("zwire");
    let (endpoint, port) = free_endpoint();
    let _guard = RunGuard(run.clone());
    let mut coordinator = coordinator_run(&dir, &out, &run, &endpoint, &key);
    wait_listening(&coordinator);
    let started = Instant::now();
    let mut agents: Vec<Proc> = IDS
        .iter()
        .map(|&id| {
            agent_run(
                &dir,
                &out,
                &run,
                id,
                &endpoint,
                &key,
                &["--wire-version", "99"],
            )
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
    assert_nothing_left_over_zenoh(&run, port, "after the wire version refusal");
}

/// Without a run key, or without `--connect`/`--listen`, a zenoh process is refused as bad
/// input (exit code 2) before it opens a session.
#[test]
fn a_zenoh_run_without_a_key_or_an_endpoint_is_refused() {
    let quad = scenario("quadratic-ring6");
    let out = scratch("znokey");
    let (endpoint, _) = free_endpoint();
    let mut run = Command::new(bin("coordinator"));
    run.arg("run")
        .arg("--scenario")
        .arg(&quad)
        .arg("--out")
        .arg(&out)
        .args([
            "--run",
            &run_id("znokey"),
            "--transport",
            "zenoh",
            "--listen",
            &endpoint,
        ])
        .env_remove("DPTCO_RUN_KEY");
    let o = run.output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("needs a run key") && stderr.contains("keygen"),
        "{stderr}"
    );

    let o = Command::new(bin("agent"))
        .args(["--id", "1", "--transport", "zenoh", "--scenario"])
        .arg(&quad)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("--connect"), "{stderr}");

    let bad_key = out.join("bad.key");
    std::fs::write(&bad_key, "not a key\n").unwrap();
    let o = launch(
        &quad,
        &scratch("znokey-launch"),
        &run_id("znokey"),
        &[
            "--transport",
            "zenoh",
            "--run-key",
            bad_key.to_str().unwrap(),
        ],
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("bad.key") && stderr.contains("hexadecimal"),
        "{stderr}"
    );
    assert!(
        !stderr.contains("[agent "),
        "no process may start: {stderr}"
    );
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
