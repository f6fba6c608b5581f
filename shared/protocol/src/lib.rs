//! dptco round protocol: the lockstep exchange of a run, written once.
//!
//! [`wire`] holds every type that crosses a process boundary; [`simulate`] runs a whole
//! scenario in one process.

pub mod simulate;
pub mod wire;
