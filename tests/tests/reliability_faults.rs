//! Faults injected into real multi-process runs (real `coordinator` and `agent` processes over
//! real iceoryx2 shared memory): a run either finishes correctly or stops everywhere with an
//! error that says what happened, and leaves nothing of itself behind for the next run.
//!
//! | fault | test |
//! |---|---|
//! | an agent killed with SIGKILL at 20 random ticks | `agent_killed_at_20_random_ticks_...` (long: `scripts/test.sh --long`) |
//! | an agent stopped with SIGSTOP | `agent_stopped_with_sigstop_...` |
//! | the coordinator killed with SIGKILL | `killed_coordinator_...` |
//! | an agent that reports a non-finite state | `agent_reporting_a_non_finite_state_...` |
//! | a foreign publisher on `varpi`, `clock`, `done` | `foreign_publishers_...` |
//! | three runs at once | `three_concurrent_runs_...` |
//! | leftovers of a crashed run, a live run with the same id | `leftovers_of_a_crashed_run_...`, `a_second_launch_...` |
//!
//! The only timing assertions are the liveness deadlines of the issue ("within 2 s"), as
//! bounded waits; other waits have generous limits so that a broken run fails instead of
//! hanging. The tests of this file run one at a time (they share the machine's two cores).

use dptco_tests::*;
use dptco_wire::message::{Done, EstimateHeader, WireTick};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// The liveness deadline of the issue.
const LIVENESS: Duration = Duration::from_secs(2);
/// Upper bound for a run to reach a point or to end; not a speed requirement.
const LIMIT: Duration = Duration::from_secs(120);

static SERIAL: Mutex<()> = Mutex::new(());

/// One test at a time: the liveness deadlines should not depend on what else runs.
fn serial() -> MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// The agent ids of the shipped six-agent scenarios.
const IDS: [u32; 6] = [1, 2, 3, 4, 5, 6];

/// Every agent's trajectory file of a stopped run ends with a whole line and is a prefix of
/// the reference trajectory (so every row is whole and correct), with a row for each of the
/// `ticks` ticks the coordinator completed (and possibly one more, of the tick in progress).
fn assert_trajectories_are_whole_prefixes(out: &Path, reference: &[String], ticks: usize) {
    for (i, id) in IDS.iter().enumerate() {
        let text = std::fs::read_to_string(out.join(format!("agent-{id}.csv"))).unwrap();
        assert!(text.ends_with('\n'), "agent {id}: half-written last line");
        assert!(
            reference[i].starts_with(&text),
            "agent {id}: the trajectory is not a prefix of the reference run"
        );
        let rows = text.lines().count() - 1;
        assert!(
            rows > ticks && rows <= ticks + 2,
            "agent {id}: {rows} rows for {ticks} completed ticks (plus the initial row)"
        );
    }
}

/// The trajectory files of an output directory.
fn trajectories(out: &Path) -> Vec<String> {
    IDS.iter()
        .map(|id| std::fs::read_to_string(out.join(format!("agent-{id}.csv"))).unwrap())
        .collect()
}

/// SplitMix64: reproducible kill points from a printed seed.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

