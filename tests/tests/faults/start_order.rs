//! Runs started by hand over iceoryx2, in any order, as a user types the README's commands:
//! the six agents before the coordinator, or all seven processes at once. Each run of the
//! paper's Example 1 on the ring of six succeeds with the simulator's trajectories, or, with an
//! agent killed, stops everywhere; either way nothing of it is left in `/dev/shm` or in
//! iceoryx2's directories, with no launcher and no clean after it: the last process of the run
//! removes its files.

use dptco_tests::*;
use iceoryx2::node::{NodeState, NodeView};
use iceoryx2::prelude::*;
use std::path::Path;
use std::time::Duration;

/// A short horizon: `t_end = 0.99 T`, 462 ticks.
const SHORT: [&str; 2] = ["--eps", "1e-2"];

/// How many agent nodes of run `run` iceoryx2 lists alive (listing creates no node).
fn live_agent_nodes(run: &str) -> usize {
    let config = dptco_iox::iceoryx_config(run).unwrap();
    let mut alive = 0;
    Node::<dptco_iox::Svc>::list(&config, |state| {
        if let NodeState::Alive(view) = &state {
            let name = view.details().as_ref().map(|d| d.name().to_string());
            if name.is_some_and(|n| n.starts_with("agent-")) {
                alive += 1;
            }
        }
        CallbackProgression::Continue
    })
    .expect("list the run's nodes");
    alive
}

/// The processes of a run started by hand.
struct ByHand {
    coordinator: Option<Proc>,
    agents: Vec<Proc>,
}

impl ByHand {
    /// Starts the six agents and the coordinator, without waiting for anything in between:
    /// the coordinator after the first `coordinator_after` agents (all at once), or not at all
    /// for `coordinator_after = 6` ([`ByHand::start_coordinator`] later).
    fn start(dir: &Path, out: &Path, run: &str, extra: &[&str], coordinator_after: usize) -> Self {
        let link = Link::Iceoryx2;
        let mut hand = ByHand {
            coordinator: None,
            agents: Vec::new(),
        };
        for (n, &id) in IDS.iter().enumerate() {
            if n == coordinator_after {
                hand.start_coordinator(dir, out, run, extra);
            }
            hand.agents
                .push(Proc::spawn(agent_command(dir, out, run, id, &link, extra)));
        }
        hand
    }

    /// Starts the coordinator.
    fn start_coordinator(&mut self, dir: &Path, out: &Path, run: &str, extra: &[&str]) {
        let command = coordinator_command(dir, out, run, &Link::Iceoryx2, extra);
        self.coordinator = Some(Proc::spawn(command));
    }

    /// Waits for every process; returns the coordinator's exit status and stderr, then each
    /// agent's.
    fn finish(&mut self) -> Vec<(std::process::ExitStatus, String)> {
        let coordinator = self.coordinator.as_mut().expect("a coordinator");
        let mut all = vec![coordinator.finish(LIMIT, "coordinator")];
        for agent in &mut self.agents {
            all.push(agent.finish(LIMIT, "agent"));
        }
        all
    }
}

/// The trajectories of Example 1 with `extra`, simulated in one process.
fn reference(example1: &Path, extra: &[&str]) -> Vec<String> {
    let sim = scratch("order-sim");
    simulate(example1, &sim, extra);
    trajectories(&sim)
}

/// Every process exited with status 0; the trajectories are the simulator's; nothing is left.
fn assert_succeeded_and_left_nothing(
    hand: &mut ByHand,
    out: &Path,
    run: &str,
    reference: &[String],
    what: &str,
) {
    for (n, (status, stderr)) in hand.finish().into_iter().enumerate() {
        let who = if n == 0 {
            "coordinator".to_owned()
        } else {
            format!("agent {}", IDS[n - 1])
        };
        assert_eq!(status.code(), Some(0), "{what}: {who}: {stderr}");
    }
    assert!(summary(out)["failure"].is_null(), "{what}");
    assert_eq!(trajectories(out), reference, "{what}: trajectories differ");
    assert_nothing_left(run, what);
}

/// The six agents first: they wait for the coordinator's services (their nodes are listed,
/// none exits); the coordinator started then accepts them and the run goes to its end with
/// the simulator's trajectories. Nothing is left.
#[test]
fn agents_started_before_the_coordinator_wait_for_it_and_the_run_leaves_nothing() {
    let _serial = serial();
    let example1 = scenario("paper-example1");
    let reference = reference(&example1, &SHORT);
    let out = scratch("order-agents-first");
    let run = run_id("agentsfirst");
    let _guard = RunGuard(run.clone());
    let mut hand = ByHand::start(&example1, &out, &run, &SHORT, IDS.len());
    assert!(
        wait_until(LIMIT, || live_agent_nodes(&run) == IDS.len()),
        "the agents' nodes were not listed: {} of 6",
        live_agent_nodes(&run)
    );
    for (agent, id) in hand.agents.iter_mut().zip(IDS) {
        assert!(
            agent.wait_for(Duration::ZERO).is_none(),
            "agent {id} did not wait for the coordinator: {}",
            agent.stderr()
        );
    }
    hand.start_coordinator(&example1, &out, &run, &SHORT);
    assert_succeeded_and_left_nothing(&mut hand, &out, &run, &reference, "agents first");
}

