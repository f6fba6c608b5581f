//! Round cost at `N = 6` against the transport's own limits (figure 2) and under each
//! placement (figure 5).
//!
//! One group per repetition and placement runs, back to back: the raw iceoryx2 floor (`iox`;
//! `iox-threadsafe` with the service variant the runtime uses; `iox-poll` waiting the way the
//! runtime's transport does), the runtime's transport
//! links without the engine (`links`), the Unix-socket floor (`uds`), the bare wake-ups of a
//! round (`handoff`), and the full runtime on
//! `quadratic-ring6` and on Example 1. The floors run as many rounds as the runtime does on
//! `quadratic-ring6`. Under the default placement the group also runs both scenarios in one
//! process (`simulate-*`), whose round cost is the mathematics alone.

use super::scaling::{self, Family};
use super::{rotated, run_all, us_stat, Ctx, Program, Sample, Setup};
use crate::floor::Transport;
use crate::stats::Stat;
use anyhow::Result;
use dptco_formats::scenario::{Overrides, Scenario};
use dptco_os::placement::Placement;
use dptco_os::sched::Scheduling;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// Every placement, in the order measured.
pub const PLACEMENTS: [Placement; 3] =
    [Placement::OneCore, Placement::Spread, Placement::Scheduler];

/// Every scheduling policy, in the order measured.
pub const SCHEDULINGS: [Scheduling; 2] = [Scheduling::Batch, Scheduling::Normal];

/// The setups of the `N = 6` comparison: every placement under every policy.
pub fn setups() -> Vec<Setup> {
    SCHEDULINGS
        .iter()
        .flat_map(|&scheduling| {
            PLACEMENTS.iter().map(move |&placement| Setup {
                placement,
                scheduling,
            })
        })
        .collect()
}

/// Ratios reported per repetition: `(name, numerator, denominator)`.
const RATIOS: [(&str, &str, &str); 11] = [
    ("runtime-q6 / iox", "runtime-q6", "iox"),
    ("runtime-q6 / uds", "runtime-q6", "uds"),
    ("runtime-q6 / handoff", "runtime-q6", "handoff"),
    ("iox / handoff", "iox", "handoff"),
    ("runtime-q6 / links", "runtime-q6", "links"),
    ("links / iox", "links", "iox"),
    ("iox-threadsafe / iox", "iox-threadsafe", "iox"),
    ("iox-poll / iox", "iox-poll", "iox"),
    ("runtime-q6 / iox-poll", "runtime-q6", "iox-poll"),
    ("runtime-ex1 / iox", "runtime-ex1", "iox"),
    ("runtime-ex1 / uds", "runtime-ex1", "uds"),
];

/// Results of one setup (placement and scheduling policy).
#[derive(Debug, Serialize)]
pub struct PlacementFigures {
    /// Placement.
    pub placement: String,
    /// Scheduling policy.
    pub scheduling: String,
    /// Microseconds per round of each program.
    pub us_per_round: BTreeMap<String, Stat>,
    /// Ratios of round costs, one per repetition (taken within the repetition).
    pub ratios: BTreeMap<String, Stat>,
    /// Context switches per round of each program (whole run including start-up).
    pub switches_per_round: BTreeMap<String, Stat>,
}

/// Figures 2 and 5.
#[derive(Debug, Serialize)]
pub struct RoundFigures {
    /// Rounds of every run (the runtime's rounds on `quadratic-ring6`).
    pub rounds: u64,
    /// Per setup (placement and scheduling policy).
    pub placements: Vec<PlacementFigures>,
    /// Larger graphs (rings) under each placement: microseconds per round.
    pub larger: Vec<LargerPlacement>,
    /// Every sample.
    pub samples: Vec<Sample>,
}

/// Placement of a larger ring (under the default scheduling policy).
#[derive(Debug, Serialize)]
pub struct LargerPlacement {
    /// Number of agents.
    pub agents: usize,
    /// Placement.
    pub placement: String,
    /// Scheduling policy.
    pub scheduling: String,
    /// Microseconds per round of each program.
    pub us_per_round: BTreeMap<String, Stat>,
}

