//! [`ScenarioError`]: what can be wrong with a scenario or private file. A leaf of the
//! scenario folder: [`crate::data_spec`] uses it without depending on the rest of the folder.
//!
//! Convention of the crate: an underlying error (I/O, the TOML parser's) is kept typed in its
//! variant and quoted in the message, deliberately not an error `source`, so that an error
//! chain printed with `{:#}` does not repeat it.

use crate::data_file::DataFileError;
use crate::topology::TopologyError;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// A problem with a scenario or private file.
#[derive(Debug, Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{file}: cannot read: {cause}")]
    Io {
        /// The file.
        file: PathBuf,
        /// The cause. Quoted in the message and deliberately not an error `source`, so that
        /// an error chain printed with `{:#}` does not repeat it.
        cause: std::io::Error,
    },
    /// The file is not valid TOML or does not match the format (the message names the field).
    #[error("{file}: {}", .cause.to_string().trim_end())]
    Parse {
        /// The file.
        file: PathBuf,
        /// The parser's error, with the line, the column and the field (quoted in the
        /// message, not a `source`; boxed, as it is large).
        cause: Box<toml::de::Error>,
    },
    /// A field has a value that is not allowed.
    #[error("{file}: field `{field}`: {problem}")]
    Invalid {
        /// The file.
        file: PathBuf,
        /// The field, dotted (e.g. `objective.a`).
        field: String,
        /// What is wrong.
        problem: String,
    },
    /// A field has a value that is not allowed, at a known place in the file.
    #[error("{file}: line {line}, column {column}: field `{field}`: {problem}")]
    InvalidAt {
        /// The file.
        file: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// The field, dotted.
        field: String,
        /// What is wrong.
        problem: String,
    },
    /// A data file named by a private file is not usable.
    #[error(transparent)]
    Data(#[from] DataFileError),
    /// An agent of the topology has no private file: the topology's agent ids and the
    /// scenario's agents (the `agent-<id>.toml` files of its private directory) differ.
    #[error(transparent)]
    AgentsDiffer(Box<AgentsDiffer>),
    /// The topology file is invalid.
    #[error(transparent)]
    Topology(#[from] TopologyError),
}

/// A private file that is missing because the topology lists an agent the scenario has no
/// file for ([`ScenarioError::AgentsDiffer`]): both lists of ids and their differences.
#[derive(Debug, Error)]
#[error(
    "{file}: cannot read: {cause}: the topology's agent ids and the scenario's agents differ: {topology_file} lists {topology_ids:?}, {private_dir} has private files for {scenario_ids:?} (only in the topology: {only_in_topology:?}; only in the scenario: {only_in_scenario:?})"
)]
pub struct AgentsDiffer {
    /// The private file that is missing.
    pub file: PathBuf,
    /// Why it cannot be read (quoted, not a `source`, as for [`ScenarioError::Io`]).
    pub cause: std::io::Error,
    /// The topology file.
    pub topology_file: PathBuf,
    /// The topology's agent ids, in its order.
    pub topology_ids: Vec<u32>,
    /// The scenario's private directory.
    pub private_dir: PathBuf,
    /// The ids of the private files present there, sorted.
    pub scenario_ids: Vec<u32>,
    /// Ids of the topology without a private file, sorted.
    pub only_in_topology: Vec<u32>,
    /// Ids with a private file that the topology does not list, sorted.
    pub only_in_scenario: Vec<u32>,
}

/// The error of `field` in `file`, with what is wrong.
pub(crate) fn invalid(
    file: &Path,
    field: impl Into<String>,
    problem: impl Into<String>,
) -> ScenarioError {
    ScenarioError::Invalid {
        file: file.to_path_buf(),
        field: field.into(),
        problem: problem.into(),
    }
}
