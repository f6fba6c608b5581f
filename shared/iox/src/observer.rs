//! [`Observer`], a read-only observer of a whole run: it lists the run's services, opens
//! each one it knows in the run's observer slot (subscribers and listeners only) and hands out
//! every sample with the node of its publisher.

use crate::error::{open_error, port_error, receive_error, IoxCause, IpcError};
use crate::listing::{
    NodeInfo, ObservedSample, PortInfo, PortRole, ServiceInfo, ServicePattern, TypeInfo,
};
use crate::names::{iceoryx_config, Svc, OBSERVER_BUFFER, OBSERVER_NODE_NAME};
use crate::services::{create_node, TypedPubSub};
use crate::sweep::LastOut;
use crate::wait::list_nodes;
use dptco_wire::message::{Done, EstimateHeader, PublicKey, WireMessage, WireTick};
use iceoryx2::config::Config;
use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::ReceiveError;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::Builder as PubSubBuilder;
use iceoryx2::service::builder::Builder as ServiceBuilder;
use iceoryx2::service::port_factory::event::PortFactory as EventService;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubService;
use iceoryx2::service::static_config::event::StaticConfig as EventConfig;
use iceoryx2::service::static_config::messaging_pattern::MessagingPattern as Pattern;
use iceoryx2::service::static_config::publish_subscribe::StaticConfig as PubSubConfig;
use iceoryx2::service::static_config::StaticConfig;
use std::fmt::Debug;
use std::time::Duration;

/// A pub/sub service the observer opened and its subscriber on it.
type ObserverPort<P, H> = (PubSubService<Svc, P, H>, Subscriber<Svc, P, H>);

/// The dynamic configuration (connected ports) of a pub/sub service, whatever its types.
type PubSubDynamic =
    <PubSubService<Svc, Done, ()> as iceoryx2::service::port_factory::PortFactory>::DynamicConfig;

/// A read-only reader port on one pub/sub service, by the wire type it carries.
enum Feed {
    Tick(ObserverPort<WireTick, ()>),
    Done(ObserverPort<Done, ()>),
    Estimate(ObserverPort<[f64], EstimateHeader>),
    Key(ObserverPort<PublicKey, ()>),
}

/// One observed pub/sub service.
struct FeedPort {
    /// Index in [`Observer::services`].
    service: usize,
    feed: Feed,
    /// Number of publishers when they were last listed.
    listed: usize,
}

impl FeedPort {
    /// The service's connected ports.
    fn dynamic_config(&self) -> &PubSubDynamic {
        match &self.feed {
            Feed::Tick((f, _)) => f.dynamic_config(),
            Feed::Done((f, _)) => f.dynamic_config(),
            Feed::Estimate((f, _)) => f.dynamic_config(),
            Feed::Key((f, _)) => f.dynamic_config(),
        }
    }

    /// Publishers connected now.
    fn publisher_count(&self) -> usize {
        self.dynamic_config().number_of_publishers()
    }

    /// The next sample waiting in the observer's subscriber, with its origin.
    fn receive(&self) -> Result<Option<(u128, WireMessage)>, ReceiveError> {
        match &self.feed {
            Feed::Tick((_, s)) => s
                .receive()
                .map(|o| o.map(|x| (x.origin().value(), WireMessage::Tick(*x.payload())))),
            Feed::Done((_, s)) => s
                .receive()
                .map(|o| o.map(|x| (x.origin().value(), WireMessage::Done(*x.payload())))),
            Feed::Estimate((_, s)) => s.receive().map(|o| {
                o.map(|x| {
                    let message = WireMessage::Estimate {
                        header: *x.user_header(),
                        varpi: x.payload().to_vec(),
                    };
                    (x.origin().value(), message)
                })
            }),
            Feed::Key((_, s)) => s
                .receive()
                .map(|o| o.map(|x| (x.origin().value(), WireMessage::PublicKey(*x.payload())))),
        }
    }
}

/// One observed event service.
struct EventPort {
    /// Index in [`Observer::services`].
    service: usize,
    factory: EventService<Svc>,
    listener: Listener<Svc>,
}

/// A read-only observer of a whole run, in the run's [`crate::OBSERVER_SLOTS`].
///
/// [`Observer::attach`] lists every service of the run's iceoryx2 domain, opens the ones whose
/// message types it knows (the wire types of [`dptco_wire::message`]) and creates one subscriber or
/// listener on each; it never creates a publisher or a notifier. Then alternate
/// [`Observer::wait`] and [`Observer::drain`]. The publishers, and thereby the sender of every
/// sample, are resolved to their nodes while they are connected ([`Observer::publishers`]).
pub struct Observer {
    run_id: String,
    config: Config,
    services: Vec<ServiceInfo>,
    feeds: Vec<FeedPort>,
    events: Vec<EventPort>,
    waitset: WaitSet<Svc>,
    publishers: Vec<PortInfo>,
    node: Node<Svc>,
    /// Last: the node is gone when it drops (the observer may be the last of the run to go).
    _last_out: LastOut,
}

