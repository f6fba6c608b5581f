//! The two ends of a [`Notified`] service: a [`Writer`] (publisher and notifier) sends a
//! sample and wakes the readers, a [`Reader`] (subscriber and listener) takes samples and
//! blocks until woken. The coordinator writes the clock and reads the done service; every
//! agent reads the clock and writes the done service.

use crate::error::{receive_error, send_error, IpcError};
use crate::names::Svc;
use crate::services::Notified;
use crate::wait::wait_on;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use std::fmt::Debug;
use std::time::Duration;

/// One end of a [`Notified`] service: a port on its samples and one on its events.
pub(crate) struct End<S, E> {
    /// Service name, for errors.
    name: String,
    samples: S,
    events: E,
}

/// The writing end of a [`Notified`] service of `P`.
pub(crate) type Writer<P> = End<Publisher<Svc, P, ()>, Notifier<Svc>>;

/// The reading end of a [`Notified`] service of `P`.
pub(crate) type Reader<P> = End<Subscriber<Svc, P, ()>, Listener<Svc>>;

impl<S, E> End<S, E> {
    /// The end of service `name` made of these ports.
    fn new(name: &str, samples: S, events: E) -> Self {
        End {
            name: name.to_owned(),
            samples,
            events,
        }
    }

    /// Service name.
    pub(crate) fn name(&self) -> &str {
        &self.name
    }
}

impl<P: Debug + IceoryxSend + ZeroCopySend + 'static> Notified<P> {
    /// The writing end: a publisher and a notifier.
    pub(crate) fn writer(&self) -> Result<Writer<P>, IpcError> {
        Ok(End::new(
            self.name(),
            self.samples.publisher()?,
            self.notifier()?,
        ))
    }

    /// The reading end: a subscriber (with the run's buffer) and a listener.
    pub(crate) fn reader(&self) -> Result<Reader<P>, IpcError> {
        Ok(End::new(
            self.name(),
            self.samples.subscriber()?,
            self.listener()?,
        ))
    }
}

impl<P: Debug + IceoryxSend + ZeroCopySend + 'static> Writer<P> {
    /// Sends `value` and wakes the readers.
    pub(crate) fn send(&self, value: P) -> Result<(), IpcError> {
        self.samples
            .send_copy(value)
            .map_err(|e| send_error(&self.name, e))?;
        self.events
            .notify()
            .map_err(|e| send_error(&self.name, e))?;
        Ok(())
    }
}

impl<P: Debug + IceoryxSend + ZeroCopySend + 'static> Reader<P> {
    /// The oldest sample not taken yet, if any. Does not block.
    pub(crate) fn receive(&self) -> Result<Option<Sample<Svc, P, ()>>, IpcError> {
        self.samples
            .receive()
            .map_err(|e| receive_error(&self.name, e))
    }

    /// The listener that wakes this reader, for a wait on several listeners at once.
    pub(crate) fn listener(&self) -> &Listener<Svc> {
        &self.events
    }

    /// Blocks until a writer wakes this reader or `timeout` passes; returns whether a peer
    /// was found dead meanwhile (see [`wait_on`]).
    pub(crate) fn wait(&self, timeout: Duration) -> Result<bool, IpcError> {
        wait_on(&self.events, &self.name, timeout)
    }
}
