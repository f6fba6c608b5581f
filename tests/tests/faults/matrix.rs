//! The fault table, written once: each fault over transport {iceoryx2, zenoh} x protocol
//! {per-stage, per-tick} x pace {asfast, realtime:0.1}.
//!
//! | fault | how it is found | the run stops | named in the error |
//! |---|---|---|---|
//! | `agent-killed`: SIGKILL of a random agent at a random row | dead-node detection (iceoryx2: the process is gone; zenoh: its session closes) | within 2 s (the stage deadline is 5 s) | the agent, `died` / `left the run` |
//! | `agent-stopped`: SIGSTOP of a random agent (a hang) | iceoryx2: the stage deadline (1 s here); zenoh: the lease (1 s here, deadline 30 s) | zenoh: within the lease and 2 s | the agent alone, not those that waited for it; continued, it exits by itself |
//! | `coordinator-killed`: SIGKILL of the coordinator under the launcher | every agent on its own | every agent within 2 s | the coordinator, by the launcher and by every agent |
//! | `coordinator-killed-by-hand`: the same, processes started without the launcher | every agent on its own | every agent within 2 s, exit status 1 | the coordinator, by every agent |
//! | `non-finite`: agent 3 too stiff for the step, without the pre-flight | agent 3's own check | at the simulator's tick and stage | agent 3, and the summary holds every agent's last finite state |
//!
//! After each stop every trajectory file ends with a whole line and is a prefix of the
//! in-process reference run (so every row is whole and exact), and nothing of the run is
//! left: no process, no shared memory, no iceoryx2 file, no zenoh session on its port. One
//! run id serves every case (a killed run's id is free again) and a last clean run with it.
//!
//! The default run takes a seeded sample of 10 cases: each fault once over each transport,
//! such that every transport x protocol x pace triple and every fault x protocol and
//! fault x pace pair occurs. `DPTCO_FAULT_SEED` (printed) replays a sample; it also draws
//! each case's victim and kill row. `DPTCO_FAULT_SAMPLE=all` runs the whole table
//! (`scripts/faults.sh`), `DPTCO_FAULT_SAMPLE=agent-killed/zenoh/per-tick/asfast,...` the
//! cases named. Every case runs even after one fails; the test then fails listing them.

use dptco_tests::*;
use serde_json::Value;
use std::fmt;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// A schedule long enough to catch a run in the middle (103 617 ticks).
const SLOW: [&str; 2] = ["--max-step", "0.002"];
/// The zenoh lease of the hang's scenario copy.
const LEASE: Duration = Duration::from_millis(1000);

/// What goes wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Fault {
    AgentKilled,
    AgentStopped,
    CoordinatorKilled,
    CoordinatorKilledByHand,
    NonFinite,
}

const FAULTS: [Fault; 5] = [
    Fault::AgentKilled,
    Fault::AgentStopped,
    Fault::CoordinatorKilled,
    Fault::CoordinatorKilledByHand,
    Fault::NonFinite,
];

impl Fault {
    fn name(self) -> &'static str {
        match self {
            Fault::AgentKilled => "agent-killed",
            Fault::AgentStopped => "agent-stopped",
            Fault::CoordinatorKilled => "coordinator-killed",
            Fault::CoordinatorKilledByHand => "coordinator-killed-by-hand",
            Fault::NonFinite => "non-finite",
        }
    }
}

/// Between the processes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Transport {
    Iceoryx2,
    Zenoh,
}

const TRANSPORTS: [Transport; 2] = [Transport::Iceoryx2, Transport::Zenoh];
const PROTOCOLS: [&str; 2] = ["per-stage", "per-tick"];
const PACES: [&str; 2] = ["asfast", "realtime:0.1"];

impl Transport {
    fn name(self) -> &'static str {
        match self {
            Transport::Iceoryx2 => "iceoryx2",
            Transport::Zenoh => "zenoh",
        }
    }

    /// The coordinator's words for an agent whose process is gone.
    fn gone(self, agent: u32) -> String {
        match self {
            Transport::Iceoryx2 => format!("agent {agent} died (its process is gone)"),
            Transport::Zenoh => format!("agent {agent} left the run"),
        }
    }

    /// A link for processes of this transport, its run key (zenoh) in `dir`.
    fn link(self, dir: &Path) -> Link {
        match self {
            Transport::Iceoryx2 => Link::Iceoryx2,
            Transport::Zenoh => Link::zenoh(dir),
        }
    }
}

