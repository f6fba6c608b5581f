//! `agent`: one DPTCO agent as its own process.
//!
//! It reads the public scenario and its own private file (no other), builds its engine, joins
//! the run over iceoryx2 (`dptco_iox`, the default) or zenoh (`dptco_zenoh`, `--transport zenoh
//! --connect ENDPOINT`) and runs the protocol's agent loop
//! (`dptco_protocol::drive::AgentDriver`): one stage per clock round, its `varpi` published to
//! its neighbours, one row of its own `agent-<id>.csv` per tick. Every `--checkpoint-every`
//! ticks it saves its state under `OUT/checkpoints/` (`dptco_protocol::checkpoint`); with
//! `--resume` it starts from its checkpoint at the run's global checkpoint instead, its
//! trajectory cut back to it. Exit codes: 0 on `Stop`, 1 on a runtime failure (a fault a
//! restart from the checkpoint can clear), 2 on bad input (a refused output directory,
//! trajectory file or checkpoint included), 3 when a restart would fail the same way (a
//! non-finite value, a checkpoint that cannot be written).

mod delay;
mod sink;

use anyhow::{Context, Result};
use clap::Parser;
use dptco_cli::transport::{TransportArgs, TransportKind};
use dptco_cli::{LogFormat, ScenarioArgs};
use dptco_engine::engine::AgentEngine;
use dptco_formats::checkpoint::{self, Header, Process};
use dptco_formats::outdir::{Holder, OutDir};
use dptco_formats::output::TrajectoryWriter;
use dptco_formats::scenario::Scenario;
use dptco_iox::Iceoryx2;
use dptco_iox::IpcError;
use dptco_privacy::masks::KeyPair;
use dptco_protocol::checkpoint::{AgentCheckpoint, CheckpointPlan};
use dptco_protocol::drive::{AgentDriver, AgentError};
use dptco_protocol::masking::Masking;
use dptco_protocol::transport::{LinkOptions, RunConfig, Transport};
use dptco_wire::pace::Pace;
use dptco_zenoh::{Zenoh, ZenohError, ZenohLink};
use sink::{Checkpoints, FileSink};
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
    /// The transport and the run key.
    #[command(flatten)]
    transport: TransportArgs,
    /// zenoh: the coordinator's endpoint, e.g. `tcp/192.168.1.10:7447`.
    #[arg(long, value_name = "ENDPOINT", required_if_eq("transport", "zenoh"))]
    connect: Option<String>,
    /// The coordinator's pace (`asfast`, `realtime`, `realtime:SPEED`): a paced clock may
    /// leave a whole tick's spacing between two ticks, so the agent waits that much longer.
    #[arg(long, default_value = "asfast", value_name = "PACE")]
    pace: Pace,
    /// Save this agent's state every this many ticks (0: never), as the coordinator does;
    /// overrides `[runtime] checkpoint_every`.
    #[arg(long, value_name = "TICKS")]
    checkpoint_every: Option<u64>,
    /// Resume from this agent's checkpoint at the run's global checkpoint
    /// (`OUT/checkpoints/`), as the coordinator does with `coordinator run --resume`.
    #[arg(long)]
    resume: bool,
    /// Tests only: sleep this many microseconds in each stage (a run slowed on purpose).
    #[arg(long, hide = true, default_value_t = 0)]
    test_stage_delay_us: u64,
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
            ExitCode::from(exit_code(&e))
        }
    }
}

/// 3 when a restart would fail the same way (the engine failed: it would compute the same;
/// a checkpoint could not be written: a full disk stays full), 1 for any other runtime
/// failure.
fn exit_code(e: &anyhow::Error) -> u8 {
    fn recurs<E: std::error::Error>(e: Option<&AgentError<E>>) -> bool {
        matches!(
            e,
            Some(AgentError::Engine { .. } | AgentError::Checkpoint { .. })
        )
    }
    let computation = e.chain().any(|c| {
        recurs(c.downcast_ref::<AgentError<IpcError>>())
            || recurs(c.downcast_ref::<AgentError<ZenohError>>())
    });
    if computation {
        3
    } else {
        1
    }
}

/// Everything that can fail on bad input, done before touching IPC: the files, and the
/// output directory (joined to this run's claim, see `dptco_formats::outdir`) with this
/// agent's trajectory file (locked: a second agent with this id is refused), and with
/// `--resume` its checkpoint.
struct Setup {
    scenario: Scenario,
    engine: AgentEngine,
    /// Held until the process ends.
    _out: OutDir,
    sink: FileSink,
    /// `--resume`: the checkpoint to start from.
    resumed: Option<AgentCheckpoint>,
    /// The zenoh link (run key included), for `--transport zenoh`.
    zenoh: Option<ZenohLink>,
}

