//! The default placement against every fixed one (section `auto`): the runtime under
//! `--placement auto` and under `one-core`, `spread` and `scheduler`, all with the default
//! scheduling policy, on the round figure's two scenarios at `N = 6` and on a scaffolded ring
//! of 24 agents.
//!
//! One group per repetition and program runs the four placements back to back, in an order
//! rotated from one repetition to the next, so that `auto` is compared with the best fixed
//! placement of the same minute: each repetition's `auto / best` is reported, not only the
//! median.

use super::scaling::{self, Family};
use super::{rotated, run_all, Ctx, Program, Sample, Setup};
use anyhow::Result;
use dptco_os::placement::Placement;
use serde::Serialize;

/// The fixed placements `auto` is compared with.
pub const FIXED: [Placement; 3] = [Placement::OneCore, Placement::Spread, Placement::Scheduler];

/// One program in one repetition: `auto` and every fixed placement.
#[derive(Debug, Clone, Serialize)]
pub struct AutoRow {
    /// Program label.
    pub program: String,
    /// Number of agents.
    pub agents: usize,
    /// Repetition, from 1.
    pub rep: usize,
    /// Microseconds per round under `auto`.
    pub auto_us: f64,
    /// The placement `auto` resolved to.
    pub resolved: String,
    /// `auto`'s probe: microseconds per same-core and per cross-core wake-up.
    pub probe_us: Option<[f64; 2]>,
    /// Microseconds per round under each fixed placement, in the order of [`FIXED`].
    pub fixed_us: Vec<f64>,
    /// The fastest fixed placement.
    pub best: String,
    /// `auto_us` over the fastest fixed placement's.
    pub ratio_to_best: f64,
}

/// Section `auto`.
#[derive(Debug, Serialize)]
pub struct AutoFigures {
    /// One row per program and repetition.
    pub rows: Vec<AutoRow>,
    /// Largest `ratio_to_best` of any row.
    pub worst_ratio: f64,
    /// Every sample.
    pub samples: Vec<Sample>,
}

/// Runs section `auto`.
pub fn run(ctx: &Ctx) -> Result<AutoFigures> {
    let launch = |label: &str, dir: std::path::PathBuf| Program::Launch {
        label: label.to_owned(),
        scenario: dir,
        args: Vec::new(),
        keep: false,
    };
    let ring24 = scaling::scenario(ctx, Family::Ring, 24)?;
    let programs = [
        launch("runtime-q6", ctx.scenario("quadratic-ring6")),
        launch("runtime-ex1", ctx.scenario("paper-example1")),
        ring24.launch("runtime-ring24"),
    ];
    let setups: Vec<Setup> = std::iter::once(Placement::Auto)
        .chain(FIXED)
        .map(|placement| Setup {
            placement,
            scheduling: ctx.scheduling,
        })
        .collect();
    let mut rows = Vec::new();
    let mut samples = Vec::new();
    for rep in 0..ctx.reps {
        for (i, program) in programs.iter().enumerate() {
            let order = rotated(&setups, rep + i);
            let name = format!("auto {} rep {}", program.label(), rep + 1);
            eprintln!("{name}");
            let group = ctx.group(&name, || {
                order
                    .iter()
                    .map(|&setup| {
                        run_all(ctx, std::slice::from_ref(program), setup, false)
                            .map(|mut v| v.remove(0))
                    })
                    .collect()
            })?;
            // Back in the order of `setups`: auto first, then FIXED.
            let by_setup: Vec<&Sample> = setups
                .iter()
                .map(|s| &group[order.iter().position(|o| o == s).expect("every setup ran")])
                .collect();
            let auto = by_setup[0];
            let fixed_us: Vec<f64> = by_setup[1..].iter().map(|s| s.us_per_round).collect();
            let (best_at, best_us) = fixed_us
                .iter()
                .copied()
                .enumerate()
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .expect("three fixed placements");
            rows.push(AutoRow {
                program: program.label(),
                agents: auto.agents,
                rep: rep + 1,
                auto_us: auto.us_per_round,
                resolved: auto.placement.clone(),
                probe_us: auto.probe_us,
                fixed_us,
                best: FIXED[best_at].name().to_owned(),
                ratio_to_best: auto.us_per_round / best_us,
            });
            samples.extend(group);
        }
    }
    let worst_ratio = rows
        .iter()
        .map(|r| r.ratio_to_best)
        .fold(f64::NAN, f64::max);
    Ok(AutoFigures {
        rows,
        worst_ratio,
        samples,
    })
}
