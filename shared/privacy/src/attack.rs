//! What an observer of a run's traffic can reconstruct of one agent's private objective.
//!
//! An observer gets a [`Recording`] restricted to the services it sees ([`restrict`], one
//! [`View`] per threat model) and the public scenario (topology, weights, scheme); never a
//! private file. It tries to reconstruct agent `i`'s gradient `grad f_i(varpi_i)` at every stage
//! point of the run ([`reconstruct`]), then fits a quadratic model to the pairs
//! `(varpi_i, grad)` ([`fit_scalar_quadratic`], [`fit_quadratic`]).
//!
//! The reconstruction is exact algebra on the Runge-Kutta stages. The generator of agent `i`
//! is `d varpi/ds = -(lap + grad f_i + p)`, `d p/ds = lap`, with
//! `lap = sum_j a_ij (varpi_i - varpi_j)`. Every stage value of `varpi_i` travels on the wire:
//! `varpi^(0) = varpi_k`, `varpi^(j+1) = varpi_k + h sum_l a_(j+1,l) k_l` and
//! `varpi_(k+1) = varpi_k + h sum_l b_l k_l`. From consecutive stage values the observer gets
//! every slope `k_j`; from the neighbours' stage values it gets `lap^(j)`; it integrates `p_i`
//! from `p_i(t0) = 0` with the same weights; then `grad f_i(varpi^(j)) = -k_j - lap^(j) - p^(j)`.
//! If `p_i(t0)` is not zero (the masked mode, [`crate::masks`]) the estimate is off by the
//! constant `p_i(t0)`. A missing neighbour is replaced by a stand-in ([`StandIn`]); without
//! `varpi_i` the observer has no data and guesses a zero gradient.
//!
//! [`score`] compares a reconstruction with the truth (agent `i`'s objective, evaluated at the
//! stage values of the complete recording): this is how the tests and `coordinator observe
//! --truth` measure an attack, not part of it. For the data objectives (least squares,
//! logistic regression) the truth it compares the fitted minimiser with is `argmin f_i`, a
//! property of the agent's private samples.

use dptco_engine::generator::Scheme;
use dptco_engine::objective::Objective;
use dptco_engine::solver;
use dptco_formats::recording::Recording;
use dptco_formats::topology::Topology;
use dptco_wire::message::{TickKind, WireMessage};
use nalgebra::{DMatrix, DVector};
use serde::Serialize;
use std::collections::BTreeMap;
use thiserror::Error;

/// Who observes: what part of the wire it sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum View {
    /// Threat model (a): the coordinator. It publishes the clock and reads the done reports;
    /// it sees no `varpi` and no key.
    Coordinator,
    /// Threat model (b): agent `J` (an id). It sees the clock, its own done reports, its own
    /// `varpi` and keys and those of its neighbours.
    Neighbour(u32),
    /// Threat model (c): an observer that records every service of the run.
    All,
}

impl std::fmt::Display for View {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            View::Coordinator => f.write_str("coordinator"),
            View::Neighbour(j) => write!(f, "neighbour:{j}"),
            View::All => f.write_str("all"),
        }
    }
}

impl std::str::FromStr for View {
    type Err = ParseError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "coordinator" => Ok(View::Coordinator),
            "all" => Ok(View::All),
            _ => match s.strip_prefix("neighbour:") {
                Some(id) => {
                    id.parse()
                        .map(View::Neighbour)
                        .map_err(|cause| ParseError::NeighbourId {
                            text: id.to_string(),
                            cause,
                        })
                }
                None => Err(ParseError::UnknownView(s.to_string())),
            },
        }
    }
}

/// A [`View`] or a [`StandIn`] that does not parse (command-line values).
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ParseError {
    /// Not one of the views.
    #[error("unknown view {0:?}: expected coordinator, neighbour:J or all")]
    UnknownView(String),
    /// `neighbour:J` with a `J` that is not an agent id.
    #[error("neighbour:J needs an agent id J, not {text:?}: {cause}")]
    NeighbourId {
        /// What followed `neighbour:`.
        text: String,
        /// The integer parser's message.
        cause: std::num::ParseIntError,
    },
    /// Not one of the stand-ins.
    #[error("unknown stand-in {0:?}: expected seen-mean or target")]
    UnknownStandIn(String),
}

