//! `dptco_report`: the after-run report of a DPTCO output directory — the paper's Figures 2-5
//! and a generator-error figure as PNG and SVG, a results table, and `report.md` linking
//! them with the run's facts and the scenario's parameters.
//!
//! - [`data`]: the output directory, scenario and private files read back;
//! - [`series`]: the curves (`e_r`, its rate, tracking errors, positions, adaptive states);
//! - [`model`]: the data scenarios' training loss, accuracy or residual, and coefficients;
//! - [`axis`]: tick positions and log axes that clamp zeros visibly;
//! - [`figures`]: drawing, with `plotters` and an embedded font;
//! - [`table`], [`markdown`]: the text outputs;
//! - [`error`]: what can go wrong ([`ReportError`]).

pub mod axis;
pub mod data;
pub mod error;
pub mod figures;
mod font;
pub mod markdown;
pub mod model;
mod render;
pub mod series;
pub mod table;

pub use data::RunData;
pub use error::{DrawError, NotApplicable, OracleError, ReportError};
pub use figures::{Kind, Outcome, Rendered};

use std::path::{Path, PathBuf};

/// Name of the report file.
pub const REPORT_FILE: &str = "report.md";

/// What [`write`] produced.
#[derive(Debug, Clone)]
pub struct Report {
    /// The directory holding `report.md` and the figures.
    pub dir: PathBuf,
    /// `report.md`.
    pub markdown: PathBuf,
    /// Every figure, rendered or skipped.
    pub figures: Vec<Outcome>,
}

/// Render every figure of `run` into `dir` (created if missing) and write `dir/report.md`.
pub fn write(run: &RunData, dir: &Path) -> Result<Report, ReportError> {
    std::fs::create_dir_all(dir).map_err(|cause| ReportError::CreateDir {
        path: dir.to_path_buf(),
        cause,
    })?;
    let figures = figures::render_all(run, dir)?;
    let text = markdown::markdown(run, &figures);
    let path = dir.join(REPORT_FILE);
    if let Err(cause) = std::fs::write(&path, text) {
        return Err(ReportError::Write { path, cause });
    }
    Ok(Report {
        dir: dir.to_path_buf(),
        markdown: path,
        figures,
    })
}
