//! Where a round's time goes (figure 6), at `N = 6` under the default placement.
//!
//! * Counters per round, by difference: every program runs once with `R1` and once with
//!   `R2 > R1` rounds, and the difference of the whole process tree's CPU time and context
//!   switches, divided by `R2 - R1`, is the cost of one round with start-up and shut-down
//!   cancelled out. Voluntary switches are blocking waits, each ended by a wake-up.
//! * System calls per round, by the same difference, counted by `strace -f -c` (when
//!   `strace` is installed; it slows the run down but does not change the counts).
//! * A sampled CPU profile of the runtime on `quadratic-ring6` (`perf record -e cpu-clock`,
//!   when `perf` works), grouped into the transport (iceoryx2), the kernel, the mathematics,
//!   the trajectory output, logging, allocation and the rest.

use super::{rotated, Ctx, Program, Sample};
use crate::floor::Transport;
use crate::stats::Stat;
use anyhow::{Context, Result};
use serde::Serialize;
use std::collections::BTreeMap;
use std::ffi::OsString;
use std::path::Path;
use std::process::Command;

/// Counters of one program per round.
#[derive(Debug, Serialize)]
pub struct PerRound {
    /// Program.
    pub program: String,
    /// Wall microseconds per round.
    pub wall_us: Stat,
    /// User CPU microseconds per round, all processes.
    pub user_us: Stat,
    /// System CPU microseconds per round, all processes.
    pub sys_us: Stat,
    /// Voluntary context switches (blocking waits) per round, all processes.
    pub voluntary: Stat,
    /// Involuntary context switches (preemptions) per round, all processes.
    pub involuntary: Stat,
    /// System calls per round by name (`strace`), when counted.
    pub syscalls: BTreeMap<String, f64>,
    /// Total system calls per round, when counted.
    pub syscalls_total: Option<f64>,
}

/// One line of the CPU profile.
#[derive(Debug, Serialize)]
pub struct ProfileLine {
    /// Share of the samples, percent.
    pub percent: f64,
    /// Process name.
    pub comm: String,
    /// Binary or library (`[kernel.kallsyms]` for the kernel).
    pub dso: String,
    /// Symbol.
    pub symbol: String,
}

/// Figure 6.
#[derive(Debug, Serialize)]
pub struct ProfileFigures {
    /// Rounds of the short and the long run.
    pub rounds: (u64, u64),
    /// Per program.
    pub per_round: Vec<PerRound>,
    /// CPU profile of the runtime on `quadratic-ring6`, when `perf` works.
    pub cpu: Option<CpuProfile>,
    /// Whether `strace` was available.
    pub strace: bool,
    /// Whether `perf` was available.
    pub perf: bool,
}

