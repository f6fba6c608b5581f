//! Time to accuracy (figure 4).
//!
//! * Whole-process wall time, launch to exit, of Example 1 and Example 2 with their shipped
//!   settings, as separate processes (`coordinator launch`) and in one process
//!   (`coordinator simulate`).
//! * Rounds and wall time until the generator error `max_i |varpi_i - z*|` first reaches
//!   `1e-10`, with ticks uniform in the natural clock `s` against ticks uniform in `t`, both
//!   with the scenario's RK4. Each spacing gets the step that reaches `1e-10` in the fewest
//!   ticks among a ladder of candidates tried in one process (uniform in `s`: the shipped
//!   step, doubled until the target is missed; uniform in `t`: as many ticks as the shipped
//!   schedule needs, then fewer, or more, by factors of `sqrt 2` (2 with `--quick`) until the
//!   outcome changes). The winning schedule is then cut at the tick that reaches `1e-10` and
//!   timed, launch to exit, in both modes.

use super::{read_json, Ctx, Program, Sample};
use crate::stats::Stat;
use anyhow::{bail, Result};
use dptco_engine::clock::NaturalClock;
use dptco_engine::gains::Horizon;
use dptco_formats::output::Trajectory;
use dptco_formats::scenario::{Overrides, Scenario};
use serde::Serialize;
use std::collections::BTreeMap;
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Generator error the schedules must reach.
pub const TARGET: f64 = 1e-10;

/// Whole-process figures of one scenario.
#[derive(Debug, Serialize)]
pub struct WholeProcess {
    /// Scenario name.
    pub scenario: String,
    /// Rounds of the run.
    pub rounds: u64,
    /// Launch to exit, separate processes.
    pub processes_seconds: Option<Stat>,
    /// Launch to exit, one process.
    pub in_process_seconds: Option<Stat>,
    /// Round loop only (after start-up), separate processes.
    pub processes_loop_seconds: Option<Stat>,
    /// Round loop only, one process.
    pub in_process_loop_seconds: Option<Stat>,
}

/// One candidate schedule tried in one process.
#[derive(Debug, Clone, Serialize)]
pub struct Trial {
    /// `uniform-s` or `uniform-t`.
    pub spacing: String,
    /// Step of the schedule (in `s` or in `t`).
    pub step: f64,
    /// Ticks of the trial schedule.
    pub ticks: usize,
    /// Ticks until the generator error first reached the target, if it did.
    pub ticks_to_target: Option<usize>,
    /// Smallest generator error seen.
    pub best_error: f64,
    /// Wall time of the trial (one process, launch to exit).
    pub seconds: f64,
}

/// The winning schedule of one spacing, cut at the target and timed.
#[derive(Debug, Serialize)]
pub struct ToTarget {
    /// `uniform-s` or `uniform-t`.
    pub spacing: String,
    /// Step of the schedule.
    pub step: f64,
    /// Ticks to the target.
    pub ticks: u64,
    /// Rounds to the target (ticks times RK4 stages).
    pub rounds: u64,
    /// `t` at which the target was reached.
    pub t: f64,
    /// Generator error at the end of the cut run (multi-process).
    pub final_error: Option<f64>,
    /// Launch to exit, separate processes.
    pub processes_seconds: Option<Stat>,
    /// Launch to exit, one process.
    pub in_process_seconds: Option<Stat>,
}

/// The natural clock against uniform-in-`t` ticks for one scenario.
#[derive(Debug, Serialize)]
pub struct Schedules {
    /// Scenario name.
    pub scenario: String,
    /// End of the trial runs: a little past where the shipped schedule reaches the target.
    pub trial_t_end: f64,
    /// Every candidate tried.
    pub trials: Vec<Trial>,
    /// The best candidate of each spacing.
    pub best: Vec<ToTarget>,
    /// Rounds of uniform-t over rounds of uniform-s.
    pub rounds_ratio: Option<f64>,
}

/// Figure 4.
#[derive(Debug, Serialize)]
pub struct AccuracyFigures {
    /// Whole-process wall times.
    pub whole: Vec<WholeProcess>,
    /// Time to `1e-10`.
    pub to_target: Vec<Schedules>,
    /// Every timed sample.
    pub samples: Vec<Sample>,
}

