//! What a report is made from: a run's output directory read back (its `summary.json` record
//! and every `agent-<id>.csv`), the scenario it ran and every agent's private file.
//!
//! Like `coordinator summarize`, this is an after-run analysis: it is the only place besides
//! the summary that reads all private files, and it recomputes the centralised optimum `z*`
//! rather than trusting a summary written by another version.

use crate::error::ReportError;
use dptco_formats::output::{self, AgentOutcome, RunRecord, Summary, Trajectory};
use dptco_formats::scenario::{EndPolicy, PrivateSpec, Scenario};
use std::path::{Path, PathBuf};

/// A finished (or stopped) run with everything the figures and the report need.
#[derive(Debug, Clone)]
pub struct RunData {
    /// The output directory.
    pub dir: PathBuf,
    /// The scenario, with the run's overrides applied.
    pub scenario: Scenario,
    /// Every agent's private file, in topology order.
    pub privates: Vec<PrivateSpec>,
    /// Every agent's trajectory, in topology order.
    pub trajectories: Vec<Trajectory>,
    /// The run's record completed with `z*`, errors and design-condition warnings.
    pub summary: Summary,
}

impl RunData {
    /// Read the output directory `dir` of a run of `scenario`.
    pub fn load(scenario: Scenario, dir: &Path) -> Result<RunData, ReportError> {
        let record = RunRecord::read(&dir.join(output::SUMMARY_FILE))?;
        check_matches(&scenario, &record)?;
        let privates = scenario.load_all_private()?;
        let mut trajectories = Vec::new();
        let mut outcomes = Vec::new();
        for p in &privates {
            let (traj, outcome) = AgentOutcome::read(dir, p.id)?;
            outcomes.push(outcome);
            trajectories.push(traj);
        }
        let summary = dptco_plan::judge::summarize(&scenario, &privates, &outcomes, record)
            .map_err(|cause| ReportError::Analysis {
                dir: dir.to_path_buf(),
                cause,
            })?;
        Ok(RunData {
            dir: dir.to_path_buf(),
            scenario,
            privates,
            trajectories,
            summary,
        })
    }

    /// The agents' ids, in topology order.
    pub fn ids(&self) -> Vec<u32> {
        self.privates.iter().map(|p| p.id).collect()
    }

    /// The hold phase `(t_end, hold_until)` of a run with `end.policy = "hold"`.
    pub fn hold_phase(&self) -> Option<(f64, f64)> {
        let r = &self.summary.run;
        (r.end_policy == EndPolicy::Hold)
            .then_some(r.hold_until)
            .flatten()
            .map(|until| (r.t_end, until))
    }

    /// `t0 + T`, the prescribed time on the time axis.
    pub fn prescribed_instant(&self) -> f64 {
        self.summary.run.t0 + self.summary.run.big_t
    }
}

/// Refuse a scenario that is not the one the run used: another name, topology, agent count,
/// `T` or `t0` would make every figure wrong without any visible sign.
pub fn check_matches(scenario: &Scenario, record: &RunRecord) -> Result<(), ReportError> {
    let s = &scenario.spec;
    let mismatch = |what: &'static str, run: String, here: String| -> Result<(), ReportError> {
        Err(ReportError::Mismatch {
            dir: scenario.dir.clone(),
            what,
            run,
            here,
        })
    };
    if s.name != record.scenario {
        mismatch("scenario name", record.scenario.clone(), s.name.clone())?;
    }
    if scenario.topology.name() != record.topology || scenario.topology.n() != record.agents {
        mismatch(
            "topology",
            format!("{} ({} agents)", record.topology, record.agents),
            format!(
                "{} ({} agents, from {})",
                scenario.topology.name(),
                scenario.topology.n(),
                scenario.topology_file.display()
            ),
        )?;
    }
    if s.big_t != record.big_t || s.t0 != record.t0 {
        mismatch(
            "T, t0 =",
            format!("{}, {}", record.big_t, record.t0),
            format!("{}, {}", s.big_t, s.t0),
        )?;
    }
    Ok(())
}
