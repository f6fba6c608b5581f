//! `coordinator run`: the clock process of a multi-process run.
//!
//! It reads the public scenario only (never a private file), creates every service of the run
//! (iceoryx2) or opens the hub session (zenoh) before the agents connect, runs the protocol's
//! clock loop (`dptco_protocol::drive::run_clock`) over that transport and writes `summary.json` with the run's public facts (`mode: "processes"`, its `protocol`, and `pace` for a run
//! paced in real time) and `clock.csv`, its log of when each tick was due, released and completed.
//! The launcher completes that summary after the run.

use crate::checkpoints::CoordinatorCheckpoints;
use crate::cli::{BadCheckpoint, BadFlags, ComputationFailed, RunArgs};
use anyhow::{Context, Result};
use dptco_cli::transport::TransportKind;
use dptco_engine::clock::Tick;
use dptco_engine::gains::Horizon;
use dptco_formats::clock_log::{self, PaceRecord};
use dptco_formats::output::{self, RunMode, RunRecord};
use dptco_formats::scenario::Scenario;
use dptco_iox::Iceoryx2;
use dptco_protocol::checkpoint::{CheckpointPlan, ClockCheckpoints};
use dptco_protocol::drive::{self, ClockOutcome, ClockPlan};
use dptco_protocol::transport::{LinkOptions, RunConfig, Transport};
use dptco_wire::protocol::Protocol;
use dptco_zenoh::Zenoh;
use std::time::{Duration, Instant};

/// The line `coordinator run` prints on stdout once every service of the run exists.
pub const SERVICES_READY: &str = "dptco-services-ready";

/// Prefix of the progress lines `coordinator run` prints on stdout:
/// `dptco-progress <ticks done> <ticks> <t> <mu>`, at most every [`PROGRESS_PERIOD`].
pub const PROGRESS: &str = "dptco-progress";

/// The line `coordinator run --resume` prints on stdout once it has completed its first tick
/// after the checkpoint (the launcher times its recovery by it).
pub const RESUMED: &str = "dptco-resumed";

/// Smallest interval between two progress lines.
const PROGRESS_PERIOD: Duration = Duration::from_millis(100);

/// Drive one run.
pub fn run(args: &RunArgs) -> Result<()> {
    // Checked here rather than by clap: its usage line would show every flag given (`--run`,
    // `--out`) as if it were required too.
    if args.transport.transport == TransportKind::Zenoh && args.listen.is_none() {
        return Err(BadFlags(
            "--transport zenoh needs --listen ENDPOINT, where the coordinator listens and the \
             agents connect (e.g. tcp/0.0.0.0:7447)"
                .into(),
        )
        .into());
    }
    let scenario = crate::cli::load_scenario(&args.scenario)?;
    crate::limits::ensure_open_files(&scenario)?;
    let spec = &scenario.spec;
    let schedule = scenario.schedule();
    let cfg = RunConfig::from_topology(&args.run, &scenario.topology, spec.dimension);
    // Started by a launcher, this joins the launcher's claim of the directory; started by
    // hand, it claims the directory for its run (the agents then join it).
    let _out = crate::output_dir::join_run(&args.out, "coordinator run", &args.run)?;

    // The masked mode adds one key service per agent; the coordinator never reads it.
    let options = LinkOptions {
        key_exchange: spec.privacy.is_masked(),
    };
    let zenoh = match args.transport.transport {
        TransportKind::Iceoryx2 => None,
        TransportKind::Zenoh => {
            let endpoint = args.listen.as_deref().unwrap_or_default();
            Some(args.transport.zenoh_link(endpoint, &spec.runtime)?)
        }
    };
    let protocol = args.protocol.or(spec.runtime.protocol).unwrap_or_default();
    tracing::info!(%protocol, "round protocol");
    let checkpoints = spec
        .runtime
        .checkpoint_every(args.checkpoint_every)
        .map(|every| {
            CoordinatorCheckpoints::new(CheckpointPlan { every }, &args.out, &args.run, &scenario)
        });
    let resume = match (&checkpoints, args.resume) {
        (_, false) => None,
        (Some(c), true) => {
            let state = c.load_global().map_err(BadCheckpoint)?;
            tracing::info!(ticks = state.ticks, "resuming from the global checkpoint");
            Some(state)
        }
        (None, true) => {
            return Err(BadFlags(
                "--resume needs checkpoints (--checkpoint-every 0 turns them off)".into(),
            )
            .into())
        }
    };
    let plan = ClockPlan {
        schedule: &schedule,
        stages: spec.schedule.scheme.stages() as u32,
        connect_timeout: Duration::from_millis(spec.runtime.connect_timeout_ms),
        stage_timeout: Duration::from_millis(spec.runtime.stage_timeout_ms),
        protocol,
        agent_ids: scenario.topology.agents(),
        pace: args.pace,
        on_late: spec.runtime.on_late,
        checkpoints: checkpoints.as_ref().map(|c| c as &dyn ClockCheckpoints),
        resume: resume.as_ref(),
    };
    if args.pace.speed().is_some() {
        // It sleeps until each tick is due: it should wake then, not a scheduler slice later.
        if let Err(e) = dptco_os::sched::wake_promptly() {
            tracing::warn!("cannot set the paced clock's scheduling: {e}");
        }
    }
    let mut progress = Progress::new(&scenario);
    let mut resumed = resume.is_some();
    let on_tick = |ticks: usize, tick: &Tick| {
        if std::mem::take(&mut resumed) {
            println!("{RESUMED} {ticks}");
        }
        progress.tick(ticks, tick)
    };
    let outcome = match zenoh {
        None => drive_over(&Iceoryx2, &cfg, &options, &plan, on_tick)?,
        Some(link) => drive_over(&Zenoh { link }, &cfg, &options, &plan, on_tick)?,
    };
    write_outputs(args, &scenario, &outcome, protocol)?;
    match outcome.failure {
        Some(f) => {
            let stopped = format!(
                "run stopped at tick {} stage {}: {}",
                f.tick, f.stage, f.message
            );
            // A fault of a process or link leaves the checkpoints for a restart; a failure
            // of the computation would recur, and says so in its exit code.
            match f.transient {
                true => Err(anyhow::anyhow!(stopped)),
                false => Err(ComputationFailed(stopped).into()),
            }
        }
        None => {
            if let Some(c) = &checkpoints {
                c.remove_all();
            }
            tracing::info!(
                ticks = outcome.ticks,
                rounds = outcome.rounds,
                wall_seconds = outcome.wall_seconds,
                us_per_round = 1e6 * outcome.wall_seconds / outcome.rounds.max(1) as f64,
                "run complete"
            );
            Ok(())
        }
    }
}

