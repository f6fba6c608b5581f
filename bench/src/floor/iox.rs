//! The floor over raw iceoryx2: the runtime's services and round pattern, nothing else.
//!
//! Services (all created by the coordinator before the agents start, sized exactly for the
//! run): `rf/clock` pub/sub of [`WireTick`] plus an event service that wakes the agents,
//! `rf/done` pub/sub of [`Done`] plus an event service that wakes the coordinator, and
//! `rf/x/<j>` pub/sub of `[f64]` with an [`EstimateHeader`] for agent `j`'s samples.
//!
//! Each agent reads exactly one sample per neighbour per round: a neighbour publishes exactly
//! once per round and the subscriber buffer is first-in first-out, so the oldest unread sample
//! is the one of the current round (checked by its tag), while a neighbour that already
//! published the next round's sample leaves it queued behind.

use super::{Plan, Spawn, WAIT};
use crate::procs::Memory;
use anyhow::{anyhow, bail, Result};
use dptco_wire::message::{Done, DoneKind, EstimateHeader, TickKind, WireTick};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};
use iceoryx2::service::Service;
use std::fmt::Debug;
use std::time::{Duration, Instant};

/// Samples a subscriber buffers per publisher (two rounds are enough; see the module doc).
const BUFFER: usize = 4;

/// Largest event id of the event services, as in the runtime. A listener scans every id up
/// to this value on each wake-up; iceoryx2's default of 255 makes that scan the largest
/// user-space cost of a round.
const EVENT_ID_MAX: usize = 1;

/// Turns an iceoryx2 error into an error naming what failed.
fn ctx<E: Debug>(what: &str) -> impl FnOnce(E) -> anyhow::Error + '_ {
    move |e| anyhow!("{what}: {e:?}")
}

fn node<S: Service>(plan: &Plan, name: &str) -> Result<Node<S>> {
    let config = dptco_iox::iceoryx_config(&plan.run)?;
    NodeBuilder::new()
        .name(&NodeName::new(name).map_err(ctx("node name"))?)
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<S>()
        .map_err(ctx("create node"))
}

fn name(text: &str) -> Result<ServiceName> {
    ServiceName::new(text).map_err(ctx("service name"))
}

fn estimate_name(j: usize) -> String {
    format!("rf/x/{j}")
}

/// How a floor program blocks until a listener is notified.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wait {
    /// `Listener::timed_wait`, iceoryx2's own blocking wait.
    Listener,
    /// `Listener::try_wait`, and only if nothing was pending `ppoll` on the listener's socket
    /// and `try_wait` again: the runtime's wait.
    Poll,
}

/// Waits on `listener` until `ready` returns a value, at most [`WAIT`] in total.
fn wait_until<S: Service, T>(
    listener: &Listener<S>,
    wait: Wait,
    what: &str,
    mut ready: impl FnMut() -> Result<Option<T>>,
) -> Result<T>
where
    Listener<S>: FileDescriptorBased,
{
    let deadline = Instant::now() + WAIT;
    loop {
        if let Some(v) = ready()? {
            return Ok(v);
        }
        let left = deadline.saturating_duration_since(Instant::now());
        if left == Duration::ZERO {
            bail!("timed out waiting for {what}");
        }
        match wait {
            Wait::Listener => match listener.timed_wait(|_| {}, left) {
                // A signal (a tracer's, for instance) only ends the wait early.
                Ok(_) | Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => {}
                Err(e) => bail!("wait: {e:?}"),
            },
            Wait::Poll => {
                // Block only if nothing was pending: a take racing with a notifier can leave
                // the listener "notified" without a datagram, and later notifications then
                // send none until the next take (see `dptco_iox::poll_listener`).
                let take = || match listener.try_wait(|_| {}) {
                    Ok(n) => Ok(n),
                    Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(0),
                    Err(e) => Err(anyhow!("take notifications: {e:?}")),
                };
                if take()? == 0 {
                    dptco_iox::poll_listener(listener, left)?;
                    take()?;
                }
            }
        }
    }
}

/// A publish-subscribe service of payload `P` with user header `H`.
type PubSub<S, P, H = ()> = publish_subscribe::PortFactory<S, P, H>;

