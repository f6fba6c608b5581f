//! `coordinator launch`: start the coordinator and the N agents as separate processes,
//! forward their logs with a prefix, show progress, stop everything on Ctrl-C or on the first
//! failure, clean the run's shared memory, then analyse the outputs into `summary.json`.
//!
//! Before starting any process it validates every input file (public and private), so bad
//! input costs no process and leaves nothing behind, and it claims the output directory
//! (`crate::output_dir`): a directory in use by another run, or holding an earlier run's
//! results without `--force`, is refused. The coordinator process itself never reads a
//! private file.
//!
//! The pre-flight also refuses a generator step outside the scheme's stability region
//! (`dptco_plan::stability`), and before the run is created the launcher removes the
//! leftovers of dead runs (`crate::clean`). Under `--placement auto` it then runs the handoff
//! probe (`dptco_os::probe`) and places the processes by `dptco_os::placement::auto_choice`;
//! the choice is logged and, after the run, recorded in `summary.json` (`placement`).
//!
//! The processes themselves are supervised by `dptco_launch`: this module prepares their
//! commands (arguments, environment, cores and scheduling), says which lines of theirs are
//! control lines (services ready, recorder attached, progress), and turns the outcome into
//! the launcher's messages.

use crate::analysis;
use crate::cli::{BadFlags, LaunchArgs};
use crate::clock::{PROGRESS, RESUMED, SERVICES_READY};
use crate::record::RECORDER_ATTACHED;
use crate::recovery::{Moments, Next, Recovery};
use anyhow::{anyhow, bail, Context, Result};
use dptco_cli::transport::TransportKind;
use dptco_cli::LogFormat;
use dptco_formats::output::{self, PlacementRecord, RunRecord};
use dptco_formats::scenario::Scenario;
use dptco_launch::{ChildSpec, Output, StopPolicy, SuperviseError, Supervisor};
use dptco_os::placement::{self, Placement};
use dptco_os::probe;
use dptco_os::sched::{self, Scheduling};
use dptco_protocol::transport::validate_run_id;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How long the other processes get to exit by themselves after the first failure (they see
/// the coordinator's abort, or its death); then they are killed.
const GRACE: Duration = Duration::from_secs(3);

/// Restarts allowed by default (`--restarts`).
const DEFAULT_RESTARTS: u32 = 3;

/// Launch a run and report its results.
pub fn run(args: &LaunchArgs, log_format: LogFormat) -> Result<()> {
    let scenario = crate::cli::load_scenario(&args.scenario)?;
    let restarts = restarts_of(args)?;
    preflight(args, &scenario)?;
    let run_id = args.run.clone().unwrap_or_else(default_run_id);
    validate_run_id(&run_id)?;
    let network = NetworkRun::prepare(args)?;
    // The processes of the run inherit this process's open-file limit.
    crate::limits::ensure_open_files(&scenario)?;
    let agent_bin = agent_binary()?;
    // The output directory is this run's alone, until its last process has exited.
    let out_dir = crate::output_dir::claim_for_new_run(
        &args.out,
        "coordinator launch",
        Some(&run_id),
        args.force,
    )?;
    out_dir.share_with_children()?;
    // Leftovers of runs whose processes are all gone (a launcher killed with SIGKILL).
    crate::clean::before_launch();
    let console = Console::new(
        args.quiet,
        scenario.expected_ticks() as u64,
        log_format == LogFormat::Json,
    );
    let placed = Placed::choose(args, scenario.topology.n(), network.is_some())?;
    let launch = Launch {
        args,
        scenario: &scenario,
        run_id: &run_id,
        log_format,
        network: network.as_ref(),
        console: console.clone(),
        checkpoint_every: checkpoint_every_of(args, &scenario, restarts),
    };
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let mut recovery = Recovery::new(restarts);
    let mut resume = false;
    let supervised = loop {
        let children = launch.children(&placed, &agent_bin, resume)?;
        let result = runtime.block_on(launch.supervise(children, recovery.enabled()));
        let (fault, resumed) = console.moments.take();
        if let Some(at) = resumed {
            recovery.resumed(at);
        }
        let Err(e) = result else { break Ok(()) };
        if !recovery.enabled() {
            break Err(launch.failure(e));
        }
        let seen = fault.unwrap_or_else(Instant::now);
        let progress = console.done.load(Ordering::Relaxed);
        match recovery.after_failure(&e, &args.out, &run_id, &scenario, seen, progress) {
            Next::Resume => {
                if let Err(why) = dptco_iox::cleanup_run(&run_id) {
                    tracing::warn!("cleanup of run {run_id} before its restart failed: {why}");
                }
                resume = true;
            }
            Next::Stop(why) => {
                let e = launch.failure(e);
                break Err(match why {
                    Some(why) => e.context(format!("the run cannot recover: {why}")),
                    None => e,
                });
            }
        }
    };
    console.finish();
    after_run(args, &scenario, &run_id, &placed);
    if !recovery.records.is_empty() {
        recovery.record_in(&args.out);
    }
    match supervised {
        Err(e) => Err(complete_failed(args, &scenario, e)),
        Ok(()) => report(args, &scenario),
    }
}

/// `--restarts`, resolved: the flag, or the default (none with `--record` or
/// `--no-preflight`, which refuse an explicit count).
fn restarts_of(args: &LaunchArgs) -> Result<u32> {
    let without = if args.record {
        Some("--record (a recording cannot yet be rolled back to a checkpoint)")
    } else if args.no_preflight {
        Some("--no-preflight (only a pre-flight that read every private file tells a fault from bad input)")
    } else {
        None
    };
    match (args.restarts, without) {
        (Some(n), Some(why)) if n > 0 => Err(BadFlags(format!(
            "--restarts {n} cannot be combined with {why}; use --restarts 0"
        ))
        .into()),
        (Some(n), _) => Ok(n),
        (None, Some(why)) => {
            tracing::info!("restarts are off with {why}");
            Ok(0)
        }
        (None, None) => Ok(DEFAULT_RESTARTS),
    }
}

/// The checkpoint spacing every child gets: `--checkpoint-every`, else none without
/// restarts, else the scenario's (or the default).
fn checkpoint_every_of(args: &LaunchArgs, scenario: &Scenario, restarts: u32) -> u64 {
    match (args.checkpoint_every, restarts) {
        (Some(every), _) => every,
        (None, 0) => 0,
        (None, _) => scenario.spec.runtime.checkpoint_every(None).unwrap_or(0),
    }
}

/// Every private file must be valid before any process starts, unless this machine is not to
/// read them (then each agent checks its own).
fn preflight(args: &LaunchArgs, scenario: &Scenario) -> Result<()> {
    if args.no_preflight {
        tracing::info!("--no-preflight: no private file is read here; each agent checks its own");
        return Ok(());
    }
    let privates = scenario.load_all_private()?;
    // A step outside the scheme's stability region would fail mid-run instead.
    dptco_plan::stability::check_step(scenario, &privates)?;
    // The predicted generator error at t_end, with a warning if it is poor.
    crate::plan::preflight(scenario, &privates);
    Ok(())
}

/// Once every process of the run has exited: removes what is left of the run's iceoryx2
/// domain and its checkpoints (private state that a run which has ended needs no more),
/// records the placement and cuts the zero tail of a killed agent's trajectory.
fn after_run(args: &LaunchArgs, scenario: &Scenario, run_id: &str, placed: &Placed) {
    if let Err(e) = dptco_iox::cleanup_run(run_id) {
        tracing::warn!("cleanup of run {run_id} failed: {e}");
    }
    let checkpoints = dptco_formats::checkpoint::dir_of(&args.out);
    match std::fs::remove_dir_all(&checkpoints) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => tracing::warn!("cannot remove {}: {e}", checkpoints.display()),
    }
    placed.record_in(&args.out);
    for &id in scenario.topology.agents() {
        let path = args.out.join(output::csv_name(id));
        match output::trim_zero_tail(&path) {
            Ok(true) => tracing::info!("trimmed the unfinished end of {}", path.display()),
            Ok(false) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => tracing::warn!("cannot check a trajectory: {e}"),
        }
    }
}

