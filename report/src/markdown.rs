//! `report.md`: the run's facts, the scenario's public parameters and gain functions, the
//! results table, the design-condition warnings and every figure (linked by file name, so the
//! report and its figures move together).

use crate::axis::sci;
use crate::data::RunData;
use crate::figures::Outcome;
use crate::table::{peak_u, vector};
use dptco_engine::clock::Spacing;
use dptco_engine::gains::GainFn;
use std::fmt::Write;
use std::path::Path;

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn gain(g: Option<GainFn>) -> String {
    g.map(|g| format!("`{}`", g.describe()))
        .unwrap_or_else(|| "—".into())
}

/// The Markdown text of the report.
pub fn markdown(run: &RunData, figures: &[Outcome]) -> String {
    let s = &run.summary;
    let r = &s.run;
    let spec = &run.scenario.spec;
    let mut md = String::new();
    let _ = writeln!(md, "# Run report: {}\n", r.scenario);
    if !spec.description.is_empty() {
        let _ = writeln!(
            md,
            "{}\n",
            spec.description
                .split_whitespace()
                .collect::<Vec<_>>()
                .join(" ")
        );
    }

    let _ = writeln!(md, "## Run\n");
    let _ = writeln!(md, "| | |\n|---|---|");
    let _ = writeln!(md, "| mode | {} |", r.mode);
    let _ = writeln!(
        md,
        "| topology | `{}`, {} agents, {} edges |",
        r.topology,
        r.agents,
        run.scenario.topology.edges().len()
    );
    let _ = writeln!(
        md,
        "| λ₂, λ_N of the Laplacian | {:.6}, {:.6} |",
        r.lambda_2, r.lambda_n
    );
    let _ = writeln!(
        md,
        "| prescribed time T, initial time t0 | {} s, {} s |",
        r.big_t, r.t0
    );
    let mu_max = spec
        .end
        .mu_max
        .map(|m| format!(", mu_max = {m}"))
        .unwrap_or_default();
    let _ = writeln!(
        md,
        "| end t_end | {} s (eps = {}{mu_max}; t0 + T − t_end = {}) |",
        r.t_end,
        sci(spec.end.eps),
        sci(r.t0 + r.big_t - r.t_end)
    );
    let _ = writeln!(md, "| time reached | {} s |", s.t_reached);
    let _ = writeln!(
        md,
        "| ticks | {} of {} scheduled |",
        r.ticks, r.scheduled_ticks
    );
    let _ = writeln!(
        md,
        "| rounds | {} ({} per tick) |",
        r.rounds,
        spec.schedule.scheme.stages()
    );
    let _ = writeln!(md, "| wall time | {:.3} s |", r.wall_seconds);
    let failure = match &r.failure {
        Some(f) => format!(
            "agent {} at tick {}, stage {}: {}",
            f.agent, f.tick, f.stage, f.message
        ),
        None => "none".into(),
    };
    let _ = writeln!(md, "| failure | {failure} |\n");

    let _ = writeln!(md, "## Scenario parameters\n");
    let _ = writeln!(md, "| parameter | value |\n|---|---|");
    let _ = writeln!(md, "| dimension m | {} |", spec.dimension);
    let _ = writeln!(
        md,
        "| generator gain α(μ) | {} |",
        gain(Some(spec.gains.alpha))
    );
    let _ = writeln!(
        md,
        "| Section V gain α_x(μ) | {} |",
        gain(spec.gains.alpha_x)
    );
    let _ = writeln!(
        md,
        "| Section V gain α_s(μ) | {} |",
        gain(spec.gains.alpha_s)
    );
    let _ = writeln!(
        md,
        "| Section VI gain α_ξ(μ) | {} |",
        gain(spec.gains.alpha_xi)
    );
    let scheme = spec.schedule.scheme.name();
    let (spacing, clock) = match spec.schedule.spacing {
        Spacing::UniformS => ("uniform-s", "s"),
        Spacing::UniformT => ("uniform-t", "t"),
    };
    let _ = writeln!(
        md,
        "| generator scheme, tick spacing, largest step | {scheme}, {spacing}, {} in {clock} |",
        spec.schedule.max_step
    );
    let _ = writeln!(
        md,
        "| tracking tolerances | rtol {}, atol {} |\n",
        sci(spec.tracking.rtol),
        sci(spec.tracking.atol)
    );

    let _ = writeln!(md, "## Results\n");
    let _ = writeln!(
        md,
        "z* = {}; max output error {:.3e}; max ϖ error {:.3e}.\n",
        vector(&s.z_star),
        s.max_output_error,
        s.max_varpi_error
    );
    let _ = writeln!(
        md,
        "| agent | final output | target | error | peak \\|u\\| |"
    );
    let _ = writeln!(md, "|---:|---|---|---:|---:|");
    for (i, a) in s.per_agent.iter().enumerate() {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {:.3e} | {} |",
            a.id,
            vector(&a.y_final),
            vector(&a.target),
            a.output_error,
            peak_u(run, i)
        );
    }
    let _ = writeln!(md);

    let _ = writeln!(md, "## Design conditions\n");
    if s.warnings.is_empty() {
        let _ = writeln!(
            md,
            "No warning: the scenario meets the design conditions the analysis checks.\n"
        );
    } else {
        for w in &s.warnings {
            let _ = writeln!(md, "- {w}");
        }
        let _ = writeln!(md);
    }

    let _ = writeln!(md, "## Figures\n");
    for f in figures {
        match f {
            Outcome::Rendered(f) => {
                let png = file_name(&f.png);
                let svg = file_name(&f.svg);
                let _ = writeln!(md, "### {}\n", f.kind.heading());
                let _ = writeln!(md, "![{}]({png})\n", f.kind.heading());
                let _ = writeln!(md, "{} ([PNG]({png}), [SVG]({svg}))\n", f.caption);
            }
            Outcome::Skipped { kind, reason } => {
                let _ = writeln!(md, "### {}\n", kind.heading());
                let _ = writeln!(md, "Not drawn: {reason}.\n");
            }
        }
    }
    md
}
