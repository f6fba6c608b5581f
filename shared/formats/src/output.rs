//! Run outputs: per-agent trajectory files (`agent-<id>.csv`) and `summary.json`.
//!
//! CSV columns: `t, mu, y1..ym, varpi1..varpim, u1..un`, plus `theta_hat` for Section VI
//! agents, then the agent's private generator multiplier `p1..pm` and its plant states
//! `x2_1..x2_n, .., xm_1..xm_n` (block `x1` is `y`). Numbers are written in Rust's shortest
//! round-trip form, so reading a file back gives the exact `f64` values (the equivalence
//! tests rely on it). Rows are copied into a shared mapping of the file ([`TrajectoryWriter`]),
//! so a killed agent's file keeps every completed tick; the zero tail it leaves is cut by
//! [`trim_zero_tail`], and [`Trajectory::read`] ignores it.

use crate::append_file::AppendFile;
pub use crate::append_file::{trim_zero_tail, whole_lines};
use crate::conditions;
use crate::scenario::{PrivateSpec, PublicSpec, Scenario};
use dptco_engine::engine::Row;
use dptco_engine::solver;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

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

/// Writes one agent's trajectory file row by row, through an [`AppendFile`]: a row costs no
/// system call and is in the file (in the page cache) as soon as [`TrajectoryWriter::write`]
/// returns, so a killed agent's file keeps every completed row; [`trim_zero_tail`] then cuts
/// the zero tail the kill leaves.
pub struct TrajectoryWriter {
    file: AppendFile,
    path: PathBuf,
    /// The line being written, reused from row to row.
    line: String,
}

impl TrajectoryWriter {
    /// Create `dir/agent-<id>.csv` and write the header for rows shaped like `first`.
    pub fn create(dir: &Path, id: u32, first: &Row) -> std::io::Result<Self> {
        let path = dir.join(csv_name(id));
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(&path)?;
        let header = format!("{}\n", csv_header(first));
        file.write_all(header.as_bytes())?;
        Ok(TrajectoryWriter {
            file: AppendFile::new(file, header.len() as u64),
            path,
            line: String::new(),
        })
    }

    /// Append one whole row. An error names the file (a full disk, for instance).
    pub fn write(&mut self, row: &Row) -> std::io::Result<()> {
        self.line.clear();
        push_csv_line(row, &mut self.line);
        self.line.push('\n');
        self.file
            .append(self.line.as_bytes())
            .map_err(|e| std::io::Error::new(e.kind(), format!("{}: {e}", self.path.display())))
    }

