//! Opening a run's zenoh session, and the inbox every subscription of a process feeds.
//!
//! A process holds one session. The coordinator's is a router that listens on the run's
//! endpoint; every agent's is a client that connects to it, so the run is a star whose hub is
//! the coordinator (since zenoh 1.9 peers no longer relay for each other, and a star needs no
//! agent to know another agent's address). Scouting is off: a run's members are exactly those
//! given the endpoint. Every sample and every liveliness change reaches the process's
//! [`Inbox`] in arrival order, so the protocol waits on one channel with one deadline and
//! never polls.

use crate::error::ZenohError;
use dptco_wire::envelope::{seal_version, NetMessage, RunKey};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::time::{Duration, Instant};
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::SampleKind;
use zenoh::{Config, Session, Wait};

/// How long the hub tries to listen on its endpoint before it gives up.
const LISTEN_TIMEOUT_MS: u64 = 1000;

/// How long one attempt of a member to open its link may take (zenoh's 10 s by default). Once
/// the coordinator's link is lost a client tries to reconnect, and closing its session waits for
/// that attempt: towards a host that drops packets without an answer, for this long. A link
/// opens in a few round trips; a failed attempt at the start is retried until the connect
/// timeout.
const OPEN_ATTEMPT_TIMEOUT_MS: u64 = 2000;

/// Which end of the star a session is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The coordinator: a router listening on the endpoint.
    Hub,
    /// An agent: a client connected to the endpoint.
    Member,
}

/// What a session needs to open.
#[derive(Debug, Clone)]
pub struct SessionSpec<'a> {
    /// Hub or member.
    pub role: Role,
    /// The endpoint to listen on (hub) or connect to (member), e.g. `tcp/10.0.0.1:7447`.
    pub endpoint: &'a str,
    /// Link lease: a peer silent for this long is declared gone.
    pub lease: Duration,
    /// How long opening may take.
    pub timeout: Duration,
}

fn set(config: &mut Config, setting: &'static str, value: String) -> Result<(), ZenohError> {
    config
        .insert_json5(setting, &value)
        .map_err(|e| ZenohError::Setting {
            setting,
            value,
            cause: e.into(),
        })
}

/// The zenoh configuration of `spec`.
pub fn config_of(spec: &SessionSpec<'_>) -> Result<Config, ZenohError> {
    let mut config = Config::default();
    let endpoint = serde_json_string(spec.endpoint);
    let timeout_ms = spec
        .timeout
        .as_millis()
        .clamp(1, i64::MAX as u128)
        .to_string();
    match spec.role {
        Role::Hub => {
            set(&mut config, "mode", "\"router\"".into())?;
            set(&mut config, "listen/endpoints", format!("[{endpoint}]"))?;
            set(&mut config, "listen/exit_on_failure", "true".into())?;
            // A port that is taken stays taken: fail at once instead of retrying.
            set(
                &mut config,
                "listen/timeout_ms",
                LISTEN_TIMEOUT_MS.to_string(),
            )?;
            set(&mut config, "connect/endpoints", "[]".into())?;
        }
        Role::Member => {
            set(&mut config, "mode", "\"client\"".into())?;
            set(&mut config, "connect/endpoints", format!("[{endpoint}]"))?;
            set(&mut config, "connect/exit_on_failure", "true".into())?;
            set(&mut config, "connect/timeout_ms", timeout_ms)?;
            set(
                &mut config,
                "connect/retry",
                "{ period_init_ms: 100, period_max_ms: 500, period_increase_factor: 2 }".into(),
            )?;
            set(&mut config, "listen/endpoints", "[]".into())?;
            set(
                &mut config,
                "transport/unicast/open_timeout",
                OPEN_ATTEMPT_TIMEOUT_MS.to_string(),
            )?;
        }
    }
    set(&mut config, "scouting/multicast/enabled", "false".into())?;
    set(&mut config, "scouting/gossip/enabled", "false".into())?;
    set(
        &mut config,
        "transport/link/tx/lease",
        spec.lease.as_millis().to_string(),
    )?;
    Ok(config)
}