/// The services the coordinator creates before the agents start, in the order they are
/// dropped.
struct CoordinatorServices<S: Service> {
    /// Only held open until the teardown: the agents open them by name.
    #[expect(dead_code, reason = "held, never read")]
    estimates: Vec<PubSub<S, [f64], EstimateHeader>>,
    clock: PubSub<S, WireTick>,
    clock_event: event::PortFactory<S>,
    done: PubSub<S, Done>,
    done_event: event::PortFactory<S>,
}

/// The coordinator's ports, in the order they are dropped.
struct CoordinatorPorts<S: Service> {
    ticks: Publisher<S, WireTick, ()>,
    wake: Notifier<S>,
    reports: Subscriber<S, Done, ()>,
    woken: Listener<S>,
}

/// Creates the run's services on the coordinator's `node`, sized exactly for `plan`.
fn create_services<S: Service>(node: &Node<S>, plan: &Plan) -> Result<CoordinatorServices<S>> {
    let n = plan.n();
    let nodes = n + 1;
    let clock = node
        .service_builder(&name("rf/clock")?)
        .publish_subscribe::<WireTick>()
        .max_publishers(1)
        .max_subscribers(n)
        .max_nodes(nodes)
        .subscriber_max_buffer_size(BUFFER)
        .history_size(0)
        .enable_safe_overflow(true)
        .create()
        .map_err(ctx("create rf/clock"))?;
    let clock_event = node
        .service_builder(&name("rf/clock")?)
        .event()
        .max_listeners(n)
        .max_notifiers(1)
        .max_nodes(nodes)
        .event_id_max_value(EVENT_ID_MAX)
        .create()
        .map_err(ctx("create rf/clock event"))?;
    let done = node
        .service_builder(&name("rf/done")?)
        .publish_subscribe::<Done>()
        .max_publishers(n)
        .max_subscribers(1)
        .max_nodes(nodes)
        .subscriber_max_buffer_size(BUFFER)
        .history_size(0)
        .enable_safe_overflow(true)
        .create()
        .map_err(ctx("create rf/done"))?;
    let done_event = node
        .service_builder(&name("rf/done")?)
        .event()
        .max_listeners(1)
        .max_notifiers(n)
        .max_nodes(nodes)
        .event_id_max_value(EVENT_ID_MAX)
        .create()
        .map_err(ctx("create rf/done event"))?;
    let mut estimates = Vec::with_capacity(n);
    for j in 0..n {
        let readers = plan.readers_of(j);
        estimates.push(
            node.service_builder(&name(&estimate_name(j))?)
                .publish_subscribe::<[f64]>()
                .user_header::<EstimateHeader>()
                .max_publishers(1)
                .max_subscribers(readers.max(1))
                .max_nodes(readers + 2)
                .subscriber_max_buffer_size(BUFFER)
                .history_size(0)
                .enable_safe_overflow(true)
                .create()
                .map_err(ctx("create an estimate service"))?,
        );
    }
    Ok(CoordinatorServices {
        estimates,
        clock,
        clock_event,
        done,
        done_event,
    })
}

/// Creates the coordinator's ports: the tick publisher and notifier, the report subscriber
/// and listener.
fn coordinator_ports<S: Service>(services: &CoordinatorServices<S>) -> Result<CoordinatorPorts<S>> {
    let ticks: Publisher<S, WireTick, ()> = services
        .clock
        .publisher_builder()
        .create()
        .map_err(ctx("clock publisher"))?;
    let wake: Notifier<S> = services
        .clock_event
        .notifier_builder()
        .create()
        .map_err(ctx("clock notifier"))?;
    let reports: Subscriber<S, Done, ()> = services
        .done
        .subscriber_builder()
        .buffer_size(BUFFER)
        .create()
        .map_err(ctx("done subscriber"))?;
    let woken: Listener<S> = services
        .done_event
        .listener_builder()
        .create()
        .map_err(ctx("done listener"))?;
    Ok(CoordinatorPorts {
        ticks,
        wake,
        reports,
        woken,
    })
}