/// An agent's trajectory file, `agent-<id>.csv` (not the tick log `clock.csv`).
fn is_trajectory(path: &Path) -> bool {
    path.file_name()
        .and_then(|n| n.to_str())
        .is_some_and(|n| n.starts_with("agent-") && n.ends_with(".csv"))
}

/// First row (after the initial one) where the generator error is at most `TARGET`, with
/// the smallest error seen and the row times; errors are `max_i |varpi_i - z*|`.
fn first_hit(out: &Path) -> Result<(Option<usize>, f64, Vec<f64>)> {
    let summary = read_json(&out.join("summary.json"))?;
    let z: Vec<f64> = summary["z_star"]
        .as_array()
        .map(|a| a.iter().filter_map(|v| v.as_f64()).collect())
        .unwrap_or_default();
    let mut worst: Vec<f64> = Vec::new();
    let mut times: Vec<f64> = Vec::new();
    let mut files: Vec<PathBuf> = std::fs::read_dir(out)?
        .flatten()
        .map(|e| e.path())
        .filter(|p| is_trajectory(p))
        .collect();
    files.sort();
    if files.is_empty() {
        bail!("no trajectories in {}", out.display());
    }
    for f in files {
        let tr = Trajectory::read(&f).map_err(anyhow::Error::msg)?;
        let t_col = tr.columns.iter().position(|c| c == "t").unwrap_or(0);
        if worst.is_empty() {
            worst = vec![0.0; tr.rows.len()];
            times = tr.rows.iter().map(|r| r[t_col]).collect();
        }
        for (r, w) in worst.iter_mut().enumerate().take(tr.rows.len()) {
            let v = tr.group(r, "varpi");
            let e = v
                .iter()
                .zip(&z)
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>()
                .sqrt();
            *w = w.max(if e.is_finite() { e } else { f64::INFINITY });
        }
    }
    let hit = worst
        .iter()
        .skip(1)
        .position(|&e| e <= TARGET)
        .map(|r| r + 1);
    let best = worst.iter().copied().fold(f64::INFINITY, f64::min);
    Ok((hit, best, times))
}

fn fmt(x: f64) -> OsString {
    OsString::from(format!("{x:?}"))
}

/// Runs one candidate schedule in one process; `None` if the run failed (for example a
/// non-finite state once the steps become too large).
fn trial(
    ctx: &Ctx,
    dir: &Path,
    spacing: &str,
    step: f64,
    eps: f64,
) -> Result<(Trial, Option<f64>)> {
    let args = vec![
        "--eps".into(),
        fmt(eps),
        "--spacing".into(),
        spacing.into(),
        "--max-step".into(),
        fmt(step),
    ];
    let overrides = Overrides {
        eps: Some(eps),
        max_step: Some(step),
        spacing: Some(match spacing {
            "uniform-t" => dptco_engine::clock::Spacing::UniformT,
            _ => dptco_engine::clock::Spacing::UniformS,
        }),
        ..Overrides::default()
    };
    let ticks = Scenario::load(dir, &overrides)?.schedule().len();
    let program = Program::Simulate {
        label: format!("trial-{spacing}"),
        scenario: dir.to_path_buf(),
        args,
        keep: true,
    };
    let start = Instant::now();
    let result = ctx.run(&program, ctx.setup(), false);
    let seconds = start.elapsed().as_secs_f64();
    let (hit, best, t_hit) = match &result {
        Ok(sample) => {
            let out = sample.out.clone().expect("kept");
            let (hit, best, times) = first_hit(&out)?;
            let _ = std::fs::remove_dir_all(out.parent().unwrap_or(&out));
            (hit, best, hit.map(|r| times[r]))
        }
        Err(_) => (None, f64::NAN, None),
    };
    eprintln!(
        "  trial {spacing} step {step:.4e}: {ticks} ticks, target {}",
        hit.map_or("not reached".to_owned(), |h| format!("at tick {h}"))
    );
    Ok((
        Trial {
            spacing: spacing.to_owned(),
            step,
            ticks,
            ticks_to_target: hit,
            best_error: best,
            seconds,
        },
        t_hit,
    ))
}

