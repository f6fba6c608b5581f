//! dptco file formats: everything a run reads from or writes to disk.
//!
//! Topology files and graph mathematics ([`topology`]), the public scenario and the private
//! agent files ([`scenario`], [`privacy_spec`]), the data files of the data objectives
//! ([`data_file`], [`data_spec`]), trajectories and summaries ([`output`], written
//! through [`append_file`]), the output directory's lock and results ([`outdir`]), recordings of wire samples ([`recording`]), the real-time pace and the coordinator's tick log ([`pace`]), the round protocol's choice ([`rounds`]), scaffolded scenarios
//! ([`scaffold`]), the paper's design conditions evaluated for a scenario ([`conditions`]),
//! the stability of the generator's step ([`stability`]) and the accuracy planner ([`plan`]). Errors name the file and the
//! field. Built on `dptco-engine`; knows nothing of transports.

pub mod append_file;
pub mod conditions;
pub mod data_file;
pub mod data_spec;
pub mod outdir;
pub mod output;
pub mod pace;
pub mod plan;
pub mod privacy_spec;
pub mod recording;
pub mod rounds;
pub mod scaffold;
pub mod scenario;
pub mod stability;
pub mod topology;