/// Completes the summary of a failed run as far as the trajectories go (it records the
/// failing agent, the tick, and every agent's last finite state), and returns the run's error
/// with the coordinator's account of it.
fn complete_failed(args: &LaunchArgs, scenario: &Scenario, e: anyhow::Error) -> anyhow::Error {
    let record = RunRecord::read(&args.out.join("summary.json")).ok();
    if record.is_some() && !args.no_preflight {
        if let Err(why) = analysis::complete_summary(scenario, &args.out) {
            tracing::warn!("could not complete the summary of the failed run: {why:#}");
        }
    }
    match record.and_then(|r| r.failure) {
        Some(f) => anyhow!("{e:#}; the coordinator reports: {}", f.message),
        None => e,
    }
}

/// The results of a successful run: the analysis into `summary.json` and its table.
fn report(args: &LaunchArgs, scenario: &Scenario) -> Result<()> {
    if args.no_preflight {
        if !args.quiet {
            println!(
                "summary.json holds the coordinator's public record; complete it with `coordinator summarize` where every private file is available"
            );
            println!("outputs: {}", args.out.display());
        }
        return Ok(());
    }
    let summary = analysis::complete_summary(scenario, &args.out)?;
    if !args.quiet {
        print!("{}", analysis::table(&summary));
        println!("outputs: {}", args.out.display());
    }
    Ok(())
}

