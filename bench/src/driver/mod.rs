//! The benchmark driver behind `dptco-bench` (and `scripts/bench.sh`): runs every
//! measurement as separate processes, repeats it, and collects the results.
//!
//! Measurements are taken in *groups*: the programs a figure compares run back to back, in
//! a rotating order, once per repetition, so that each ratio is taken side by side. A group
//! during which other work on the machine used more than [`Ctx::max_foreign`] of its CPU
//! time is repeated (up to [`Ctx::retries`] times); a sample that stays busy is kept and
//! flagged.

pub mod accuracy;
pub mod auto;
pub mod profile;
pub mod report;
pub mod round;
pub mod scaling;

use crate::floor::{Outcome, Transport};
use crate::measure::{self, Usage};
use crate::procs::Memory;
use anyhow::{anyhow, Context, Result};
use dptco_os::placement::Placement;
use dptco_os::sched::Scheduling;
use serde::Serialize;
use std::cell::Cell;
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

/// Settings and paths of one benchmark session.
#[derive(Debug)]
pub struct Ctx {
    /// Workspace root (scenarios, topologies).
    pub root: PathBuf,
    /// Directory of the release binaries (`coordinator`, `agent`, `round-floor`).
    pub bin: PathBuf,
    /// Scratch directory for generated scenarios and run outputs.
    pub work: PathBuf,
    /// Repetitions of every measurement.
    pub reps: usize,
    /// Short version: fewer repetitions and configurations.
    pub quick: bool,
    /// The launcher's default placement.
    pub placement: Placement,
    /// The launcher's default scheduling policy.
    pub scheduling: Scheduling,
    /// A group is repeated when other work used more than this share of the machine's CPU.
    pub max_foreign: f64,
    /// How often a busy group is repeated at most.
    pub retries: usize,
    /// Pause before repeating a busy group.
    pub backoff: Duration,
    runs: Cell<usize>,
    repeated: Cell<usize>,
}

impl Ctx {
    /// A session; `work` is emptied.
    pub fn new(
        root: PathBuf,
        bin: PathBuf,
        work: PathBuf,
        reps: usize,
        quick: bool,
    ) -> Result<Ctx> {
        let _ = std::fs::remove_dir_all(&work);
        std::fs::create_dir_all(work.join("runs"))
            .with_context(|| format!("cannot create {}", work.display()))?;
        Ok(Ctx {
            root,
            bin,
            work,
            reps,
            quick,
            placement: Placement::default(),
            scheduling: Scheduling::default(),
            max_foreign: 0.15,
            retries: if quick { 1 } else { 3 },
            backoff: Duration::from_secs(if quick { 3 } else { 10 }),
            runs: Cell::new(0),
            repeated: Cell::new(0),
        })
    }

    /// The launcher's defaults: [`Ctx::placement`] with [`Ctx::scheduling`].
    pub fn setup(&self) -> Setup {
        Setup {
            placement: self.placement,
            scheduling: self.scheduling,
        }
    }

    /// How many groups were repeated because the machine was busy.
    pub fn repeated_groups(&self) -> usize {
        self.repeated.get()
    }

    /// A shipped scenario directory.
    pub fn scenario(&self, name: &str) -> PathBuf {
        self.root.join("scenarios").join(name)
    }

    /// A shipped topology file.
    pub fn topology(&self, name: &str) -> PathBuf {
        self.root.join("topologies").join(format!("{name}.toml"))
    }

    fn next_dir(&self, label: &str) -> PathBuf {
        let n = self.runs.get();
        self.runs.set(n + 1);
        let safe: String = label
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
            .collect();
        self.work.join("runs").join(format!("{n:04}-{safe}"))
    }

    /// Runs `program` once under `setup` and returns its sample.
    pub fn run(&self, program: &Program, setup: Setup, sample_memory: bool) -> Result<Sample> {
        let dir = self.next_dir(&program.label());
        std::fs::create_dir_all(&dir)?;
        let log = dir.join("stderr.log");
        match program {
            Program::Floor {
                transport,
                topology,
                rounds,
            } => {
                let mut cmd = self.floor_command(*transport, topology, *rounds, setup);
                let done = measure::run(&mut cmd, &log, false)?;
                let sample = floor_sample(program, done)?;
                let _ = std::fs::remove_dir_all(&dir);
                Ok(sample)
            }
            Program::Launch { scenario, args, .. } | Program::Simulate { scenario, args, .. } => {
                let launch = matches!(program, Program::Launch { .. });
                let out = dir.join("out");
                let mut cmd = self.coordinator_command(launch, setup, scenario, args, &out);
                let done = measure::run(&mut cmd, &log, launch && sample_memory)?;
                let summary = read_json(&out.join("summary.json"))?;
                let sample = coordinator_sample(program, setup, &summary, done, &out)?;
                if !program.keep_outputs() {
                    let _ = std::fs::remove_dir_all(&dir);
                }
                Ok(sample)
            }
        }
    }

