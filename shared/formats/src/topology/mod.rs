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

mod error;
mod generate;
mod parse;
mod write;

pub use error::TopologyError;
pub(crate) use generate::SplitMix64;
pub use generate::{complete, path, random_connected, ring, star};
pub use parse::{load, parse};

use std::collections::HashMap;

use nalgebra::{DMatrix, SymmetricEigen};

use parse::{assemble, components, RawEdge};

/// The largest number of agents a topology may declare.
pub const MAX_AGENTS: usize = 1024;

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
}

#[cfg(test)]
mod tests;