/// One row of the table, with the victim and the row at which the fault comes.
#[derive(Debug, Clone)]
struct Case {
    fault: Fault,
    transport: Transport,
    protocol: &'static str,
    pace: &'static str,
    /// The agent at fault (the one killed or stopped; 3 for `non-finite`).
    victim: u32,
    /// The fault comes once the victim (agent 1 for a coordinator fault) wrote this many rows.
    at: usize,
}

impl fmt::Display for Case {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}/{}/{}/{}",
            self.fault.name(),
            self.transport.name(),
            self.protocol,
            self.pace
        )
    }
}

/// SplitMix64: reproducible draws from a printed seed.
pub(super) struct Rng(pub(super) u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    pub(super) fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// The seed in `var`, or one drawn from the clock; printed either way.
pub(super) fn seed(var: &str) -> u64 {
    let seed = std::env::var(var)
        .ok()
        .map(|s| {
            s.parse()
                .unwrap_or_else(|_| panic!("{var}={s:?} is not an unsigned integer"))
        })
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap()
                .as_nanos() as u64
        });
    eprintln!("{var}={seed}");
    seed
}

/// Every case of the table; each case's victim and row come from `seed` and its place in the
/// table only, so that a case named alone replays as it ran in a sample.
fn table(seed: u64) -> Vec<Case> {
    let mut cases = Vec::new();
    for fault in FAULTS {
        for transport in TRANSPORTS {
            for protocol in PROTOCOLS {
                for pace in PACES {
                    let mut rng =
                        Rng(seed ^ (cases.len() as u64).wrapping_mul(0xA24B_AED4_963E_E407));
                    let (victim, at) = match fault {
                        Fault::NonFinite => (3, 0),
                        // After the first tick, in the first second or so of the run.
                        _ => (IDS[rng.below(IDS.len())], 2 + rng.below(600)),
                    };
                    cases.push(Case {
                        fault,
                        transport,
                        protocol,
                        pace,
                        victim,
                        at,
                    });
                }
            }
        }
    }
    cases
}

/// The default sample: for each fault, the four (protocol, pace) pairs in an order drawn from
/// `seed`; the fault's iceoryx2 case takes one pair, its zenoh case the opposite of both. The
/// first four faults use the four pairs once each, so each transport sees all four.
fn sample(seed: u64) -> Vec<Case> {
    let mut rng = Rng(seed);
    let mut pairs = [(0, 0), (0, 1), (1, 0), (1, 1)];
    for i in (1..pairs.len()).rev() {
        pairs.swap(i, rng.below(i + 1));
    }
    let all = table(seed);
    let mut chosen = Vec::new();
    for (f, fault) in FAULTS.iter().enumerate() {
        let (p, q) = if f < pairs.len() {
            pairs[f]
        } else {
            (rng.below(2), rng.below(2))
        };
        for (transport, (p, q)) in TRANSPORTS.into_iter().zip([(p, q), (1 - p, 1 - q)]) {
            let case = all.iter().find(|c| {
                c.fault == *fault
                    && c.transport == transport
                    && c.protocol == PROTOCOLS[p]
                    && c.pace == PACES[q]
            });
            chosen.push(case.expect("every combination is in the table").clone());
        }
    }
    chosen
}

/// The cases `DPTCO_FAULT_SAMPLE` asks for (see the module's documentation).
fn selected(seed: u64) -> Vec<Case> {
    match std::env::var("DPTCO_FAULT_SAMPLE").ok().as_deref() {
        None | Some("") | Some("pairs") => sample(seed),
        Some("all") => table(seed),
        Some(names) => {
            let all = table(seed);
            names
                .split(',')
                .map(|name| {
                    all.iter()
                        .find(|c| c.to_string() == name.trim())
                        .unwrap_or_else(|| {
                            panic!(
                                "DPTCO_FAULT_SAMPLE: no case {name:?}; the cases are fault/transport/protocol/pace, e.g. {}",
                                all[0]
                            )
                        })
                        .clone()
                })
                .collect()
        }
    }
}

