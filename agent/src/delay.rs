//! A test-only slowdown (`agent --test-stage-delay-us`): an [`AgentPort`] that sleeps before
//! publishing each stage's estimate, so that every stage of this agent takes at least that
//! long, under either round protocol. It lets the
//! tests make a paced run late on purpose; it changes no value.

use dptco_protocol::transport::{AgentPort, Command, KEY_LEN};
use dptco_wire::tag::Tag;
use std::time::{Duration, Instant};

/// `port`, with every stage made at least `delay` longer.
pub struct Delayed<P> {
    /// The real port.
    pub port: P,
    /// The sleep before each stage's estimate.
    pub delay: Duration,
}

impl<P: AgentPort> AgentPort for Delayed<P> {
    type Error = P::Error;

    fn publish_key(&mut self, key: &[u8; KEY_LEN]) -> Result<(), Self::Error> {
        self.port.publish_key(key)
    }

    fn read_neighbour_keys(&mut self) -> Result<Vec<[u8; KEY_LEN]>, Self::Error> {
        self.port.read_neighbour_keys()
    }

    fn publish_estimate(&mut self, tag: Tag, varpi: &[f64]) -> Result<(), Self::Error> {
        if tag != Tag::START && !self.delay.is_zero() {
            std::thread::sleep(self.delay);
        }
        self.port.publish_estimate(tag, varpi)
    }

    fn announce_ready(&mut self) -> Result<(), Self::Error> {
        self.port.announce_ready()
    }

    fn wait_tick(&mut self, deadline: Instant) -> Result<Command, Self::Error> {
        self.port.wait_tick(deadline)
    }

    fn read_neighbours(&mut self, tag: Tag, out: &mut [Vec<f64>]) -> Result<(), Self::Error> {
        self.port.read_neighbours(tag, out)
    }

    fn wait_neighbours(
        &mut self,
        tag: Tag,
        out: &mut [Vec<f64>],
        deadline: Instant,
    ) -> Result<bool, Self::Error> {
        self.port.wait_neighbours(tag, out, deadline)
    }

    fn report_waiting(&mut self, tag: Tag) -> Result<(), Self::Error> {
        self.port.report_waiting(tag)
    }

    fn report_done(&mut self, tag: Tag, status: u32, error_norm: f64) -> Result<(), Self::Error> {
        self.port.report_done(tag, status, error_norm)
    }
}
