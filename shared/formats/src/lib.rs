//! dptco file formats: everything a run reads from or writes to disk.
//!
//! - [`topology`]: topology files and the graph they describe (Laplacian, spectrum);
//! - [`scenario`], [`privacy_spec`]: the public scenario and the private agent files;
//! - [`data_file`], [`data_spec`]: the data files of the data objectives;
//! - [`output`]: trajectories, the coordinator's record and the summary (`summary.json`);
//! - [`clock_log`]: the coordinator's tick log (`clock.csv`) and the summary's `pace`;
//! - [`recording`]: recordings of the wire messages of a run;
//! - [`outdir`]: the output directory's claim and the results of an earlier run in it;
//! - [`scaffold`]: scaffolded quadratic scenarios for any topology.
//!
//! Errors name the file and the field. Built on `dptco-engine` (the parameters files turn
//! into), `dptco-wire` (the run-time words files store) and `dptco-os` (the mapped trajectory
//! file, the lock's descriptor); knows nothing of transports.

pub mod checkpoint;
pub mod clock_log;
pub mod data_file;
pub mod data_spec;
pub mod outdir;
pub mod output;
pub mod privacy_spec;
pub mod recording;
pub mod scaffold;
pub mod scenario;
pub mod topology;
