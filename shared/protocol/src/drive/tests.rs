//! The drive loops alone, without processes: [`run_clock_on`] on one thread and one
//! [`AgentDriver`] per agent on threads of their own, over the blocking in-process transport
//! ([`Memory::threaded`]). The per-tick protocol then runs as between processes; a
//! [`VirtualClock`] makes pacing and lateness arithmetic, so no assertion depends on how fast
//! the machine is.

use super::*;
use crate::clock::VirtualClock;
use crate::memory::{Memory, MemoryAgent, MemoryError};
use crate::simulate;
use crate::transport::{AgentPort, Command, LinkOptions, RunConfig, Transport, KEY_LEN};
use dptco_engine::clock::Spacing;
use dptco_engine::engine::Row;
use dptco_engine::generator::Scheme;
use dptco_formats::scenario::{Overrides, PrivateSpec, Scenario};
use dptco_wire::failure::Failure;
use std::path::Path;
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

/// A shipped scenario with `overrides`, and its private files.
fn load(name: &str, overrides: Overrides) -> (Scenario, Vec<PrivateSpec>) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../scenarios")
        .join(name);
    let scenario = Scenario::load(&dir, &overrides).unwrap_or_else(|e| panic!("{e}"));
    let privates = scenario
        .load_all_private()
        .unwrap_or_else(|e| panic!("{e}"));
    (scenario, privates)
}

/// The quadratic ring, cut short (`eps = 0.2`): a few dozen ticks.
fn quadratic() -> (Scenario, Vec<PrivateSpec>) {
    load(
        "quadratic-ring6",
        Overrides {
            eps: Some(0.2),
            ..Overrides::default()
        },
    )
}

/// Every value of a row, as bits.
fn bits(rows: &[Row]) -> Vec<Vec<u64>> {
    rows.iter()
        .map(|r| {
            let theta = r.theta_hat.map_or(u64::MAX, f64::to_bits);
            let values = r.y.iter().chain(&r.varpi).chain(&r.u).chain(&r.p);
            [r.t.to_bits(), r.mu.to_bits(), theta]
                .into_iter()
                .chain(values.chain(r.x.iter().flatten()).map(|x| x.to_bits()))
                .collect()
        })
        .collect()
}

/// The simulator's rows (per-stage, one thread) and outcome of the same scenario.
fn simulated(scenario: &Scenario, privates: &[PrivateSpec]) -> simulate::Simulation {
    simulate::run(scenario, privates, None, |_, _| {}).unwrap_or_else(|e| panic!("{e}"))
}

/// What a test agent does besides the protocol.
#[derive(Debug, Default)]
struct Quirks {
    /// Before publishing the estimate tagged `tag` (after the stage before it), the stage takes
    /// this long on the virtual clock.
    slow: Vec<(Tag, Duration)>,
    /// Stops answering once it has taken tick `k`, until the run is over.
    hang_at: Option<u64>,
}

/// An agent's end with its quirks.
struct TestPort {
    port: MemoryAgent,
    quirks: Quirks,
    clock: Option<Arc<VirtualClock>>,
    /// Ends the hang: closed once the coordinator's loop has returned.
    released: Option<mpsc::Receiver<()>>,
}

impl AgentPort for TestPort {
    type Error = MemoryError;

    fn publish_key(&mut self, key: &[u8; KEY_LEN]) -> Result<(), MemoryError> {
        self.port.publish_key(key)
    }

    fn read_neighbour_keys(&mut self) -> Result<Vec<[u8; KEY_LEN]>, MemoryError> {
        self.port.read_neighbour_keys()
    }

    fn publish_estimate(&mut self, tag: Tag, varpi: &[f64]) -> Result<(), MemoryError> {
        for (slow, by) in &self.quirks.slow {
            if *slow == tag {
                self.clock.as_ref().expect("a virtual clock").advance(*by);
            }
        }
        self.port.publish_estimate(tag, varpi)
    }

    fn announce_ready(&mut self) -> Result<(), MemoryError> {
        self.port.announce_ready()
    }

    fn wait_tick(&mut self, deadline: Instant) -> Result<Command, MemoryError> {
        let command = self.port.wait_tick(deadline)?;
        let k = match command {
            Command::Round { tick, .. } | Command::Tick { tick } => Some(tick.k),
            Command::Stop { .. } => None,
        };
        if k.is_some() && k == self.quirks.hang_at {
            // Hung: no stage, no report, until the run is over; then the abort is next.
            if let Some(released) = &self.released {
                let _ = released.recv();
            }
            return self.port.wait_tick(Instant::now());
        }
        Ok(command)
    }

    fn read_neighbours(&mut self, tag: Tag, out: &mut [Vec<f64>]) -> Result<(), MemoryError> {
        self.port.read_neighbours(tag, out)
    }

