//! The services of a run, described once: name, message types and limits of the clock and
//! done services (each a pub/sub service with the event service of the same name that wakes
//! its readers, [`Notified`]) and of the estimate and key services. The coordinator creates
//! them with their limits ([`Access::Create`]); an agent opens the same descriptions, retrying
//! while the coordinator has not created them yet ([`Access::Open`]). Also the single ports
//! made on them and the node every process of a run starts with. Each agent also has a wake-up
//! event service of its own ([`RunServices::wake`]), which the agents it reads notify after
//! each estimate under the per-tick protocol.

use crate::error::{create_error, open_error, port_error, IoxCause, IpcError};
use crate::names::{
    clock_service_name, done_service_name, estimate_service_name, key_service_name, service_name,
    wake_service_name, Svc, EVENT_ID_MAX, EVENT_PEER_DEAD, EVENT_SAMPLE, OBSERVER_BUFFER,
    OBSERVER_SLOTS,
};
use dptco_protocol::transport::RunConfig;
use dptco_wire::message::{Done, EstimateHeader, PublicKey, WireTick};
use iceoryx2::config::Config;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::EventOpenError;
use iceoryx2::service::builder::publish_subscribe::{
    Builder as PubSubBuilder, PublishSubscribeCreateError, PublishSubscribeOpenError,
};
use iceoryx2::service::builder::Builder as ServiceBuilder;
use iceoryx2::service::port_factory::event::PortFactory as EventService;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubService;
use std::fmt::Debug;
use std::time::{Duration, Instant};

/// Samples an agent's clock subscriber buffers.
const CLOCK_BUFFER: usize = 4;
/// Samples the coordinator's done subscriber buffers per agent.
const DONE_BUFFER: usize = 8;
/// Samples an agent's subscriber buffers per neighbour; also how many estimates of later
/// rounds it keeps per neighbour.
pub(crate) const ESTIMATE_BUFFER: usize = 4;
/// Samples a key subscriber buffers: the one key of its neighbour.
const KEY_BUFFER: usize = 1;
/// Extra nodes per service, for the processes that clean up a dead node.
const NODE_SLACK: usize = 4;
/// Extra notifiers per event service, for the processes that signal a node's death to the
/// listeners.
const NOTIFIER_SLACK: usize = 2;
/// Bounded back-off between attempts to open a service that does not exist yet.
const OPEN_BACKOFF_MIN: Duration = Duration::from_millis(1);
const OPEN_BACKOFF_MAX: Duration = Duration::from_millis(50);

/// One agent's estimate service.
pub(crate) type EstimateService = PubSub<[f64], EstimateHeader>;
/// One agent's key service (masked mode).
pub(crate) type KeyService = PubSub<PublicKey, ()>;
/// One agent's wake-up event service, with its name.
pub(crate) struct WakeService {
    /// Service name, `dptco/<run>/wake/<i>`.
    pub(crate) name: String,
    /// The opened or created service.
    pub(crate) factory: EventService<Svc>,
}

impl WakeService {
    /// The listener of the service's agent.
    pub(crate) fn listener(&self) -> Result<Listener<Svc>, IpcError> {
        self.factory
            .listener_builder()
            .create()
            .map_err(|e| port_error(&self.name, "listener", e))
    }

    /// A notifier, for an agent that the service's agent reads.
    pub(crate) fn notifier(&self) -> Result<Notifier<Svc>, IpcError> {
        self.factory
            .notifier_builder()
            .default_event_id(EVENT_SAMPLE)
            .create()
            .map_err(|e| port_error(&self.name, "notifier", e))
    }
}

/// A subscriber to one agent's estimates.
pub(crate) type EstimateSubscriber = Subscriber<Svc, [f64], EstimateHeader>;

/// How a process gets the services of a run.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Access {
    /// Create them with their limits (the coordinator).
    Create,
    /// Open them as they are, retrying until the deadline while they do not exist yet (an
    /// agent).
    Open(Instant),
}

