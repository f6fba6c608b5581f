//! dptco over zenoh: the multi-host transport of the round protocol.
//!
//! The same agent and coordinator binaries that run on one host over iceoryx2 run across
//! machines over zenoh (`--transport zenoh`). [`Zenoh`] implements the protocol's
//! [`Transport`](dptco_protocol::transport::Transport); the rounds, the values and the
//! floating-point operations are the protocol's, so a networked run is bit-identical to the
//! simulator.
//!
//! # Layout
//!
//! A star over TCP: the coordinator's session is a zenoh router listening on the run's
//! endpoint (`--listen`), every agent's session a client connected to it (`--connect`).
//! Scouting is off. Every message is a [`NetMessage`](dptco_wire::envelope) in an
//! envelope: versioned postcard, authenticated with the run key.
//!
//! | key expression               | message           | publisher        | subscribers                |
//! |------------------------------|-------------------|------------------|----------------------------|
//! | `dptco/<run>/clock`          | `Tick`            | coordinator      | every agent                |
//! | `dptco/<run>/done/<i>`       | `Done`            | agent `i`        | coordinator                |
//! | `dptco/<run>/varpi/<j>`      | `Estimate`        | agent `j`        | agents that list `j`       |
//! | `dptco/<run>/key/<j>`        | `Key` (masked)    | agent `j`        | agents that list `j`       |
//! | `dptco/<run>/alive/coordinator` | liveliness token | coordinator   | every agent                |
//! | `dptco/<run>/alive/agent/<i>`| liveliness token  | agent `i`        | coordinator                |
//!
//! Publishers are reliable, block when congested (never drop) and are express.
//!
//! # Start-up barrier
//!
//! A sample published before its subscription has reached the publisher's side is lost, so
//! the start-up proves every route before the first tick instead of trusting declarations:
//! 1. an agent declares everything, then says hello every 100 ms until the coordinator's
//!    `Connected` arrives (proves agent -> coordinator and coordinator -> agent);
//! 2. the coordinator, once every agent said hello, repeats `Connected` until every agent is
//!    ready;
//! 3. an agent publishes its initial estimate (and key), repeats them every 100 ms, and
//!    reports ready once every neighbour's initial estimate (and key) has arrived (proves
//!    every neighbour -> agent route); it keeps repeating them until the first tick. Every
//!    sample that arrives during the barrier is kept; repeats of the initial estimate are
//!    dropped by the neighbour buffer once the first round has read it.
//!
//! # Dead peers, deadlines
//!
//! Each process holds a liveliness token. A closed connection (a killed process) removes the
//! token at once; a silent one (a stopped process, a host cut off) when its lease, `[runtime]
//! zenoh_lease_ms`, expires. The coordinator names the agent that left
//! ([`RoundError::Lost`](dptco_protocol::transport::RoundError::Lost)); agents exit naming the
//! coordinator. Every wait has a deadline. An agent waits for a neighbour's estimate after the
//! tick is in, because across hosts the two travel on different links.
//!
//! A lost link must not hold a process up once the lease has fired: zenoh's TCP links are made
//! to close without lingering ([`session::stop_lingering`]; zenoh gives them a 10 s
//! `SO_LINGER`, under which closing a link to an unreachable host blocks zenoh's receiving
//! threads), and an agent's attempt to reopen its link, which closing its session waits for, is
//! bounded (2 s instead of zenoh's 10 s). Every process of a partitioned run exits within the
//! lease + 5 s of the cut (RELIABILITY.md).
//!
//! # What a foreign session can do
//!
//! Anyone who can reach the endpoint can open a session and publish on any key. A sample that
//! does not open under the run key (or carries another wire version) is refused by name, the
//! process that received it reports a transport failure and the run stops: never a silently
//! wrong result. A replayed clock tick is refused because ticks must move forward; a replayed
//! estimate carries an old tag and is dropped. See PRIVACY.md and RELIABILITY.md for what a
//! network run guarantees and what it does not.

pub mod agent;
pub mod coordinator;
pub mod error;
pub mod keys;
pub mod run_key;
pub mod session;
pub mod transport;

pub use agent::ZenohAgent;
pub use coordinator::ZenohCoordinator;
pub use error::{ZenohCause, ZenohError};
pub use transport::{Zenoh, ZenohLink};
