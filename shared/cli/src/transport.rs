//! `--transport` and the flags of a networked run, shared by `agent`, `coordinator run` and
//! `coordinator launch`, and the zenoh link they describe.

use clap::{Args, ValueEnum};
use dptco_formats::scenario::RuntimeSpec;
use dptco_zenoh::run_key::{self, RunKeyFileError};
use dptco_zenoh::ZenohLink;
use std::ffi::OsString;
use std::path::PathBuf;
use std::time::Duration;

/// `--transport` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ValueEnum)]
pub enum TransportKind {
    /// Zero-copy shared memory: every process on this host (the default).
    #[default]
    Iceoryx2,
    /// zenoh over TCP: processes on several hosts, the coordinator's session the hub.
    Zenoh,
}

/// Which transport a process uses and, over zenoh, where the hub is and the run key.
#[derive(Debug, Clone, Default, Args)]
pub struct TransportArgs {
    /// The transport between the run's processes: `iceoryx2` (one host) or `zenoh` (several
    /// hosts). Every process of a run must use the same.
    #[arg(long, value_enum, default_value_t = TransportKind::default())]
    pub transport: TransportKind,
    /// zenoh: the run key file (64 hexadecimal digits; `coordinator keygen` writes one). If
    /// absent, the key comes from the DPTCO_RUN_KEY environment variable. Every process of a
    /// run must hold the same key.
    #[arg(long, value_name = "FILE")]
    pub run_key: Option<PathBuf>,
    /// Wire version written on every zenoh message; only to test that a peer of another
    /// version is refused.
    #[arg(long, hide = true)]
    pub wire_version: Option<u16>,
}

impl TransportArgs {
    /// The zenoh link at `endpoint` with the run's `[runtime]` deadlines.
    pub fn zenoh_link(
        &self,
        endpoint: &str,
        runtime: &RuntimeSpec,
    ) -> Result<ZenohLink, RunKeyFileError> {
        let key = run_key::resolve(self.run_key.as_deref())?;
        let mut link = ZenohLink::new(endpoint, key, Duration::from_millis(runtime.zenoh_lease_ms));
        link.connect_timeout = Duration::from_millis(runtime.connect_timeout_ms);
        link.read_timeout = Duration::from_millis(runtime.stage_timeout_ms);
        if let Some(v) = self.wire_version {
            link.version = v;
        }
        Ok(link)
    }

    /// The same flags as arguments for another process of the run (the run key file included,
    /// not the key itself).
    pub fn to_args(&self) -> Vec<OsString> {
        let name = self
            .transport
            .to_possible_value()
            .expect("named")
            .get_name()
            .to_owned();
        let mut out: Vec<OsString> = vec!["--transport".into(), name.into()];
        if let Some(file) = &self.run_key {
            out.extend(["--run-key".into(), file.clone().into()]);
        }
        if let Some(v) = self.wire_version {
            out.extend(["--wire-version".into(), v.to_string().into()]);
        }
        out
    }
}