fn tool_works(cmd: &str, args: &[&str]) -> bool {
    Command::new(cmd)
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// The `--eps` at which `quadratic-ring6` runs `rounds` rounds (RK4, `alpha = 30 mu`,
/// step 0.1 in `s`, so `s_end = 30 ln(1/eps)`).
fn q6_eps(ctx: &Ctx, rounds: u64) -> Result<f64> {
    use dptco_formats::scenario::{Overrides, Scenario};
    let sc = Scenario::load(&ctx.scenario("quadratic-ring6"), &Overrides::default())?;
    let stages = sc.spec.schedule.scheme.stages() as u64;
    let ticks = rounds.div_ceil(stages);
    // Just short of `ticks` whole steps, so that rounding cannot add a tick.
    let s = (ticks as f64 - 1e-6) * sc.spec.schedule.max_step;
    let h = sc.horizon();
    let t = sc.clock().t_of_s(s);
    Ok(1.0 - (t - h.t0) / h.big_t)
}

fn programs(ctx: &Ctx, rounds: u64) -> Result<Vec<Program>> {
    let ring6 = ctx.topology("ring6");
    let floor = |transport| Program::Floor {
        transport,
        topology: ring6.clone(),
        rounds,
    };
    Ok(vec![
        floor(Transport::Iox),
        floor(Transport::Links),
        floor(Transport::Uds),
        Program::Launch {
            label: "runtime-q6".into(),
            scenario: ctx.scenario("quadratic-ring6"),
            args: vec![
                "--eps".into(),
                OsString::from(format!("{:?}", q6_eps(ctx, rounds)?)),
            ],
            keep: false,
        },
    ])
}

/// Counts system calls of one run of `program` with `strace -f -c`.
fn strace_counts(ctx: &Ctx, program: &Program) -> Result<BTreeMap<String, f64>> {
    let file = ctx.work.join("runs").join("strace.txt");
    let out = ctx.work.join("runs").join("strace-out");
    let _ = std::fs::remove_dir_all(&out);
    let mut cmd = Command::new("strace");
    cmd.args(["-f", "-c", "-U", "name,calls", "-o"])
        .arg(&file)
        .arg("--");
    match program {
        Program::Floor {
            transport,
            topology,
            rounds,
        } => {
            cmd.arg(ctx.bin.join("round-floor"))
                .arg("run")
                .args(["--transport", transport.name(), "--topology"])
                .arg(topology)
                .args([
                    "--rounds",
                    &rounds.to_string(),
                    "--placement",
                    ctx.placement.name(),
                    "--scheduling",
                    ctx.scheduling.name(),
                ]);
        }
        Program::Launch { scenario, args, .. } => {
            cmd.arg(ctx.bin.join("coordinator"))
                .args([
                    "launch",
                    "--quiet",
                    "--placement",
                    ctx.placement.name(),
                    "--scheduling",
                    ctx.scheduling.name(),
                    "--scenario",
                ])
                .arg(scenario)
                .arg("--out")
                .arg(&out)
                .args(args);
        }
        Program::Simulate { .. } => anyhow::bail!("not profiled"),
    }
    let log = ctx
        .work
        .join("runs")
        .join(format!("strace-{}.log", program.label()));
    let status = cmd
        .stdout(std::process::Stdio::null())
        .stderr(std::fs::File::create(&log)?)
        .status()
        .context("cannot run strace")?;
    anyhow::ensure!(
        status.success(),
        "strace run of {} failed ({status}; see {})",
        program.label(),
        log.display()
    );
    let text = std::fs::read_to_string(&file)?;
    let mut counts = BTreeMap::new();
    for line in text.lines() {
        let f: Vec<&str> = line.split_whitespace().collect();
        if let [name, calls] = f[..] {
            if let Ok(c) = calls.parse::<f64>() {
                if name != "total" {
                    counts.insert(name.to_owned(), c);
                }
            }
        }
    }
    let _ = std::fs::remove_dir_all(&out);
    Ok(counts)
}

/// Category of a profile line.
fn category(dso: &str, symbol: &str) -> &'static str {
    let s = symbol;
    if dso.contains("kernel") {
        if s.contains("schedule") || s.contains("task_switch") || s.contains("switch_to") {
            "kernel: context switch"
        } else {
            "kernel: system calls and wake-ups"
        }
    } else if s.contains("iceoryx2") {
        "iceoryx2 (user space)"
    } else if s.contains("recvfrom")
        || s.contains("sendto")
        || s.contains("fcntl")
        || s.contains("setsockopt")
        || s.contains("pthread_mutex")
        || s.contains("clock_gettime")
        || s.contains("vdso")
    {
        "libc: syscall wrappers, locks, clock"
    } else if s.contains("malloc")
        || s.contains("free")
        || s.contains("_int_")
        || s.contains("realloc")
    {
        "allocation"
    } else if s.contains("flt2dec")
        || s.contains("fmt")
        || s.contains("TrajectoryWriter")
        || s.contains("csv")
    {
        "trajectory output (formatting)"
    } else if s.contains("tracing") {
        "logging"
    } else if (s.contains("dptco_iox::") && !s.contains("dptco_os::placement"))
        || s.contains("dptco_protocol::neighbours")
    {
        // The iceoryx2 transport, and the tag matching of neighbour estimates it calls.
        "dptco transport glue"
    } else if s.contains("dptco_engine") || s.contains("nalgebra") || dso.contains("libm") {
        "mathematics"
    } else if s.contains("memmove") || s.contains("memcpy") || s.contains("memset") {
        "memory copies"
    } else {
        "other"
    }
}

/// A sampled CPU profile.
#[derive(Debug, Default, Serialize)]
pub struct CpuProfile {
    /// Shares by category, percent of all samples of the run.
    pub categories: BTreeMap<String, f64>,
    /// Shares by process name, percent.
    pub by_process: BTreeMap<String, f64>,
    /// The heaviest symbols.
    pub top: Vec<ProfileLine>,
}

