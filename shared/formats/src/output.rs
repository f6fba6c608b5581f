//! Run outputs: per-agent trajectory files (`agent-<id>.csv`) and `summary.json`.
//!
//! CSV columns: `t, mu, y1..ym, varpi1..varpim, u1..un`, plus `theta_hat` for Section VI
//! agents, then the agent's private generator multiplier `p1..pm` and its plant states
//! `x2_1..x2_n, .., xm_1..xm_n` (block `x1` is `y`). Numbers are written in Rust's shortest
//! round-trip form, so reading a file back gives the exact `f64` values (the equivalence
//! tests rely on it). Rows are copied into a shared mapping of the file ([`TrajectoryWriter`]),
//! so a killed agent's file keeps every completed tick; the zero tail it leaves is cut by
//! [`trim_zero_tail`], and [`Trajectory::read`] ignores it.
//!
//! Every error is an [`OutputError`]; those about a file name it.

use crate::scenario::{EndPolicy, PublicSpec, Scenario};
use dptco_engine::engine::Row;
use dptco_os::append_file::AppendFile;
pub use dptco_os::append_file::{trim_zero_tail, whole_lines, AppendError};
use dptco_os::placement::Placement;
use dptco_wire::failure::Failure;
use dptco_wire::protocol::Protocol;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// File name of a run's summary inside its output directory.
pub const SUMMARY_FILE: &str = "summary.json";

/// What can go wrong reading or writing a run's outputs. Every variant about a file names it;
/// causes are quoted in the message and deliberately not error `source`s, so that an error
/// chain printed with `{:#}` does not repeat them.
#[derive(Debug, Error)]
pub enum OutputError {
    /// A file could not be created, read or written.
    #[error("{path}: cannot {action}: {cause}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What was being done: `read`, `create`, `lock`, `truncate`, `write the header`, `write`.
        action: &'static str,
        /// The cause.
        cause: std::io::Error,
    },
    /// Appending a trajectory row or finishing the file failed (the message names the file).
    #[error(transparent)]
    Append(#[from] AppendError),
    /// A trajectory file is being written by another process (it holds the file's lock).
    #[error("{path}: is being written by another process (an agent with the same id and output directory?)")]
    InUse {
        /// The file.
        path: PathBuf,
    },
    /// A trajectory file is not UTF-8.
    #[error("{path}: not UTF-8: {cause}")]
    NotUtf8 {
        /// The file.
        path: PathBuf,
        /// The decoder's message.
        cause: std::str::Utf8Error,
    },
    /// A trajectory file has no header line.
    #[error("{path}: empty file")]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// A value of a trajectory line is not a number.
    #[error("{path}: line {line}: {cause}")]
    Number {
        /// The file.
        path: PathBuf,
        /// Line number, from 1 (the header).
        line: usize,
        /// The parser's message.
        cause: std::num::ParseFloatError,
    },
    /// A trajectory line has another number of values than the header has columns.
    #[error("{path}: line {line}: {values} values for {columns} columns")]
    Width {
        /// The file.
        path: PathBuf,
        /// Line number, from 1 (the header).
        line: usize,
        /// Values on the line.
        values: usize,
        /// Columns of the header.
        columns: usize,
    },
    /// A trajectory without a single row: there is no final state to summarise.
    #[error("{}agent {id}: trajectory has no rows", file_prefix(.path))]
    NoRows {
        /// The agent.
        id: u32,
        /// The trajectory file, when the trajectory was read from one.
        path: Option<PathBuf>,
    },
    /// `summary.json` is not valid JSON or not a run record.
    #[error("{path}: {cause}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The parser's message, with line and column.
        cause: serde_json::Error,
    },
    /// A summary could not be serialised.
    #[error("{path}: cannot serialise the summary: {cause}")]
    Serialise {
        /// The file it was meant for.
        path: PathBuf,
        /// The serialiser's message.
        cause: serde_json::Error,
    },
    /// The centralised solver found no optimum `z*` to compare the run with.
    #[error("scenario `{scenario}`: the centralised solver did not converge")]
    Solver {
        /// The scenario's name.
        scenario: String,
    },
}