/// Why an attack could not run.
#[derive(Debug, Error)]
pub enum AttackError {
    /// An agent id is not in the topology.
    #[error("agent {0} is not in the topology")]
    UnknownAgent(u32),
    /// The recording does not fit the public scenario.
    #[error("the recording does not fit the scenario: {0}")]
    Mismatch(String),
}

/// The records of `rec` that an observer with `view` sees (the header is kept: it holds only
/// public data).
pub fn restrict(
    rec: &Recording,
    view: View,
    topology: &Topology,
) -> Result<Recording, AttackError> {
    let visible: Option<Vec<usize>> = match view {
        View::All => None,
        View::Coordinator => Some(Vec::new()),
        View::Neighbour(id) => {
            let j = topology.index_of(id).ok_or(AttackError::UnknownAgent(id))?;
            let mut v: Vec<usize> = topology.neighbours(j).iter().map(|(n, _)| *n).collect();
            v.push(j);
            Some(v)
        }
    };
    let Some(visible) = visible else {
        return Ok(rec.clone());
    };
    let own = match view {
        View::Neighbour(id) => topology.index_of(id),
        _ => None,
    };
    let sees = |agent: u32| visible.contains(&(agent as usize));
    let records = rec
        .records
        .iter()
        .filter(|r| match r {
            WireMessage::Tick(_) => true,
            WireMessage::Done(d) => match view {
                View::Coordinator => true,
                _ => own == Some(d.agent as usize),
            },
            WireMessage::Estimate { header, .. } => sees(header.agent),
            WireMessage::PublicKey(key) => sees(key.agent),
        })
        .cloned()
        .collect();
    Ok(Recording {
        header: rec.header.clone(),
        records,
    })
}

/// What replaces the `varpi` of a neighbour of the target that the observer does not see.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum StandIn {
    /// The mean of the target's neighbours that the observer sees (on a ring: the observer's
    /// own value), or the target's own value if it sees none.
    #[default]
    SeenMean,
    /// The target's own value: the missing edge is assumed to be in agreement.
    Target,
}

impl std::str::FromStr for StandIn {
    type Err = ParseError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "seen-mean" => Ok(StandIn::SeenMean),
            "target" => Ok(StandIn::Target),
            _ => Err(ParseError::UnknownStandIn(s.to_string())),
        }
    }
}

/// How the gradient was reconstructed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Strategy {
    /// The target and every neighbour are visible: exact algebra on the stages.
    Exact,
    /// The target is visible but some neighbours are not: they are replaced by a stand-in.
    StandIn(StandIn),
    /// The target's `varpi` is not visible: no data, the guess is a zero gradient.
    Blind,
}

/// One reconstructed stage point.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GradientPoint {
    /// Tick.
    pub k: u64,
    /// Stage.
    pub stage: u32,
    /// The target's `varpi` at the stage point (from the wire).
    pub varpi: Vec<f64>,
    /// The estimate of `grad f_i(varpi)`.
    pub grad: Vec<f64>,
}

/// An observer's reconstruction of one agent's gradient along the run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Reconstruction {
    /// The target's id.
    pub target: u32,
    /// How it was done.
    pub strategy: Strategy,
    /// Ids of the target's neighbours that the observer does not see.
    pub missing: Vec<u32>,
    /// One point per stage of every complete tick (empty for [`Strategy::Blind`]).
    pub points: Vec<GradientPoint>,
}

type Table = BTreeMap<(u64, u32), Vec<f64>>;

fn tables(rec: &Recording) -> BTreeMap<u32, Table> {
    rec.varpi_tables()
        .into_iter()
        .map(|(id, rows)| {
            let table = rows.into_iter().map(|(k, st, v)| ((k, st), v)).collect();
            (id, table)
        })
        .collect()
}

/// Step `h` of every tick, from the clock records.
fn steps(rec: &Recording) -> BTreeMap<u64, f64> {
    rec.records
        .iter()
        .filter_map(|r| match r {
            // A round of the per-stage protocol or a whole tick (per-tick).
            WireMessage::Tick(t) if matches!(t.kind(), Some(TickKind::Run | TickKind::RunTick)) => {
                Some((t.k, t.h))
            }
            _ => None,
        })
        .collect()
}