/// Whether trial `a` reached the target in fewer ticks than the best so far, `b` (or there is
/// none yet).
fn fewer(a: &Trial, b: &Option<(Trial, f64)>) -> bool {
    b.as_ref()
        .is_none_or(|(b, _)| a.ticks_to_target < b.ticks_to_target)
}

/// The tick at which the shipped schedule of `name` first reaches the target, with the row
/// times and the kept output directory of that reference run (one process).
fn reference_hit(ctx: &Ctx, name: &str, dir: &Path) -> Result<(usize, Vec<f64>, PathBuf)> {
    let reference = ctx.run(
        &Program::Simulate {
            label: format!("reference-{name}"),
            scenario: dir.to_path_buf(),
            args: Vec::new(),
            keep: true,
        },
        ctx.setup(),
        false,
    )?;
    let out = reference.out.clone().expect("kept");
    let (hit, _, times) = first_hit(&out)?;
    let Some(hit) = hit else {
        bail!("{name} does not reach {TARGET:e} with its shipped schedule");
    };
    Ok((hit, times, out))
}

/// Uniform in `s`: the shipped step `h0`, then doubled (at most 64 times it) while the target
/// is still reached; every trial is appended to `trials`, and the best one is returned with
/// the `t` of its hit.
fn uniform_s_trials(
    ctx: &Ctx,
    dir: &Path,
    h0: f64,
    eps: f64,
    trials: &mut Vec<Trial>,
) -> Result<Option<(Trial, f64)>> {
    let mut best_s: Option<(Trial, f64)> = None;
    let mut f = 1.0;
    while f <= 64.0 {
        let (t, t_hit) = trial(ctx, dir, "uniform-s", h0 * f, eps)?;
        trials.push(t.clone());
        match t_hit {
            Some(th) if t.ticks_to_target.is_some() => {
                if fewer(&t, &best_s) {
                    best_s = Some((t, th));
                }
            }
            _ => break,
        }
        f *= 2.0;
    }
    Ok(best_s)
}

/// Uniform in `t` over `span`: from `ticks` ticks (as many as the natural clock needs), then
/// fewer by a factor of `sqrt 2` (2 with `--quick`) while the target is still reached, or
/// more until it is, within a time budget; every trial is appended to `trials`, and the best
/// one is returned with the `t` of its hit.
fn uniform_t_trials(
    ctx: &Ctx,
    dir: &Path,
    span: f64,
    ticks: usize,
    eps: f64,
    trials: &mut Vec<Trial>,
) -> Result<Option<(Trial, f64)>> {
    let growth: f64 = if ctx.quick {
        2.0
    } else {
        std::f64::consts::SQRT_2
    };
    let budget = if ctx.quick { 60.0 } else { 240.0 };
    let mut spent = 0.0;
    let mut n = ticks as f64;
    let mut best_t: Option<(Trial, f64)> = None;
    let mut going_down: Option<bool> = None;
    loop {
        let step = span / n.ceil();
        let (t, t_hit) = trial(ctx, dir, "uniform-t", step, eps)?;
        spent += t.seconds;
        trials.push(t.clone());
        let reached = t.ticks_to_target.is_some() && t_hit.is_some();
        if reached && fewer(&t, &best_t) {
            best_t = Some((t, t_hit.expect("reached")));
        }
        let down = *going_down.get_or_insert(reached);
        if down != reached || (down && n < 4.0) {
            break;
        }
        if spent > budget || n > 5e6 {
            eprintln!("  uniform-t: trial budget spent");
            break;
        }
        n = if down { n / growth } else { n * growth };
    }
    Ok(best_t)
}

/// A winning schedule cut at the target, and its two timed programs.
struct Cut {
    /// The winning trial.
    trial: Trial,
    /// `t` at which it reached the target.
    t_hit: f64,
    /// Ticks to the target.
    ticks: u64,
    /// The cut schedule as separate processes.
    launch: Program,
    /// The cut schedule in one process.
    simulate: Program,
}

