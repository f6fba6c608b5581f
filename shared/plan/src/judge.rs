//! The after-run judgement: the centralised optimum `z*` from every private objective, and
//! each agent's distance to it, into a [`Summary`].

use crate::conditions;
use dptco_engine::solver;
use dptco_formats::output::{AgentOutcome, AgentSummary, OutputError, RunRecord, Summary};
use dptco_formats::scenario::{PrivateSpec, Scenario};

fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Build the summary: solve for `z*` centrally (reads every private objective), compare.
pub fn summarize(
    scenario: &Scenario,
    privates: &[PrivateSpec],
    outcomes: &[AgentOutcome],
    run: RunRecord,
) -> Result<Summary, OutputError> {
    let objectives: Vec<_> = privates.iter().map(|p| p.objective.clone()).collect();
    let m = scenario.spec.dimension;
    let start: Vec<f64> = (0..m)
        .map(|c| {
            privates.iter().map(|p| p.generator.varpi0[c]).sum::<f64>() / privates.len() as f64
        })
        .collect();
    let opt = solver::solve(&objectives, &start).ok_or_else(|| OutputError::Solver {
        scenario: scenario.spec.name.clone(),
    })?;
    let constants = conditions::generator_constants(scenario, privates, &opt.z);
    let warnings = conditions::warnings(scenario, privates, &constants);
    let mut per_agent = Vec::new();
    for (p, o) in privates.iter().zip(outcomes) {
        let target: Vec<f64> = opt
            .z
            .iter()
            .zip(p.objective.output_offset())
            .map(|(z, w)| z + w)
            .collect();
        per_agent.push(AgentSummary {
            id: o.id,
            t_final: o.t_final,
            output_error: distance(&o.y_final, &target),
            varpi_error: distance(&o.varpi_final, &opt.z),
            y_final: o.y_final.clone(),
            varpi_final: o.varpi_final.clone(),
            target,
            max_abs_u: o.max_abs_u,
        });
    }
    Ok(Summary {
        run,
        t_reached: outcomes
            .iter()
            .map(|o| o.t_final)
            .fold(f64::INFINITY, f64::min),
        z_star: opt.z,
        max_output_error: per_agent.iter().map(|a| a.output_error).fold(0.0, f64::max),
        max_varpi_error: per_agent.iter().map(|a| a.varpi_error).fold(0.0, f64::max),
        per_agent,
        warnings,
    })
}
