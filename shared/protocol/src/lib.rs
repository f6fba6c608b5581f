//! dptco round protocol: the lockstep exchange of a run, written once.
//!
//! - [`tag`]: round tags `(k, stage)` and the next-round rule;
//! - [`neighbours`]: the buffer that matches a neighbour's estimates to the round needing them;
//! - [`wire`]: every type that crosses a process boundary, with conversions to and from the
//!   engine's [`dptco_engine::clock::Tick`] and the agents' status codes;
//! - [`transport`]: the seam a transport plugs into ([`transport::Transport`],
//!   [`transport::CoordinatorPort`], [`transport::AgentPort`]) and the run's shape
//!   ([`transport::RunConfig`]);
//! - [`drive`]: the coordinator's loop and the agent's loop, generic over the transport;
//! - [`memory`]: the in-process transport;
//! - [`simulate`]: a whole scenario in one process, the same loops over [`memory`].

pub mod drive;
pub mod memory;
pub mod neighbours;
pub mod simulate;
pub mod tag;
pub mod transport;
pub mod wire;
