//! The data families of a private file (`least-squares`, `logistic`) and the public feature
//! scaling: from the `[objective]` table and the CSV file it names to the engine's
//! [`Objective`] on in-memory samples.
//!
//! ```toml
//! [objective]                 # private file agent-<id>.toml
//! family = "logistic"         # or "least-squares"
//! data = "agent-1.csv"        # relative to this private file
//! label = "target"            # the label (logistic: 0/1 or -1/1) or target column
//! intercept = true            # append a constant column 1 (default false)
//! lambda = 0.1                # ridge weight; 0 only where the data alone are strongly convex
//! ```
//!
//! Every other column of the data file is a feature, in file order. If the public file has a
//! `[features]` table, the feature columns must be exactly its `names`, in order, and each is
//! standardised as `(x - mean) / scale` with its public statistics, so that every agent
//! scales its samples the same way.

use crate::data_file::{DataFileError, Table};
use crate::scenario::error::ScenarioError;
use dptco_engine::data_fit::DataFit;
use dptco_engine::objective::Objective;
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The data families of `[objective] family`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DataFamily {
    /// `1/2 ||X z - y||^2 + lambda/2 ||z||^2`.
    LeastSquares,
    /// `sum_k log(1 + exp(-l_k x_k' z)) + lambda/2 ||z||^2`.
    Logistic,
}

impl DataFamily {
    /// The family's name in files.
    pub fn name(self) -> &'static str {
        match self {
            DataFamily::LeastSquares => "least-squares",
            DataFamily::Logistic => "logistic",
        }
    }

    /// The family named `name`, if it is a data family.
    pub fn from_name(name: &str) -> Option<DataFamily> {
        [DataFamily::LeastSquares, DataFamily::Logistic]
            .into_iter()
            .find(|f| f.name() == name)
    }
}

/// `[objective]` of a private file of a data family, as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataObjectiveSpec {
    /// `least-squares` or `logistic`.
    pub family: DataFamily,
    /// The CSV data file, relative to the private file's directory.
    pub data: PathBuf,
    /// The column holding the target (least squares) or the label (logistic).
    pub label: String,
    /// Whether a constant column 1 is appended to the features.
    #[serde(default)]
    pub intercept: bool,
    /// The ridge weight, with its place in the file for error messages.
    pub lambda: toml::Spanned<f64>,
}

/// `[features]` of the public file: the feature columns every data file has, in order, and
/// the public statistics that standardise them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeatureScaling {
    /// The feature columns' names, in the order of the coordinates of `z`.
    pub names: Vec<String>,
    /// The value subtracted from each feature.
    pub mean: Vec<f64>,
    /// The positive value each centred feature is divided by.
    pub scale: Vec<f64>,
}

impl FeatureScaling {
    /// Check lengths, finiteness and positive scales; returns the field and the problem.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        let n = self.names.len();
        if self.mean.len() != n || self.scale.len() != n {
            return Err((
                "features.mean",
                format!(
                    "names, mean and scale must have the same length, got {n}, {} and {}",
                    self.mean.len(),
                    self.scale.len()
                ),
            ));
        }
        for (i, name) in self.names.iter().enumerate() {
            if name.is_empty() || self.names[..i].contains(name) {
                return Err((
                    "features.names",
                    format!("entry {i} `{name}` is empty or repeated"),
                ));
            }
        }
        if let Some(i) = self.mean.iter().position(|x| !x.is_finite()) {
            return Err(("features.mean", format!("entry {i} is not finite")));
        }
        if let Some(i) = self.scale.iter().position(|x| !(x.is_finite() && *x > 0.0)) {
            return Err((
                "features.scale",
                format!("entry {i} must be finite and positive"),
            ));
        }
        Ok(())
    }
}

/// Where the public file's settings come from: its path, `dimension` and `[features]`.
#[derive(Debug, Clone, Copy)]
pub struct PublicContext<'a> {
    /// The public scenario file.
    pub file: &'a Path,
    /// The problem dimension `m`.
    pub dimension: usize,
    /// The feature scaling, if the public file has one.
    pub features: Option<&'a FeatureScaling>,
}

/// The 1-based line and column of byte `offset` in `text`.
fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
    (line, column)
}