impl Debug for Observer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Observer")
            .field("run_id", &self.run_id)
            .field("services", &self.services.len())
            .finish_non_exhaustive()
    }
}

impl Observer {
    /// Creates node [`OBSERVER_NODE_NAME`] in the run's domain and attaches to every service
    /// the run has now. Call after the coordinator created the services and before the agents
    /// start, so that no sample is sent before the observer's subscribers exist. Fails if a
    /// known service cannot be opened or its observer slot is taken.
    pub fn attach(run_id: &str) -> Result<Self, IpcError> {
        let config = iceoryx_config(run_id)?;
        let node = create_node(&config, OBSERVER_NODE_NAME)?;
        let mut listed = Vec::new();
        <Svc as iceoryx2::service::Service>::list(&config, |details| {
            listed.push(details.static_details);
            CallbackProgression::Continue
        })
        .map_err(|e| IpcError::OpenService {
            service: format!("dptco/{run_id}/*"),
            cause: e.into(),
        })?;
        listed.sort_by(|a, b| {
            (a.name().as_str(), a.messaging_pattern().to_string())
                .cmp(&(b.name().as_str(), b.messaging_pattern().to_string()))
        });
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(|e| IpcError::Node {
                node: OBSERVER_NODE_NAME.to_owned(),
                cause: e.into(),
            })?;
        let mut observer = Self {
            run_id: run_id.to_owned(),
            _last_out: LastOut::new(run_id, &config),
            config,
            services: Vec::new(),
            feeds: Vec::new(),
            events: Vec::new(),
            waitset,
            publishers: Vec::new(),
            node,
        };
        for config in &listed {
            observer.open(config)?;
        }
        Ok(observer)
    }

    /// Opens one listed service and creates the reader port if its types are known.
    fn open(&mut self, config: &StaticConfig) -> Result<(), IpcError> {
        let mut info = ServiceInfo {
            name: config.name().as_str().to_owned(),
            pattern: ServicePattern::Other(config.messaging_pattern().to_string()),
            header: None,
            user_header: None,
            payload: None,
            max_writers: 0,
            max_readers: 0,
            max_nodes: 0,
            observed: false,
        };
        match config.messaging_pattern() {
            Pattern::PublishSubscribe(ps) => self.open_pubsub(config.name(), ps, &mut info)?,
            Pattern::Event(ev) => self.open_event(config.name(), ev, &mut info)?,
            _ => (),
        }
        self.services.push(info);
        Ok(())
    }

    /// Describes the pub/sub service `service` in `info` and, if it carries one of the wire
    /// types, subscribes to it.
    fn open_pubsub(
        &mut self,
        service: &ServiceName,
        ps: &PubSubConfig,
        info: &mut ServiceInfo,
    ) -> Result<(), IpcError> {
        let types = ps.message_type_details();
        info.pattern = ServicePattern::PublishSubscribe;
        info.header = Some(TypeInfo::of(&types.header));
        info.user_header = Some(TypeInfo::of(&types.user_header));
        let payload = TypeInfo::of(&types.payload);
        info.max_writers = ps.max_publishers();
        info.max_readers = ps.max_subscribers();
        info.max_nodes = ps.max_nodes();
        let user = info.user_header.as_ref();
        let feed = wire_feed(&self.node, service, &info.name, &payload, user)?;
        info.payload = Some(payload);
        if let Some(feed) = feed {
            info.observed = true;
            self.feeds.push(FeedPort {
                service: self.services.len(),
                feed,
                listed: 0,
            });
        }
        Ok(())
    }

    /// Describes the event service `service` in `info` and listens to it.
    fn open_event(
        &mut self,
        service: &ServiceName,
        ev: &EventConfig,
        info: &mut ServiceInfo,
    ) -> Result<(), IpcError> {
        info.pattern = ServicePattern::Event;
        info.max_writers = ev.max_notifiers();
        info.max_readers = ev.max_listeners();
        info.max_nodes = ev.max_nodes();
        let name = &info.name;
        let factory = self
            .node
            .service_builder(service)
            .event()
            .open()
            .map_err(|e| open_error(name, e))?;
        let listener = factory
            .listener_builder()
            .create()
            .map_err(|e| port_error(name, "observer listener", e))?;
        info.observed = true;
        self.events.push(EventPort {
            service: self.services.len(),
            factory,
            listener,
        });
        Ok(())
    }

    /// The run observed.
    pub fn run_id(&self) -> &str {
        &self.run_id
    }