/// `"<path>: "`, or nothing without a path.
fn file_prefix(path: &Option<PathBuf>) -> String {
    path.as_ref()
        .map(|p| format!("{}: ", p.display()))
        .unwrap_or_default()
}

fn io_error(path: &Path, action: &'static str) -> impl FnOnce(std::io::Error) -> OutputError {
    let path = path.to_path_buf();
    move |cause| OutputError::Io {
        path,
        action,
        cause,
    }
}

/// File name of agent `id`'s trajectory.
pub fn csv_name(id: u32) -> String {
    format!("agent-{id}.csv")
}

/// The CSV header for a row shape.
pub fn csv_header(row: &Row) -> String {
    let mut cols = vec!["t".to_string(), "mu".to_string()];
    cols.extend((1..=row.y.len()).map(|i| format!("y{i}")));
    cols.extend((1..=row.varpi.len()).map(|i| format!("varpi{i}")));
    cols.extend((1..=row.u.len()).map(|i| format!("u{i}")));
    if row.theta_hat.is_some() {
        cols.push("theta_hat".into());
    }
    cols.extend((1..=row.p.len()).map(|i| format!("p{i}")));
    for (q, block) in row.x.iter().enumerate() {
        cols.extend((1..=block.len()).map(|i| format!("x{}_{i}", q + 2)));
    }
    cols.join(",")
}

/// One CSV line (no newline).
pub fn csv_line(row: &Row) -> String {
    let mut line = String::new();
    push_csv_line(row, &mut line);
    line
}

/// Appends the CSV line of `row` (no newline) to `out`, formatting in place: a trajectory
/// row is written at every tick of every agent, on the round path.
fn push_csv_line(row: &Row, out: &mut String) {
    use std::fmt::Write as _;
    let head = [row.t, row.mu];
    let values = head
        .iter()
        .chain(&row.y)
        .chain(&row.varpi)
        .chain(&row.u)
        .chain(&row.theta_hat)
        .chain(&row.p)
        .chain(row.x.iter().flatten());
    for (i, v) in values.enumerate() {
        if i > 0 {
            out.push(',');
        }
        let _ = write!(out, "{v:?}");
    }
}

/// Takes the exclusive `flock` a trajectory's writer holds: a file that another process is
/// writing is [`OutputError::InUse`].
fn lock_trajectory(file: &std::fs::File, path: &Path) -> Result<(), OutputError> {
    match file.try_lock() {
        Ok(()) => Ok(()),
        Err(std::fs::TryLockError::WouldBlock) => Err(OutputError::InUse {
            path: path.to_path_buf(),
        }),
        Err(std::fs::TryLockError::Error(cause)) => Err(io_error(path, "lock")(cause)),
    }
}

/// Writes one agent's trajectory file row by row, through an [`AppendFile`]: a row costs no
/// system call and is in the file (in the page cache) as soon as [`TrajectoryWriter::write`]
/// returns, so a killed agent's file keeps every completed row; [`trim_zero_tail`] then cuts
/// the zero tail the kill leaves.
pub struct TrajectoryWriter {
    file: AppendFile,
    /// The line being written, reused from row to row.
    line: String,
}