/// SIGKILL of a random agent at 20 random ticks of one long run schedule, reusing one run id:
/// each time the coordinator detects the dead node and stops the run within 2 s (the stage
/// deadline is 5 s, so this is dead-node detection), every other process exits, the
/// launcher fails naming the agent, every trajectory file holds every completed tick as whole,
/// correct lines, nothing of the run remains, and the same run id runs again.
#[test]
#[ignore = "long (about a minute): 20 kill points; `scripts/test.sh --long` runs it"]
fn agent_killed_at_20_random_ticks_stops_the_run_within_2_s_every_time() {
    let _serial = serial();
    let quad = scenario("quadratic-ring6");
    let slow = ["--max-step", "0.002"];
    let reference_dir = scratch("kill20-reference");
    simulate(&quad, &reference_dir, &slow);
    let reference = trajectories(&reference_dir);
    let scheduled = summary(&reference_dir)["ticks"].as_u64().unwrap();
    let seed = std::env::var("DPTCO_KILL_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap()
                .as_nanos() as u64
        });
    eprintln!("kill points from DPTCO_KILL_SEED={seed}");
    let mut rng = Rng(seed);
    let run = run_id("kill20");
    let _guard = RunGuard(run.clone());
    for i in 0..20 {
        let victim = IDS[rng.below(6) as usize];
        // Rows of the victim's file (1 + completed ticks) when it is killed: after the first
        // tick, up to about two seconds into the run.
        let at = 2 + rng.below(6000) as usize;
        assert!((at as u64) < scheduled);
        let what = format!("kill {i}: agent {victim} at row {at}");
        let out = scratch(&format!("kill20-{i}"));
        let mut launcher = Proc::spawn(launch_command(&quad, &out, &run, &slow));
        assert!(
            wait_until(LIMIT, || rows_written(&out, victim) >= at),
            "{what}: the run did not get there: {}",
            launcher.stderr()
        );
        let coordinator = coordinator_pid(&run);
        let others: Vec<i32> = IDS
            .iter()
            .filter(|&&id| id != victim)
            .map(|&id| agent_pid(&run, id))
            .collect();
        signal(agent_pid(&run, victim), libc::SIGKILL);
        let killed = Instant::now();
        assert!(
            wait_until(LIVENESS, || !alive(coordinator)),
            "{what}: the coordinator did not stop the run within 2 s"
        );
        let stopped = killed.elapsed();
        assert!(
            wait_until(LIMIT, || others.iter().all(|&p| !alive(p))),
            "{what}: the other agents did not exit"
        );
        let all_gone = killed.elapsed();
        let (status, stderr) = launcher.finish(LIMIT, "launcher");
        assert!(!status.success(), "{what}: the launcher must fail");
        assert!(
            stderr.contains(&format!("agent {victim} died (its process is gone)")),
            "{what}: the error must name agent {victim}: {stderr}"
        );
        let s = summary(&out);
        assert_eq!(s["failure"]["agent"], victim, "{what}");
        let ticks = s["ticks"].as_u64().unwrap() as usize;
        assert_trajectories_are_whole_prefixes(&out, &reference, ticks);
        assert_nothing_left(&run, &what);
        eprintln!(
            "{what}: stopped at tick {ticks}, coordinator gone {stopped:?} and every agent {all_gone:?} after the kill"
        );
    }
    let out = scratch("kill20-final");
    let o = launch(&quad, &out, &run, &["--quiet"]);
    assert!(
        o.status.success(),
        "the same run id again: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(summary(&out)["max_varpi_error"].as_f64().unwrap() <= 1e-10);
    assert_nothing_left(&run, "the final run");
}

