//! [`TopologyError`]: everything that can be wrong with a topology, naming the origin, the field
//! and the problem.

/// Everything that can be wrong with a topology.
///
/// Each variant carries the `origin` (a file path or a generator call), the
/// `field` concerned, and the details of the problem; the messages quote all
/// three.
#[derive(Debug, thiserror::Error)]
pub enum TopologyError {
    /// The file could not be read.
    #[error("{origin}: cannot read topology file: {cause}")]
    Io {
        /// The file that could not be read.
        origin: String,
        /// The underlying I/O error. Quoted in the message and deliberately not an error
        /// `source`, so that an error chain printed with `{:#}` does not repeat it.
        cause: std::io::Error,
    },
    /// The text is not valid TOML, or a top-level field is missing,
    /// mistyped or unknown.
    #[error("{origin}: invalid topology TOML: {}", .cause.to_string().trim_end())]
    Toml {
        /// Where the text came from.
        origin: String,
        /// The TOML parser's error, with line, column and field (quoted in the message, not
        /// a `source`, as for [`TopologyError::Io`]; boxed, as it is large).
        cause: Box<toml::de::Error>,
    },
    /// A key that the format does not define.
    #[error("{origin}: {field}: unknown field ({details})")]
    UnknownField {
        /// Where the topology came from.
        origin: String,
        /// The unknown key, e.g. `edges[2].colour`.
        field: String,
        /// The keys that are allowed there.
        details: String,
    },
    /// The agent list is empty.
    #[error("{origin}: {field}: the agent list is empty; at least two agents are needed")]
    EmptyAgents {
        /// Where the topology came from.
        origin: String,
        /// Always `agents`.
        field: String,
    },
    /// More agents than [`MAX_AGENTS`].
    #[error("{origin}: {field}: {count} agents declared, at most {max} are supported")]
    TooManyAgents {
        /// Where the topology came from.
        origin: String,
        /// Always `agents`.
        field: String,
        /// The number of agents declared.
        count: usize,
        /// The supported maximum.
        max: usize,
    },
    /// An entry of `agents` that is not an integer.
    #[error("{origin}: {field}: {details}")]
    MalformedAgent {
        /// Where the topology came from.
        origin: String,
        /// The entry, e.g. `agents[2]`.
        field: String,
        /// What was found instead of an integer id.
        details: String,
    },
    /// An agent id outside `1..=u32::MAX`.
    #[error("{origin}: {field}: agent id {id} is not a positive integer of at most 4294967295")]
    InvalidId {
        /// Where the topology came from.
        origin: String,
        /// The entry, e.g. `agents[0]`.
        field: String,
        /// The offending id.
        id: i64,
    },
    /// The same id listed twice in `agents`.
    #[error("{origin}: {field}: duplicate agent id {id}, already listed as {first_field}")]
    DuplicateAgent {
        /// Where the topology came from.
        origin: String,
        /// The repeated entry, e.g. `agents[4]`.
        field: String,
        /// The repeated id.
        id: u32,
        /// The first entry with that id.
        first_field: String,
    },
    /// An entry of `edges` with the wrong shape or types.
    #[error("{origin}: {field}: {details}")]
    MalformedEdge {
        /// Where the topology came from.
        origin: String,
        /// The entry, e.g. `edges[3]` or `edges[3].weight`.
        field: String,
        /// What is wrong with it.
        details: String,
    },
    /// An edge endpoint that is not in `agents`.
    #[error("{origin}: {field}: agent {id} is not listed in `agents`")]
    UnknownAgent {
        /// Where the topology came from.
        origin: String,
        /// The edge, e.g. `edges[3]`.
        field: String,
        /// The unknown id.
        id: i64,
    },
    /// An edge from an agent to itself.
    #[error("{origin}: {field}: self-loop on agent {id}")]
    SelfLoop {
        /// Where the topology came from.
        origin: String,
        /// The edge, e.g. `edges[3]`.
        field: String,
        /// The agent.
        id: u32,
    },
    /// A weight that is zero, negative, infinite or NaN.
    #[error("{origin}: {field}: weight {weight} must be finite and greater than 0")]
    InvalidWeight {
        /// Where the topology came from.
        origin: String,
        /// The weight, e.g. `edges[3].weight`.
        field: String,
        /// The offending weight.
        weight: f64,
    },
    /// The same undirected edge listed twice with the same weight.
    #[error(
        "{origin}: {field}: duplicate edge [{a}, {b}], already listed as {first_field}; \
         undirected edges are listed once"
    )]
    DuplicateEdge {
        /// Where the topology came from.
        origin: String,
        /// The repeated edge, e.g. `edges[3]`.
        field: String,
        /// First endpoint as written in the repeated entry.
        a: u32,
        /// Second endpoint as written in the repeated entry.
        b: u32,
        /// The first entry with the same pair.
        first_field: String,
    },
    /// The same undirected edge listed twice with different weights.
    #[error(
        "{origin}: {field}: asymmetric or conflicting weight {weight} for edge [{a}, {b}], \
         {first_field} gives it weight {first_weight}; undirected edges are listed once"
    )]
    AsymmetricWeight {
        /// Where the topology came from.
        origin: String,
        /// The repeated edge, e.g. `edges[3]`.
        field: String,
        /// First endpoint as written in the repeated entry.
        a: u32,
        /// Second endpoint as written in the repeated entry.
        b: u32,
        /// The weight of the repeated entry.
        weight: f64,
        /// The first entry with the same pair.
        first_field: String,
        /// The weight of the first entry.
        first_weight: f64,
    },
    /// An agent without any edge.
    #[error("{origin}: {field}: agent {id} has no edge (isolated agent)")]
    IsolatedAgent {
        /// Where the topology came from.
        origin: String,
        /// The agent's entry, e.g. `agents[5]`.
        field: String,
        /// The isolated agent.
        id: u32,
    },
    /// The graph has more than one connected component.
    #[error("{origin}: {field}: the graph is disconnected: {details}")]
    Disconnected {
        /// Where the topology came from.
        origin: String,
        /// Always `edges`.
        field: String,
        /// The connected components, as agent ids in file order.
        components: Vec<Vec<u32>>,
        /// The components and an unreachable agent, in words.
        details: String,
    },
    /// A generator argument out of range.
    #[error("{origin}: {field}: {details}")]
    InvalidParameter {
        /// The generator call, e.g. `ring(2)`.
        origin: String,
        /// The argument, e.g. `n`.
        field: String,
        /// The accepted range.
        details: String,
    },
}