impl TrajectoryWriter {
    /// Create `dir/agent-<id>.csv` and write the header for rows shaped like `first`. The
    /// writer holds an exclusive `flock` on the file while it lives: a second writer of the
    /// same file fails with [`OutputError::InUse`].
    pub fn create(dir: &Path, id: u32, first: &Row) -> Result<Self, OutputError> {
        let path = dir.join(csv_name(id));
        // Opened without truncation and locked first: a file that another process is
        // writing (and has mapped) is refused, never cut under it.
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io_error(&path, "create"))?;
        lock_trajectory(&file, &path)?;
        file.set_len(0).map_err(io_error(&path, "truncate"))?;
        let header = format!("{}\n", csv_header(first));
        file.write_all(header.as_bytes())
            .map_err(io_error(&path, "write the header"))?;
        Ok(TrajectoryWriter {
            file: AppendFile::new(file, header.len() as u64, path),
            line: String::new(),
        })
    }

    /// Reopen `dir/agent-<id>.csv` to resume it after a checkpoint: locked as by
    /// [`Self::create`], cut back to its first `len` bytes (the length the checkpoint recorded,
    /// which drops the rows after it and a killed writer's zero tail), then appended to.
    /// Refuses a file shorter than `len`.
    pub fn resume(dir: &Path, id: u32, len: u64) -> Result<Self, OutputError> {
        let path = dir.join(csv_name(id));
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(&path)
            .map_err(io_error(&path, "open"))?;
        lock_trajectory(&file, &path)?;
        let found = file.metadata().map_err(io_error(&path, "read"))?.len();
        if found < len {
            let cause = std::io::Error::other(format!(
                "the checkpoint records {len} bytes, the file has {found}"
            ));
            return Err(io_error(&path, "resume")(cause));
        }
        file.set_len(len).map_err(io_error(&path, "truncate"))?;
        Ok(TrajectoryWriter {
            file: AppendFile::new(file, len, path),
            line: String::new(),
        })
    }

    /// Bytes written so far, the header included (what a checkpoint records).
    pub fn len(&self) -> u64 {
        self.file.contents_len()
    }

    /// Whether nothing at all was written (never: the header is written at creation).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Append one whole row. An error names the file (a full disk, for instance).
    pub fn write(&mut self, row: &Row) -> Result<(), OutputError> {
        self.line.clear();
        push_csv_line(row, &mut self.line);
        self.line.push('\n');
        Ok(self.file.append(self.line.as_bytes())?)
    }

    /// Ends the file: cuts it to its rows. Dropping the writer does the same, without the
    /// error; later writes fail.
    pub fn finish(&mut self) -> Result<(), OutputError> {
        Ok(self.file.finish()?)
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        self.file.path()
    }
}

/// A trajectory file read back.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// Column names.
    pub columns: Vec<String>,
    /// Rows of values.
    pub rows: Vec<Vec<f64>>,
}

impl Trajectory {
    /// Read a trajectory CSV.
    /// The zero tail of a file whose writer was killed (or is still writing) and the
    /// incomplete line before it are ignored ([`TrajectoryWriter`]).
    pub fn read(path: &Path) -> Result<Trajectory, OutputError> {
        let bytes = std::fs::read(path).map_err(io_error(path, "read"))?;
        let text =
            std::str::from_utf8(whole_lines(&bytes)).map_err(|cause| OutputError::NotUtf8 {
                path: path.to_path_buf(),
                cause,
            })?;
        let mut lines = text.lines();
        let header = lines.next().ok_or_else(|| OutputError::Empty {
            path: path.to_path_buf(),
        })?;
        let columns: Vec<String> = header.split(',').map(str::to_string).collect();
        let mut rows = Vec::new();
        for (n, line) in lines.enumerate() {
            let vals: Result<Vec<f64>, _> = line.split(',').map(str::parse::<f64>).collect();
            let vals = vals.map_err(|cause| OutputError::Number {
                path: path.to_path_buf(),
                line: n + 2,
                cause,
            })?;
            if vals.len() != columns.len() {
                return Err(OutputError::Width {
                    path: path.to_path_buf(),
                    line: n + 2,
                    values: vals.len(),
                    columns: columns.len(),
                });
            }
            rows.push(vals);
        }
        Ok(Trajectory { columns, rows })
    }

    /// Values of the columns whose names start with `prefix` followed by a digit, in one row.
    pub fn group(&self, row: usize, prefix: &str) -> Vec<f64> {
        self.columns
            .iter()
            .enumerate()
            .filter(|(_, c)| {
                c.strip_prefix(prefix).is_some_and(|rest| {
                    rest.chars().all(|ch| ch.is_ascii_digit()) && !rest.is_empty()
                })
            })
            .map(|(j, _)| self.rows[row][j])
            .collect()
    }

    /// Largest `|u_i|` over all rows.
    pub fn max_abs_u(&self) -> f64 {
        (0..self.rows.len())
            .flat_map(|r| self.group(r, "u"))
            .fold(0.0, |m, x| m.max(x.abs()))
    }
}

/// What the summary needs from one agent's run.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentOutcome {
    /// Agent id.
    pub id: u32,
    /// Final output.
    pub y_final: Vec<f64>,
    /// Final estimate.
    pub varpi_final: Vec<f64>,
    /// Largest `|u_i|` over the run.
    pub max_abs_u: f64,
    /// Last time reached.
    pub t_final: f64,
}

