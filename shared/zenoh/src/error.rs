//! [`ZenohError`]: every way the zenoh transport fails, each naming the endpoint, key
//! expression or peer concerned, and [`ZenohCause`], what zenoh (or the operating system)
//! reported.
//!
//! Convention: a variant that wraps a failure keeps it as a typed field, `cause` (or
//! `refusal` for an envelope), and its message includes the cause (`cannot connect to
//! tcp/…: Unable to connect …`); such a variant has no [`std::error::Error::source`], so that
//! a chain printed with `{:#}` says the cause once. The transparent variants
//! ([`ZenohError::Config`], [`ZenohError::Missing`]) are their inner error.

use dptco_protocol::neighbours::Missing;
use dptco_protocol::transport::ConfigError;
use dptco_wire::envelope::EnvelopeError;
use std::fmt;
use thiserror::Error;

/// A failure of the zenoh transport.
#[derive(Debug, Error)]
pub enum ZenohError {
    /// The run's shape is invalid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A zenoh option could not be set (an endpoint that does not parse, say).
    #[error("invalid zenoh setting {setting} = {value}: {cause}")]
    Setting {
        /// The setting's path in zenoh's configuration.
        setting: &'static str,
        /// The value given.
        value: String,
        /// What zenoh reported.
        cause: ZenohCause,
    },
    /// The session could not be opened: nothing listens at the endpoint, or the port to listen
    /// on is taken.
    #[error("cannot {action} {endpoint}: {cause}")]
    Open {
        /// `"listen on"` or `"connect to"`.
        action: &'static str,
        /// The endpoint.
        endpoint: String,
        /// What zenoh reported, or the operating system for a port that cannot be bound.
        cause: ZenohCause,
    },
    /// A publisher, subscriber or token could not be declared.
    #[error("cannot declare {what} on {key}: {cause}")]
    Declare {
        /// What was declared.
        what: &'static str,
        /// The key expression.
        key: String,
        /// What zenoh reported.
        cause: ZenohCause,
    },
    /// A message could not be sent.
    #[error("cannot publish on {key}: {cause}")]
    Send {
        /// The key expression.
        key: String,
        /// What zenoh reported.
        cause: ZenohCause,
    },
    /// A sample did not open: another wire version, a sender without the run key, or not a
    /// message of this protocol at all.
    #[error("a sample on {key} was refused: {refusal}")]
    Envelope {
        /// The key expression it arrived on.
        key: String,
        /// Why it was refused.
        refusal: EnvelopeError,
    },
    /// An authenticated sample whose contents do not fit the run.
    #[error("bad sample on {key}: {reason}")]
    BadSample {
        /// The key expression it arrived on.
        key: String,
        /// What is wrong.
        reason: String,
    },
    /// The coordinator aborted the run.
    #[error("run {run:?} was aborted by the coordinator (after tick {k})")]
    Aborted {
        /// Run id.
        run: String,
        /// Last tick the coordinator reported.
        k: u64,
    },
    /// The coordinator left the run: its session closed or its lease expired.
    #[error(
        "the coordinator of run {run:?} left: its session closed or its lease expired (the \
         coordinator died or hung, or its host is unreachable)"
    )]
    CoordinatorGone {
        /// Run id.
        run: String,
    },
    /// A neighbour whose estimate this agent waits for left the run (its liveliness token went
    /// away), and the coordinator did not abort the run within the grace period that follows.
    #[error("neighbour agent {agent} left run {run:?} (its session closed or its lease expired)")]
    NeighbourGone {
        /// Run id.
        run: String,
        /// Index of the neighbour.
        agent: usize,
    },
    /// A wait ran out of time.
    #[error("timed out waiting for {what}")]
    Timeout {
        /// What was awaited.
        what: String,
    },
    /// A neighbour's estimate or key did not come in time.
    #[error(transparent)]
    Missing(#[from] Missing),
    /// The session stopped delivering (it was closed).
    #[error("the zenoh session of run {run:?} closed")]
    Closed {
        /// Run id.
        run: String,
    },
    /// A call that does not fit the run (a wrong length, a key exchange in a run without one).
    #[error("{0}")]
    InvalidArgument(String),
}

/// What zenoh, or the operating system, reported: the error of the call that failed. Its
/// message is zenoh's without the source location zenoh appends (`... at FILE.rs:LINE.`), or
/// the operating system's.
#[derive(Debug)]
pub enum ZenohCause {
    /// An error of zenoh.
    Zenoh(zenoh::Error),
    /// An error of the operating system (a TCP address that cannot be bound).
    Io(std::io::Error),
}

impl fmt::Display for ZenohCause {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ZenohCause::Zenoh(e) => f.write_str(&reason(e)),
            ZenohCause::Io(e) => write!(f, "{e}"),
        }
    }
}

/// A cause is a leaf: its message says all there is (zenoh's own chain included).
impl std::error::Error for ZenohCause {}

impl From<zenoh::Error> for ZenohCause {
    fn from(e: zenoh::Error) -> Self {
        ZenohCause::Zenoh(e)
    }
}

impl From<std::io::Error> for ZenohCause {
    fn from(e: std::io::Error) -> Self {
        ZenohCause::Io(e)
    }
}

/// zenoh's message for `e`, without the source location zenoh appends (`... at FILE.rs:LINE.`).
fn reason(e: &zenoh::Error) -> String {
    let text = e.to_string();
    match text.rfind(" at ") {
        Some(i) if text[i..].contains(".rs:") => text[..i].trim_end_matches('.').to_owned(),
        _ => text,
    }
}

impl ZenohError {
    /// The error of a zenoh call that failed while declaring `what` on `key`.
    pub(crate) fn declare(what: &'static str, key: &str) -> impl FnOnce(zenoh::Error) -> Self {
        let key = key.to_owned();
        move |e| ZenohError::Declare {
            what,
            key,
            cause: e.into(),
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn source_locations_are_cut_from_zenoh_messages() {
        let e: zenoh::Error =
            "Unable to connect to any of [x]. Timeout! at src/net/runtime/orchestrator.rs:388."
                .into();
        assert_eq!(
            super::reason(&e),
            "Unable to connect to any of [x]. Timeout!"
        );
        let plain: zenoh::Error = "address in use".into();
        assert_eq!(super::reason(&plain), "address in use");
    }

    /// The typed cause keeps zenoh's error; the message says it once, without the location.
    #[test]
    fn a_declare_error_keeps_zenoh_s_error_as_its_cause() {
        let e: zenoh::Error = "no route at src/net/routing.rs:12.".into();
        let err = super::ZenohError::declare("a publisher", "dptco/r/clock")(e);
        assert_eq!(
            err.to_string(),
            "cannot declare a publisher on dptco/r/clock: no route"
        );
        assert!(std::error::Error::source(&err).is_none());
        match err {
            super::ZenohError::Declare {
                cause: super::ZenohCause::Zenoh(inner),
                ..
            } => assert!(inner.to_string().contains("routing.rs:12"), "{inner}"),
            other => panic!("unexpected {other:?}"),
        }
    }
}
