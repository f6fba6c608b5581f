//! Command-line interface of `coordinator`.

use clap::{Args, Parser, Subcommand};
use dptco_cli::transport::TransportArgs;
use dptco_cli::{LogFormat, ScenarioArgs};
use dptco_formats::scenario::{Overrides, Scenario, ScenarioError};
use dptco_os::placement::Placement;
use dptco_os::sched::Scheduling;
use dptco_privacy::attack::{StandIn, View};
use dptco_wire::pace::Pace;
use dptco_wire::protocol::Protocol;
use std::path::{Path, PathBuf};

/// dptco coordinator: clock, launcher, simulator, scaffolder.
#[derive(Debug, Parser)]
#[command(name = "coordinator", version, about)]
pub struct Cli {
    /// Log format on stderr (`RUST_LOG` sets the level, default `info`).
    #[arg(long, value_enum, default_value_t = LogFormat::Text, global = true)]
    pub log_format: LogFormat,
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run a scenario in this process with the per-agent code and stage-by-stage exchange
    /// semantics of the multi-process runtime.
    Simulate(SimulateArgs),
    /// Write a quadratic scenario (random positive-definite A_i, random b_i) for a topology.
    Scaffold(ScaffoldArgs),
    /// Predict the generator's error at t_end, its ticks and rounds, and recommend alpha's
    /// constant and max_step for a target error (reads every private file, like the
    /// after-run analysis: run it where they all are).
    Plan(PlanArgs),
    /// Be the clock coordinator of one multi-process run (started by `launch`).
    Run(RunArgs),
    /// Start the coordinator and every agent as separate processes, then analyse the run.
    Launch(LaunchArgs),
    /// Remove what dead runs left in shared memory (/dev/shm and iceoryx2's directories),
    /// e.g. after a launcher was killed with SIGKILL; a live run is never touched. `launch`
    /// does the same at start.
    Clean,
    /// Complete an output directory's summary.json from its trajectories (reads every
    /// private file).
    Summarize(SummarizeArgs),
    /// Record every wire sample of a run as a read-only observer (started by `launch --record`).
    Record(RunArgs),
    /// Turn a recording back into per-agent `varpi` tables (`varpi-agent-<id>.csv`).
    Recording(RecordingArgs),
    /// Attack a recording as one observer would: reconstruct an agent's gradient along the
    /// run and fit a quadratic objective to it, from what that observer sees and the public
    /// scenario (see PRIVACY.md).
    Observe(ObserveArgs),
    /// Draw the figures of a run's output directory (PNG and SVG) and write report.md next
    /// to them, in DIR/report/ (reads every private file).
    Report(ReportArgs),
    /// Write a new run key for a zenoh run across hosts (64 hexadecimal digits, mode 0600);
    /// copy it to every host and give it to every process with `--run-key FILE`.
    Keygen(KeygenArgs),
}

/// `coordinator keygen`.
#[derive(Debug, Args)]
pub struct KeygenArgs {
    /// The key file to create (an existing file is refused).
    #[arg(long)]
    pub out: PathBuf,
}

/// `coordinator run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// The scenario (public part only is read).
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Run id: names the run's iceoryx2 domain and services.
    #[arg(long, default_value = "dptco")]
    pub run: String,
    /// Output directory for summary.json.
    #[arg(long, default_value = ".")]
    pub out: PathBuf,
    /// The transport and the run key.
    #[command(flatten)]
    pub transport: TransportArgs,
    /// zenoh: the endpoint to listen on, where the agents connect, e.g. `tcp/0.0.0.0:7447`
    /// (required with `--transport zenoh`).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Option<String>,
    /// How fast ticks are released: `asfast` (the default, simulated time), `realtime` (tick
    /// k no earlier than (t_k - t0) wall seconds after the start) or `realtime:SPEED`
    /// (scenario seconds per wall second). A paced run records its lateness in
    /// summary.json (`pace`) and `clock.csv`; `[runtime] on_late` decides what a late tick does.
    #[arg(long, default_value = "asfast", value_name = "PACE")]
    pub pace: Pace,
    /// The round protocol: `per-tick` (one coordinator round per tick; the agents chain a
    /// tick's stages among themselves) or `per-stage` (one coordinator round per Runge-Kutta
    /// stage). Overrides `[runtime] protocol`; default `per-tick` (BENCHMARKS.md). Both give
    /// bit-identical results.
    #[arg(long, value_name = "PROTOCOL")]
    pub protocol: Option<Protocol>,
    /// Coordinated checkpoints every this many ticks (0: none), under `OUT/checkpoints/`;
    /// overrides `[runtime] checkpoint_every` (default 500). The agents must be given the
    /// same.
    #[arg(long, value_name = "TICKS")]
    pub checkpoint_every: Option<u64>,
    /// Resume the run from its global checkpoint (`OUT/checkpoints/`); start the agents with
    /// `agent --resume` too.
    #[arg(long)]
    pub resume: bool,
}

