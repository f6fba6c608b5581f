//! `coordinator run`: the clock process of a multi-process run.
//!
//! It reads the public scenario only (never a private file), creates every service of the run
//! before the agents connect, drives the lockstep rounds and writes `summary.json` with the
//! run's public facts (`mode: "processes"`). The launcher completes that summary after the run.

use crate::cli::RunArgs;
use anyhow::{Context, Result};
use dptco_formats::output::{self, Failure, RunRecord};
use dptco_formats::scenario::Scenario;
use dptco_iox::ipc::{CoordinatorLink, LinkOptions, RoundError, RunConfig};
use dptco_protocol::simulate::tick_info;
use dptco_protocol::wire::{Tick, TickKind};
use std::time::{Duration, Instant};

/// The line `coordinator run` prints on stdout once every service of the run exists.
pub const SERVICES_READY: &str = "dptco-services-ready";

/// Prefix of the progress lines `coordinator run` prints on stdout:
/// `dptco-progress <ticks done> <ticks> <t> <mu>`, at most every [`PROGRESS_PERIOD`].
pub const PROGRESS: &str = "dptco-progress";

/// Smallest interval between two progress lines.
const PROGRESS_PERIOD: Duration = Duration::from_millis(100);

/// Drive one run.
pub fn run(args: &RunArgs) -> Result<()> {
    let scenario = Scenario::load(&args.scenario.scenario, &args.scenario.overrides())?;
    crate::limits::ensure_open_files(&scenario)?;
    let topo = &scenario.topology;
    let schedule = scenario.schedule();
    let stages = scenario.spec.schedule.scheme.stages() as u32;
    let neighbours: Vec<Vec<usize>> = (0..topo.n())
        .map(|i| topo.neighbours(i).iter().map(|(j, _)| *j).collect())
        .collect();
    let cfg = RunConfig {
        run_id: args.run.clone(),
        n_agents: topo.n(),
        dim: scenario.spec.dimension,
        neighbours,
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let id_of = |index: usize| topo.id_of(index).unwrap_or(u32::MAX);

    // The masked mode adds one key service per agent; the coordinator never reads it.
    let options = LinkOptions {
        key_exchange: scenario.spec.privacy.is_masked(),
    };
    let mut link =
        CoordinatorLink::create_with(&cfg, &options).context("cannot create the run's services")?;
    // Tell a supervising launcher that agents may start now (they only open services).
    println!("{SERVICES_READY} {}", args.run);
    std::io::Write::flush(&mut std::io::stdout())?;
    tracing::info!(run = %args.run, agents = topo.n(), ticks = schedule.len(), stages, t_end = scenario.t_end(), "services created; waiting for agents");
    let connect = Duration::from_millis(scenario.spec.runtime.connect_timeout_ms);
    let stage_timeout = Duration::from_millis(scenario.spec.runtime.stage_timeout_ms);
    if let Err(e) = link.wait_all_ready(Instant::now() + connect) {
        let _ = link.abort();
        return Err(anyhow::anyhow!("{}", describe(&e, &id_of))).context("agents did not connect");
    }
    tracing::info!("all agents connected");

    let started = Instant::now();
    let (mut ticks, mut rounds) = (0usize, 0usize);
    let mut failure = None;
    let progress_every = (schedule.len() / 10).max(1);
    let mut last_progress = Instant::now();
    'run: for k in 0..schedule.len() {
        for stage in 0..stages {
            let info = tick_info(&schedule, k, stage);
            let tick = Tick {
                kind: TickKind::Run as u32,
                stage,
                k: info.k,
                t: info.t,
                t_next: info.t_next,
                s: info.s,
                h: info.h,
                mu: info.mu,
            };
            link.broadcast(&tick)?;
            if let Err(e) = link.wait_round(info.k, stage, Instant::now() + stage_timeout) {
                let message = describe(&e, &id_of);
                tracing::error!(tick = k, stage, "{message}; stopping the run for everyone");
                failure = Some(Failure {
                    agent: failed_agent(&e).map(id_of).unwrap_or(u32::MAX),
                    tick: info.k,
                    stage,
                    message,
                });
                break 'run;
            }
            rounds += 1;
        }
        ticks += 1;
        if last_progress.elapsed() >= PROGRESS_PERIOD || ticks == schedule.len() {
            let tt = &schedule.ticks[k];
            println!(
                "{PROGRESS} {ticks} {} {:?} {:?}",
                schedule.len(),
                tt.t_next,
                scenario.horizon().mu(tt.t_next)
            );
            last_progress = Instant::now();
        }
        if ticks % progress_every == 0 {
            let tt = &schedule.ticks[k];
            tracing::info!(
                tick = ticks,
                of = schedule.len(),
                t = tt.t_next,
                mu = scenario.horizon().mu(tt.t_next),
                "progress"
            );
        }
    }
    let wall_seconds = started.elapsed().as_secs_f64();
    if failure.is_some() {
        let _ = link.abort();
    } else {
        link.stop()?;
    }
    let record = RunRecord::new(
        &scenario,
        "processes",
        ticks,
        rounds,
        wall_seconds,
        failure.clone(),
    );
    output::write_summary(&args.out, &record)?;
    drop(link);
    match failure {
        Some(f) => anyhow::bail!(
            "run stopped at tick {} stage {}: {}",
            f.tick,
            f.stage,
            f.message
        ),
        None => {
            tracing::info!(
                ticks,
                rounds,
                wall_seconds,
                us_per_round = 1e6 * wall_seconds / rounds.max(1) as f64,
                "run complete"
            );
            Ok(())
        }
    }
}

/// The agent index a round error names, if any.
fn failed_agent(e: &RoundError) -> Option<usize> {
    match e {
        RoundError::Dead { agent } | RoundError::Reported { agent, .. } => Some(*agent),
        RoundError::Timeout { agents } => agents.first().copied(),
        RoundError::Ipc(_) => None,
    }
}

/// A message that names agents by their ids.
fn describe(e: &RoundError, id_of: &dyn Fn(usize) -> u32) -> String {
    match e {
        RoundError::Dead { agent } => format!("agent {} died (its process is gone)", id_of(*agent)),
        RoundError::Timeout { agents } => {
            let ids: Vec<String> = agents.iter().map(|a| id_of(*a).to_string()).collect();
            format!("agent {} missed the stage deadline", ids.join(", "))
        }
        RoundError::Reported { agent, status } => {
            let what = match status {
                1 => "a non-finite state",
                2 => "a local integration failure",
                _ => "an error",
            };
            format!("agent {} reported {what} (status {status})", id_of(*agent))
        }
        RoundError::Ipc(e) => format!("transport failure: {e}"),
    }
}