/// Coordinator side; returns the wall time of the timed rounds and the agents' memory.
///
/// After the set-up this is one straight sequence in the runtime coordinator's order
/// (spawn, hello, connected, ready, the timed rounds, stop, teardown), kept in one place so
/// that what is timed can be read off it.
pub fn coordinator<S: Service>(
    plan: &Plan,
    wait: Wait,
    spawn: Spawn,
) -> Result<(Duration, Vec<Memory>)>
where
    Listener<S>: FileDescriptorBased,
{
    dptco_iox::cleanup_run(&plan.run)?;
    let n = plan.n();
    let node = node::<S>(plan, "coordinator")?;
    let services = create_services(&node, plan)?;
    let ports = coordinator_ports(&services)?;

    let send = |tick: WireTick| -> Result<()> {
        ports.ticks.send_copy(tick).map_err(ctx("send tick"))?;
        ports.wake.notify().map_err(ctx("notify tick"))?;
        Ok(())
    };
    let collect = |kind: DoneKind, k: u64| -> Result<()> {
        let mut missing = n;
        wait_until(&ports.woken, wait, "the agents' reports", || {
            while let Some(sample) = ports.reports.receive().map_err(ctx("receive done"))? {
                let d = *sample.payload();
                if d.kind != kind as u32 || d.k != k || d.status != Done::STATUS_OK {
                    bail!("unexpected report {d:?} while collecting {kind:?} of round {k}");
                }
                missing -= 1;
            }
            Ok((missing == 0).then_some(()))
        })
    };

    let agents = spawn()?;
    collect(DoneKind::Hello, 0)?;
    send(WireTick::control(TickKind::Connected, 0))?;
    collect(DoneKind::Ready, 0)?;
    let start = Instant::now();
    for k in 0..plan.rounds {
        send(WireTick {
            kind: TickKind::Run as u32,
            k,
            ..WireTick::default()
        })?;
        collect(DoneKind::Round, k)?;
    }
    let wall = start.elapsed();
    let memory = agents.memory();
    send(WireTick::stop(plan.rounds))?;
    agents.wait()?;
    drop((ports, services, node));
    dptco_iox::cleanup_run(&plan.run)?;
    Ok((wall, memory))
}

/// The services an agent opens, in the order they are dropped.
struct AgentServices<S: Service> {
    theirs: Vec<PubSub<S, [f64], EstimateHeader>>,
    own: PubSub<S, [f64], EstimateHeader>,
    done_event: event::PortFactory<S>,
    done: PubSub<S, Done>,
    clock_event: event::PortFactory<S>,
    clock: PubSub<S, WireTick>,
}

/// An agent's ports, in the order they are dropped.
struct AgentPorts<S: Service> {
    subscribers: Vec<Subscriber<S, [f64], EstimateHeader>>,
    publisher: Publisher<S, [f64], EstimateHeader>,
    wake: Notifier<S>,
    reports: Publisher<S, Done, ()>,
    woken: Listener<S>,
    ticks: Subscriber<S, WireTick, ()>,
}

/// Opens the services agent `index` uses on its `node`: the clock, the reports, its own
/// estimates and its neighbours'.
fn open_services<S: Service>(
    node: &Node<S>,
    plan: &Plan,
    index: usize,
) -> Result<AgentServices<S>> {
    let clock = node
        .service_builder(&name("rf/clock")?)
        .publish_subscribe::<WireTick>()
        .open()
        .map_err(ctx("open rf/clock"))?;
    let clock_event = node
        .service_builder(&name("rf/clock")?)
        .event()
        .open()
        .map_err(ctx("open rf/clock event"))?;
    let done = node
        .service_builder(&name("rf/done")?)
        .publish_subscribe::<Done>()
        .open()
        .map_err(ctx("open rf/done"))?;
    let done_event = node
        .service_builder(&name("rf/done")?)
        .event()
        .open()
        .map_err(ctx("open rf/done event"))?;
    let open_estimates = |j: usize| {
        node.service_builder(&name(&estimate_name(j))?)
            .publish_subscribe::<[f64]>()
            .user_header::<EstimateHeader>()
            .open()
            .map_err(ctx("open an estimate service"))
    };
    let own = open_estimates(index)?;
    let theirs = plan.neighbours[index]
        .iter()
        .map(|&j| open_estimates(j))
        .collect::<Result<Vec<_>>>()?;
    Ok(AgentServices {
        theirs,
        own,
        done_event,
        done,
        clock_event,
        clock,
    })
}