/// Reconstruct the target's gradient at every stage point the observer's recording allows.
pub fn reconstruct(
    rec: &Recording,
    topology: &Topology,
    scheme: Scheme,
    target: u32,
    stand_in: StandIn,
) -> Result<Reconstruction, AttackError> {
    let i = topology
        .index_of(target)
        .ok_or(AttackError::UnknownAgent(target))?;
    let id_of = |n: usize| topology.agents()[n];
    let tables = tables(rec);
    let neighbours: Vec<(u32, f64)> = topology
        .neighbours(i)
        .iter()
        .map(|(n, w)| (id_of(*n), *w))
        .collect();
    let missing: Vec<u32> = neighbours
        .iter()
        .map(|(id, _)| *id)
        .filter(|id| !tables.contains_key(id))
        .collect();
    let Some(own) = tables.get(&target) else {
        return Ok(Reconstruction {
            target,
            strategy: Strategy::Blind,
            missing,
            points: Vec::new(),
        });
    };
    let strategy = if missing.is_empty() {
        Strategy::Exact
    } else {
        Strategy::StandIn(stand_in)
    };
    let m = rec.header.dimension as usize;
    if own.values().any(|v| v.len() != m) {
        return Err(AttackError::Mismatch(format!(
            "agent {target}'s estimates do not have the dimension {m}"
        )));
    }
    let stages = scheme.stages();
    let steps = steps(rec);
    let mut unroll = Unroll::new(scheme, m, &neighbours, &tables, stand_in);
    let mut points = Vec::new();
    let ticks = own.keys().map(|(k, _)| *k).max().unwrap_or(0);
    for k in 0..ticks {
        let Some(&h) = steps.get(&k) else { break };
        let values: Option<Vec<&Vec<f64>>> = (0..stages as u32)
            .map(|st| own.get(&(k, st)))
            .chain(std::iter::once(own.get(&(k + 1, 0))))
            .collect();
        let Some(values) = values else { break };
        unroll.tick(k, h, &values, &mut points);
    }
    Ok(Reconstruction {
        target,
        strategy,
        missing,
        points,
    })
}

/// The algebra of [`reconstruct`], tick by tick: the target's neighbours as the observer sees
/// them (with the stand-in for the unseen ones), the scheme, the multiplier `p` carried from
/// tick to tick, and the stage quantities of the tick at hand.
struct Unroll<'a> {
    scheme: Scheme,
    m: usize,
    neighbours: &'a [(u32, f64)],
    tables: &'a BTreeMap<u32, Table>,
    stand_in: StandIn,
    /// The target's multiplier `p` at the start of the tick.
    p: Vec<f64>,
    /// The Laplacian term at every stage point.
    lap: Vec<Vec<f64>>,
    /// The slope `d varpi / ds` at every stage point.
    slope: Vec<Vec<f64>>,
    /// `p` at every stage point.
    stage_p: Vec<Vec<f64>>,
}

impl<'a> Unroll<'a> {
    fn new(
        scheme: Scheme,
        m: usize,
        neighbours: &'a [(u32, f64)],
        tables: &'a BTreeMap<u32, Table>,
        stand_in: StandIn,
    ) -> Self {
        let stages = scheme.stages();
        Unroll {
            scheme,
            m,
            neighbours,
            tables,
            stand_in,
            p: vec![0.0; m],
            lap: vec![vec![0.0; m]; stages],
            slope: vec![vec![0.0; m]; stages],
            stage_p: vec![vec![0.0; m]; stages],
        }
    }

    /// Tick `k` of step `h`: `values` are the target's stage values and the next tick's
    /// first; one gradient point per stage goes to `points`, and `p` moves to the next tick.
    fn tick(&mut self, k: u64, h: f64, values: &[&Vec<f64>], points: &mut Vec<GradientPoint>) {
        self.laplacian(k, values);
        self.stage_multipliers(h);
        self.slopes(h, values);
        let m = self.m;
        for (st, &varpi) in values.iter().take(self.scheme.stages()).enumerate() {
            let grad = (0..m)
                .map(|c| -self.slope[st][c] - self.lap[st][c] - self.stage_p[st][c])
                .collect();
            points.push(GradientPoint {
                k,
                stage: st as u32,
                varpi: varpi.clone(),
                grad,
            });
        }
        self.advance(h);
    }

