//! Fault survival (`launch --restarts`, RELIABILITY.md): a process killed (SIGKILL) or hung
//! (SIGSTOP) mid-run, and the run still completes with exit 0, every `agent-*.csv`
//! byte-identical to an undisturbed run's, the recovery in `summary.json`'s `restarts`, and
//! nothing left behind. Checkpoints every [`EVERY`] ticks, so that a recovery rolls real ticks
//! back. Kill points are drawn from a printed seed (`DPTCO_RECOVERY_SEED` replays them).

use super::matrix::{seed, Rng};
use dptco_tests::*;
use serde_json::Value;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Checkpoint spacing of these runs, in ticks.
const EVERY: &str = "40";
/// The generous bound on a run that should complete (a broken one fails, never hangs).
const LIMIT: Duration = Duration::from_secs(240);

/// Who is hit, and how.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Victim {
    /// SIGKILL of agent `.0`.
    AgentKilled(u32),
    /// SIGSTOP of agent `.0` (a hang: its stage deadline names it).
    AgentStopped(u32),
    /// SIGKILL of the coordinator.
    CoordinatorKilled,
}

impl Victim {
    fn pid(self, run: &str) -> i32 {
        match self {
            Victim::AgentKilled(id) | Victim::AgentStopped(id) => agent_pid(run, id),
            Victim::CoordinatorKilled => coordinator_pid(run),
        }
    }

    fn signal(self) -> i32 {
        match self {
            Victim::AgentStopped(_) => libc::SIGSTOP,
            _ => libc::SIGKILL,
        }
    }

    /// The process `summary.json`'s `restarts` names.
    fn process(self) -> String {
        match self {
            Victim::AgentKilled(id) | Victim::AgentStopped(id) => format!("agent {id}"),
            Victim::CoordinatorKilled => "coordinator".into(),
        }
    }
}

/// One kill point.
#[derive(Debug, Clone)]
struct Case {
    /// Scenario directory (a copy with a short stage deadline).
    scenario: PathBuf,
    /// Its name, for messages and the reference.
    name: &'static str,
    zenoh: bool,
    protocol: &'static str,
    victims: Vec<(Victim, usize)>,
}

/// The scenarios of these tests: Example 1, Example 2 and a data scenario, each with a
/// 1 s stage deadline (a hang is found in a second) and a 1 s zenoh lease.
fn scenarios() -> Vec<(&'static str, PathBuf)> {
    ["paper-example1", "paper-example2", "breast-cancer-ring6"]
        .into_iter()
        .map(|name| {
            let dir = scenario_copy(name, &format!("recovery-{name}"));
            edit(
                &dir.join("scenario.toml"),
                "[end]",
                "[runtime]\nstage_timeout_ms = 1000\nzenoh_lease_ms = 1000\n\n[end]",
            );
            (name, dir)
        })
        .collect()
}

/// The trajectory files of `out`, by name, as bytes.
fn files(out: &Path) -> HashMap<String, Vec<u8>> {
    let mut map = HashMap::new();
    for entry in std::fs::read_dir(out).unwrap().flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if name.starts_with("agent-") && name.ends_with(".csv") {
            map.insert(name, std::fs::read(entry.path()).unwrap());
        }
    }
    map
}

/// `launch` of `case` with `extra` flags (the transport, protocol and checkpoints first).
fn spawn(case: &Case, out: &Path, run: &str, link: &Link, extra: &[&str]) -> Proc {
    let mut flags = vec!["--protocol", case.protocol, "--checkpoint-every", EVERY];
    if let Link::Zenoh { endpoint, .. } = link {
        flags.extend(["--transport", "zenoh", "--listen", endpoint.as_str()]);
    }
    flags.extend_from_slice(extra);
    Proc::spawn(launch_command(&case.scenario, out, run, &flags))
}

/// An undisturbed launch of `scenario` over iceoryx2: its trajectory files.
fn undisturbed(name: &str, scenario: &Path) -> HashMap<String, Vec<u8>> {
    let out = scratch(&format!("recovery-reference-{name}"));
    let run = run_id("recref");
    let o = launch(scenario, &out, &run, &["--restarts", "0", "--quiet"]);
    assert!(o.status.success(), "{name}: {}", stderr_of(&o));
    files(&out)
}

