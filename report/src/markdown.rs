//! `report.md`: the run's facts, the scenario's public parameters and gain functions, the
//! results table, the design-condition warnings and every figure (linked by file name, so the
//! report and its figures move together).

use crate::axis::sci;
use crate::data::RunData;
use crate::error::OracleError;
use crate::figures::Outcome;
use crate::model::Oracle;
use crate::table::{peak_u, vector};
use dptco_engine::clock::Spacing;
use dptco_engine::gains::GainFn;
use dptco_formats::output::Summary;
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
    let r = &run.summary.run;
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

    run_facts(run, &mut md);
    parameters(run, &mut md);
    results(run, &mut md);
    coefficients(run, &mut md);
    design_conditions(&run.summary.warnings, &mut md);
    figure_list(figures, &mut md);
    md
}

/// `## Run`: what the run did (mode, topology, times, ticks, rounds, failure).
fn run_facts(run: &RunData, md: &mut String) {
    let s = &run.summary;
    let r = &s.run;
    let spec = &run.scenario.spec;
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
}

/// `## Scenario parameters`: the public parameters and the gain functions.
fn parameters(run: &RunData, md: &mut String) {
    let spec = &run.scenario.spec;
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
        Spacing::Adaptive => ("adaptive", "s"),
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
}

/// `## Results`: `z*`, the largest errors and each agent's final output.
fn results(run: &RunData, md: &mut String) {
    let s = &run.summary;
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
}

/// `## Design conditions`: the analysis's warnings.
fn design_conditions(warnings: &[String], md: &mut String) {
    let _ = writeln!(md, "## Design conditions\n");
    if warnings.is_empty() {
        let _ = writeln!(
            md,
            "No warning: the scenario meets the design conditions the analysis checks.\n"
        );
    } else {
        for w in warnings {
            let _ = writeln!(md, "- {w}");
        }
        let _ = writeln!(md);
    }
}

/// `## Figures`: every figure with its caption, or why it was not drawn.
fn figure_list(figures: &[Outcome], md: &mut String) {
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
}

/// The final model's coefficients next to `z*` and scikit-learn's, for a data run.
fn coefficients(run: &RunData, md: &mut String) {
    if run.privates.iter().any(|p| p.objective.data().is_none()) {
        return;
    }
    let s = &run.summary;
    let consensus = consensus(s);
    let oracle = crate::model::oracle(run);
    let _ = writeln!(md, "## Coefficients\n");
    let sk = oracle_intro(&oracle, s.z_star.len(), md);
    let names = crate::model::coordinate_names(run);
    coefficient_table(md, &names, &consensus, &s.z_star, sk);
    relative_errors(md, &consensus, &s.z_star, sk);
}

/// The run's model: the mean of the agents' final `varpi_i`.
fn consensus(s: &Summary) -> Vec<f64> {
    let n = s.per_agent.len().max(1) as f64;
    (0..s.z_star.len())
        .map(|c| {
            s.per_agent
                .iter()
                .map(|a| a.varpi_final.get(c).copied().unwrap_or(f64::NAN))
                .sum::<f64>()
                / n
        })
        .collect()
}

/// The sentence before the table, naming scikit-learn's fit or why it is not shown; the fit's
/// coefficients if they are shown (`m` of them).
fn oracle_intro<'a>(
    oracle: &'a Option<Result<Oracle, OracleError>>,
    m: usize,
    md: &mut String,
) -> Option<&'a [f64]> {
    match oracle {
        Some(Ok(o)) if o.coef.len() == m => {
            let _ = writeln!(
                md,
                "The run's model (the mean of the agents' final ϖ_i) next to the centralised \
                 solver's z* and scikit-learn's fit of the pooled problem, `{}` (scikit-learn {}, \
                 from `{}`, written by `scripts/data_scenarios.py`; `tests/tests/data.rs` \
                 refits it live).\n",
                o.estimator,
                o.version,
                file_name(&o.file)
            );
            Some(o.coef.as_slice())
        }
        Some(Ok(o)) => {
            let _ = writeln!(
                md,
                "`{}` has {} coefficients, not {m}: not shown.\n",
                o.file.display(),
                o.coef.len()
            );
            None
        }
        Some(Err(why)) => {
            let _ = writeln!(md, "scikit-learn's fit is not shown: {why}.\n");
            None
        }
        None => {
            let _ = writeln!(
                md,
                "The run's model (the mean of the agents' final ϖ_i) next to the centralised \
                 solver's z*; the scenario has no `{}` with scikit-learn's fit.\n",
                crate::model::ORACLE_FILE
            );
            None
        }
    }
}

/// One row per coordinate: the run's value, `z*`, and scikit-learn's and the difference to
/// it, or the difference to `z*` without it.
fn coefficient_table(
    md: &mut String,
    names: &[String],
    consensus: &[f64],
    z_star: &[f64],
    sk: Option<&[f64]>,
) {
    match sk {
        Some(_) => {
            let _ = writeln!(
                md,
                "| coordinate | run | z* | scikit-learn | run − scikit-learn |"
            );
            let _ = writeln!(md, "|---|---:|---:|---:|---:|");
        }
        None => {
            let _ = writeln!(md, "| coordinate | run | z* | run − z* |");
            let _ = writeln!(md, "|---|---:|---:|---:|");
        }
    }
    for c in 0..z_star.len() {
        let (run_c, star) = (consensus[c], z_star[c]);
        let _ = match sk {
            Some(sk) => writeln!(
                md,
                "| {} | {run_c:+.12e} | {star:+.12e} | {:+.12e} | {:+.2e} |",
                names[c],
                sk[c],
                run_c - sk[c]
            ),
            None => writeln!(
                md,
                "| {} | {run_c:+.12e} | {star:+.12e} | {:+.2e} |",
                names[c],
                run_c - star
            ),
        };
    }
}

/// The relative distances between the run's model, `z*` and scikit-learn's fit.
fn relative_errors(md: &mut String, consensus: &[f64], z_star: &[f64], sk: Option<&[f64]>) {
    let rel = |a: &[f64], b: &[f64]| {
        let d: f64 = a
            .iter()
            .zip(b)
            .map(|(x, y)| (x - y).powi(2))
            .sum::<f64>()
            .sqrt();
        d / b.iter().map(|y| y * y).sum::<f64>().sqrt()
    };
    let _ = write!(md, "\n‖run − z*‖ / ‖z*‖ = {:.2e}", rel(consensus, z_star));
    if let Some(sk) = sk {
        let _ = write!(
            md,
            "; ‖run − scikit-learn‖ / ‖scikit-learn‖ = {:.2e}; ‖z* − scikit-learn‖ / ‖scikit-learn‖ = {:.2e}",
            rel(consensus, sk),
            rel(z_star, sk)
        );
    }
    let _ = writeln!(md, ".\n");
}
