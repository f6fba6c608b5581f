//! The output directory belongs to one run at a time, and an earlier run's results are never
//! overwritten without `--force` (issue 17, points 1 and 2), through the real binaries.
//!
//! | case | test |
//! |---|---|
//! | two launches into one directory at once | `a_second_launch_into_a_directory_in_use_is_refused_and_starts_no_process` |
//! | a finished run's directory, `--force` | `an_earlier_runs_results_are_refused_and_replaced_with_force` |
//! | a launcher killed with SIGKILL | `a_killed_run_leaves_no_lock_behind` |
//! | two agents with one id, an agent of another run | `agents_of_another_run_or_with_a_taken_id_are_refused` |
//!
//! No timing assertions: every wait is bounded by a generous limit so that a broken run fails
//! the test instead of hanging it. The tests of this file run one at a time ([`serial`]).

use dptco_tests::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

/// A run long enough to be still running when the second launch comes.
const LONG: [&str; 3] = ["--max-step", "0.01", "--quiet"];

/// What a test made, removed on drop even after a failed assertion: the processes of its
/// runs (by pid) and their shared memory ([`RunGuard`]), then its scratch directories.
#[derive(Default)]
struct Made {
    runs: Vec<RunGuard>,
    dirs: Vec<PathBuf>,
}

impl Made {
    fn run(&mut self, name: &str) -> String {
        let run = run_id(name);
        self.runs.push(RunGuard(run.clone()));
        run
    }

    fn dir(&mut self, name: &str) -> PathBuf {
        let dir = scratch(name);
        self.dirs.push(dir.clone());
        dir
    }
}

impl Drop for Made {
    fn drop(&mut self) {
        self.runs.clear();
        for dir in &self.dirs {
            let _ = std::fs::remove_dir_all(dir);
        }
    }
}

/// A refusal before any process started: exit code 2, no child's log line, nothing of the
/// refused run anywhere.
fn assert_refused_before_starting(o: &Output, run: &str) {
    let err = stderr_of(o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        !err.contains("[coordinator]") && !err.contains("[agent"),
        "a process of the refused run started: {err}"
    );
    assert_nothing_left(run, "the refused run");
}

#[test]
fn a_second_launch_into_a_directory_in_use_is_refused_and_starts_no_process() {
    let _serial = serial();
    let mut made = Made::default();
    let quad = scenario("quadratic-ring6");
    // The reference: the same run alone in a directory of its own.
    let alone = made.dir("outdir-alone");
    let o = launch(&quad, &alone, &made.run("outdiralone"), &LONG);
    assert!(o.status.success(), "{}", stderr_of(&o));

    let shared = made.dir("outdir-shared");
    let first = made.run("outdirfirst");
    let launcher = spawn_launch(&quad, &shared, &first, &LONG);
    assert!(
        wait_until(LIMIT, || rows_written(&shared, 1) > 100),
        "the first run did not start"
    );
    // The case (another scenario) and the worse one (the same scenario twice).
    for (name, other) in [
        ("outdirex1", "paper-example1"),
        ("outdirsame", "quadratic-ring6"),
    ] {
        let second = made.run(name);
        let o = launch(&scenario(other), &shared, &second, &["--quiet"]);
        let err = stderr_of(&o);
        let expected = format!(
            "coordinator: error: {}: the output directory is in use by run {first} (coordinator launch, pid {})",
            shared.display(),
            launcher.id()
        );
        assert!(
            err.contains(&expected),
            "the refusal must name the directory and the run: {err}"
        );
        assert_refused_before_starting(&o, &second);
    }
    let o = launcher
        .wait_with_output()
        .expect("wait for the first launcher");
    assert!(
        o.status.success(),
        "the first run must finish: {}",
        stderr_of(&o)
    );
    assert_eq!(
        trajectories(&shared),
        trajectories(&alone),
        "the first run's trajectories must be exactly those of the run alone"
    );
    assert_nothing_left(&first, "the first run");
}

