//! Runs over zenoh across three emulated hosts (network namespaces A, B, C joined by veth
//! pairs, see `dptco_tests::netns`): the coordinator and agents 1-2 in A, agents 3-4 in B,
//! agents 5-6 in C, each a real process started with `ip netns exec`, every message on a real
//! TCP connection through a veth link.
//!
//! | what | test |
//! |---|---|
//! | Example 1, Example 2, `quadratic-ring6`: every trajectory equals `coordinator simulate` byte for byte, `coordinator summarize` completes the summary | `*_across_three_hosts_equals_simulate` |
//! | B's link taken down mid-run: the coordinator names agent 3 or 4 and stops the run, the agents in A and C exit aborted, the agents in B exit naming the coordinator, every process within the lease + 5 s | `partition_of_host_b_is_detected_named_and_stops_every_process` |
//! | the same during Example 1 paced at 0.05 with the default lease, B cut off on the coordinator's side, on the agents' side, or silently (frames lost, links up) | `a_paced_run_cut_off_*` |
//!
//! Every test also checks that nothing of the run is left (no process, no iceoryx2 file or
//! shared memory: a zenoh run must not touch them), that no line of zenoh's own (its log
//! targets, its source paths) reaches any process's output, and that its namespaces are gone. The
//! tests need root; without it they fail with a message saying so. They run one at a time
//! ([`serial`]): the liveness bound of the partition test should not depend on what else runs.

use dptco_tests::netns::{keygen, Cut, Host, Hosts, NetRun};
use dptco_tests::*;
use std::path::Path;
use std::time::{Duration, Instant};