    /// Ends the file: cuts it to its rows. Dropping the writer does the same, without the
    /// error; later writes fail.
    pub fn finish(&mut self) -> std::io::Result<()> {
        self.file
            .finish()
            .map_err(|e| std::io::Error::new(e.kind(), format!("{}: {e}", self.path.display())))
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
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
    pub fn read(path: &Path) -> Result<Trajectory, String> {
        let bytes =
            std::fs::read(path).map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
        let text = std::str::from_utf8(whole_lines(&bytes))
            .map_err(|e| format!("{}: not UTF-8: {e}", path.display()))?;
        let mut lines = text.lines();
        let header = lines
            .next()
            .ok_or_else(|| format!("{}: empty file", path.display()))?;
        let columns: Vec<String> = header.split(',').map(str::to_string).collect();
        let mut rows = Vec::new();
        for (n, line) in lines.enumerate() {
            let vals: Result<Vec<f64>, _> = line.split(',').map(str::parse::<f64>).collect();
            let vals = vals.map_err(|e| format!("{}: line {}: {e}", path.display(), n + 2))?;
            if vals.len() != columns.len() {
                return Err(format!(
                    "{}: line {}: {} values for {} columns",
                    path.display(),
                    n + 2,
                    vals.len(),
                    columns.len()
                ));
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

    /// From a trajectory file.
    pub fn from_trajectory(id: u32, t: &Trajectory) -> Result<Self, String> {
        let last = t
            .rows
            .len()
            .checked_sub(1)
            .ok_or_else(|| format!("agent {id}: trajectory has no rows"))?;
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

/// An agent failure: which agent stopped the run, at which round, and why. The one failure
/// type of the system: the coordinator, the simulator and `summary.json` all use it.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Failure {
    /// Agent id.
    pub agent: u32,
    /// Tick.
    pub tick: u64,
    /// Stage.
    pub stage: u32,
    /// What happened.
    pub message: String,
}

/// The facts of a run that need no private data: what the coordinator (or the simulator)
/// knows. The coordinator writes exactly this as its `summary.json`; the after-run analysis
/// extends it into a [`Summary`].
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct RunRecord {
    /// Scenario name.
    pub scenario: String,
    /// `"in-process"` or `"processes"`.
    pub mode: String,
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
    /// Ticks in the schedule.
    pub scheduled_ticks: usize,
    /// Completed ticks.
    pub ticks: usize,
    /// Completed exchange rounds.
    pub rounds: usize,
    /// Wall time of the run.
    pub wall_seconds: f64,
    /// The agent that stopped the run, if any.
    pub failure: Option<Failure>,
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
}

impl RunRecord {
    /// The record of a run of `scenario`.
    pub fn new(
        scenario: &Scenario,
        mode: &str,
        ticks: usize,
        rounds: usize,
        wall_seconds: f64,
        failure: Option<Failure>,
    ) -> Self {
        let spectrum = scenario.topology.spectrum();
        RunRecord {
            scenario: scenario.spec.name.clone(),
            mode: mode.to_string(),
            agents: scenario.topology.n(),
            topology: scenario.topology.name().to_string(),
            lambda_2: spectrum.lambda_2,
            lambda_n: spectrum.lambda_n,
            big_t: scenario.spec.big_t,
            t0: scenario.spec.t0,
            t_end: scenario.t_end(),
            scheduled_ticks: scenario.schedule().len(),
            ticks,
            rounds,
            wall_seconds,
            failure,
            scenario_dir: Some(absolute(&scenario.dir)),
            topology_file: Some(absolute(&scenario.topology_file)),
            scenario_spec: Some(scenario.spec.clone()),
        }
    }

    /// Read a record (or a full summary) from `summary.json`.
    pub fn read(path: &Path) -> Result<RunRecord, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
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

fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// Build the summary: solve for `z*` centrally (reads every private objective), compare.
pub fn summarize(
    scenario: &Scenario,
    privates: &[PrivateSpec],
    outcomes: &[AgentOutcome],
    run: RunRecord,
) -> Result<Summary, String> {
    let objectives: Vec<_> = privates.iter().map(|p| p.objective.clone()).collect();
    let m = scenario.spec.dimension;
    let start: Vec<f64> = (0..m)
        .map(|c| {
            privates.iter().map(|p| p.generator.varpi0[c]).sum::<f64>() / privates.len() as f64
        })
        .collect();
    let opt =
        solver::solve(&objectives, &start).ok_or("the centralised solver did not converge")?;
    let constants = conditions::generator_constants(scenario, privates, &opt.z);
    let warnings = conditions::warnings(scenario, privates, &constants);
    let mut per_agent = Vec::new();
    for (p, o) in privates.iter().zip(outcomes) {
        let target: Vec<f64> = opt
            .z
            .iter()
            .zip(p.objective.output_offset())
            .map(|(z, w)| z + w)
            .collect();
        per_agent.push(AgentSummary {
            id: o.id,
            t_final: o.t_final,
            output_error: distance(&o.y_final, &target),
            varpi_error: distance(&o.varpi_final, &opt.z),
            y_final: o.y_final.clone(),
            varpi_final: o.varpi_final.clone(),
            target,
            max_abs_u: o.max_abs_u,
        });
    }
    Ok(Summary {
        run,
        t_reached: outcomes
            .iter()
            .map(|o| o.t_final)
            .fold(f64::INFINITY, f64::min),
        z_star: opt.z,
        max_output_error: per_agent.iter().map(|a| a.output_error).fold(0.0, f64::max),
        max_varpi_error: per_agent.iter().map(|a| a.varpi_error).fold(0.0, f64::max),
        per_agent,
        warnings,
    })
}

/// Write `summary.json` (a [`Summary`] or a [`RunRecord`]) into `dir`.
pub fn write_summary(dir: &Path, summary: &impl Serialize) -> std::io::Result<PathBuf> {
    let path = dir.join("summary.json");
    let text = serde_json::to_string_pretty(summary).map_err(std::io::Error::other)?;
    std::fs::write(&path, text + "\n")?;
    Ok(path)
}
