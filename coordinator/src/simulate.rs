//! `coordinator simulate`: the in-process simulator. Like `launch`, it claims its output
//! directory first (`crate::output_dir`). Besides the trajectories and `summary.json` it
//! writes `clock.csv`, the wall time of every tick (`release_s` the end of the previous tick,
//! `done_s` the moment every agent completed this one; no pace columns).

use crate::cli::SimulateArgs;
use anyhow::{Context, Result};
use dptco_formats::clock_log;
use dptco_formats::output::{self, AgentOutcome, RunMode, RunRecord, TrajectoryWriter};
use dptco_formats::scenario::Scenario;
use dptco_privacy::masks::KeyPair;
use dptco_protocol::simulate;
use dptco_wire::pace::TickTiming;
use std::time::Instant;

/// Run the scenario in this process and write the output directory.
pub fn run(args: &SimulateArgs) -> Result<()> {
    let scenario = Scenario::load(&args.scenario.scenario, &args.scenario.overrides())?;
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
    let mut writers: Vec<Option<TrajectoryWriter>> = (0..privates.len()).map(|_| None).collect();
    let mut io_error = None;
    // Masked mode: every agent's key pair from the operating system's random source.
    let keys = if scenario.spec.privacy.is_masked() {
        let keys: Result<Vec<KeyPair>, _> = privates.iter().map(|_| KeyPair::generate()).collect();
        Some(keys.context("cannot draw the masked mode's key pairs")?)
    } else {
        None
    };
    // The wall time of every tick, from the end of the previous one (the start for the
    // first) to the moment every agent has completed it: the mathematics alone, `clock.csv`.
    let schedule = scenario.schedule();
    let mut timings: Vec<TickTiming> = Vec::with_capacity(schedule.len());
    let mut previous_done = 0.0;
    let after_tick = |_: &[&dptco_engine::engine::AgentEngine]| {
        let done_s = started.elapsed().as_secs_f64();
        if let Some(tick) = schedule.ticks.get(timings.len()) {
            timings.push(TickTiming {
                k: tick.k,
                t: tick.t,
                t_next: tick.t_next,
                due_s: None,
                release_s: previous_done,
                done_s,
                lateness_s: None,
            });
        }
        previous_done = done_s;
    };
    let (sim, _) = simulate::run_observed(
        &scenario,
        &privates,
        keys,
        |i, row| {
            let id = privates[i].id;
            let result = match &mut writers[i] {
                Some(w) => w.write(row),
                None => TrajectoryWriter::create(&args.out, id, row).and_then(|mut w| {
                    let r = w.write(row);
                    writers[i] = Some(w);
                    r
                }),
            };
            if let Err(e) = result {
                io_error.get_or_insert(e);
            }
        },
        after_tick,
    )?;
    if let Some(e) = io_error {
        return Err(e).context("cannot write a trajectory file");
    }
    clock_log::write_clock_log(&args.out, &timings)?;
    for w in writers.iter_mut().flatten() {
        w.finish()?;
    }
    let wall_seconds = started.elapsed().as_secs_f64();
    let outcomes: Vec<AgentOutcome> = privates
        .iter()
        .enumerate()
        .map(|(i, p)| AgentOutcome::from_rows(p.id, &sim.rows[i], sim.peak_u[i]))
        .collect();
    let failure = sim.failure.clone();
    let mut record = RunRecord::new(
        &scenario,
        RunMode::InProcess,
        sim.ticks,
        sim.rounds,
        wall_seconds,
        failure,
    );
    record.accepted_steps = sim.accepted_steps as usize;
    record.rejected_steps = sim.rejected_steps as usize;
    let summary = dptco_plan::judge::summarize(&scenario, &privates, &outcomes, record)
        .map_err(anyhow::Error::msg)?;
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