/// Rounds the runtime runs on a scenario with its shipped settings.
pub fn rounds_of(dir: &Path, overrides: &Overrides) -> Result<u64> {
    let s = Scenario::load(dir, overrides)?;
    Ok((s.schedule().len() * s.spec.schedule.scheme.stages()) as u64)
}

fn ratio_stats(groups: &[Vec<Sample>]) -> BTreeMap<String, Stat> {
    let mut out = BTreeMap::new();
    for (name, num, den) in RATIOS {
        let v: Vec<f64> = groups
            .iter()
            .filter_map(|g| {
                let a = g.iter().find(|s| s.program == num)?.us_per_round;
                let b = g.iter().find(|s| s.program == den)?.us_per_round;
                Some(a / b)
            })
            .collect();
        if let Some(s) = Stat::of(&v) {
            out.insert(name.to_owned(), s);
        }
    }
    out
}

fn per_program(samples: &[Sample], f: impl Fn(&Sample) -> f64) -> BTreeMap<String, Stat> {
    let mut names: Vec<String> = samples.iter().map(|s| s.program.clone()).collect();
    names.sort();
    names.dedup();
    names
        .into_iter()
        .filter_map(|n| {
            let v: Vec<f64> = samples.iter().filter(|s| s.program == n).map(&f).collect();
            Some((n, Stat::of(&v)?))
        })
        .collect()
}

/// A `coordinator launch` of a shipped scenario with its own settings.
fn launch(label: &str, dir: &Path) -> Program {
    Program::Launch {
        label: label.to_owned(),
        scenario: dir.to_path_buf(),
        args: Vec::new(),
        keep: false,
    }
}

/// A `coordinator simulate` of a shipped scenario with its own settings.
fn simulate(label: &str, dir: &Path) -> Program {
    Program::Simulate {
        label: label.to_owned(),
        scenario: dir.to_path_buf(),
        args: Vec::new(),
        keep: false,
    }
}

/// The programs of every `N = 6` group: the floors over `ring6` for `rounds` rounds, then
/// the runtime on `q6` and `ex1`.
fn n6_programs(ctx: &Ctx, q6: &Path, ex1: &Path, rounds: u64) -> Vec<Program> {
    let ring6 = ctx.topology("ring6");
    let floor = |transport| Program::Floor {
        transport,
        topology: ring6.clone(),
        rounds,
    };
    vec![
        floor(Transport::Iox),
        floor(Transport::IoxThreadsafe),
        floor(Transport::IoxPoll),
        floor(Transport::Links),
        floor(Transport::Uds),
        floor(Transport::Handoff),
        launch("runtime-q6", q6),
        launch("runtime-ex1", ex1),
    ]
}

/// Runs the `N = 6` groups, every repetition under every setup (the default one also runs
/// both scenarios in one process), and returns the groups by setup name.
fn run_n6(
    ctx: &Ctx,
    programs: &[Program],
    q6: &Path,
    ex1: &Path,
    setups: &[Setup],
) -> Result<BTreeMap<String, Vec<Vec<Sample>>>> {
    let default = ctx.setup().resolve(6);
    let mut by_setup: BTreeMap<String, Vec<Vec<Sample>>> = BTreeMap::new();
    for rep in 0..ctx.reps {
        for (i, &setup) in setups.iter().enumerate() {
            let mut list = rotated(programs, rep + i);
            if setup == default {
                list.push(simulate("simulate-q6", q6));
                list.push(simulate("simulate-ex1", ex1));
            }
            let name = format!("round N=6 {setup} rep {}", rep + 1);
            eprintln!("{name}");
            let group = ctx.group(&name, || run_all(ctx, &list, setup, false))?;
            by_setup.entry(setup.name()).or_default().push(group);
        }
    }
    Ok(by_setup)
}