/// What every case needs: the scenario copies and the in-process references.
struct Ctx {
    /// `quadratic-ring6` as shipped (stage deadline 5 s).
    plain: PathBuf,
    /// With a 1 s stage deadline: a hang over iceoryx2 is found by the deadline.
    deadline: PathBuf,
    /// With a 1 s lease and a 30 s stage deadline: a hang over zenoh is found by the lease.
    lease: PathBuf,
    /// Agent 3 too stiff for the step ([`stiff_scenario`]).
    stiff: PathBuf,
    /// `plain`'s trajectories at [`SLOW`], in process.
    reference: Vec<String>,
    /// `stiff` run in process: its trajectory files.
    stiff_out: PathBuf,
    /// `stiff` run in process: failure, ticks and last states, as in a `summary.json`.
    stiff_record: Value,
}

impl Ctx {
    fn new() -> Ctx {
        let runtime = |label: &str, lines: &str| {
            let dir = scenario_copy("quadratic-ring6", label);
            edit(
                &dir.join("scenario.toml"),
                "[end]",
                &format!("[runtime]\n{lines}\n\n[end]"),
            );
            dir
        };
        let reference_dir = scratch("fault-reference");
        simulate(&scenario("quadratic-ring6"), &reference_dir, &SLOW);
        let stiff = stiff_scenario("fault-stiff");
        let stiff_out = scratch("fault-stiff-simulated");
        let stiff_record = simulate_in_process(&stiff, &stiff_out);
        Ctx {
            plain: scenario("quadratic-ring6"),
            deadline: runtime("fault-deadline", "stage_timeout_ms = 1000"),
            lease: runtime(
                "fault-lease",
                &format!(
                    "stage_timeout_ms = 30000\nzenoh_lease_ms = {}",
                    LEASE.as_millis()
                ),
            ),
            stiff,
            reference: trajectories(&reference_dir),
            stiff_out,
            stiff_record,
        }
    }
}

/// The in-process simulator's run of a scenario, through the library (the `simulate` binary
/// refuses an unstable step before it runs): its trajectory files in `out`, and its failure,
/// tick count and per-agent last states as in a `summary.json`.
fn simulate_in_process(dir: &Path, out: &Path) -> Value {
    use dptco_formats::output::{AgentOutcome, TrajectoryWriter};
    let (scenario, privates) = load_all(dir, &Default::default());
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

/// The flags of `case`'s processes: its protocol (`coordinator` only) and pace, the slow
/// schedule unless it is the stiff run.
fn flags(case: &Case, coordinator: bool) -> Vec<&'static str> {
    let mut flags = Vec::new();
    if case.fault != Fault::NonFinite {
        flags.extend(SLOW);
    }
    if coordinator {
        flags.extend(["--protocol", case.protocol]);
    }
    flags.extend(["--pace", case.pace]);
    flags
}

/// `coordinator launch` of `case` (with `extra` flags) over `link`.
fn spawn_launch_of(
    case: &Case,
    scenario: &Path,
    out: &Path,
    run: &str,
    link: &Link,
    extra: &[&str],
) -> Proc {
    // The fault table is today's fail-stop; `recovery` restarts.
    let mut all = flags(case, true);
    all.extend(["--restarts", "0"]);
    if let Link::Zenoh { endpoint, .. } = link {
        all.extend(["--transport", "zenoh", "--listen", endpoint.as_str()]);
    }
    all.extend_from_slice(extra);
    Proc::spawn(launch_command(scenario, out, run, &all))
}

/// The pids of every agent of `run` but `victim`.
fn other_agents(run: &str, victim: u32) -> Vec<i32> {
    IDS.iter()
        .filter(|&&id| id != victim)
        .map(|&id| agent_pid(run, id))
        .collect()
}

/// What `summary.json` of a stopped run of `case` must say: `culprit` stopped it.
fn assert_failure_recorded(s: &Value, case: &Case, culprit: u32) {
    assert_eq!(s["failure"]["agent"], culprit, "{case}: {}", s["failure"]);
    assert_eq!(s["mode"], "processes", "{case}");
    assert_eq!(s["protocol"], case.protocol, "{case}");
    assert_eq!(s["transport"], case.transport.name(), "{case}");
}

