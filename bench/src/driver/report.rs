//! The tables `dptco-bench` prints.

use super::accuracy::AccuracyFigures;
use super::auto::{AutoFigures, FIXED};
use super::profile::ProfileFigures;
use super::round::RoundFigures;
use super::scaling::ScalingFigures;
use super::Setup;
use crate::stats::Stat;
use std::fmt::Write;

fn med(s: Option<&Stat>) -> String {
    s.map_or("-".to_owned(), |s| format!("{:.1}", s.median))
}

fn range(s: Option<&Stat>) -> String {
    s.map_or("-".to_owned(), |s| {
        format!("{:.1} [{:.1}-{:.1}]", s.median, s.min, s.max)
    })
}

fn secs(s: Option<&Stat>) -> String {
    s.map_or("-".to_owned(), |s| format!("{:.3}", s.median))
}

/// Figures 2 and 5.
pub fn round(f: &RoundFigures, default: Setup) -> String {
    let mut o = String::new();
    let _ = writeln!(
        o,
        "\n== Round cost, N = 6 ({} rounds per run); microseconds per round, median [min-max]",
        f.rounds
    );
    let programs = [
        "iox",
        "iox-threadsafe",
        "iox-poll",
        "links",
        "uds",
        "handoff",
        "runtime-q6",
        "runtime-ex1",
        "simulate-q6",
        "simulate-ex1",
    ];
    let _ = write!(o, "{:<16}", "program");
    for p in &f.placements {
        let name = format!("{}/{}", p.placement, p.scheduling);
        let mark = if name == default.name() { "*" } else { "" };
        let _ = write!(o, " {:>24}", format!("{name}{mark}"));
    }
    let _ = writeln!(o);
    for prog in programs {
        let _ = write!(o, "{prog:<16}");
        for p in &f.placements {
            let _ = write!(o, " {:>24}", range(p.us_per_round.get(prog)));
        }
        let _ = writeln!(o);
    }
    let _ = writeln!(
        o,
        "(* auto's choice without a probe; section auto measures auto itself)"
    );
    let _ = writeln!(o, "ratios (per repetition, median [min-max]):");
    if let Some(first) = f.placements.first() {
        for name in first.ratios.keys() {
            let _ = write!(o, "{name:<22}");
            for p in &f.placements {
                let _ = write!(
                    o,
                    " {:>24}",
                    p.ratios.get(name).map_or("-".into(), |s| format!(
                        "{:.2} [{:.2}-{:.2}]",
                        s.median, s.min, s.max
                    ))
                );
            }
            let _ = writeln!(o);
        }
    }
    if !f.larger.is_empty() {
        let _ = writeln!(o, "larger rings, microseconds per round (median):");
        for l in &f.larger {
            let _ = writeln!(
                o,
                "  N = {:<3} {:<16} iox {:>9}  runtime {:>9}",
                l.agents,
                format!("{}/{}", l.placement, l.scheduling),
                med(l.us_per_round.get("iox")),
                med(l.us_per_round.get("runtime"))
            );
        }
    }
    o
}

/// Section `auto`: every repetition's row.
pub fn auto(f: &AutoFigures) -> String {
    let mut o = String::new();
    let _ = writeln!(
        o,
        "\n== The default placement (auto) against each placement; microseconds per round"
    );
    let _ = write!(
        o,
        "{:<15} {:>3} {:>3} {:>9} {:<10} {:>13}",
        "program", "N", "rep", "auto", "-> chosen", "probe same/x"
    );
    for p in FIXED {
        let _ = write!(o, " {:>9}", p.name());
    }
    let _ = writeln!(o, " {:<10} {:>9}", "best", "auto/best");
    for r in &f.rows {
        let probe = r
            .probe_us
            .map_or("-".to_owned(), |[a, b]| format!("{a:.1}/{b:.1}"));
        let _ = write!(
            o,
            "{:<15} {:>3} {:>3} {:>9.1} {:<10} {:>13}",
            r.program, r.agents, r.rep, r.auto_us, r.resolved, probe
        );
        for us in &r.fixed_us {
            let _ = write!(o, " {us:>9.1}");
        }
        let _ = writeln!(o, " {:<10} {:>9.2}", r.best, r.ratio_to_best);
    }
    let _ = writeln!(o, "worst auto/best: {:.2}", f.worst_ratio);
    o
}