/// SIGSTOP (a hang) of agent 4: the stage deadline (1 s in this copy of the scenario) fires,
/// the run stops naming agent 4 and the launcher exits non-zero; once continued, agent 4
/// sees the abort and exits by itself (before the launcher's 3 s grace period ends), and
/// nothing of the run remains.
#[test]
fn agent_stopped_with_sigstop_hits_the_stage_deadline_and_nothing_remains() {
    let _serial = serial();
    let dir = scenario_copy("quadratic-ring6", "sigstop");
    edit(
        &dir.join("scenario.toml"),
        "[end]",
        "[runtime]\nstage_timeout_ms = 1000\n\n[end]",
    );
    let slow = ["--max-step", "0.002"];
    let reference_dir = scratch("sigstop-reference");
    simulate(&dir, &reference_dir, &slow);
    let reference = trajectories(&reference_dir);

    let out = scratch("sigstop");
    let run = run_id("sigstop");
    let _guard = RunGuard(run.clone());
    let mut launcher = Proc::spawn(launch_command(&dir, &out, &run, &slow));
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
        "the stage deadline did not stop the run"
    );
    assert!(
        wait_until(LIMIT, || others.iter().all(|&p| !alive(p))),
        "the other agents did not exit"
    );
    // The stopped agent is still there; continued, it finds the abort and exits by itself
    // (before the launcher's grace period would kill it).
    assert!(alive(victim), "the stopped agent is gone before SIGCONT");
    signal(victim, libc::SIGCONT);
    assert!(
        wait_until(LIMIT, || !alive(victim)),
        "agent 4 still alive after SIGCONT"
    );
    let (status, stderr) = launcher.finish(LIMIT, "launcher");
    assert!(!status.success(), "the launcher must fail");
    assert!(
        stderr.contains("agent 4 missed the stage deadline"),
        "the error must name agent 4: {stderr}"
    );
    assert!(
        stderr.contains("[agent 4] agent 4: error: waiting for the"),
        "agent 4 must exit by itself once continued: {stderr}"
    );
    let s = summary(&out);
    assert_eq!(s["failure"]["agent"], 4);
    let ticks = s["ticks"].as_u64().unwrap() as usize;
    assert_trajectories_are_whole_prefixes(&out, &reference, ticks);
    assert_nothing_left(&run, "after SIGSTOP");
}

/// SIGKILL of the coordinator: every agent notices within 2 s and exits with status 1 and a
/// message naming the coordinator; `cleanup_run` then leaves nothing. First with the
/// processes started by hand (to see each agent's exit status), then under the launcher,
/// which fails naming the coordinator and cleans up by itself.
#[test]
fn killed_coordinator_makes_every_agent_exit_within_2_s() {
    let _serial = serial();
    let quad = scenario("quadratic-ring6");
    let out = scratch("coordinator-kill");
    let run = run_id("ckill");
    let _guard = RunGuard(run.clone());
    let common = |c: &mut Command| {
        c.arg("--scenario")
            .arg(&quad)
            .args(["--max-step", "0.002", "--run", &run, "--out"])
            .arg(&out);
    };
    let mut command = Command::new(bin("coordinator"));
    command.arg("run");
    common(&mut command);
    let mut coordinator = Proc::spawn(command);
    assert!(
        wait_until(LIMIT, || coordinator
            .stdout()
            .contains("dptco-services-ready")),
        "the coordinator did not create the services: {}",
        coordinator.stderr()
    );
    let mut agents: Vec<Proc> = IDS
        .iter()
        .map(|id| {
            let mut command = Command::new(bin("agent"));
            command.args(["--id", &id.to_string()]);
            common(&mut command);
            Proc::spawn(command)
        })
        .collect();
    coordinator.wait_for_rows(&out, 1, 200, LIMIT);
    signal(coordinator.pid(), libc::SIGKILL);
    let killed = Instant::now();
    for (agent, id) in agents.iter_mut().zip(IDS) {
        let left = LIVENESS.saturating_sub(killed.elapsed());
        let status = agent.wait_for(left);
        assert!(
            status.is_some(),
            "agent {id} still running 2 s after the coordinator was killed"
        );
        let (status, stderr) = agent.finish(LIMIT, "agent");
        assert_eq!(status.code(), Some(1), "agent {id}: {stderr}");
        assert!(
            stderr.contains(&format!(
                "agent {id}: error: waiting for the clock: coordinator of run \"{run}\" is"
            )),
            "agent {id} must name the coordinator: {stderr}"
        );
    }
    let (status, _) = coordinator.finish(LIMIT, "coordinator");
    assert!(!status.success());
    dptco_iox::cleanup_run(&run).expect("cleanup after the run");
    assert_nothing_left(&run, "after killing the coordinator");

    // The same under the launcher.
    let out = scratch("coordinator-kill-launch");
    let mut launcher = Proc::spawn(launch_command(&quad, &out, &run, &["--max-step", "0.002"]));
    launcher.wait_for_rows(&out, 1, 200, LIMIT);
    let agents: Vec<i32> = IDS.iter().map(|&id| agent_pid(&run, id)).collect();
    signal(coordinator_pid(&run), libc::SIGKILL);
    assert!(
        wait_until(LIVENESS, || agents.iter().all(|&p| !alive(p))),
        "agents still running 2 s after the coordinator was killed"
    );
    let (status, stderr) = launcher.finish(LIMIT, "launcher");
    assert!(!status.success());
    assert!(
        stderr.contains("coordinator failed (signal: 9 (SIGKILL))"),
        "the launcher must name the coordinator: {stderr}"
    );
    for id in IDS {
        assert!(
            stderr.contains(&format!("[agent {id}] agent {id}: error: waiting for the clock: coordinator of run \"{run}\" is")),
            "agent {id} must name the coordinator: {stderr}"
        );
    }
    assert_nothing_left(&run, "after killing the coordinator under the launcher");
    dptco_iox::cleanup_run(&run).expect("nothing to clean");
}

