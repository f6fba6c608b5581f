//! The curves of the figures, computed from the trajectories: generator errors `e_r` and
//! their time derivative, tracking errors, positions, and the Section VI agent's adaptive
//! states.
//!
//! `e_r = [varpi - 1 z*; p + grad F(1 z*)]` stacked over the agents (the paper's error of the
//! distributed optimum seeking; `p_i* = -grad f_i(z*)`). Its derivative is the generator's
//! right-hand side evaluated at the logged states,
//! `d e_r/dt = alpha(mu) [-(L varpi + grad F(varpi) + p); L varpi]`, which is exact where a
//! finite difference over the (geometrically crowding) rows would not be.

use crate::data::RunData;
use crate::error::NotApplicable;
use dptco_formats::output::Trajectory;

/// One agent's curve.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentSeries {
    /// Agent id.
    pub id: u32,
    /// Times.
    pub t: Vec<f64>,
    /// Values.
    pub v: Vec<f64>,
}

/// The generator's errors on the rows common to all agents.
#[derive(Debug, Clone, PartialEq)]
pub struct GeneratorSeries {
    /// Times.
    pub t: Vec<f64>,
    /// `||varpi - 1 z*||`.
    pub varpi_error: Vec<f64>,
    /// `||e_r||`.
    pub e_r: Vec<f64>,
    /// `||d e_r/dt||`.
    pub e_r_rate: Vec<f64>,
}

