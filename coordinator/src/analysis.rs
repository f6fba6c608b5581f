//! After-run analysis of a multi-process run's output directory: the only step that reads
//! every private file, and it runs after the agents have exited. It computes the centralised
//! `z*`, the per-agent errors and the design-condition warnings, and completes `summary.json`.

use anyhow::{Context, Result};
use dptco_formats::output::{self, AgentOutcome, RunRecord, Summary};
use dptco_formats::scenario::Scenario;
use std::path::Path;

/// Complete `out/summary.json` from the coordinator's record and the agents' trajectory files.
pub fn complete_summary(scenario: &Scenario, out: &Path) -> Result<Summary> {
    let mut record = RunRecord::read(&out.join(output::SUMMARY_FILE))?;
    // Every file is here now.
    record.private_files_missing.clear();
    let privates = scenario.load_all_private()?;
    let mut outcomes = Vec::new();
    for p in &privates {
        outcomes.push(AgentOutcome::read(out, p.id)?.1);
    }
    let summary = dptco_plan::judge::summarize(scenario, &privates, &outcomes, record)
        .with_context(|| format!("cannot analyse {}", out.display()))?;
    output::write_summary(out, &summary)?;
    Ok(summary)
}

/// Ids of the agents whose private files are not in the scenario directory here.
pub fn missing_private_files(scenario: &Scenario) -> Vec<u32> {
    scenario
        .topology
        .agents()
        .iter()
        .copied()
        .filter(|&id| !scenario.private_file(id).exists())
        .collect()
}

/// Where some private files are missing (a host that holds only its own agents' files):
/// records which ones in `out/summary.json` and leaves the centralised fields out. Never
/// fails for the missing files themselves.
pub fn record_missing(out: &Path, missing: &[u32]) -> Result<RunRecord> {
    let path = out.join(output::SUMMARY_FILE);
    let mut record = RunRecord::read(&path)?;
    record.private_files_missing = missing.to_vec();
    output::write_summary(out, &record)?;
    Ok(record)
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
    if let Some(p) = &summary.run.pace {
        s.push_str(&format!(
            "pace realtime:{:?}   on time up to t_kept = {} (eps_kept = {:.3e})   late ticks {} of {}{}   max lateness {:.3} ms\n",
            p.speed,
            p.t_kept,
            p.eps_kept,
            p.late_ticks,
            summary.run.ticks,
            match (p.first_late_tick, p.first_late_t) {
                (Some(k), Some(t)) => format!(", the first {k} at t = {t}"),
                _ => String::new(),
            },
            1e3 * p.max_lateness_s
        ));
    }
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