/// Runs `case`: each victim is hit once agent 1 wrote its row count, and the run completes
/// byte-identical to `reference` with one recovery per victim. Returns the summary.
fn survives(case: &Case, reference: &HashMap<String, Vec<u8>>, run: &str) -> Value {
    let out = scratch(&format!("recovery-{}", case.name));
    let link = if case.zenoh {
        Link::zenoh(&out)
    } else {
        Link::Iceoryx2
    };
    let what = format!("{case:?}");
    let mut launcher = spawn(case, &out, run, &link, &["--restarts", "3"]);
    for &(victim, at) in &case.victims {
        launcher.wait_for_rows(&out, 1, at, LIMIT);
        signal(victim.pid(run), victim.signal());
    }
    let (status, stderr) = launcher.finish(LIMIT, "launcher");
    assert!(status.success(), "{what}: the run must recover: {stderr}");
    let got = files(&out);
    assert_eq!(got.len(), reference.len(), "{what}");
    for (name, bytes) in reference {
        assert!(
            got.get(name) == Some(bytes),
            "{what}: {name} differs from the undisturbed run's"
        );
    }
    let s = summary(&out);
    let restarts = s["restarts"].as_array().expect("restarts is a list");
    assert_eq!(restarts.len(), case.victims.len(), "{what}: {restarts:?}");
    for (r, (victim, _)) in restarts.iter().zip(&case.victims) {
        assert_eq!(r["process"], victim.process(), "{what}: {r}");
        let rolled = r["rolled_back_ticks"].as_u64().unwrap();
        assert!(rolled <= EVERY.parse().unwrap(), "{what}: {r}");
        assert!(r["recovery_seconds"].as_f64().is_some(), "{what}: {r}");
    }
    assert!(
        !out.join("checkpoints").exists(),
        "{what}: the checkpoints are removed after the run"
    );
    assert_nothing_left_over(run, &link, &what);
    eprintln!("{what}: recovered {restarts:?}");
    s
}

/// The row of agent 1's trajectory at which a fault comes: somewhere in the run, not in
/// its last checkpoint interval (the run might end first).
fn kill_row(rng: &mut Rng, rows: usize) -> usize {
    2 + rng.below(rows.saturating_sub(60).max(3))
}

/// Rows of an undisturbed trajectory file.
fn rows_of(reference: &HashMap<String, Vec<u8>>) -> usize {
    let bytes = &reference["agent-1.csv"];
    bytes.iter().filter(|&&b| b == b'\n').count() - 1
}

#[test]
#[ignore = "long (a few minutes): 20 kill points; `scripts/test.sh --long` runs it"]
fn twenty_kill_points_over_both_transports_and_protocols_complete_byte_identical() {
    let _serial = serial();
    let mut rng = Rng(seed("DPTCO_RECOVERY_SEED"));
    let scenarios = scenarios();
    let references: Vec<_> = scenarios
        .iter()
        .map(|(name, dir)| undisturbed(name, dir))
        .collect();
    let run = run_id("recover20");
    let _guard = RunGuard(run.clone());
    // (transport, protocol) by case: iceoryx2 per-tick and per-stage, zenoh per-tick.
    let links = [
        (false, "per-tick"),
        (false, "per-stage"),
        (true, "per-tick"),
    ];
    for i in 0..20 {
        // zenoh's ticks cost ten times iceoryx2's: it runs Example 1 and the data scenario.
        let (zenoh, protocol) = links[i % links.len()];
        let s = if zenoh { [0, 2][rng.below(2)] } else { i % 3 };
        let (name, dir) = &scenarios[s];
        let rows = rows_of(&references[s]);
        let victim = match rng.below(5) {
            0 => Victim::CoordinatorKilled,
            1 => Victim::AgentStopped(1 + rng.below(6) as u32),
            _ => Victim::AgentKilled(1 + rng.below(6) as u32),
        };
        let case = Case {
            scenario: dir.clone(),
            name,
            zenoh,
            protocol,
            victims: vec![(victim, kill_row(&mut rng, rows))],
        };
        survives(&case, &references[s], &run);
    }
}

#[test]
fn two_faults_in_one_run_are_two_recoveries() {
    let _serial = serial();
    let scenarios = scenarios();
    let (name, dir) = &scenarios[1];
    let reference = undisturbed(name, dir);
    let rows = rows_of(&reference);
    let run = run_id("recover2");
    let _guard = RunGuard(run.clone());
    let case = Case {
        scenario: dir.clone(),
        name,
        zenoh: false,
        protocol: "per-tick",
        victims: vec![
            (Victim::AgentKilled(2), rows / 4),
            (Victim::CoordinatorKilled, rows / 2),
        ],
    };
    survives(&case, &reference, &run);
}