/// The trial runs' window: the scenario's clock and horizon and the end `t_trial` of its
/// trials.
struct Window {
    clock: NaturalClock,
    horizon: Horizon,
    t_trial: f64,
}

/// Cuts each winner of scenario `name` (in `dir`) at the tick that reached the target, with
/// the step the trial actually used (its span divided into equal steps).
fn cuts(name: &str, dir: &Path, winners: &[(Trial, f64)], w: &Window) -> Vec<Cut> {
    let span = w.t_trial - w.horizon.t0;
    let mut cuts = Vec::new();
    for (t, t_hit) in winners {
        let ticks = t.ticks_to_target.expect("winner") as u64;
        let actual = if t.spacing == "uniform-s" {
            w.clock.s_of_t(w.t_trial) / t.ticks as f64
        } else {
            span / t.ticks as f64
        };
        let cut_eps = 1.0 - (t_hit - w.horizon.t0) / w.horizon.big_t;
        let args: Vec<OsString> = vec![
            "--eps".into(),
            fmt(cut_eps),
            "--spacing".into(),
            t.spacing.clone().into(),
            "--max-step".into(),
            fmt(actual * (1.0 + 1e-9)),
        ];
        let launch = Program::Launch {
            label: format!("{name}-{}-processes", t.spacing),
            scenario: dir.to_path_buf(),
            args: args.clone(),
            keep: false,
        };
        let simulate = Program::Simulate {
            label: format!("{name}-{}-in-process", t.spacing),
            scenario: dir.to_path_buf(),
            args,
            keep: false,
        };
        cuts.push(Cut {
            trial: t.clone(),
            t_hit: *t_hit,
            ticks,
            launch,
            simulate,
        });
    }
    cuts
}

/// Times every cut schedule of `name`, launch to exit, both modes side by side in every
/// repetition; the samples by program label.
fn time_cuts(ctx: &Ctx, name: &str, cuts: &[Cut]) -> Result<BTreeMap<String, Vec<Sample>>> {
    let mut by_label: BTreeMap<String, Vec<Sample>> = Default::default();
    for rep in 0..ctx.reps {
        let list: Vec<Program> = cuts
            .iter()
            .flat_map(|c| [c.launch.clone(), c.simulate.clone()])
            .collect();
        let list = super::rotated(&list, rep);
        let name = format!("to 1e-10 {name} rep {}", rep + 1);
        eprintln!("{name}");
        let group = ctx.group(&name, || super::run_all(ctx, &list, ctx.setup(), false))?;
        for s in group {
            by_label.entry(s.program.clone()).or_default().push(s);
        }
    }
    Ok(by_label)
}

/// The figures of each cut from its timed samples (a tick is `stages` rounds), and those
/// samples in the order of the cuts.
fn to_targets(
    cuts: Vec<Cut>,
    mut by_label: BTreeMap<String, Vec<Sample>>,
    stages: u64,
) -> (Vec<ToTarget>, Vec<Sample>) {
    let mut best = Vec::new();
    let mut samples = Vec::new();
    for c in cuts {
        let proc_samples = by_label.remove(&c.launch.label()).unwrap_or_default();
        let sim_samples = by_label.remove(&c.simulate.label()).unwrap_or_default();
        let walls =
            |v: &[Sample]| Stat::of(&v.iter().map(|s| s.usage.wall_seconds).collect::<Vec<_>>());
        best.push(ToTarget {
            spacing: c.trial.spacing.clone(),
            step: c.trial.step,
            ticks: c.ticks,
            rounds: c.ticks * stages,
            t: c.t_hit,
            final_error: proc_samples.first().and_then(|s| s.max_varpi_error),
            processes_seconds: walls(&proc_samples),
            in_process_seconds: walls(&sim_samples),
        });
        samples.extend(proc_samples);
        samples.extend(sim_samples);
    }
    (best, samples)
}

/// Rounds of the uniform-`t` winner over rounds of the uniform-`s` one, when both exist.
fn rounds_ratio(best: &[ToTarget]) -> Option<f64> {
    let rounds_of = |sp: &str| {
        best.iter()
            .find(|b| b.spacing == sp)
            .map(|b| b.rounds as f64)
    };
    rounds_of("uniform-t")
        .zip(rounds_of("uniform-s"))
        .map(|(a, b)| a / b)
}

