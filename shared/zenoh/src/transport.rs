//! [`Zenoh`], the round protocol's [`Transport`] over zenoh, and [`ZenohLink`], what every
//! process of a networked run must agree on besides the run's shape.

use crate::agent::ZenohAgent;
use crate::coordinator::ZenohCoordinator;
use crate::error::ZenohError;
use dptco_protocol::transport::{LinkOptions, RunConfig, Transport};
use dptco_wire::envelope::{RunKey, WIRE_VERSION};
use std::time::{Duration, Instant};

/// The link settings of a networked run.
#[derive(Debug, Clone)]
pub struct ZenohLink {
    /// The coordinator's endpoint: where it listens and agents connect, e.g.
    /// `tcp/192.168.1.10:7447`.
    pub endpoint: String,
    /// The run key that authenticates every message.
    pub run_key: RunKey,
    /// Link lease (`[runtime] zenoh_lease_ms`).
    pub lease: Duration,
    /// How long the coordinator's session may take to open.
    pub connect_timeout: Duration,
    /// How long an agent waits for a neighbour's estimate once the round's tick is in.
    pub read_timeout: Duration,
    /// The masked privacy mode's key exchange.
    pub key_exchange: bool,
    /// Wire version written on every message: [`WIRE_VERSION`] except in the tests of the
    /// refusal of another version.
    pub version: u16,
}

impl ZenohLink {
    /// The settings of a run at `endpoint` under `run_key`, with the current wire version and
    /// no key exchange.
    pub fn new(endpoint: impl Into<String>, run_key: RunKey, lease: Duration) -> Self {
        ZenohLink {
            endpoint: endpoint.into(),
            run_key,
            lease,
            connect_timeout: Duration::from_secs(10),
            read_timeout: Duration::from_secs(5),
            key_exchange: false,
            version: WIRE_VERSION,
        }
    }
}

/// The multi-host transport: a zenoh star over TCP whose hub is the coordinator.
#[derive(Debug, Clone)]
pub struct Zenoh {
    /// The link settings.
    pub link: ZenohLink,
}

impl Transport for Zenoh {
    type Error = ZenohError;
    type Coordinator = ZenohCoordinator;
    type Agent = ZenohAgent;

    fn create_coordinator(
        &self,
        cfg: &RunConfig,
        options: &LinkOptions,
    ) -> Result<ZenohCoordinator, ZenohError> {
        let mut link = self.link.clone();
        link.key_exchange = options.key_exchange;
        ZenohCoordinator::create(cfg, &link)
    }

    fn open_agent(
        &self,
        cfg: &RunConfig,
        agent: usize,
        deadline: Instant,
        options: &LinkOptions,
    ) -> Result<ZenohAgent, ZenohError> {
        let mut link = self.link.clone();
        link.key_exchange = options.key_exchange;
        ZenohAgent::open(cfg, agent, deadline, &link)
    }
}
