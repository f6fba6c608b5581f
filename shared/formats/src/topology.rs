//! Communication topologies: undirected, weighted, connected agent graphs.
//!
//! A topology names the agents taking part in a distributed optimization and
//! the symmetric, positively weighted links between them. This module reads
//! topologies from TOML files, validates them, builds the weighted graph
//! Laplacian `L = D - A` and its spectrum (`lambda_2`, the algebraic
//! connectivity, and `lambda_N`, the largest eigenvalue), generates standard
//! graphs, and writes topologies back to TOML.
//!
//! # File format
//!
//! ```toml
//! name = "ring6"
//! description = "1-2-3-4-5-6-1, unit weights"   # optional, defaults to ""
//! agents = [1, 2, 3, 4, 5, 6]                   # ids: unique integers in 1..=4294967295
//! edges = [
//!     [1, 2],                                   # unit weight
//!     [2, 3],
//!     { between = [3, 4], weight = 0.5 },       # explicit weight
//!     [4, 5],
//!     { between = [5, 6] },                     # weight defaults to 1
//!     [6, 1],
//! ]
//! ```
//!
//! * `name` (string, required), `description` (string, optional), `agents`
//!   (array of integers, required) and `edges` (array, required) are the only
//!   top-level keys; any other key is rejected.
//! * The order of `agents` fixes the agent indices `0..N-1` used by
//!   [`Topology::laplacian`] and [`Topology::neighbours`].
//! * Every entry of `edges` is either a pair `[a, b]` of agent ids (weight 1)
//!   or a table with the keys `between = [a, b]` (required) and `weight`
//!   (optional, a finite number `> 0`, default 1). Tables may be written
//!   inline, mixed freely with pairs, or, instead of an inline `edges` array,
//!   as `[[edges]]` sections placed after the top-level keys.
//! * Edges are undirected and each is listed once. A link carries a single
//!   weight, so the weight matrix is symmetric by construction; listing the
//!   same pair twice, in either orientation, is rejected as a duplicate, or
//!   as an asymmetric weight when the two entries disagree.
//! * Self-loops, ids that are not in `agents`, agents without any edge,
//!   disconnected graphs and more than [`MAX_AGENTS`] agents are rejected.
//!
//! Errors name the origin (usually the file), the field, with array indices
//! counted from 0 (for example `edges[3]`), and what is wrong.

use std::collections::{HashMap, VecDeque};
use std::fmt::Write as _;
use std::path::Path;

use nalgebra::{DMatrix, SymmetricEigen};
use serde::Deserialize;

/// The largest number of agents a topology may declare.
pub const MAX_AGENTS: usize = 1024;

/// Lower bound of the weights drawn by [`random_connected`] when weighted.
const RANDOM_WEIGHT_MIN: f64 = 0.5;

/// Upper bound of the weights drawn by [`random_connected`] when weighted.
const RANDOM_WEIGHT_MAX: f64 = 2.0;

/// Number of components and ids per component quoted in a disconnection error.
const QUOTED_COMPONENTS: usize = 4;

/// Number of ids per line written by [`Topology::to_toml`] for `agents`.
const AGENTS_PER_LINE: usize = 16;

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
    #[error("{origin}: invalid topology TOML: {details}")]
    Toml {
        /// Where the text came from.
        origin: String,
        /// The TOML parser's message, with line, column and field.
        details: String,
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

/// One undirected edge: agents `a` and `b` (ids) and the link weight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Edge {
    /// One endpoint (agent id).
    pub a: u32,
    /// The other endpoint (agent id).
    pub b: u32,
    /// The link weight, finite and positive.
    pub weight: f64,
}

/// Laplacian eigenvalues of a topology.
#[derive(Debug, Clone, PartialEq)]
pub struct Spectrum {
    /// Second-smallest eigenvalue, the algebraic connectivity (positive for
    /// a connected graph).
    pub lambda_2: f64,
    /// Largest eigenvalue.
    pub lambda_n: f64,
    /// All eigenvalues in ascending order; the first is 0 up to rounding.
    pub eigenvalues: Vec<f64>,
}

/// A validated, connected, undirected, weighted agent graph.
///
/// Agents are identified by their ids in the file and by indices `0..N-1`
/// in file order.
#[derive(Debug, Clone, PartialEq)]
pub struct Topology {
    name: String,
    description: String,
    agents: Vec<u32>,
    index: HashMap<u32, usize>,
    neighbours: Vec<Vec<(usize, f64)>>,
    edges: Vec<Edge>,
}

/// The top-level keys of a topology file; entries are checked one by one
/// so that errors can name them.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTopology {
    name: String,
    #[serde(default)]
    description: String,
    agents: Vec<toml::Value>,
    edges: Vec<toml::Value>,
}

/// An edge whose endpoints have not yet been checked against the agents.
#[derive(Debug, Clone, Copy)]
struct RawEdge {
    a: i64,
    b: i64,
    weight: f64,
}

/// Reads and validates the topology file at `path`.
pub fn load(path: &Path) -> Result<Topology, TopologyError> {
    let origin = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|cause| TopologyError::Io {
        origin: origin.clone(),
        cause,
    })?;
    parse(&text, &origin)
}

/// Parses and validates topology TOML; `origin` names the text in errors.
pub fn parse(text: &str, origin: &str) -> Result<Topology, TopologyError> {
    let raw: RawTopology = toml::from_str(text).map_err(|e| TopologyError::Toml {
        origin: origin.to_owned(),
        details: e.to_string().trim_end().to_owned(),
    })?;
    let agents = raw
        .agents
        .iter()
        .enumerate()
        .map(|(i, value)| agent_from_value(origin, i, value))
        .collect::<Result<Vec<_>, _>>()?;
    let edges = raw
        .edges
        .iter()
        .enumerate()
        .map(|(i, value)| edge_from_value(origin, i, value))
        .collect::<Result<Vec<_>, _>>()?;
    assemble(origin, raw.name, raw.description, &agents, &edges)
}