/// The progress lines of a run: on stdout ([`PROGRESS`], at most every [`PROGRESS_PERIOD`],
/// and at the last expected tick) and in the log (every tenth of the expected ticks).
struct Progress {
    horizon: Horizon,
    expected: usize,
    log_every: usize,
    last_line: Instant,
}

impl Progress {
    fn new(scenario: &Scenario) -> Self {
        let expected = scenario.expected_ticks();
        Progress {
            horizon: scenario.horizon(),
            expected,
            log_every: (expected / 10).max(1),
            last_line: Instant::now(),
        }
    }

    /// After `ticks` completed ticks, the last of them `tick`.
    fn tick(&mut self, ticks: usize, tick: &Tick) {
        let mu = self.horizon.mu(tick.t_next);
        if self.last_line.elapsed() >= PROGRESS_PERIOD || ticks == self.expected {
            println!(
                "{PROGRESS} {ticks} {} {:?} {:?}",
                self.expected, tick.t_next, mu
            );
            self.last_line = Instant::now();
        }
        if ticks.is_multiple_of(self.log_every) {
            tracing::info!(
                tick = ticks,
                of = self.expected,
                t = tick.t_next,
                mu,
                "progress"
            );
        }
    }
}

/// Writes the coordinator's `summary.json` (its public record, with `pace` for a paced run)
/// and `clock.csv`.
fn write_outputs(
    args: &RunArgs,
    scenario: &Scenario,
    outcome: &ClockOutcome,
    protocol: Protocol,
) -> Result<()> {
    let spec = &scenario.spec;
    let mut record = RunRecord::new(
        scenario,
        RunMode::Processes,
        outcome.ticks,
        outcome.rounds,
        outcome.wall_seconds,
        outcome.failure.clone(),
    );
    record.accepted_steps = outcome.accepted_steps as usize;
    record.rejected_steps = outcome.rejected_steps as usize;
    record.pace = args.pace.speed().map(|speed| {
        PaceRecord::from_timings(
            speed,
            spec.runtime.on_late,
            spec.t0,
            spec.big_t,
            &outcome.timings,
        )
    });
    clock_log::write_clock_log(&args.out, &outcome.timings)?;
    if let Some(p) = &record.pace {
        tracing::info!(
            speed = p.speed,
            max_lateness_ms = 1e3 * p.max_lateness_s,
            first_late_tick = ?p.first_late_tick,
            t_kept = p.t_kept,
            eps_kept = p.eps_kept,
            "real-time pace"
        );
    }
    record.transport = Some(match args.transport.transport {
        TransportKind::Iceoryx2 => output::TransportKind::Iceoryx2,
        TransportKind::Zenoh => output::TransportKind::Zenoh,
    });
    record.protocol = Some(protocol);
    output::write_summary(&args.out, &record)?;
    Ok(())
}

/// Creates the coordinator's end over `transport`, tells a supervising launcher that agents may
/// start, and runs the clock loop; the end is closed before this returns.
fn drive_over<T: Transport>(
    transport: &T,
    cfg: &RunConfig,
    options: &LinkOptions,
    plan: &ClockPlan<'_>,
    on_tick: impl FnMut(usize, &Tick),
) -> Result<ClockOutcome> {
    let mut link = transport
        .create_coordinator(cfg, options)
        .context("cannot create the run's services")?;
    // A launcher starts the agents now; agents started by hand may be waiting already (they
    // open the services as they appear).
    println!("{SERVICES_READY} {}", cfg.run_id);
    std::io::Write::flush(&mut std::io::stdout())?;
    tracing::info!(run = %cfg.run_id, agents = cfg.n_agents, ticks = plan.schedule.len(), stages = plan.stages, "services created; waiting for agents");
    let outcome = match drive::run_clock(&mut link, plan, on_tick, |_| {}) {
        Ok(outcome) => outcome,
        // A checkpoint that cannot be written, or is not of this run's schedule, would fail
        // a restart the same way.
        Err(e @ drive::ClockError::Checkpoint { .. }) => {
            return Err(ComputationFailed(e.to_string()).into())
        }
        Err(e) => return Err(e.into()),
    };
    drop(link);
    Ok(outcome)
}