/// The natural clock against uniform-in-`t` ticks for scenario `name`: the trials of both
/// spacings up to a little past where the shipped schedule reaches the target, then each
/// spacing's winner cut at the target and timed.
fn schedules(ctx: &Ctx, name: &str) -> Result<(Schedules, Vec<Sample>)> {
    let dir = ctx.scenario(name);
    let shipped = Scenario::load(&dir, &Overrides::default())?;
    let horizon = shipped.horizon();
    let clock = shipped.clock();
    let stages = shipped.spec.schedule.scheme.stages() as u64;
    let h0 = shipped.spec.schedule.max_step;
    let (hit, times, out) = reference_hit(ctx, name, &dir)?;
    let s_hit = clock.s_of_t(times[hit]);
    let t_trial = clock.t_of_s(1.25 * s_hit).min(shipped.t_end());
    let eps = 1.0 - (t_trial - horizon.t0) / horizon.big_t;
    let mut trials = Vec::new();
    let mut winners: Vec<(Trial, f64)> = Vec::new();
    winners.extend(uniform_s_trials(ctx, &dir, h0, eps, &mut trials)?);
    let span = t_trial - horizon.t0;
    winners.extend(uniform_t_trials(ctx, &dir, span, hit, eps, &mut trials)?);
    let window = Window {
        clock,
        horizon,
        t_trial,
    };
    let cuts = cuts(name, &dir, &winners, &window);
    let by_label = time_cuts(ctx, name, &cuts)?;
    let (best, samples) = to_targets(cuts, by_label, stages);
    let rounds_ratio = rounds_ratio(&best);
    let _ = std::fs::remove_dir_all(out.parent().unwrap_or(&out));
    Ok((
        Schedules {
            scenario: name.to_owned(),
            trial_t_end: t_trial,
            trials,
            best,
            rounds_ratio,
        },
        samples,
    ))
}

/// Runs figure 4.
pub fn run(ctx: &Ctx) -> Result<AccuracyFigures> {
    let names = ["paper-example1", "paper-example2"];
    let mut programs = Vec::new();
    for name in names {
        let dir = ctx.scenario(name);
        programs.push(Program::Launch {
            label: format!("{name}-processes"),
            scenario: dir.clone(),
            args: Vec::new(),
            keep: false,
        });
        programs.push(Program::Simulate {
            label: format!("{name}-in-process"),
            scenario: dir,
            args: Vec::new(),
            keep: false,
        });
    }
    let mut samples = Vec::new();
    for rep in 0..ctx.reps {
        let name = format!("whole process rep {}", rep + 1);
        eprintln!("{name}");
        let list = super::rotated(&programs, rep);
        samples.extend(ctx.group(&name, || super::run_all(ctx, &list, ctx.setup(), false))?);
    }
    let stat = |label: &str, f: fn(&Sample) -> f64| {
        Stat::of(
            &samples
                .iter()
                .filter(|s| s.program == label)
                .map(f)
                .collect::<Vec<_>>(),
        )
    };
    let whole = names
        .iter()
        .map(|name| WholeProcess {
            scenario: (*name).to_owned(),
            rounds: samples
                .iter()
                .find(|s| s.program == format!("{name}-processes"))
                .map_or(0, |s| s.rounds),
            processes_seconds: stat(&format!("{name}-processes"), |s| s.usage.wall_seconds),
            in_process_seconds: stat(&format!("{name}-in-process"), |s| s.usage.wall_seconds),
            processes_loop_seconds: stat(&format!("{name}-processes"), |s| s.loop_seconds),
            in_process_loop_seconds: stat(&format!("{name}-in-process"), |s| s.loop_seconds),
        })
        .collect();
    let mut to_target = Vec::new();
    for name in names {
        eprintln!("to 1e-10: {name}");
        let (sch, s) = schedules(ctx, name)?;
        to_target.push(sch);
        samples.extend(s);
    }
    Ok(AccuracyFigures {
        whole,
        to_target,
        samples,
    })
}