/// SIGKILL of the victim mid-run: the coordinator finds the dead node and stops the run
/// within 2 s naming it (`died` or `left the run`: dead-node detection, not the 5 s stage
/// deadline, and not one of the agents that waited for its estimate); every other agent
/// exits; the trajectories are whole, exact prefixes; nothing is left.
fn agent_killed(ctx: &Ctx, case: &Case, run: &str) {
    let out = scratch("fault-agent-killed");
    let link = case.transport.link(&out);
    let mut launcher = spawn_launch_of(case, &ctx.plain, &out, run, &link, &[]);
    launcher.wait_for_rows(&out, case.victim, case.at, LIMIT);
    let coordinator = coordinator_pid(run);
    let others = other_agents(run, case.victim);
    signal(agent_pid(run, case.victim), libc::SIGKILL);
    let killed = Instant::now();
    assert!(
        wait_until(LIVENESS, || !alive(coordinator)),
        "{case}: the coordinator did not stop the run within 2 s"
    );
    let stopped = killed.elapsed();
    assert!(
        wait_until(LIMIT, || others.iter().all(|&p| !alive(p))),
        "{case}: the other agents did not exit"
    );
    let (status, stderr) = launcher.finish(LIMIT, "launcher");
    assert!(!status.success(), "{case}: the launcher must fail");
    let gone = case.transport.gone(case.victim);
    assert!(
        stderr.contains(&gone),
        "{case}: the error must say `{gone}`: {stderr}"
    );
    let s = summary(&out);
    assert_failure_recorded(&s, case, case.victim);
    let ticks = s["ticks"].as_u64().unwrap() as usize;
    assert_whole_prefixes(&out, &ctx.reference, Some(ticks), &case.to_string());
    assert_nothing_left_over(run, &link, &case.to_string());
    eprintln!(
        "{case}: agent {} killed at row {}+, stopped at tick {ticks}, the coordinator gone {stopped:?} after the kill",
        case.victim, case.at
    );
}

/// SIGSTOP of the victim (a hang). Over iceoryx2 the stage deadline (1 s) names it alone
/// (its neighbours wait for its estimate and say so, but are not named); over zenoh its
/// connection stays open and the lease (1 s, with a stage deadline of 30 s) stops the run
/// within the lease and 2 s. Every other agent exits at the abort; the stopped agent is still
/// there, and once continued it exits by itself; the trajectories are whole, exact prefixes;
/// nothing is left.
fn agent_stopped(ctx: &Ctx, case: &Case, run: &str) {
    let v = case.victim;
    let out = scratch("fault-agent-stopped");
    let link = case.transport.link(&out);
    let scenario = match case.transport {
        Transport::Iceoryx2 => &ctx.deadline,
        Transport::Zenoh => &ctx.lease,
    };
    let mut launcher = spawn_launch_of(case, scenario, &out, run, &link, &[]);
    launcher.wait_for_rows(&out, v, case.at, LIMIT);
    let coordinator = coordinator_pid(run);
    let victim = agent_pid(run, v);
    let others = other_agents(run, v);
    signal(victim, libc::SIGSTOP);
    let stopped = Instant::now();
    let (bound, found_by) = match case.transport {
        Transport::Iceoryx2 => (LIMIT, "the stage deadline"),
        Transport::Zenoh => (LEASE + LIVENESS, "the lease"),
    };
    assert!(
        wait_until(bound, || !alive(coordinator)),
        "{case}: {found_by} did not stop the run within {bound:?}"
    );
    let after = stopped.elapsed();
    if case.transport == Transport::Zenoh {
        assert!(
            after >= LEASE / 2,
            "{case}: the run stopped before the lease could expire ({after:?}): not the lease"
        );
    }
    assert!(
        wait_until(LIMIT, || others.iter().all(|&p| !alive(p))),
        "{case}: the other agents did not exit"
    );
    assert!(
        alive(victim),
        "{case}: the stopped agent is gone before SIGCONT"
    );
    signal(victim, libc::SIGCONT);
    assert!(
        wait_until(LIMIT, || !alive(victim)),
        "{case}: agent {v} still alive after SIGCONT"
    );
    let (status, stderr) = launcher.finish(LIMIT, "launcher");
    assert!(!status.success(), "{case}: the launcher must fail");
    // Over iceoryx2 the continued agent reads the abort; over zenoh its session may find
    // the coordinator gone first.
    let (named, own) = match case.transport {
        Transport::Iceoryx2 => (
            format!("agent {v} missed the stage deadline"),
            format!("[agent {v}] agent {v}: error: waiting for the"),
        ),
        Transport::Zenoh => (
            case.transport.gone(v),
            format!("[agent {v}] agent {v}: error"),
        ),
    };
    assert!(
        stderr.contains(&named),
        "{case}: the error must name agent {v} alone (`{named}`): {stderr}"
    );
    assert!(
        stderr.contains(&own)
            && (case.transport == Transport::Zenoh
                || stderr.contains("was aborted by the coordinator")),
        "{case}: agent {v} must exit by itself once continued: {stderr}"
    );
    let s = summary(&out);
    assert_failure_recorded(&s, case, v);
    let ticks = s["ticks"].as_u64().unwrap() as usize;
    assert_whole_prefixes(&out, &ctx.reference, Some(ticks), &case.to_string());
    assert_nothing_left_over(run, &link, &case.to_string());
    eprintln!("{case}: agent {v} stopped, {found_by} stopped the run {after:?} later");
}