/// `text` as a JSON string literal.
fn serde_json_string(text: &str) -> String {
    let mut out = String::with_capacity(text.len() + 2);
    out.push('"');
    for c in text.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if c.is_control() => out.push_str(&format!("\\u{:04x}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// Opens the session of `spec`. Never call this inside a current-thread tokio runtime:
/// zenoh runs its own.
pub fn open_session(spec: &SessionSpec<'_>) -> Result<Session, ZenohError> {
    let config = config_of(spec)?;
    if spec.role == Role::Hub {
        probe_listen(spec.endpoint)?;
    }
    zenoh::open(config).wait().map_err(|e| ZenohError::Open {
        action: match spec.role {
            Role::Hub => "listen on",
            Role::Member => "connect to",
        },
        endpoint: spec.endpoint.to_owned(),
        cause: e.into(),
    })
}

/// Makes the TCP links of this process's session close without blocking: zenoh 1.10 sets
/// `SO_LINGER` to 10 s on every TCP link, so closing a link whose peer is unreachable (a host
/// cut off, once the lease expires) blocks the zenoh thread that drops it for 10 s. Those are
/// the two workers of zenoh's receiving run-time, which then deliver nothing (no report, no
/// leave message) and hold up the session's close. Call this whenever a link was added (the
/// links that exist are changed, later ones are not) and before closing the session. A failure
/// is logged, not returned: the run goes on, only its end after a partition is slower.
pub fn stop_lingering(process: &str) {
    match dptco_os::socket::stop_lingering() {
        Ok(changed) => {
            tracing::trace!(process, changed, "TCP links set to close without lingering")
        }
        Err(e) => tracing::debug!(process, "cannot list this process's sockets: {e}"),
    }
}

/// Fails with the operating system's reason if a TCP endpoint's address cannot be bound now
/// (a port in use, an address not of this host): zenoh itself only reports that its listen
/// deadline elapsed. Endpoints that are not `tcp/HOST:PORT` are left to zenoh.
fn probe_listen(endpoint: &str) -> Result<(), ZenohError> {
    let Some(address) = endpoint.strip_prefix("tcp/") else {
        return Ok(());
    };
    let address = address.split(['#', '?']).next().unwrap_or(address);
    let Ok(addrs) = std::net::ToSocketAddrs::to_socket_addrs(address) else {
        return Ok(());
    };
    for addr in addrs {
        if let Err(e) = std::net::TcpListener::bind(addr) {
            return Err(ZenohError::Open {
                action: "listen on",
                endpoint: endpoint.to_owned(),
                cause: e.into(),
            });
        }
    }
    Ok(())
}

/// Where a sample came from: which of the process's subscriptions delivered it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Feed {
    /// The clock.
    Clock,
    /// Some agent's reports (the key expression says which).
    Done,
    /// The estimates of the `p`-th neighbour.
    Estimate(usize),
    /// The public key of the `p`-th neighbour.
    Key(usize),
}

/// One event of a process's subscriptions.
#[derive(Debug)]
pub enum Incoming {
    /// A sample as it arrived, not yet opened.
    Sample {
        /// The subscription.
        feed: Feed,
        /// The key expression it was published on.
        key: String,
        /// Its bytes.
        bytes: Vec<u8>,
    },
    /// A liveliness token appeared (`alive`) or went away.
    Liveliness {
        /// The token's key expression.
        key: String,
        /// Whether the token now exists.
        alive: bool,
    },
}

/// The receiving end of a process's subscriptions, in arrival order.
pub struct Inbox {
    sender: Sender<Incoming>,
    receiver: Receiver<Incoming>,
}

impl Default for Inbox {
    fn default() -> Self {
        Self::new()
    }
}

impl Inbox {
    /// An empty inbox.
    pub fn new() -> Self {
        let (sender, receiver) = mpsc::channel();
        Inbox { sender, receiver }
    }

    /// Subscribes to `key` and sends what arrives to this inbox as `feed`.
    pub fn subscribe(
        &self,
        session: &Session,
        key: &str,
        feed: Feed,
    ) -> Result<Subscriber<()>, ZenohError> {
        let sender = self.sender.clone();
        session
            .declare_subscriber(key.to_owned())
            .callback(move |sample| {
                let _ = sender.send(Incoming::Sample {
                    feed,
                    key: sample.key_expr().as_str().to_owned(),
                    bytes: sample.payload().to_bytes().into_owned(),
                });
            })
            .wait()
            .map_err(ZenohError::declare("a subscriber", key))
    }

    /// Follows the liveliness tokens matching `key`, those that exist now included.
    pub fn watch(&self, session: &Session, key: &str) -> Result<Subscriber<()>, ZenohError> {
        let sender = self.sender.clone();
        session
            .liveliness()
            .declare_subscriber(key.to_owned())
            .history(true)
            .callback(move |sample| {
                let _ = sender.send(Incoming::Liveliness {
                    key: sample.key_expr().as_str().to_owned(),
                    alive: sample.kind() == SampleKind::Put,
                });
            })
            .wait()
            .map_err(ZenohError::declare("a liveliness subscriber", key))
    }

    /// The next event, waiting until `deadline`; `Ok(None)` once it passed. Fails when the
    /// session is gone.
    pub fn next(&self, deadline: Instant, run: &str) -> Result<Option<Incoming>, ZenohError> {
        let timeout = deadline.saturating_duration_since(Instant::now());
        match self.receiver.recv_timeout(timeout) {
            Ok(event) => Ok(Some(event)),
            Err(RecvTimeoutError::Timeout) => Ok(None),
            Err(RecvTimeoutError::Disconnected) => Err(ZenohError::Closed {
                run: run.to_owned(),
            }),
        }
    }
}

/// A publisher of sealed messages on one key expression: reliable, blocking when congested
/// (never dropping), sent at once.
pub struct Outlet {
    key: String,
    run_key: RunKey,
    version: u16,
    publisher: Publisher<'static>,
}

impl Outlet {
    /// Declares the publisher on `key`, sealing with `run_key` at wire `version`.
    pub fn declare(
        session: &Session,
        key: String,
        run_key: &RunKey,
        version: u16,
    ) -> Result<Self, ZenohError> {
        let publisher = session
            .declare_publisher(key.clone())
            .congestion_control(CongestionControl::Block)
            .express(true)
            .priority(Priority::RealTime)
            .wait()
            .map_err(ZenohError::declare("a publisher", &key))?;
        Ok(Outlet {
            key,
            run_key: run_key.clone(),
            version,
            publisher,
        })
    }

    /// The key expression.
    pub fn key(&self) -> &str {
        &self.key
    }

    /// Seals and publishes `message`.
    pub fn send(&self, message: &NetMessage) -> Result<(), ZenohError> {
        let bytes = seal_version(&self.run_key, &self.key, message, self.version);
        self.publisher
            .put(bytes)
            .wait()
            .map_err(|e| ZenohError::Send {
                key: self.key.clone(),
                cause: e.into(),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_are_quoted_as_json() {
        assert_eq!(
            serde_json_string("tcp/127.0.0.1:7447"),
            "\"tcp/127.0.0.1:7447\""
        );
        assert_eq!(serde_json_string("a\"b\\c"), "\"a\\\"b\\\\c\"");
    }

    #[test]
    fn a_taken_port_is_named_with_the_system_reason() {
        let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let endpoint = format!("tcp/{}", taken.local_addr().unwrap());
        let err = probe_listen(&endpoint).unwrap_err();
        assert!(
            matches!(
                &err,
                ZenohError::Open { cause: crate::error::ZenohCause::Io(e), .. }
                    if e.kind() == std::io::ErrorKind::AddrInUse
            ),
            "{err:?}"
        );
        let err = err.to_string();
        assert!(err.contains(&endpoint) && err.contains("in use"), "{err}");
        drop(taken);
        probe_listen("udp/127.0.0.1:1").unwrap();
    }

    #[test]
    fn hub_and_member_configurations_are_accepted() {
        // Each setting as the configuration holds it, in JSON.
        let get = |config: &Config, key: &str| {
            config
                .get_json(key)
                .unwrap_or_else(|e| panic!("{key}: {e}"))
        };
        let endpoint = r#"["tcp/127.0.0.1:7447"]"#;
        for (role, mode, listen, connect, side, timeout) in [
            (
                Role::Hub,
                r#""router""#,
                endpoint,
                "[]",
                "listen",
                LISTEN_TIMEOUT_MS,
            ),
            (Role::Member, r#""client""#, "[]", endpoint, "connect", 3000),
        ] {
            let spec = SessionSpec {
                role,
                endpoint: "tcp/127.0.0.1:7447",
                lease: Duration::from_millis(1500),
                timeout: Duration::from_secs(3),
            };
            let config = config_of(&spec).unwrap();
            assert_eq!(get(&config, "mode"), mode, "{role:?}");
            assert_eq!(get(&config, "listen/endpoints"), listen, "{role:?}");
            assert_eq!(get(&config, "connect/endpoints"), connect, "{role:?}");
            // The side that listens or dials gives up after its timeout instead of retrying.
            let exit = get(&config, &format!("{side}/exit_on_failure"));
            assert_eq!(exit, "true", "{role:?}");
            let ms = get(&config, &format!("{side}/timeout_ms"));
            assert_eq!(ms, timeout.to_string(), "{role:?}");
            // Scouting off: a run's members are exactly those given the endpoint.
            for key in ["scouting/multicast/enabled", "scouting/gossip/enabled"] {
                assert_eq!(get(&config, key), "false", "{role:?}: {key}");
            }
            assert_eq!(get(&config, "transport/link/tx/lease"), "1500", "{role:?}");
            // A member's attempt to open a link is bounded, so that closing it after the
            // coordinator's link was lost does not wait zenoh's 10 s for a reconnection.
            if role == Role::Member {
                let open = get(&config, "transport/unicast/open_timeout");
                assert_eq!(open, OPEN_ATTEMPT_TIMEOUT_MS.to_string());
            }
        }
    }
}
