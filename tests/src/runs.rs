//! Runs through the release binaries: `coordinator simulate` and `coordinator launch`, their
//! outputs (summaries, trajectories), the processes of a run and what a run leaves behind.

use crate::files::unique;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// Upper bound for a run to reach a point or to end; not a speed requirement: a broken run
/// fails instead of hanging.
pub const LIMIT: Duration = Duration::from_secs(120);

/// The liveness bound of a killed process (RELIABILITY.md): the rest of the run notices
/// within this.
pub const LIVENESS: Duration = Duration::from_secs(2);

/// The agent ids of the shipped six-agent scenarios.
pub const IDS: [u32; 6] = [1, 2, 3, 4, 5, 6];

static SERIAL: Mutex<()> = Mutex::new(());

/// One test at a time, for the tests of a binary that take it: their liveness bounds should
/// not depend on what else runs on the machine's cores, and a launch's start-up clean must
/// not remove the leftovers another test is looking at. A test that failed while holding it
/// does not block the others.
pub fn serial() -> MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// A command's stderr as text.
pub fn stderr_of(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A command's stdout as text.
pub fn stdout_of(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Path of a workspace binary next to the running test executable (`target/<profile>/`).
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>/deps");
    let path = dir.join(name);
    assert!(
        path.exists(),
        "{} not built: run scripts/test.sh (it builds the binaries first)",
        path.display()
    );
    path
}

/// A run id unique to this test process.
pub fn run_id(name: &str) -> String {
    format!("{name}{}x{}", std::process::id(), unique())
}

/// Run `coordinator` with arguments, capturing its output.
pub fn coordinator(args: &[&str]) -> Output {
    Command::new(bin("coordinator"))
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("start coordinator")
}

/// `coordinator simulate` of a scenario into `out`, with extra flags; panics on failure.
pub fn simulate(scenario: &Path, out: &Path, extra: &[&str]) {
    let mut args = vec![
        "simulate",
        "--scenario",
        scenario.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = coordinator(&args);
    assert!(
        o.status.success(),
        "simulate failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// `coordinator launch` of a scenario into `out`, with a run id and extra flags.
pub fn launch(scenario: &Path, out: &Path, run: &str, extra: &[&str]) -> Output {
    coordinator(&launch_args(scenario, out, run, extra))
}

/// `launch --scenario .. --out .. --run .. extra..`.
fn launch_args<'a>(
    scenario: &'a Path,
    out: &'a Path,
    run: &'a str,
    extra: &[&'a str],
) -> Vec<&'a str> {
    let mut args = vec![
        "launch",
        "--scenario",
        scenario.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--run",
        run,
    ];
    args.extend_from_slice(extra);
    args
}

/// Start `coordinator launch` without waiting.
pub fn spawn_launch(scenario: &Path, out: &Path, run: &str, extra: &[&str]) -> Child {
    Command::new(bin("coordinator"))
        .args(launch_args(scenario, out, run, extra))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start launcher")
}

/// The parsed `summary.json` of an output directory.
pub fn summary(out: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(out.join("summary.json")).expect("summary.json");
    serde_json::from_str(&text).expect("valid JSON")
}

/// A trajectory file: header and rows of raw text fields.
pub fn csv(out: &Path, id: u32) -> (Vec<String>, Vec<Vec<f64>>) {
    let text =
        std::fs::read_to_string(out.join(format!("agent-{id}.csv"))).expect("trajectory file");
    let mut lines = text.lines();
    let header = lines
        .next()
        .expect("header")
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .map(|l| {
            l.split(',')
                .map(|v| v.parse::<f64>().expect("number"))
                .collect()
        })
        .collect();
    (header, rows)
}

/// The trajectory files of a six-agent output directory, as text, in id order.
pub fn trajectories(out: &Path) -> Vec<String> {
    IDS.iter()
        .map(|id| {
            std::fs::read_to_string(out.join(format!("agent-{id}.csv")))
                .unwrap_or_else(|e| panic!("{}: agent {id}'s trajectory: {e}", out.display()))
        })
        .collect()
}

/// Every agent's file of a stopped run ends with a whole line and is a prefix of the
/// reference run's (so every row is whole and exact); with `ticks` (the completed ticks of
/// the run's summary), it also has a row for each of them, plus the initial row and possibly
/// the row of the tick in progress.
pub fn assert_whole_prefixes(out: &Path, reference: &[String], ticks: Option<usize>, what: &str) {
    for (text, (id, reference)) in trajectories(out).iter().zip(IDS.iter().zip(reference)) {
        assert!(
            text.ends_with('\n'),
            "{what}: agent {id}: half-written last line"
        );
        assert!(
            reference.starts_with(text.as_str()),
            "{what}: agent {id}: the trajectory is not a prefix of the reference run"
        );
        if let Some(ticks) = ticks {
            let rows = text.lines().count() - 1;
            assert!(
                rows > ticks && rows <= ticks + 2,
                "{what}: agent {id}: {rows} rows for {ticks} completed ticks (plus the initial row)"
            );
        }
    }
}

/// An in-process run (`sim`) and a multi-process run (`procs`) of the same scenario have the
/// same rounds and every agent's trajectory file is identical to the last bit.
pub fn assert_bit_identical(sim: &Path, procs: &Path) {
    let s_sim = summary(sim);
    let s_procs = summary(procs);
    assert_eq!(s_sim["mode"], "in-process");
    assert_eq!(s_procs["mode"], "processes");
    assert_eq!(s_sim["rounds"], s_procs["rounds"]);
    let n = s_sim["agents"].as_u64().unwrap();
    assert!(n >= 6);
    for a in s_sim["per_agent"].as_array().unwrap() {
        let id = a["id"].as_u64().unwrap() as u32;
        let (h1, r1) = csv(sim, id);
        let (h2, r2) = csv(procs, id);
        assert_eq!(h1, h2);
        assert_eq!(r1.len(), r2.len(), "agent {id}: row count");
        assert!(r1.len() > 100, "agent {id}: too few rows to be a real run");
        for (a, b) in r1.iter().zip(&r2) {
            for (x, y) in a.iter().zip(b) {
                assert_eq!(
                    x.to_bits(),
                    y.to_bits(),
                    "agent {id}: {x} vs {y} differ in their bits"
                );
            }
        }
    }
    assert_eq!(s_sim["max_output_error"], s_procs["max_output_error"]);
}

/// Process ids whose command line contains every one of `needles`.
pub fn pids_with(needles: &[&str]) -> Vec<i32> {
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return out;
    };
    for e in entries.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(raw) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<String> = raw
            .split(|b| *b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        if needles.iter().all(|n| args.iter().any(|a| a == n)) {
            out.push(pid);
        }
    }
    out
}

/// Whether a process is alive (and not a zombie).
pub fn alive(pid: i32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => !stat
            .rsplit(')')
            .next()
            .unwrap_or("")
            .trim_start()
            .starts_with('Z'),
        Err(_) => false,
    }
}

/// Send a signal.
pub fn signal(pid: i32, sig: i32) {
    // SAFETY: kill(2) has no memory-safety preconditions.
    let rc = unsafe { libc::kill(pid, sig) };
    assert_eq!(rc, 0, "kill({pid}, {sig}) failed");
}

/// Wait until `cond` holds, checking every 10 ms, or until `limit` passes; returns whether it
/// held. Used to wait for an external process, never to measure speed.
pub fn wait_until(limit: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let end = Instant::now() + limit;
    while Instant::now() < end {
        if cond() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    cond()
}

/// Number of data rows in agent `id`'s trajectory file (0 if it does not exist yet).
/// Only whole lines count: a running agent's file ends in the zero tail of its mapped window.
pub fn rows_written(out: &Path, id: u32) -> usize {
    std::fs::read(out.join(format!("agent-{id}.csv")))
        .map(|b| {
            let lines = dptco_formats::output::whole_lines(&b);
            lines
                .iter()
                .filter(|&&c| c == b'\n')
                .count()
                .saturating_sub(1)
        })
        .unwrap_or(0)
}

/// Names of the `/dev/shm` entries of a run (prefix `dptco.<run>.`).
pub fn shm_entries(run: &str) -> Vec<String> {
    let prefix = format!("dptco.{run}.");
    let mut names: Vec<String> = std::fs::read_dir("/dev/shm")
        .map(|entries| {
            entries
                .flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(&prefix))
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    names
}

/// Live (non-zombie) processes of a run: every process whose command line has `--run <run>`
/// (launcher, coordinator, agents).
pub fn run_pids(run: &str) -> Vec<i32> {
    pids_with(&["--run", run])
        .into_iter()
        .filter(|&p| alive(p))
        .collect()
}

/// Send a signal to a process that may already be gone; returns whether it was delivered.
pub fn try_signal(pid: i32, sig: i32) -> bool {
    // SAFETY: kill(2) has no memory-safety preconditions.
    unsafe { libc::kill(pid, sig) == 0 }
}

/// Nothing of the run is left: no process, no shared memory, no iceoryx2 file. `what` names
/// the moment in the failure messages.
pub fn assert_nothing_left(run: &str, what: &str) {
    assert!(
        run_pids(run).is_empty(),
        "{what}: processes left: {:?}",
        run_pids(run)
    );
    assert_eq!(
        shm_entries(run),
        Vec::<String>::new(),
        "{what}: shared memory left"
    );
    assert_eq!(
        dptco_iox::leftover_files(run),
        Vec::<PathBuf>::new(),
        "{what}: iceoryx2 files left"
    );
}

/// Check that a finished command was refused as bad input without starting anything: exit
/// code 2, every one of `words` in its stderr, no forwarded child log, no output directory,
/// nothing of the run left. Returns its stderr.
pub fn assert_refused(o: &Output, case: &str, out: &Path, run: &str, words: &[&str]) -> String {
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(
        o.status.code(),
        Some(2),
        "{case}: exit code 2 expected, got {:?}: {stderr}",
        o.status
    );
    for w in words {
        assert!(
            stderr.contains(w),
            "{case}: the message must mention {w:?}: {stderr}"
        );
    }
    assert!(
        !stderr.contains("[coordinator]") && !stderr.contains("[agent "),
        "{case}: no process of the run may start: {stderr}"
    );
    assert!(!out.exists(), "{case}: the output directory was created");
    assert_nothing_left(run, case);
    eprintln!("{case}: refused: {}", stderr.trim_end());
    stderr
}

/// The lines of a process's `output` that zenoh wrote rather than dptco: a log line whose
/// target is one of zenoh's crates (`zenoh::api::session:`, `zenoh_transport::...`), or any
/// line naming a Rust source location (`session.rs:299`, which zenoh appends to its errors).
/// Colour codes are ignored; dptco's own targets (`dptco_zenoh::...`) do not count.
pub fn zenoh_internal_lines(output: &str) -> Vec<String> {
    strip_colours(output)
        .lines()
        .filter(|line| {
            let zenoh_target = line.split_whitespace().any(|word| {
                let Some((head, _)) = word.split_once("::") else {
                    return false;
                };
                head.starts_with("zenoh")
                    && head.chars().all(|c| c.is_ascii_lowercase() || c == '_')
            });
            zenoh_target || names_a_source_location(line)
        })
        .map(str::to_owned)
        .collect()
}

/// Whether `line` holds `.rs:` followed by a digit.
fn names_a_source_location(line: &str) -> bool {
    line.match_indices(".rs:")
        .any(|(i, m)| line[i + m.len()..].starts_with(|c: char| c.is_ascii_digit()))
}

/// `text` without ANSI escape sequences (`ESC [ ... letter`).
fn strip_colours(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut chars = text.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for d in chars.by_ref() {
                if d.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::zenoh_internal_lines;

    #[test]
    fn zenoh_s_own_lines_are_found_and_dptco_s_are_not() {
        let output = "\u{1b}[2m2026-01-01T00:00:00Z\u{1b}[0m \u{1b}[31mERROR\u{1b}[0m \u{1b}[2mzenoh::api::session\u{1b}[0m\u{1b}[2m:\u{1b}[0m Received Data for unknown key_expr\n\
            2026-01-01T00:00:00Z  WARN zenoh_transport::unicast::link: expired\n\
            something failed at /src/zenoh-1.10.2/src/api/session.rs:299.\n\
            \u{1b}[2mdptco_zenoh::coordinator\u{1b}[0m: abort on drop failed\n\
            [coordinator] agent 3 left the run; zenoh_lease_ms = 1000\n\
            see RELIABILITY.md: the rows\n";
        let found = zenoh_internal_lines(output);
        assert_eq!(found.len(), 3, "{found:#?}");
        assert!(found[0].contains("zenoh::api::session"));
        assert!(found[1].contains("zenoh_transport"));
        assert!(found[2].contains("session.rs:299"));
    }
}