/// Where the processes of a launch run: the cores, the placement, and its record for
/// `summary.json`.
struct Placed {
    /// The resolved placement.
    placement: Placement,
    /// The run's cores ([`placement::run_cpus`]).
    cpus: Vec<usize>,
    /// What `summary.json` records of it.
    record: PlacementRecord,
}

impl Placed {
    /// Resolves `--placement`: `auto` over iceoryx2 on two cores or more from a handoff
    /// probe (a few milliseconds, logged); over zenoh, whose processes are multi-threaded,
    /// without one.
    fn choose(args: &LaunchArgs, agents: usize, network: bool) -> Result<Placed> {
        let cpus = sched::run_cpus().context("cannot read this process's cpu affinity")?;
        let requested = args.placement;
        let probe = if requested == Placement::Auto && !network {
            probe::measure(&cpus, args.scheduling).context("the handoff probe failed")?
        } else {
            None
        };
        let resolved = if network {
            requested.resolve_multi_threaded(agents)
        } else {
            requested.resolve_probed(agents, probe.as_ref())
        };
        match &probe {
            Some(p) => tracing::info!(
                same_core_us = format!("{:.2}", p.same_core_us),
                cross_core_us = format!("{:.2}", p.cross_core_us),
                agents,
                one_core_round_us = placement::predicted_round_us(Placement::OneCore, agents, p)
                    .map(|us| format!("{us:.1}")),
                spread_round_us = placement::predicted_round_us(Placement::Spread, agents, p)
                    .map(|us| format!("{us:.1}")),
                "placement auto: handoff probe, {resolved} chosen"
            ),
            None => tracing::info!(agents, "placement {requested}: {resolved}"),
        }
        Ok(Placed {
            placement: resolved,
            cpus,
            record: PlacementRecord {
                requested,
                resolved,
                probe_same_core_us: probe.map(|p| p.same_core_us),
                probe_cross_core_us: probe.map(|p| p.cross_core_us),
            },
        })
    }

    /// Adds the placement to the run's `summary.json`, if the coordinator wrote one.
    fn record_in(&self, out: &Path) {
        let path = out.join(output::SUMMARY_FILE);
        let Ok(mut record) = RunRecord::read(&path) else {
            return;
        };
        record.placement = Some(self.record.clone());
        if let Err(e) = output::write_summary(out, &record) {
            tracing::warn!("cannot record the placement in {}: {e}", path.display());
        }
    }
}

/// What a launch over zenoh adds: the hub's endpoint and how the run key reaches the
/// processes. The launcher itself never opens a zenoh session (zenoh runs its own tokio
/// runtimes, which may not start inside the launcher's).
struct NetworkRun {
    /// Where the coordinator listens.
    listen: String,
    /// Where the agents connect.
    connect: String,
    /// The run key for the children's environment, when no `--run-key` file was given.
    key_env: Option<String>,
}