/// `coordinator launch`.
#[derive(Debug, Args)]
pub struct LaunchArgs {
    /// The scenario.
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Run id (default: derived from the process id and the clock).
    #[arg(long)]
    pub run: Option<String>,
    /// Output directory. One in use by another run is refused; one that holds an earlier
    /// run's results is refused unless `--force` is given.
    #[arg(long)]
    pub out: PathBuf,
    /// Replace the results of an earlier run in the output directory (trajectories,
    /// summary.json, recording, report/): they are removed before the run starts.
    #[arg(long)]
    pub force: bool,
    /// Print no results table.
    #[arg(long)]
    pub quiet: bool,
    /// Record every wire sample of the run (clock, done, every `varpi`) to
    /// `OUT/recording.postcard`.
    #[arg(long)]
    pub record: bool,
    /// Which cores the coordinator and agent processes run on (see BENCHMARKS.md).
    #[arg(long, value_parser = dptco_cli::placement::placement_parser(), default_value_t = Placement::default())]
    pub placement: Placement,
    /// Kernel scheduling policy of the coordinator and agent processes (see BENCHMARKS.md).
    #[arg(long, value_parser = dptco_cli::placement::scheduling_parser(), default_value_t = Scheduling::default())]
    pub scheduling: Scheduling,
    /// Read no private file: skip the pre-flight check of every private file (and its planner
    /// prediction of the generator error, see `coordinator plan`) and the after-run
    /// analysis, for a deployment in which no single machine holds them all. Each agent still
    /// validates its own file (and exits with code 2 on bad input); `summary.json` then holds
    /// the coordinator's public record, which `coordinator summarize` completes where every
    /// private file is available.
    #[arg(long)]
    pub no_preflight: bool,
    /// The transport between the processes. With `zenoh` the launcher draws a run key for
    /// the run and hands it to its processes in their environment.
    #[command(flatten)]
    pub transport: TransportArgs,
    /// zenoh: the endpoint the coordinator listens on (default: a free port on 127.0.0.1).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Option<String>,
    /// How fast ticks are released: `asfast` (the default, simulated time), `realtime` (tick
    /// k no earlier than (t_k - t0) wall seconds after the start) or `realtime:SPEED`
    /// (scenario seconds per wall second). A paced run records its lateness in
    /// summary.json (`pace`) and `clock.csv`; `[runtime] on_late` decides what a late tick does.
    #[arg(long, default_value = "asfast", value_name = "PACE")]
    pub pace: Pace,
    /// The round protocol: `per-tick` (one coordinator round per tick; the agents chain a
    /// tick's stages among themselves) or `per-stage` (one coordinator round per Runge-Kutta
    /// stage). Overrides `[runtime] protocol`; default `per-tick` (BENCHMARKS.md). Both give
    /// bit-identical results.
    #[arg(long, value_name = "PROTOCOL")]
    pub protocol: Option<Protocol>,
    /// Restart the run's processes from its global checkpoint after a fault (a process that
    /// dies, hangs past its deadline or loses its link), at most this many times; `0` stops
    /// the run at the first fault, naming the process. Default 3 (0 with `--record` or
    /// `--no-preflight`, which cannot be combined with restarts).
    #[arg(long, value_name = "N")]
    pub restarts: Option<u32>,
    /// Coordinated checkpoints every this many ticks (0: none); overrides `[runtime]
    /// checkpoint_every` (default 500). Without restarts there are none unless this is given.
    #[arg(long, value_name = "TICKS")]
    pub checkpoint_every: Option<u64>,
    /// Tests only: every agent sleeps this many microseconds in each stage, to slow a run
    /// on purpose.
    #[arg(long, hide = true, default_value_t = 0)]
    pub test_stage_delay_us: u64,
}