impl AgentOutcome {
    /// From in-memory rows and the engine's peak input.
    pub fn from_rows(id: u32, rows: &[Row], peak_u: f64) -> Self {
        let last = rows.last().expect("at least the initial row");
        let logged = rows
            .iter()
            .flat_map(|r| r.u.iter())
            .fold(0.0f64, |m, x| m.max(x.abs()));
        AgentOutcome {
            id,
            y_final: last.y.clone(),
            varpi_final: last.varpi.clone(),
            max_abs_u: logged.max(peak_u),
            t_final: last.t,
        }
    }

    /// Read agent `id`'s trajectory file `dir/agent-<id>.csv` and its outcome. Every error,
    /// a trajectory without rows included, names the file.
    pub fn read(dir: &Path, id: u32) -> Result<(Trajectory, AgentOutcome), OutputError> {
        let path = dir.join(csv_name(id));
        let trajectory = Trajectory::read(&path)?;
        let outcome = AgentOutcome::from_trajectory(id, &trajectory).map_err(|e| match e {
            OutputError::NoRows { id, .. } => OutputError::NoRows {
                id,
                path: Some(path),
            },
            other => other,
        })?;
        Ok((trajectory, outcome))
    }

    /// From a trajectory read back (see [`AgentOutcome::read`] for one read from a file).
    pub fn from_trajectory(id: u32, t: &Trajectory) -> Result<Self, OutputError> {
        let last = t
            .rows
            .len()
            .checked_sub(1)
            .ok_or(OutputError::NoRows { id, path: None })?;
        Ok(AgentOutcome {
            id,
            y_final: t.group(last, "y"),
            varpi_final: t.group(last, "varpi"),
            max_abs_u: t.max_abs_u(),
            t_final: t.rows[last][0],
        })
    }
}

/// One agent's entry in `summary.json`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct AgentSummary {
    /// Agent id.
    pub id: u32,
    /// Time of the agent's last trajectory row: `t_end`, or for a run that stopped early the
    /// time of its last finite state (the last completed tick).
    pub t_final: f64,
    /// Final output (the last finite one if the run stopped early).
    pub y_final: Vec<f64>,
    /// Final estimate `varpi_i` (the last finite one if the run stopped early).
    pub varpi_final: Vec<f64>,
    /// `z*` plus the agent's formation offset.
    pub target: Vec<f64>,
    /// `||y_final - target||`.
    pub output_error: f64,
    /// `||varpi_final - z*||`.
    pub varpi_error: f64,
    /// Largest `|u_i|` over the run.
    pub max_abs_u: f64,
}

/// One recovery of a run (`summary.json`'s `restarts`): a process failed, every process was
/// restarted from the global checkpoint, and the run went on.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct RestartRecord {
    /// The process at fault: `coordinator` or `agent <id>`.
    pub process: String,
    /// The tick in progress at the fault (the coordinator's record of it; when the
    /// coordinator itself failed, the last tick its progress showed).
    pub tick: u64,
    /// The start time of that tick.
    pub t: f64,
    /// What happened, as the coordinator or the launcher said it.
    pub cause: String,
    /// Ticks computed again: from the global checkpoint to the tick in progress.
    pub rolled_back_ticks: u64,
    /// Wall seconds from the fault's detection to the first tick completed after it
    /// (`null` if the run did not get that far).
    pub recovery_seconds: Option<f64>,
}