impl NetworkRun {
    /// `None` for iceoryx2. Refuses what a zenoh run cannot do.
    fn prepare(args: &LaunchArgs) -> Result<Option<NetworkRun>> {
        if args.transport.transport != TransportKind::Zenoh {
            if args.listen.is_some() {
                return Err(BadFlags("--listen is for --transport zenoh".into()).into());
            }
            return Ok(None);
        }
        if args.record {
            return Err(BadFlags(
                "--record observes the iceoryx2 services of a run; it is not available with --transport zenoh".into(),
            )
            .into());
        }
        let listen = match &args.listen {
            Some(endpoint) => endpoint.clone(),
            None => format!("tcp/127.0.0.1:{}", free_loopback_port()?),
        };
        let connect = listen.replace("/0.0.0.0:", "/127.0.0.1:");
        let key_env = match &args.transport.run_key {
            // Checked here so that a bad file costs no process.
            Some(file) => {
                dptco_zenoh::run_key::read(file)?;
                None
            }
            None => Some(dptco_zenoh::run_key::generate()?.to_hex()),
        };
        Ok(Some(NetworkRun {
            listen,
            connect,
            key_env,
        }))
    }
}

/// A TCP port on 127.0.0.1 that was free a moment ago (the operating system's choice).
fn free_loopback_port() -> Result<u16> {
    let socket = std::net::TcpListener::bind(("127.0.0.1", 0))
        .context("cannot find a free port on 127.0.0.1")?;
    Ok(socket.local_addr()?.port())
}

fn default_run_id() -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    format!("r{}-{:x}", std::process::id(), nanos)
}

/// The `agent` binary next to this one (or `$DPTCO_AGENT_BIN`).
fn agent_binary() -> Result<PathBuf> {
    if let Some(p) = std::env::var_os("DPTCO_AGENT_BIN") {
        return Ok(PathBuf::from(p));
    }
    let me = std::env::current_exe().context("cannot locate this executable")?;
    let agent = me.with_file_name(format!("agent{}", std::env::consts::EXE_SUFFIX));
    if !agent.exists() {
        bail!(
            "agent binary not found at {} (build the workspace, or set DPTCO_AGENT_BIN)",
            agent.display()
        );
    }
    Ok(agent)
}

/// Where forwarded lines and the progress bar go. The bar shows only on a terminal and
/// without `--quiet`.
#[derive(Clone)]
struct Console {
    bar: ProgressBar,
    json: bool,
    /// Ticks done, as the coordinator's last progress line said.
    done: Arc<AtomicU64>,
    /// When a fault was seen and when a resumed run completed its first tick.
    moments: Moments,
}

impl Console {
    fn new(quiet: bool, ticks: u64, json: bool) -> Self {
        let target = if quiet {
            ProgressDrawTarget::hidden()
        } else {
            ProgressDrawTarget::stderr()
        };
        let bar = ProgressBar::with_draw_target(Some(ticks), target);
        bar.set_style(
            ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {pos}/{len} ticks, {per_sec}  {msg}",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        Console {
            bar,
            json,
            done: Arc::new(AtomicU64::new(0)),
            moments: Moments::default(),
        }
    }

    /// A child's line, labelled: `[label] line` for text; for JSON logs one JSON object
    /// `{"process": label, "log": <the child's object or its text>}` per line.
    fn forwarded(&self, label: &str, line: &str) {
        if self.json {
            let log = serde_json::from_str::<serde_json::Value>(line)
                .unwrap_or_else(|_| serde_json::Value::String(line.to_string()));
            self.line(&serde_json::json!({ "process": label, "log": log }).to_string());
        } else {
            self.line(&format!("[{label}] {line}"));
        }
    }

    /// Print a line above the bar (or plainly when the bar is hidden).
    fn line(&self, text: &str) {
        if self.bar.is_hidden() {
            eprintln!("{text}");
        } else {
            self.bar.println(text);
        }
    }