/// Limits a pub/sub service is created with.
#[derive(Debug, Clone, Copy)]
struct PubSubLimits {
    publishers: usize,
    subscribers: usize,
    nodes: usize,
    /// Samples a subscriber of the run's own processes buffers per publisher.
    buffer: usize,
}

/// Limits an event service is created with.
#[derive(Debug, Clone, Copy)]
struct EventLimits {
    listeners: usize,
    notifiers: usize,
    nodes: usize,
}

/// iceoryx2 has one `create`/`open` pair for pub/sub services of single values and another
/// for slices; this trait names both once, so that each service is described once.
pub(crate) trait TypedPubSub<P: Debug + IceoryxSend + ?Sized, H: Debug + ZeroCopySend> {
    /// Creates the service.
    fn create_service(self) -> Result<PubSubService<Svc, P, H>, PublishSubscribeCreateError>;
    /// Opens the existing service.
    fn open_service(self) -> Result<PubSubService<Svc, P, H>, PublishSubscribeOpenError>;
}

impl<P: Debug + IceoryxSend, H: Debug + ZeroCopySend> TypedPubSub<P, H>
    for PubSubBuilder<P, H, Svc>
{
    fn create_service(self) -> Result<PubSubService<Svc, P, H>, PublishSubscribeCreateError> {
        self.create()
    }

    fn open_service(self) -> Result<PubSubService<Svc, P, H>, PublishSubscribeOpenError> {
        self.open()
    }
}

impl<T: Debug + IceoryxSend + ZeroCopySend, H: Debug + ZeroCopySend> TypedPubSub<[T], H>
    for PubSubBuilder<[T], H, Svc>
{
    fn create_service(self) -> Result<PubSubService<Svc, [T], H>, PublishSubscribeCreateError> {
        self.create()
    }

    fn open_service(self) -> Result<PubSubService<Svc, [T], H>, PublishSubscribeOpenError> {
        self.open()
    }
}

/// A pub/sub service of a run, with its name for error messages.
pub(crate) struct PubSub<P: Debug + IceoryxSend + ?Sized, H: Debug + ZeroCopySend> {
    /// Service name, e.g. `dptco/<run>/varpi/3`.
    pub(crate) name: String,
    /// The opened or created service.
    pub(crate) factory: PubSubService<Svc, P, H>,
    /// Samples a subscriber of the run's own processes buffers per publisher.
    buffer: usize,
}

impl<P: Debug + IceoryxSend + ?Sized, H: Debug + ZeroCopySend> PubSub<P, H> {
    /// A publisher on the service.
    pub(crate) fn publisher(&self) -> Result<Publisher<Svc, P, H>, IpcError> {
        self.factory
            .publisher_builder()
            .create()
            .map_err(|e| port_error(&self.name, "publisher", e))
    }

    /// A subscriber on the service, with the buffer of the run's own processes.
    pub(crate) fn subscriber(&self) -> Result<Subscriber<Svc, P, H>, IpcError> {
        self.factory
            .subscriber_builder()
            .buffer_size(self.buffer)
            .create()
            .map_err(|e| port_error(&self.name, "subscriber", e))
    }
}

impl PubSub<[f64], EstimateHeader> {
    /// The estimate publisher of the service's agent, for estimates of `dim` values.
    pub(crate) fn estimate_publisher(
        &self,
        dim: usize,
    ) -> Result<Publisher<Svc, [f64], EstimateHeader>, IpcError> {
        self.factory
            .publisher_builder()
            .initial_max_slice_len(dim)
            .create()
            .map_err(|e| port_error(&self.name, "publisher", e))
    }
}

/// A pub/sub service with the event service of the same name, whose notifications wake the
/// readers after each sample: the clock and the done services.
pub(crate) struct Notified<P: Debug + IceoryxSend + ZeroCopySend> {
    /// The samples.
    pub(crate) samples: PubSub<P, ()>,
    /// The wake-ups, under the same name.
    pub(crate) events: EventService<Svc>,
}