/// The adaptive states of one Section VI agent.
#[derive(Debug, Clone, PartialEq)]
pub struct AdaptiveSeries {
    /// Agent id.
    pub id: u32,
    /// Times.
    pub t: Vec<f64>,
    /// `theta_hat(t)`.
    pub theta_hat: Vec<f64>,
    /// `||x2(t)||`.
    pub x2: Vec<f64>,
    /// `||x3(t)||`, if the plant has a third state block.
    pub x3: Option<Vec<f64>>,
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

fn column(t: &Trajectory, name: &str) -> Option<usize> {
    t.columns.iter().position(|c| c == name)
}

/// Number of leading rows at which every agent logged the same time (all of them for a
/// complete run: the agents advance in lockstep).
pub fn common_rows(trajectories: &[Trajectory]) -> usize {
    let n = trajectories.iter().map(|t| t.rows.len()).min().unwrap_or(0);
    (0..n)
        .take_while(|&r| {
            let t = trajectories[0].rows[r][0];
            trajectories
                .iter()
                .all(|tr| (tr.rows[r][0] - t).abs() <= 1e-12 * t.abs().max(1.0))
        })
        .count()
}

/// `||varpi - 1 z*||`, `||e_r||` and `||d e_r/dt||` over the common rows; `Err` says why
/// the trajectories do not allow it.
pub fn generator(run: &RunData) -> Result<GeneratorSeries, NotApplicable> {
    let trajs = &run.trajectories;
    let z = &run.summary.z_star;
    let m = z.len();
    for (tr, p) in trajs.iter().zip(&run.privates) {
        if tr.group(0, "p").len() != m || column(tr, "mu").is_none() {
            return Err(NotApplicable(format!(
                "agent-{}.csv has no `mu` or `p1..p{m}` columns (written by an older version)",
                p.id
            )));
        }
    }
    let grad_star: Vec<Vec<f64>> = run
        .privates
        .iter()
        .map(|p| {
            let mut g = vec![0.0; m];
            p.objective.gradient(z, &mut g);
            g
        })
        .collect();
    let alpha = run.scenario.spec.gains.alpha;
    let topo = &run.scenario.topology;
    let mu_col = column(&trajs[0], "mu").expect("checked");
    let rows = common_rows(trajs);
    let mut out = GeneratorSeries {
        t: Vec::with_capacity(rows),
        varpi_error: Vec::with_capacity(rows),
        e_r: Vec::with_capacity(rows),
        e_r_rate: Vec::with_capacity(rows),
    };
    let mut grad = vec![0.0; m];
    for r in 0..rows {
        let varpi: Vec<Vec<f64>> = trajs.iter().map(|t| t.group(r, "varpi")).collect();
        let p: Vec<Vec<f64>> = trajs.iter().map(|t| t.group(r, "p")).collect();
        let (mut ew, mut ep, mut rate) = (0.0, 0.0, 0.0);
        for i in 0..trajs.len() {
            ew += distance(&varpi[i], z).powi(2);
            ep += p[i]
                .iter()
                .zip(&grad_star[i])
                .map(|(a, b)| (a + b).powi(2))
                .sum::<f64>();
            let mut consensus = vec![0.0; m];
            for &(j, a) in topo.neighbours(i) {
                for c in 0..m {
                    consensus[c] += a * (varpi[i][c] - varpi[j][c]);
                }
            }
            run.privates[i].objective.gradient(&varpi[i], &mut grad);
            for c in 0..m {
                rate += (consensus[c] + grad[c] + p[i][c]).powi(2) + consensus[c].powi(2);
            }
        }
        out.t.push(trajs[0].rows[r][0]);
        out.varpi_error.push(ew.sqrt());
        out.e_r.push((ew + ep).sqrt());
        out.e_r_rate
            .push(alpha.value(trajs[0].rows[r][mu_col]) * rate.sqrt());
    }
    Ok(out)
}

/// Every agent's `||y_i(t) - target_i||`.
pub fn tracking(run: &RunData) -> Vec<AgentSeries> {
    run.trajectories
        .iter()
        .zip(&run.summary.per_agent)
        .map(|(tr, a)| AgentSeries {
            id: a.id,
            t: tr.rows.iter().map(|r| r[0]).collect(),
            v: (0..tr.rows.len())
                .map(|r| distance(&tr.group(r, "y"), &a.target))
                .collect(),
        })
        .collect()
}

/// Every agent's path `(y_1, y_2)` in the plane (the first two output components).
pub fn positions(run: &RunData) -> Vec<Vec<(f64, f64)>> {
    run.trajectories
        .iter()
        .map(|tr| {
            (0..tr.rows.len())
                .map(|r| {
                    let y = tr.group(r, "y");
                    (y[0], y.get(1).copied().unwrap_or(0.0))
                })
                .collect()
        })
        .collect()
}

/// The first agent (in topology order) with a Section VI adaptive controller.
pub fn adaptive(run: &RunData) -> Option<AdaptiveSeries> {
    run.trajectories
        .iter()
        .zip(&run.privates)
        .find_map(|(tr, p)| {
            let th = column(tr, "theta_hat")?;
            let rows = 0..tr.rows.len();
            let x3: Vec<f64> = rows.clone().map(|r| norm(&tr.group(r, "x3_"))).collect();
            let has_x3 = !tr.group(0, "x3_").is_empty();
            Some(AdaptiveSeries {
                id: p.id,
                t: tr.rows.iter().map(|r| r[0]).collect(),
                theta_hat: tr.rows.iter().map(|r| r[th]).collect(),
                x2: rows.map(|r| norm(&tr.group(r, "x2_"))).collect(),
                x3: has_x3.then_some(x3),
            })
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use dptco_formats::output::{AgentOutcome, RunMode, RunRecord};
    use dptco_formats::scenario::{Overrides, PrivateSpec, Scenario};
    use std::path::Path;

    fn gradient(p: &PrivateSpec, z: &[f64]) -> Vec<f64> {
        let mut g = vec![0.0; z.len()];
        p.objective.gradient(z, &mut g);
        g
    }

    /// Example 1 with one logged row per agent, `(varpi_i, p_i)` chosen by `state`.
    fn example1_row(state: impl Fn(&PrivateSpec, &[f64]) -> (Vec<f64>, Vec<f64>)) -> RunData {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper-example1");
        let scenario = Scenario::load(&dir, &Overrides::default()).unwrap();
        let privates = scenario.load_all_private().unwrap();
        let columns = ["t", "mu", "y1", "y2", "varpi1", "varpi2", "p1", "p2"]
            .map(String::from)
            .to_vec();
        let rows = |z: &[f64]| -> Vec<Trajectory> {
            privates
                .iter()
                .map(|p| {
                    let (varpi, pv) = state(p, z);
                    let mut row = vec![0.0, 1.0, 0.0, 0.0];
                    row.extend(varpi);
                    row.extend(pv);
                    Trajectory {
                        columns: columns.clone(),
                        rows: vec![row],
                    }
                })
                .collect()
        };
        let summary_of = |trajectories: &[Trajectory]| {
            let outcomes: Vec<AgentOutcome> = privates
                .iter()
                .zip(trajectories)
                .map(|(p, t)| AgentOutcome::from_trajectory(p.id, t).unwrap())
                .collect();
            let record = RunRecord::new(&scenario, RunMode::InProcess, 0, 0, 0.0, None);
            dptco_plan::judge::summarize(&scenario, &privates, &outcomes, record).unwrap()
        };
        // z* depends only on the objectives (and the solver's start, the mean varpi_i(t0)).
        let z = summary_of(&rows(&[0.0, 0.0])).z_star;
        let trajectories = rows(&z);
        let summary = summary_of(&trajectories);
        assert_eq!(summary.z_star, z);
        RunData {
            dir: dir.clone(),
            scenario,
            privates,
            trajectories,
            summary,
        }
    }

    #[test]
    fn e_r_and_its_rate_at_the_initial_state() {
        let run = example1_row(|p, _| (p.generator.varpi0.clone(), p.generator.p0.clone()));
        let g = generator(&run).unwrap();
        let z = &run.summary.z_star;
        let (mut e2, mut rate2) = (0.0, 0.0);
        for p in &run.privates {
            e2 += distance(&p.generator.varpi0, z).powi(2);
            e2 += norm(&gradient(p, z)).powi(2);
            // All varpi_i equal and p_i = 0: the rate is alpha(mu) ||grad F(varpi)||.
            rate2 += norm(&gradient(p, &p.generator.varpi0)).powi(2);
        }
        assert!((g.e_r[0] - e2.sqrt()).abs() <= 1e-12 * e2.sqrt());
        let alpha = run.scenario.spec.gains.alpha.value(1.0);
        assert!((g.e_r_rate[0] - alpha * rate2.sqrt()).abs() <= 1e-12 * alpha * rate2.sqrt());
        assert!(g.varpi_error[0] > 0.0 && g.varpi_error[0] < g.e_r[0]);
    }

    #[test]
    fn e_r_and_its_rate_vanish_at_the_equilibrium() {
        let run = example1_row(|p, z| {
            let g = gradient(p, z);
            (z.to_vec(), g.iter().map(|x| -x).collect())
        });
        let g = generator(&run).unwrap();
        assert_eq!(g.e_r, vec![0.0]);
        assert_eq!(g.varpi_error, vec![0.0]);
        assert!(g.e_r_rate[0] <= 1e-12, "rate {}", g.e_r_rate[0]);
        // The equilibrium's p_i are far from zero: the sign of e_p matters.
        assert!(run
            .privates
            .iter()
            .any(|p| norm(&gradient(p, &run.summary.z_star)) > 0.1));
    }

    fn traj(times: &[f64]) -> Trajectory {
        Trajectory {
            columns: vec!["t".into(), "mu".into()],
            rows: times.iter().map(|t| vec![*t, 1.0]).collect(),
        }
    }

    #[test]
    fn common_rows_stop_where_the_agents_disagree_or_end() {
        let a = traj(&[0.0, 0.5, 0.75, 0.9]);
        let b = traj(&[0.0, 0.5, 0.75]);
        assert_eq!(common_rows(&[a.clone(), b]), 3);
        let c = traj(&[0.0, 0.5, 0.8, 0.9]);
        assert_eq!(common_rows(&[a, c]), 2);
    }
}