    /// Update from a progress line `dptco-progress <done> <total> <t> <mu>`.
    fn progress(&self, line: &str, big_t: f64, t0: f64) {
        let fields: Vec<&str> = line.split_whitespace().skip(1).collect();
        if let [done, _total, t, mu] = fields[..] {
            if let (Ok(done), Ok(t), Ok(mu)) =
                (done.parse::<u64>(), t.parse::<f64>(), mu.parse::<f64>())
            {
                self.done.store(done, Ordering::Relaxed);
                self.bar.set_position(done);
                self.bar
                    .set_message(format!("t/T = {:.6}  mu = {mu:.4e}", (t - t0) / big_t));
            }
        }
    }

    fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

impl Output for Console {
    fn child_line(&self, child: &str, line: &str) {
        self.forwarded(child, line);
    }

    fn notice(&self, text: &str) {
        self.line(text);
    }

    fn exited(&self, _child: &str, exit: &dptco_launch::Exit) {
        if !exit.success() {
            self.moments.fault();
        }
    }
}

/// Whether a child takes part in the rounds or only watches them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    /// The coordinator and the agents.
    Round,
    /// The recorder.
    Observer,
}

/// Where each child runs: the cores of the run, and how many round processes were placed so
/// far (the slot of the next).
struct Slots<'a> {
    placed: &'a Placed,
    scheduling: Scheduling,
    next: usize,
}

impl Slots<'_> {
    /// Places `command` for `label`: a [`Role::Round`] child gets the core of the next
    /// placement slot and the run's scheduling policy; a [`Role::Observer`] (the recorder)
    /// takes no slot and runs under the normal policy on [`placement::observer_cpus`], so
    /// that it keeps up with the run.
    fn place(&mut self, command: &mut Command, label: &str, role: Role) -> Result<()> {
        let placed = self.placed;
        let (cpus, scheduling) = match role {
            Role::Round => {
                let slot = self.next;
                self.next += 1;
                let cpu = placed.placement.cpu_for(&placed.cpus, slot);
                (cpu.into_iter().collect(), self.scheduling)
            }
            Role::Observer => (
                placement::observer_cpus(placed.placement, &placed.cpus),
                Scheduling::Normal,
            ),
        };
        sched::prepare_command(command, &cpus, Some(scheduling))
            .with_context(|| format!("cannot place {label} (cpus {cpus:?}, {scheduling})"))
    }
}

/// The pieces of a launch decided in [`run`] before the runtime starts.
struct Launch<'a> {
    args: &'a LaunchArgs,
    scenario: &'a Scenario,
    run_id: &'a str,
    log_format: LogFormat,
    network: Option<&'a NetworkRun>,
    console: Console,
    /// The checkpoint spacing every child gets (0: none).
    checkpoint_every: u64,
}

