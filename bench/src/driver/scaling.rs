//! Scaling with the number of agents (figure 3): `N = 6, 12, 24, 48, 96` on rings and on random
//! connected graphs, with scaffolded quadratic scenarios.
//!
//! Each graph gets a scenario from `coordinator scaffold` (seed 1). Its run is shortened with
//! `--eps` to a target number of rounds (about `60000 / N`, between 600 and 8000), since the
//! round cost does not depend on how close to `T` the run ends; the floors run the same
//! number of rounds on the same graph. One group per repetition runs the `iox`, `links`, `uds`
//! and `handoff` floors and the runtime; in the first repetition the runtime's agent processes are
//! sampled for their memory.

use super::{rotated, run_all, Ctx, Program, Sample};
use crate::floor::Transport;
use crate::procs::Memory;
use crate::stats::{self, Stat};
use anyhow::{Context, Result};
use dptco_formats::scenario::{Overrides, Scenario};
use dptco_formats::topology;
use serde::Serialize;
use std::collections::BTreeMap;
use std::ffi::OsString;
use std::path::PathBuf;
use std::process::Command;

/// Graph family.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Family {
    /// The cycle `1-2-...-N-1`.
    Ring,
    /// A random spanning tree plus extra edges (mean degree about 4), seed 1.
    Random,
}

impl Family {
    /// Name in the results.
    pub fn name(self) -> &'static str {
        match self {
            Family::Ring => "ring",
            Family::Random => "random",
        }
    }
}

/// Agent counts of the scaling figure.
pub const SIZES: [usize; 5] = [6, 12, 24, 48, 96];

/// A scaffolded scenario, shortened to a target number of rounds.
#[derive(Debug, Clone)]
pub struct Scaled {
    /// Graph family.
    pub family: Family,
    /// Number of agents.
    pub agents: usize,
    /// Directed neighbour links (sum of the degrees).
    pub links: usize,
    /// Scenario directory.
    pub dir: PathBuf,
    /// Topology file.
    pub topology: PathBuf,
    /// `--eps` that gives the target number of rounds.
    pub eps: f64,
    /// Rounds of the runtime's run.
    pub rounds: u64,
}

impl Scaled {
    /// The runtime on this scenario.
    pub fn launch(&self, label: &str) -> Program {
        Program::Launch {
            label: label.to_owned(),
            scenario: self.dir.clone(),
            args: vec!["--eps".into(), OsString::from(format!("{:?}", self.eps))],
            keep: false,
        }
    }

    /// A floor program on this graph with the same number of rounds.
    pub fn floor(&self, transport: Transport) -> Program {
        Program::Floor {
            transport,
            topology: self.topology.clone(),
            rounds: self.rounds,
        }
    }
}

/// Target number of rounds for `n` agents: about a second of rounds.
fn target_rounds(n: usize) -> u64 {
    (60_000 / n as u64).clamp(600, 8000)
}

/// The scaffolded scenario of `family` with `n` agents (written once per session).
pub fn scenario(ctx: &Ctx, family: Family, n: usize) -> Result<Scaled> {
    let base = ctx.work.join("scenarios");
    std::fs::create_dir_all(&base)?;
    let name = format!("{}{n}", family.name());
    let topo_file = base.join(format!("{name}.toml"));
    let dir = base.join(&name);
    if !dir.join("scenario.toml").exists() {
        let topo = match family {
            Family::Ring => topology::ring(n)?,
            Family::Random => {
                let p = if n > 2 {
                    (2.0 / (n as f64 - 2.0)).min(1.0)
                } else {
                    1.0
                };
                topology::random_connected(n, p, 1, false)?
            }
        };
        std::fs::write(&topo_file, topo.to_toml())?;
        let status = Command::new(ctx.bin.join("coordinator"))
            .arg("scaffold")
            .arg("--topology")
            .arg(&topo_file)
            .args(["--seed", "1", "--out"])
            .arg(&dir)
            .env("RUST_LOG", "warn")
            .status()
            .context("cannot run coordinator scaffold")?;
        anyhow::ensure!(status.success(), "coordinator scaffold failed for {name}");
    }
    let shipped = Scenario::load(&dir, &Overrides::default())?;
    let stages = shipped.spec.schedule.scheme.stages() as u64;
    let ticks = target_rounds(n).div_ceil(stages);
    let clock = shipped.clock();
    let s_target = (ticks as f64 - 1e-6) * shipped.spec.schedule.max_step;
    let horizon = shipped.horizon();
    let t_end = clock.t_of_s(s_target);
    let eps = (1.0 - (t_end - horizon.t0) / horizon.big_t).max(shipped.spec.end.eps);
    let overrides = Overrides {
        eps: Some(eps),
        ..Overrides::default()
    };
    let rounds = super::round::rounds_of(&dir, &overrides)?;
    let topo = &shipped.topology;
    Ok(Scaled {
        family,
        agents: n,
        links: (0..topo.n()).map(|i| topo.degree(i)).sum(),
        dir,
        topology: topo_file,
        eps,
        rounds,
    })
}

