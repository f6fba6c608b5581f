//! Runs over zenoh across three emulated hosts (network namespaces A, B, C joined by veth
//! pairs, see `dptco_tests::netns`): the coordinator and agents 1-2 in A, agents 3-4 in B,
//! agents 5-6 in C, each a real process started with `ip netns exec`, every message on a real
//! TCP connection through a veth link.
//!
//! | what | test |
//! |---|---|
//! | Example 1, Example 2, `quadratic-ring6`: every trajectory equals `coordinator simulate` byte for byte, `coordinator summarize` completes the summary | `*_across_three_hosts_equals_simulate` |
//! | B's link taken down mid-run: the coordinator names agent 3 or 4 and stops the run, the agents in A and C exit aborted, the agents in B exit naming the coordinator, every process within the lease + 5 s | `partition_of_host_b_is_detected_named_and_stops_every_process` |
//!
//! Every test also checks that nothing of the run is left (no process, no iceoryx2 file or
//! shared memory: a zenoh run must not touch them) and that its namespaces are gone. The
//! tests need root; without it they fail with a message saying so. They run one at a time
//! ([`serial`]): the liveness bound of the partition test should not depend on what else runs.

use dptco_tests::netns::{keygen, Host, Hosts, NetRun};
use dptco_tests::*;
use std::path::Path;
use std::time::{Duration, Instant};

/// The lease of the partition test's scenario copy (`[runtime] zenoh_lease_ms`).
const LEASE: Duration = Duration::from_millis(1000);
/// The partition test's liveness bound: every process exits within this after the cut.
const PARTITION_BOUND: Duration = Duration::from_secs(6);

/// Runs `scenario` over zenoh across three hosts with `extra` flags and checks every
/// trajectory against `coordinator simulate` with the same flags, byte for byte; then
/// `coordinator summarize` must succeed and agree with the run's record.
fn across_three_hosts_equals_simulate(name: &str, extra: &[&str]) {
    let _serial = serial();
    let hosts = Hosts::new("eq");
    let scenario = scenario(name);
    let reference = scratch(&format!("hosts3-{name}-simulate"));
    simulate(&scenario, &reference, extra);

    let out = scratch(&format!("hosts3-{name}"));
    let key = keygen(&scratch(&format!("hosts3-{name}-key")));
    let run = run_id("h3");
    let _guard = RunGuard(run.clone());
    let net = NetRun {
        hosts: &hosts,
        scenario: &scenario,
        out: &out,
        run: &run,
        key: &key,
        extra,
    };
    let started = Instant::now();
    let (mut coordinator, mut agents) = net.spawn_all(6);
    let (status, stderr) = coordinator.finish(LIMIT, "coordinator");
    assert!(status.success(), "{name}: the coordinator failed: {stderr}");
    assert!(
        stderr.contains("run complete"),
        "{name}: no completion line: {stderr}"
    );
    for (i, a) in agents.iter_mut().enumerate() {
        let (status, stderr) = a.finish(LIMIT, &format!("agent {}", IDS[i]));
        assert!(
            status.success(),
            "{name}: agent {} failed: {stderr}",
            IDS[i]
        );
    }
    eprintln!(
        "{name}: the run across three hosts took {:?}",
        started.elapsed()
    );
    check_the_run_equals_simulate(name, &out, &reference);
    check_summarize_completes_the_summary(name, &scenario, &out, &reference, extra);

    assert_nothing_left(&run, name);
    let namespaces = hosts.names().to_vec();
    hosts.remove();
    assert_no_namespace(&namespaces);
}

/// Checks that every trajectory file of the run in `out` equals the one of `coordinator
/// simulate` in `reference`, byte for byte, and that the run's record has the same ticks.
fn check_the_run_equals_simulate(name: &str, out: &Path, reference: &Path) {
    for id in IDS {
        let file = format!("agent-{id}.csv");
        let got = std::fs::read(out.join(&file)).expect("trajectory of the run");
        let want = std::fs::read(reference.join(&file)).expect("trajectory of simulate");
        assert!(
            got == want,
            "{name}: {file} differs from the in-process simulation ({} bytes against {})",
            got.len(),
            want.len()
        );
    }
    let record = summary(out);
    assert!(record["failure"].is_null(), "{name}: {record}");
    assert_eq!(
        record["ticks"],
        summary(reference)["ticks"],
        "{name}: ticks"
    );
}