/// Reads one entry of `agents` as an integer.
fn agent_from_value(origin: &str, i: usize, value: &toml::Value) -> Result<i64, TopologyError> {
    match value {
        toml::Value::Integer(id) => Ok(*id),
        other => Err(TopologyError::MalformedAgent {
            origin: origin.to_owned(),
            field: format!("agents[{i}]"),
            details: format!("expected an integer agent id, found {}", other.type_str()),
        }),
    }
}

/// Reads one entry of `edges`: a pair `[a, b]` or a table
/// `{ between = [a, b], weight = w }`.
fn edge_from_value(origin: &str, i: usize, value: &toml::Value) -> Result<RawEdge, TopologyError> {
    let field = format!("edges[{i}]");
    match value {
        toml::Value::Array(pair) => {
            let (a, b) = endpoints(origin, &field, pair)?;
            Ok(RawEdge { a, b, weight: 1.0 })
        }
        toml::Value::Table(table) => edge_from_table(origin, &field, table),
        other => Err(malformed_edge(
            origin,
            &field,
            format!(
                "expected [a, b] or {{ between = [a, b], weight = w }}, found {}",
                other.type_str()
            ),
        )),
    }
}

/// Reads an edge written as a table with `between` and optional `weight`.
fn edge_from_table(
    origin: &str,
    field: &str,
    table: &toml::Table,
) -> Result<RawEdge, TopologyError> {
    if let Some(key) = table
        .keys()
        .find(|k| !matches!(k.as_str(), "between" | "weight"))
    {
        return Err(TopologyError::UnknownField {
            origin: origin.to_owned(),
            field: format!("{field}.{key}"),
            details: "an edge table has the keys `between` and optional `weight`".to_owned(),
        });
    }
    let between_field = format!("{field}.between");
    let (a, b) = match table.get("between") {
        Some(toml::Value::Array(pair)) => endpoints(origin, &between_field, pair)?,
        Some(other) => {
            return Err(malformed_edge(
                origin,
                &between_field,
                format!(
                    "expected a pair [a, b] of agent ids, found {}",
                    other.type_str()
                ),
            ))
        }
        None => {
            return Err(malformed_edge(
                origin,
                field,
                "missing `between = [a, b]`".to_owned(),
            ))
        }
    };
    let weight = match table.get("weight") {
        None => 1.0,
        Some(toml::Value::Float(w)) => *w,
        Some(toml::Value::Integer(w)) => *w as f64,
        Some(other) => {
            return Err(malformed_edge(
                origin,
                &format!("{field}.weight"),
                format!("expected a number, found {}", other.type_str()),
            ))
        }
    };
    Ok(RawEdge { a, b, weight })
}

/// Reads a pair `[a, b]` of integer ids.
fn endpoints(origin: &str, field: &str, pair: &[toml::Value]) -> Result<(i64, i64), TopologyError> {
    match pair {
        [toml::Value::Integer(a), toml::Value::Integer(b)] => Ok((*a, *b)),
        [_, _] => Err(malformed_edge(
            origin,
            field,
            "both endpoints must be integer agent ids".to_owned(),
        )),
        _ => Err(malformed_edge(
            origin,
            field,
            format!(
                "an edge joins exactly two agents, found {} entries",
                pair.len()
            ),
        )),
    }
}

/// Builds a [`TopologyError::MalformedEdge`].
fn malformed_edge(origin: &str, field: &str, details: String) -> TopologyError {
    TopologyError::MalformedEdge {
        origin: origin.to_owned(),
        field: field.to_owned(),
        details,
    }
}

/// Validates agents and edges and builds the topology.
fn assemble(
    origin: &str,
    name: String,
    description: String,
    agents: &[i64],
    edges: &[RawEdge],
) -> Result<Topology, TopologyError> {
    let agents = check_agents(origin, agents)?;
    let index: HashMap<u32, usize> = agents.iter().enumerate().map(|(i, &id)| (id, i)).collect();
    let edges = check_edges(origin, &index, edges)?;
    let neighbours = adjacency(agents.len(), &index, &edges);
    check_connectivity(origin, &agents, &neighbours)?;
    Ok(Topology {
        name,
        description,
        agents,
        index,
        neighbours,
        edges,
    })
}

/// Checks the agent list: non-empty, not too long, valid and unique ids.
fn check_agents(origin: &str, agents: &[i64]) -> Result<Vec<u32>, TopologyError> {
    if agents.is_empty() {
        return Err(TopologyError::EmptyAgents {
            origin: origin.to_owned(),
            field: "agents".to_owned(),
        });
    }
    if agents.len() > MAX_AGENTS {
        return Err(TopologyError::TooManyAgents {
            origin: origin.to_owned(),
            field: "agents".to_owned(),
            count: agents.len(),
            max: MAX_AGENTS,
        });
    }
    let mut first: HashMap<u32, usize> = HashMap::with_capacity(agents.len());
    let mut ids = Vec::with_capacity(agents.len());
    for (i, &raw) in agents.iter().enumerate() {
        let id = valid_id(raw).ok_or_else(|| TopologyError::InvalidId {
            origin: origin.to_owned(),
            field: format!("agents[{i}]"),
            id: raw,
        })?;
        if let Some(&j) = first.get(&id) {
            return Err(TopologyError::DuplicateAgent {
                origin: origin.to_owned(),
                field: format!("agents[{i}]"),
                id,
                first_field: format!("agents[{j}]"),
            });
        }
        first.insert(id, i);
        ids.push(id);
    }
    Ok(ids)
}

/// Returns `raw` as an agent id if it lies in `1..=u32::MAX`.
fn valid_id(raw: i64) -> Option<u32> {
    u32::try_from(raw).ok().filter(|&id| id >= 1)
}

/// Checks every edge: known endpoints, no self-loop, valid weight, listed once.
fn check_edges(
    origin: &str,
    index: &HashMap<u32, usize>,
    edges: &[RawEdge],
) -> Result<Vec<Edge>, TopologyError> {
    let mut first: HashMap<(u32, u32), (usize, f64)> = HashMap::with_capacity(edges.len());
    let mut checked = Vec::with_capacity(edges.len());
    for (i, raw) in edges.iter().enumerate() {
        let field = format!("edges[{i}]");
        let edge = check_edge(origin, &field, index, raw)?;
        let key = (edge.a.min(edge.b), edge.a.max(edge.b));
        if let Some(&(j, first_weight)) = first.get(&key) {
            return Err(repeated_edge(origin, field, edge, j, first_weight));
        }
        first.insert(key, (i, edge.weight));
        checked.push(edge);
    }
    Ok(checked)
}