/// The seven processes at once, five times (the coordinator among the agents, at a
/// different place each time): every run goes to its end with the simulator's trajectories
/// and leaves nothing.
#[test]
fn seven_processes_started_at_once_run_and_leave_nothing_every_time() {
    let _serial = serial();
    let example1 = scenario("paper-example1");
    let reference = reference(&example1, &SHORT);
    for attempt in 0..5 {
        let what = format!("at once, attempt {attempt}");
        let out = scratch("order-at-once");
        let run = run_id("atonce");
        let _guard = RunGuard(run.clone());
        let mut hand = ByHand::start(&example1, &out, &run, &SHORT, attempt + 1);
        assert_succeeded_and_left_nothing(&mut hand, &out, &run, &reference, &what);
        eprintln!("{what}: the coordinator after {} agents: ok", attempt + 1);
    }
}

/// All seven at once, then agent 3 killed with SIGKILL mid-run: the coordinator names it and
/// exits 1, every other agent sees the abort and exits 1, and nothing of the run is left,
/// although nobody cleans up after it.
#[test]
fn an_agent_killed_in_a_run_started_by_hand_stops_it_and_the_run_leaves_nothing() {
    let _serial = serial();
    let example1 = scenario("paper-example1");
    let slow = ["--max-step", "0.002"];
    let out = scratch("order-killed");
    let run = run_id("handkill");
    let _guard = RunGuard(run.clone());
    let mut hand = ByHand::start(&example1, &out, &run, &slow, 3);
    let victim = 3;
    hand.agents[2].wait_for_rows(&out, victim, 200, LIMIT);
    let coordinator = hand.coordinator.as_mut().unwrap();
    assert!(
        coordinator.wait_for(Duration::ZERO).is_none(),
        "the run ended before the kill: the test proves nothing"
    );
    signal(hand.agents[2].pid(), libc::SIGKILL);
    let all = hand.finish();
    let (status, stderr) = &all[0];
    assert_eq!(status.code(), Some(1), "coordinator: {stderr}");
    assert!(
        stderr.contains("agent 3 died (its process is gone)"),
        "the coordinator must name the killed agent: {stderr}"
    );
    for (n, (status, stderr)) in all.iter().enumerate().skip(1) {
        let id = IDS[n - 1];
        if id == victim {
            assert_eq!(status.code(), None, "agent {id} was killed");
            continue;
        }
        assert_eq!(status.code(), Some(1), "agent {id}: {stderr}");
        assert!(
            stderr.contains(&format!("run \"{run}\" was aborted by the coordinator")),
            "agent {id} must see the abort: {stderr}"
        );
    }
    assert_eq!(summary(&out)["failure"]["agent"], victim);
    assert_nothing_left(&run, "after the kill");
}

/// A run started by hand crashes (all seven processes killed with SIGKILL: dead nodes and
/// their shared memory stay); started again by hand with the same run id, the agents first,
/// it runs to its end with the simulator's trajectories: the agents do not take the crashed
/// run's services for the new coordinator's, the coordinator removes what the crash left, and
/// nothing is left at the end.
#[test]
fn a_crashed_run_started_again_agents_first_runs_and_leaves_nothing() {
    let _serial = serial();
    let example1 = scenario("paper-example1");
    let reference = reference(&example1, &SHORT);
    let run = run_id("restart");
    let _guard = RunGuard(run.clone());
    let crashed = scratch("order-crashed");
    let mut hand = ByHand::start(&example1, &crashed, &run, &["--max-step", "0.002"], 2);
    hand.agents[0].wait_for_rows(&crashed, 1, 200, LIMIT);
    for pid in run_pids(&run) {
        try_signal(pid, libc::SIGKILL);
    }
    hand.finish();
    assert!(
        !shm_entries(&run).is_empty(),
        "the crash left no shared memory: the test proves nothing"
    );

    let out = scratch("order-restarted");
    let mut hand = ByHand::start(&example1, &out, &run, &SHORT, IDS.len());
    assert!(
        wait_until(LIMIT, || live_agent_nodes(&run) == IDS.len()),
        "the agents' nodes were not listed: {} of 6",
        live_agent_nodes(&run)
    );
    hand.start_coordinator(&example1, &out, &run, &SHORT);
    assert_succeeded_and_left_nothing(&mut hand, &out, &run, &reference, "restarted");
}