    /// Every service the run had when the observer attached, sorted by name and pattern.
    pub fn services(&self) -> &[ServiceInfo] {
        &self.services
    }

    /// Every publisher seen on the observed pub/sub services, with its node as listed when the
    /// observer first saw it: at the first [`Observer::drain`] after the service's number of
    /// publishers changed, or at the first drain of one of its samples. A publisher already
    /// gone by then has no node. Sample origins ([`ObservedSample::origin`]) are ids of these.
    pub fn publishers(&self) -> &[PortInfo] {
        &self.publishers
    }

    /// Blocks until a notifier of the run signals an event service, or `timeout` passes; then
    /// consumes the pending event notifications. Never notifies. Call [`Observer::drain`] next.
    pub fn wait(&self, timeout: Duration) -> Result<(), IpcError> {
        let wait_error = |cause: IoxCause| IpcError::Receive {
            service: format!("dptco/{}/* (events)", self.run_id),
            cause,
        };
        if !self.events.is_empty() {
            let mut guards = Vec::with_capacity(self.events.len());
            for port in &self.events {
                guards.push(
                    self.waitset
                        .attach_notification(&port.listener)
                        .map_err(|e| wait_error(e.into()))?,
                );
            }
            self.waitset
                .wait_and_process_once_with_timeout(|_| CallbackProgression::Stop, timeout)
                .map_err(|e| wait_error(e.into()))?;
        } else {
            std::thread::sleep(timeout);
        }
        for port in &self.events {
            port.listener
                .try_wait(|_| ())
                .map_err(|e| receive_error(&self.services[port.service].name, e))?;
        }
        Ok(())
    }

    /// Appends every sample waiting in the observer's subscribers to `out`, service by
    /// service in the order of [`Observer::services`] and in sending order within a service;
    /// returns how many were appended.
    pub fn drain(&mut self, out: &mut Vec<ObservedSample>) -> Result<usize, IpcError> {
        // A publisher connects before it sends: list the newcomers while they are connected.
        if self.feeds.iter().any(|f| f.publisher_count() != f.listed) {
            self.register_publishers()?;
        }
        let before = out.len();
        for port in &self.feeds {
            let name = &self.services[port.service].name;
            while let Some((origin, message)) =
                port.receive().map_err(|e| receive_error(name, e))?
            {
                out.push(ObservedSample {
                    service: port.service,
                    origin,
                    message,
                });
            }
        }
        let known = |publishers: &[PortInfo], s: &ObservedSample| {
            publishers.iter().any(|p| p.id == s.origin)
        };
        if !out[before..].iter().all(|s| known(&self.publishers, s)) {
            self.register_publishers()?;
            for s in &out[before..] {
                if !known(&self.publishers, s) {
                    // Already gone: its node can no longer be listed.
                    self.publishers.push(PortInfo {
                        service: self.services[s.service].name.clone(),
                        pattern: ServicePattern::PublishSubscribe,
                        role: PortRole::Publisher,
                        id: s.origin,
                        node: None,
                        max_slice_len: None,
                    });
                }
            }
        }
        Ok(out.len() - before)
    }

    /// Adds the publishers now connected to the observed services to [`Observer::publishers`].
    fn register_publishers(&mut self) -> Result<(), IpcError> {
        let counts: Vec<usize> = self.feeds.iter().map(FeedPort::publisher_count).collect();
        for port in self.ports()? {
            let new = !self.publishers.iter().any(|p| p.id == port.id);
            if port.role == PortRole::Publisher && new {
                self.publishers.push(port);
            }
        }
        for (feed, count) in self.feeds.iter_mut().zip(counts) {
            feed.listed = count;
        }
        Ok(())
    }

    /// Every port now connected to the observed services (the observer's own included), with
    /// its node, service by service.
    pub fn ports(&self) -> Result<Vec<PortInfo>, IpcError> {
        let nodes = self.nodes()?;
        let node_of = |id: u128| nodes.iter().find(|n| n.id == id).cloned();
        let mut ports = Vec::new();
        for port in &self.feeds {
            let name = &self.services[port.service].name;
            pubsub_ports(port.dynamic_config(), name, &node_of, &mut ports);
        }
        for port in &self.events {
            let name = &self.services[port.service].name;
            let dynamic = port.factory.dynamic_config();
            let mut push = |role, id: u128, node: u128| {
                ports.push(PortInfo {
                    service: name.clone(),
                    pattern: ServicePattern::Event,
                    role,
                    id,
                    node: node_of(node),
                    max_slice_len: None,
                })
            };
            dynamic.list_notifiers(|d| {
                push(PortRole::Notifier, d.notifier_id.value(), d.node_id.value());
                CallbackProgression::Continue
            });
            dynamic.list_listeners(|d| {
                push(PortRole::Listener, d.listener_id.value(), d.node_id.value());
                CallbackProgression::Continue
            });
        }
        ports.sort_by(|a, b| {
            let key = |p: &PortInfo| (p.service.clone(), p.pattern.to_string(), p.role as u8);
            key(a).cmp(&key(b))
        });
        Ok(ports)
    }