#[test]
fn when_the_restarts_are_used_up_the_run_stops_as_before_naming_the_process() {
    let _serial = serial();
    let scenarios = scenarios();
    let (name, dir) = &scenarios[1];
    let run = run_id("recover0");
    let _guard = RunGuard(run.clone());
    let out = scratch("recovery-used-up");
    let case = Case {
        scenario: dir.clone(),
        name,
        zenoh: false,
        protocol: "per-tick",
        victims: vec![],
    };
    let mut launcher = spawn(&case, &out, &run, &Link::Iceoryx2, &["--restarts", "1"]);
    launcher.wait_for_rows(&out, 1, 300, LIMIT);
    signal(agent_pid(&run, 4), libc::SIGKILL);
    launcher.wait_for_rows(&out, 1, 900, LIMIT);
    signal(agent_pid(&run, 5), libc::SIGKILL);
    let (status, stderr) = launcher.finish(LIMIT, "launcher");
    assert!(!status.success(), "the second fault must stop the run");
    assert!(stderr.contains("no restart left"), "{stderr}");
    assert!(stderr.contains("agent 5"), "{stderr}");
    let s = summary(&out);
    assert_eq!(s["failure"]["agent"], 5, "{}", s["failure"]);
    assert_eq!(
        s["restarts"].as_array().unwrap().len(),
        1,
        "{}",
        s["restarts"]
    );
    assert!(!out.join("checkpoints").exists());
    assert_nothing_left(&run, "restarts used up");
}

/// The `k` and `lateness_s` of every row of `OUT/clock.csv`.
fn lateness(out: &Path) -> Vec<(u64, Option<f64>)> {
    let text = std::fs::read_to_string(out.join("clock.csv")).unwrap();
    text.lines()
        .skip(1)
        .map(|line| {
            let cells: Vec<&str> = line.split(',').collect();
            (cells[0].parse().unwrap(), cells[6].parse().ok())
        })
        .collect()
}

/// The global checkpoint a recovery of `s` rolled back to: its tick less the ticks rolled back.
fn resumed_at(s: &Value) -> u64 {
    let r = &s["restarts"][0];
    r["tick"].as_u64().unwrap() - r["rolled_back_ticks"].as_u64().unwrap()
}

#[test]
fn a_recovery_under_pace_shows_as_lateness_and_a_deadline_stops_the_run() {
    let _serial = serial();
    let scenarios = scenarios();
    let (name, dir) = &scenarios[0];
    let run = run_id("recoverpace");
    let _guard = RunGuard(run.clone());
    let pace = ["--restarts", "3", "--pace", "realtime:0.1"];
    let case = Case {
        scenario: dir.clone(),
        name,
        zenoh: false,
        protocol: "per-tick",
        victims: vec![],
    };
    // on_late = "report": the run completes; the first tick after the resumed checkpoint is
    // late, by the time the recovery took. The fault comes early, where a tick's spacing
    // (about 100 ms of wall time at this pace) leaves a loaded machine room to keep up.
    let out = scratch("recovery-pace");
    let mut launcher = spawn(&case, &out, &run, &Link::Iceoryx2, &pace);
    launcher.wait_for_rows(&out, 1, 40, LIMIT);
    signal(agent_pid(&run, 2), libc::SIGKILL);
    let (status, stderr) = launcher.finish(LIMIT, "launcher");
    assert!(status.success(), "{stderr}");
    let s = summary(&out);
    let at = resumed_at(&s);
    let log = lateness(&out);
    let (k, late) = log[at as usize];
    assert_eq!(k, at);
    assert!(
        late.unwrap() > 0.0,
        "tick {at} after the recovery: lateness {late:?}"
    );
    assert!(
        s["pace"]["late_ticks"].as_u64().unwrap() > 0,
        "{}",
        s["pace"]
    );
    // The report marks the recovery on the tick-timing figure, and says so in its caption.
    let o = coordinator(&["report", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr_of(&o));
    let md = std::fs::read_to_string(out.join("report").join("report.md")).unwrap();
    assert!(md.contains("recovered from 1 fault"), "{md}");
    assert!(out.join("report").join("tick-timing.png").exists());
    // on_late = "deadline": the recovery misses its tick, which stops the run.
    let strict = scenario_copy("paper-example1", "recovery-pace-deadline");
    edit(
        &strict.join("scenario.toml"),
        "[end]",
        "[runtime]\nstage_timeout_ms = 1000\non_late = \"deadline\"\n\n[end]",
    );
    let case = Case {
        scenario: strict,
        ..case
    };
    let out = scratch("recovery-pace-deadline");
    let mut launcher = spawn(&case, &out, &run, &Link::Iceoryx2, &pace);
    launcher.wait_for_rows(&out, 1, 40, LIMIT);
    signal(agent_pid(&run, 2), libc::SIGKILL);
    let (status, stderr) = launcher.finish(LIMIT, "launcher");
    assert!(
        !status.success(),
        "a late recovery under the deadline policy stops the run"
    );
    assert!(stderr.contains("after its real-time deadline"), "{stderr}");
    let s = summary(&out);
    assert_eq!(
        s["restarts"].as_array().unwrap().len(),
        1,
        "{}",
        s["restarts"]
    );
    assert_eq!(
        s["failure"]["tick"].as_u64().unwrap(),
        resumed_at(&s),
        "{}",
        s["failure"]
    );
    assert_nothing_left(&run, "deadline after a recovery");
}