    fn wait_neighbours(
        &mut self,
        tag: Tag,
        out: &mut [Vec<f64>],
        deadline: Instant,
    ) -> Result<bool, MemoryError> {
        self.port.wait_neighbours(tag, out, deadline)
    }

    fn report_waiting(&mut self, tag: Tag) -> Result<(), MemoryError> {
        self.port.report_waiting(tag)
    }

    fn report_done(&mut self, tag: Tag, status: u32, error_norm: f64) -> Result<(), MemoryError> {
        self.port.report_done(tag, status, error_norm)
    }
}

/// A run on threads: the coordinator's loop on this one, each agent on its own.
struct Threaded<'a> {
    scenario: &'a Scenario,
    privates: &'a [PrivateSpec],
    protocol: Protocol,
    pace: Pace,
    on_late: LatePolicy,
    stage_timeout: Duration,
    /// Set: every deadline and the pace on this clock; else the operating system's.
    virtual_clock: Option<Arc<VirtualClock>>,
    /// Agent index and its quirks.
    quirks: Vec<(usize, Quirks)>,
}

/// One agent of a run on threads: its rows and how its loop ended.
type AgentEnd = (Vec<Row>, Result<u64, AgentError<MemoryError>>);

/// What a run on threads gave.
struct Ran {
    outcome: ClockOutcome,
    /// Per agent: its rows and how its loop ended.
    agents: Vec<AgentEnd>,
}

impl<'a> Threaded<'a> {
    fn new(scenario: &'a Scenario, privates: &'a [PrivateSpec], protocol: Protocol) -> Self {
        Threaded {
            scenario,
            privates,
            protocol,
            pace: Pace::AsFast,
            on_late: LatePolicy::Report,
            // Generous: only a hung agent is meant to miss it.
            stage_timeout: Duration::from_secs(60),
            virtual_clock: None,
            quirks: Vec::new(),
        }
    }

    fn run(mut self) -> Ran {
        let scenario = self.scenario;
        let spec = &scenario.spec;
        let clock: Arc<dyn Clock> = match &self.virtual_clock {
            Some(v) => v.clone(),
            None => Arc::new(SystemClock),
        };
        let cfg = RunConfig::from_topology("threads", &scenario.topology, spec.dimension);
        let transport = Memory::threaded(clock.clone());
        let options = LinkOptions::default();
        let mut coordinator = transport.create_coordinator(&cfg, &options).unwrap();
        let stages = spec.schedule.scheme.stages() as u32;
        let schedule = scenario.schedule();
        let plan = ClockPlan {
            schedule: &schedule,
            stages,
            connect_timeout: self.stage_timeout,
            stage_timeout: self.stage_timeout,
            protocol: self.protocol,
            agent_ids: scenario.topology.agents(),
            pace: self.pace,
            on_late: self.on_late,
            checkpoints: None,
            resume: None,
        };
        let (release, released) = mpsc::channel::<()>();
        let mut released = Some(released);
        let engines = simulate::build_engines(scenario, self.privates).unwrap();
        std::thread::scope(|threads| {
            let mut handles = Vec::new();
            for engine in engines {
                let i = engine.index();
                let quirks = match self.quirks.iter().position(|(a, _)| *a == i) {
                    Some(at) => self.quirks.swap_remove(at).1,
                    None => Quirks::default(),
                };
                let hangs = quirks.hang_at.is_some();
                let mut port = TestPort {
                    port: transport
                        .open_agent(&cfg, i, clock.now(), &options)
                        .unwrap(),
                    quirks,
                    clock: self.virtual_clock.clone(),
                    released: if hangs { released.take() } else { None },
                };
                let wait = self.stage_timeout * 2;
                let mut driver = AgentDriver::new(engine, spec.dimension, stages, wait, None)
                    .with_clock(clock.clone());
                handles.push(threads.spawn(move || {
                    let mut rows = Vec::new();
                    let end = driver.run(&mut port, &mut |row: &Row| {
                        rows.push(row.clone());
                        Ok(())
                    });
                    (rows, end)
                }));
            }
            let outcome = run_clock_on(&mut coordinator, &plan, clock.as_ref(), |_, _| {}, |_| {})
                .unwrap_or_else(|e| panic!("{e}"));
            drop(release);
            let agents = handles.into_iter().map(|h| h.join().unwrap()).collect();
            Ran { outcome, agents }
        })
    }
}

/// Every agent's loop ended with the coordinator's abort.
fn assert_all_aborted(ran: &Ran) {
    for (i, (_, end)) in ran.agents.iter().enumerate() {
        assert!(
            matches!(
                end,
                Err(AgentError::Transport {
                    source: MemoryError::Aborted { .. },
                    ..
                })
            ),
            "agent {i}: {end:?}"
        );
    }
}