    /// The `round-floor run` command of a floor program under `setup`.
    fn floor_command(
        &self,
        transport: Transport,
        topology: &Path,
        rounds: u64,
        setup: Setup,
    ) -> Command {
        let mut cmd = Command::new(self.bin.join("round-floor"));
        cmd.arg("run")
            .args(["--transport", transport.name()])
            .arg("--topology")
            .arg(topology)
            .args(["--rounds", &rounds.to_string()])
            .args(["--placement", setup.placement.name()])
            .args(["--scheduling", setup.scheduling.name()]);
        cmd
    }

    /// The `coordinator launch` (with `setup`) or `coordinator simulate` command of a
    /// scenario, writing to `out`.
    fn coordinator_command(
        &self,
        launch: bool,
        setup: Setup,
        scenario: &Path,
        args: &[OsString],
        out: &Path,
    ) -> Command {
        let mut cmd = Command::new(self.bin.join("coordinator"));
        if launch {
            cmd.arg("launch").arg("--quiet");
            cmd.args(["--placement", setup.placement.name()]);
            cmd.args(["--scheduling", setup.scheduling.name()]);
        } else {
            cmd.arg("simulate");
        }
        cmd.arg("--scenario").arg(scenario).arg("--out").arg(out);
        cmd.args(args);
        cmd
    }

    /// Runs `group` (one repetition of programs compared side by side) until other work used
    /// at most [`Ctx::max_foreign`] of the machine during every run of it, at most
    /// [`Ctx::retries`] extra times; the last attempt's samples are flagged `busy` if it was
    /// still busy.
    pub fn group(
        &self,
        name: &str,
        mut group: impl FnMut() -> Result<Vec<Sample>>,
    ) -> Result<Vec<Sample>> {
        let mut attempt = 0;
        loop {
            let mut samples = group()?;
            let busiest = samples
                .iter()
                .map(|s| s.usage.foreign_share)
                .fold(0.0, f64::max);
            if busiest <= self.max_foreign || attempt >= self.retries {
                if busiest > self.max_foreign {
                    for s in &mut samples {
                        s.busy = s.usage.foreign_share > self.max_foreign;
                    }
                    eprintln!(
                        "  {name}: other work used {:.0}% of the CPU; kept and flagged",
                        100.0 * busiest
                    );
                }
                return Ok(samples);
            }
            attempt += 1;
            self.repeated.set(self.repeated.get() + 1);
            eprintln!(
                "  {name}: other work used {:.0}% of the CPU (load {:.2}); repeating in {:?}",
                100.0 * busiest,
                measure::load1(),
                self.backoff
            );
            std::thread::sleep(self.backoff);
        }
    }
}

/// The sample of a floor program from its run (`round-floor` prints its outcome as JSON).
fn floor_sample(program: &Program, done: measure::Finished) -> Result<Sample> {
    let outcome: Outcome = serde_json::from_str(done.stdout.trim())
        .with_context(|| format!("round-floor output {:?}", done.stdout))?;
    Ok(Sample {
        program: program.label(),
        placement: outcome.placement,
        scheduling: outcome.scheduling,
        agents: outcome.agents,
        rounds: outcome.rounds,
        loop_seconds: outcome.wall_seconds,
        us_per_round: outcome.us_per_round,
        max_varpi_error: None,
        agent_memory: outcome.agent_memory,
        usage: done.usage,
        busy: false,
        probe_us: None,
        out: None,
    })
}

/// The sample of a `coordinator launch` or `simulate` run under `setup` from its
/// `summary.json` (in `out`).
fn coordinator_sample(
    program: &Program,
    setup: Setup,
    summary: &serde_json::Value,
    done: measure::Finished,
    out: &Path,
) -> Result<Sample> {
    let launch = matches!(program, Program::Launch { .. });
    let rounds = summary["rounds"]
        .as_u64()
        .ok_or_else(|| anyhow!("summary without rounds in {}", out.display()))?;
    let loop_seconds = summary["wall_seconds"].as_f64().unwrap_or(f64::NAN);
    let agent_memory = done.memory.map(|m| m.named("agent")).unwrap_or_default();
    let agents = summary["agents"].as_u64().unwrap_or(0) as usize;
    let placed = &summary["placement"];
    let probe_us = match (
        placed["probe_same_core_us"].as_f64(),
        placed["probe_cross_core_us"].as_f64(),
    ) {
        (Some(same), Some(cross)) => Some([same, cross]),
        _ => None,
    };
    Ok(Sample {
        program: program.label(),
        placement: match placed["resolved"].as_str() {
            _ if !launch => "in-process".to_owned(),
            Some(resolved) => resolved.to_owned(),
            None => setup.placement.resolve(agents).name().to_owned(),
        },
        scheduling: setup.scheduling.name().to_owned(),
        agents,
        rounds,
        loop_seconds,
        us_per_round: 1e6 * loop_seconds / rounds.max(1) as f64,
        max_varpi_error: summary["max_varpi_error"].as_f64(),
        agent_memory,
        usage: done.usage,
        busy: false,
        probe_us,
        out: program.keep_outputs().then(|| out.to_path_buf()),
    })
}

