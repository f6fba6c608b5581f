//! [`Iceoryx2`], the round protocol's [`Transport`] over iceoryx2 shared memory: its
//! coordinator end is a [`CoordinatorLink`] and its agent ends are [`AgentLink`]s, which
//! implement [`dptco_protocol::transport::CoordinatorPort`] and
//! [`dptco_protocol::transport::AgentPort`].

use crate::agent::AgentLink;
use crate::coordinator::CoordinatorLink;
use crate::error::IpcError;
use dptco_protocol::transport::{LinkOptions, RunConfig, Transport};
use std::time::Instant;

/// The same-host transport over iceoryx2 shared memory: one iceoryx2 domain per run, the
/// services described in the crate documentation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Iceoryx2;

impl Transport for Iceoryx2 {
    type Error = IpcError;
    type Coordinator = CoordinatorLink;
    type Agent = AgentLink;

    /// [`CoordinatorLink::create_with`]: removes the leftovers of a previous run with the same
    /// id, then creates every service of the run.
    fn create_coordinator(
        &self,
        cfg: &RunConfig,
        options: &LinkOptions,
    ) -> Result<CoordinatorLink, IpcError> {
        CoordinatorLink::create_with(cfg, options)
    }

    /// [`AgentLink::open_with`]: opens the run's services, says hello and waits for the
    /// start-up barrier.
    fn open_agent(
        &self,
        cfg: &RunConfig,
        agent: usize,
        deadline: Instant,
        options: &LinkOptions,
    ) -> Result<AgentLink, IpcError> {
        AgentLink::open_with(cfg, agent, deadline, options)
    }
}
