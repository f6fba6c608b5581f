//! The report's errors: [`ReportError`] for what stops a report, [`DrawError`] for a drawing
//! backend's failure, [`NotApplicable`] for why a figure is skipped, [`OracleError`] for a
//! scenario's scikit-learn file that cannot be shown.
//!
//! Every message about a file names it. Causes are quoted in the messages and deliberately
//! not error `source`s, so that an error chain printed with `{:#}` does not repeat them.

use dptco_formats::output::OutputError;
use dptco_formats::scenario::ScenarioError;
use plotters::drawing::DrawingAreaErrorKind;
use std::path::PathBuf;
use thiserror::Error;

/// Why a report could not be written.
#[derive(Debug, Error)]
pub enum ReportError {
    /// A directory could not be created.
    #[error("cannot create {path}: {cause}")]
    CreateDir {
        /// The directory.
        path: PathBuf,
        /// The cause.
        cause: std::io::Error,
    },
    /// A file could not be written.
    #[error("cannot write {path}: {cause}")]
    Write {
        /// The file.
        path: PathBuf,
        /// The cause.
        cause: std::io::Error,
    },
    /// A PNG file could not be encoded or written.
    #[error("cannot write {path}: {cause}")]
    Png {
        /// The file.
        path: PathBuf,
        /// The encoder's error (an I/O error included).
        cause: png::EncodingError,
    },
    /// A figure could not be drawn.
    #[error("cannot draw {path}: {cause}")]
    Draw {
        /// The figure's file.
        path: PathBuf,
        /// The backend's error.
        cause: DrawError,
    },
    /// The embedded font (`assets/DejaVuSans.ttf`) was refused by the font renderer.
    #[error("the embedded font cannot be parsed")]
    Font,
    /// The run's outputs (`summary.json`, a trajectory) cannot be read; the message names
    /// the file.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// A scenario or private file cannot be read or is invalid; the message names the file.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The after-run analysis of the output directory failed.
    #[error("cannot analyse {dir}: {cause}")]
    Analysis {
        /// The output directory.
        dir: PathBuf,
        /// What went wrong.
        cause: OutputError,
    },
    /// The scenario is not the one the run used.
    #[error(
        "scenario {dir} does not match the run: the run has {what} {run}, the scenario {here}"
    )]
    Mismatch {
        /// The scenario directory.
        dir: PathBuf,
        /// What differs, e.g. `topology`.
        what: &'static str,
        /// The run's value.
        run: String,
        /// The scenario's value.
        here: String,
    },
}

/// A drawing backend's failure (`plotters`), whatever the backend.
#[derive(Debug, Error)]
#[error("{0}")]
pub struct DrawError(Box<dyn std::error::Error + Send + Sync + 'static>);

impl<E> From<DrawingAreaErrorKind<E>> for DrawError
where
    E: std::error::Error + Send + Sync + 'static,
{
    fn from(e: DrawingAreaErrorKind<E>) -> Self {
        DrawError(Box::new(e))
    }
}

/// Why a figure does not apply to a run (it is skipped, never drawn empty).
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("{0}")]
pub struct NotApplicable(pub String);

/// Why a scenario's `scikit-learn.json` ([`crate::model::oracle`]) cannot be shown; the
/// message names the file.
#[derive(Debug, Error)]
pub enum OracleError {
    /// The file is not JSON.
    #[error("{file}: {cause}")]
    Json {
        /// The file.
        file: PathBuf,
        /// The parser's error, with line and column.
        cause: serde_json::Error,
    },
    /// The file has no `coef` array.
    #[error("{file}: no `coef` array")]
    NoCoefficients {
        /// The file.
        file: PathBuf,
    },
    /// An entry of `coef` is not a number.
    #[error("{file}: a coefficient is not a number")]
    NotANumber {
        /// The file.
        file: PathBuf,
    },
}
