//! Leftovers of a launcher killed with SIGKILL: its processes exit by themselves, but the
//! run's shared memory stays until `coordinator clean` (or the next `launch`) removes it.
//! Neither touches a live run: one in progress beside the clean finishes with exactly the
//! trajectories of the same scenario run alone.
//!
//! Both tests kill a launcher and look at what it left; a launch of the other test would
//! clean that up first, so they run one at a time.

use dptco_tests::*;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Mutex, MutexGuard};
use std::time::Duration;

/// Upper bound for a run to reach a point or to end; not a speed requirement.
const LIMIT: Duration = Duration::from_secs(120);

/// The agent ids of `quadratic-ring6`.
const IDS: [u32; 6] = [1, 2, 3, 4, 5, 6];

static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// Ends, on drop, every process still alive of the given runs (a failed assertion must not
/// leave processes behind), by pid, and removes the runs' shared memory.
struct RunGuard(Vec<String>);

impl Drop for RunGuard {
    fn drop(&mut self) {
        for run in &self.0 {
            for pid in run_pids(run) {
                try_signal(pid, libc::SIGKILL);
            }
            wait_until(Duration::from_secs(5), || run_pids(run).is_empty());
            let _ = dptco_iox::cleanup_run(run);
        }
    }
}

/// Every agent's trajectory file of an output directory, as text.
fn trajectories(out: &Path) -> Vec<String> {
    IDS.iter()
        .map(|id| std::fs::read_to_string(out.join(format!("agent-{id}.csv"))).unwrap())
        .collect()
}

/// Starts a launch of `quadratic-ring6` with a long schedule, waits until it writes rows,
/// kills the launcher with SIGKILL and waits until its children are gone; returns what the
/// run left in `/dev/shm` (not empty).
fn launch_and_kill_the_launcher(run: &str, out: &Path) -> Vec<String> {
    let quad = scenario("quadratic-ring6");
    let mut launcher = spawn_launch(&quad, out, run, &["--max-step", "0.002", "--quiet"]);
    assert!(
        wait_until(LIMIT, || rows_written(out, 1) > 200),
        "the run {run} did not start"
    );
    signal(launcher.id() as i32, libc::SIGKILL);
    launcher.wait().expect("reap the launcher");
    assert!(
        wait_until(LIMIT, || run_pids(run).is_empty()),
        "the processes of {run} did not exit after their launcher was killed: {:?}",
        run_pids(run)
    );
    let left = shm_entries(run);
    assert!(
        !left.is_empty(),
        "a SIGKILLed launcher leaves shared memory"
    );
    eprintln!("run {run} left {left:?}");
    left
}

/// A run of `quadratic-ring6` started by hand, without a launcher (whose start-up clean would
/// remove the dead run's leftovers before `coordinator clean` sees them): the coordinator,
/// then the six agents once its services exist. Logs go to files in `logs`.
struct HandRun {
    coordinator: Child,
    agents: Vec<Child>,
    logs: PathBuf,
}

impl HandRun {
    fn start(run: &str, out: &Path, logs: &Path, extra: &[&str]) -> HandRun {
        let quad = scenario("quadratic-ring6");
        let log = |name: &str| File::create(logs.join(name)).expect("log file");
        let common = |c: &mut Command| {
            c.arg("--scenario")
                .arg(&quad)
                .args(["--run", run, "--out"])
                .arg(out)
                .args(extra)
                .stdin(Stdio::null());
        };
        let mut command = Command::new(bin("coordinator"));
        command.arg("run");
        common(&mut command);
        let coordinator = command
            .stdout(log("coordinator.out"))
            .stderr(log("coordinator.err"))
            .spawn()
            .expect("start the coordinator");
        let ready = || {
            std::fs::read_to_string(logs.join("coordinator.out"))
                .unwrap_or_default()
                .contains("dptco-services-ready")
        };
        assert!(
            wait_until(LIMIT, ready),
            "the coordinator of {run} did not create its services"
        );
        let agents = IDS
            .iter()
            .map(|id| {
                let mut command = Command::new(bin("agent"));
                command.args(["--id", &id.to_string()]);
                common(&mut command);
                command
                    .stdout(log(&format!("agent-{id}.out")))
                    .stderr(log(&format!("agent-{id}.err")))
                    .spawn()
                    .expect("start an agent")
            })
            .collect();
        HandRun {
            coordinator,
            agents,
            logs: logs.to_path_buf(),
        }
    }

    /// Whether the coordinator is still running.
    fn running(&mut self) -> bool {
        matches!(self.coordinator.try_wait(), Ok(None))
    }

    /// Waits for every process; each must succeed.
    fn finish(mut self) {
        let log = |name: &str| std::fs::read_to_string(self.logs.join(name)).unwrap_or_default();
        let status = self.coordinator.wait().expect("wait for the coordinator");
        assert!(status.success(), "coordinator: {}", log("coordinator.err"));
        for (agent, id) in self.agents.iter_mut().zip(IDS) {
            let status = agent.wait().expect("wait for an agent");
            assert!(
                status.success(),
                "agent {id}: {}",
                log(&format!("agent-{id}.err"))
            );
        }
    }
}

#[test]
fn clean_removes_a_killed_launchers_leftovers_and_leaves_a_live_run_untouched() {
    let _serial = serial();
    let dead = run_id("cleandead");
    let live = run_id("cleanlive");
    let _guard = RunGuard(vec![dead.clone(), live.clone()]);
    let base = scratch("clean");
    let left = launch_and_kill_the_launcher(&dead, &base.join("dead"));

    // A live run beside it, in progress when the clean runs.
    let (out, logs) = (base.join("live"), base.join("logs"));
    std::fs::create_dir_all(&logs).unwrap();
    let steps = ["--max-step", "0.01"];
    let mut run = HandRun::start(&live, &out, &logs, &steps);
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

    // The dead run's leftovers are gone, and the output names each of them and the run.
    assert_nothing_left(&dead, "the dead run");
    for name in &left {
        assert!(
            stdout.contains(&format!("removed /dev/shm/{name}")),
            "clean must name {name}: {stdout}"
        );
    }
    assert!(
        stdout.contains(&format!("removed dead run {dead}: ")),
        "clean must name the run: {stdout}"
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
    dptco_iox::cleanup_run(&live).expect("clean up the live run");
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
fn launch_removes_a_killed_launchers_leftovers_at_start_and_logs_it() {
    let _serial = serial();
    let dead = run_id("launchdead");
    let next = run_id("launchnext");
    let _guard = RunGuard(vec![dead.clone(), next.clone()]);
    let base = scratch("clean-launch");
    launch_and_kill_the_launcher(&dead, &base.join("dead"));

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