/// `coordinator recording`.
#[derive(Debug, Args)]
pub struct RecordingArgs {
    /// The recording file.
    pub file: PathBuf,
    /// Where to write the tables (default: next to the recording).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// `coordinator observe`.
#[derive(Debug, Args)]
pub struct ObserveArgs {
    /// The recording of the run (`launch --record` writes `OUT/recording.postcard`).
    #[arg(long)]
    pub recording: PathBuf,
    /// The run's scenario: only its public part is read (and, with `--truth`, the target's
    /// private file).
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// What the observer sees: `coordinator`, `neighbour:J` (agent J) or `all` (every service).
    #[arg(long)]
    pub view: View,
    /// Id of the agent whose objective is attacked.
    #[arg(long)]
    pub target: u32,
    /// What replaces a neighbour of the target that the observer does not see:
    /// `seen-mean` (the mean of the neighbours it sees) or `target` (the target's own value).
    #[arg(long, default_value = "seen-mean")]
    pub stand_in: StandIn,
    /// Score the attack against the truth: the target's private objective at its recorded
    /// `varpi` (reads the target's private file; the attack itself never does).
    #[arg(long)]
    pub truth: bool,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// `coordinator summarize`.
#[derive(Debug, Args)]
pub struct SummarizeArgs {
    /// The scenario the outputs belong to.
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Output directory of the run.
    #[arg(long)]
    pub out: PathBuf,
}

/// `coordinator report`. The run's own overrides (`T`, end, schedule) come from its
/// summary.json, so only where the files are can be given here.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// Output directory of the run (summary.json and agent-<id>.csv).
    pub dir: PathBuf,
    /// Scenario directory (default: the one recorded in summary.json).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Topology file (default: the one recorded in summary.json, else the scenario's).
    #[arg(long)]
    pub topology: Option<PathBuf>,
    /// Print only where the report and figures are, no table or warnings.
    #[arg(long)]
    pub quiet: bool,
}

/// `coordinator simulate`.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// The scenario.
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Output directory (created if missing). One in use is refused; one that holds an
    /// earlier run's results is refused unless `--force` is given.
    #[arg(long)]
    pub out: PathBuf,
    /// Replace the results of an earlier run in the output directory.
    #[arg(long)]
    pub force: bool,
}

/// `coordinator plan`.
#[derive(Debug, Args)]
pub struct PlanArgs {
    /// The scenario (every private file is read).
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// The generator error at t_end to reach (max_i |varpi_i - z*|): recommend alpha's
    /// constant for every gain family and max_step.
    #[arg(long, value_name = "ERR")]
    pub target: Option<f64>,
}

/// `coordinator scaffold`.
#[derive(Debug, Args)]
pub struct ScaffoldArgs {
    /// Topology file.
    #[arg(long)]
    pub topology: PathBuf,
    /// Seed of the random objectives.
    #[arg(long)]
    pub seed: u64,
    /// Output scenario directory (created; must not already hold a scenario).
    #[arg(long)]
    pub out: PathBuf,
    /// Problem dimension m.
    #[arg(long, default_value_t = 2)]
    pub dimension: usize,
    /// Replace a scenario already in the output directory: its `scenario.toml`,
    /// `topology.toml` and `private/agent-<id>.toml` files are removed first (nothing else).
    #[arg(long)]
    pub force: bool,
}

/// A checkpoint to resume from that is missing, corrupt or of another run or scenario: bad
/// input, exit code 2 (the message names the file).
#[derive(Debug)]
pub struct BadCheckpoint(pub dptco_formats::checkpoint::CheckpointError);

impl std::fmt::Display for BadCheckpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "cannot resume: {}", self.0)
    }
}

impl std::error::Error for BadCheckpoint {}

/// The run stopped for a failure of the computation itself (a non-finite value, a late tick
/// under `on_late = "deadline"`, a step the controller cannot make, a checkpoint that cannot
/// be written): exit code 3, since a restart would fail the same way.
#[derive(Debug)]
pub struct ComputationFailed(pub String);