/// The facts of a run that need no private data: what the coordinator (or the simulator)
/// knows. The coordinator writes exactly this as its `summary.json`; the after-run analysis
/// extends it into a [`Summary`].
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct RunRecord {
    /// Scenario name.
    pub scenario: String,
    /// `"in-process"` or `"processes"`.
    pub mode: RunMode,
    /// Number of agents.
    pub agents: usize,
    /// Topology name.
    pub topology: String,
    /// `lambda_2` of the Laplacian.
    pub lambda_2: f64,
    /// `lambda_N` of the Laplacian.
    pub lambda_n: f64,
    /// Prescribed time.
    #[serde(rename = "T")]
    pub big_t: f64,
    /// Initial time.
    pub t0: f64,
    /// Scheduled end time.
    pub t_end: f64,
    /// Ticks in the schedule (an adaptive schedule: the ticks the run made, as `ticks`).
    pub scheduled_ticks: usize,
    /// Completed ticks (an adaptive schedule: every attempt, accepted or rejected).
    pub ticks: usize,
    /// Ticks whose step was kept: every tick of a fixed schedule, the accepted attempts of an
    /// adaptive one (one trajectory row each).
    #[serde(default)]
    pub accepted_steps: usize,
    /// Adaptive schedule: attempts whose step was rejected (by the agents' largest error
    /// norm) and redone; 0 for a fixed schedule.
    #[serde(default)]
    pub rejected_steps: usize,
    /// Completed exchange rounds.
    pub rounds: usize,
    /// Wall time of the run.
    pub wall_seconds: f64,
    /// The agent that stopped the run, if any.
    pub failure: Option<Failure>,
    /// `launch --restarts`: every recovery of the run from its global checkpoint, in order
    /// (empty for a run that needed none).
    #[serde(default)]
    pub restarts: Vec<RestartRecord>,
    /// Absolute path of the scenario directory, so that after-run tools (`coordinator
    /// report`) find the scenario by themselves (absent from older summaries).
    #[serde(default)]
    pub scenario_dir: Option<PathBuf>,
    /// Absolute path of the topology file the run used.
    #[serde(default)]
    pub topology_file: Option<PathBuf>,
    /// The public scenario fields in effect for the run, command-line overrides applied.
    #[serde(default)]
    pub scenario_spec: Option<PublicSpec>,
    /// The transport between the processes (`"iceoryx2"` or `"zenoh"`; absent in-process).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub transport: Option<TransportKind>,
    /// The round protocol of a multi-process run (`"per-tick"` or `"per-stage"`; absent
    /// in-process, where the simulator drives stage by stage).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub protocol: Option<Protocol>,
    /// Ids of the agents whose private files were not where the summary was made: the
    /// centralised fields (`z_star`, errors) are then left out.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub private_files_missing: Vec<u32>,
    /// A run paced in real time: how it kept real time (absent at full speed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pace: Option<crate::clock_log::PaceRecord>,
    /// `end.policy` of the run: `"stop"` (also when a summary has none) or `"hold"`.
    #[serde(default)]
    pub end_policy: EndPolicy,
    /// `hold`: the time the run holds until (`t_end` is where the generator stopped).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hold_until: Option<f64>,
    /// `hold`: the ticks of the hold phase (counted in `scheduled_ticks`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hold_ticks: Option<usize>,
    /// `coordinator launch`: where the run's processes ran and why (absent in-process and
    /// from `coordinator run` alone).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub placement: Option<PlacementRecord>,
}

/// How a launch placed its processes: the placement asked for, the one used, and the handoff
/// probe that decided `auto` (absent when nothing was measured: another placement was asked
/// for, the run had one core, or its processes are multi-threaded).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct PlacementRecord {
    /// `--placement` as given (`auto`, `one-core`, `spread`, `scheduler`).
    #[serde(with = "placement_name")]
    pub requested: Placement,
    /// The placement the processes got.
    #[serde(with = "placement_name")]
    pub resolved: Placement,
    /// Microseconds per wake-up between two threads on the run's first core (`null`: not
    /// measured).
    #[serde(default)]
    pub probe_same_core_us: Option<f64>,
    /// Microseconds per wake-up between threads on the run's first and second cores.
    #[serde(default)]
    pub probe_cross_core_us: Option<f64>,
}

/// A [`Placement`] in `summary.json`: its name ([`Placement::name`], read back by its
/// `FromStr`).
mod placement_name {
    use dptco_os::placement::Placement;
    use serde::{de::Error as _, Deserialize, Deserializer, Serializer};

    /// Writes the placement's name.
    pub fn serialize<S: Serializer>(placement: &Placement, out: S) -> Result<S::Ok, S::Error> {
        out.serialize_str(placement.name())
    }