/// Creates an agent's ports, in the runtime's order: the tick subscriber and listener, the
/// report publisher and notifier, its estimate publisher and one subscriber per neighbour.
fn agent_ports<S: Service>(services: &AgentServices<S>, plan: &Plan) -> Result<AgentPorts<S>> {
    let ticks: Subscriber<S, WireTick, ()> = services
        .clock
        .subscriber_builder()
        .buffer_size(BUFFER)
        .create()
        .map_err(ctx("clock subscriber"))?;
    let woken: Listener<S> = services
        .clock_event
        .listener_builder()
        .create()
        .map_err(ctx("clock listener"))?;
    let reports: Publisher<S, Done, ()> = services
        .done
        .publisher_builder()
        .create()
        .map_err(ctx("done publisher"))?;
    let wake: Notifier<S> = services
        .done_event
        .notifier_builder()
        .create()
        .map_err(ctx("done notifier"))?;
    let publisher: Publisher<S, [f64], EstimateHeader> = services
        .own
        .publisher_builder()
        .initial_max_slice_len(plan.dim)
        .create()
        .map_err(ctx("estimate publisher"))?;
    let subscribers: Vec<Subscriber<S, [f64], EstimateHeader>> = services
        .theirs
        .iter()
        .map(|s| {
            s.subscriber_builder()
                .buffer_size(BUFFER)
                .create()
                .map_err(ctx("estimate subscriber"))
        })
        .collect::<Result<_>>()?;
    Ok(AgentPorts {
        subscribers,
        publisher,
        wake,
        reports,
        woken,
        ticks,
    })
}

/// Agent side.
///
/// After the set-up this is one straight sequence in the runtime agent's order (hello,
/// connected, first estimate, ready, then per round: tick, read every neighbour, publish,
/// report), kept in one place so that the measured round can be read off it.
pub fn agent<S: Service>(plan: &Plan, wait: Wait, index: usize) -> Result<()>
where
    Listener<S>: FileDescriptorBased,
{
    let node = node::<S>(plan, &format!("agent-{index}"))?;
    let services = open_services(&node, plan, index)?;
    let ports = agent_ports(&services, plan)?;

    let agent = index as u32;
    let report = |kind: DoneKind, k: u64| -> Result<()> {
        let d = Done {
            k,
            stage: 0,
            agent,
            status: Done::STATUS_OK,
            kind: kind as u32,
            error_norm: 0.0,
        };
        ports.reports.send_copy(d).map_err(ctx("send done"))?;
        ports.wake.notify().map_err(ctx("notify done"))?;
        Ok(())
    };
    let own_value = plan.value_of(index);
    let publish = |k: u64| -> Result<()> {
        let mut sample = ports
            .publisher
            .loan_slice_uninit(plan.dim)
            .map_err(ctx("loan"))?;
        *sample.user_header_mut() = EstimateHeader { k, stage: 0, agent };
        sample
            .write_from_slice(&own_value)
            .send()
            .map_err(ctx("send estimate"))?;
        Ok(())
    };
    let next_tick = || {
        wait_until(&ports.woken, wait, "the next tick", || {
            Ok(ports
                .ticks
                .receive()
                .map_err(ctx("receive tick"))?
                .map(|s| *s.payload()))
        })
    };

    report(DoneKind::Hello, 0)?;
    let first = next_tick()?;
    if first.kind != TickKind::Connected as u32 {
        bail!("expected the start-up barrier, got {first:?}");
    }
    publish(0)?;
    report(DoneKind::Ready, 0)?;
    let mut inputs = vec![vec![0.0; plan.dim]; ports.subscribers.len()];
    loop {
        let tick = next_tick()?;
        if tick.kind != TickKind::Run as u32 {
            return Ok(());
        }
        for (subscriber, slot) in ports.subscribers.iter().zip(&mut inputs) {
            let sample = subscriber
                .receive()
                .map_err(ctx("receive estimate"))?
                .ok_or_else(|| anyhow!("agent {index}: no neighbour sample in round {}", tick.k))?;
            if sample.user_header().k != tick.k {
                bail!(
                    "agent {index}: sample of round {} in round {}",
                    sample.user_header().k,
                    tick.k
                );
            }
            slot.copy_from_slice(sample.payload());
        }
        publish(tick.k + 1)?;
        report(DoneKind::Round, tick.k)?;
    }
}