/// Checks that `coordinator summarize` on the run in `out` succeeds, prints the results table
/// and completes the summary with simulate's `z*` and `varpi` error.
fn check_summarize_completes_the_summary(
    name: &str,
    scenario: &Path,
    out: &Path,
    reference: &Path,
    extra: &[&str],
) {
    let mut args = vec![
        "summarize",
        "--scenario",
        scenario.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = dptco_tests::coordinator(&args);
    assert!(
        o.status.success(),
        "{name}: coordinator summarize failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(table.contains("z* = "), "{name}: no results table: {table}");
    let completed = summary(out);
    let simulated = summary(reference);
    assert_eq!(
        completed["z_star"], simulated["z_star"],
        "{name}: summarize's z* differs from simulate's"
    );
    assert_eq!(
        completed["max_varpi_error"], simulated["max_varpi_error"],
        "{name}: summarize's varpi error differs from simulate's"
    );
}

/// None of `names` is a network namespace any more.
fn assert_no_namespace(names: &[String]) {
    let left = dptco_tests::netns::namespaces();
    for n in names {
        assert!(!left.contains(n), "namespace {n} is left");
    }
}

#[test]
fn example1_across_three_hosts_equals_simulate() {
    across_three_hosts_equals_simulate("paper-example1", &[]);
}

#[test]
fn example2_across_three_hosts_equals_simulate() {
    // The full run (24,500 rounds) takes about 30 s here; eps = 1e-2 keeps 7,200 of them.
    across_three_hosts_equals_simulate("paper-example2", &["--eps", "1e-2"]);
}

#[test]
fn quadratic_ring6_across_three_hosts_equals_simulate() {
    across_three_hosts_equals_simulate("quadratic-ring6", &[]);
}

/// Waits, polling every 10 ms, until every one of `procs` has exited or `deadline` passes;
/// returns when each exit was first seen, after `since` (`None`: still running).
fn exit_times(procs: &mut [&mut Proc], since: Instant, deadline: Instant) -> Vec<Option<Duration>> {
    let mut seen = vec![None; procs.len()];
    loop {
        for (p, t) in procs.iter_mut().zip(seen.iter_mut()) {
            if t.is_none() && p.wait_for(Duration::ZERO).is_some() {
                *t = Some(since.elapsed());
            }
        }
        if seen.iter().all(Option::is_some) || Instant::now() >= deadline {
            return seen;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Whether every agent trajectory file of `out` ends with a whole line.
fn assert_whole_lines(out: &Path) {
    for id in IDS {
        let text = std::fs::read_to_string(out.join(format!("agent-{id}.csv"))).unwrap();
        assert!(text.ends_with('\n'), "agent {id}: half-written last line");
    }
}

/// Host B's link taken down on the hub's side mid-run (a partition). With a 1 s lease and a
/// 30 s stage deadline, the lease is what fires: the coordinator names agent 3 or 4 ("left
/// the run"), records it in summary.json and exits non-zero; the agents in A and C exit
/// with the coordinator's abort; the agents in B, cut off, exit naming the coordinator once
/// their lease expires. Every process exits within the lease + 5 s of the cut, nothing of the
/// run remains, and the namespaces are removed.
#[test]
fn partition_of_host_b_is_detected_named_and_stops_every_process() {
    let _serial = serial();
    let hosts = Hosts::new("part");
    let dir = scenario_copy("quadratic-ring6", "hosts3-partition");
    edit(
        &dir.join("scenario.toml"),
        "[end]",
        &format!(
            "[runtime]\nzenoh_lease_ms = {}\nstage_timeout_ms = 30000\n\n[end]",
            LEASE.as_millis()
        ),
    );
    // Long enough (about 400,000 ticks) that the cut always comes mid-run.
    let slow = ["--max-step", "0.0005"];
    let out = scratch("hosts3-partition");
    let key = keygen(&scratch("hosts3-partition-key"));
    let run = run_id("h3part");
    let _guard = RunGuard(run.clone());
    let net = NetRun {
        hosts: &hosts,
        scenario: &dir,
        out: &out,
        run: &run,
        key: &key,
        extra: &slow,
    };
    let (mut coordinator, mut agents) = net.spawn_all(6);
    assert!(
        wait_until(LIMIT, || IDS.iter().all(|&id| rows_written(&out, id) > 200)),
        "the run did not start: {}",
        coordinator.stderr()
    );
    assert!(
        coordinator.wait_for(Duration::ZERO).is_none(),
        "the coordinator ended before the cut: {}",
        coordinator.stderr()
    );

    hosts.cut(Host::B);
    let cut = Instant::now();
    let mut all: Vec<&mut Proc> = std::iter::once(&mut coordinator)
        .chain(agents.iter_mut())
        .collect();
    let exits = exit_times(&mut all, cut, cut + PARTITION_BOUND);
    let names: Vec<String> = std::iter::once("coordinator".to_string())
        .chain(IDS.iter().map(|id| format!("agent {id}")))
        .collect();
    for (name, (p, exit)) in names.iter().zip(all.iter().zip(&exits)) {
        assert!(
            exit.is_some(),
            "{name} still running {PARTITION_BOUND:?} after the cut (lease {LEASE:?}): {}",
            p.stderr()
        );
    }
    check_how_each_process_exited(&mut coordinator, &mut agents, &run);
    let seen: Vec<String> = names
        .iter()
        .zip(&exits)
        .map(|(name, t)| format!("{name} {:.2} s", t.unwrap().as_secs_f64()))
        .collect();
    eprintln!("partition: exits after the cut: {}", seen.join(", "));

    check_the_summary_names_agent_3_or_4(&out);
    assert_whole_lines(&out);
    assert_nothing_left(&run, "after the partition");
    let namespaces = hosts.names().to_vec();
    hosts.remove();
    assert_no_namespace(&namespaces);
}

/// After the cut of host B: the coordinator failed naming agent 3 or 4 (the lease fired, not
/// the stage deadline), the agents in B failed naming the coordinator of `run`, the others
/// with the coordinator's abort.
fn check_how_each_process_exited(coordinator: &mut Proc, agents: &mut [Proc], run: &str) {
    let (status, stderr) = coordinator.finish(Duration::ZERO, "coordinator");
    assert!(
        !status.success(),
        "the coordinator must fail after the partition: {stderr}"
    );
    assert!(
        stderr.contains("agent 3 left the run") || stderr.contains("agent 4 left the run"),
        "the coordinator must name agent 3 or 4: {stderr}"
    );
    assert!(
        !stderr.contains("stage deadline"),
        "the lease, not the stage deadline, must fire: {stderr}"
    );
    for (i, a) in agents.iter_mut().enumerate() {
        let id = IDS[i];
        let (status, stderr) = a.finish(Duration::ZERO, &format!("agent {id}"));
        assert!(
            !status.success(),
            "agent {id} must fail after the partition: {stderr}"
        );
        match Host::of_agent(id, 6) {
            Host::B => assert!(
                stderr.contains(&format!("the coordinator of run \"{run}\" left")),
                "agent {id}, cut off in B, must name the coordinator: {stderr}"
            ),
            _ => assert!(
                stderr.contains("aborted by the coordinator"),
                "agent {id} must exit with the coordinator's abort: {stderr}"
            ),
        }
    }
}

/// summary.json of the partitioned run in `out` names agent 3 or 4, says it left, and
/// records at least one completed tick.
fn check_the_summary_names_agent_3_or_4(out: &Path) {
    let s = summary(out);
    let victim = s["failure"]["agent"].as_u64();
    assert!(
        matches!(victim, Some(3) | Some(4)),
        "summary.json must name agent 3 or 4: {}",
        s["failure"]
    );
    let message = s["failure"]["message"].as_str().unwrap_or("");
    assert!(
        message.contains("left the run"),
        "summary.json's failure must say the agent left: {message}"
    );
    assert!(s["ticks"].as_u64().unwrap() > 0, "no tick was completed");
}