/// Reads a JSON file.
pub fn read_json(path: &Path) -> Result<serde_json::Value> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    Ok(serde_json::from_str(&text)?)
}

/// One measured program.
#[derive(Debug, Clone)]
pub enum Program {
    /// `round-floor run`.
    Floor {
        /// Transport.
        transport: Transport,
        /// Topology file.
        topology: PathBuf,
        /// Rounds to time.
        rounds: u64,
    },
    /// `coordinator launch` (the full multi-process runtime).
    Launch {
        /// Label in the results.
        label: String,
        /// Scenario directory.
        scenario: PathBuf,
        /// Further flags (`--topology`, `--eps`, ...).
        args: Vec<OsString>,
        /// Keep the output directory (trajectories) after the run.
        keep: bool,
    },
    /// `coordinator simulate` (the same computation in one process).
    Simulate {
        /// Label in the results.
        label: String,
        /// Scenario directory.
        scenario: PathBuf,
        /// Further flags.
        args: Vec<OsString>,
        /// Keep the output directory after the run.
        keep: bool,
    },
}

impl Program {
    /// The name the results use for this program.
    pub fn label(&self) -> String {
        match self {
            Program::Floor { transport, .. } => transport.name().to_owned(),
            Program::Launch { label, .. } | Program::Simulate { label, .. } => label.clone(),
        }
    }

    fn keep_outputs(&self) -> bool {
        match self {
            Program::Floor { .. } => false,
            Program::Launch { keep, .. } | Program::Simulate { keep, .. } => *keep,
        }
    }
}

/// One measurement of one program.
#[derive(Debug, Clone, Serialize)]
pub struct Sample {
    /// Program label.
    pub program: String,
    /// Placement (or `in-process`).
    pub placement: String,
    /// Scheduling policy.
    pub scheduling: String,
    /// Number of agents.
    pub agents: usize,
    /// Rounds run.
    pub rounds: u64,
    /// Wall time of the rounds (after start-up), as the program measured it.
    pub loop_seconds: f64,
    /// `1e6 loop_seconds / rounds`.
    pub us_per_round: f64,
    /// Largest generator error at the end (runtime runs).
    pub max_varpi_error: Option<f64>,
    /// Memory of every agent process (floor programs: just before the stop; runtime: peak of
    /// samples every 100 ms, when sampled).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub agent_memory: Vec<Memory>,
    /// Resources of the whole process tree, launch to exit.
    pub usage: Usage,
    /// Other work used more than the threshold share of the CPU during this sample.
    pub busy: bool,
    /// A launch under `--placement auto`: its handoff probe, microseconds per same-core and
    /// per cross-core wake-up (`summary.json`, `placement`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub probe_us: Option<[f64; 2]>,
    /// Output directory, when kept.
    #[serde(skip)]
    pub out: Option<PathBuf>,
}

/// `Stat` of the `us_per_round` of the samples labelled `program`.
pub fn us_stat(samples: &[Sample], program: &str) -> Option<crate::stats::Stat> {
    let v: Vec<f64> = samples
        .iter()
        .filter(|s| s.program == program)
        .map(|s| s.us_per_round)
        .collect();
    crate::stats::Stat::of(&v)
}

/// Rotates `items` left by `by` (the order of a group changes from one repetition to the
/// next, so that no program always runs first or last).
pub fn rotated<T: Clone>(items: &[T], by: usize) -> Vec<T> {
    if items.is_empty() {
        return Vec::new();
    }
    let k = by % items.len();
    items[k..].iter().chain(&items[..k]).cloned().collect()
}

/// Runs every program once, in order, under one setup.
pub fn run_all(
    ctx: &Ctx,
    programs: &[Program],
    setup: Setup,
    sample_memory: bool,
) -> Result<Vec<Sample>> {
    programs
        .iter()
        .map(|p| ctx.run(p, setup, sample_memory))
        .collect()
}

/// Where and how the processes of a measured run are scheduled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Setup {
    /// Cores.
    pub placement: Placement,
    /// Kernel scheduling policy.
    pub scheduling: Scheduling,
}

impl Setup {
    /// The setup a run of `agents` agents gets ([`Placement::resolve`]).
    pub fn resolve(self, agents: usize) -> Setup {
        Setup {
            placement: self.placement.resolve(agents),
            ..self
        }
    }

    /// `<placement>/<scheduling>`, e.g. `one-core/batch`.
    pub fn name(self) -> String {
        format!("{}/{}", self.placement, self.scheduling)
    }
}

impl std::fmt::Display for Setup {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.name())
    }
}