/// Records one runtime run on `quadratic-ring6` (output in `out`) with
/// `perf record -e cpu-clock` into `data`.
fn perf_record(ctx: &Ctx, data: &Path, out: &Path) -> Result<()> {
    let status = Command::new("perf")
        .args(["record", "-q", "-e", "cpu-clock", "-F", "4999", "-o"])
        .arg(data)
        .arg("--")
        .arg(ctx.bin.join("coordinator"))
        .args([
            "launch",
            "--quiet",
            "--placement",
            ctx.placement.name(),
            "--scheduling",
            ctx.scheduling.name(),
            "--scenario",
        ])
        .arg(ctx.scenario("quadratic-ring6"))
        .arg("--out")
        .arg(out)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .context("cannot run perf")?;
    anyhow::ensure!(status.success(), "perf record failed");
    Ok(())
}

/// The lines of `perf report` on `data`, heaviest first, by process, binary and symbol.
fn perf_report(data: &Path) -> Result<Vec<ProfileLine>> {
    let report = Command::new("perf")
        .args([
            "report",
            "--stdio",
            "--no-children",
            "-F",
            "overhead,comm,dso,sym",
            "-i",
        ])
        .arg(data)
        .stderr(std::process::Stdio::null())
        .output()
        .context("cannot run perf report")?;
    let text = String::from_utf8_lossy(&report.stdout);
    Ok(text.lines().filter_map(profile_line).collect())
}

/// One line of `perf report`, `12.34%  comm  dso  [.] symbol`; `None` for comments, blank
/// lines and anything else.
fn profile_line(line: &str) -> Option<ProfileLine> {
    let line = line.trim();
    if line.is_empty() || line.starts_with('#') {
        return None;
    }
    let (pct, rest) = line.split_once('%')?;
    let percent = pct.trim().parse::<f64>().ok()?;
    let f: Vec<&str> = rest.split_whitespace().collect();
    if f.len() < 3 {
        return None;
    }
    let symbol = f[3.min(f.len() - 1)..].join(" ");
    let symbol = symbol
        .trim_start_matches("[.] ")
        .trim_start_matches("[k] ")
        .to_owned();
    Some(ProfileLine {
        percent,
        comm: f[0].to_owned(),
        dso: f[1].to_owned(),
        symbol,
    })
}

/// The profile of `lines`: shares by category and by process, and the 30 heaviest lines.
fn cpu_profile(mut lines: Vec<ProfileLine>) -> CpuProfile {
    let mut categories = BTreeMap::new();
    let mut by_process = BTreeMap::new();
    for l in &lines {
        *categories
            .entry(category(&l.dso, &l.symbol).to_owned())
            .or_insert(0.0) += l.percent;
        *by_process.entry(l.comm.clone()).or_insert(0.0) += l.percent;
    }
    lines.truncate(30);
    CpuProfile {
        categories,
        by_process,
        top: lines,
    }
}

/// Profiles one runtime run with `perf record -e cpu-clock`.
fn perf_profile(ctx: &Ctx) -> Result<CpuProfile> {
    let data = ctx.work.join("runs").join("perf.data");
    let out = ctx.work.join("runs").join("perf-out");
    perf_record(ctx, &data, &out)?;
    let profile = cpu_profile(perf_report(&data)?);
    let _ = std::fs::remove_file(&data);
    let _ = std::fs::remove_dir_all(&out);
    Ok(profile)
}

/// Counters per round of each program of `short` (`r1` rounds) against `long` (`r2`), one
/// row per repetition (at most three): wall, user and system microseconds, voluntary and
/// involuntary switches.
fn counter_diffs(
    ctx: &Ctx,
    short: &[Program],
    long: &[Program],
    (r1, r2): (u64, u64),
) -> Result<BTreeMap<String, Vec<[f64; 5]>>> {
    let reps = ctx.reps.min(3);
    let mut diffs: BTreeMap<String, Vec<[f64; 5]>> = BTreeMap::new();
    for rep in 0..reps {
        let name = format!("profile counters rep {}", rep + 1);
        eprintln!("{name}");
        let list: Vec<Program> = short.iter().chain(long).cloned().collect();
        let group = ctx.group(&name, || {
            super::run_all(ctx, &rotated(&list, rep), ctx.setup(), false)
        })?;
        for label in short.iter().map(Program::label) {
            if let Some(row) = counter_diff(&group, &label, r1, r2) {
                diffs.entry(label).or_default().push(row);
            }
        }
    }
    Ok(diffs)
}