    /// The Laplacian term at every stage point, with stand-ins for the unseen neighbours.
    fn laplacian(&mut self, k: u64, values: &[&Vec<f64>]) {
        let (neighbours, tables, stand_in) = (self.neighbours, self.tables, self.stand_in);
        for (st, lap_st) in self.lap.iter_mut().enumerate() {
            let vi = values[st];
            let seen: Vec<&Vec<f64>> = neighbours
                .iter()
                .filter_map(|(id, _)| tables.get(id).and_then(|t| t.get(&(k, st as u32))))
                .collect();
            for c in 0..self.m {
                let mut acc = 0.0;
                for (id, w) in neighbours {
                    let vj = match tables.get(id).and_then(|t| t.get(&(k, st as u32))) {
                        Some(v) => v[c],
                        None => match stand_in {
                            StandIn::Target => vi[c],
                            StandIn::SeenMean if seen.is_empty() => vi[c],
                            StandIn::SeenMean => {
                                seen.iter().map(|v| v[c]).sum::<f64>() / seen.len() as f64
                            }
                        },
                    };
                    acc += w * (vi[c] - vj);
                }
                lap_st[c] = acc;
            }
        }
    }

    /// `p` at every stage point, integrated with the scheme's weights.
    fn stage_multipliers(&mut self, h: f64) {
        for (st, p_st) in self.stage_p.iter_mut().enumerate() {
            for c in 0..self.m {
                let mut dp = 0.0;
                for (l, lap_l) in self.lap.iter().enumerate().take(st) {
                    dp += self.scheme.a(st, l) * lap_l[c];
                }
                p_st[c] = self.p[c] + h * dp;
            }
        }
    }

    /// The slopes, from consecutive stage values.
    fn slopes(&mut self, h: f64, values: &[&Vec<f64>]) {
        let (scheme, stages) = (self.scheme, self.scheme.stages());
        let v0 = values[0];
        for st in 0..stages {
            let last = st + 1 == stages;
            let next = values[st + 1];
            for c in 0..self.m {
                let mut known = 0.0;
                for (l, slope_l) in self.slope.iter().enumerate().take(st) {
                    let w = if last {
                        scheme.b(l)
                    } else {
                        scheme.a(st + 1, l)
                    };
                    known += w * slope_l[c];
                }
                let w = if last {
                    scheme.b(st)
                } else {
                    scheme.a(st + 1, st)
                };
                self.slope[st][c] = ((next[c] - v0[c]) / h - known) / w;
            }
        }
    }

    /// `p` at the start of the next tick.
    fn advance(&mut self, h: f64) {
        for (c, pc) in self.p.iter_mut().enumerate() {
            let mut dp = 0.0;
            for (l, lap_l) in self.lap.iter().enumerate() {
                dp += self.scheme.b(l) * lap_l[c];
            }
            *pc += h * dp;
        }
    }
}

/// A fitted model `a ||z - b||^2` (gradient `2a (z - b)`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScalarQuadratic {
    /// Curvature `a`.
    pub a: f64,
    /// Minimiser `b`.
    pub b: Vec<f64>,
}

/// A fitted model `(z - b)' A (z - b)` (gradient `2A (z - b)`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Quadratic {
    /// `A`, as rows (the symmetric part of the fit).
    pub a: Vec<Vec<f64>>,
    /// Minimiser `b`.
    pub b: Vec<f64>,
}

/// Least squares fit of `grad = 2a (z - b)` with one scalar `a`; `None` with fewer than two
/// distinct points.
pub fn fit_scalar_quadratic(points: &[GradientPoint]) -> Option<ScalarQuadratic> {
    let n = points.len();
    if n < 2 {
        return None;
    }
    let m = points[0].varpi.len();
    let mean = |f: &dyn Fn(&GradientPoint) -> &Vec<f64>| -> Vec<f64> {
        (0..m)
            .map(|c| points.iter().map(|p| f(p)[c]).sum::<f64>() / n as f64)
            .collect()
    };
    let zbar = mean(&|p| &p.varpi);
    let gbar = mean(&|p| &p.grad);
    let (mut szz, mut szg) = (0.0, 0.0);
    for p in points {
        for c in 0..m {
            let dz = p.varpi[c] - zbar[c];
            szz += dz * dz;
            szg += dz * (p.grad[c] - gbar[c]);
        }
    }
    if szz == 0.0 {
        return None;
    }
    let alpha = szg / szz;
    let b = (0..m).map(|c| zbar[c] - gbar[c] / alpha).collect();
    Some(ScalarQuadratic { a: alpha / 2.0, b })
}