fn setup(cli: &Cli) -> Result<Setup> {
    let scenario = Scenario::load(&cli.scenario.scenario, &cli.scenario.overrides())?;
    let private = scenario.load_private(cli.id)?;
    let engine =
        AgentEngine::new(scenario.agent_params(&private)?).map_err(|e| anyhow::anyhow!("{e}"))?;
    let holder = Holder::this_process(format!("agent {}", cli.id), Some(&cli.run));
    let out = OutDir::join(&cli.out, &holder)?;
    let zenoh = match cli.transport.transport {
        TransportKind::Iceoryx2 => None,
        TransportKind::Zenoh => {
            let endpoint = cli.connect.as_deref().unwrap_or_default();
            Some(cli.transport.zenoh_link(endpoint, &scenario.spec.runtime)?)
        }
    };
    let dir = checkpoint::dir_of(&cli.out);
    let header = Header {
        run: cli.run.clone(),
        scenario: checkpoint::fingerprint(&scenario),
        process: Process::Agent(cli.id),
        ticks: 0,
    };
    let (writer, resumed) = if cli.resume {
        let global = checkpoint::read_global(&dir, &cli.run)?;
        let expected = Header {
            ticks: global.ticks,
            ..header.clone()
        };
        let saved: AgentCheckpoint = checkpoint::read(&dir, &expected)?;
        let writer = TrajectoryWriter::resume(&cli.out, engine.id(), saved.trajectory_len)?;
        tracing::info!(
            agent = cli.id,
            ticks = global.ticks,
            "resuming from the global checkpoint"
        );
        (writer, Some(saved))
    } else {
        let writer = TrajectoryWriter::create(&cli.out, engine.id(), engine.last_row())?;
        (writer, None)
    };
    let every = scenario.spec.runtime.checkpoint_every(cli.checkpoint_every);
    let checkpoints = every.map(|_| Checkpoints {
        dir,
        header,
        previous: resumed.as_ref().map(|r| r.state.ticks),
    });
    Ok(Setup {
        scenario,
        engine,
        _out: out,
        sink: FileSink {
            writer,
            checkpoints,
        },
        resumed,
        zenoh,
    })
}

fn run(cli: &Cli, mut setup: Setup) -> Result<()> {
    match setup.zenoh.take() {
        None => run_over(&Iceoryx2, cli, setup),
        Some(link) => run_over(&Zenoh { link }, cli, setup),
    }
}

fn run_over<T: Transport>(transport: &T, cli: &Cli, setup: Setup) -> Result<()> {
    let Setup {
        scenario,
        engine,
        _out,
        mut sink,
        resumed,
        zenoh: _,
    } = setup;
    let spec = &scenario.spec;
    let cfg = RunConfig::from_topology(&cli.run, &scenario.topology, spec.dimension);
    let masked = spec.privacy.is_masked();
    let options = LinkOptions {
        key_exchange: masked,
    };
    let connect = Duration::from_millis(spec.runtime.connect_timeout_ms);
    // Masked mode: the key pair comes from the operating system's random source, here at the
    // edge (or, resumed before the mask was applied, from the checkpoint); the driver
    // publishes the public key before this agent is ready.
    let keys = match &resumed {
        Some(saved) => saved.state.mask_secret.map(KeyPair::from_secret_bytes),
        None if masked => Some(KeyPair::generate()?),
        None => None,
    };
    let masking = keys.map(|keys| Masking::for_agent(&scenario, engine.index(), keys));
    let index = engine.index();
    let id = engine.id();
    let neighbours = engine.neighbours().len();
    let mut driver = AgentDriver::for_scenario(engine, &scenario, cli.pace, masking);
    if let Some(every) = spec.runtime.checkpoint_every(cli.checkpoint_every) {
        driver = driver.with_checkpoints(CheckpointPlan { every });
    }
    if let Some(saved) = resumed {
        driver
            .restore(saved.state)
            .map_err(|e| anyhow::anyhow!("cannot resume from the checkpoint: {e}"))?;
    }
    let port = transport
        .open_agent(&cfg, index, Instant::now() + connect, &options)
        .context("cannot join the run")?;
    let mut port = delay::Delayed {
        port,
        delay: Duration::from_micros(cli.test_stage_delay_us),
    };
    tracing::info!(agent = id, neighbours, run = %cli.run, masked, transport = ?cli.transport.transport, "connected");

    let outcome = driver.run(&mut port, &mut sink);
    match outcome {
        Ok(ticks) => {
            sink.writer.finish()?;
            if let Some(c) = &sink.checkpoints {
                c.remove_all();
            }
            tracing::info!(agent = id, ticks, "stopped by the coordinator");
            Ok(())
        }
        Err(e) => {
            // Every completed row is kept; the error says where the agent stopped.
            let _ = sink.writer.finish();
            Err(e.into())
        }
    }
}