/// Checks one edge on its own.
fn check_edge(
    origin: &str,
    field: &str,
    index: &HashMap<u32, usize>,
    raw: &RawEdge,
) -> Result<Edge, TopologyError> {
    let known = |id: i64| {
        valid_id(id)
            .filter(|id| index.contains_key(id))
            .ok_or_else(|| TopologyError::UnknownAgent {
                origin: origin.to_owned(),
                field: field.to_owned(),
                id,
            })
    };
    let (a, b) = (known(raw.a)?, known(raw.b)?);
    if a == b {
        return Err(TopologyError::SelfLoop {
            origin: origin.to_owned(),
            field: field.to_owned(),
            id: a,
        });
    }
    if !(raw.weight.is_finite() && raw.weight > 0.0) {
        return Err(TopologyError::InvalidWeight {
            origin: origin.to_owned(),
            field: format!("{field}.weight"),
            weight: raw.weight,
        });
    }
    Ok(Edge {
        a,
        b,
        weight: raw.weight,
    })
}

/// The error for an edge whose pair was already listed at `edges[j]`.
fn repeated_edge(
    origin: &str,
    field: String,
    edge: Edge,
    j: usize,
    first_weight: f64,
) -> TopologyError {
    let first_field = format!("edges[{j}]");
    if edge.weight == first_weight {
        TopologyError::DuplicateEdge {
            origin: origin.to_owned(),
            field,
            a: edge.a,
            b: edge.b,
            first_field,
        }
    } else {
        TopologyError::AsymmetricWeight {
            origin: origin.to_owned(),
            field,
            a: edge.a,
            b: edge.b,
            weight: edge.weight,
            first_field,
            first_weight,
        }
    }
}

/// Per-agent neighbour lists `(index, weight)`, sorted by neighbour index.
fn adjacency(n: usize, index: &HashMap<u32, usize>, edges: &[Edge]) -> Vec<Vec<(usize, f64)>> {
    let mut neighbours = vec![Vec::new(); n];
    for edge in edges {
        if let (Some(&i), Some(&j)) = (index.get(&edge.a), index.get(&edge.b)) {
            neighbours[i].push((j, edge.weight));
            neighbours[j].push((i, edge.weight));
        }
    }
    for list in &mut neighbours {
        list.sort_by_key(|&(j, _)| j);
    }
    neighbours
}

/// Rejects isolated agents and disconnected graphs.
fn check_connectivity(
    origin: &str,
    agents: &[u32],
    neighbours: &[Vec<(usize, f64)>],
) -> Result<(), TopologyError> {
    if let Some(i) = neighbours.iter().position(Vec::is_empty) {
        return Err(TopologyError::IsolatedAgent {
            origin: origin.to_owned(),
            field: format!("agents[{i}]"),
            id: agents[i],
        });
    }
    let components = components(neighbours);
    if components.len() <= 1 {
        return Ok(());
    }
    let components: Vec<Vec<u32>> = components
        .iter()
        .map(|c| c.iter().map(|&i| agents[i]).collect())
        .collect();
    Err(TopologyError::Disconnected {
        origin: origin.to_owned(),
        field: "edges".to_owned(),
        details: describe_components(&components),
        components,
    })
}

/// Connected components as sorted agent indices, ordered by their smallest index.
fn components(neighbours: &[Vec<(usize, f64)>]) -> Vec<Vec<usize>> {
    let mut seen = vec![false; neighbours.len()];
    let mut result = Vec::new();
    for start in 0..neighbours.len() {
        if seen[start] {
            continue;
        }
        seen[start] = true;
        let mut component = Vec::new();
        let mut queue = VecDeque::from([start]);
        while let Some(i) = queue.pop_front() {
            component.push(i);
            for &(j, _) in &neighbours[i] {
                if !seen[j] {
                    seen[j] = true;
                    queue.push_back(j);
                }
            }
        }
        component.sort_unstable();
        result.push(component);
    }
    result
}

/// Describes components in words, quoting at most a few of each.
fn describe_components(components: &[Vec<u32>]) -> String {
    let mut text = format!("{} components: ", components.len());
    for (k, component) in components.iter().take(QUOTED_COMPONENTS).enumerate() {
        if k > 0 {
            text.push_str(", ");
        }
        text.push_str(&quote_ids(component));
    }
    if components.len() > QUOTED_COMPONENTS {
        text.push_str(", ...");
    }
    if let (Some(first), Some(second)) = (components.first(), components.get(1)) {
        if let (Some(a), Some(b)) = (first.first(), second.first()) {
            let _ = write!(text, "; agent {b} is unreachable from agent {a}");
        }
    }
    text
}

/// Formats ids as `{1, 2, 3}`, abbreviating long lists.
fn quote_ids(ids: &[u32]) -> String {
    let shown: Vec<String> = ids
        .iter()
        .take(QUOTED_COMPONENTS * 2)
        .map(u32::to_string)
        .collect();
    let more = if ids.len() > shown.len() { ", ..." } else { "" };
    format!("{{{}{more}}}", shown.join(", "))
}

impl Topology {
    /// Builds and validates a topology from agent ids (in index order) and
    /// edges; `name` is also used as the origin in errors.
    pub fn new(
        name: impl Into<String>,
        description: impl Into<String>,
        agents: &[u32],
        edges: &[Edge],
    ) -> Result<Self, TopologyError> {
        let name = name.into();
        let agents: Vec<i64> = agents.iter().map(|&id| i64::from(id)).collect();
        let edges: Vec<RawEdge> = edges
            .iter()
            .map(|e| RawEdge {
                a: i64::from(e.a),
                b: i64::from(e.b),
                weight: e.weight,
            })
            .collect();
        let origin = name.clone();
        assemble(&origin, name, description.into(), &agents, &edges)
    }