impl std::fmt::Display for ComputationFailed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for ComputationFailed {}

/// Flags that cannot go together (or a flag that the chosen transport cannot honour): bad
/// input, exit code 2, like clap's own usage errors.
#[derive(Debug)]
pub struct BadFlags(pub String);

impl std::fmt::Display for BadFlags {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for BadFlags {}

/// The scenario of `--scenario DIR` with the flags' overrides. A `DIR` that does not exist
/// (a misspelt name) is refused with the scenarios found next to it, or under `scenarios/`.
pub fn load_scenario(args: &ScenarioArgs) -> anyhow::Result<Scenario> {
    load_scenario_dir(&args.scenario, &args.overrides())
}

/// [`Scenario::load`], with the neighbouring scenarios named when `dir` does not exist.
pub fn load_scenario_dir(dir: &Path, overrides: &Overrides) -> anyhow::Result<Scenario> {
    match Scenario::load(dir, overrides) {
        Ok(scenario) => Ok(scenario),
        Err(e) if !dir.exists() => {
            let hint = match nearby_scenarios(dir) {
                Some((place, names)) => format!(
                    "there is no scenario directory {}; did you mean one of: {} (in {}/)",
                    dir.display(),
                    names.join(", "),
                    place.display()
                ),
                None => format!("there is no scenario directory {}", dir.display()),
            };
            Err(anyhow::Error::new(e).context(hint))
        }
        Err(e) => Err(e.into()),
    }
}

/// The scenario directories (those holding a `scenario.toml`) next to `dir`, else under
/// `scenarios/` of the working directory: where they are and their names, the closest to
/// `dir`'s name first. `None` if there are none.
fn nearby_scenarios(dir: &Path) -> Option<(PathBuf, Vec<String>)> {
    let wanted = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let parent = match dir.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    [parent, PathBuf::from("scenarios")]
        .into_iter()
        .find_map(|place| {
            let mut names: Vec<String> = std::fs::read_dir(&place)
                .ok()?
                .filter_map(|entry| {
                    let entry = entry.ok()?;
                    entry
                        .path()
                        .join("scenario.toml")
                        .is_file()
                        .then(|| entry.file_name().to_string_lossy().into_owned())
                })
                .collect();
            names.sort_by_key(|n| (edit_distance(n, &wanted), n.clone()));
            (!names.is_empty()).then_some((place, names))
        })
}

/// Levenshtein distance between two names, in characters.
fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut diagonal = row[0];
        row[0] = i + 1;
        for (j, &cb) in b.iter().enumerate() {
            let above = row[j + 1];
            row[j + 1] = (diagonal + usize::from(ca != cb))
                .min(above + 1)
                .min(row[j] + 1);
            diagonal = above;
        }
    }
    row[b.len()]
}

/// Exit code for an error: 2 for bad input (files, fields, an invalid `--run` id, an output
/// directory that is refused, flags that cannot go together), 1 otherwise.
pub fn exit_code(e: &anyhow::Error) -> u8 {
    use dptco_iox::IpcError;
    use dptco_protocol::transport::ConfigError;
    let bad_run_id = |c: &(dyn std::error::Error + 'static)| {
        let config = match c.downcast_ref::<IpcError>() {
            Some(IpcError::Config(config)) => Some(config),
            _ => c.downcast_ref::<ConfigError>(),
        };
        matches!(config, Some(ConfigError::InvalidRunId { .. }))
    };
    if e.chain().any(|c| {
        c.downcast_ref::<ScenarioError>().is_some()
            || c.downcast_ref::<dptco_formats::topology::TopologyError>()
                .is_some()
            || c.downcast_ref::<dptco_formats::outdir::OutDirError>()
                .is_some()
            || c.downcast_ref::<dptco_zenoh::run_key::RunKeyFileError>()
                .is_some()
            || c.downcast_ref::<BadFlags>().is_some()
            || c.downcast_ref::<BadCheckpoint>().is_some()
            || bad_run_id(c)
    }) {
        2
    } else if e
        .chain()
        .any(|c| c.downcast_ref::<ComputationFailed>().is_some())
    {
        3
    } else {
        1
    }
}