    /// Reads a placement from its name; another name is an error that lists the names.
    pub fn deserialize<'de, D: Deserializer<'de>>(input: D) -> Result<Placement, D::Error> {
        let name = String::deserialize(input)?;
        name.parse().map_err(D::Error::custom)
    }
}

/// How a run's agents ran: `summary.json`'s `mode`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RunMode {
    /// Every agent in the one process of `coordinator simulate`.
    InProcess,
    /// One process per agent and a coordinator process (`coordinator run`, `launch`).
    Processes,
}

impl RunMode {
    /// The mode's name in `summary.json`.
    pub fn name(self) -> &'static str {
        match self {
            RunMode::InProcess => "in-process",
            RunMode::Processes => "processes",
        }
    }
}

impl std::fmt::Display for RunMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The transport between a run's processes: `summary.json`'s `transport`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum TransportKind {
    /// iceoryx2 shared memory, one host.
    #[serde(rename = "iceoryx2")]
    Iceoryx2,
    /// zenoh over TCP, one host or several.
    #[serde(rename = "zenoh")]
    Zenoh,
}

impl TransportKind {
    /// The transport's name in `summary.json` (and on the command line).
    pub fn name(self) -> &'static str {
        match self {
            TransportKind::Iceoryx2 => "iceoryx2",
            TransportKind::Zenoh => "zenoh",
        }
    }
}

impl std::fmt::Display for TransportKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl RunRecord {
    /// The record of a run of `scenario`.
    pub fn new(
        scenario: &Scenario,
        mode: RunMode,
        ticks: usize,
        rounds: usize,
        wall_seconds: f64,
        failure: Option<Failure>,
    ) -> Self {
        let spectrum = scenario.topology.spectrum();
        let schedule = scenario.schedule();
        let hold = scenario.hold_from().map(|(t_end, _)| {
            let ticks = schedule.ticks.iter().filter(|t| t.t >= t_end).count();
            (scenario.spec.end.hold_until, ticks)
        });
        RunRecord {
            scenario: scenario.spec.name.clone(),
            mode,
            agents: scenario.topology.n(),
            topology: scenario.topology.name().to_string(),
            lambda_2: spectrum.lambda_2,
            lambda_n: spectrum.lambda_n,
            big_t: scenario.spec.big_t,
            t0: scenario.spec.t0,
            t_end: scenario.t_end(),
            scheduled_ticks: if schedule.is_adaptive() {
                ticks
            } else {
                schedule.len()
            },
            ticks,
            accepted_steps: ticks,
            rejected_steps: 0,
            rounds,
            wall_seconds,
            failure,
            restarts: Vec::new(),
            scenario_dir: Some(absolute(&scenario.dir)),
            topology_file: Some(absolute(&scenario.topology_file)),
            scenario_spec: Some(scenario.spec.clone()),
            transport: None,
            protocol: None,
            private_files_missing: Vec::new(),
            pace: None,
            end_policy: scenario.spec.end.policy,
            hold_until: hold.and_then(|(until, _)| until),
            hold_ticks: hold.map(|(_, ticks)| ticks),
            placement: None,
        }
    }

    /// Read a record (or a full summary) from `summary.json`.
    pub fn read(path: &Path) -> Result<RunRecord, OutputError> {
        let text = std::fs::read_to_string(path).map_err(io_error(path, "read"))?;
        serde_json::from_str(&text).map_err(|cause| OutputError::Json {
            path: path.to_path_buf(),
            cause,
        })
    }
}

/// `path` made absolute (symbolic links resolved where the path exists).
fn absolute(path: &Path) -> PathBuf {
    std::fs::canonicalize(path)
        .or_else(|_| std::path::absolute(path))
        .unwrap_or_else(|_| path.to_path_buf())
}

/// `summary.json` after the analysis.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Summary {
    /// What the run itself recorded.
    #[serde(flatten)]
    pub run: RunRecord,
    /// Earliest last time reached over the agents (equals `t_end` unless the run stopped early).
    pub t_reached: f64,
    /// Centralised optimum.
    pub z_star: Vec<f64>,
    /// Per-agent results.
    pub per_agent: Vec<AgentSummary>,
    /// Largest output error.
    pub max_output_error: f64,
    /// Largest estimate error.
    pub max_varpi_error: f64,
    /// Design-condition warnings.
    pub warnings: Vec<String>,
}