    /// The topology's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The free-text description (empty if none was given).
    pub fn description(&self) -> &str {
        &self.description
    }

    /// Agent ids in index order (file order).
    pub fn agents(&self) -> &[u32] {
        &self.agents
    }

    /// The edges in file order, each listed once.
    pub fn edges(&self) -> &[Edge] {
        &self.edges
    }

    /// Number of agents `N`.
    pub fn n(&self) -> usize {
        self.agents.len()
    }

    /// Index `0..N-1` of the agent with id `id`, if it exists.
    pub fn index_of(&self, id: u32) -> Option<usize> {
        self.index.get(&id).copied()
    }

    /// Id of the agent at `index`, if `index < N`.
    pub fn id_of(&self, index: usize) -> Option<u32> {
        self.agents.get(index).copied()
    }

    /// Neighbours of the agent at `index` as `(neighbour index, weight)`,
    /// sorted by neighbour index; empty if `index >= N`.
    pub fn neighbours(&self, index: usize) -> &[(usize, f64)] {
        self.neighbours.get(index).map_or(&[], Vec::as_slice)
    }

    /// Number of neighbours of the agent at `index` (0 if `index >= N`).
    pub fn degree(&self, index: usize) -> usize {
        self.neighbours(index).len()
    }

    /// Sum of the weights of the edges at `index` (0 if `index >= N`).
    pub fn weighted_degree(&self, index: usize) -> f64 {
        self.neighbours(index).iter().map(|&(_, w)| w).sum()
    }

    /// The weighted graph Laplacian `L = D - A`, indexed by agent index.
    pub fn laplacian(&self) -> DMatrix<f64> {
        let n = self.n();
        let mut l = DMatrix::zeros(n, n);
        for (i, list) in self.neighbours.iter().enumerate() {
            for &(j, w) in list {
                l[(i, j)] -= w;
                l[(i, i)] += w;
            }
        }
        l
    }

    /// The Laplacian eigenvalues, computed with a symmetric eigensolver.
    pub fn spectrum(&self) -> Spectrum {
        let mut eigenvalues: Vec<f64> = SymmetricEigen::new(self.laplacian())
            .eigenvalues
            .iter()
            .copied()
            .collect();
        eigenvalues.sort_by(f64::total_cmp);
        Spectrum {
            lambda_2: eigenvalues.get(1).copied().unwrap_or(0.0),
            lambda_n: eigenvalues.last().copied().unwrap_or(0.0),
            eigenvalues,
        }
    }

    /// Whether every agent can reach every other one (always true for a
    /// validated topology).
    pub fn is_connected(&self) -> bool {
        components(&self.neighbours).len() == 1
    }

    /// Writes the topology in the file format; [`parse`] reads it back to an
    /// equal topology.
    pub fn to_toml(&self) -> String {
        let mut text = String::new();
        let _ = writeln!(text, "name = {}", toml_string(&self.name));
        let _ = writeln!(text, "description = {}", toml_string(&self.description));
        text.push_str(&agents_toml(&self.agents));
        text.push_str("edges = [\n");
        for edge in &self.edges {
            let _ = writeln!(text, "    {},", edge_toml(edge));
        }
        text.push_str("]\n");
        text
    }
}

/// The `agents = [...]` line, wrapped for long lists.
fn agents_toml(agents: &[u32]) -> String {
    let lines: Vec<String> = agents
        .chunks(AGENTS_PER_LINE)
        .map(|chunk| {
            let ids: Vec<String> = chunk.iter().map(u32::to_string).collect();
            ids.join(", ")
        })
        .collect();
    if lines.len() <= 1 {
        format!("agents = [{}]\n", lines.concat())
    } else {
        format!("agents = [\n    {},\n]\n", lines.join(",\n    "))
    }
}

/// One edge as `[a, b]` (unit weight) or `{ between = [a, b], weight = w }`.
fn edge_toml(edge: &Edge) -> String {
    if edge.weight == 1.0 {
        format!("[{}, {}]", edge.a, edge.b)
    } else {
        format!(
            "{{ between = [{}, {}], weight = {:?} }}",
            edge.a, edge.b, edge.weight
        )
    }
}

