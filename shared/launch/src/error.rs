//! [`SuperviseError`]: how a supervised run ended when it did not end well.
//!
//! Convention (as in the transports): a wrapped failure is a typed field, `cause`, that the
//! message includes; there is no separate [`std::error::Error::source`].

use crate::child::Exit;
use std::path::PathBuf;

/// Why a supervised run stopped before every child exited successfully, or could not be
/// supervised at all.
#[derive(Debug, thiserror::Error)]
pub enum SuperviseError {
    /// The handler of `SIGINT` or `SIGTERM` could not be installed.
    #[error("cannot handle {signal}: {cause}")]
    Signals {
        /// `"SIGINT"` or `"SIGTERM"`.
        signal: &'static str,
        /// What the operating system reported.
        cause: std::io::Error,
    },
    /// A child's command could not be started.
    #[error("cannot start {child} ({}): {cause}", program.display())]
    Spawn {
        /// The child's label.
        child: String,
        /// Its program.
        program: PathBuf,
        /// What the operating system reported.
        cause: std::io::Error,
    },
    /// A child exited (successfully or not) before it printed its ready line.
    #[error("{child} stopped before {awaited} ({exit})")]
    NotReady {
        /// The child's label.
        child: String,
        /// What its ready line says it has done ([`crate::ChildSpec::ready_line`]).
        awaited: String,
        /// How it exited.
        exit: Exit,
    },
    /// The first child that failed, and how.
    #[error("{child} failed ({exit})")]
    Failed {
        /// The child's label.
        child: String,
        /// How it exited.
        exit: Exit,
    },
    /// This process received `SIGINT`.
    #[error("interrupted")]
    Interrupted,
    /// This process received `SIGTERM`.
    #[error("terminated")]
    Terminated,
}
