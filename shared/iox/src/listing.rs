//! What an [`crate::Observer`] reports about a run: its services, ports and nodes as iceoryx2
//! lists them, and the samples it saw, decoded with the wire types.

use dptco_wire::message::WireMessage;

/// Messaging pattern of a service, from its static configuration.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum ServicePattern {
    /// Publish/subscribe.
    PublishSubscribe,
    /// Event (notifiers wake listeners).
    Event,
    /// Any other iceoryx2 pattern (request/response, blackboard), by name.
    Other(String),
}

impl std::fmt::Display for ServicePattern {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::PublishSubscribe => f.write_str("publish_subscribe"),
            Self::Event => f.write_str("event"),
            Self::Other(name) => f.write_str(name),
        }
    }
}

/// One part of a pub/sub message (iceoryx2 header, user header or payload) as declared in the
/// service's static configuration.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TypeInfo {
    /// The type name the service was created with.
    pub name: String,
    /// `size_of` the type (of one element for a slice).
    pub size: usize,
    /// `align_of` the type.
    pub alignment: usize,
    /// Whether the part is a slice of elements of this type.
    pub slice: bool,
}

impl TypeInfo {
    /// The facts of one part of a message type.
    pub(crate) fn of(
        detail: &iceoryx2::service::static_config::message_type_details::TypeDetail,
    ) -> Self {
        use iceoryx2::service::static_config::message_type_details::TypeVariant;
        Self {
            name: detail.type_name().to_string(),
            size: detail.size(),
            alignment: detail.alignment(),
            slice: detail.variant() == TypeVariant::Dynamic,
        }
    }
}

/// Static facts about one service of a run, as listed by iceoryx2.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceInfo {
    /// Service name, e.g. `dptco/<run>/varpi/3`.
    pub name: String,
    /// Messaging pattern.
    pub pattern: ServicePattern,
    /// Message layout (pub/sub only): iceoryx2's own header.
    pub header: Option<TypeInfo>,
    /// Message layout (pub/sub only): the user header.
    pub user_header: Option<TypeInfo>,
    /// Message layout (pub/sub only): the payload.
    pub payload: Option<TypeInfo>,
    /// Maximum number of publishers (pub/sub) or notifiers (event).
    pub max_writers: usize,
    /// Maximum number of subscribers (pub/sub) or listeners (event).
    pub max_readers: usize,
    /// Maximum number of nodes that may open the service.
    pub max_nodes: usize,
    /// Whether the observer holds a reader port on the service (false for a service whose
    /// message types it does not know).
    pub observed: bool,
}

/// A node of a run, as listed by iceoryx2.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeInfo {
    /// iceoryx2 node id.
    pub id: u128,
    /// Node name (`coordinator`, `agent-<index>`, [`crate::OBSERVER_NODE_NAME`], ...).
    pub name: String,
    /// Process id of the node's owner.
    pub pid: u32,
    /// Whether the owner process was alive when the node was listed.
    pub alive: bool,
}

/// Kind of a port.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PortRole {
    /// Pub/sub writer.
    Publisher,
    /// Pub/sub reader.
    Subscriber,
    /// Event writer.
    Notifier,
    /// Event reader.
    Listener,
}

impl std::fmt::Display for PortRole {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Publisher => "publisher",
            Self::Subscriber => "subscriber",
            Self::Notifier => "notifier",
            Self::Listener => "listener",
        })
    }
}

/// One port of a service, from the service's dynamic configuration.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PortInfo {
    /// Service name.
    pub service: String,
    /// Pattern of the service.
    pub pattern: ServicePattern,
    /// Kind of port.
    pub role: PortRole,
    /// iceoryx2 port id (for a publisher: the origin carried by its samples).
    pub id: u128,
    /// The node that owns the port; `None` if it is no longer listed.
    pub node: Option<NodeInfo>,
    /// Publishers only: the longest slice the publisher can send, in elements.
    pub max_slice_len: Option<usize>,
}

/// A sample seen by an [`crate::Observer`].
#[derive(Debug, Clone, PartialEq)]
pub struct ObservedSample {
    /// Index of the service in [`crate::Observer::services`].
    pub service: usize,
    /// Port id of the publisher that sent it (see [`crate::Observer::publishers`]).
    pub origin: u128,
    /// The decoded sample.
    pub message: WireMessage,
}
