//! Whole runs between threads of one process over real iceoryx2 shared memory: lockstep
//! rounds, failures, aborts, an observer and the key exchange; and the helpers the other
//! modules' tests share.

use crate::names::{estimate_service_name, iceoryx_config, service_name, Svc};
use crate::services::create_node;
use crate::{
    agent_node_name, cleanup_run, leftover_files, AgentLink, CoordinatorLink, Iceoryx2, IpcError,
    ObservedSample, Observer, PortRole, COORDINATOR_NODE_NAME, LIVENESS_PERIOD, OBSERVER_NODE_NAME,
};
use dptco_engine::clock::Tick;
use dptco_protocol::neighbours::Missing;
use dptco_protocol::transport::{
    AgentPort, Command, ConfigError, CoordinatorPort, LinkOptions, RoundError, RunConfig, Transport,
};
use dptco_wire::message::{Done, DoneKind, EstimateHeader, PublicKey, TickKind, WireMessage};
use dptco_wire::tag::Tag;
use iceoryx2::node::Node;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubService;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// A run id no other test of this process uses.
pub(crate) fn unique_run_id(tag: &str) -> String {
    static NEXT: AtomicUsize = AtomicUsize::new(0);
    format!(
        "t{}-{tag}-{}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    )
}

/// A ring of `n` agents, each reading both its neighbours.
pub(crate) fn ring(run_id: String, n: usize, dim: usize) -> RunConfig {
    RunConfig {
        run_id,
        n_agents: n,
        dim,
        neighbours: (0..n).map(|i| vec![(i + n - 1) % n, (i + 1) % n]).collect(),
    }
}

/// A run of two agents, agent 0 reading agent 1 (estimates of `dim` values), its
/// coordinator, and agent 1's estimate service opened by hand through a node of the run's
/// domain, with a publisher on it: for tests of the services themselves. Fields drop in
/// order, the coordinator last.
pub(crate) struct HandOpened {
    /// A publisher on agent 1's estimate service.
    pub(crate) publisher: Publisher<Svc, [f64], EstimateHeader>,
    /// Agent 1's estimate service.
    pub(crate) service: PubSubService<Svc, [f64], EstimateHeader>,
    /// Its name.
    pub(crate) name: String,
    /// The node that opened it.
    pub(crate) node: Node<Svc>,
    /// The run's coordinator.
    pub(crate) _coordinator: CoordinatorLink,
    /// The run.
    pub(crate) cfg: RunConfig,
}

/// [`HandOpened`] through a node named `node`.
pub(crate) fn hand_opened(tag: &str, dim: usize, node: &str) -> HandOpened {
    let cfg = RunConfig {
        run_id: unique_run_id(tag),
        n_agents: 2,
        dim,
        neighbours: vec![vec![1], vec![]],
    };
    let coordinator = CoordinatorLink::create(&cfg).unwrap();
    let node = create_node(&iceoryx_config(&cfg.run_id).unwrap(), node).unwrap();
    let name = estimate_service_name(&cfg.run_id, 1);
    let service = node
        .service_builder(&service_name(&name).unwrap())
        .publish_subscribe::<[f64]>()
        .user_header::<EstimateHeader>()
        .open()
        .unwrap();
    let publisher = service
        .publisher_builder()
        .initial_max_slice_len(dim)
        .create()
        .unwrap();
    HandOpened {
        publisher,
        service,
        name,
        node,
        _coordinator: coordinator,
        cfg,
    }
}

/// `secs` seconds from now.
pub(crate) fn deadline(secs: u64) -> Instant {
    Instant::now() + Duration::from_secs(secs)
}

/// Removes what is left of run `run_id` and checks that nothing is.
pub(crate) fn clean(run_id: &str) {
    cleanup_run(run_id).unwrap();
    assert_eq!(leftover_files(run_id), Vec::<PathBuf>::new());
}

/// The tick of round `k` (no timing: these runs compute nothing from it).
fn tick(k: u64) -> Tick {
    Tick {
        k,
        ..Tick::default()
    }
}

/// The round a command asks for; `None` for a stop.
fn round_of(command: Command) -> Option<Tag> {
    match command {
        Command::Round { tick, stage } => Some(Tag::new(tick.k, stage)),
        Command::Tick { tick } => Some(Tag::new(tick.k, 0)),
        Command::Stop { .. } => None,
    }
}

#[test]
fn run_configs_are_validated() {
    let mut cfg = ring("cfg".into(), 3, 2);
    assert!(cfg.validate().is_ok());
    cfg.neighbours[1].push(1);
    assert!(cfg.validate().is_err());
    cfg.neighbours[1] = vec![0, 0];
    assert!(cfg.validate().is_err());
    cfg.neighbours[1] = vec![3];
    assert!(cfg.validate().is_err());
    // Refused before anything is created.
    assert!(matches!(
        CoordinatorLink::create(&cfg),
        Err(IpcError::Config(ConfigError::Inconsistent(_)))
    ));
    cfg.neighbours.pop();
    assert!(cfg.validate().is_err());
    assert!(leftover_files(&cfg.run_id).is_empty());
}

#[test]
fn lockstep_rounds_between_threads_then_nothing_is_left() {
    const N: usize = 4;
    const ROUNDS: u64 = 50;
    let cfg = ring(unique_run_id("ring"), N, 2);
    let mut coordinator = CoordinatorLink::create(&cfg).unwrap();
    let agents: Vec<_> = (0..N)
        .map(|i| {
            let cfg = cfg.clone();
            std::thread::spawn(move || -> Result<Vec<f64>, IpcError> {
                let mut link = AgentLink::open(&cfg, i, deadline(20))?;
                let mut x = vec![i as f64, -(i as f64)];
                link.publish_estimate(Tag::START, &x)?;
                link.announce_ready()?;
                let mut nb = vec![Vec::new(); cfg.neighbours[i].len()];
                while let Some(tag) = round_of(link.wait_tick(deadline(20))?) {
                    link.read_neighbours(tag, &mut nb)?;
                    for d in 0..x.len() {
                        let sum: f64 = nb.iter().map(|v| v[d]).sum();
                        x[d] = (x[d] + sum) / (nb.len() + 1) as f64;
                    }
                    link.publish_estimate(tag.next(1), &x)?;
                    link.report_done(tag, Done::STATUS_OK, 0.0)?;
                }
                Ok(x)
            })
        })
        .collect();
    coordinator.wait_all_ready(deadline(20)).unwrap();
    for k in 0..ROUNDS {
        coordinator.broadcast(&tick(k), 0).unwrap();
        coordinator
            .wait_round(Tag::new(k, 0), deadline(20))
            .unwrap();
    }
    coordinator.stop().unwrap();
    let mean = (0..N).map(|i| i as f64).sum::<f64>() / N as f64;
    for agent in agents {
        let x = agent.join().unwrap().unwrap();
        assert!(
            (x[0] - mean).abs() < 1e-6 && (x[1] + mean).abs() < 1e-6,
            "{x:?}"
        );
    }
    drop(coordinator);
    // The last link to leave removed the run's files.
    assert_eq!(leftover_files(&cfg.run_id), Vec::<PathBuf>::new());
    clean(&cfg.run_id);
}

#[test]
fn failures_are_reported_with_the_agent() {
    let cfg = ring(unique_run_id("fail"), 3, 1);
    let mut coordinator = CoordinatorLink::create(&cfg).unwrap();
    assert!(matches!(
        cleanup_run(&cfg.run_id),
        Err(IpcError::RunInUse { .. })
    ));
    let agents: Vec<_> = (0..3)
        .map(|i| {
            let cfg = cfg.clone();
            std::thread::spawn(move || -> Result<(), IpcError> {
                let mut link = AgentLink::open(&cfg, i, deadline(20))?;
                link.publish_estimate(Tag::START, &[1.0])?;
                link.announce_ready()?;
                let tag = round_of(link.wait_tick(deadline(20))?).expect("a round");
                let mut nb = vec![Vec::new(); 2];
                link.read_neighbours(tag, &mut nb)?;
                let err = link
                    .read_neighbours(Tag::new(tag.k + 5, 0), &mut nb)
                    .unwrap_err();
                assert!(
                    matches!(err, IpcError::Missing(Missing::Estimate { .. })),
                    "{err}"
                );
                let status = if i != 1 { Done::STATUS_OK } else { 42 };
                link.report_done(tag, status, 0.0)?;
                match link.wait_tick(deadline(20)) {
                    Err(IpcError::Aborted { .. }) => Ok(()),
                    other => panic!("expected an abort, got {other:?}"),
                }
            })
        })
        .collect();
    coordinator.wait_all_ready(deadline(20)).unwrap();
    coordinator.broadcast(&tick(0), 0).unwrap();
    match coordinator.wait_round(Tag::new(0, 0), deadline(20)) {
        Err(RoundError::Reported {
            agent: 1,
            status: 42,
        }) => (),
        other => panic!("expected agent 1 to report 42, got {other:?}"),
    }
    let start = Instant::now();
    match coordinator.wait_round(Tag::new(1, 0), Instant::now() + Duration::from_millis(300)) {
        Err(RoundError::Timeout { agents, .. }) => assert_eq!(agents, vec![0, 1, 2]),
        other => panic!("expected a timeout, got {other:?}"),
    }
    assert!(start.elapsed() >= Duration::from_millis(300));
    coordinator.abort().unwrap();
    for agent in agents {
        agent.join().unwrap().unwrap();
    }
    drop(coordinator);
    clean(&cfg.run_id);
}

#[test]
fn dropping_the_coordinator_aborts_the_agents() {
    let cfg = ring(unique_run_id("drop"), 3, 1);
    let mut coordinator = CoordinatorLink::create(&cfg).unwrap();
    let agents: Vec<_> = (0..3)
        .map(|i| {
            let cfg = cfg.clone();
            std::thread::spawn(move || {
                let mut link = AgentLink::open(&cfg, i, deadline(20)).unwrap();
                link.publish_estimate(Tag::START, &[0.5]).unwrap();
                link.announce_ready().unwrap();
                link.wait_tick(deadline(20))
            })
        })
        .collect();
    coordinator.wait_all_ready(deadline(20)).unwrap();
    drop(coordinator);
    for agent in agents {
        let result = agent.join().unwrap();
        assert!(
            matches!(result, Err(IpcError::Aborted { k: 0, .. })),
            "{result:?}"
        );
    }
    clean(&cfg.run_id);
}

#[test]
fn an_observer_sees_every_sample_and_only_reads() {
    const N: usize = 3;
    const ROUNDS: u64 = 6;
    let cfg = ring(unique_run_id("observe"), N, 2);
    // Links stay on the thread that made them: the clock thread makes the coordinator's
    // and says when its services exist.
    let (created, services_exist) = std::sync::mpsc::channel::<()>();
    let (go, start_rounds) = std::sync::mpsc::channel::<()>();
    let clock_cfg = cfg.clone();
    let clock = std::thread::spawn(move || -> Result<(), RoundError<IpcError>> {
        let mut coordinator = CoordinatorLink::create(&clock_cfg).map_err(RoundError::Transport)?;
        created.send(()).unwrap();
        coordinator.wait_all_ready(deadline(20))?;
        start_rounds.recv().unwrap();
        for k in 0..ROUNDS {
            coordinator
                .broadcast(&tick(k), 0)
                .map_err(RoundError::Transport)?;
            coordinator.wait_round(Tag::new(k, 0), deadline(20))?;
        }
        coordinator.stop().map_err(RoundError::Transport)
    });
    services_exist.recv().unwrap();
    let mut observer = Observer::attach(&cfg.run_id).unwrap();
    // The clock and the done services (each pub/sub and event), one estimate and one wake-up
    // service per agent.
    assert_eq!(observer.services().len(), 4 + 2 * N);
    assert!(observer.services().iter().all(|s| s.observed));
    // The observer slot is taken.
    assert!(matches!(
        Observer::attach(&cfg.run_id),
        Err(IpcError::Port { .. })
    ));
    let agents: Vec<_> = (0..N)
        .map(|i| {
            let cfg = cfg.clone();
            std::thread::spawn(move || -> Result<(), IpcError> {
                let mut link = AgentLink::open(&cfg, i, deadline(20))?;
                link.publish_estimate(Tag::START, &[i as f64, 0.5])?;
                link.announce_ready()?;
                let mut nb = vec![Vec::new(); 2];
                while let Some(tag) = round_of(link.wait_tick(deadline(20))?) {
                    link.read_neighbours(tag, &mut nb)?;
                    link.publish_estimate(tag.next(1), &[i as f64, tag.k as f64])?;
                    link.report_done(tag, Done::STATUS_OK, 0.0)?;
                }
                Ok(())
            })
        })
        .collect();
    // The rounds start once the observer has seen every agent ready, so that its port
    // listing below finds every process connected, however the threads are scheduled.
    let mut samples = Vec::new();
    let mut ports = None;
    let end = Instant::now() + Duration::from_secs(20);
    let is_ready = |s: &ObservedSample| matches!(&s.message, WireMessage::Done(d) if d.kind() == Some(DoneKind::Ready));
    let is_stop = |s: &ObservedSample| matches!(&s.message, WireMessage::Tick(t) if t.kind() == Some(TickKind::Stop));
    while !samples.iter().any(is_stop) {
        assert!(Instant::now() < end, "no stop tick observed");
        observer.wait(LIVENESS_PERIOD).unwrap();
        observer.drain(&mut samples).unwrap();
        if ports.is_none() && samples.iter().filter(|s| is_ready(s)).count() == N {
            ports = Some(observer.ports().unwrap());
            go.send(()).unwrap();
        }
    }
    clock.join().unwrap().unwrap();
    for agent in agents {
        agent.join().unwrap().unwrap();
    }
    let r = ROUNDS as usize;
    assert_eq!(samples.len(), N * (r + 1) + (r + 2) + N * (r + 2));
    check_every_sample_comes_from_its_own_node(&observer, &samples, &cfg.run_id);
    check_the_observer_only_reads(&ports.unwrap(), N);
    drop(observer);
    clean(&cfg.run_id);
}

/// Checks that the observer saw every tick from the coordinator's node and every done report
/// and estimate of run `run_id` from the node of the agent it names, on that agent's service.
fn check_every_sample_comes_from_its_own_node(
    observer: &Observer,
    samples: &[ObservedSample],
    run_id: &str,
) {
    for sample in samples {
        let service = &observer.services()[sample.service];
        let publisher = observer
            .publishers()
            .iter()
            .find(|p| p.id == sample.origin && p.service == service.name)
            .unwrap();
        let node = publisher.node.as_ref().unwrap().name.as_str();
        match &sample.message {
            WireMessage::Tick(_) => assert_eq!(node, COORDINATOR_NODE_NAME),
            WireMessage::Done(d) => assert_eq!(node, agent_node_name(d.agent as usize)),
            WireMessage::Estimate { header, varpi } => {
                let j = header.agent as usize;
                assert_eq!(service.name, estimate_service_name(run_id, j));
                assert_eq!(node, agent_node_name(j));
                assert_eq!(varpi[0], j as f64);
            }
            WireMessage::PublicKey(k) => panic!("a plain run sent a key: {k:?}"),
        }
    }
}

/// Checks that no publisher or notifier port belongs to the observer and that it holds one
/// reading port on each of the `4 + 2 n` services of a run of `n` agents.
fn check_the_observer_only_reads(ports: &[crate::PortInfo], n: usize) {
    for role in [PortRole::Publisher, PortRole::Notifier] {
        assert!(ports
            .iter()
            .filter(|p| p.role == role)
            .all(|p| p.node.as_ref().unwrap().name != OBSERVER_NODE_NAME));
    }
    let observer_ports = ports
        .iter()
        .filter(|p| p.node.as_ref().unwrap().name == OBSERVER_NODE_NAME)
        .count();
    assert_eq!(observer_ports, 4 + 2 * n);
}

/// With the key exchange, each agent publishes its key after the start-up barrier and
/// before it is ready; at the first tick every neighbour's key is already there (read
/// without waiting), so the exchange adds no round. The observer reads the key services too.
/// The run goes through the [`Transport`] implementation.
#[test]
fn keys_are_exchanged_before_the_first_tick() {
    const N: usize = 4;
    let cfg = ring(unique_run_id("keys"), N, 1);
    let options = LinkOptions { key_exchange: true };
    let mut coordinator = Iceoryx2.create_coordinator(&cfg, &options).unwrap();
    let mut observer = Observer::attach(&cfg.run_id).unwrap();
    assert_eq!(observer.services().len(), 4 + 3 * N);
    assert!(observer.services().iter().all(|s| s.observed));
    let key_of = |i: usize| [i as u8 + 1; 32];
    let agents: Vec<_> = (0..N)
        .map(|i| {
            let cfg = cfg.clone();
            std::thread::spawn(move || -> Result<Vec<[u8; 32]>, IpcError> {
                let mut link = Iceoryx2.open_agent(&cfg, i, deadline(20), &options)?;
                link.publish_key(&key_of(i))?;
                link.publish_estimate(Tag::START, &[0.0])?;
                link.announce_ready()?;
                let tag = round_of(link.wait_tick(deadline(20))?).expect("a round");
                let keys = link.read_neighbour_keys()?;
                assert_eq!(link.read_neighbour_keys()?, keys, "keys are kept");
                let mut nb = vec![Vec::new(); 2];
                link.read_neighbours(tag, &mut nb)?;
                link.publish_estimate(tag.next(1), &[0.0])?;
                link.report_done(tag, Done::STATUS_OK, 0.0)?;
                assert_eq!(link.wait_tick(deadline(20))?, Command::Stop { k: 0 });
                Ok(keys)
            })
        })
        .collect();
    coordinator.wait_all_ready(deadline(20)).unwrap();
    // Every key was sent before its agent was ready: the observer has them all now.
    let mut samples = Vec::new();
    observer.drain(&mut samples).unwrap();
    coordinator.broadcast(&tick(0), 0).unwrap();
    coordinator
        .wait_round(Tag::new(0, 0), deadline(20))
        .unwrap();
    coordinator.stop().unwrap();
    for (i, agent) in agents.into_iter().enumerate() {
        let keys = agent.join().unwrap().unwrap();
        let expected: Vec<[u8; 32]> = cfg.neighbours[i].iter().map(|&j| key_of(j)).collect();
        assert_eq!(keys, expected, "agent {i}");
    }
    let keys: Vec<PublicKey> = samples
        .iter()
        .filter_map(|s| match &s.message {
            WireMessage::PublicKey(k) => Some(*k),
            _ => None,
        })
        .collect();
    assert_eq!(keys.len(), N, "one key per agent");
    for k in &keys {
        assert_eq!(k.key, key_of(k.agent as usize));
    }
    drop((observer, coordinator));
    clean(&cfg.run_id);
}
