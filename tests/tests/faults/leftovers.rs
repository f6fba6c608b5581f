//! What a crashed run leaves behind, and who removes it. A crashed run (every process killed
//! with SIGKILL) leaves dead iceoryx2 nodes and shared memory. The next start with the same
//! run id, `coordinator clean`, or the next `launch` of any run id removes them; neither
//! touches a live run: one in progress beside the clean finishes with exactly the
//! trajectories of the same scenario run alone. A launcher killed alone leaves nothing: its
//! processes exit by themselves and the last of them removes the run's files.

use dptco_tests::*;
use std::path::Path;
use std::time::Duration;

/// Starts a launch of `quadratic-ring6` with a long schedule and waits until it writes rows.
fn launch_under_way(run: &str, out: &Path) -> Proc {
    let quad = scenario("quadratic-ring6");
    let launcher = Proc::spawn(launch_command(&quad, out, run, &["--max-step", "0.002"]));
    launcher.wait_for_rows(out, 1, 200, LIMIT);
    launcher
}

/// Crashes a launch of `quadratic-ring6` under way: the launcher is stopped (SIGSTOP, so that
/// it reacts to nothing), every other process of the run is killed with SIGKILL, then the
/// launcher. Returns what the run left in `/dev/shm` (not empty).
fn launch_and_crash(run: &str, out: &Path) -> Vec<String> {
    let mut launcher = launch_under_way(run, out);
    signal(launcher.pid(), libc::SIGSTOP);
    for pid in run_pids(run).into_iter().filter(|&p| p != launcher.pid()) {
        try_signal(pid, libc::SIGKILL);
    }
    assert!(
        wait_until(LIMIT, || run_pids(run) == [launcher.pid()]),
        "the processes of {run} did not die: {:?}",
        run_pids(run)
    );
    signal(launcher.pid(), libc::SIGKILL);
    launcher.finish(LIMIT, "launcher");
    let left = shm_entries(run);
    assert!(!left.is_empty(), "a crashed run leaves shared memory");
    eprintln!("run {run} left {left:?}");
    left
}

/// A run of `quadratic-ring6` started by hand, without a launcher (whose start-up clean would
/// remove the dead run's leftovers before `coordinator clean` sees them): the coordinator,
/// then the six agents once its services exist.
struct HandRun {
    coordinator: Proc,
    agents: Vec<Proc>,
}

impl HandRun {
    fn start(run: &str, out: &Path, extra: &[&str]) -> HandRun {
        let quad = scenario("quadratic-ring6");
        let link = Link::Iceoryx2;
        let coordinator = Proc::spawn(coordinator_command(&quad, out, run, &link, extra));
        wait_ready(&coordinator);
        let agents = IDS
            .iter()
            .map(|&id| Proc::spawn(agent_command(&quad, out, run, id, &link, extra)))
            .collect();
        HandRun {
            coordinator,
            agents,
        }
    }

    /// Whether the coordinator is still running.
    fn running(&mut self) -> bool {
        self.coordinator.wait_for(Duration::ZERO).is_none()
    }

    /// Waits for every process; each must succeed.
    fn finish(mut self) {
        let (status, stderr) = self.coordinator.finish(LIMIT, "coordinator");
        assert!(status.success(), "coordinator: {stderr}");
        for (agent, id) in self.agents.iter_mut().zip(IDS) {
            let (status, stderr) = agent.finish(LIMIT, "agent");
            assert!(status.success(), "agent {id}: {stderr}");
        }
    }
}

