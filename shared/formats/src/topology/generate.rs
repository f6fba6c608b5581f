//! Standard graphs: ring, path, star, complete and random connected topologies.

use super::{Edge, Topology, TopologyError, MAX_AGENTS};

/// Lower bound of the weights drawn by [`random_connected`] when weighted.
pub(super) const RANDOM_WEIGHT_MIN: f64 = 0.5;

/// Upper bound of the weights drawn by [`random_connected`] when weighted.
pub(super) const RANDOM_WEIGHT_MAX: f64 = 2.0;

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
