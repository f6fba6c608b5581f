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

use crate::analysis;
use crate::cli::LaunchArgs;
use crate::clock::{PROGRESS, SERVICES_READY};
use crate::record::RECORDER_ATTACHED;
use anyhow::{bail, Context, Result};
use dptco_cli::transport::TransportKind;
use dptco_cli::LogFormat;
use dptco_formats::output::{self, PlacementRecord, RunRecord};
use dptco_formats::scenario::Scenario;
use dptco_os::placement::{self, Placement};
use dptco_os::probe;
use dptco_os::sched::{self, Scheduling};
use dptco_protocol::transport::validate_run_id;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::{ExitStatus, Stdio};
use std::time::Duration;
use tokio::io::{AsyncBufReadExt, AsyncRead, BufReader};
use tokio::process::Command;
use tokio::sync::{mpsc, oneshot, watch};

/// How long the other processes get to exit by themselves after the first failure.
const GRACE: Duration = Duration::from_secs(3);

type Exit = (String, std::io::Result<ExitStatus>);

/// Launch a run and report its results.
pub fn run(args: &LaunchArgs, log_format: LogFormat) -> Result<()> {
    let scenario = Scenario::load(&args.scenario.scenario, &args.scenario.overrides())?;
    // Pre-flight: every private file must be valid before any process starts, unless this
    // machine is not to read them (then each agent checks its own).
    if args.no_preflight {
        tracing::info!("--no-preflight: no private file is read here; each agent checks its own");
    } else {
        let privates = scenario.load_all_private()?;
        // A step outside the scheme's stability region would fail mid-run instead.
        dptco_plan::stability::check_step(&scenario, &privates)?;
        // The predicted generator error at t_end, with a warning if it is poor.
        crate::plan::preflight(&scenario, &privates);
    }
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
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let supervised = runtime.block_on(supervise(
        args,
        &placed,
        &scenario,
        &run_id,
        &agent_bin,
        &console,
        log_format,
        network.as_ref(),
    ));
    console.finish();
    // Every process of the run has exited: remove what is left of the run's iceoryx2 domain.
    if let Err(e) = dptco_iox::cleanup_run(&run_id) {
        tracing::warn!("cleanup of run {run_id} failed: {e}");
    }
    placed.record_in(&args.out);
    // An agent that was killed leaves its trajectory with a zero tail: cut it.
    for &id in scenario.topology.agents() {
        let path = args.out.join(output::csv_name(id));
        match output::trim_zero_tail(&path) {
            Ok(true) => tracing::info!("trimmed the unfinished end of {}", path.display()),
            Ok(false) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => tracing::warn!("cannot check a trajectory: {e}"),
        }
    }
    if let Err(e) = supervised {
        // Complete the summary as far as the trajectories go: it records the failing agent,
        // the tick, and every agent's last finite state.
        let record = RunRecord::read(&args.out.join("summary.json")).ok();
        if record.is_some() && !args.no_preflight {
            if let Err(why) = analysis::complete_summary(&scenario, &args.out) {
                tracing::warn!("could not complete the summary of the failed run: {why:#}");
            }
        }
        if let Some(f) = record.and_then(|r| r.failure) {
            bail!("{e:#}; the coordinator reports: {}", f.message);
        }
        return Err(e);
    }
    if args.no_preflight {
        if !args.quiet {
            println!(
                "summary.json holds the coordinator's public record; complete it with `coordinator summarize` where every private file is available"
            );
            println!("outputs: {}", args.out.display());
        }
        return Ok(());
    }
    let summary = analysis::complete_summary(&scenario, &args.out)?;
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
                bail!("--listen is for --transport zenoh");
            }
            return Ok(None);
        }
        if args.record {
            bail!("--record observes the iceoryx2 services of a run; it is not available with --transport zenoh");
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
        Console { bar, json }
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

/// What a forwarder watches for in a child's stdout.
struct Watch {
    /// The line that says the child is ready (consumed, reported on `ready`).
    marker: &'static str,
    ready: Option<oneshot::Sender<()>>,
    horizon: (f64, f64),
}

/// Forward each line of a child's output with a prefix; coordinator control lines (services
/// ready, progress) are consumed instead.
fn forward(
    label: String,
    stream: impl AsyncRead + Unpin + Send + 'static,
    console: Console,
    mut watch: Option<Watch>,
) {
    tokio::spawn(async move {
        let mut lines = BufReader::new(stream).lines();
        while let Ok(Some(line)) = lines.next_line().await {
            if let Some(w) = watch.as_mut() {
                if line.starts_with(w.marker) {
                    if let Some(tx) = w.ready.take() {
                        let _ = tx.send(());
                    }
                    continue;
                }
                if line.starts_with(PROGRESS) {
                    console.progress(&line, w.horizon.0, w.horizon.1);
                    continue;
                }
            }
            console.forwarded(&label, &line);
        }
    });
}

/// Resolves once `true` has been sent on the kill channel (never if the sender is gone).
async fn killed(rx: &mut watch::Receiver<bool>) {
    loop {
        if *rx.borrow_and_update() {
            return;
        }
        if rx.changed().await.is_err() {
            std::future::pending::<()>().await;
        }
    }
}

/// The processes of a run being supervised.
struct Children {
    exits: mpsc::UnboundedSender<Exit>,
    kill: watch::Receiver<bool>,
    console: Console,
    /// Cores of the run, and how many processes were started so far (the slot of the next).
    placement: Placement,
    scheduling: Scheduling,
    cpus: Vec<usize>,
    started: std::cell::Cell<usize>,
    /// Environment variables set in every child.
    env: Vec<(&'static str, String)>,
}

/// Whether a child takes part in the rounds or only watches them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    /// The coordinator and the agents.
    Round,
    /// The recorder.
    Observer,
}

impl Children {
    /// Spawn one child; its exit status is sent on `exits`; a `true` on `kill` kills it. A
    /// [`Role::Round`] child gets the core of its placement slot and the run's scheduling
    /// policy; a [`Role::Observer`] (the recorder) takes no slot and runs under the normal
    /// policy on [`placement::observer_cpus`], so that it keeps up with the run.
    fn spawn(
        &self,
        label: String,
        program: &Path,
        args: Vec<OsString>,
        watch: Option<Watch>,
        role: Role,
    ) -> Result<()> {
        let mut command = Command::new(program);
        let (cpus, scheduling) = match role {
            Role::Round => {
                let slot = self.started.replace(self.started.get() + 1);
                let cpus: Vec<usize> = self
                    .placement
                    .cpu_for(&self.cpus, slot)
                    .into_iter()
                    .collect();
                (cpus, self.scheduling)
            }
            Role::Observer => (
                placement::observer_cpus(self.placement, &self.cpus),
                Scheduling::Normal,
            ),
        };
        sched::prepare_command(command.as_std_mut(), &cpus, Some(scheduling))
            .with_context(|| format!("cannot place {label} (cpus {cpus:?}, {scheduling})"))?;
        let mut child = command
            .envs(self.env.iter().map(|(k, v)| (*k, v.as_str())))
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .kill_on_drop(true)
            .spawn()
            .with_context(|| format!("cannot start {label} ({})", program.display()))?;
        if let Some(out) = child.stdout.take() {
            forward(label.clone(), out, self.console.clone(), watch);
        }
        if let Some(err) = child.stderr.take() {
            forward(label.clone(), err, self.console.clone(), None);
        }
        let (exits, mut kill) = (self.exits.clone(), self.kill.clone());
        tokio::spawn(async move {
            let status = tokio::select! {
                s = child.wait() => s,
                _ = killed(&mut kill) => {
                    let _ = child.start_kill();
                    child.wait().await
                }
            };
            let _ = exits.send((label, status));
        });
        Ok(())
    }

    /// Spawns `label`, a copy of this executable, and waits until it prints `marker`; fails
    /// if it exits first, saying it stopped before `what`.
    async fn spawn_announced(
        &self,
        label: &str,
        args: Vec<OsString>,
        (marker, horizon): (&'static str, (f64, f64)),
        role: Role,
        exit_rx: &mut mpsc::UnboundedReceiver<Exit>,
        what: &str,
    ) -> Result<()> {
        let (ready_tx, ready_rx) = oneshot::channel();
        let watch = Watch {
            marker,
            ready: Some(ready_tx),
            horizon,
        };
        self.spawn(
            label.to_owned(),
            &std::env::current_exe()?,
            args,
            Some(watch),
            role,
        )?;
        if ready_rx.await.is_err() {
            let status = exit_rx.recv().await.map(|(_, s)| s);
            bail!("the {label} stopped before {what} ({status:?})");
        }
        Ok(())
    }
}

// Each argument is one piece of the launch decided in `run` before the runtime starts.
#[allow(clippy::too_many_arguments)]
async fn supervise(
    args: &LaunchArgs,
    placed: &Placed,
    scenario: &Scenario,
    run_id: &str,
    agent_bin: &Path,
    console: &Console,
    log_format: LogFormat,
    network: Option<&NetworkRun>,
) -> Result<()> {
    // Handlers first: a SIGINT or SIGTERM that arrives while the processes start must stop
    // them, not end this process with the run left behind.
    use tokio::signal::unix::{signal, SignalKind};
    let mut interrupt = signal(SignalKind::interrupt()).context("cannot handle SIGINT")?;
    let mut terminate = signal(SignalKind::terminate()).context("cannot handle SIGTERM")?;
    let (exit_tx, mut exit_rx) = mpsc::unbounded_channel();
    let (kill_tx, kill_rx) = watch::channel(false);
    let children = Children {
        exits: exit_tx,
        kill: kill_rx,
        console: console.clone(),
        placement: placed.placement,
        scheduling: args.scheduling,
        cpus: placed.cpus.clone(),
        started: std::cell::Cell::new(0),
        env: network
            .and_then(|n| n.key_env.clone())
            .map(|key| (dptco_zenoh::run_key::RUN_KEY_ENV, key))
            .into_iter()
            .collect(),
    };
    let out: OsString = args.out.clone().into();
    let common = |extra: Vec<OsString>| {
        let mut a = args.scenario.to_args();
        a.extend(["--run".into(), run_id.into(), "--out".into(), out.clone()]);
        a.extend(log_format.to_args());
        a.extend(args.transport.to_args());
        a.extend(["--pace".into(), args.pace.to_string().into()]);
        a.extend(extra);
        a
    };
    let horizon = (scenario.spec.big_t, scenario.spec.t0);
    let mut coordinator_args: Vec<OsString> = vec!["run".into()];
    coordinator_args.extend(common(match network {
        Some(n) => vec!["--listen".into(), n.listen.clone().into()],
        None => vec![],
    }));
    // The coordinator decides the protocol; the agents follow the ticks it sends.
    if let Some(protocol) = args.protocol {
        coordinator_args.extend(["--protocol".into(), protocol.to_string().into()]);
    }
    // Agents start once the coordinator has created every service of the run.
    children
        .spawn_announced(
            "coordinator",
            coordinator_args,
            (SERVICES_READY, horizon),
            Role::Round,
            &mut exit_rx,
            "creating the run's services",
        )
        .await?;
    if args.record {
        // The recorder attaches to every service before any sample is sent.
        let mut recorder_args: Vec<OsString> = vec!["record".into()];
        recorder_args.extend(common(vec![]));
        children
            .spawn_announced(
                "recorder",
                recorder_args,
                (RECORDER_ATTACHED, horizon),
                Role::Observer,
                &mut exit_rx,
                "attaching to the run",
            )
            .await?;
    }
    let agents = scenario.topology.agents().to_vec();
    let test_delay: Vec<OsString> = match args.test_stage_delay_us {
        0 => vec![],
        us => vec!["--test-stage-delay-us".into(), us.to_string().into()],
    };
    for &id in &agents {
        children.spawn(
            format!("agent {id}"),
            agent_bin,
            common(
                match network {
                    Some(n) => vec![
                        "--id".into(),
                        id.to_string().into(),
                        "--connect".into(),
                        n.connect.clone().into(),
                    ],
                    None => vec!["--id".into(), id.to_string().into()],
                }
                .into_iter()
                .chain(test_delay.clone())
                .collect(),
            ),
            None,
            Role::Round,
        )?;
    }
    drop(children);
    tracing::info!(
        run = run_id,
        agents = agents.len(),
        "launched coordinator and agents"
    );
    let mut first_failure: Option<String> = None;
    let mut kill_deadline: Option<tokio::time::Instant> = None;
    loop {
        tokio::select! {
            exit = exit_rx.recv() => {
                let Some((label, status)) = exit else { break };
                let ok = matches!(&status, Ok(s) if s.success());
                if !ok && first_failure.is_none() {
                    let how = match status {
                        Ok(s) => s.to_string(),
                        Err(e) => e.to_string(),
                    };
                    console.line(&format!("{label} failed ({how}); stopping the run"));
                    first_failure = Some(format!("{label} failed ({how})"));
                    kill_deadline = Some(tokio::time::Instant::now() + GRACE);
                }
            }
            _ = async { tokio::time::sleep_until(kill_deadline.expect("guarded")).await }, if kill_deadline.is_some() => {
                let _ = kill_tx.send(true);
                kill_deadline = None;
            }
            _ = interrupt.recv(), if first_failure.is_none() => {
                console.line("interrupted: stopping every process of the run");
                first_failure = Some("interrupted".into());
                let _ = kill_tx.send(true);
            }
            _ = terminate.recv(), if first_failure.is_none() => {
                console.line("terminated: stopping every process of the run");
                first_failure = Some("terminated".into());
                let _ = kill_tx.send(true);
            }
        }
    }
    match first_failure {
        Some(f) => bail!("run {run_id} failed: {f}"),
        None => Ok(()),
    }
}