/// Write `summary.json` (a [`Summary`] or a [`RunRecord`]) into `dir`; returns its path.
pub fn write_summary(dir: &Path, summary: &impl Serialize) -> Result<PathBuf, OutputError> {
    let path = dir.join(SUMMARY_FILE);
    let text = match serde_json::to_string_pretty(summary) {
        Ok(text) => text,
        Err(cause) => return Err(OutputError::Serialise { path, cause }),
    };
    std::fs::write(&path, text + "\n").map_err(io_error(&path, "write"))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("dptco-output-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    /// The message of reading `text` as agent 4's trajectory.
    fn read_error(dir: &Path, text: &[u8]) -> (PathBuf, String) {
        let path = dir.join(csv_name(4));
        std::fs::write(&path, text).unwrap();
        (path, AgentOutcome::read(dir, 4).unwrap_err().to_string())
    }

    #[test]
    fn trajectory_errors_name_the_file_and_the_line() {
        let dir = scratch("trajectory");
        let missing = AgentOutcome::read(&dir, 4).unwrap_err().to_string();
        let path = dir.join("agent-4.csv");
        assert!(
            missing.starts_with(&format!("{}: cannot read: ", path.display())),
            "{missing}"
        );
        let cases: [(&[u8], &str); 5] = [
            (b"", "empty file"),
            (b"t,mu\n0.0,1.0\n0.5,x\n", "line 3: invalid float literal"),
            (b"t,mu\n0.0\n", "line 2: 1 values for 2 columns"),
            (b"t,mu\n\xff\n", "not UTF-8"),
            (b"t,mu\n", "agent 4: trajectory has no rows"),
        ];
        for (text, what) in cases {
            let (path, message) = read_error(&dir, text);
            let expected = format!("{}: {what}", path.display());
            assert!(message.starts_with(&expected), "{message}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_trajectory_being_written_is_refused_to_a_second_writer_and_left_intact() {
        let dir = scratch("second-writer");
        let row = Row {
            t: 0.0,
            mu: 1.0,
            y: vec![1.0],
            varpi: vec![2.0],
            u: vec![],
            theta_hat: None,
            p: vec![0.0],
            x: vec![],
        };
        let mut first = TrajectoryWriter::create(&dir, 4, &row).unwrap();
        first.write(&row).unwrap();
        let second = TrajectoryWriter::create(&dir, 4, &row).err().unwrap();
        assert!(matches!(second, OutputError::InUse { .. }), "{second:?}");
        assert!(
            second
                .to_string()
                .starts_with(&format!("{}: is being written", first.path().display())),
            "{second}"
        );
        first.finish().unwrap();
        let text = std::fs::read_to_string(first.path()).unwrap();
        assert_eq!(text.lines().count(), 2, "{text}");
        drop(first);
        // Once the first writer is gone the file may be rewritten.
        let mut again = TrajectoryWriter::create(&dir, 4, &row).unwrap();
        again.finish().unwrap();
        let text = std::fs::read_to_string(again.path()).unwrap();
        assert_eq!(text.lines().count(), 1, "{text}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn summary_errors_name_the_file() {
        let dir = scratch("summary");
        let path = dir.join(SUMMARY_FILE);
        let missing = RunRecord::read(&path).unwrap_err().to_string();
        assert!(
            missing.starts_with(&format!("{}: cannot read: ", path.display())),
            "{missing}"
        );
        std::fs::write(&path, "{\"scenario\": 3}").unwrap();
        let invalid = RunRecord::read(&path).unwrap_err();
        assert!(matches!(invalid, OutputError::Json { .. }), "{invalid:?}");
        assert!(
            invalid
                .to_string()
                .starts_with(&format!("{}: ", path.display())),
            "{invalid}"
        );
        let unwritable = write_summary(&dir.join("no-such-dir"), &1).unwrap_err();
        let expected = format!(
            "{}: cannot write: ",
            dir.join("no-such-dir").join(SUMMARY_FILE).display()
        );
        assert!(
            unwritable.to_string().starts_with(&expected),
            "{unwritable}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