/// The figures of each setup from its groups, in the order of `setups`; their samples are
/// appended to `samples`.
fn n6_figures(
    setups: &[Setup],
    mut by_setup: BTreeMap<String, Vec<Vec<Sample>>>,
    samples: &mut Vec<Sample>,
) -> Vec<PlacementFigures> {
    let mut placements = Vec::new();
    for setup in setups {
        let groups = by_setup.remove(&setup.name()).unwrap_or_default();
        let flat: Vec<Sample> = groups.iter().flatten().cloned().collect();
        placements.push(PlacementFigures {
            placement: setup.placement.name().to_owned(),
            scheduling: setup.scheduling.name().to_owned(),
            us_per_round: per_program(&flat, |s| s.us_per_round),
            ratios: ratio_stats(&groups),
            switches_per_round: per_program(&flat, |s| {
                (s.usage.voluntary_switches + s.usage.involuntary_switches) as f64
                    / s.rounds.max(1) as f64
            }),
        });
        samples.extend(flat);
    }
    placements
}

/// The ring of `n` agents under each placement (default scheduling policy): the iceoryx2
/// floor against the runtime, at most three repetitions; its samples are appended to
/// `samples`.
fn larger_ring(ctx: &Ctx, n: usize, samples: &mut Vec<Sample>) -> Result<Vec<LargerPlacement>> {
    let sc = scaling::scenario(ctx, Family::Ring, n)?;
    let list = vec![
        Program::Floor {
            transport: Transport::Iox,
            topology: sc.topology.clone(),
            rounds: sc.rounds,
        },
        sc.launch("runtime"),
    ];
    let mut by: BTreeMap<&str, Vec<Sample>> = BTreeMap::new();
    for rep in 0..ctx.reps.min(3) {
        for &placement in &PLACEMENTS {
            let setup = Setup {
                placement,
                scheduling: ctx.scheduling,
            };
            let name = format!("placement N={n} {setup} rep {}", rep + 1);
            eprintln!("{name}");
            let group = ctx.group(&name, || run_all(ctx, &rotated(&list, rep), setup, false))?;
            by.entry(placement.name()).or_default().extend(group);
        }
    }
    let mut larger = Vec::new();
    for placement in PLACEMENTS {
        let flat = by.remove(placement.name()).unwrap_or_default();
        larger.push(LargerPlacement {
            agents: n,
            placement: placement.name().to_owned(),
            scheduling: ctx.scheduling.name().to_owned(),
            us_per_round: per_program(&flat, |s| s.us_per_round),
        });
        samples.extend(flat);
    }
    Ok(larger)
}

/// Runs figures 2 and 5.
pub fn run(ctx: &Ctx) -> Result<RoundFigures> {
    let q6 = ctx.scenario("quadratic-ring6");
    let ex1 = ctx.scenario("paper-example1");
    let rounds = rounds_of(&q6, &Overrides::default())?;
    let programs = n6_programs(ctx, &q6, &ex1, rounds);
    let setups = setups();
    let by_setup = run_n6(ctx, &programs, &q6, &ex1, &setups)?;
    let mut samples = Vec::new();
    let placements = n6_figures(&setups, by_setup, &mut samples);
    let mut larger = Vec::new();
    let sizes: &[usize] = if ctx.quick { &[24] } else { &[12, 24, 48, 96] };
    for &n in sizes {
        larger.extend(larger_ring(ctx, n, &mut samples)?);
    }
    Ok(RoundFigures {
        rounds,
        placements,
        larger,
        samples,
    })
}

/// The median round cost of `program` under `setup`, if measured.
pub fn median_of(figures: &RoundFigures, setup: Setup, program: &str) -> Option<f64> {
    figures
        .placements
        .iter()
        .find(|p| p.placement == setup.placement.name() && p.scheduling == setup.scheduling.name())
        .and_then(|p| p.us_per_round.get(program))
        .map(|s| s.median)
}

/// Median round cost of the samples of `program`.
pub fn sample_median(samples: &[Sample], program: &str) -> Option<f64> {
    us_stat(samples, program).map(|s| s.median)
}
