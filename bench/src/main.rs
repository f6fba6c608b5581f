//! `dptco-bench`: every benchmark figure of dptco, written to `bench/results.json` and printed
//! as tables. `scripts/bench.sh` builds the release binaries and runs it; `BENCHMARKS.md`
//! explains the figures.
//!
//! Sections: `round` (round cost at N = 6 against the floors, under each placement),
//! `auto` (the default placement against every fixed one, every repetition), `scaling` (N = 6
//! to 96), `accuracy` (time to accuracy), `profile` (where the time goes).

use anyhow::{Context, Result};
use clap::Parser;
use dptco_bench::driver::{
    self, accuracy, auto, profile, report, round, scaling, Ctx, Sample, Setup,
};
use dptco_bench::measure;
use dptco_bench::stats;
use dptco_os::{placement, sched};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// Every benchmark of dptco.
#[derive(Debug, Parser)]
#[command(name = "dptco-bench", about)]
struct Cli {
    /// Short version: three repetitions, one per scaling graph, fewer trials.
    #[arg(long)]
    quick: bool,
    /// Repetitions of every measurement (default 5, or 3 with --quick).
    #[arg(long)]
    reps: Option<usize>,
    /// Only these sections (comma-separated: round, auto, scaling, accuracy, profile); the others
    /// are kept from an existing results file.
    #[arg(long, value_delimiter = ',')]
    only: Vec<String>,
    /// Results file.
    #[arg(long, default_value = "bench/results.json")]
    out: PathBuf,
    /// Workspace root (scenarios/, topologies/).
    #[arg(long, default_value = ".")]
    root: PathBuf,
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("dptco-bench: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn machine() -> Value {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = cpuinfo
        .lines()
        .find_map(|l| {
            l.strip_prefix("model name")?
                .split_once(':')
                .map(|x| x.1.trim().to_owned())
        })
        .unwrap_or_default();
    let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease").unwrap_or_default();
    json!({
        "cpus": measure::cpus(),
        "allowed_cpus": sched::allowed_cpus().unwrap_or_default(),
        "model": model,
        "kernel": kernel.trim(),
        "hypervisor": cpuinfo.contains(" hypervisor"),
    })
}

fn load_summary(samples: &[&Sample], ctx: &Ctx) -> Value {
    let shares: Vec<f64> = samples.iter().map(|s| s.usage.foreign_share).collect();
    let loads: Vec<f64> = samples.iter().map(|s| s.usage.load1_before).collect();
    let steal: f64 = samples.iter().map(|s| s.usage.steal_seconds).sum();
    json!({
        "samples": samples.len(),
        "foreign_share_median": stats::median(&shares),
        "foreign_share_max": shares.iter().copied().fold(0.0, f64::max),
        "load1_median": stats::median(&loads),
        "load1_max": loads.iter().copied().fold(0.0, f64::max),
        "busy_samples": samples.iter().filter(|s| s.busy).count(),
        "repeated_groups": ctx.repeated_groups(),
        "steal_seconds": steal,
        "threshold_share": ctx.max_foreign,
    })
}

/// The targets of the issue, evaluated on the figures.
fn checks(results: &Value, default: Setup) -> Value {
    let mut out = Vec::new();
    let default = default.resolve(6);
    let placement = results["round"]["placements"].as_array().and_then(|a| {
        a.iter().find(|p| {
            p["placement"] == default.placement.name()
                && p["scheduling"] == default.scheduling.name()
        })
    });
    if let Some(p) = placement {
        let ratio = |k: &str| p["ratios"][k]["median"].as_f64();
        if let Some(r) = ratio("runtime-q6 / iox") {
            out.push(json!({"check": "runtime-q6 / iox <= 1.5 (N = 6, default placement)", "value": r, "pass": r <= 1.5}));
        }
        if let Some(r) = ratio("runtime-q6 / uds") {
            out.push(json!({"check": "runtime-q6 / uds <= 1.0 (N = 6, default placement)", "value": r, "pass": r <= 1.0}));
        }
        if let Some(us) = p["us_per_round"]["runtime-q6"]["median"].as_f64() {
            out.push(json!({"check": "runtime-q6 close to the 20 us one-core floor (<= 30 us)", "value": us, "pass": us <= 30.0}));
        }
    }
    if let Some(w) = results["auto"]["worst_ratio"].as_f64() {
        out.push(json!({"check": "auto within 10% of the best placement in every repetition (auto/best <= 1.10)", "value": w, "pass": w <= 1.10}));
    }
    if let Some(points) = results["scaling"]["points"].as_array() {
        let n96 = points
            .iter()
            .any(|p| p["agents"] == 96 && p["us_per_round"]["runtime"]["median"].is_number());
        out.push(json!({"check": "N = 96 runs to completion", "value": n96, "pass": n96}));
    }
    if let Some(exps) = results["scaling"]["exponents"].as_object() {
        for family in ["ring", "random"] {
            if let Some(p) = exps
                .get(&format!("{family} runtime"))
                .and_then(Value::as_f64)
            {
                out.push(json!({"check": format!("{family}: runtime round cost grows no faster than N (exponent <= 1.05)"), "value": p, "pass": p <= 1.05}));
                if let Some(floor) = exps.get(&format!("{family} iox")).and_then(Value::as_f64) {
                    out.push(json!({"check": format!("{family}: runtime round cost grows no faster than the iceoryx2 floor's (exponent <= floor's + 0.05)"), "value": p - floor, "pass": p <= floor + 0.05}));
                }
            }
        }
    }
    Value::Array(out)
}

/// One measured section: its printed table, its figures and the samples they were taken from.
struct Section {
    table: String,
    figures: Value,
    samples: Vec<Sample>,
}

/// Runs the `round` section.
fn round_section(ctx: &Ctx) -> Result<Section> {
    let f = round::run(ctx)?;
    Ok(Section {
        table: report::round(&f, ctx.setup().resolve(6)),
        figures: serde_json::to_value(&f)?,
        samples: f.samples,
    })
}

/// Runs the `auto` section.
fn auto_section(ctx: &Ctx) -> Result<Section> {
    let f = auto::run(ctx)?;
    Ok(Section {
        table: report::auto(&f),
        figures: serde_json::to_value(&f)?,
        samples: f.samples,
    })
}

/// Runs the `scaling` section.
fn scaling_section(ctx: &Ctx) -> Result<Section> {
    let f = scaling::run(ctx)?;
    Ok(Section {
        table: report::scaling(&f),
        figures: serde_json::to_value(&f)?,
        samples: f.samples,
    })
}

/// Runs the `accuracy` section.
fn accuracy_section(ctx: &Ctx) -> Result<Section> {
    let f = accuracy::run(ctx)?;
    Ok(Section {
        table: report::accuracy(&f),
        figures: serde_json::to_value(&f)?,
        samples: f.samples,
    })
}

/// Runs the `profile` section (its figures keep no samples).
fn profile_section(ctx: &Ctx) -> Result<Section> {
    let f = profile::run(ctx)?;
    Ok(Section {
        table: report::profile(&f),
        figures: serde_json::to_value(&f)?,
        samples: Vec::new(),
    })
}

/// Runs one section.
type Runner = fn(&Ctx) -> Result<Section>;

/// Every section by name, in the order they run.
const SECTIONS: [(&str, Runner); 5] = [
    ("round", round_section),
    ("auto", auto_section),
    ("scaling", scaling_section),
    ("accuracy", accuracy_section),
    ("profile", profile_section),
];

/// Fails unless the release binaries the benchmarks start are next to this one in `bin`.
fn check_binaries(bin: &Path) -> Result<()> {
    for b in ["coordinator", "agent", "round-floor"] {
        anyhow::ensure!(
            profile::executable(&bin.join(b)),
            "{} is missing: build the workspace in release mode first",
            bin.join(b).display()
        );
    }
    Ok(())
}

/// The sections `--only` selects (all of them without it), in the order they run.
fn selected_sections(only: &[String]) -> Vec<&'static str> {
    SECTIONS
        .iter()
        .map(|&(name, _)| name)
        .filter(|s| only.is_empty() || only.iter().any(|o| o == s))
        .collect()
}

