//! The faults of RELIABILITY.md under the per-tick protocol (`--protocol per-tick`), at full
//! speed and paced in real time (`--pace realtime:0.1`): an agent killed with SIGKILL, an
//! agent stopped with SIGSTOP (a hang) and the coordinator killed stop the run within the
//! bounds of the per-stage protocol, naming the process at fault (not the agents that waited
//! for it), with whole, exact trajectory prefixes and nothing left in shared memory. Over
//! zenoh, a killed agent too. Real processes, real iceoryx2 and zenoh; one test at a time.

use dptco_tests::*;
use std::path::Path;
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// The liveness deadline of a killed process.
const LIVENESS: Duration = Duration::from_secs(2);
/// Upper bound for a run to reach a point or to end; not a speed requirement.
const LIMIT: Duration = Duration::from_secs(120);
/// The agent ids of the shipped six-agent scenarios.
const IDS: [u32; 6] = [1, 2, 3, 4, 5, 6];
/// A schedule long enough to catch the run in the middle.
const SLOW: [&str; 2] = ["--max-step", "0.002"];
/// The paces of every test: full speed, and a tenth of real time (the run then lasts about
/// ten seconds of wall time).
const PACES: [&str; 2] = ["asfast", "realtime:0.1"];

static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// The trajectory files of an output directory, in id order.
fn trajectories(out: &Path) -> Vec<String> {
    IDS.iter()
        .map(|id| std::fs::read_to_string(out.join(format!("agent-{id}.csv"))).unwrap())
        .collect()
}

/// Every agent's file of a stopped run ends with a whole line, is a prefix of the reference
/// and has a row for each completed tick (and possibly the tick in progress).
fn assert_whole_prefixes(out: &Path, reference: &[String], ticks: usize, what: &str) {
    for (text, (id, reference)) in trajectories(out).iter().zip(IDS.iter().zip(reference)) {
        assert!(
            text.ends_with('\n'),
            "{what}: agent {id}: half-written line"
        );
        assert!(
            reference.starts_with(text.as_str()),
            "{what}: agent {id}: not a prefix of the reference run"
        );
        let rows = text.lines().count() - 1;
        assert!(
            rows > ticks && rows <= ticks + 2,
            "{what}: agent {id}: {rows} rows for {ticks} completed ticks"
        );
    }
}

