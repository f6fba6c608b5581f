//! After-run analysis of a multi-process run's output directory: the only step that reads
//! every private file, and it runs after the agents have exited. It computes the centralised
//! `z*`, the per-agent errors and the design-condition warnings, and completes `summary.json`.

use anyhow::{Context, Result};
use dptco_formats::output::{self, AgentOutcome, RunRecord, Summary, Trajectory};
use dptco_formats::scenario::Scenario;
use std::path::Path;

/// Complete `out/summary.json` from the coordinator's record and the agents' trajectory files.
pub fn complete_summary(scenario: &Scenario, out: &Path) -> Result<Summary> {
    let record = RunRecord::read(&out.join("summary.json")).map_err(anyhow::Error::msg)?;
    let privates = scenario.load_all_private()?;
    let mut outcomes = Vec::new();
    for p in &privates {
        let path = out.join(output::csv_name(p.id));
        let traj = Trajectory::read(&path).map_err(anyhow::Error::msg)?;
        outcomes.push(AgentOutcome::from_trajectory(p.id, &traj).map_err(anyhow::Error::msg)?);
    }
    let summary =
        output::summarize(scenario, &privates, &outcomes, record).map_err(anyhow::Error::msg)?;
    output::write_summary(out, &summary)
        .with_context(|| format!("cannot write {}", out.display()))?;
    Ok(summary)
}

/// The short results table printed after a run.
pub fn table(summary: &Summary) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "{:>6}  {:>34}  {:>34}  {:>10}\n",
        "agent", "final output", "target", "error"
    ));
    for a in &summary.per_agent {
        s.push_str(&format!(
            "{:>6}  {:>34}  {:>34}  {:>10.3e}\n",
            a.id,
            vector(&a.y_final),
            vector(&a.target),
            a.output_error
        ));
    }
    s.push_str(&format!(
        "z* = {}   max output error {:.3e}   max varpi error {:.3e}   t_end = {}   ticks {}   rounds {}   wall {:.3} s\n",
        vector(&summary.z_star),
        summary.max_output_error,
        summary.max_varpi_error,
        summary.run.t_end,
        summary.run.ticks,
        summary.run.rounds,
        summary.run.wall_seconds
    ));
    s
}

fn vector(v: &[f64]) -> String {
    format!(
        "[{}]",
        v.iter()
            .map(|x| format!("{x:+.8}"))
            .collect::<Vec<_>>()
            .join(", ")
    )
}
