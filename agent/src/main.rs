//! `agent`: one DPTCO agent as its own process.
//!
//! It reads the public scenario and its own private file (no other), opens one iceoryx2 node,
//! publishes its `varpi` on its own service, reads its neighbours' services, and computes one
//! stage per clock tick with the engine. It writes its own `agent-<id>.csv`. Exit codes: 0 on
//! `Stop`, 1 on a runtime failure, 2 on bad input.

use anyhow::{Context, Result};
use clap::Parser;
use dptco_cli::{LogFormat, ScenarioArgs};
use dptco_engine::engine::{AgentEngine, EngineError, StageOutcome, TickInfo};
use dptco_formats::output::TrajectoryWriter;
use dptco_formats::scenario::Scenario;
use dptco_iox::ipc::{AgentLink, LinkOptions, RunConfig};
use dptco_privacy::masks::{self as privacy, KeyPair};
use dptco_protocol::wire::{Done, Tick, TickKind};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// One DPTCO agent process.
#[derive(Debug, Parser)]
#[command(name = "agent", version, about)]
struct Cli {
    /// The scenario and its overrides (must match the coordinator's).
    #[command(flatten)]
    scenario: ScenarioArgs,
    /// This agent's id in the topology.
    #[arg(long)]
    id: u32,
    /// Run id: names the run's iceoryx2 domain and services.
    #[arg(long, default_value = "dptco")]
    run: String,
    /// Output directory for `agent-<id>.csv`.
    #[arg(long, default_value = ".")]
    out: PathBuf,
    /// Log format on stderr (`RUST_LOG` sets the level, default `info`).
    #[arg(long, value_enum, default_value_t = LogFormat::Text)]
    log_format: LogFormat,
}

/// Status code sent to the coordinator when the engine fails.
fn status_of(e: &EngineError) -> u32 {
    match e {
        EngineError::NonFinite { .. } => 1,
        EngineError::Tracking { .. } => 2,
        _ => 3,
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    cli.log_format.init();
    let setup = match setup(&cli) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("agent {}: error: {e:#}", cli.id);
            return ExitCode::from(2);
        }
    };
    match run(&cli, setup) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("agent {}: error: {e:#}", cli.id);
            ExitCode::from(1)
        }
    }
}

/// Everything that can fail on bad input, done before touching IPC.
struct Setup {
    scenario: Scenario,
    engine: AgentEngine,
}

fn setup(cli: &Cli) -> Result<Setup> {
    let scenario = Scenario::load(&cli.scenario.scenario, &cli.scenario.overrides())?;
    let private = scenario.load_private(cli.id)?;
    let engine =
        AgentEngine::new(scenario.agent_params(&private)?).map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(Setup { scenario, engine })
}

fn tick_info(t: &Tick) -> TickInfo {
    TickInfo {
        k: t.k,
        stage: t.stage,
        t: t.t,
        t_next: t.t_next,
        s: t.s,
        h: t.h,
        mu: t.mu,
    }
}

fn run(cli: &Cli, setup: Setup) -> Result<()> {
    let Setup {
        scenario,
        mut engine,
    } = setup;
    let topo = &scenario.topology;
    let neighbours: Vec<Vec<usize>> = (0..topo.n())
        .map(|i| topo.neighbours(i).iter().map(|(j, _)| *j).collect())
        .collect();
    let cfg = RunConfig {
        run_id: cli.run.clone(),
        n_agents: topo.n(),
        dim: scenario.spec.dimension,
        neighbours,
    };
    let runtime = scenario.spec.runtime;
    let connect = Duration::from_millis(runtime.connect_timeout_ms);
    // The next tick may wait for every other agent's stage: allow the stage deadline twice.
    let tick_wait = Duration::from_millis(runtime.stage_timeout_ms) * 2;
    let stages = scenario.spec.schedule.scheme.stages() as u32;

    let masked = scenario.spec.privacy.is_masked();

    std::fs::create_dir_all(&cli.out)
        .with_context(|| format!("cannot create {}", cli.out.display()))?;
    let mut writer = TrajectoryWriter::create(&cli.out, engine.id(), engine.last_row())?;
    // In the masked mode the first row holds the masked p_i(t0): it is written at the first tick.
    let mut first_row_written = !masked;
    if first_row_written {
        writer.write(engine.last_row())?;
    }

    let options = LinkOptions {
        key_exchange: masked,
    };
    let mut link = AgentLink::open_with(&cfg, engine.index(), Instant::now() + connect, &options)
        .context("cannot join the run")?;
    // Masked mode: the public key goes out once, before this agent is ready, hence before the
    // first tick; the neighbours' keys are read when that tick arrives.
    let mut keys = if masked {
        let keys = KeyPair::generate()?;
        link.publish_key(&keys.public_key())?;
        Some(keys)
    } else {
        None
    };
    link.publish_estimate(0, 0, engine.published())?;
    link.announce_ready()?;
    tracing::info!(agent = engine.id(), neighbours = engine.neighbours().len(), run = %cli.run, masked, "connected");

    let mut inputs: Vec<Vec<f64>> =
        vec![vec![0.0; scenario.spec.dimension]; engine.neighbours().len()];
    loop {
        let tick = link
            .wait_tick(Instant::now() + tick_wait)
            .context("waiting for the clock")?;
        if let Some(pair) = keys.take() {
            if tick.kind() == Some(TickKind::Run) {
                let theirs = link.read_neighbour_keys()?;
                let neighbours: Vec<(u32, [u8; 32])> = engine
                    .neighbours()
                    .iter()
                    .zip(theirs)
                    .map(|((j, _), key)| (topo.id_of(*j).unwrap_or(u32::MAX), key))
                    .collect();
                let mask = privacy::agent_mask(
                    &pair,
                    engine.id(),
                    &neighbours,
                    scenario.spec.dimension,
                    scenario.spec.privacy.mask_scale,
                )?;
                engine
                    .mask_initial_p(&mask)
                    .map_err(|e| anyhow::anyhow!("{e}"))?;
            }
        }
        if !first_row_written {
            writer.write(engine.last_row())?;
            first_row_written = true;
        }
        if tick.kind() == Some(TickKind::Stop) {
            writer.finish()?;
            tracing::info!(
                agent = engine.id(),
                ticks = tick.k,
                "stopped by the coordinator"
            );
            return Ok(());
        }
        link.read_neighbours(tick.k, tick.stage, &mut inputs)?;
        let refs: Vec<&[f64]> = inputs.iter().map(Vec::as_slice).collect();
        match engine.stage(&tick_info(&tick), &refs) {
            Ok(StageOutcome::Continue) => {}
            Ok(StageOutcome::TickComplete(row)) => {
                writer.write(&row)?;
            }
            Err(e) => {
                let _ = writer.finish();
                link.report_done(tick.k, tick.stage, status_of(&e))?;
                anyhow::bail!(
                    "tick {} stage {}: {e}; last finite state at t = {}",
                    tick.k,
                    tick.stage,
                    engine.last_row().t
                );
            }
        }
        let (next_k, next_stage) = if tick.stage + 1 < stages {
            (tick.k, tick.stage + 1)
        } else {
            (tick.k + 1, 0)
        };
        link.publish_estimate(next_k, next_stage, engine.published())?;
        link.report_done(tick.k, tick.stage, Done::STATUS_OK)?;
    }
}
