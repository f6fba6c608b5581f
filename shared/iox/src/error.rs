//! [`IpcError`], the one failure type of the iceoryx2 transport, [`IoxCause`], what iceoryx2
//! (or the operating system) reported, and the constructors the other modules use to turn an
//! iceoryx2 error into one that names its service.
//!
//! Convention: a variant that wraps a failure keeps it as a typed field, `cause`, and its
//! message includes the cause (`cannot open service "…": DoesNotExist`); such a variant has
//! no [`std::error::Error::source`], so that a chain printed with `{:#}` says the cause once.
//! The transparent variants ([`IpcError::Config`], [`IpcError::Missing`]) are their inner
//! error.

use dptco_protocol::neighbours::Missing;
use dptco_protocol::transport::ConfigError;
use iceoryx2::node::{NodeCreationFailure, NodeListFailure};
use iceoryx2::port::listener::{ListenerCreateError, ListenerWaitError};
use iceoryx2::port::notifier::{NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::port::{LoanError, ReceiveError, SendError};
use iceoryx2::prelude::SemanticStringError;
use iceoryx2::service::builder::event::{EventCreateError, EventOpenError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeCreateError, PublishSubscribeOpenError,
};
use iceoryx2::service::ServiceListError;
use iceoryx2::waitset::{WaitSetAttachmentError, WaitSetCreateError, WaitSetRunError};
use std::fmt;
use std::path::PathBuf;

/// Failures of the transport. Every message names the service, agent or file concerned.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// The run id or the shape of the run is invalid (see
    /// [`dptco_protocol::transport::RunConfig::validate`]), or a name derived from the run id
    /// is not a valid iceoryx2 name.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A call received an argument that does not fit the run (index, length).
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
    /// An iceoryx2 node (or the observer's wait set) could not be created.
    #[error("cannot create iceoryx2 node {node:?}: {cause}")]
    Node {
        /// Node name.
        node: String,
        /// What iceoryx2 reported.
        cause: IoxCause,
    },
    /// A service could not be created.
    #[error("cannot create service {service:?}: {cause}")]
    CreateService {
        /// Service name.
        service: String,
        /// What iceoryx2 reported.
        cause: IoxCause,
    },
    /// A service could not be opened before the deadline, or cannot be opened at all (or the
    /// services of a run could not be listed).
    #[error("cannot open service {service:?}: {cause}")]
    OpenService {
        /// Service name.
        service: String,
        /// What iceoryx2 reported.
        cause: IoxCause,
    },
    /// A port (publisher, subscriber, notifier, listener) could not be created.
    #[error("cannot create {port} on service {service:?}: {cause}")]
    Port {
        /// Service name.
        service: String,
        /// Kind of port.
        port: &'static str,
        /// What iceoryx2 reported.
        cause: IoxCause,
    },
    /// Loaning, sending or notifying failed.
    #[error("cannot send on service {service:?}: {cause}")]
    Send {
        /// Service name.
        service: String,
        /// What iceoryx2 reported.
        cause: IoxCause,
    },
    /// Receiving or waiting failed.
    #[error("cannot receive on service {service:?}: {cause}")]
    Receive {
        /// Service name.
        service: String,
        /// What iceoryx2 (or `ppoll`) reported.
        cause: IoxCause,
    },
    /// Listing the nodes of the run failed.
    #[error("cannot list the iceoryx2 nodes of run {run:?}: {cause}")]
    NodeList {
        /// Run id.
        run: String,
        /// What iceoryx2 reported.
        cause: IoxCause,
    },
    /// The coordinator's node is dead or gone.
    #[error("coordinator of run {run:?} is {state}")]
    CoordinatorDead {
        /// Run id.
        run: String,
        /// `"dead"` (process died) or `"gone"` (node no longer exists).
        state: &'static str,
    },
    /// A neighbour whose estimate this agent waits for died, and the coordinator did not
    /// abort the run within the grace period that follows.
    #[error("neighbour agent {agent} of run {run:?} is {state}")]
    NeighbourDead {
        /// Run id.
        run: String,
        /// Index of the neighbour.
        agent: usize,
        /// `"dead"` (process died) or `"gone"` (node no longer exists).
        state: &'static str,
    },
    /// The coordinator sent an abort tick (or stopped the run during start-up).
    #[error("run {run:?} was aborted by the coordinator at k={k}")]
    Aborted {
        /// Run id.
        run: String,
        /// Iteration of the abort tick.
        k: u64,
    },
    /// Nothing arrived before the deadline.
    #[error("timed out waiting for {what}")]
    Timeout {
        /// What was awaited.
        what: String,
    },
    /// A neighbour's estimate or key that a round needs is not there.
    #[error(transparent)]
    Missing(#[from] Missing),
    /// A received sample does not match the protocol (wrong sender, length or kind).
    #[error("malformed sample on service {service:?}: {reason}")]
    BadSample {
        /// Service name.
        service: String,
        /// What is wrong.
        reason: String,
    },
    /// The run still has live nodes, so its resources cannot be removed.
    #[error("run {run:?} is still in use by live iceoryx2 nodes {nodes:?}")]
    RunInUse {
        /// Run id.
        run: String,
        /// Names of the live nodes.
        nodes: Vec<String>,
    },
    /// A leftover file could not be removed.
    #[error("cannot remove {path:?}: {cause}")]
    Remove {
        /// File concerned.
        path: PathBuf,
        /// What the operating system reported.
        cause: std::io::Error,
    },
}

/// Defines [`IoxCause`] with one variant per wrapped error type, and `From` for each.
macro_rules! causes {
    ($($(#[$doc:meta])* $variant:ident($error:ty),)*) => {
        /// What iceoryx2 (or the operating system, for the wait in `ppoll`) reported: the
        /// error of the call that failed, with its type. Its message is the error's name as
        /// iceoryx2 spells the variant (`DoesNotExist`), after a few words where the call
        /// alone does not say what failed.
        #[derive(Debug)]
        pub enum IoxCause {
            $($(#[$doc])* $variant($error),)*
        }
        $(
            impl From<$error> for IoxCause {
                fn from(e: $error) -> Self {
                    IoxCause::$variant(e)
                }
            }
        )*
    };
}

causes! {
    /// Creating a pub/sub service.
    PublishSubscribeCreate(PublishSubscribeCreateError),
    /// Opening a pub/sub service.
    PublishSubscribeOpen(PublishSubscribeOpenError),
    /// Creating an event service.
    EventCreate(EventCreateError),
    /// Opening an event service.
    EventOpen(EventOpenError),
    /// Creating a publisher.
    PublisherCreate(PublisherCreateError),
    /// Creating a subscriber.
    SubscriberCreate(SubscriberCreateError),
    /// Creating a notifier.
    NotifierCreate(NotifierCreateError),
    /// Creating a listener.
    ListenerCreate(ListenerCreateError),
    /// Loaning a sample.
    Loan(LoanError),
    /// Sending a sample.
    Send(SendError),
    /// Notifying the listeners.
    Notify(NotifierNotifyError),
    /// Receiving a sample.
    Receive(ReceiveError),
    /// Taking a listener's notifications.
    ListenerWait(ListenerWaitError),
    /// A node name that iceoryx2 refuses.
    NodeName(SemanticStringError),
    /// Creating a node.
    NodeCreation(NodeCreationFailure),
    /// Listing the nodes of a domain.
    NodeList(NodeListFailure),
    /// Listing the services of a domain.
    ServiceList(ServiceListError),
    /// Creating a wait set.
    WaitSetCreate(WaitSetCreateError),
    /// Attaching a listener to a wait set.
    WaitSetAttachment(WaitSetAttachmentError),
    /// Waiting on a wait set.
    WaitSetRun(WaitSetRunError),
    /// Waiting in `ppoll` on the listeners' sockets.
    Poll(std::io::Error),
}

impl fmt::Display for IoxCause {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            IoxCause::PublishSubscribeCreate(e) => write!(f, "{e:?}"),
            IoxCause::PublishSubscribeOpen(e) => write!(f, "{e:?}"),
            IoxCause::EventCreate(e) => write!(f, "{e:?}"),
            IoxCause::EventOpen(e) => write!(f, "{e:?}"),
            IoxCause::PublisherCreate(e) => write!(f, "{e:?}"),
            IoxCause::SubscriberCreate(e) => write!(f, "{e:?}"),
            IoxCause::NotifierCreate(e) => write!(f, "{e:?}"),
            IoxCause::ListenerCreate(e) => write!(f, "{e:?}"),
            IoxCause::Loan(e) => write!(f, "{e:?}"),
            IoxCause::Send(e) => write!(f, "{e:?}"),
            IoxCause::Notify(e) => write!(f, "{e:?}"),
            IoxCause::Receive(e) => write!(f, "{e:?}"),
            IoxCause::ListenerWait(e) => write!(f, "{e:?}"),
            IoxCause::NodeName(e) => write!(f, "{e:?}"),
            IoxCause::NodeCreation(e) => write!(f, "{e:?}"),
            IoxCause::NodeList(e) => write!(f, "{e:?}"),
            IoxCause::ServiceList(e) => write!(f, "service listing failed: {e:?}"),
            IoxCause::WaitSetCreate(e) => write!(f, "cannot create a wait set: {e:?}"),
            IoxCause::WaitSetAttachment(e) => write!(f, "{e:?}"),
            IoxCause::WaitSetRun(e) => write!(f, "{e:?}"),
            IoxCause::Poll(e) => write!(f, "ppoll: {e}"),
        }
    }
}

/// A cause is a leaf: its message says all there is.
impl std::error::Error for IoxCause {}

/// Defines constructors of the variants `{ service, cause }`: `$name(service, e)` is the
/// variant for a failure `e` of iceoryx2 on `service`.
macro_rules! service_failures {
    ($($(#[$doc:meta])* $name:ident => $variant:ident,)*) => {$(
        $(#[$doc])*
        pub(crate) fn $name(service: &str, e: impl Into<IoxCause>) -> IpcError {
            IpcError::$variant {
                service: service.to_owned(),
                cause: e.into(),
            }
        }
    )*};
}

service_failures! {
    /// Creating `service` failed with `e`.
    create_error => CreateService,
    /// Opening `service` failed with `e`.
    open_error => OpenService,
    /// Sending on `service` failed with `e`.
    send_error => Send,
    /// Receiving on `service` failed with `e`.
    receive_error => Receive,
}

/// Creating a `port` on `service` failed with `e`.
pub(crate) fn port_error(service: &str, port: &'static str, e: impl Into<IoxCause>) -> IpcError {
    IpcError::Port {
        service: service.to_owned(),
        port,
        cause: e.into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dptco_wire::tag::Tag;

    /// The tags of a missing estimate read as they did with tuple tags.
    #[test]
    fn a_missing_estimate_names_the_neighbour_and_both_tags() {
        let err = IpcError::from(Missing::Estimate {
            neighbour: 3,
            tag: Tag::new(4, 1),
            latest: Some(Tag::new(2, 0)),
        });
        assert_eq!(
            err.to_string(),
            "no estimate of neighbour agent 3 tagged (k=4, stage=1); latest seen: Some((2, 0))"
        );
        let none = IpcError::from(Missing::Estimate {
            neighbour: 0,
            tag: Tag::START,
            latest: None,
        });
        assert!(none.to_string().ends_with("latest seen: None"), "{none}");
    }
}
