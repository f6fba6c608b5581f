//! dptco round protocol: the lockstep exchange of a run, written once.
//!
//! - [`neighbours`]: the buffer that matches a neighbour's estimates to the round needing them;
//! - [`transport`]: the seam a transport plugs into ([`transport::Transport`],
//!   [`transport::CoordinatorPort`], [`transport::AgentPort`]) and the run's shape
//!   ([`transport::RunConfig`]);
//! - [`drive`]: the coordinator's loop and the agent's loop, generic over the transport;
//! - [`masking`]: the masked privacy mode's material of one agent;
//! - [`clock`]: where the loops' time comes from ([`clock::Clock`]: the system's, or a virtual
//!   one for tests);
//! - [`memory`]: the in-process transport, on one thread or on threads;
//! - [`simulate`]: a whole scenario in one process, the same loops over [`memory`].
//!
//! The messages, round tags and run-time words it speaks are `dptco-wire`'s.

pub mod checkpoint;
pub mod clock;
pub mod drive;
pub mod masking;
pub mod memory;
pub mod neighbours;
pub mod simulate;
pub mod transport;