/// The message with which agent `id` of `run` names the dead coordinator.
fn coordinator_gone(transport: Transport, id: u32, run: &str, stderr: &str) -> bool {
    match transport {
        Transport::Iceoryx2 => {
            stderr.contains(&format!("agent {id}: error: waiting for the"))
                && stderr.contains(&format!("coordinator of run \"{run}\" is"))
        }
        Transport::Zenoh => {
            stderr.contains(&format!("agent {id}: error"))
                && stderr.contains(&format!("the coordinator of run \"{run}\" left"))
        }
    }
}

/// SIGKILL of the coordinator under the launcher: every agent notices by itself and exits
/// within 2 s naming the coordinator (the launcher's grace period is 3 s), the launcher
/// fails naming it, the trajectories are whole, exact prefixes, and the launcher's cleanup
/// leaves nothing.
fn coordinator_killed(ctx: &Ctx, case: &Case, run: &str) {
    let out = scratch("fault-coordinator-killed");
    let link = case.transport.link(&out);
    let mut launcher = spawn_launch_of(case, &ctx.plain, &out, run, &link, &[]);
    launcher.wait_for_rows(&out, 1, case.at, LIMIT);
    let agents: Vec<i32> = IDS.iter().map(|&id| agent_pid(run, id)).collect();
    signal(coordinator_pid(run), libc::SIGKILL);
    let killed = Instant::now();
    assert!(
        wait_until(LIVENESS, || agents.iter().all(|&p| !alive(p))),
        "{case}: agents still running 2 s after the coordinator was killed"
    );
    let gone = killed.elapsed();
    let (status, stderr) = launcher.finish(LIMIT, "launcher");
    assert!(!status.success(), "{case}: the launcher must fail");
    assert!(
        stderr.contains("coordinator failed (signal: 9 (SIGKILL))"),
        "{case}: the launcher must name the coordinator: {stderr}"
    );
    for id in IDS {
        assert!(
            coordinator_gone(case.transport, id, run, &stderr)
                && stderr.contains(&format!("[agent {id}] agent {id}: error")),
            "{case}: agent {id} must name the coordinator: {stderr}"
        );
    }
    assert_whole_prefixes(&out, &ctx.reference, None, &case.to_string());
    assert_nothing_left_over(run, &link, &case.to_string());
    eprintln!("{case}: every agent gone {gone:?} after the kill");
}

/// SIGKILL of the coordinator, the processes started by hand (to see each agent's exit
/// status): every agent exits within 2 s with status 1 and a message naming the
/// coordinator; nothing is left, with no cleanup after the run.
fn coordinator_killed_by_hand(ctx: &Ctx, case: &Case, run: &str) {
    let out = scratch("fault-coordinator-killed-by-hand");
    let link = case.transport.link(&out);
    let mut coordinator = Proc::spawn(coordinator_command(
        &ctx.plain,
        &out,
        run,
        &link,
        &flags(case, true),
    ));
    wait_ready(&coordinator);
    let mut agents: Vec<Proc> = IDS
        .iter()
        .map(|&id| {
            let command = agent_command(&ctx.plain, &out, run, id, &link, &flags(case, false));
            Proc::spawn(command)
        })
        .collect();
    coordinator.wait_for_rows(&out, 1, case.at, LIMIT);
    signal(coordinator.pid(), libc::SIGKILL);
    let killed = Instant::now();
    for (agent, id) in agents.iter_mut().zip(IDS) {
        let left = LIVENESS.saturating_sub(killed.elapsed());
        let status = agent.wait_for(left);
        assert!(
            status.is_some(),
            "{case}: agent {id} still running 2 s after the coordinator was killed"
        );
        let (status, stderr) = agent.finish(LIMIT, "agent");
        assert_eq!(status.code(), Some(1), "{case}: agent {id}: {stderr}");
        assert!(
            coordinator_gone(case.transport, id, run, &stderr),
            "{case}: agent {id} must name the coordinator: {stderr}"
        );
    }
    let gone = killed.elapsed();
    let (status, _) = coordinator.finish(LIMIT, "coordinator");
    assert!(!status.success(), "{case}");
    assert_whole_prefixes(&out, &ctx.reference, None, &case.to_string());
    // No cleanup: the last agent to leave removed the run's files.
    assert_nothing_left_over(run, &link, &case.to_string());
    eprintln!("{case}: every agent gone {gone:?} after the kill");
}