/// Both protocols on threads compute the simulator's values bit for bit (and the same ticks
/// and rounds): the per-tick protocol's agents chain a tick's stages among themselves.
#[test]
fn on_threads_either_protocol_equals_the_simulator_bit_for_bit() {
    let (scenario, privates) = quadratic();
    let sim = simulated(&scenario, &privates);
    assert!(sim.ticks > 10, "{} ticks", sim.ticks);
    for protocol in [Protocol::PerTick, Protocol::PerStage] {
        let ran = Threaded::new(&scenario, &privates, protocol).run();
        assert_eq!(ran.outcome.failure, None, "{protocol}");
        assert_eq!(
            (ran.outcome.ticks, ran.outcome.rounds),
            (sim.ticks, sim.rounds)
        );
        for (i, (rows, end)) in ran.agents.iter().enumerate() {
            assert_eq!(end.as_ref().ok(), Some(&(sim.ticks as u64 - 1)), "{end:?}");
            assert_eq!(
                bits(rows),
                bits(&sim.rows[i]),
                "{protocol}, agent index {i}"
            );
        }
    }
}

/// The ticks of the pace tests: `SLOW` gets a stage of one and a half times its spacing (it
/// cannot fit), `FITS` one of half its spacing (it fits).
const SLOW: u64 = 5;
const FITS: u64 = 9;

/// A per-tick run paced at real time on a virtual clock, with agent index 2 slowed at tick
/// [`SLOW`] (stage 0 takes 1.5 times the tick's spacing) and agent index 4 at tick [`FITS`]
/// (half the spacing).
fn slowed_run(scenario: &Scenario, privates: &[PrivateSpec], on_late: LatePolicy) -> Ran {
    let schedule = scenario.schedule();
    let spacing = |k: u64| {
        let x = &schedule.ticks[k as usize];
        x.t_next - x.t
    };
    // The late tick's successor absorbs the delay: only `SLOW` is late.
    assert!(spacing(SLOW + 1) > 0.5 * spacing(SLOW));
    let mut run = Threaded::new(scenario, privates, Protocol::PerTick);
    run.pace = Pace::RealTime { speed: 1.0 };
    run.on_late = on_late;
    run.virtual_clock = Some(Arc::new(VirtualClock::new()));
    let slow = |k: u64, by: f64| Quirks {
        slow: vec![(Tag::new(k, 1), Duration::from_secs_f64(by * spacing(k)))],
        hang_at: None,
    };
    run.quirks = vec![(2, slow(SLOW, 1.5)), (4, slow(FITS, 0.5))];
    run.run()
}

/// Paced on a virtual clock, every tick is released when it is due, except the one after a
/// tick that overran; exactly the tick whose slowed stage does not fit in its spacing is late,
/// by the stage's excess; the values are the simulator's.
#[test]
fn a_paced_run_is_late_exactly_where_a_slowed_stage_does_not_fit() {
    let (scenario, privates) = quadratic();
    let ran = slowed_run(&scenario, &privates, LatePolicy::Report);
    let log = &ran.outcome.timings;
    assert_eq!(ran.outcome.failure, None);
    assert_eq!(log.len(), scenario.schedule().len());
    let late: Vec<u64> = log.iter().filter(|x| x.is_late()).map(|x| x.k).collect();
    assert_eq!(late, vec![SLOW]);
    let slow = &log[SLOW as usize];
    let spacing = slow.t_next - slow.t;
    assert!(
        (slow.lateness_s.unwrap() - 0.5 * spacing).abs() < 1e-6,
        "{slow:?}"
    );
    for x in log {
        let due = x.due_s.expect("a paced tick is due");
        assert!((due - (x.t - scenario.spec.t0)).abs() < 1e-12, "{x:?}");
        if x.k == SLOW + 1 {
            assert!((x.release_s - slow.done_s).abs() < 1e-6, "{x:?}");
        } else {
            assert!((x.release_s - due).abs() < 1e-6, "{x:?}");
        }
    }
    let sim = simulated(&scenario, &privates);
    for (i, (rows, _)) in ran.agents.iter().enumerate() {
        assert_eq!(bits(rows), bits(&sim.rows[i]), "agent index {i}");
    }
}

/// Under `on_late = "deadline"` the first late tick stops the run: a failure of agent
/// `u32::MAX` at that tick, its row kept, every agent aborted.
#[test]
fn on_late_deadline_stops_at_the_first_late_tick() {
    let (scenario, privates) = quadratic();
    let ran = slowed_run(&scenario, &privates, LatePolicy::Deadline);
    let failure = ran
        .outcome
        .failure
        .clone()
        .expect("a late tick stops the run");
    assert_eq!((failure.agent, failure.tick), (u32::MAX, SLOW));
    assert!(failure.message.contains("on_late"), "{}", failure.message);
    assert_eq!(ran.outcome.ticks, SLOW as usize + 1);
    assert_eq!(ran.outcome.timings.len(), SLOW as usize + 1);
    assert_all_aborted(&ran);
    let sim = simulated(&scenario, &privates);
    for (i, (rows, _)) in ran.agents.iter().enumerate() {
        // The initial row and one per completed tick.
        assert_eq!(rows.len(), SLOW as usize + 2);
        assert_eq!(bits(rows), bits(&sim.rows[i][..rows.len()]));
    }
}