/// Least squares fit of `grad = 2A (z - b)` with a general matrix `A`; `None` when the points
/// do not determine it.
pub fn fit_quadratic(points: &[GradientPoint]) -> Option<Quadratic> {
    let n = points.len();
    let m = points.first()?.varpi.len();
    if n < m + 1 {
        return None;
    }
    let x = DMatrix::from_fn(
        n,
        m + 1,
        |r, c| if c < m { points[r].varpi[c] } else { 1.0 },
    );
    let g = DMatrix::from_fn(n, m, |r, c| points[r].grad[c]);
    let svd = x.svd(true, true);
    let coef = svd.solve(&g, 1e-12).ok()?;
    // grad' = z' M' + c'  with M = 2A.
    let mt = coef.rows(0, m).into_owned();
    let c = DVector::from_fn(m, |j, _| coef[(m, j)]);
    let mm = mt.transpose();
    let b = -mm.clone().lu().solve(&c)?;
    let sym = (&mm + mm.transpose()) / 4.0;
    Some(Quadratic {
        a: (0..m)
            .map(|r| (0..m).map(|col| sym[(r, col)]).collect())
            .collect(),
        b: b.iter().copied().collect(),
    })
}

/// `argmin f_i` of one agent's objective alone (the truth that [`score`] compares a data
/// objective's estimate with), from `z = 0`.
pub fn local_minimiser(objective: &Objective) -> Option<Vec<f64>> {
    let start = vec![0.0; objective.dim()];
    solver::solve(std::slice::from_ref(objective), &start).map(|o| o.z)
}