/// The in-process simulator's run of a scenario, through the library (the `simulate` binary
/// refuses an unstable step before it runs): its trajectory files in `out`, and its failure,
/// tick count and per-agent last states as in a `summary.json`.
fn simulate_in_process(dir: &Path, out: &Path) -> Value {
    use dptco_formats::output::{AgentOutcome, TrajectoryWriter};
    use dptco_formats::scenario::{Overrides, Scenario};
    let scenario = Scenario::load(dir, &Overrides::default()).unwrap();
    let privates = scenario.load_all_private().unwrap();
    let sim = dptco_protocol::simulate::run(&scenario, &privates, None, |_, _| {}).unwrap();
    let mut per_agent = Vec::new();
    for (i, p) in privates.iter().enumerate() {
        let rows = &sim.rows[i];
        let mut writer = TrajectoryWriter::create(out, p.id, &rows[0]).unwrap();
        for row in rows {
            writer.write(row).unwrap();
        }
        writer.finish().unwrap();
        let o = AgentOutcome::from_rows(p.id, rows, sim.peak_u[i]);
        per_agent.push(serde_json::json!({
            "id": p.id,
            "t_final": o.t_final,
            "y_final": o.y_final,
            "varpi_final": o.varpi_final,
        }));
    }
    let failure = sim.failure.expect("the simulation stops too");
    let record = serde_json::json!({
        "failure": { "agent": failure.agent, "tick": failure.tick, "stage": failure.stage },
        "ticks": sim.ticks,
        "per_agent": per_agent,
    });
    // Through text, as a summary.json is read: serde_json's float parser may round the
    // last bit of a huge number differently from the value it printed.
    serde_json::from_str(&record.to_string()).unwrap()
}