/// A TOML basic string with the necessary escapes.
fn toml_string(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\t' => out.push_str("\\t"),
            '\r' => out.push_str("\\r"),
            c if c.is_control() => {
                let _ = write!(out, "\\u{:04X}", u32::from(c));
            }
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// Checks a generator's agent count against `min..=MAX_AGENTS`.
fn check_size(origin: &str, n: usize, min: usize) -> Result<(), TopologyError> {
    if (min..=MAX_AGENTS).contains(&n) {
        Ok(())
    } else {
        Err(TopologyError::InvalidParameter {
            origin: origin.to_owned(),
            field: "n".to_owned(),
            details: format!("{n} agents requested, expected {min} to {MAX_AGENTS}"),
        })
    }
}

/// Agent ids `1..=n`.
fn ids(n: usize) -> Vec<u32> {
    (1..=n).filter_map(|i| u32::try_from(i).ok()).collect()
}

/// A unit-weight edge between agents with ids `a` and `b`.
fn unit(a: usize, b: usize) -> Edge {
    Edge {
        a: u32::try_from(a).unwrap_or(u32::MAX),
        b: u32::try_from(b).unwrap_or(u32::MAX),
        weight: 1.0,
    }
}

/// Builds a generated topology after checking its size.
fn generated(
    origin: &str,
    n: usize,
    min: usize,
    name: String,
    description: String,
    edges: &[Edge],
) -> Result<Topology, TopologyError> {
    check_size(origin, n, min)?;
    Topology::new(name, description, &ids(n), edges)
}

/// The cycle `1-2-...-n-1` with unit weights (`3 <= n <= MAX_AGENTS`).
pub fn ring(n: usize) -> Result<Topology, TopologyError> {
    let edges: Vec<Edge> = (1..=n).map(|i| unit(i, i % n + 1)).collect();
    let description = format!("Ring 1-2-...-{n}-1, unit weights");
    generated(
        &format!("ring({n})"),
        n,
        3,
        format!("ring{n}"),
        description,
        &edges,
    )
}

/// The path `1-2-...-n` with unit weights (`2 <= n <= MAX_AGENTS`).
pub fn path(n: usize) -> Result<Topology, TopologyError> {
    let edges: Vec<Edge> = (1..n).map(|i| unit(i, i + 1)).collect();
    let description = format!("Path 1-2-...-{n}, unit weights");
    generated(
        &format!("path({n})"),
        n,
        2,
        format!("path{n}"),
        description,
        &edges,
    )
}

/// The star with hub 1 and leaves `2..=n`, unit weights (`2 <= n <= MAX_AGENTS`).
pub fn star(n: usize) -> Result<Topology, TopologyError> {
    let edges: Vec<Edge> = (2..=n).map(|i| unit(1, i)).collect();
    let description = format!("Star with hub 1 and leaves 2..{n}, unit weights");
    generated(
        &format!("star({n})"),
        n,
        2,
        format!("star{n}"),
        description,
        &edges,
    )
}

/// The complete graph on agents `1..=n`, unit weights (`2 <= n <= MAX_AGENTS`).
pub fn complete(n: usize) -> Result<Topology, TopologyError> {
    let edges: Vec<Edge> = (1..=n)
        .flat_map(|i| (i + 1..=n).map(move |j| unit(i, j)))
        .collect();
    let description = format!("Complete graph on {n} agents, unit weights");
    generated(
        &format!("complete({n})"),
        n,
        2,
        format!("complete{n}"),
        description,
        &edges,
    )
}

/// A reproducible random connected graph on agents `1..=n`
/// (`2 <= n <= MAX_AGENTS`).
///
/// A random spanning tree guarantees connectivity; every other pair is then
/// joined with probability `extra_edge_probability` (in `0..=1`). Weights are
/// 1, or, if `weighted`, multiples of 0.001 drawn uniformly from
/// `[0.5, 2.0]`. The same arguments always give the same graph.
pub fn random_connected(
    n: usize,
    extra_edge_probability: f64,
    seed: u64,
    weighted: bool,
) -> Result<Topology, TopologyError> {
    let p = extra_edge_probability;
    let origin = format!("random_connected({n}, {p}, {seed}, {weighted})");
    check_size(&origin, n, 2)?;
    if !(0.0..=1.0).contains(&p) {
        return Err(TopologyError::InvalidParameter {
            origin,
            field: "extra_edge_probability".to_owned(),
            details: format!("{p} is not a probability in [0, 1]"),
        });
    }
    let mut rng = SplitMix64::new(seed);
    let mut pairs = random_pairs(n, p, &mut rng);
    pairs.sort_unstable();
    let edges: Vec<Edge> = pairs
        .into_iter()
        .map(|(a, b)| Edge {
            weight: if weighted {
                random_weight(&mut rng)
            } else {
                1.0
            },
            ..unit(a, b)
        })
        .collect();
    let weights = if weighted {
        format!("weights in [{RANDOM_WEIGHT_MIN:?}, {RANDOM_WEIGHT_MAX:?}]")
    } else {
        "unit weights".to_owned()
    };
    let description = format!(
        "Random connected graph on {n} agents: random spanning tree plus extra edges \
         with probability {p}, {weights}; generated with seed {seed}"
    );
    Topology::new(format!("random{n}"), description, &ids(n), &edges)
}

/// Random spanning tree plus extra pairs, as `(smaller id, larger id)`.
fn random_pairs(n: usize, p: f64, rng: &mut SplitMix64) -> Vec<(usize, usize)> {
    let mut order: Vec<usize> = (1..=n).collect();
    for i in (1..n).rev() {
        order.swap(i, rng.below(i + 1));
    }
    let mut pairs: Vec<(usize, usize)> = (1..n)
        .map(|k| {
            let (child, parent) = (order[k], order[rng.below(k)]);
            (child.min(parent), child.max(parent))
        })
        .collect();
    let tree = pair_table(&pairs, n);
    for a in 1..=n {
        for b in a + 1..=n {
            if !tree[(a - 1) * n + (b - 1)] && rng.unit() < p {
                pairs.push((a, b));
            }
        }
    }
    pairs
}

/// Marks the pairs already present, as a flat `n x n` table.
fn pair_table(pairs: &[(usize, usize)], n: usize) -> Vec<bool> {
    let mut table = vec![false; n * n];
    for &(a, b) in pairs {
        table[(a - 1) * n + (b - 1)] = true;
    }
    table
}

/// A weight drawn uniformly from the multiples of 0.001 in `[0.5, 2.0]`.
fn random_weight(rng: &mut SplitMix64) -> f64 {
    let steps = ((RANDOM_WEIGHT_MAX - RANDOM_WEIGHT_MIN) * 1000.0).round() as usize;
    let k = rng.below(steps + 1) as f64;
    (RANDOM_WEIGHT_MIN * 1000.0 + k) / 1000.0
}

/// The splitmix64 generator: tiny, fast and fully reproducible.
pub(crate) struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A generator started from `seed`.
    pub(crate) fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// The next 64 random bits.
    pub(crate) fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// A uniform number in `[0, 1)`.
    pub(crate) fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// A uniform integer in `0..bound` (`bound >= 1`).
    fn below(&mut self, bound: usize) -> usize {
        let product = u128::from(self.next_u64()) * bound as u128;
        usize::try_from(product >> 64).unwrap_or(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    const TOL: f64 = 1e-12;

    fn shipped_dir() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../topologies")
    }

    fn assert_spectrum(topology: &Topology, mut expected: Vec<f64>) {
        expected.sort_by(f64::total_cmp);
        let spectrum = topology.spectrum();
        assert_eq!(spectrum.eigenvalues.len(), expected.len());
        for (got, want) in spectrum.eigenvalues.iter().zip(&expected) {
            assert!(
                (got - want).abs() < TOL,
                "{}: {got} vs {want}",
                topology.name()
            );
        }
        assert!((spectrum.lambda_2 - expected[1]).abs() < TOL);
        assert!((spectrum.lambda_n - expected[expected.len() - 1]).abs() < TOL);
    }

    /// Parses `text`, expects an error, and checks that its message names
    /// the origin and `field`.
    fn parse_err(text: &str, field: &str) -> TopologyError {
        let err = parse(text, "tiny.toml").expect_err("input must be rejected");
        let message = err.to_string();
        assert!(message.contains("tiny.toml"), "no origin in: {message}");
        assert!(message.contains(field), "no `{field}` in: {message}");
        err
    }

    fn file(agents: &str, edges: &str) -> String {
        format!("name = \"t\"\nagents = {agents}\nedges = {edges}\n")
    }

    #[test]
    fn ring_spectrum_matches_closed_form() {
        for n in [3, 4, 5, 6, 7, 10, 13, 24, 50] {
            let expected = (0..n)
                .map(|k| 2.0 - 2.0 * (2.0 * PI * k as f64 / n as f64).cos())
                .collect();
            assert_spectrum(&ring(n).unwrap(), expected);
        }
    }

    #[test]
    fn path_spectrum_matches_closed_form() {
        for n in [2, 3, 6, 11, 30] {
            let expected = (0..n)
                .map(|k| 2.0 - 2.0 * (PI * k as f64 / n as f64).cos())
                .collect();
            assert_spectrum(&path(n).unwrap(), expected);
        }
    }

    #[test]
    fn star_spectrum_is_zero_ones_and_n() {
        for n in [2, 3, 6, 17] {
            let mut expected = vec![0.0, n as f64];
            expected.extend(std::iter::repeat_n(1.0, n - 2));
            assert_spectrum(&star(n).unwrap(), expected);
        }
    }

    #[test]
    fn complete_spectrum_is_zero_and_n() {
        for n in [2, 3, 6, 20] {
            let mut expected = vec![0.0];
            expected.extend(std::iter::repeat_n(n as f64, n - 1));
            assert_spectrum(&complete(n).unwrap(), expected);
        }
    }

    #[test]
    fn weighted_laplacian_is_degree_minus_adjacency() {
        let t = parse(
            &file(
                "[7, 3, 5]",
                "[[7, 3], { between = [5, 3], weight = 0.25 }, { between = [5, 7], weight = 2 }]",
            ),
            "w.toml",
        )
        .unwrap();
        let l = t.laplacian();
        let expected = DMatrix::from_row_slice(
            3,
            3,
            &[3.0, -1.0, -2.0, -1.0, 1.25, -0.25, -2.0, -0.25, 2.25],
        );
        assert_eq!(l, expected);
        assert!((t.weighted_degree(2) - 2.25).abs() < TOL);
        // Two-agent weighted graph: eigenvalues 0 and 2w.
        let two = parse(
            &file("[1, 2]", "[{ between = [1, 2], weight = 0.75 }]"),
            "x",
        )
        .unwrap();
        assert_spectrum(&two, vec![0.0, 1.5]);
    }

    #[test]
    fn accessors_use_file_order() {
        let t = parse(
            &file(
                "[10, 20, 30, 40]",
                "[[40, 10], [10, 20], [30, 20], [30, 10]]",
            ),
            "a",
        )
        .unwrap();
        assert_eq!(t.n(), 4);
        assert_eq!(t.agents(), &[10, 20, 30, 40]);
        assert_eq!(t.index_of(30), Some(2));
        assert_eq!(t.index_of(99), None);
        assert_eq!(t.id_of(3), Some(40));
        assert_eq!(t.id_of(4), None);
        assert_eq!(t.neighbours(0), &[(1, 1.0), (2, 1.0), (3, 1.0)]);
        assert_eq!(t.neighbours(2), &[(0, 1.0), (1, 1.0)]);
        assert!(t.neighbours(9).is_empty());
        assert_eq!(t.degree(0), 3);
        assert_eq!(t.degree(3), 1);
        assert_eq!(t.degree(9), 0);
        assert_eq!(t.edges().len(), 4);
        assert_eq!(
            t.edges()[0],
            Edge {
                a: 40,
                b: 10,
                weight: 1.0
            }
        );
        assert!(t.is_connected());
        assert_eq!(t.name(), "t");
        assert_eq!(t.description(), "");
    }

    #[test]
    fn edge_sections_and_mixed_forms_parse() {
        let sections = "name = \"s\"\nagents = [1, 2, 3]\n\n[[edges]]\nbetween = [1, 2]\n\
                        weight = 0.5\n\n[[edges]]\nbetween = [2, 3]\n";
        let t = parse(sections, "s.toml").unwrap();
        assert_eq!(t.neighbours(1), &[(0, 0.5), (2, 1.0)]);
        let mixed = file("[1, 2, 3]", "[[1, 2], { between = [2, 3], weight = 3.5 }]");
        assert_eq!(parse(&mixed, "m").unwrap().neighbours(2), &[(1, 3.5)]);
    }

    #[test]
    fn malformed_toml_is_rejected_with_file_name() {
        let err = parse_err("name = \"t\"\nagents = [1, 2\n", "line 2");
        assert!(matches!(err, TopologyError::Toml { .. }));
        let err = parse_err("name = \"t\"\nedges = [[1, 2]]\n", "agents");
        assert!(matches!(err, TopologyError::Toml { .. }), "missing field");
        let err = parse_err("name = 5\nagents = [1, 2]\nedges = [[1, 2]]\n", "name");
        assert!(matches!(err, TopologyError::Toml { .. }), "mistyped field");
        let err = parse_err("name = \"t\"\nagents = 3\nedges = [[1, 2]]\n", "agents");
        assert!(matches!(err, TopologyError::Toml { .. }), "mistyped list");
        let text = "name = \"t\"\ncolour = \"red\"\nagents = [1, 2]\nedges = [[1, 2]]\n";
        let err = parse_err(text, "colour");
        assert!(matches!(err, TopologyError::Toml { .. }), "unknown field");
    }

    #[test]
    fn unknown_edge_key_is_rejected() {
        let text = file("[1, 2]", "[{ between = [1, 2], colour = 1 }]");
        let err = parse_err(&text, "edges[0].colour");
        assert!(matches!(err, TopologyError::UnknownField { .. }));
    }

    #[test]
    fn agent_list_errors() {
        let err = parse_err(&file("[]", "[]"), "agents");
        assert!(matches!(err, TopologyError::EmptyAgents { .. }));
        let err = parse_err(&file("[1, \"two\"]", "[[1, 2]]"), "agents[1]");
        assert!(matches!(err, TopologyError::MalformedAgent { .. }));
        let err = parse_err(&file("[1, 0]", "[[1, 0]]"), "agents[1]");
        assert!(matches!(err, TopologyError::InvalidId { id: 0, .. }));
        let err = parse_err(&file("[-3, 1]", "[[1, -3]]"), "agents[0]");
        assert!(matches!(err, TopologyError::InvalidId { id: -3, .. }));
        let err = parse_err(&file("[1, 4294967296]", "[]"), "agents[1]");
        assert!(matches!(err, TopologyError::InvalidId { .. }));
        let err = parse_err(&file("[1, 2, 1]", "[[1, 2]]"), "agents[2]");
        match err {
            TopologyError::DuplicateAgent {
                id, first_field, ..
            } => {
                assert_eq!((id, first_field.as_str()), (1, "agents[0]"));
            }
            other => panic!("unexpected {other:?}"),
        }
    }

    #[test]
    fn too_many_agents_is_rejected() {
        let ids: Vec<String> = (1..=MAX_AGENTS + 1).map(|i| i.to_string()).collect();
        let text = file(&format!("[{}]", ids.join(", ")), "[[1, 2]]");
        let err = parse_err(&text, "agents");
        assert!(
            matches!(err, TopologyError::TooManyAgents { count, max, .. }
            if count == MAX_AGENTS + 1 && max == MAX_AGENTS)
        );
        assert!(ring(MAX_AGENTS + 1).is_err());
    }

    #[test]
    fn malformed_edges_are_rejected() {
        let cases = [
            ("[[1, 2], [1, 2, 3]]", "edges[1]"),
            ("[[1, 2], [1]]", "edges[1]"),
            ("[[1, 2.0]]", "edges[0]"),
            ("[\"1-2\"]", "edges[0]"),
            ("[{ weight = 2.0 }]", "edges[0]"),
            ("[{ between = 1 }]", "edges[0].between"),
            ("[{ between = [1, \"2\"] }]", "edges[0].between"),
            (
                "[{ between = [1, 2], weight = \"heavy\" }]",
                "edges[0].weight",
            ),
        ];
        for (edges, field) in cases {
            let err = parse_err(&file("[1, 2]", edges), field);
            assert!(
                matches!(err, TopologyError::MalformedEdge { .. }),
                "{edges}: {err:?}"
            );
        }
    }

    #[test]
    fn unknown_endpoint_is_rejected() {
        let err = parse_err(&file("[1, 2]", "[[1, 2], [2, 3]]"), "edges[1]");
        assert!(matches!(err, TopologyError::UnknownAgent { id: 3, .. }));
        let err = parse_err(&file("[1, 2]", "[[0, 1]]"), "edges[0]");
        assert!(matches!(err, TopologyError::UnknownAgent { id: 0, .. }));
    }

    #[test]
    fn self_loop_is_rejected() {
        let err = parse_err(&file("[1, 2]", "[[1, 2], [2, 2]]"), "edges[1]");
        assert!(matches!(err, TopologyError::SelfLoop { id: 2, .. }));
    }

    #[test]
    fn invalid_weights_are_rejected() {
        for weight in ["0.0", "-1.5", "0", "inf", "-inf", "nan"] {
            let edges = format!("[{{ between = [1, 2], weight = {weight} }}]");
            let err = parse_err(&file("[1, 2]", &edges), "edges[0].weight");
            assert!(
                matches!(err, TopologyError::InvalidWeight { .. }),
                "{weight}"
            );
        }
    }

    #[test]
    fn duplicate_edges_are_rejected_in_either_orientation() {
        for edges in ["[[1, 2], [2, 3], [1, 2]]", "[[1, 2], [2, 3], [2, 1]]"] {
            let err = parse_err(&file("[1, 2, 3]", edges), "edges[2]");
            match err {
                TopologyError::DuplicateEdge { first_field, .. } => {
                    assert_eq!(first_field, "edges[0]");
                }
                other => panic!("unexpected {other:?}"),
            }
        }
    }

    #[test]
    fn asymmetric_weights_are_rejected() {
        let edges =
            "[{ between = [1, 2], weight = 0.5 }, [2, 3], { between = [2, 1], weight = 2.0 }]";
        let err = parse_err(&file("[1, 2, 3]", edges), "edges[2]");
        assert!(err.to_string().contains("asymmetric"));
        assert!(
            matches!(err, TopologyError::AsymmetricWeight { first_weight, weight, .. }
            if first_weight == 0.5 && weight == 2.0)
        );
    }

    #[test]
    fn isolated_agent_is_rejected() {
        let err = parse_err(&file("[1, 2, 3]", "[[1, 2]]"), "agents[2]");
        assert!(matches!(err, TopologyError::IsolatedAgent { id: 3, .. }));
        let err = parse_err(&file("[1]", "[]"), "agents[0]");
        assert!(matches!(err, TopologyError::IsolatedAgent { id: 1, .. }));
    }

    #[test]
    fn disconnected_graph_names_components() {
        let text = file("[1, 2, 3, 4, 5]", "[[1, 2], [4, 5], [2, 3]]");
        let err = parse_err(&text, "edges");
        let message = err.to_string();
        assert!(message.contains("{1, 2, 3}"), "{message}");
        assert!(message.contains("{4, 5}"), "{message}");
        assert!(
            message.contains("agent 4 is unreachable from agent 1"),
            "{message}"
        );
        match err {
            TopologyError::Disconnected { components, .. } => {
                assert_eq!(components, vec![vec![1, 2, 3], vec![4, 5]]);
            }
            other => panic!("unexpected {other:?}"),
        }
    }

    #[test]
    fn unreadable_file_is_an_io_error() {
        let missing = shipped_dir().join("no-such-topology.toml");
        let err = load(&missing).unwrap_err();
        assert!(matches!(err, TopologyError::Io { .. }));
        assert!(err.to_string().contains("no-such-topology.toml"));
    }

    #[test]
    fn generator_arguments_are_checked() {
        for err in [
            ring(2).unwrap_err(),
            path(1).unwrap_err(),
            star(0).unwrap_err(),
            complete(MAX_AGENTS + 1).unwrap_err(),
            random_connected(1, 0.5, 1, true).unwrap_err(),
        ] {
            assert!(
                matches!(err, TopologyError::InvalidParameter { ref field, .. } if field == "n")
            );
        }
        for p in [-0.1, 1.5, f64::NAN] {
            let err = random_connected(5, p, 1, false).unwrap_err();
            assert!(err.to_string().contains("extra_edge_probability"));
        }
    }

    #[test]
    fn constructor_validates_like_the_parser() {
        let edge = |a, b| Edge { a, b, weight: 1.0 };
        assert!(Topology::new("ok", "", &[1, 2], &[edge(1, 2)]).is_ok());
        let err = Topology::new("bad", "", &[1, 2], &[edge(1, 2), edge(2, 1)]).unwrap_err();
        assert!(matches!(err, TopologyError::DuplicateEdge { .. }));
        assert!(err.to_string().starts_with("bad: edges[1]"));
        let err = Topology::new("zero", "", &[0, 1], &[edge(0, 1)]).unwrap_err();
        assert!(matches!(err, TopologyError::InvalidId { .. }));
    }

    #[test]
    fn to_toml_round_trips() {
        let mut topologies = vec![
            ring(6).unwrap(),
            path(5).unwrap(),
            star(4).unwrap(),
            complete(5).unwrap(),
            ring(40).unwrap(),
            random_connected(12, 0.3, 7, true).unwrap(),
            random_connected(30, 0.1, 8, false).unwrap(),
        ];
        let odd = Edge {
            a: 9,
            b: 4,
            weight: 1e-7,
        };
        let big = Edge {
            a: 4,
            b: 2,
            weight: 1.0 / 3.0,
        };
        let description = "quote \" backslash \\ tab \t newline \n bell \u{7} é";
        topologies
            .push(Topology::new("odd \"name\"", description, &[9, 4, 2], &[odd, big]).unwrap());
        for t in topologies {
            let text = t.to_toml();
            let back = parse(&text, "round-trip").unwrap_or_else(|e| panic!("{e}\n{text}"));
            assert_eq!(back, t, "{text}");
        }
    }

    #[test]
    fn random_connected_is_connected_and_reproducible() {
        for seed in 0..300u64 {
            let n = 2 + (seed as usize * 7) % 40;
            let p = (seed % 5) as f64 * 0.1;
            let weighted = seed % 2 == 0;
            let t = random_connected(n, p, seed, weighted).unwrap();
            assert_eq!(t.n(), n);
            assert!(t.is_connected());
            assert!(t.edges().len() >= n - 1);
            assert!(t.spectrum().lambda_2 > 1e-9);
            for e in t.edges() {
                assert!(e.a < e.b);
                let range = RANDOM_WEIGHT_MIN..=RANDOM_WEIGHT_MAX;
                assert!(if weighted {
                    range.contains(&e.weight)
                } else {
                    e.weight == 1.0
                });
            }
            assert_eq!(random_connected(n, p, seed, weighted).unwrap(), t);
        }
        let tree = random_connected(20, 0.0, 3, false).unwrap();
        assert_eq!(tree.edges().len(), 19);
        assert_eq!(
            random_connected(9, 1.0, 3, false).unwrap().edges().len(),
            36
        );
        let a = random_connected(20, 0.2, 1, true).unwrap();
        let b = random_connected(20, 0.2, 2, true).unwrap();
        assert_ne!(a, b);
    }

    #[test]
    fn shipped_topologies_load_and_are_connected() {
        let dir = shipped_dir();
        let readme = std::fs::read_to_string(dir.join("README.md")).unwrap();
        let mut names = Vec::new();
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                let t = load(&path).unwrap_or_else(|e| panic!("{e}"));
                assert!(t.is_connected());
                assert!(t.spectrum().lambda_2 > 1e-9);
                let stem = path.file_stem().unwrap().to_string_lossy().into_owned();
                assert_eq!(t.name(), stem);
                assert!(
                    readme.contains(&format!("{stem}.toml")),
                    "{stem} not in README"
                );
                names.push(stem);
            }
        }
        names.sort();
        let expected = ["complete6", "path6", "random10", "ring24", "ring6", "star6"];
        for name in expected {
            assert!(names.iter().any(|n| n == name), "{name}.toml missing");
        }
    }

    #[test]
    fn shipped_topologies_match_their_generators() {
        let dir = shipped_dir();
        let ring6 = load(&dir.join("ring6.toml")).unwrap();
        assert_eq!(ring6.agents(), &[1, 2, 3, 4, 5, 6]);
        assert_eq!(ring6.laplacian(), ring(6).unwrap().laplacian());
        assert!((ring6.spectrum().lambda_2 - 1.0).abs() < TOL);
        assert!((ring6.spectrum().lambda_n - 4.0).abs() < TOL);
        let same = |file: &str, generated: Topology| {
            let shipped = load(&dir.join(file)).unwrap();
            assert_eq!(shipped.agents(), generated.agents(), "{file}");
            assert_eq!(shipped.laplacian(), generated.laplacian(), "{file}");
        };
        same("path6.toml", path(6).unwrap());
        same("star6.toml", star(6).unwrap());
        same("complete6.toml", complete(6).unwrap());
        same("ring24.toml", ring(24).unwrap());
        let random10 = load(&dir.join("random10.toml")).unwrap();
        assert!(random10.description().contains("seed 2024"));
        same(
            "random10.toml",
            random_connected(10, 0.25, 2024, true).unwrap(),
        );
    }
}