impl<P: Debug + IceoryxSend + ZeroCopySend> Notified<P> {
    /// Service name (of both services).
    pub(crate) fn name(&self) -> &str {
        &self.samples.name
    }

    /// A notifier that signals a new sample.
    pub(crate) fn notifier(&self) -> Result<Notifier<Svc>, IpcError> {
        self.events
            .notifier_builder()
            .default_event_id(EVENT_SAMPLE)
            .create()
            .map_err(|e| port_error(self.name(), "notifier", e))
    }

    /// A listener, woken by the notifiers.
    pub(crate) fn listener(&self) -> Result<Listener<Svc>, IpcError> {
        self.events
            .listener_builder()
            .create()
            .map_err(|e| port_error(self.name(), "listener", e))
    }
}

/// The services a process created or opened, kept open as long as its ports (fields drop in
/// order: declare a `HeldServices` after the ports and before the node).
pub(crate) struct HeldServices {
    _clock: Notified<WireTick>,
    _done: Notified<Done>,
    _estimates: Vec<EstimateService>,
    _keys: Vec<KeyService>,
    _wakes: Vec<WakeService>,
}

impl HeldServices {
    /// Keeps the clock and done services, the estimate services (every agent's for the
    /// coordinator; an agent's own and then its neighbours' for an agent) and the key services
    /// (masked mode, in the same order) and the wake-up services (every agent's for the
    /// coordinator; an agent's own and then its readers').
    pub(crate) fn new(
        clock: Notified<WireTick>,
        done: Notified<Done>,
        estimates: Vec<EstimateService>,
        keys: Vec<KeyService>,
        wakes: Vec<WakeService>,
    ) -> Self {
        HeldServices {
            _clock: clock,
            _done: done,
            _estimates: estimates,
            _keys: keys,
            _wakes: wakes,
        }
    }
}

/// The services of run `cfg` as one process gets them through its node.
pub(crate) struct RunServices<'a> {
    node: &'a Node<Svc>,
    cfg: &'a RunConfig,
    access: Access,
}

impl<'a> RunServices<'a> {
    /// The services of `cfg` through `node`, created or opened as `access` says.
    pub(crate) fn new(node: &'a Node<Svc>, cfg: &'a RunConfig, access: Access) -> Self {
        RunServices { node, cfg, access }
    }

    /// Limits of a service of agent `j`'s own: one publisher (`j`), a subscriber for each
    /// agent that reads `j` and for each observer.
    fn own_limits(&self, j: usize, buffer: usize) -> PubSubLimits {
        let readers = self.cfg.readers_of(j);
        PubSubLimits {
            publishers: 1,
            subscribers: (readers + OBSERVER_SLOTS).max(1),
            nodes: readers + 2 + OBSERVER_SLOTS + NODE_SLACK,
            buffer,
        }
    }

    /// `dptco/<run>/clock`: ticks, written by the coordinator, read by every agent.
    pub(crate) fn clock(&self) -> Result<Notified<WireTick>, IpcError> {
        let name = clock_service_name(&self.cfg.run_id);
        self.notified(name, 1, self.cfg.n_agents, CLOCK_BUFFER)
    }

    /// `dptco/<run>/done`: reports, written by every agent, read by the coordinator.
    pub(crate) fn done(&self) -> Result<Notified<Done>, IpcError> {
        let name = done_service_name(&self.cfg.run_id);
        self.notified(name, self.cfg.n_agents, 1, DONE_BUFFER)
    }

    /// `dptco/<run>/varpi/<j>`: agent `j`'s estimates.
    pub(crate) fn estimate(&self, j: usize) -> Result<EstimateService, IpcError> {
        let name = estimate_service_name(&self.cfg.run_id, j);
        let limits = self.own_limits(j, ESTIMATE_BUFFER);
        self.pubsub(name, limits, |b| {
            b.publish_subscribe::<[f64]>()
                .user_header::<EstimateHeader>()
        })
    }