/// Memory of one kind of agent process: medians over the agents.
#[derive(Debug, Clone, Serialize)]
pub struct AgentMemory {
    /// Median resident set (KiB).
    pub rss_kib: f64,
    /// Median proportional set (KiB): shared pages divided among the processes mapping them.
    pub pss_kib: f64,
    /// Median private anonymous memory (KiB).
    pub anon_kib: f64,
    /// Median resident shared memory (KiB): the iceoryx2 segments.
    pub shmem_kib: f64,
    /// Median resident file-backed memory (KiB): the binary.
    pub file_kib: f64,
}

impl AgentMemory {
    fn of(m: &[Memory]) -> Option<AgentMemory> {
        if m.is_empty() {
            return None;
        }
        let med = |f: fn(&Memory) -> u64| {
            stats::median(&m.iter().map(|x| f(x) as f64).collect::<Vec<_>>())
        };
        Some(AgentMemory {
            rss_kib: med(|x| x.rss_kib),
            pss_kib: med(|x| x.pss_kib),
            anon_kib: med(|x| x.anon_kib),
            shmem_kib: med(|x| x.shmem_kib),
            file_kib: med(|x| x.file_kib),
        })
    }
}

/// One graph of the scaling figure.
#[derive(Debug, Serialize)]
pub struct ScalePoint {
    /// Graph family.
    pub family: Family,
    /// Number of agents.
    pub agents: usize,
    /// Directed neighbour links.
    pub links: usize,
    /// Rounds per run.
    pub rounds: u64,
    /// Microseconds per round of each program.
    pub us_per_round: BTreeMap<String, Stat>,
    /// Whole-process wall time of the runtime, launch to exit (includes start-up and the
    /// final analysis).
    pub runtime_process_seconds: Option<Stat>,
    /// Memory per agent process of the runtime (sampled while it ran).
    pub runtime_agent_memory: Option<AgentMemory>,
    /// Memory per agent process of the `iox` floor.
    pub iox_agent_memory: Option<AgentMemory>,
}

/// Figure 3.
#[derive(Debug, Serialize)]
pub struct ScalingFigures {
    /// Per graph.
    pub points: Vec<ScalePoint>,
    /// Exponent `p` of `us_per_round ~ N^p`, fitted per family and program (log-log least
    /// squares over the sizes measured).
    pub exponents: BTreeMap<String, f64>,
    /// Every sample.
    pub samples: Vec<Sample>,
}

/// Runs figure 3.
pub fn run(ctx: &Ctx) -> Result<ScalingFigures> {
    let families = [Family::Ring, Family::Random];
    let reps = if ctx.quick { 1 } else { ctx.reps.min(3) };
    let mut points = Vec::new();
    let mut samples = Vec::new();
    for family in families {
        for n in SIZES {
            let sc = scenario(ctx, family, n)?;
            let programs = vec![
                sc.floor(Transport::Iox),
                sc.floor(Transport::Links),
                sc.floor(Transport::Uds),
                sc.floor(Transport::Handoff),
                sc.launch("runtime"),
            ];
            let mut flat = Vec::new();
            for rep in 0..reps {
                let name = format!("scaling {} N={n} rep {}", family.name(), rep + 1);
                eprintln!("{name}");
                let list = rotated(&programs, rep);
                let group = ctx.group(&name, || run_all(ctx, &list, ctx.setup(), rep == 0))?;
                flat.extend(group);
            }
            let mut us = BTreeMap::new();
            for p in ["iox", "links", "uds", "handoff", "runtime"] {
                if let Some(s) = super::us_stat(&flat, p) {
                    us.insert(p.to_owned(), s);
                }
            }
            let runtime: Vec<&Sample> = flat.iter().filter(|s| s.program == "runtime").collect();
            let process: Vec<f64> = runtime.iter().map(|s| s.usage.wall_seconds).collect();
            let mem_of = |program: &str| {
                let m: Vec<Memory> = flat
                    .iter()
                    .filter(|s| s.program == program)
                    .flat_map(|s| s.agent_memory.iter().copied())
                    .collect();
                AgentMemory::of(&m)
            };
            points.push(ScalePoint {
                family,
                agents: n,
                links: sc.links,
                rounds: sc.rounds,
                us_per_round: us,
                runtime_process_seconds: Stat::of(&process),
                runtime_agent_memory: mem_of("runtime"),
                iox_agent_memory: mem_of("iox"),
            });
            samples.extend(flat);
        }
    }
    let mut exponents = BTreeMap::new();
    for family in families {
        for p in ["iox", "links", "uds", "handoff", "runtime"] {
            let pts: Vec<(f64, f64)> = points
                .iter()
                .filter(|pt| pt.family == family)
                .filter_map(|pt| Some((pt.agents as f64, pt.us_per_round.get(p)?.median)))
                .collect();
            exponents.insert(format!("{} {p}", family.name()), stats::log_log_slope(&pts));
        }
    }
    Ok(ScalingFigures {
        points,
        exponents,
        samples,
    })
}