/// A crashed run (launcher, coordinator and agents all killed with SIGKILL) leaves dead
/// iceoryx2 nodes and shared memory under its run id; the next start with that id removes
/// them and succeeds, with the results of a clean run, and leaves nothing behind.
#[test]
fn leftovers_of_a_crashed_run_are_cleaned_at_the_next_start() {
    let _serial = serial();
    let quad = scenario("quadratic-ring6");
    let run = run_id("crashed");
    let _guard = RunGuard(run.clone());
    let out = scratch("crashed");
    let mut launcher = Proc::spawn(launch_command(&quad, &out, &run, &["--max-step", "0.002"]));
    launcher.wait_for_rows(&out, 1, 200, LIMIT);
    // The launcher first, so that it cleans nothing; then every other process of the run.
    signal(launcher.pid(), libc::SIGKILL);
    for pid in run_pids(&run) {
        try_signal(pid, libc::SIGKILL);
    }
    launcher.finish(LIMIT, "launcher");
    assert!(
        wait_until(LIMIT, || run_pids(&run).is_empty()),
        "processes of the crashed run are still alive"
    );
    let stale = dptco_iox::leftover_files(&run);
    assert!(
        !shm_entries(&run).is_empty(),
        "the crash left no shared memory"
    );
    assert!(
        stale
            .iter()
            .any(|p| p.to_string_lossy().contains("/nodes/")),
        "the crash left no stale node: {stale:?}"
    );
    eprintln!("the crashed run left {} files", stale.len());

    let again = scratch("crashed-again");
    let o = launch(&quad, &again, &run, &["--quiet"]);
    assert!(
        o.status.success(),
        "the next start must clean up and succeed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let clean = scratch("crashed-reference");
    simulate(&quad, &clean, &[]);
    assert_eq!(trajectories(&again), trajectories(&clean));
    assert_nothing_left(&run, "after the next start");
}

/// A launcher killed with SIGKILL: its processes exit by themselves (their output pipe is
/// gone, or their coordinator) and the last of them removes the run's files, so nothing of the
/// run is left, with no clean after it.
#[test]
fn a_killed_launchers_processes_exit_and_leave_nothing() {
    let _serial = serial();
    let run = run_id("killedlauncher");
    let _guard = RunGuard(run.clone());
    let out = scratch("killed-launcher");
    let mut launcher = launch_under_way(&run, &out);
    signal(launcher.pid(), libc::SIGKILL);
    launcher.finish(LIMIT, "launcher");
    assert!(
        wait_until(LIMIT, || run_pids(&run).is_empty()),
        "the processes of {run} did not exit after their launcher was killed: {:?}",
        run_pids(&run)
    );
    assert_nothing_left(&run, "after the launcher was killed");
}

#[test]
fn clean_removes_a_crashed_runs_leftovers_and_leaves_a_live_run_untouched() {
    let _serial = serial();
    let dead = run_id("cleandead");
    let live = run_id("cleanlive");
    let _guards = [RunGuard(dead.clone()), RunGuard(live.clone())];
    let base = scratch("clean");
    let left = launch_and_crash(&dead, &base.join("dead"));

    // A live run beside it, in progress when the clean runs.
    let out = base.join("live");
    let steps = ["--max-step", "0.01"];
    let mut run = HandRun::start(&live, &out, &steps);
    assert!(
        wait_until(LIMIT, || rows_written(&out, 1) > 100),
        "the live run did not start"
    );
    let live_files = dptco_iox::leftover_files(&live);
    let o = coordinator(&["clean"]);
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "coordinator clean: {stdout}{stderr}");
    eprintln!("coordinator clean:\n{stdout}");
    assert!(
        run.running(),
        "the live run ended before the clean: the test proves nothing"
    );

    // The dead run's leftovers are gone. The output names the run, the dead nodes whose
    // resources iceoryx2 removed (most of the files), and each file removed besides: the
    // domain's management segment among them.
    assert_nothing_left(&dead, "the dead run");
    let segment = left
        .iter()
        .find(|name| name.ends_with(".global_mgmt"))
        .expect("the crash left the management segment");
    assert!(
        stdout.contains(&format!("removed /dev/shm/{segment}")),
        "clean must name {segment}: {stdout}"
    );
    let line = stdout
        .lines()
        .find(|l| l.starts_with(&format!("removed dead run {dead}: ")))
        .unwrap_or_else(|| panic!("clean must name the run: {stdout}"));
    assert!(
        line.contains("and the stale resources of") && line.contains("dead iceoryx2 node"),
        "clean must say it removed the dead nodes: {line}"
    );
    // The live run is named as left, and none of its files was removed.
    assert!(
        stdout.contains(&format!("left run {live} is in use")),
        "{stdout}"
    );
    assert!(!stdout.contains(&format!("dptco.{live}.")), "{stdout}");
    let still = dptco_iox::leftover_files(&live);
    assert!(
        live_files.iter().all(|f| still.contains(f) || !f.exists()),
        "the clean removed files of the live run"
    );

    run.finish();
    // Started by hand, it cleaned up after itself.
    assert_nothing_left(&live, "the live run, once ended");
    let alone = base.join("alone");
    simulate(&scenario("quadratic-ring6"), &alone, &steps);
    assert_eq!(
        trajectories(&out),
        trajectories(&alone),
        "the live run's trajectories differ from the same run alone"
    );

    // Nothing is left to remove now: a second clean says so.
    let o = coordinator(&["clean"]);
    let again = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success());
    assert!(!again.contains(&dead) && !again.contains(&live), "{again}");
    std::fs::remove_dir_all(&base).unwrap();
}

#[test]
fn launch_removes_a_crashed_runs_leftovers_at_start_and_logs_it() {
    let _serial = serial();
    let dead = run_id("launchdead");
    let next = run_id("launchnext");
    let _guards = [RunGuard(dead.clone()), RunGuard(next.clone())];
    let base = scratch("clean-launch");
    launch_and_crash(&dead, &base.join("dead"));

    let o = launch(
        &scenario("quadratic-ring6"),
        &base.join("next"),
        &next,
        &["--quiet"],
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    let line = stderr
        .lines()
        .find(|l| l.contains("removed the leftovers of a dead run") && l.contains(&dead))
        .unwrap_or_else(|| panic!("the launch must log the dead run it cleaned: {stderr}"));
    eprintln!("{line}");
    assert_nothing_left(&dead, "the dead run");
    assert_eq!(shm_entries(&next), Vec::<String>::new());
    std::fs::remove_dir_all(&base).unwrap();
}