/// The feature columns of `table` (0-based, every column but the label), checked against the
/// public names if there are any.
fn feature_columns(
    table: &Table,
    label: usize,
    public: &PublicContext,
) -> Result<Vec<usize>, DataFileError> {
    let columns: Vec<usize> = (0..table.columns.len()).filter(|&c| c != label).collect();
    let Some(features) = public.features else {
        return Ok(columns);
    };
    for (i, &c) in columns.iter().enumerate() {
        let name = &table.columns[c];
        if features.names.get(i) == Some(name) {
            continue;
        }
        let problem = match features.names.iter().position(|n| n == name) {
            None => format!(
                "unknown column: not one of the features of {} (`features.names`) nor the label",
                public.file.display()
            ),
            Some(j) => format!(
                "is feature {} of {} (`features.names`) but feature {} here: the columns must be in the public order",
                j + 1,
                public.file.display(),
                i + 1
            ),
        };
        return Err(table.cell_error(1, c, problem));
    }
    if let Some(missing) = features.names.get(columns.len()) {
        return Err(table.line_error(
            1,
            format!(
                "has no column `{missing}`, a feature of {} (`features.names`)",
                public.file.display()
            ),
        ));
    }
    Ok(columns)
}

/// Logistic labels as `-1`/`1`: each label must be in `{0, 1}` or in `{-1, 1}`, the same set
/// for the whole file.
fn labels_pm1(table: &Table, label: usize) -> Result<Vec<f64>, DataFileError> {
    let mut negative: Option<(f64, usize)> = None;
    let mut out = Vec::with_capacity(table.rows.len());
    for (line, row) in &table.rows {
        let l = row[label];
        if l == 1.0 {
            out.push(1.0);
            continue;
        }
        if l != 0.0 && l != -1.0 {
            return Err(table.cell_error(
                *line,
                label,
                format!("label {l} is outside the allowed set: labels are 0 and 1, or -1 and 1"),
            ));
        }
        match negative {
            Some((first, first_line)) if first != l => {
                return Err(table.cell_error(
                    *line,
                    label,
                    format!(
                        "label {l} is outside the allowed set: line {first_line} has the label {first}, so labels are {first} and 1"
                    ),
                ))
            }
            None => negative = Some((l, *line)),
            _ => {}
        }
        out.push(-1.0);
    }
    Ok(out)
}

/// Read the data file of `spec` (in the private file `private_file`, whose text is `text`)
/// and build the objective.
pub fn load(
    private_file: &Path,
    text: &str,
    spec: &DataObjectiveSpec,
    public: &PublicContext,
) -> Result<Objective, ScenarioError> {
    let dir = private_file.parent().unwrap_or(Path::new(""));
    let table = Table::read(&dir.join(&spec.data))?;
    let label = table.column(&spec.label).ok_or_else(|| {
        table.line_error(
            1,
            format!(
                "unknown column `{}` (`objective.label` of {}): the columns are {:?}",
                spec.label,
                private_file.display(),
                table.columns
            ),
        )
    })?;
    let columns = feature_columns(&table, label, public)?;
    let width = columns.len() + usize::from(spec.intercept);
    if width != public.dimension {
        return Err(table
            .line_error(
                1,
                format!(
                    "has {} feature columns{}, {width} coordinates, but the scenario's dimension is {} (`dimension` of {})",
                    columns.len(),
                    if spec.intercept { " and the intercept" } else { "" },
                    public.dimension,
                    public.file.display()
                ),
            )
            .into());
    }
    let targets = match spec.family {
        DataFamily::LeastSquares => table.rows.iter().map(|(_, r)| r[label]).collect(),
        DataFamily::Logistic => labels_pm1(&table, label)?,
    };
    let features = DMatrix::from_fn(table.rows.len(), width, |k, c| match columns.get(c) {
        Some(&col) => {
            let x = table.rows[k].1[col];
            match public.features {
                Some(f) => (x - f.mean[c]) / f.scale[c],
                None => x,
            }
        }
        None => 1.0,
    });
    let fit = DataFit {
        features,
        targets,
        lambda: *spec.lambda.get_ref(),
    };
    let objective = match spec.family {
        DataFamily::LeastSquares => Objective::LeastSquares(fit),
        DataFamily::Logistic => Objective::Logistic(fit),
    };
    objective
        .validate(public.dimension)
        .map_err(|e| match e.field {
            "lambda" => {
                let (line, column) = line_column(text, spec.lambda.span().start);
                ScenarioError::InvalidAt {
                    file: private_file.to_path_buf(),
                    line,
                    column,
                    field: "objective.lambda".into(),
                    problem: e.problem,
                }
            }
            field => ScenarioError::Invalid {
                file: table.file.clone(),
                field: field.into(),
                problem: e.problem,
            },
        })?;
    Ok(objective)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_and_columns_count_from_one() {
        let text = "a = 1\n[objective]\nlambda = -1.0\n";
        let at = text.find("-1.0").unwrap();
        assert_eq!(line_column(text, at), (3, 10));
        assert_eq!(line_column(text, 0), (1, 1));
    }

    #[test]
    fn family_names_round_trip() {
        for f in [DataFamily::LeastSquares, DataFamily::Logistic] {
            assert_eq!(DataFamily::from_name(f.name()), Some(f));
        }
        assert_eq!(DataFamily::from_name("quadratic"), None);
    }
}