    /// `dptco/<run>/wake/<i>`: wakes agent `i` (its one listener) when an agent it reads
    /// (one notifier each) has published an estimate.
    pub(crate) fn wake(&self, i: usize) -> Result<WakeService, IpcError> {
        let name = wake_service_name(&self.cfg.run_id, i);
        let notifiers = self.cfg.neighbours[i].len();
        let limits = EventLimits {
            listeners: 1 + OBSERVER_SLOTS,
            notifiers: notifiers + NOTIFIER_SLACK,
            nodes: notifiers + 2 + OBSERVER_SLOTS + NODE_SLACK,
        };
        let factory = self.event(&name, limits)?;
        Ok(WakeService { name, factory })
    }

    /// `dptco/<run>/key/<j>`: agent `j`'s public key (masked mode).
    pub(crate) fn key(&self, j: usize) -> Result<KeyService, IpcError> {
        let name = key_service_name(&self.cfg.run_id, j);
        let limits = self.own_limits(j, KEY_BUFFER);
        self.pubsub(name, limits, |b| b.publish_subscribe::<PublicKey>())
    }

    /// Creates or opens the pub/sub service `name` of single values `P` and its event
    /// service, for `writers` writers and `readers` readers among the run's processes. Every
    /// process of the run may open both, and so may the observers and the processes that clean
    /// up a dead node; a dead node's notifiers also wake the readers.
    fn notified<P: Debug + IceoryxSend + ZeroCopySend>(
        &self,
        name: String,
        writers: usize,
        readers: usize,
        buffer: usize,
    ) -> Result<Notified<P>, IpcError> {
        let nodes = self.cfg.n_agents + 1 + OBSERVER_SLOTS + NODE_SLACK;
        let limits = PubSubLimits {
            publishers: writers,
            subscribers: readers + OBSERVER_SLOTS,
            nodes,
            buffer,
        };
        let samples = self.pubsub(name, limits, |b| b.publish_subscribe::<P>())?;
        let limits = EventLimits {
            listeners: readers + OBSERVER_SLOTS,
            notifiers: writers + NOTIFIER_SLACK,
            nodes,
        };
        let events = self.event(&samples.name, limits)?;
        Ok(Notified { samples, events })
    }

    /// Creates or opens the pub/sub service `name` of the types `typed` chooses.
    fn pubsub<P: Debug + IceoryxSend + ?Sized, H: Debug + ZeroCopySend>(
        &self,
        name: String,
        limits: PubSubLimits,
        typed: impl Fn(ServiceBuilder<Svc>) -> PubSubBuilder<P, H, Svc>,
    ) -> Result<PubSub<P, H>, IpcError>
    where
        PubSubBuilder<P, H, Svc>: TypedPubSub<P, H>,
    {
        let service = service_name(&name)?;
        let builder = || typed(self.node.service_builder(&service));
        let factory = match self.access {
            Access::Create => with_limits(builder(), &limits)
                .create_service()
                .map_err(|e| create_error(&name, e))?,
            Access::Open(deadline) => {
                open_with_retry(&name, deadline, || builder().open_service())?
            }
        };
        Ok(PubSub {
            name,
            factory,
            buffer: limits.buffer,
        })
    }

    /// Creates or opens the event service `name`.
    fn event(&self, name: &str, limits: EventLimits) -> Result<EventService<Svc>, IpcError> {
        let service = service_name(name)?;
        let builder = || self.node.service_builder(&service).event();
        let factory = match self.access {
            Access::Create => builder()
                .max_listeners(limits.listeners)
                .max_notifiers(limits.notifiers)
                .max_nodes(limits.nodes)
                .event_id_max_value(EVENT_ID_MAX)
                .notifier_dead_event(EVENT_PEER_DEAD)
                .create()
                .map_err(|e| create_error(name, e))?,
            Access::Open(deadline) => open_with_retry(name, deadline, || builder().open())?,
        };
        Ok(factory)
    }
}

