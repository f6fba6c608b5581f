//! `coordinator report DIR`: the figures (PNG and SVG) and `report.md` of a run's output
//! directory, written to `DIR/report/`, and the results table on stdout.
//!
//! The scenario is the one given with `--scenario`, else the directory recorded in the run's
//! summary.json; the run's own overrides (`T`, end, schedule, topology file) are taken from
//! the record, so the figures describe the run that was made. A scenario that does not match
//! the record (name, topology, `T`, `t0`) is refused.

use crate::cli::ReportArgs;
use anyhow::{bail, Result};
use dptco_formats::output::{RunRecord, SUMMARY_FILE};
use dptco_formats::scenario::{Overrides, Scenario, PUBLIC_FILE};
use dptco_report::{Outcome, ReportError, RunData};
use std::path::PathBuf;

/// Name of the folder inside the output directory that receives the report.
pub const REPORT_DIR: &str = dptco_formats::outdir::REPORT_DIR;

/// Write the report and print the table and where the files are.
pub fn run(args: &ReportArgs) -> Result<()> {
    // Nothing may rewrite the run's directory while it is read and its report written.
    let _dir = crate::output_dir::claim_to_read(&args.dir, "coordinator report")?;
    let record = RunRecord::read(&args.dir.join(SUMMARY_FILE))?;
    let scenario = locate(args, &record)?;
    let data = RunData::load(scenario, &args.dir).map_err(bad_input_stays_visible)?;
    let report = dptco_report::write(&data, &args.dir.join(REPORT_DIR))?;
    if !args.quiet {
        print!("{}", dptco_report::table::table(&data));
        for w in &data.summary.warnings {
            println!("warning: {w}");
        }
    }
    for f in &report.figures {
        match f {
            Outcome::Rendered(r) => println!("figure: {}", r.png.display()),
            Outcome::Skipped { kind, reason } => {
                println!("figure {} not drawn: {reason}", kind.stem())
            }
        }
    }
    println!("report: {}", report.markdown.display());
    Ok(())
}

/// A report error as an `anyhow` error whose chain still holds a scenario error as such, so
/// that a bad private file keeps the bad-input exit code (`cli::exit_code`).
fn bad_input_stays_visible(e: ReportError) -> anyhow::Error {
    match e {
        ReportError::Scenario(e) => e.into(),
        other => other.into(),
    }
}

/// The overrides that reproduce the run's public scenario from its files.
fn overrides(record: &RunRecord, topology: Option<PathBuf>) -> Overrides {
    let mut o = Overrides {
        topology,
        big_t: Some(record.big_t),
        ..Overrides::default()
    };
    if let Some(spec) = &record.scenario_spec {
        o.eps = Some(spec.end.eps);
        o.mu_max = spec.end.mu_max;
        o.max_step = Some(spec.schedule.max_step);
        o.scheme = Some(spec.schedule.scheme);
        o.spacing = Some(spec.schedule.spacing);
    }
    o
}

/// The run's scenario: `--scenario`, else the recorded directory if it still holds one.
fn locate(args: &ReportArgs, record: &RunRecord) -> Result<Scenario> {
    let dir = match (&args.scenario, &record.scenario_dir) {
        (Some(d), _) => d.clone(),
        (None, Some(d)) if d.join(PUBLIC_FILE).is_file() => d.clone(),
        (None, Some(d)) => bail!(
            "the run's scenario directory {} holds no {PUBLIC_FILE} any more: pass --scenario DIR",
            d.display()
        ),
        (None, None) => bail!(
            "{} does not record the run's scenario directory: pass --scenario DIR",
            args.dir.join(SUMMARY_FILE).display()
        ),
    };
    let topology = args
        .topology
        .clone()
        .or_else(|| record.topology_file.clone().filter(|p| p.is_file()));
    crate::cli::load_scenario_dir(&dir, &overrides(record, topology))
}
