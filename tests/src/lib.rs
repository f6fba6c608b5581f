//! Helpers for the integration tests: locate the release binaries, make scratch output
//! directories, start runs as real processes, read their outputs.
//!
//! The binaries are built by `scripts/test.sh` (`cargo build --release --bins`) before the
//! tests run; the tests use them from the same target directory as themselves.

pub mod netns;
pub mod procs;

pub use procs::{agent_pid, coordinator_pid, launch_command, Proc, RunGuard};

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// The repository root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// A shipped scenario directory.
pub fn scenario(name: &str) -> PathBuf {
    root().join("scenarios").join(name)
}

/// A shipped topology file.
pub fn topology(name: &str) -> PathBuf {
    root().join("topologies").join(format!("{name}.toml"))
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

static COUNTER: AtomicUsize = AtomicUsize::new(0);

/// A fresh, empty scratch directory under the target directory.
pub fn scratch(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable");
    let target = exe.ancestors().nth(3).expect("target dir").to_path_buf();
    let n = COUNTER.fetch_add(1, Ordering::SeqCst);
    let dir = target
        .join("test-outputs")
        .join(format!("{name}-{}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create scratch dir");
    dir
}

/// A run id unique to this test process.
pub fn run_id(name: &str) -> String {
    let n = COUNTER.fetch_add(1, Ordering::SeqCst);
    format!("{name}{}x{n}", std::process::id())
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

/// Copy the shipped scenario `name` into a fresh scratch directory, with its `topology` path
/// made absolute so that the copy loads from anywhere; returns the copy's directory.
pub fn scenario_copy(name: &str, label: &str) -> PathBuf {
    fn copy_dir(from: &Path, to: &Path) {
        std::fs::create_dir_all(to).expect("create directory");
        for e in std::fs::read_dir(from).expect("read directory").flatten() {
            let target = to.join(e.file_name());
            if e.path().is_dir() {
                copy_dir(&e.path(), &target);
            } else {
                std::fs::copy(e.path(), target).expect("copy file");
            }
        }
    }
    let dir = scratch(label).join(name);
    copy_dir(&scenario(name), &dir);
    let topologies = root().join("topologies");
    edit(
        &dir.join("scenario.toml"),
        "\"../../topologies/",
        &format!("\"{}/", topologies.display()),
    );
    dir
}

/// Replace every occurrence of `from` by `to` in a text file; panics if `from` does not occur.
pub fn edit(file: &Path, from: &str, to: &str) {
    let text = std::fs::read_to_string(file).expect("read file to edit");
    assert!(
        text.contains(from),
        "{} does not contain {from:?}",
        file.display()
    );
    std::fs::write(file, text.replace(from, to)).expect("write edited file");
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