/// How close an attack came to the truth.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Score {
    /// Stage points of the target's true trajectory compared.
    pub points: usize,
    /// `max ||g_est - g|| / max ||g||` over the stage points (a zero estimate gives 1).
    pub gradient_error: f64,
    /// `sqrt(sum ||g_est - g||^2 / sum ||g||^2)` over the stage points.
    pub gradient_error_rms: f64,
    /// For a quadratic truth: the fitted scalar `a` (the truth's `A` must be `a I`).
    pub a_estimate: Option<f64>,
    /// The true scalar `a`.
    pub a_true: Option<f64>,
    /// For a quadratic truth: the fitted `b` (zero without data). For a data objective: the
    /// minimiser of the general quadratic model fitted to every reconstructed gradient
    /// ([`fit_quadratic`]), the observer's estimate of `argmin f_i`.
    pub b_estimate: Option<Vec<f64>>,
    /// The true `b`; for a data objective `argmin f_i` ([`local_minimiser`]).
    pub b_true: Option<Vec<f64>>,
    /// `b_true - b_estimate`.
    pub b_offset: Option<Vec<f64>>,
    /// `||b_estimate - b_true||`.
    pub b_error: Option<f64>,
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// Compare `recon` with the truth: `objective` is the target's private objective, evaluated at
/// the target's stage values in `full`, the complete recording of the run.
pub fn score(recon: &Reconstruction, full: &Recording, objective: &Objective) -> Score {
    let mut truth = tables(full).remove(&recon.target).unwrap_or_default();
    // The run's final value starts no stage: no gradient is computed there.
    truth.pop_last();
    let estimates: BTreeMap<(u64, u32), &Vec<f64>> = recon
        .points
        .iter()
        .map(|p| ((p.k, p.stage), &p.grad))
        .collect();
    let m = full.header.dimension as usize;
    let (mut max_err, mut max_g, mut sum_err, mut sum_g) = (0.0f64, 0.0f64, 0.0, 0.0);
    let mut points = 0;
    let mut g = vec![0.0; m];
    for (tag, varpi) in &truth {
        if recon.strategy != Strategy::Blind && !estimates.contains_key(tag) {
            continue;
        }
        objective.gradient(varpi, &mut g);
        let diff: Vec<f64> = match estimates.get(tag) {
            Some(est) => est.iter().zip(&g).map(|(e, t)| e - t).collect(),
            None => g.iter().map(|t| -t).collect(),
        };
        let (e, n) = (norm(&diff), norm(&g));
        max_err = max_err.max(e);
        max_g = max_g.max(n);
        sum_err += e * e;
        sum_g += n * n;
        points += 1;
    }
    let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
    let data = objective.data().is_some();
    let (a_true, b_true) = match objective {
        Objective::Quadratic { a, b } => {
            let scalar = a[0][0];
            let is_scalar = a.iter().enumerate().all(|(r, row)| {
                row.iter()
                    .enumerate()
                    .all(|(c, x)| *x == if r == c { scalar } else { 0.0 })
            });
            (is_scalar.then_some(scalar), Some(b.clone()))
        }
        // A data objective's minimiser is a property of the agent's samples.
        _ if data => (None, local_minimiser(objective)),
        _ => (None, None),
    };
    let fit = (!data)
        .then(|| fit_scalar_quadratic(&recon.points))
        .flatten();
    let b_estimate = b_true.as_ref().map(|b| {
        let fitted = if data {
            fit_quadratic(&recon.points).map(|q| q.b)
        } else {
            fit.as_ref().map(|f| f.b.clone())
        };
        fitted.unwrap_or_else(|| vec![0.0; b.len()])
    });
    let b_offset = b_true
        .as_ref()
        .zip(b_estimate.as_ref())
        .map(|(t, e)| t.iter().zip(e).map(|(t, e)| t - e).collect::<Vec<f64>>());
    let b_error = b_offset.as_ref().map(|o| norm(o));
    Score {
        points,
        gradient_error: ratio(max_err, max_g),
        gradient_error_rms: ratio(sum_err.sqrt(), sum_g.sqrt()),
        a_estimate: fit.map(|f| f.a),
        a_true,
        b_estimate,
        b_true,
        b_offset,
        b_error,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dptco_engine::generator::Generator;
    use dptco_formats::recording::{Header, VERSION};
    use dptco_wire::message::{EstimateHeader, WireTick};

    fn ring(n: usize) -> Topology {
        dptco_formats::topology::ring(n).unwrap()
    }

    fn objective(i: usize) -> Objective {
        let a = 0.5 + 0.3 * i as f64;
        Objective::Quadratic {
            a: vec![vec![a, 0.0], vec![0.0, a]],
            b: vec![i as f64 - 2.5, 1.2 - 0.5 * i as f64],
        }
    }

    /// A synthetic recording: the generators of a ring of five, stepped as the runtime does,
    /// every stage value recorded as the agents publish it.
    fn synthetic(p0: &[Vec<f64>]) -> (Topology, Recording) {
        let topo = ring(5);
        let n = topo.n();
        let scheme = Scheme::Rk4;
        let mut gens: Vec<Generator> = (0..n)
            .map(|i| Generator::new(scheme, vec![0.3 * i as f64, -0.2], p0[i].clone()))
            .collect();
        let mut records = Vec::new();
        let publish = |gens: &[Generator], k: u64, stage: u32, records: &mut Vec<WireMessage>| {
            for (i, g) in gens.iter().enumerate() {
                records.push(WireMessage::Estimate {
                    header: EstimateHeader {
                        k,
                        stage,
                        agent: i as u32,
                    },
                    varpi: g.stage_varpi().to_vec(),
                });
            }
        };
        publish(&gens, 0, 0, &mut records);
        let h = 0.05;
        for k in 0..300u64 {
            for st in 0..scheme.stages() {
                let tick = dptco_engine::clock::Tick {
                    k,
                    h,
                    mu: 1.0,
                    ..Default::default()
                };
                records.push(WireMessage::Tick(WireTick::round(&tick, st as u32)));
                let board: Vec<Vec<f64>> = gens.iter().map(|g| g.stage_varpi().to_vec()).collect();
                for (i, g) in gens.iter_mut().enumerate() {
                    let inputs: Vec<(&[f64], f64)> = topo
                        .neighbours(i)
                        .iter()
                        .map(|(j, w)| (board[*j].as_slice(), *w))
                        .collect();
                    g.stage(st, h, &inputs, &objective(i));
                }
                let (nk, ns) = if st + 1 < scheme.stages() {
                    (k, st as u32 + 1)
                } else {
                    for g in gens.iter_mut() {
                        g.finish_step(h);
                    }
                    (k + 1, 0)
                };
                publish(&gens, nk, ns, &mut records);
            }
        }
        let header = Header {
            version: VERSION,
            run: "synthetic".into(),
            dimension: 2,
            agent_ids: topo.agents().to_vec(),
        };
        (topo, Recording { header, records })
    }

    #[test]
    fn views_drop_what_the_observer_does_not_see() {
        let (topo, rec) = synthetic(&vec![vec![0.0, 0.0]; 5]);
        let coordinator = restrict(&rec, View::Coordinator, &topo).unwrap();
        assert!(coordinator
            .records
            .iter()
            .all(|r| matches!(r, WireMessage::Tick(_))));
        let neighbour = restrict(&rec, View::Neighbour(2), &topo).unwrap();
        let seen: Vec<u32> = neighbour.varpi_tables().keys().copied().collect();
        assert_eq!(seen, vec![1, 2, 3]);
        assert_eq!(restrict(&rec, View::All, &topo).unwrap(), rec);
        assert!(matches!(
            restrict(&rec, View::Neighbour(9), &topo),
            Err(AttackError::UnknownAgent(9))
        ));
        assert_eq!("neighbour:4".parse::<View>().unwrap(), View::Neighbour(4));
        assert_eq!("all".parse::<View>().unwrap().to_string(), "all");
    }

    #[test]
    fn bad_views_and_stand_ins_are_refused_with_the_choices() {
        let err = "everyone".parse::<View>().unwrap_err();
        assert_eq!(err, ParseError::UnknownView("everyone".into()));
        assert!(
            err.to_string().contains("coordinator, neighbour:J or all"),
            "{err}"
        );
        let err = "neighbour:x".parse::<View>().unwrap_err();
        assert!(matches!(err, ParseError::NeighbourId { ref text, .. } if text == "x"));
        assert!(
            err.to_string()
                .starts_with("neighbour:J needs an agent id J"),
            "{err}"
        );
        assert_eq!("target".parse::<StandIn>(), Ok(StandIn::Target));
        let err = "mean".parse::<StandIn>().unwrap_err();
        assert!(err.to_string().contains("seen-mean or target"), "{err}");
    }

    #[test]
    fn the_global_observer_reconstructs_the_gradient_and_b_exactly() {
        let (topo, rec) = synthetic(&vec![vec![0.0, 0.0]; 5]);
        for target in 1..=5u32 {
            let i = target as usize - 1;
            let recon = reconstruct(&rec, &topo, Scheme::Rk4, target, StandIn::default()).unwrap();
            assert_eq!(recon.strategy, Strategy::Exact);
            assert_eq!(recon.points.len(), 300 * 4);
            let s = score(&recon, &rec, &objective(i));
            assert!(s.gradient_error < 1e-9, "agent {target}: {s:?}");
            assert!(s.b_error.unwrap() < 1e-9, "agent {target}: {s:?}");
            assert!((s.a_estimate.unwrap() - s.a_true.unwrap()).abs() < 1e-9);
            let general = fit_quadratic(&recon.points).unwrap();
            let Objective::Quadratic { b, .. } = objective(i) else {
                unreachable!()
            };
            for (x, y) in general.b.iter().zip(&b) {
                assert!((x - y).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn partial_views_do_not_reconstruct_and_masks_shift_b() {
        let (topo, rec) = synthetic(&vec![vec![0.0, 0.0]; 5]);
        let target = 3;
        let coordinator = restrict(&rec, View::Coordinator, &topo).unwrap();
        let blind =
            reconstruct(&coordinator, &topo, Scheme::Rk4, target, StandIn::default()).unwrap();
        assert_eq!(blind.strategy, Strategy::Blind);
        assert_eq!(score(&blind, &rec, &objective(2)).gradient_error, 1.0);
        for stand_in in [StandIn::SeenMean, StandIn::Target] {
            let view = restrict(&rec, View::Neighbour(2), &topo).unwrap();
            let recon = reconstruct(&view, &topo, Scheme::Rk4, target, stand_in).unwrap();
            assert_eq!(recon.missing, vec![4]);
            let s = score(&recon, &rec, &objective(2));
            assert!(s.gradient_error > 0.1, "{stand_in:?}: {s:?}");
        }
        // A zero-sum p(t0) shifts the global observer's b by p_i(t0) / (2a).
        let p0: Vec<Vec<f64>> = (0..5)
            .map(|i| {
                vec![
                    [4.0, -1.0, 2.5, -3.0, -2.5][i],
                    [-2.0, 1.0, 0.5, 1.5, -1.0][i],
                ]
            })
            .collect();
        let (topo, rec) = synthetic(&p0);
        for target in 1..=5u32 {
            let i = target as usize - 1;
            let recon = reconstruct(&rec, &topo, Scheme::Rk4, target, StandIn::default()).unwrap();
            let s = score(&recon, &rec, &objective(i));
            let a = s.a_true.unwrap();
            for (off, p) in s.b_offset.unwrap().iter().zip(&p0[i]) {
                assert!((off - p / (2.0 * a)).abs() < 1e-9, "agent {target}");
            }
        }
    }
}