/// The lease of the unpaced partition test's scenario copy (`[runtime] zenoh_lease_ms`).
const LEASE: Duration = Duration::from_millis(1000);
/// The lease of the paced partition tests: `zenoh_lease_ms`'s default, written out.
const DEFAULT_LEASE: Duration = Duration::from_millis(2000);
/// The liveness bound of a partition past the lease: every process exits within the lease +
/// 5 s of the cut, as RELIABILITY.md states.
const AFTER_LEASE: Duration = Duration::from_secs(5);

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
    assert_no_zenoh_lines(&coordinator, &format!("{name}: coordinator"));
    for (i, a) in agents.iter_mut().enumerate() {
        let (status, stderr) = a.finish(LIMIT, &format!("agent {}", IDS[i]));
        assert!(
            status.success(),
            "{name}: agent {} failed: {stderr}",
            IDS[i]
        );
        assert_no_zenoh_lines(a, &format!("{name}: agent {}", IDS[i]));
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

/// Nothing that `p` wrote (stdout and stderr) is a line of zenoh's own.
fn assert_no_zenoh_lines(p: &Proc, name: &str) {
    let lines = zenoh_internal_lines(&format!("{}{}", p.stdout(), p.stderr()));
    assert!(
        lines.is_empty(),
        "{name}: zenoh's own lines reached the output: {lines:#?}"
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

/// A partition of host B: what is cut, how and when.
struct Partition {
    /// Names the test's files and namespaces.
    label: &'static str,
    /// The shipped scenario, copied with `lease` and a 30 s stage deadline.
    scenario: &'static str,
    /// `[runtime] zenoh_lease_ms`.
    lease: Duration,
    /// Flags of every process.
    flags: &'static [&'static str],
    /// How B is cut off.
    cut: Cut,
    /// The cut comes once every agent has written more rows than this.
    rows: usize,
}

/// Runs `p`: host B cut off mid-run. With a 30 s stage deadline, the lease is what fires: the
/// coordinator names agent 3 or 4 ("left the run"), records it in summary.json and exits
/// non-zero; the agents in A and C exit with the coordinator's abort; the agents in B, cut
/// off, exit naming the coordinator once their lease expires. Every process exits within the
/// lease + 5 s of the cut, none writes a line of zenoh's own, nothing of the run remains, and
/// the namespaces are removed.
fn partition(p: &Partition) {
    let _serial = serial();
    let hosts = Hosts::new(p.label);
    let label = format!("hosts3-{}", p.label);
    let dir = scenario_copy(p.scenario, &label);
    edit(
        &dir.join("scenario.toml"),
        "[end]",
        &format!(
            "[runtime]\nzenoh_lease_ms = {}\nstage_timeout_ms = 30000\n\n[end]",
            p.lease.as_millis()
        ),
    );
    let out = scratch(&label);
    let key = keygen(&scratch(&format!("{label}-key")));
    let run = run_id("h3part");
    let _guard = RunGuard(run.clone());
    let net = NetRun {
        hosts: &hosts,
        scenario: &dir,
        out: &out,
        run: &run,
        key: &key,
        extra: p.flags,
    };
    let (mut coordinator, mut agents) = net.spawn_all(6);
    assert!(
        wait_until(LIMIT, || IDS
            .iter()
            .all(|&id| rows_written(&out, id) > p.rows)),
        "the run did not start: {}",
        coordinator.stderr()
    );
    assert!(
        coordinator.wait_for(Duration::ZERO).is_none(),
        "the coordinator ended before the cut: {}",
        coordinator.stderr()
    );

    hosts.cut(Host::B, p.cut);
    let cut = Instant::now();
    let bound = p.lease + AFTER_LEASE;
    let mut all: Vec<&mut Proc> = std::iter::once(&mut coordinator)
        .chain(agents.iter_mut())
        .collect();
    let exits = exit_times(&mut all, cut, cut + bound);
    let names: Vec<String> = std::iter::once("coordinator".to_string())
        .chain(IDS.iter().map(|id| format!("agent {id}")))
        .collect();
    for (name, (proc, exit)) in names.iter().zip(all.iter().zip(&exits)) {
        assert!(
            exit.is_some(),
            "{}: {name} still running {bound:?} after the cut ({:?}, lease {:?}): {}",
            p.label,
            p.cut,
            p.lease,
            proc.stderr()
        );
    }
    check_how_each_process_exited(&mut coordinator, &mut agents, &run);
    for (name, proc) in names
        .iter()
        .zip(std::iter::once(&coordinator).chain(&agents))
    {
        assert_no_zenoh_lines(proc, &format!("{}: {name}", p.label));
    }
    let seen: Vec<String> = names
        .iter()
        .zip(&exits)
        .map(|(name, t)| format!("{name} {:.2} s", t.unwrap().as_secs_f64()))
        .collect();
    eprintln!("{}: exits after the cut: {}", p.label, seen.join(", "));

    check_the_summary_names_agent_3_or_4(&out);
    assert_whole_lines(&out);
    assert_nothing_left(&run, &format!("after the partition ({})", p.label));
    let namespaces = hosts.names().to_vec();
    hosts.remove();
    assert_no_namespace(&namespaces);
}

/// Host B's link taken down on the hub's side mid-run, in a run as fast as it goes, with a
/// 1 s lease.
#[test]
fn partition_of_host_b_is_detected_named_and_stops_every_process() {
    partition(&Partition {
        label: "part",
        scenario: "quadratic-ring6",
        lease: LEASE,
        // Long enough (about 400,000 ticks) that the cut always comes mid-run.
        flags: &["--max-step", "0.0005"],
        cut: Cut::HubEnd,
        rows: 200,
    });
}

/// Example 1 paced at 0.05 (a 20 s run) with the default lease, B cut off by `cut` a few
/// ticks in.
fn paced_partition(label: &'static str, cut: Cut) {
    partition(&Partition {
        label,
        scenario: "paper-example1",
        lease: DEFAULT_LEASE,
        flags: &["--pace", "realtime:0.05"],
        cut,
        rows: 3,
    });
}

/// B's link taken down in A, on the coordinator's side, during a paced run. (Before zenoh's
/// links were made to close without lingering, the coordinator exited about 10 s after the
/// lease.)
#[test]
fn a_paced_run_cut_off_on_the_coordinator_s_side_stops_every_process_within_the_lease_and_5_s() {
    paced_partition("pacedhub", Cut::HubEnd);
}

/// B's link taken down in B, on the agents' side, during a paced run.
#[test]
fn a_paced_run_cut_off_on_the_agents_side_stops_every_process_within_the_lease_and_5_s() {
    paced_partition("pacedhost", Cut::HostEnd);
}

/// Every frame between A and B lost without an answer, both links up, during a paced run.
/// (Before a member's attempt to reopen its link was bounded, the agents of B exited about
/// 10 s after the lease: closing their session waited for zenoh's attempt to reconnect.)
#[test]
fn a_paced_run_cut_off_silently_stops_every_process_within_the_lease_and_5_s() {
    paced_partition("pacedsilent", Cut::Silent);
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
