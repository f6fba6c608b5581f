//! Reading a topology: TOML to checked agents and edges, then the validation shared with
//! [`Topology::new`] (ids, edges, duplicates, connectivity). Errors name the origin, the field
//! (with array indices from 0) and what is wrong.

use std::collections::{HashMap, VecDeque};
use std::fmt::Write as _;
use std::path::Path;

use serde::Deserialize;

use super::{Edge, Topology, TopologyError, MAX_AGENTS};

/// Number of components and ids per component quoted in a disconnection error.
const QUOTED_COMPONENTS: usize = 4;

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
pub(super) struct RawEdge {
    pub(super) a: i64,
    pub(super) b: i64,
    pub(super) weight: f64,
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
    let raw: RawTopology = toml::from_str(text).map_err(|cause| TopologyError::Toml {
        origin: origin.to_owned(),
        cause: Box::new(cause),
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
pub(super) fn assemble(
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
pub(super) fn components(neighbours: &[Vec<(usize, f64)>]) -> Vec<Vec<usize>> {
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