/// The counters per round of `label` in one group, from its runs of about `r1` and `r2`
/// rounds, if both are there.
fn counter_diff(group: &[Sample], label: &str, r1: u64, r2: u64) -> Option<[f64; 5]> {
    let find = |rounds: u64| -> Option<&Sample> {
        group
            .iter()
            .find(|s| s.program == label && (s.rounds as i64 - rounds as i64).abs() < 8)
    };
    let (Some(a), Some(b)) = (find(r1), find(r2)) else {
        return None;
    };
    let dr = (b.rounds - a.rounds) as f64;
    let d = |f: fn(&Sample) -> f64| (f(b) - f(a)) / dr;
    Some([
        1e6 * d(|s| s.loop_seconds),
        1e6 * d(|s| s.usage.cpu_user_seconds),
        1e6 * d(|s| s.usage.cpu_sys_seconds),
        d(|s| s.usage.voluntary_switches as f64),
        d(|s| s.usage.involuntary_switches as f64),
    ])
}

/// System calls per round of program `label` by name (at least 0.05 per round) and their
/// total, by the difference of two `strace` runs of 500 and 1500 rounds; empty and `None`
/// when a run failed.
fn syscalls_per_round(ctx: &Ctx, label: &str) -> (BTreeMap<String, f64>, Option<f64>) {
    let (mut syscalls, mut syscalls_total) = (BTreeMap::new(), None);
    let (s1, s2) = (500u64, 1500u64);
    let count = |rounds: u64| -> Result<BTreeMap<String, f64>> {
        let program = programs(ctx, rounds)?
            .into_iter()
            .find(|x| x.label() == label)
            .expect("same list");
        // A run slowed down by strace can miss a deadline; one retry.
        strace_counts(ctx, &program).or_else(|_| strace_counts(ctx, &program))
    };
    let counted = match (count(s1), count(s2)) {
        (Ok(a), Ok(b)) => Some((a, b)),
        (Err(e), _) | (_, Err(e)) => {
            eprintln!("  strace of {label} failed: {e:#}");
            None
        }
    };
    if let Some((a, b)) = counted {
        let dr = (s2 - s1) as f64;
        for (name, cb) in &b {
            let per = (cb - a.get(name).copied().unwrap_or(0.0)) / dr;
            if per >= 0.05 {
                syscalls.insert(name.clone(), (per * 100.0).round() / 100.0);
            }
        }
        syscalls_total = Some(syscalls.values().sum());
    }
    (syscalls, syscalls_total)
}

/// The CPU profile of the runtime when `perf` works (`None` if it does not or the profile
/// failed), and whether it works.
fn cpu_if_perf(ctx: &Ctx) -> (Option<CpuProfile>, bool) {
    let perf = tool_works("perf", &["stat", "-e", "cpu-clock", "true"]);
    let cpu = if perf {
        eprintln!("profile: perf record of the runtime");
        match perf_profile(ctx) {
            Ok(p) => Some(p),
            Err(e) => {
                eprintln!("  perf profile failed: {e:#}");
                None
            }
        }
    } else {
        None
    };
    (cpu, perf)
}

/// Runs figure 6.
pub fn run(ctx: &Ctx) -> Result<ProfileFigures> {
    let (r1, r2) = (2000u64, 8000u64);
    let short = programs(ctx, r1)?;
    let long = programs(ctx, r2)?;
    let diffs = counter_diffs(ctx, &short, &long, (r1, r2))?;
    let strace = tool_works("strace", &["-V"]);
    let mut per_round = Vec::new();
    for p in &short {
        let label = p.label();
        let Some(v) = diffs.get(&label) else { continue };
        let col = |i: usize| Stat::of(&v.iter().map(|x| x[i]).collect::<Vec<_>>());
        let (syscalls, syscalls_total) = if strace {
            syscalls_per_round(ctx, &label)
        } else {
            (BTreeMap::new(), None)
        };
        if let (Some(wall_us), Some(user_us), Some(sys_us), Some(voluntary), Some(involuntary)) =
            (col(0), col(1), col(2), col(3), col(4))
        {
            per_round.push(PerRound {
                program: label,
                wall_us,
                user_us,
                sys_us,
                voluntary,
                involuntary,
                syscalls,
                syscalls_total,
            });
        }
    }
    let (cpu, perf) = cpu_if_perf(ctx);
    Ok(ProfileFigures {
        rounds: (r1, r2),
        per_round,
        cpu,
        strace,
        perf,
    })
}

/// Whether `path` exists and is executable by someone.
pub fn executable(path: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    std::fs::metadata(path).is_ok_and(|m| m.permissions().mode() & 0o111 != 0)
}