/// A run in which agent index 2 stops answering at tick 3, with one-second stage deadlines on
/// the operating system's clock.
fn hung_run(scenario: &Scenario, privates: &[PrivateSpec], protocol: Protocol) -> (Ran, Failure) {
    let mut run = Threaded::new(scenario, privates, protocol);
    run.stage_timeout = Duration::from_secs(1);
    run.quirks = vec![(
        2,
        Quirks {
            slow: Vec::new(),
            hang_at: Some(3),
        },
    )];
    let ran = run.run();
    let failure = ran
        .outcome
        .failure
        .clone()
        .expect("a hung agent stops the run");
    assert_eq!(
        (failure.agent, failure.tick),
        (scenario.topology.agents()[2], 3)
    );
    assert_eq!(ran.outcome.ticks, 3);
    assert_all_aborted(&ran);
    (ran, failure)
}

/// Per-tick: the deadline names the agent that stopped answering, and lists apart every
/// other agent, each of which waited for a neighbour's estimate (the neighbours of the hung
/// agent for its own, the others for theirs).
#[test]
fn a_tick_deadline_names_the_hung_agent_and_those_waiting_on_it() {
    let (scenario, privates) = quadratic();
    let (_, failure) = hung_run(&scenario, &privates, Protocol::PerTick);
    let ids = scenario.topology.agents();
    let others: Vec<String> = [0, 1, 3, 4, 5]
        .iter()
        .map(|&i| ids[i].to_string())
        .collect();
    let expected = format!(
        "agent {} missed the stage deadline (agent {} waited for its neighbours' estimates)",
        ids[2],
        others.join(", ")
    );
    assert_eq!(failure.message, expected);
    assert_eq!(
        failure.stage,
        scenario.spec.schedule.scheme.stages() as u32 - 1
    );
}

/// Per-stage: the first stage's deadline names the hung agent alone.
#[test]
fn a_stage_deadline_names_the_hung_agent() {
    let (scenario, privates) = quadratic();
    let (_, failure) = hung_run(&scenario, &privates, Protocol::PerStage);
    let id = scenario.topology.agents()[2];
    assert_eq!(
        failure.message,
        format!("agent {id} missed the stage deadline")
    );
    assert_eq!(failure.stage, 0);
}

/// An adaptive run's tick log has one entry per attempt, accepted or rejected, numbered on:
/// in the simulator and on threads under the per-tick protocol (whose values are the
/// simulator's).
#[test]
fn an_adaptive_run_logs_every_attempt() {
    let (mut scenario, privates) = load(
        "quadratic-ring6",
        Overrides {
            spacing: Some(Spacing::Adaptive),
            scheme: Some(Scheme::Dp54),
            rtol: Some(1e-9),
            eps: Some(0.2),
            ..Overrides::default()
        },
    );
    // A tight tolerance and a large first step: the first attempts are rejected.
    scenario.spec.schedule.first_step = Some(0.1);
    let sim = simulated(&scenario, &privates);
    assert!(sim.rejected_steps > 0, "no rejection to log");
    let ran = Threaded::new(&scenario, &privates, Protocol::PerTick).run();
    for (log, ticks) in [
        (&sim.timings, sim.ticks),
        (&ran.outcome.timings, ran.outcome.ticks),
    ] {
        assert_eq!(log.len(), ticks);
        assert_eq!(ticks as u64, sim.accepted_steps + sim.rejected_steps);
        let mut redone = 0;
        for (k, pair) in log.windows(2).enumerate() {
            assert_eq!((pair[0].k, pair[1].k), (k as u64, k as u64 + 1));
            assert!(pair[0].t_next > pair[0].t);
            // The next attempt starts where this one ended (accepted) or where it started
            // (rejected and redone).
            if pair[1].t == pair[0].t {
                redone += 1;
            } else {
                assert_eq!(pair[1].t, pair[0].t_next, "{pair:?}");
            }
        }
        assert_eq!(redone, sim.rejected_steps);
    }
    assert_eq!(
        (ran.outcome.accepted_steps, ran.outcome.rejected_steps),
        (sim.accepted_steps, sim.rejected_steps)
    );
    for (i, (rows, _)) in ran.agents.iter().enumerate() {
        assert_eq!(bits(rows), bits(&sim.rows[i]), "agent index {i}");
    }
}