/// Agent 3 too stiff for the step, without the pre-flight (each agent knows only its own
/// objective): the run starts, agent 3 reports the non-finite state and says where it
/// stopped, the run stops cleanly, and the summary (completed by `coordinator summarize`)
/// records the agent, the tick, the stage and every agent's last finite state, as the
/// in-process simulator does; the rows are the simulator's.
fn non_finite(ctx: &Ctx, case: &Case, run: &str) {
    let out = scratch("fault-non-finite");
    let link = case.transport.link(&out);
    let mut launcher = spawn_launch_of(case, &ctx.stiff, &out, run, &link, &["--no-preflight"]);
    let (status, stderr) = launcher.finish(LIMIT, "launcher");
    assert_eq!(status.code(), Some(1), "{case}: {stderr}");
    let o = coordinator(&[
        "summarize",
        "--scenario",
        ctx.stiff.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{case}: summarize: {}", stderr_of(&o));
    assert!(
        stderr.contains("agent 3 reported a non-finite state"),
        "{case}: the error must name agent 3: {stderr}"
    );
    assert!(
        stderr.contains("[agent 3] agent 3: error: tick ")
            && stderr.contains("last finite state at t = "),
        "{case}: agent 3 says where it stopped: {stderr}"
    );
    let s = summary(&out);
    assert_failure_recorded(&s, case, 3);
    let simulated = &ctx.stiff_record;
    assert_eq!(s["failure"]["tick"], simulated["failure"]["tick"], "{case}");
    assert_eq!(
        s["failure"]["stage"], simulated["failure"]["stage"],
        "{case}"
    );
    assert_eq!(s["ticks"], simulated["ticks"], "{case}");
    assert!(
        s["ticks"].as_u64() < s["scheduled_ticks"].as_u64(),
        "{case}"
    );
    for (a, b) in s["per_agent"]
        .as_array()
        .unwrap()
        .iter()
        .zip(simulated["per_agent"].as_array().unwrap())
    {
        assert_last_finite_state(case, &out, &ctx.stiff_out, &s, a, b);
    }
    assert_nothing_left_over(run, &link, &case.to_string());
}

/// One agent of a run stopped by a non-finite state: its rows are finite, one per completed
/// tick (and the failing tick's if it completed its last stage), the same as the simulator's;
/// the summary's last state `a` is the file's last row, and for agent 3 exactly the
/// simulator's `b`.
fn assert_last_finite_state(
    case: &Case,
    out: &Path,
    reference: &Path,
    s: &Value,
    a: &Value,
    b: &Value,
) {
    let id = a["id"].as_u64().unwrap() as u32;
    let tick = s["failure"]["tick"].as_u64().unwrap();
    let (header, rows) = csv(out, id);
    assert!(
        rows.iter().flatten().all(|x| x.is_finite()),
        "{case}: agent {id}: non-finite row"
    );
    let n = rows.len() as u64;
    assert!(
        n == tick + 1 || n == tick + 2,
        "{case}: agent {id}: {n} rows"
    );
    // The summary's last state is the last row of the file (up to the last bit, which
    // serde_json's float parser may round differently).
    let last = rows.last().unwrap();
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let same = |json: &Value, x: f64| {
        let v = json.as_f64().expect("a number");
        v.is_finite() && (v - x).abs() <= 1e-15 * x.abs()
    };
    assert!(
        same(&a["t_final"], last[col("t")]),
        "{case}: agent {id}: t_final"
    );
    for c in 0..2 {
        let (y, varpi) = (format!("y{}", c + 1), format!("varpi{}", c + 1));
        assert!(
            same(&a["y_final"][c], last[col(&y)]),
            "{case}: agent {id}: {y}"
        );
        assert!(
            same(&a["varpi_final"][c], last[col(&varpi)]),
            "{case}: agent {id}: {varpi}"
        );
    }
    // The same rows as the simulator, which stops in the middle of the failing round.
    let file = format!("agent-{id}.csv");
    let processes = std::fs::read_to_string(out.join(&file)).unwrap();
    let simulated = std::fs::read_to_string(reference.join(&file)).unwrap();
    assert!(
        processes.starts_with(&simulated) || simulated.starts_with(&processes),
        "{case}: agent {id}: the rows differ from the simulator's"
    );
    if id == 3 {
        for key in ["t_final", "y_final", "varpi_final"] {
            assert_eq!(
                a[key], b[key],
                "{case}: agent 3: {key} differs from the simulator's"
            );
        }
        eprintln!(
            "{case}: agent 3 stopped at tick {tick} stage {}; last finite state at t = {}: y = {}",
            s["failure"]["stage"], a["t_final"], a["y_final"]
        );
    }
}

/// Runs one case with run id `run`.
fn run_case(ctx: &Ctx, case: &Case, run: &str) {
    match case.fault {
        Fault::AgentKilled => agent_killed(ctx, case, run),
        Fault::AgentStopped => agent_stopped(ctx, case, run),
        Fault::CoordinatorKilled => coordinator_killed(ctx, case, run),
        Fault::CoordinatorKilledByHand => coordinator_killed_by_hand(ctx, case, run),
        Fault::NonFinite => non_finite(ctx, case, run),
    }
}

/// A normal run with the run id of the faults before it: it runs to the end, accurately, and
/// leaves nothing.
fn assert_run_id_reusable(run: &str) {
    let out = scratch("fault-final");
    let o = launch(&scenario("quadratic-ring6"), &out, run, &["--quiet"]);
    assert!(
        o.status.success(),
        "the same run id again: {}",
        stderr_of(&o)
    );
    assert!(summary(&out)["max_varpi_error"].as_f64().unwrap() <= 1e-10);
    assert_nothing_left(run, "the final run");
}

#[test]
fn every_fault_of_the_table_stops_the_run_cleanly_naming_who_failed() {
    let _serial = serial();
    let seed = seed("DPTCO_FAULT_SEED");
    let cases = selected(seed);
    let names: Vec<String> = cases.iter().map(ToString::to_string).collect();
    eprintln!("{} cases: {}", cases.len(), names.join(", "));
    let ctx = Ctx::new();
    let run = run_id("faults");
    let _guard = RunGuard(run.clone());
    let mut failed = Vec::new();
    for case in &cases {
        let started = Instant::now();
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            let _guard = RunGuard(run.clone());
            run_case(&ctx, case, &run);
        }));
        eprintln!(
            "{case}: {:?}, {:.1} s",
            result.is_ok(),
            started.elapsed().as_secs_f64()
        );
        if result.is_err() {
            failed.push(case.to_string());
        }
    }
    assert!(
        failed.is_empty(),
        "failed cases (replay with DPTCO_FAULT_SEED={seed} DPTCO_FAULT_SAMPLE={}): {failed:?}",
        failed.join(",")
    );
    assert_run_id_reusable(&run);
}

/// SIGKILL of a random agent at 20 random rows of one long run schedule (2 to 6000 of 103 617
/// ticks, under a random protocol), reusing one run id: each time the agent-killed checks of
/// the table hold, and the same run id then runs to the end. `DPTCO_KILL_SEED` (printed)
/// replays the kill points.
#[test]
#[ignore = "long (about a minute): 20 kill points; `scripts/test.sh --long` runs it"]
fn an_agent_killed_at_20_random_ticks_stops_the_run_within_2_s_every_time() {
    let _serial = serial();
    let ctx = Ctx::new();
    let mut rng = Rng(seed("DPTCO_KILL_SEED"));
    let run = run_id("kill20");
    let _guard = RunGuard(run.clone());
    for _ in 0..20 {
        let case = Case {
            fault: Fault::AgentKilled,
            transport: Transport::Iceoryx2,
            protocol: PROTOCOLS[rng.below(PROTOCOLS.len())],
            pace: "asfast",
            victim: IDS[rng.below(IDS.len())],
            at: 2 + rng.below(6000),
        };
        agent_killed(&ctx, &case, &run);
    }
    assert_run_id_reusable(&run);
}