/// The launch flags of a per-tick run at `pace`, slow enough to be caught mid-run.
fn flags<'a>(pace: &'a str, more: &[&'a str]) -> Vec<&'a str> {
    let mut f = SLOW.to_vec();
    f.extend(["--protocol", "per-tick", "--pace", pace]);
    f.extend_from_slice(more);
    f
}

/// SIGKILL of agent 3 mid-run: the coordinator finds the dead node and stops the run within
/// 2 s naming agent 3 (`died`, not a deadline, and not one of the agents that waited for its
/// estimate); every other agent exits; trajectories are whole, exact prefixes; nothing is left.
#[test]
fn killed_agent_stops_a_per_tick_run_within_2_s_naming_it() {
    let _serial = serial();
    let quad = scenario("quadratic-ring6");
    let reference_dir = scratch("ptkill-reference");
    simulate(&quad, &reference_dir, &SLOW);
    let reference = trajectories(&reference_dir);
    for pace in PACES {
        let what = format!("pace {pace}");
        let out = scratch(&format!("ptkill-{}", pace.replace([':', '.'], "_")));
        let run = run_id("ptkill");
        let _guard = RunGuard(run.clone());
        let mut launcher = Proc::spawn(launch_command(&quad, &out, &run, &flags(pace, &[])));
        launcher.wait_for_rows(&out, 3, 300, LIMIT);
        let coordinator = coordinator_pid(&run);
        let others: Vec<i32> = [1, 2, 4, 5, 6]
            .iter()
            .map(|&id| agent_pid(&run, id))
            .collect();
        signal(agent_pid(&run, 3), libc::SIGKILL);
        let killed = Instant::now();
        assert!(
            wait_until(LIVENESS, || !alive(coordinator)),
            "{what}: the coordinator did not stop the run within 2 s"
        );
        eprintln!(
            "{what}: coordinator gone {:?} after the kill",
            killed.elapsed()
        );
        assert!(
            wait_until(LIMIT, || others.iter().all(|&p| !alive(p))),
            "{what}: the other agents did not exit"
        );
        let (status, stderr) = launcher.finish(LIMIT, "launcher");
        assert!(!status.success(), "{what}: the launcher must fail");
        assert!(
            stderr.contains("agent 3 died (its process is gone)"),
            "{what}: the error must name agent 3: {stderr}"
        );
        let s = summary(&out);
        assert_eq!(s["failure"]["agent"], 3, "{what}");
        assert_eq!(s["protocol"], "per-tick", "{what}");
        let ticks = s["ticks"].as_u64().unwrap() as usize;
        assert_whole_prefixes(&out, &reference, ticks, &what);
        assert_nothing_left(&run, &what);
    }
}

/// SIGSTOP of agent 4 with a stage deadline of 1 s: its neighbours wait for its estimate and
/// say so, the others wait for theirs, and the deadline names agent 4 alone as the one that
/// missed it; every other agent exits at the abort; once continued, agent 4 exits by itself;
/// nothing is left.
#[test]
fn stopped_agent_is_named_by_the_per_tick_deadline() {
    let _serial = serial();
    let dir = scenario_copy("quadratic-ring6", "ptstop");
    edit(
        &dir.join("scenario.toml"),
        "[end]",
        "[runtime]\nstage_timeout_ms = 1000\n\n[end]",
    );
    let reference_dir = scratch("ptstop-reference");
    simulate(&dir, &reference_dir, &SLOW);
    let reference = trajectories(&reference_dir);
    for pace in PACES {
        let what = format!("pace {pace}");
        let out = scratch(&format!("ptstop-{}", pace.replace([':', '.'], "_")));
        let run = run_id("ptstop");
        let _guard = RunGuard(run.clone());
        let mut launcher = Proc::spawn(launch_command(&dir, &out, &run, &flags(pace, &[])));
        launcher.wait_for_rows(&out, 4, 300, LIMIT);
        let coordinator = coordinator_pid(&run);
        let victim = agent_pid(&run, 4);
        let others: Vec<i32> = [1, 2, 3, 5, 6]
            .iter()
            .map(|&id| agent_pid(&run, id))
            .collect();
        signal(victim, libc::SIGSTOP);
        assert!(
            wait_until(LIMIT, || !alive(coordinator)),
            "{what}: the deadline did not stop the run"
        );
        assert!(
            wait_until(LIMIT, || others.iter().all(|&p| !alive(p))),
            "{what}: the other agents did not exit"
        );
        assert!(
            alive(victim),
            "{what}: the stopped agent is gone before SIGCONT"
        );
        signal(victim, libc::SIGCONT);
        assert!(
            wait_until(LIMIT, || !alive(victim)),
            "{what}: agent 4 still alive after SIGCONT"
        );
        let (status, stderr) = launcher.finish(LIMIT, "launcher");
        assert!(!status.success(), "{what}: the launcher must fail");
        assert!(
            stderr.contains("agent 4 missed the stage deadline"),
            "{what}: the error must name agent 4 alone: {stderr}"
        );
        assert!(
            stderr.contains("[agent 4] agent 4: error: waiting for the")
                && stderr.contains("was aborted by the coordinator"),
            "{what}: agent 4 must exit by itself at the abort once continued: {stderr}"
        );
        let s = summary(&out);
        assert_eq!(s["failure"]["agent"], 4, "{what}");
        let ticks = s["ticks"].as_u64().unwrap() as usize;
        assert_whole_prefixes(&out, &reference, ticks, &what);
        assert_nothing_left(&run, &what);
    }
}

/// SIGKILL of the coordinator under the launcher: every agent exits within 2 s naming the
/// coordinator, the launcher fails naming it, and its cleanup leaves nothing.
#[test]
fn killed_coordinator_ends_a_per_tick_run_within_2_s() {
    let _serial = serial();
    let quad = scenario("quadratic-ring6");
    for pace in PACES {
        let what = format!("pace {pace}");
        let out = scratch(&format!("ptckill-{}", pace.replace([':', '.'], "_")));
        let run = run_id("ptckill");
        let _guard = RunGuard(run.clone());
        let mut launcher = Proc::spawn(launch_command(&quad, &out, &run, &flags(pace, &[])));
        launcher.wait_for_rows(&out, 1, 300, LIMIT);
        let agents: Vec<i32> = IDS.iter().map(|&id| agent_pid(&run, id)).collect();
        signal(coordinator_pid(&run), libc::SIGKILL);
        assert!(
            wait_until(LIVENESS, || agents.iter().all(|&p| !alive(p))),
            "{what}: agents still running 2 s after the coordinator was killed"
        );
        let (status, stderr) = launcher.finish(LIMIT, "launcher");
        assert!(!status.success(), "{what}");
        assert!(
            stderr.contains("coordinator failed (signal: 9 (SIGKILL))"),
            "{what}: the launcher must name the coordinator: {stderr}"
        );
        for id in IDS {
            assert!(
                stderr.contains(&format!("[agent {id}] agent {id}: error: waiting for the"))
                    && stderr.contains(&format!("coordinator of run \"{run}\" is")),
                "{what}: agent {id} must name the coordinator: {stderr}"
            );
        }
        assert_nothing_left(&run, &what);
    }
}

/// Over zenoh on loopback, SIGKILL of agent 3: its token goes, the coordinator stops the run
/// within 2 s naming agent 3 (not a neighbour that waited for it), nothing is left.
#[test]
fn killed_agent_stops_a_per_tick_zenoh_run_within_2_s_naming_it() {
    let _serial = serial();
    let quad = scenario("quadratic-ring6");
    for pace in PACES {
        let what = format!("pace {pace}");
        let out = scratch(&format!("ptzkill-{}", pace.replace([':', '.'], "_")));
        let run = run_id("ptzkill");
        let _guard = RunGuard(run.clone());
        let mut launcher = Proc::spawn(launch_command(
            &quad,
            &out,
            &run,
            &flags(pace, &["--transport", "zenoh"]),
        ));
        launcher.wait_for_rows(&out, 3, 300, LIMIT);
        let coordinator = coordinator_pid(&run);
        signal(agent_pid(&run, 3), libc::SIGKILL);
        let killed = Instant::now();
        assert!(
            wait_until(LIVENESS, || !alive(coordinator)),
            "{what}: the coordinator did not stop the run within 2 s"
        );
        eprintln!(
            "{what}: coordinator gone {:?} after the kill",
            killed.elapsed()
        );
        let (status, stderr) = launcher.finish(LIMIT, "launcher");
        assert!(!status.success(), "{what}");
        assert!(
            stderr.contains("agent 3 left the run"),
            "{what}: the error must name agent 3: {stderr}"
        );
        let s = summary(&out);
        assert_eq!(s["failure"]["agent"], 3, "{what}");
        assert_eq!(s["transport"], "zenoh", "{what}");
        assert_nothing_left(&run, &what);
    }
}