/// The `settings` record of the results.
fn settings(cli: &Cli, reps: usize, default: Setup, selected: &[&str], load_start: f64) -> Value {
    json!({
        "command": format!("scripts/bench.sh{}", if cli.quick { " --quick" } else { "" }),
        "quick": cli.quick,
        "reps": reps,
        "default_placement": default.placement.name(),
        "default_scheduling": default.scheduling.name(),
        "auto_one_core_max_agents": placement::AUTO_ONE_CORE_MAX_AGENTS,
        "sections": selected,
        "load1_at_start": load_start,
    })
}

/// The session's context, its start and its results file.
struct Session {
    ctx: Ctx,
    started: Instant,
    out: PathBuf,
}

impl Session {
    /// Records `section`'s load and time, re-evaluates the checks and rewrites the results
    /// file (after every section, so that a failure later keeps the sections already
    /// measured).
    fn save(&self, results: &mut Value, section: &str, samples: &[Sample]) -> Result<()> {
        let refs: Vec<&Sample> = samples.iter().collect();
        let mut load = load_summary(&refs, &self.ctx);
        load["load1_end"] = json!(measure::load1());
        results["load"][section] = load;
        results["seconds"][section] = json!(self.started.elapsed().as_secs_f64());
        results["checks"] = checks(results, self.ctx.setup());
        std::fs::write(&self.out, serde_json::to_string_pretty(results)? + "\n")
            .with_context(|| format!("cannot write {}", self.out.display()))
    }