/// Agent 3's objective is positive definite but too stiff for the generator's step (Hessian
/// 30 I, `h` about 0.1 in `s`: outside RK4's stability region), so the run diverges and agent
/// 3's state overflows in the middle of the run (tick 1170 of 2073). The pre-flight, which
/// knows `lambda_N` and every Hessian, refuses the step (exit code 2); without it
/// (`--no-preflight`: each agent knows only its own objective) the run starts, agent 3 reports
/// the non-finite state, the run stops cleanly and the summary (completed by
/// `coordinator summarize`) records the agent, the tick and every agent's last finite state,
/// as the in-process simulator does.
#[test]
fn agent_reporting_a_non_finite_state_stops_the_run_and_the_summary_records_it() {
    let _serial = serial();
    let dir = scenario_copy("quadratic-ring6", "nonfinite");
    std::fs::write(
        dir.join("private/agent-3.toml"),
        "id = 3\n\n[objective]\nfamily = \"quadratic\"\na = [[15.0, 0.0], [0.0, 15.0]]\n\
         b = [-1.5, 1.0]\n\n[generator]\nvarpi0 = [-1.0, 2.0]\np0 = [0.0, 0.0]\n",
    )
    .unwrap();
    let reference = scratch("nonfinite-simulated");
    let refused = scratch("nonfinite-refused").join("out");
    let o = launch(&dir, &refused, &run_id("nonfiniterefused"), &["--quiet"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "the pre-flight refuses: {stderr}");
    assert!(
        stderr.contains("field `schedule.max_step`") && stderr.contains("stability region"),
        "{stderr}"
    );
    let simulated = simulate_in_process(&dir, &reference);

    let out = scratch("nonfinite");
    let run = run_id("nonfinite");
    let _guard = RunGuard(run.clone());
    let o = launch(&dir, &out, &run, &["--quiet", "--no-preflight"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    let o = coordinator(&[
        "summarize",
        "--scenario",
        dir.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        o.status.success(),
        "summarize: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        stderr.contains("agent 3 reported a non-finite state"),
        "the error must name agent 3: {stderr}"
    );
    assert!(
        stderr.contains("[agent 3] agent 3: error: tick ")
            && stderr.contains("last finite state at t = "),
        "agent 3 says where it stopped: {stderr}"
    );
    let s = summary(&out);
    let failure = &s["failure"];
    assert_eq!(failure["agent"], 3);
    assert_eq!(failure["tick"], simulated["failure"]["tick"]);
    assert_eq!(failure["stage"], simulated["failure"]["stage"]);
    assert_eq!(s["ticks"], simulated["ticks"]);
    assert!(s["ticks"].as_u64() < s["scheduled_ticks"].as_u64());
    let tick = failure["tick"].as_u64().unwrap();
    for (a, b) in s["per_agent"]
        .as_array()
        .unwrap()
        .iter()
        .zip(simulated["per_agent"].as_array().unwrap())
    {
        let id = a["id"].as_u64().unwrap() as u32;
        let (header, rows) = csv(&out, id);
        assert!(
            rows.iter().flatten().all(|x| x.is_finite()),
            "agent {id}: non-finite row"
        );
        // One row per completed tick, plus the row of the failing tick for agents that
        // completed its last stage.
        let n = rows.len() as u64;
        assert!(n == tick + 1 || n == tick + 2, "agent {id}: {n} rows");
        // The summary's last state is the last row of the file (up to the last bit, which
        // serde_json's float parser may round differently).
        let last = rows.last().unwrap();
        let col = |name: &str| header.iter().position(|h| h == name).unwrap();
        let same = |json: &Value, x: f64| {
            let v = json.as_f64().expect("a number");
            v.is_finite() && (v - x).abs() <= 1e-15 * x.abs()
        };
        assert!(same(&a["t_final"], last[col("t")]), "agent {id}: t_final");
        for c in 0..2 {
            let (y, varpi) = (format!("y{}", c + 1), format!("varpi{}", c + 1));
            assert!(same(&a["y_final"][c], last[col(&y)]), "agent {id}: {y}");
            assert!(
                same(&a["varpi_final"][c], last[col(&varpi)]),
                "agent {id}: {varpi}"
            );
        }
        // The same rows as the simulator, which stops in the middle of the failing round.
        let processes = std::fs::read_to_string(out.join(format!("agent-{id}.csv"))).unwrap();
        let simulated = std::fs::read_to_string(reference.join(format!("agent-{id}.csv"))).unwrap();
        assert!(
            processes.starts_with(&simulated) || simulated.starts_with(&processes),
            "agent {id}: the rows differ from the simulator's"
        );
        if id == 3 {
            for key in ["t_final", "y_final", "varpi_final"] {
                assert_eq!(
                    a[key], b[key],
                    "agent 3: {key} differs from the simulator's"
                );
            }
            let t = a["t_final"].as_f64().unwrap();
            eprintln!(
                "agent 3 stopped at tick {tick} stage {}; last finite state at t = {t}: y = {}",
                failure["stage"], a["y_final"]
            );
        }
    }
    assert_nothing_left(&run, "after the non-finite stop");
}

/// Tries to add a publisher to a service of a live run, as a foreign process would; returns
/// iceoryx2's refusal.
fn foreign_publisher_refusal<P>(
    node: &Node<dptco_iox::Svc>,
    name: &str,
    open: impl Fn(&Node<dptco_iox::Svc>, &ServiceName) -> Result<P, Box<dyn std::fmt::Debug>>,
) -> String {
    let service = ServiceName::new(name).unwrap();
    let result = open(node, &service);
    match result {
        Ok(_) => panic!("a foreign publisher on {name} was accepted"),
        Err(e) => {
            let e = format!("{e:?}");
            eprintln!("foreign publisher on {name} refused: {e}");
            e
        }
    }
}

/// Opens a pub/sub service of single `T` values and tries to add a publisher to it.
fn single_value_publisher<T: std::fmt::Debug + ZeroCopySend>(
    node: &Node<dptco_iox::Svc>,
    service: &ServiceName,
) -> Result<Publisher<dptco_iox::Svc, T, ()>, Box<dyn std::fmt::Debug>> {
    node.service_builder(service)
        .publish_subscribe::<T>()
        .open()
        .expect("a foreign process may open the service")
        .publisher_builder()
        .create()
        .map_err(|e| Box::new(e) as Box<dyn std::fmt::Debug>)
}

/// A foreign process (here: this test, with the run's own iceoryx2 configuration) tries to
/// publish on agent 1's `varpi` service, on the clock and on the done service during a run:
/// each is refused, because each service admits exactly its own publishers; the refusal is
/// the foreign side's error, printed here. The run finishes with exactly the trajectories of
/// the same run alone.
#[test]
fn foreign_publishers_on_varpi_and_clock_are_refused_and_the_run_is_unaffected() {
    let _serial = serial();
    let quad = scenario("quadratic-ring6");
    let steps = ["--max-step", "0.01"];
    let alone = scratch("foreign-alone");
    let o = launch(&quad, &alone, &run_id("foreignalone"), &steps);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let out = scratch("foreign");
    let run = run_id("foreign");
    let _guard = RunGuard(run.clone());
    let mut launcher = Proc::spawn(launch_command(&quad, &out, &run, &steps));
    launcher.wait_for_rows(&out, 1, 100, LIMIT);
    {
        let config = dptco_iox::iceoryx_config(&run).unwrap();
        let node = NodeBuilder::new()
            .name(&NodeName::new("intruder").unwrap())
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<dptco_iox::Svc>()
            .unwrap();
        let varpi = foreign_publisher_refusal(&node, &format!("dptco/{run}/varpi/0"), |n, s| {
            let service = n
                .service_builder(s)
                .publish_subscribe::<[f64]>()
                .user_header::<EstimateHeader>()
                .open()
                .expect("a foreign process may open the service");
            service
                .publisher_builder()
                .initial_max_slice_len(2)
                .create()
                .map_err(|e| Box::new(e) as Box<dyn std::fmt::Debug>)
        });
        let clock = foreign_publisher_refusal(
            &node,
            &format!("dptco/{run}/clock"),
            single_value_publisher::<WireTick>,
        );
        let done = foreign_publisher_refusal(
            &node,
            &format!("dptco/{run}/done"),
            single_value_publisher::<Done>,
        );
        for e in [&varpi, &clock, &done] {
            assert!(e.contains("ExceedsMaxSupportedPublishers"), "{e}");
        }
    }
    assert!(
        launcher.wait_for(Duration::ZERO).is_none(),
        "the run ended before the intrusion: the test proves nothing"
    );
    let (status, stderr) = launcher.finish(LIMIT, "launcher");
    assert!(status.success(), "the run must be unaffected: {stderr}");
    assert_eq!(
        trajectories(&out),
        trajectories(&alone),
        "trajectories differ"
    );
    assert_eq!(summary(&out)["z_star"], summary(&alone)["z_star"]);
    assert_nothing_left(&run, "after the intrusion");
}

/// Three runs with different run ids at once, on the ring, the path and the star: all three
/// finish with exactly the trajectories each gives alone.
#[test]
fn three_concurrent_runs_on_different_topologies_match_the_runs_alone() {
    let _serial = serial();
    let quad = scenario("quadratic-ring6");
    let graphs = ["ring6", "path6", "star6"];
    let flags: Vec<Vec<String>> = graphs
        .iter()
        .map(|g| {
            vec![
                "--topology".to_string(),
                topology(g).to_str().unwrap().to_string(),
            ]
        })
        .collect();
    let flags: Vec<Vec<&str>> = flags
        .iter()
        .map(|f| f.iter().map(String::as_str).collect())
        .collect();
    let alone: Vec<PathBuf> = graphs
        .iter()
        .zip(&flags)
        .map(|(g, f)| {
            let out = scratch(&format!("three-alone-{g}"));
            let o = launch(&quad, &out, &run_id("threealone"), f);
            assert!(
                o.status.success(),
                "{g} alone: {}",
                String::from_utf8_lossy(&o.stderr)
            );
            out
        })
        .collect();
    let runs: Vec<String> = graphs.iter().map(|_| run_id("three")).collect();
    let _guards: Vec<RunGuard> = runs.iter().map(|r| RunGuard(r.clone())).collect();
    let outs: Vec<PathBuf> = graphs
        .iter()
        .map(|g| scratch(&format!("three-{g}")))
        .collect();
    let mut launchers: Vec<Proc> = outs
        .iter()
        .zip(&runs)
        .zip(&flags)
        .map(|((out, run), f)| Proc::spawn(launch_command(&quad, out, run, f)))
        .collect();
    for (((launcher, g), out), (alone, run)) in launchers
        .iter_mut()
        .zip(graphs)
        .zip(&outs)
        .zip(alone.iter().zip(&runs))
    {
        let (status, stderr) = launcher.finish(LIMIT, g);
        assert!(status.success(), "{g}: {stderr}");
        assert_eq!(
            trajectories(out),
            trajectories(alone),
            "{g}: differs from alone"
        );
        let (s, a): (Value, Value) = (summary(out), summary(alone));
        assert_eq!(s["topology"], g);
        for key in ["z_star", "max_varpi_error", "max_output_error", "ticks"] {
            assert_eq!(s[key], a[key], "{g}: {key}");
        }
        assert_nothing_left(run, g);
    }
    let traj: Vec<Vec<String>> = outs.iter().map(|o| trajectories(o)).collect();
    assert!(
        traj[0] != traj[1] && traj[1] != traj[2] && traj[0] != traj[2],
        "different graphs must give different trajectories"
    );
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

/// A second launch with the run id of a live run is refused, naming the live nodes, and
/// touches nothing of the live run, which finishes normally.
#[test]
fn a_second_launch_with_the_id_of_a_live_run_is_refused_and_the_live_run_is_unaffected() {
    let _serial = serial();
    let quad = scenario("quadratic-ring6");
    let steps = ["--max-step", "0.01"];
    let run = run_id("twice");
    let _guard = RunGuard(run.clone());
    let first = scratch("twice-first");
    let mut launcher = Proc::spawn(launch_command(&quad, &first, &run, &steps));
    launcher.wait_for_rows(&first, 1, 100, LIMIT);
    let second = scratch("twice-second");
    let o = launch(&quad, &second, &run, &steps);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "run \"{run}\" is still in use by live iceoryx2 nodes"
        )),
        "the refusal must say why: {stderr}"
    );
    assert!(
        !second.join("agent-1.csv").exists(),
        "no agent of the second run may start"
    );
    let (status, stderr) = launcher.finish(LIMIT, "first launcher");
    assert!(
        status.success(),
        "the live run must be unaffected: {stderr}"
    );
    let reference = scratch("twice-reference");
    simulate(&quad, &reference, &steps);
    assert_eq!(trajectories(&first), trajectories(&reference));
    assert_nothing_left(&run, "after both launches");
}
