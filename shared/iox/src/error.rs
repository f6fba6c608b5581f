//! [`IpcError`], the one failure type of the iceoryx2 transport, and the constructors the
//! other modules use to turn an iceoryx2 error into one that names its service.

use dptco_protocol::neighbours::Missing;
use dptco_protocol::transport::ConfigError;
use std::fmt::Debug;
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
    /// An iceoryx2 node could not be created.
    #[error("cannot create iceoryx2 node {node:?}: {reason}")]
    Node {
        /// Node name.
        node: String,
        /// iceoryx2 error.
        reason: String,
    },
    /// A service could not be created.
    #[error("cannot create service {service:?}: {reason}")]
    CreateService {
        /// Service name.
        service: String,
        /// iceoryx2 error.
        reason: String,
    },
    /// A service could not be opened before the deadline, or cannot be opened at all.
    #[error("cannot open service {service:?}: {reason}")]
    OpenService {
        /// Service name.
        service: String,
        /// iceoryx2 error.
        reason: String,
    },
    /// A port (publisher, subscriber, notifier, listener) could not be created.
    #[error("cannot create {port} on service {service:?}: {reason}")]
    Port {
        /// Service name.
        service: String,
        /// Kind of port.
        port: &'static str,
        /// iceoryx2 error.
        reason: String,
    },
    /// Loaning, sending or notifying failed.
    #[error("cannot send on service {service:?}: {reason}")]
    Send {
        /// Service name.
        service: String,
        /// iceoryx2 error.
        reason: String,
    },
    /// Receiving or waiting failed.
    #[error("cannot receive on service {service:?}: {reason}")]
    Receive {
        /// Service name.
        service: String,
        /// iceoryx2 error.
        reason: String,
    },
    /// Listing the nodes of the run failed.
    #[error("cannot list the iceoryx2 nodes of run {run:?}: {reason}")]
    NodeList {
        /// Run id.
        run: String,
        /// iceoryx2 error.
        reason: String,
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
    #[error("cannot remove {path:?}: {source}")]
    Remove {
        /// File concerned.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
}

/// Defines constructors of the variants `{ service, reason }`: `$name(service, e)` is the
/// variant for a failure `e` of iceoryx2 on `service`.
macro_rules! service_failures {
    ($($(#[$doc:meta])* $name:ident => $variant:ident,)*) => {$(
        $(#[$doc])*
        pub(crate) fn $name(service: &str, e: impl Debug) -> IpcError {
            IpcError::$variant {
                service: service.to_owned(),
                reason: format!("{e:?}"),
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
pub(crate) fn port_error(service: &str, port: &'static str, e: impl Debug) -> IpcError {
    IpcError::Port {
        service: service.to_owned(),
        port,
        reason: format!("{e:?}"),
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