impl Launch<'_> {
    /// The arguments every child gets (scenario, run, output, logs, transport, pace), then
    /// `extra`.
    fn common_args(&self, extra: Vec<OsString>) -> Vec<OsString> {
        let args = self.args;
        let mut a = args.scenario.to_args();
        a.extend(["--run".into(), self.run_id.into()]);
        a.extend(["--out".into(), args.out.clone().into()]);
        a.extend(self.log_format.to_args());
        a.extend(args.transport.to_args());
        a.extend(["--pace".into(), args.pace.to_string().into()]);
        a.extend(extra);
        a
    }

    /// The checkpoint flags of a round process: its spacing, and `--resume` after a fault.
    fn checkpoint_args(&self, resume: bool) -> Vec<OsString> {
        let mut a: Vec<OsString> = vec![
            "--checkpoint-every".into(),
            self.checkpoint_every.to_string().into(),
        ];
        if resume {
            a.push("--resume".into());
        }
        a
    }

    /// `coordinator run ...`, with `--listen` over zenoh. The coordinator decides the
    /// protocol; the agents follow the ticks it sends.
    fn coordinator_args(&self, resume: bool) -> Vec<OsString> {
        let mut a: Vec<OsString> = vec!["run".into()];
        a.extend(self.common_args(match self.network {
            Some(n) => vec!["--listen".into(), n.listen.clone().into()],
            None => vec![],
        }));
        if let Some(protocol) = self.args.protocol {
            a.extend(["--protocol".into(), protocol.to_string().into()]);
        }
        a.extend(self.checkpoint_args(resume));
        a
    }

    /// `coordinator record ...`.
    fn recorder_args(&self) -> Vec<OsString> {
        let mut a: Vec<OsString> = vec!["record".into()];
        a.extend(self.common_args(vec![]));
        a
    }

    /// `agent ... --id ID`, with `--connect` over zenoh and the test-only stage delay.
    fn agent_args(&self, id: u32, resume: bool) -> Vec<OsString> {
        let mut extra: Vec<OsString> = vec!["--id".into(), id.to_string().into()];
        extra.extend(self.checkpoint_args(resume));
        if let Some(n) = self.network {
            extra.extend(["--connect".into(), n.connect.clone().into()]);
        }
        if self.args.test_stage_delay_us != 0 {
            let us = self.args.test_stage_delay_us.to_string();
            extra.extend(["--test-stage-delay-us".into(), us.into()]);
        }
        self.common_args(extra)
    }

    /// The command of child `label`: `program` with `args`, the run key in its environment
    /// (zenoh without `--run-key`), placed as `role` says.
    fn command(
        &self,
        slots: &mut Slots<'_>,
        (label, role): (&str, Role),
        program: &Path,
        args: Vec<OsString>,
    ) -> Result<Command> {
        let mut command = Command::new(program);
        command.args(args);
        if let Some(key) = self.network.and_then(|n| n.key_env.as_ref()) {
            command.env(dptco_zenoh::run_key::RUN_KEY_ENV, key);
        }
        slots.place(&mut command, label, role)?;
        Ok(command)
    }

    /// The children in the order they start: the coordinator (agents start once it has
    /// created every service of the run), the recorder with `--record` (it attaches to every
    /// service before any sample is sent), then the agents. Each command is placed here,
    /// before any starts.
    fn children(&self, placed: &Placed, agent_bin: &Path, resume: bool) -> Result<Vec<ChildSpec>> {
        let me = std::env::current_exe().context("cannot locate this executable")?;
        let mut slots = Slots {
            placed,
            scheduling: self.args.scheduling,
            next: 0,
        };
        let coordinator = ("coordinator", Role::Round);
        let args = self.coordinator_args(resume);
        let command = self.command(&mut slots, coordinator, &me, args)?;
        let mut children = vec![self
            .announced("coordinator", command)
            .ready_line(SERVICES_READY, "creating the run's services")];
        if self.args.record {
            let recorder = ("recorder", Role::Observer);
            let command = self.command(&mut slots, recorder, &me, self.recorder_args())?;
            children.push(
                self.announced("recorder", command)
                    .ready_line(RECORDER_ATTACHED, "attaching to the run"),
            );
        }
        for &id in self.scenario.topology.agents() {
            let label = format!("agent {id}");
            let agent = (label.as_str(), Role::Round);
            let args = self.agent_args(id, resume);
            let command = self.command(&mut slots, agent, agent_bin, args)?;
            children.push(ChildSpec::new(label, command));
        }
        Ok(children)
    }

    /// Child `label` of this executable, whose progress lines move the bar instead of being
    /// forwarded.
    fn announced(&self, label: &str, command: Command) -> ChildSpec {
        let console = self.console.clone();
        let horizon = (self.scenario.spec.big_t, self.scenario.spec.t0);
        ChildSpec::new(label, command).stdout_hook(move |line| {
            if line.starts_with(RESUMED) {
                console.moments.resumed();
                return true;
            }
            let progress = line.starts_with(PROGRESS);
            if progress {
                console.progress(line, horizon.0, horizon.1);
            }
            progress
        })
    }

    /// Starts `children` in order and waits for every one to exit. With restarts the grace
    /// after a failure ends once the coordinator has exited (it has said what happened by
    /// then; the others are restarted anyway).
    async fn supervise(
        &self,
        children: Vec<ChildSpec>,
        restarts: bool,
    ) -> std::result::Result<(), SuperviseError> {
        let policy = StopPolicy {
            grace: GRACE,
            ask: None,
            kill_after: restarts.then_some("coordinator"),
        };
        let output: Arc<dyn Output> = Arc::new(self.console.clone());
        // Handlers first: a SIGINT or SIGTERM that arrives while the processes start must
        // stop them, not end this process with the run left behind.
        let mut supervisor = Supervisor::new(policy, output)?;
        for child in children {
            supervisor = supervisor.start(child).await?;
        }
        tracing::info!(
            run = self.run_id,
            agents = self.scenario.topology.n(),
            "launched coordinator and agents"
        );
        supervisor.wait().await
    }

    /// The launcher's message for how the run ended.
    fn failure(&self, e: SuperviseError) -> anyhow::Error {
        match e {
            SuperviseError::NotReady {
                child,
                awaited,
                exit,
            } => anyhow!("the {child} stopped before {awaited} ({exit})"),
            SuperviseError::Failed { .. }
            | SuperviseError::Interrupted
            | SuperviseError::Terminated => anyhow!("run {} failed: {e}", self.run_id),
            SuperviseError::Signals { .. } | SuperviseError::Spawn { .. } => e.into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::{Cli, Command as Subcommand};
    use clap::Parser;
    use dptco_launch::Exit;
    use std::os::unix::process::ExitStatusExt;

    /// `coordinator launch` with `flags` after the scenario and output.
    fn launch_args(flags: &[&str]) -> LaunchArgs {
        let scenario = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/paper-example1");
        let mut argv = vec![
            "coordinator",
            "launch",
            "--scenario",
            scenario,
            "--out",
            "o",
        ];
        argv.extend(flags);
        match Cli::try_parse_from(argv).unwrap().command {
            Subcommand::Launch(args) => args,
            other => panic!("parsed as {other:?}"),
        }
    }

    fn scenario_of(args: &LaunchArgs) -> Scenario {
        Scenario::load(&args.scenario.scenario, &args.scenario.overrides()).unwrap()
    }

    fn launch<'a>(
        args: &'a LaunchArgs,
        scenario: &'a Scenario,
        network: Option<&'a NetworkRun>,
    ) -> Launch<'a> {
        Launch {
            args,
            scenario,
            run_id: "r1",
            log_format: LogFormat::Text,
            network,
            console: Console::new(true, 1, false),
            checkpoint_every: 100,
        }
    }

    fn strings(args: Vec<OsString>) -> Vec<String> {
        let text = args.into_iter().map(|a| a.into_string().unwrap());
        text.collect()
    }

    /// The value after `flag`, if `flag` is there.
    fn value_of<'a>(args: &'a [String], flag: &str) -> Option<&'a str> {
        let at = args.iter().position(|a| a == flag)?;
        args.get(at + 1).map(String::as_str)
    }

    #[test]
    fn children_get_the_run_the_output_and_their_own_flags() {
        let args = launch_args(&["--protocol", "per-stage", "--test-stage-delay-us", "7"]);
        let scenario = scenario_of(&args);
        let launch = launch(&args, &scenario, None);
        let coordinator = strings(launch.coordinator_args(false));
        assert_eq!(coordinator[0], "run");
        assert_eq!(value_of(&coordinator, "--run"), Some("r1"));
        assert_eq!(value_of(&coordinator, "--out"), Some("o"));
        assert_eq!(value_of(&coordinator, "--protocol"), Some("per-stage"));
        assert_eq!(value_of(&coordinator, "--listen"), None);
        let agent = strings(launch.agent_args(4, false));
        assert_eq!(value_of(&agent, "--id"), Some("4"));
        assert_eq!(value_of(&agent, "--test-stage-delay-us"), Some("7"));
        // The coordinator decides the protocol; an agent follows its ticks.
        assert_eq!(value_of(&agent, "--protocol"), None);
        assert_eq!(value_of(&agent, "--connect"), None);
        let recorder = strings(launch.recorder_args());
        assert_eq!(recorder[0], "record");
        assert_eq!(value_of(&recorder, "--run"), Some("r1"));
    }

    #[test]
    fn after_a_fault_every_round_process_resumes_with_the_same_checkpoints() {
        let args = launch_args(&[]);
        let scenario = scenario_of(&args);
        let launch = launch(&args, &scenario, None);
        for resume in [false, true] {
            let coordinator = strings(launch.coordinator_args(resume));
            let agent = strings(launch.agent_args(2, resume));
            for a in [&coordinator, &agent] {
                assert_eq!(value_of(a, "--checkpoint-every"), Some("100"));
                assert_eq!(a.iter().any(|x| x == "--resume"), resume, "{a:?}");
            }
        }
    }

    #[test]
    fn restarts_default_to_three_and_refuse_a_recording_or_no_preflight() {
        assert_eq!(restarts_of(&launch_args(&[])).unwrap(), DEFAULT_RESTARTS);
        assert_eq!(restarts_of(&launch_args(&["--restarts", "0"])).unwrap(), 0);
        assert_eq!(restarts_of(&launch_args(&["--record"])).unwrap(), 0);
        for flag in ["--record", "--no-preflight"] {
            let e = restarts_of(&launch_args(&[flag, "--restarts", "2"])).unwrap_err();
            assert!(e.to_string().contains(flag), "{e}");
            assert!(e.downcast_ref::<BadFlags>().is_some());
        }
        let args = launch_args(&[]);
        let every = checkpoint_every_of(&args, &scenario_of(&args), DEFAULT_RESTARTS);
        assert_eq!(every, dptco_formats::scenario::DEFAULT_CHECKPOINT_EVERY);
        let args = launch_args(&["--restarts", "0"]);
        assert_eq!(checkpoint_every_of(&args, &scenario_of(&args), 0), 0);
        let args = launch_args(&["--restarts", "0", "--checkpoint-every", "7"]);
        assert_eq!(checkpoint_every_of(&args, &scenario_of(&args), 0), 7);
    }

    #[test]
    fn over_zenoh_the_coordinator_listens_where_the_agents_connect() {
        let args = launch_args(&["--transport", "zenoh"]);
        let scenario = scenario_of(&args);
        let network = NetworkRun {
            listen: "tcp/0.0.0.0:7447".into(),
            connect: "tcp/127.0.0.1:7447".into(),
            key_env: None,
        };
        let launch = launch(&args, &scenario, Some(&network));
        let coordinator = strings(launch.coordinator_args(false));
        assert_eq!(value_of(&coordinator, "--listen"), Some("tcp/0.0.0.0:7447"));
        assert_eq!(value_of(&coordinator, "--transport"), Some("zenoh"));
        let agent = strings(launch.agent_args(0, false));
        assert_eq!(value_of(&agent, "--connect"), Some("tcp/127.0.0.1:7447"));
    }

    #[test]
    fn the_children_start_coordinator_first_then_recorder_then_agents() {
        let args = launch_args(&["--record"]);
        let scenario = scenario_of(&args);
        let placed = Placed {
            placement: Placement::Scheduler,
            cpus: vec![],
            record: PlacementRecord {
                requested: Placement::Scheduler,
                resolved: Placement::Scheduler,
                probe_same_core_us: None,
                probe_cross_core_us: None,
            },
        };
        let children = launch(&args, &scenario, None)
            .children(&placed, Path::new("/bin/true"), false)
            .unwrap();
        let labels: Vec<&str> = children.iter().map(ChildSpec::label).collect();
        let mut expected = vec!["coordinator".to_owned(), "recorder".to_owned()];
        expected.extend(
            scenario
                .topology
                .agents()
                .iter()
                .map(|id| format!("agent {id}")),
        );
        assert_eq!(labels, expected);
    }

    #[test]
    fn outcomes_read_as_the_launcher_has_always_said_them() {
        let args = launch_args(&[]);
        let scenario = scenario_of(&args);
        let launch = launch(&args, &scenario, None);
        let exit = || Exit::Status(std::process::ExitStatus::from_raw(2 << 8));
        let failed = SuperviseError::Failed {
            child: "agent 4".into(),
            exit: exit(),
        };
        assert_eq!(
            launch.failure(failed).to_string(),
            "run r1 failed: agent 4 failed (exit status: 2)"
        );
        let interrupted = launch.failure(SuperviseError::Interrupted);
        assert_eq!(interrupted.to_string(), "run r1 failed: interrupted");
        let not_ready = SuperviseError::NotReady {
            child: "coordinator".into(),
            awaited: "creating the run's services".into(),
            exit: exit(),
        };
        assert_eq!(
            launch.failure(not_ready).to_string(),
            "the coordinator stopped before creating the run's services (exit status: 2)"
        );
    }
}