/// `builder` with the limits of a service the coordinator creates. Samples go to the
/// subscribers that exist when they are sent (no history), and a full subscriber buffer drops
/// its oldest sample (safe overflow), so that no publisher ever waits for a slow reader.
fn with_limits<P: Debug + IceoryxSend + ?Sized, H: Debug + ZeroCopySend>(
    builder: PubSubBuilder<P, H, Svc>,
    limits: &PubSubLimits,
) -> PubSubBuilder<P, H, Svc> {
    builder
        .max_publishers(limits.publishers)
        .max_subscribers(limits.subscribers)
        .max_nodes(limits.nodes)
        .subscriber_max_buffer_size(limits.buffer.max(OBSERVER_BUFFER))
        .history_size(0)
        .enable_safe_overflow(true)
}

/// Creates the node `name` in the run's domain `config`, with iceoryx2's signal handling off
/// (the binaries handle signals).
pub(crate) fn create_node(config: &Config, name: &str) -> Result<Node<Svc>, IpcError> {
    let err = |cause: IoxCause| IpcError::Node {
        node: name.to_owned(),
        cause,
    };
    let node_name = NodeName::new(name).map_err(|e| err(e.into()))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| err(e.into()))
}

/// An error of opening a service that may go away if the opener tries again.
trait Transient: Into<IoxCause> {
    /// Whether the service does not exist yet, is being created or removed, or the attempt
    /// was interrupted.
    fn transient(&self) -> bool;
}

/// Both open errors have the same transient variants.
macro_rules! transient_open_errors {
    ($($error:ident),*) => {$(
        impl Transient for $error {
            fn transient(&self) -> bool {
                matches!(
                    self,
                    $error::DoesNotExist
                        | $error::HangsInCreation
                        | $error::IsMarkedForDestruction
                        | $error::ServiceInCorruptedState
                        | $error::InternalFailure
                        | $error::Interrupt
                )
            }
        }
    )*};
}

transient_open_errors!(PublishSubscribeOpenError, EventOpenError);

/// Retries `attempt` with a bounded back-off while its failure is transient, until
/// `deadline`; the error names `service`.
fn open_with_retry<T, E: Transient>(
    service: &str,
    deadline: Instant,
    mut attempt: impl FnMut() -> Result<T, E>,
) -> Result<T, IpcError> {
    let mut backoff = OPEN_BACKOFF_MIN;
    loop {
        match attempt() {
            Ok(v) => return Ok(v),
            Err(e) => {
                let now = Instant::now();
                if !e.transient() || now >= deadline {
                    return Err(open_error(service, e));
                }
                std::thread::sleep(backoff.min(deadline - now));
                backoff = (backoff * 2).min(OPEN_BACKOFF_MAX);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tests::{clean, hand_opened};

    #[test]
    fn foreign_ports_are_refused() {
        let run = hand_opened("foreign", 3, "intruder");
        let service = &run.service;
        assert!(service
            .publisher_builder()
            .initial_max_slice_len(3)
            .create()
            .is_err());
        // One slot for the only reader (agent 0), one for an observer, no more.
        let reader = service.subscriber_builder().create().unwrap();
        let observer = service.subscriber_builder().create().unwrap();
        assert!(service.subscriber_builder().create().is_err());
        // The clock has one publisher, the coordinator's.
        let clock = run
            .node
            .service_builder(&service_name(&clock_service_name(&run.cfg.run_id)).unwrap())
            .publish_subscribe::<WireTick>()
            .open()
            .unwrap();
        assert!(clock.publisher_builder().create().is_err());
        let wrong_type = run
            .node
            .service_builder(&service_name(&run.name).unwrap())
            .publish_subscribe::<[f32]>()
            .user_header::<EstimateHeader>()
            .open();
        assert!(matches!(
            wrong_type,
            Err(PublishSubscribeOpenError::IncompatibleTypes)
        ));
        let run_id = run.cfg.run_id.clone();
        drop((reader, observer, clock, run));
        clean(&run_id);
    }
}
