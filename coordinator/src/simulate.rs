//! `coordinator simulate`: the in-process simulator. Like `launch`, it claims its output
//! directory first (`crate::output_dir`). Besides the trajectories and `summary.json` it
//! writes `clock.csv`, the drive loop's own tick log (`dptco_protocol::simulate::Simulation::timings`):
//! one row per completed tick, every attempt of an error-controlled run included, with
//! `release_s` when its first round went out and `done_s` when every agent had completed it,
//! in seconds since every agent was ready (no pace columns).

use crate::cli::SimulateArgs;
use anyhow::{Context, Result};
use dptco_formats::clock_log;
use dptco_formats::output::{self, AgentOutcome, RunMode, RunRecord, Summary, TrajectoryWriter};
use dptco_formats::scenario::{PrivateSpec, Scenario};
use dptco_privacy::masks::KeyPair;
use dptco_protocol::simulate::{self, Simulation};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Run the scenario in this process and write the output directory.
pub fn run(args: &SimulateArgs) -> Result<()> {
    let scenario = crate::cli::load_scenario(&args.scenario)?;
    let privates = scenario.load_all_private()?;
    dptco_plan::stability::check_step(&scenario, &privates)?;
    crate::plan::preflight(&scenario, &privates);
    let _out =
        crate::output_dir::claim_for_new_run(&args.out, "coordinator simulate", None, args.force)?;
    let spectrum = scenario.topology.spectrum();
    tracing::info!(
        scenario = %scenario.spec.name,
        topology = %scenario.topology.name(),
        agents = scenario.topology.n(),
        lambda_2 = spectrum.lambda_2,
        lambda_n = spectrum.lambda_n,
        t_end = scenario.t_end(),
        "simulating in-process"
    );
    let started = Instant::now();
    let keys = key_pairs(&scenario, &privates)?;
    let mut writers = Writers::new(&args.out, &privates);
    let sim = simulate::run(&scenario, &privates, keys, |i, row| writers.write(i, row))?;
    writers.check()?;
    clock_log::write_clock_log(&args.out, &sim.timings)?;
    writers.finish()?;
    let wall_seconds = started.elapsed().as_secs_f64();
    let summary = summarize(&scenario, &privates, &sim, wall_seconds)?;
    for w in &summary.warnings {
        tracing::warn!("{w}");
    }
    let path = output::write_summary(&args.out, &summary)?;
    tracing::info!(
        ticks = summary.run.ticks,
        rounds = summary.run.rounds,
        wall_seconds,
        max_output_error = summary.max_output_error,
        max_varpi_error = summary.max_varpi_error,
        summary = %path.display(),
        "done"
    );
    if let Some(f) = &sim.failure {
        anyhow::bail!(
            "agent {} stopped the run at tick {}, stage {}: {}",
            f.agent,
            f.tick,
            f.stage,
            f.message
        );
    }
    Ok(())
}

/// Masked mode: every agent's key pair from the operating system's random source.
fn key_pairs(scenario: &Scenario, privates: &[PrivateSpec]) -> Result<Option<Vec<KeyPair>>> {
    if !scenario.spec.privacy.is_masked() {
        return Ok(None);
    }
    let keys: Result<Vec<KeyPair>, _> = privates.iter().map(|_| KeyPair::generate()).collect();
    Ok(Some(
        keys.context("cannot draw the masked mode's key pairs")?,
    ))
}

/// Every agent's trajectory file, created with its first row; the first write error is kept
/// (the simulation's row callback cannot fail).
struct Writers {
    dir: PathBuf,
    ids: Vec<u32>,
    files: Vec<Option<TrajectoryWriter>>,
    error: Option<dptco_formats::output::OutputError>,
}

impl Writers {
    fn new(dir: &Path, privates: &[PrivateSpec]) -> Self {
        Writers {
            dir: dir.to_path_buf(),
            ids: privates.iter().map(|p| p.id).collect(),
            files: privates.iter().map(|_| None).collect(),
            error: None,
        }
    }

    /// Appends `row` to agent `i`'s file.
    fn write(&mut self, i: usize, row: &dptco_engine::engine::Row) {
        let result = match &mut self.files[i] {
            Some(w) => w.write(row),
            None => TrajectoryWriter::create(&self.dir, self.ids[i], row).and_then(|mut w| {
                let r = w.write(row);
                self.files[i] = Some(w);
                r
            }),
        };
        if let Err(e) = result {
            self.error.get_or_insert(e);
        }
    }

    /// The first write error, if there was one.
    fn check(&mut self) -> Result<()> {
        match self.error.take() {
            Some(e) => Err(e).context("cannot write a trajectory file"),
            None => Ok(()),
        }
    }

    /// Completes every file.
    fn finish(&mut self) -> Result<()> {
        for w in self.files.iter_mut().flatten() {
            w.finish()?;
        }
        Ok(())
    }
}

/// The summary of a simulation that took `wall_seconds`, judged against every private file.
fn summarize(
    scenario: &Scenario,
    privates: &[PrivateSpec],
    sim: &Simulation,
    wall_seconds: f64,
) -> Result<Summary> {
    let outcomes: Vec<AgentOutcome> = privates
        .iter()
        .enumerate()
        .map(|(i, p)| AgentOutcome::from_rows(p.id, &sim.rows[i], sim.peak_u[i]))
        .collect();
    let mut record = RunRecord::new(
        scenario,
        RunMode::InProcess,
        sim.ticks,
        sim.rounds,
        wall_seconds,
        sim.failure.clone(),
    );
    record.accepted_steps = sim.accepted_steps as usize;
    record.rejected_steps = sim.rejected_steps as usize;
    dptco_plan::judge::summarize(scenario, privates, &outcomes, record).map_err(anyhow::Error::msg)
}
