//! Supervision of the child processes of a run: the part of `coordinator launch` that knows
//! processes, not dptco.
//!
//! A [`Supervisor`] starts each child from its prepared command ([`ChildSpec`]), in order; a
//! child with a ready line ([`ChildSpec::ready_line`]) must print it before the next one
//! starts. Every line a child writes on its standard output or error goes to the run's
//! [`Output`], labelled with the child's name (a ready line, and the lines a child's
//! [`ChildSpec::stdout_hook`] takes, do not). Then [`Supervisor::wait`] waits for every child
//! to exit:
//!
//! - the first child that fails (a non-zero exit code, a signal) is the run's failure; the
//!   others get [`StopPolicy::grace`] to exit by themselves (optionally asked with
//!   [`StopPolicy::ask`], e.g. `SIGTERM`), then are killed (`SIGKILL`);
//! - `SIGINT` or `SIGTERM` to this process kills every child at once;
//! - the result says which child failed and how ([`SuperviseError`]).
//!
//! A child that exits before its ready line, or a command that cannot start, stops the
//! children started so far at once. Every call returns only when every child it started has
//! exited, so nothing of the run is left running behind an error.
//!
//! Linux (Unix signals). Needs a tokio runtime with I/O and time enabled.

mod child;
mod error;
mod supervisor;

pub use child::{ChildSpec, Exit};
pub use error::SuperviseError;
pub use supervisor::{Output, StopPolicy, Supervisor};
