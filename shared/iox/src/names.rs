//! What identifies a run in iceoryx2: its domain (the config prefix derived from the run id),
//! the service variant, the names of its nodes and services, and the sizes every process of a
//! run agrees on.

use crate::error::IpcError;
use dptco_protocol::transport::{validate_run_id, ConfigError};
use iceoryx2::config::Config;
use iceoryx2::prelude::*;
use std::time::Duration;

/// The iceoryx2 service variant of every link and of anything else that opens a run's
/// services: inter-process, with ports used from the thread that made them. Every process of
/// a run is single-threaded on the round path, and the thread-safe variant's lock around each
/// port operation costs about 10 us per round at N = 6 (`BENCHMARKS.md`).
pub type Svc = ipc::Service;

/// Period of the liveness checks done while a link waits.
pub const LIVENESS_PERIOD: Duration = Duration::from_millis(150);

/// Name of the coordinator's iceoryx2 node.
pub const COORDINATOR_NODE_NAME: &str = "coordinator";

/// Name of an [`crate::Observer`]'s iceoryx2 node.
pub const OBSERVER_NODE_NAME: &str = "observer";

/// Read-only ports that every service of a run keeps free for observers ([`crate::Observer`]:
/// a test spy, a recorder of the wire) beyond the ports of the run's own processes: one more
/// subscriber on each pub/sub service, one more listener on each event service. Publisher limits
/// stay exact, so an observer can read the wire but not write to it.
pub const OBSERVER_SLOTS: usize = 1;

/// Samples an observer's subscriber buffers per publisher. An observer takes no part in the
/// lockstep, so it may fall this many rounds behind the run before the oldest samples are
/// dropped for it (safe overflow: publishers never wait for an observer). This sets only the
/// services' `subscriber_max_buffer_size`; the run's own subscribers keep their small buffers.
pub const OBSERVER_BUFFER: usize = 1024;

/// Directory where iceoryx2 places its POSIX shared-memory objects on this platform.
pub const SHM_DIR: &str = "/dev/shm";

/// How long an opener waits for a service that another process is still creating.
const CREATION_TIMEOUT: Duration = Duration::from_secs(5);

/// Event id: a new sample is available.
pub(crate) const EVENT_SAMPLE: EventId = EventId::new(0);
/// Event id: a peer node was found dead and removed.
pub(crate) const EVENT_PEER_DEAD: EventId = EventId::new(1);
/// Largest event id of the run's event services.
pub(crate) const EVENT_ID_MAX: usize = 1;

/// Start of the file name of everything iceoryx2 creates for any dptco run: the run's prefix
/// is this, the run id and a `.` ([`run_prefix`]).
pub(crate) const FILE_PREFIX: &str = "dptco.";

/// File-name prefix of everything iceoryx2 creates for the run. The terminating `.` cannot
/// occur in a run id, so no run's prefix is a prefix of another's.
pub(crate) fn run_prefix(run_id: &str) -> String {
    format!("{FILE_PREFIX}{run_id}.")
}

/// The iceoryx2 configuration of a run: defaults, with the run's own prefix and a creation
/// timeout suited to a crowded start-up. Independent of any iceoryx2 config file.
pub fn iceoryx_config(run_id: &str) -> Result<Config, IpcError> {
    validate_run_id(run_id)?;
    let mut config = Config::default();
    config.global.prefix =
        FileName::new(run_prefix(run_id).as_bytes()).map_err(|e| ConfigError::InvalidRunId {
            run_id: format!("{run_id} ({e:?})"),
        })?;
    config.global.creation_timeout = CREATION_TIMEOUT;
    Ok(config)
}

/// Node name of agent `index`.
pub fn agent_node_name(index: usize) -> String {
    format!("agent-{index}")
}

/// Name of the run's clock services (pub/sub and event).
pub(crate) fn clock_service_name(run: &str) -> String {
    format!("dptco/{run}/clock")
}

/// Name of the run's done services (pub/sub and event).
pub(crate) fn done_service_name(run: &str) -> String {
    format!("dptco/{run}/done")
}

/// Name of the service of agent `agent`'s estimates.
pub(crate) fn estimate_service_name(run: &str, agent: usize) -> String {
    format!("dptco/{run}/varpi/{agent}")
}

/// Name of agent `agent`'s wake-up event service: the agents it reads notify it after each
/// estimate they publish under the per-tick protocol.
pub(crate) fn wake_service_name(run: &str, agent: usize) -> String {
    format!("dptco/{run}/wake/{agent}")
}

/// Name of the service of agent `agent`'s public key (masked mode).
pub(crate) fn key_service_name(run: &str, agent: usize) -> String {
    format!("dptco/{run}/key/{agent}")
}

/// The iceoryx2 form of the service name `name`.
pub(crate) fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name)
        .map_err(|e| ConfigError::Inconsistent(format!("service name {name:?}: {e:?}")).into())
}

#[cfg(test)]
mod tests {
    use super::*;
    use dptco_protocol::transport::MAX_RUN_ID_LEN;

    #[test]
    fn run_ids_are_validated() {
        assert!(validate_run_id("run_01-A").is_ok());
        assert!(iceoryx_config(&"x".repeat(MAX_RUN_ID_LEN)).is_ok());
        for bad in [
            "",
            "a.b",
            "a/b",
            "dé",
            " a",
            &"x".repeat(MAX_RUN_ID_LEN + 1),
        ] {
            let err = iceoryx_config(bad).unwrap_err();
            assert!(err.to_string().contains("invalid run id"), "{err}");
            assert!(matches!(
                err,
                IpcError::Config(ConfigError::InvalidRunId { .. })
            ));
        }
    }

    #[test]
    fn names_are_scoped_by_the_run() {
        assert_eq!(run_prefix("r1"), "dptco.r1.");
        assert_eq!(agent_node_name(7), "agent-7");
        assert_eq!(clock_service_name("r1"), "dptco/r1/clock");
        assert_eq!(done_service_name("r1"), "dptco/r1/done");
        assert_eq!(estimate_service_name("r1", 3), "dptco/r1/varpi/3");
        assert_eq!(key_service_name("r1", 3), "dptco/r1/key/3");
        assert_eq!(wake_service_name("r1", 3), "dptco/r1/wake/3");
        assert!(service_name(&estimate_service_name("r1", 3)).is_ok());
    }
}
