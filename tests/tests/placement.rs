//! `coordinator launch --placement` and `--scheduling` reach every process of a run: each child
//! starts on the cores and under the kernel policy asked for, as `/proc` shows while it runs.
//! The default, `auto`, is decided by a handoff probe that the launch logs and records in
//! `summary.json`.

use dptco_tests::*;
use std::path::PathBuf;
use std::time::Duration;

const SCHED_OTHER: i32 = 0;
const SCHED_BATCH: i32 = 3;

/// The cores in a `/proc/<pid>/status` `Cpus_allowed_list` value such as `0-1,3`.
fn parse_cpu_list(list: &str) -> Vec<usize> {
    let mut cpus = Vec::new();
    for part in list.trim().split(',').filter(|p| !p.is_empty()) {
        match part.split_once('-') {
            Some((a, b)) => cpus.extend(a.parse::<usize>().unwrap()..=b.parse::<usize>().unwrap()),
            None => cpus.push(part.parse().unwrap()),
        }
    }
    cpus
}

/// Cores a process may run on.
fn cpus_of(pid: &str) -> Vec<usize> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let line = status
        .lines()
        .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
        .unwrap();
    parse_cpu_list(line)
}

/// Scheduling policy of a process (field 41 of `/proc/<pid>/stat`).
fn policy_of(pid: i32) -> i32 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
    let after_name = stat.rsplit_once(')').unwrap().1;
    after_name
        .split_whitespace()
        .nth(38)
        .unwrap()
        .parse()
        .unwrap()
}

/// The coordinator process of a run, then its agents in the order of their ids.
fn run_children(run: &str) -> Vec<i32> {
    let coordinator = pids_with(&["run", "--run", run]);
    let mut agents: Vec<(u32, i32)> = pids_with(&["--id", "--run", run])
        .into_iter()
        .filter_map(|pid| {
            let raw = std::fs::read(format!("/proc/{pid}/cmdline")).ok()?;
            let args: Vec<String> = raw
                .split(|b| *b == 0)
                .map(|a| String::from_utf8_lossy(a).into_owned())
                .collect();
            let at = args.iter().position(|a| a == "--id")?;
            Some((args.get(at + 1)?.parse().ok()?, pid))
        })
        .collect();
    agents.sort();
    coordinator
        .into_iter()
        .chain(agents.into_iter().map(|(_, pid)| pid))
        .filter(|&pid| alive(pid))
        .collect()
}

/// Starts a long run with `extra`, waits until its seven processes exist, returns what
/// `/proc` says of each (policy, cores) and the launcher's log, then interrupts the launcher
/// and checks that nothing of the run remains.
fn observe(label: &str, extra: &[&str]) -> (Vec<(i32, Vec<usize>)>, String) {
    let run = run_id(label);
    let out: PathBuf = scratch(label);
    let mut args = vec!["--max-step", "0.002"];
    args.extend_from_slice(extra);
    let launcher = spawn_launch(&scenario("quadratic-ring6"), &out, &run, &args);
    let mut seen = Vec::new();
    let started = wait_until(Duration::from_secs(30), || {
        let pids = run_children(&run);
        if pids.len() == 7 {
            seen = pids
                .iter()
                .map(|&pid| (policy_of(pid), cpus_of(&pid.to_string())))
                .collect();
            true
        } else {
            false
        }
    });
    signal(launcher.id() as i32, libc::SIGINT);
    let output = launcher.wait_with_output().unwrap();
    let status = output.status;
    assert!(
        started,
        "{label}: the run's seven processes never all appeared"
    );
    assert!(
        !status.success(),
        "{label}: an interrupted run reported success"
    );
    assert_eq!(
        shm_entries(&run),
        Vec::<String>::new(),
        "{label}: shared memory left"
    );
    assert_eq!(
        dptco_iox::leftover_files(&run),
        Vec::<PathBuf>::new(),
        "{label}: files left"
    );
    (seen, String::from_utf8_lossy(&output.stderr).into_owned())
}

/// The placement the launcher's log says `auto` chose (`placement auto: handoff probe,
/// <placement> chosen`).
fn auto_choice_in(log: &str) -> Option<String> {
    log.lines().find_map(|l| {
        let (_, rest) = l.split_once("placement auto: handoff probe, ")?;
        Some(rest.split_whitespace().next()?.to_owned())
    })
}