/// Figure 3.
pub fn scaling(f: &ScalingFigures) -> String {
    let mut o = String::new();
    let _ = writeln!(
        o,
        "\n== Scaling (default placement); microseconds per round, median"
    );
    let _ = writeln!(
        o,
        "{:<7} {:>4} {:>6} {:>6} {:>9} {:>9} {:>9} {:>9} {:>9} {:>10} {:>9} {:>9} {:>9}",
        "graph",
        "N",
        "links",
        "rounds",
        "handoff",
        "iox",
        "links",
        "uds",
        "runtime",
        "rt/agent",
        "RSS KiB",
        "PSS KiB",
        "launch s"
    );
    for p in &f.points {
        let rt = p.us_per_round.get("runtime").map(|s| s.median);
        let mem = p.runtime_agent_memory.as_ref();
        let _ = writeln!(
            o,
            "{:<7} {:>4} {:>6} {:>6} {:>9} {:>9} {:>9} {:>9} {:>9} {:>10} {:>9} {:>9} {:>9}",
            p.family.name(),
            p.agents,
            p.links,
            p.rounds,
            med(p.us_per_round.get("handoff")),
            med(p.us_per_round.get("iox")),
            med(p.us_per_round.get("links")),
            med(p.us_per_round.get("uds")),
            med(p.us_per_round.get("runtime")),
            rt.map_or("-".into(), |r| format!("{:.2}", r / p.agents as f64)),
            mem.map_or("-".into(), |m| format!("{:.0}", m.rss_kib)),
            mem.map_or("-".into(), |m| format!("{:.0}", m.pss_kib)),
            secs(p.runtime_process_seconds.as_ref()),
        );
    }
    let _ = writeln!(o, "fitted exponent p of us_per_round ~ N^p:");
    for (k, v) in &f.exponents {
        let _ = writeln!(o, "  {k:<16} {v:.2}");
    }
    o
}

/// Figure 4.
pub fn accuracy(f: &AccuracyFigures) -> String {
    let mut o = String::new();
    let _ = writeln!(o, "\n== Time to accuracy; seconds, launch to exit, median");
    let _ = writeln!(
        o,
        "{:<16} {:>7} {:>11} {:>11} {:>13} {:>13}",
        "scenario", "rounds", "processes", "in-process", "loop (procs)", "loop (in-pr)"
    );
    for w in &f.whole {
        let _ = writeln!(
            o,
            "{:<16} {:>7} {:>11} {:>11} {:>13} {:>13}",
            w.scenario,
            w.rounds,
            secs(w.processes_seconds.as_ref()),
            secs(w.in_process_seconds.as_ref()),
            secs(w.processes_loop_seconds.as_ref()),
            secs(w.in_process_loop_seconds.as_ref())
        );
    }
    let _ = writeln!(o, "to a generator error of 1e-10 (RK4):");
    let _ = writeln!(
        o,
        "{:<16} {:<10} {:>11} {:>7} {:>8} {:>10} {:>11} {:>11}",
        "scenario", "spacing", "step", "ticks", "rounds", "t", "processes", "in-process"
    );
    for s in &f.to_target {
        for b in &s.best {
            let _ = writeln!(
                o,
                "{:<16} {:<10} {:>11.4e} {:>7} {:>8} {:>10.6} {:>11} {:>11}",
                s.scenario,
                b.spacing,
                b.step,
                b.ticks,
                b.rounds,
                b.t,
                secs(b.processes_seconds.as_ref()),
                secs(b.in_process_seconds.as_ref())
            );
        }
        if let Some(r) = s.rounds_ratio {
            let _ = writeln!(
                o,
                "{:<16} uniform-t needs {r:.1}x the rounds of uniform-s",
                s.scenario
            );
        }
        if s.best.iter().all(|b| b.spacing != "uniform-t") {
            let _ = writeln!(
                o,
                "{:<16} uniform-t did not reach 1e-10 within the trial budget",
                s.scenario
            );
        }
    }
    o
}

/// Figure 6.
pub fn profile(f: &ProfileFigures) -> String {
    let mut o = String::new();
    let _ = writeln!(
        o,
        "\n== Per round, by difference of {} and {} rounds (all processes; median)",
        f.rounds.0, f.rounds.1
    );
    let _ = writeln!(
        o,
        "{:<12} {:>8} {:>8} {:>8} {:>10} {:>10} {:>9}",
        "program", "wall us", "user us", "sys us", "voluntary", "involunt.", "syscalls"
    );
    for p in &f.per_round {
        let _ = writeln!(
            o,
            "{:<12} {:>8.1} {:>8.1} {:>8.1} {:>10.2} {:>10.2} {:>9}",
            p.program,
            p.wall_us.median,
            p.user_us.median,
            p.sys_us.median,
            p.voluntary.median,
            p.involuntary.median,
            p.syscalls_total.map_or("-".into(), |t| format!("{t:.1}"))
        );
    }
    for p in &f.per_round {
        if !p.syscalls.is_empty() {
            let list: Vec<String> = p
                .syscalls
                .iter()
                .map(|(k, v)| format!("{k} {v:.1}"))
                .collect();
            let _ = writeln!(o, "  {:<10} {}", p.program, list.join(", "));
        }
    }
    if let Some(cpu) = &f.cpu {
        let _ = writeln!(
            o,
            "CPU profile of the runtime on quadratic-ring6 (percent of samples):"
        );
        let mut cats: Vec<_> = cpu.categories.iter().collect();
        cats.sort_by(|a, b| b.1.total_cmp(a.1));
        for (k, v) in cats {
            let _ = writeln!(o, "  {k:<40} {v:>6.1}");
        }
    }
    o
}