#[test]
fn an_earlier_runs_results_are_refused_and_replaced_with_force() {
    let _serial = serial();
    let mut made = Made::default();
    let dir = made.dir("outdir-results");
    let example2 = scenario("paper-example2");
    let o = launch(
        &example2,
        &dir,
        &made.run("outdirearlier"),
        &["--eps", "1e-2", "--quiet"],
    );
    assert!(o.status.success(), "{}", stderr_of(&o));
    std::fs::write(dir.join("notes.txt"), "mine").unwrap();
    let earlier = trajectories(&dir);
    let earlier_summary = std::fs::read(dir.join("summary.json")).unwrap();

    // Without --force: refused, naming the directory and what is there; nothing changes.
    let quad = scenario("quadratic-ring6");
    let refused = made.run("outdirrefused");
    let o = launch(&quad, &dir, &refused, &["--quiet"]);
    let err = stderr_of(&o);
    let expected = format!(
        "coordinator: error: {}: the output directory holds the results of an earlier run of paper-example2: summary.json, agent-1.csv, agent-2.csv, agent-3.csv, agent-4.csv, agent-5.csv, agent-6.csv, clock.csv; pass --force to replace them",
        dir.display()
    );
    assert!(err.contains(&expected), "{err}");
    assert_refused_before_starting(&o, &refused);
    let o = coordinator(&[
        "simulate",
        "--scenario",
        quad.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "simulate too: {}", stderr_of(&o));
    assert!(stderr_of(&o).contains(&expected), "{}", stderr_of(&o));
    assert_eq!(trajectories(&dir), earlier, "a refusal changes nothing");
    assert_eq!(
        std::fs::read(dir.join("summary.json")).unwrap(),
        earlier_summary
    );

    // The tools that read a finished run still work on it.
    let o = coordinator(&[
        "summarize",
        "--scenario",
        example2.to_str().unwrap(),
        "--eps",
        "1e-2",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "summarize: {}", stderr_of(&o));

    // With --force: replaced, and the launcher says what it replaced.
    let forced = made.run("outdirforced");
    let o = launch(&quad, &dir, &forced, &["--quiet", "--force"]);
    let err = stderr_of(&o);
    assert!(o.status.success(), "{err}");
    let replaced = format!(
        "--force: replaced the results of an earlier run of paper-example2 in {}: summary.json, agent-1.csv,",
        dir.display()
    );
    assert!(err.contains(&replaced), "{err}");
    let reference = made.dir("outdir-reference");
    simulate(&quad, &reference, &[]);
    assert_eq!(
        trajectories(&dir),
        trajectories(&reference),
        "the new run's trajectories"
    );
    assert_eq!(summary(&dir)["scenario"], "quadratic-ring6");
    assert_eq!(
        std::fs::read_to_string(dir.join("notes.txt")).unwrap(),
        "mine"
    );
    assert_nothing_left(&forced, "the forced run");
}

#[test]
fn a_killed_run_leaves_no_lock_behind() {
    let _serial = serial();
    let mut made = Made::default();
    let quad = scenario("quadratic-ring6");
    let dir = made.dir("outdir-killed");
    let killed = made.run("outdirkilled");
    let mut launcher = spawn_launch(&quad, &dir, &killed, &LONG);
    let launcher_pid = launcher.id() as i32;
    assert!(
        wait_until(LIMIT, || rows_written(&dir, 1) > 100),
        "the run did not start"
    );
    // Its processes, stopped, outlive the launcher: they still hold the directory.
    let children: Vec<i32> = run_pids(&killed)
        .into_iter()
        .filter(|&p| p != launcher_pid)
        .collect();
    assert_eq!(
        children.len(),
        7,
        "the coordinator and six agents: {children:?}"
    );
    for &pid in &children {
        signal(pid, libc::SIGSTOP);
    }
    signal(launcher_pid, libc::SIGKILL);
    launcher.wait().expect("reap the launcher");
    let next = made.run("outdirnext");
    let o = launch(&quad, &dir, &next, &["--quiet", "--force"]);
    let err = stderr_of(&o);
    assert!(
        err.contains(&format!("the output directory is in use by run {killed}")),
        "the killed launcher's processes still write there: {err}"
    );
    assert_refused_before_starting(&o, &next);
    // Once they are gone, so is the lock: the next run goes ahead (with --force, since the
    // killed run left its partial results).
    for &pid in &children {
        signal(pid, libc::SIGKILL);
    }
    assert!(
        wait_until(LIMIT, || run_pids(&killed).is_empty()),
        "the killed run's processes did not exit"
    );
    let o = launch(&quad, &dir, &next, &["--quiet", "--force"]);
    let err = stderr_of(&o);
    assert!(
        o.status.success(),
        "a killed run must not block the next: {err}"
    );
    assert!(
        err.contains("replaced the results of an earlier run") && err.contains("agent-1.csv"),
        "{err}"
    );
    let reference = made.dir("outdir-killed-reference");
    simulate(&quad, &reference, &[]);
    assert_eq!(trajectories(&dir), trajectories(&reference));
    assert_nothing_left(&next, "the next run");
    // Nobody cleaned up after the killed launcher: its shared memory is removed here.
    dptco_iox::cleanup_run(&killed).expect("clean the killed run");
    assert_nothing_left(&killed, "the killed run");
}

/// An agent started by hand into `out` for run `run`.
fn agent(out: &Path, run: &str, id: u32) -> Command {
    let mut command = Command::new(bin("agent"));
    command
        .arg("--scenario")
        .arg(scenario("quadratic-ring6"))
        .args(["--id", &id.to_string(), "--run", run])
        .arg("--out")
        .arg(out)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    command
}

#[test]
fn agents_of_another_run_or_with_a_taken_id_are_refused() {
    let _serial = serial();
    let mut made = Made::default();
    let dir = made.dir("outdir-agents");
    let run = made.run("outdiragents");
    // Started by hand, with no coordinator: it claims the directory, writes its header and
    // waits to join the run.
    let mut first = agent(&dir, &run, 1).spawn().expect("start agent 1");
    let csv = dir.join("agent-1.csv");
    assert!(
        wait_until(LIMIT, || std::fs::metadata(&csv).is_ok_and(|m| m.len() > 0)),
        "agent 1 did not create its trajectory"
    );
    let header = std::fs::read(&csv).unwrap();

    let o = agent(&dir, &run, 1).output().expect("second agent 1");
    let err = stderr_of(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!(
            "agent 1: error: {}: is being written by another process",
            csv.display()
        )),
        "{err}"
    );
    assert_eq!(
        std::fs::read(&csv).unwrap(),
        header,
        "agent 1's file is untouched"
    );

    let other = made.run("outdirother");
    let o = agent(&dir, &other, 2)
        .output()
        .expect("agent of another run");
    let err = stderr_of(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!(
            "agent 2: error: {}: the output directory is in use by run {run} (agent 1, pid {})",
            dir.display(),
            first.id()
        )),
        "{err}"
    );
    assert!(!dir.join("agent-2.csv").exists());

    signal(first.id() as i32, libc::SIGKILL);
    first.wait().expect("reap agent 1");
    for run in [&run, &other] {
        let _ = dptco_iox::cleanup_run(run);
        assert_nothing_left(run, "a run of the test");
    }
}