    /// Prints the tables, the checks, the machine's load during `all` and where the results
    /// went.
    fn print(&self, tables: &str, results: &Value, all: &[Sample]) {
        let refs: Vec<&Sample> = all.iter().collect();
        let load = load_summary(&refs, &self.ctx);
        print!("{tables}");
        println!("\n== Checks");
        for c in results["checks"].as_array().into_iter().flatten() {
            println!(
                "  [{}] {} (value {})",
                if c["pass"] == true { "pass" } else { "FAIL" },
                c["check"].as_str().unwrap_or(""),
                c["value"]
            );
        }
        println!(
            "\nmachine: {} cpus; other work used a median {:.0}% (max {:.0}%) of the CPU during the samples; {} groups repeated, {} samples flagged busy",
            measure::cpus(),
            100.0 * load["foreign_share_median"].as_f64().unwrap_or(f64::NAN),
            100.0 * load["foreign_share_max"].as_f64().unwrap_or(f64::NAN),
            self.ctx.repeated_groups(),
            load["busy_samples"]
        );
        println!(
            "results: {} ({:.0} s)",
            self.out.display(),
            self.started.elapsed().as_secs_f64()
        );
    }
}

/// Runs the selected sections, saving the results after each, and prints their tables.
fn run(cli: Cli) -> Result<()> {
    let started = Instant::now();
    let root = cli.root.canonicalize().context("workspace root")?;
    let bin = std::env::current_exe()?
        .parent()
        .context("binary directory")?
        .to_path_buf();
    check_binaries(&bin)?;
    let reps = cli.reps.unwrap_or(if cli.quick { 3 } else { 5 }).max(1);
    let ctx = Ctx::new(
        root.clone(),
        bin,
        root.join("target").join("bench-work"),
        reps,
        cli.quick,
    )?;
    let selected = selected_sections(&cli.only);
    let out = if cli.out.is_absolute() {
        cli.out.clone()
    } else {
        root.join(&cli.out)
    };
    let mut results: Value = if !cli.only.is_empty() && out.exists() {
        driver::read_json(&out)?
    } else {
        json!({})
    };
    let load_start = measure::load1();
    eprintln!(
        "dptco-bench: {} cpus, load {load_start:.2}, {reps} repetitions{}, sections {}",
        measure::cpus(),
        if cli.quick { " (quick)" } else { "" },
        selected.join(",")
    );
    results["machine"] = machine();
    results["settings"] = settings(&cli, reps, ctx.setup(), &selected, load_start);
    if let Some(dir) = out.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let session = Session { ctx, started, out };
    let mut all: Vec<Sample> = Vec::new();
    let mut tables = String::new();
    for (name, section) in SECTIONS {
        if !selected.contains(&name) {
            continue;
        }
        let s = section(&session.ctx)?;
        tables += &s.table;
        results[name] = s.figures;
        session.save(&mut results, name, &s.samples)?;
        all.extend(s.samples);
    }
    session.print(&tables, &results, &all);
    Ok(())
}