#[test]
fn launch_puts_every_process_on_the_cores_and_policy_asked_for() {
    let allowed = cpus_of("self");

    // One core, SCHED_BATCH (the default policy).
    let (one, _) = observe("placement-one-core", &["--placement", "one-core"]);
    let core = &one[0].1;
    assert_eq!(core.len(), 1, "the coordinator is not pinned: {core:?}");
    assert!(allowed.contains(&core[0]));
    for (i, (policy, cpus)) in one.iter().enumerate() {
        assert_eq!(*policy, SCHED_BATCH, "process {i} of the run");
        assert_eq!(cpus, core, "process {i} is not on the run's core");
    }

    // The default, auto: the processes are where the logged choice puts them.
    let (default, log) = observe("placement-default", &[]);
    let chosen = if allowed.len() >= 2 {
        auto_choice_in(&log).unwrap_or_else(|| panic!("no probe in the launch's log: {log}"))
    } else {
        "one-core".to_owned()
    };
    for (i, (policy, cpus)) in default.iter().enumerate() {
        assert_eq!(*policy, SCHED_BATCH, "process {i} of the run");
        match chosen.as_str() {
            "one-core" => assert_eq!(cpus, &default[0].1, "process {i}: {chosen}"),
            "spread" => assert_eq!(cpus.len(), 1, "process {i}: {chosen}"),
            "scheduler" => assert_eq!(cpus, &allowed, "process {i}: {chosen}"),
            other => panic!("unknown placement {other:?} in the log: {log}"),
        }
    }

    // Spread over the cores, kernel default policy: process k on core k mod cores.
    let (spread, _) = observe(
        "placement-spread",
        &["--placement", "spread", "--scheduling", "normal"],
    );
    for (i, (policy, cpus)) in spread.iter().enumerate() {
        assert_eq!(*policy, SCHED_OTHER, "process {i} of the run");
        assert_eq!(cpus.len(), 1, "process {i} is not pinned: {cpus:?}");
    }
    if allowed.len() >= 2 {
        for pair in spread.windows(2) {
            assert_ne!(pair[0].1, pair[1].1, "consecutive processes share a core");
        }
    }

    // Left to the scheduler: every allowed core.
    let (free, _) = observe("placement-scheduler", &["--placement", "scheduler"]);
    for (i, (policy, cpus)) in free.iter().enumerate() {
        assert_eq!(*policy, SCHED_BATCH, "process {i} of the run");
        assert_eq!(cpus, &allowed, "process {i} was pinned");
    }
}

#[test]
fn a_launch_records_its_placement_and_the_probe_that_chose_it() {
    let allowed = cpus_of("self");
    let sc = scenario("quadratic-ring6");

    // The default: auto, decided by the probe (two cores or more).
    let out = scratch("placement-record-auto");
    let o = launch(&sc, &out, &run_id("placerec"), &["--quiet"]);
    let log = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{log}");
    let placed = &summary(&out)["placement"];
    assert_eq!(placed["requested"], "auto", "{placed}");
    let resolved = placed["resolved"].as_str().unwrap().to_owned();
    assert!(
        ["one-core", "spread", "scheduler"].contains(&resolved.as_str()),
        "{placed}"
    );
    if allowed.len() >= 2 {
        for key in ["probe_same_core_us", "probe_cross_core_us"] {
            let us = placed[key].as_f64().unwrap_or(f64::NAN);
            assert!(us.is_finite() && us > 0.0, "{key}: {placed}");
        }
        // The log names the two costs and the same choice.
        assert_eq!(
            auto_choice_in(&log).as_deref(),
            Some(resolved.as_str()),
            "{log}"
        );
        let line = log
            .lines()
            .find(|l| l.contains("placement auto: handoff probe"))
            .unwrap();
        assert!(
            line.contains("same_core_us") && line.contains("cross_core_us"),
            "{line}"
        );
    } else {
        assert_eq!(resolved, "one-core", "{placed}");
        assert!(placed["probe_same_core_us"].is_null(), "{placed}");
    }
    // The analysis keeps the record's other keys.
    assert!(summary(&out)["max_varpi_error"].is_number());

    // A placement asked for is used as it is, and nothing is probed.
    let out = scratch("placement-record-spread");
    let o = launch(
        &sc,
        &out,
        &run_id("placerec"),
        &["--quiet", "--placement", "spread"],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let placed = &summary(&out)["placement"];
    assert_eq!(placed["requested"], "spread", "{placed}");
    assert_eq!(placed["resolved"], "spread", "{placed}");
    assert!(placed["probe_same_core_us"].is_null(), "{placed}");
    assert!(placed["probe_cross_core_us"].is_null(), "{placed}");
}