    /// Every node of the run's domain that iceoryx2 lists with its details (the observer's
    /// own included).
    pub fn nodes(&self) -> Result<Vec<NodeInfo>, IpcError> {
        let mut nodes = Vec::new();
        list_nodes(&self.config, &self.run_id, |state| {
            let (id, details, alive) = match &state {
                NodeState::Alive(v) => (v.id(), v.details(), true),
                NodeState::Dead(v) => (v.id(), v.details(), false),
                NodeState::Inaccessible(_) | NodeState::Undefined(_) => return,
            };
            if let Some(details) = details {
                nodes.push(NodeInfo {
                    id: id.value(),
                    name: details.name().as_str().to_owned(),
                    pid: details.process_id().value() as u32,
                    alive,
                });
            }
        })?;
        Ok(nodes)
    }
}

/// The observer's subscriber on `service` (named `name`) if its payload `payload` and user
/// header `user` are those of a wire type: ticks, reports, estimates or keys; `None` for any
/// other service.
fn wire_feed(
    node: &Node<Svc>,
    service: &ServiceName,
    name: &str,
    payload: &TypeInfo,
    user: Option<&TypeInfo>,
) -> Result<Option<Feed>, IpcError> {
    // SAFETY: `type_name` only returns the names the types were declared with.
    let (tick, done, header, key) = unsafe {
        (
            <WireTick as ZeroCopySend>::type_name(),
            <Done as ZeroCopySend>::type_name(),
            <EstimateHeader as ZeroCopySend>::type_name(),
            <PublicKey as ZeroCopySend>::type_name(),
        )
    };
    let user = user.map(|t| t.name.as_str());
    let feed = if !payload.slice && payload.name == tick {
        Feed::Tick(observer_feed(node, service, name, |b| {
            b.publish_subscribe::<WireTick>()
        })?)
    } else if !payload.slice && payload.name == done {
        Feed::Done(observer_feed(node, service, name, |b| {
            b.publish_subscribe::<Done>()
        })?)
    } else if payload.slice && user == Some(header) {
        Feed::Estimate(observer_feed(node, service, name, |b| {
            b.publish_subscribe::<[f64]>()
                .user_header::<EstimateHeader>()
        })?)
    } else if !payload.slice && payload.name == key {
        Feed::Key(observer_feed(node, service, name, |b| {
            b.publish_subscribe::<PublicKey>()
        })?)
    } else {
        return Ok(None);
    };
    Ok(Some(feed))
}

/// Opens `service` (named `name`, for errors) as the pub/sub service of the types `typed`
/// chooses and creates the observer's subscriber on it.
fn observer_feed<P: Debug + IceoryxSend + ?Sized, H: Debug + ZeroCopySend>(
    node: &Node<Svc>,
    service: &ServiceName,
    name: &str,
    typed: impl FnOnce(ServiceBuilder<Svc>) -> PubSubBuilder<P, H, Svc>,
) -> Result<ObserverPort<P, H>, IpcError>
where
    PubSubBuilder<P, H, Svc>: TypedPubSub<P, H>,
{
    let factory = typed(node.service_builder(service))
        .open_service()
        .map_err(|e| open_error(name, e))?;
    let subscriber = factory
        .subscriber_builder()
        .buffer_size(OBSERVER_BUFFER)
        .create()
        .map_err(|e| port_error(name, "observer subscriber", e))?;
    Ok((factory, subscriber))
}

/// Appends the publishers and subscribers of a pub/sub service to `out`.
fn pubsub_ports(
    dynamic: &PubSubDynamic,
    service: &str,
    node_of: &dyn Fn(u128) -> Option<NodeInfo>,
    out: &mut Vec<PortInfo>,
) {
    dynamic.list_publishers(|d| {
        out.push(PortInfo {
            service: service.to_owned(),
            pattern: ServicePattern::PublishSubscribe,
            role: PortRole::Publisher,
            id: d.publisher_id.value(),
            node: node_of(d.node_id.value()),
            max_slice_len: Some(d.max_slice_len),
        });
        CallbackProgression::Continue
    });
    dynamic.list_subscribers(|d| {
        out.push(PortInfo {
            service: service.to_owned(),
            pattern: ServicePattern::PublishSubscribe,
            role: PortRole::Subscriber,
            id: d.subscriber_id.value(),
            node: node_of(d.node_id.value()),
            max_slice_len: None,
        });
        CallbackProgression::Continue
    });
}
