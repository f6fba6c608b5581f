//! The data scenarios' model along the run: for each agent's estimate `varpi_i(t)` and for the
//! consensus (the agents' mean), the pooled training loss `F(z) = sum_j f_j(z)` and the
//! classification accuracy (logistic regression) or the residual norm `||X z - y||` (least
//! squares) over every agent's samples; and the final coefficients next to `z*` and
//! scikit-learn's fit (`scikit-learn.json` of the scenario, written by
//! `scripts/data_scenarios.py`), if the scenario has one.
//!
//! Like every figure, this reads every private file: it is an after-run analysis.

use crate::data::RunData;
use crate::error::{NotApplicable, OracleError};
use crate::series::common_rows;
use dptco_engine::objective::Objective;
use std::path::PathBuf;

/// Rows of the trajectories evaluated at most (evenly spread over the rows, which are
/// uniform in the natural clock; the last row always).
const MAX_POINTS: usize = 1500;

/// The scenario's file of scikit-learn's coefficients.
pub const ORACLE_FILE: &str = "scikit-learn.json";

/// What the second curve measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quality {
    /// Fraction of the pooled samples classified correctly (logistic regression).
    Accuracy,
    /// `||X z - y||` over the pooled samples (least squares).
    ResidualNorm,
}

/// The curves of one model: an agent's estimate or the consensus.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelCurve {
    /// `agent <id>` or `consensus`.
    pub label: String,
    /// `F(z(t))`.
    pub loss: Vec<f64>,
    /// Accuracy or residual norm at `z(t)`.
    pub quality: Vec<f64>,
}

/// The model series of a data run.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelSeries {
    /// What [`ModelCurve::quality`] measures.
    pub quality: Quality,
    /// Times.
    pub t: Vec<f64>,
    /// One curve per agent, then the consensus.
    pub curves: Vec<ModelCurve>,
    /// `F(z*)`, the optimal pooled loss.
    pub loss_star: f64,
    /// The quality of `z*`.
    pub quality_star: f64,
}

/// The pooled loss and quality of `z` over every agent's objective.
fn evaluate(objectives: &[&Objective], quality: Quality, z: &[f64]) -> (f64, f64) {
    let loss = objectives.iter().map(|f| f.value(z)).sum();
    let fits = objectives.iter().filter_map(|f| f.data());
    let q = match quality {
        Quality::Accuracy => {
            let (right, all) = fits.fold((0, 0), |(r, a), d| (r + d.correct(z), a + d.samples()));
            right as f64 / all.max(1) as f64
        }
        Quality::ResidualNorm => fits.map(|d| d.residual_norm(z).powi(2)).sum::<f64>().sqrt(),
    };
    (loss, q)
}

/// The model series of `run`; not applicable unless every agent has a data objective of one
/// family.
pub fn series(run: &RunData) -> Result<ModelSeries, NotApplicable> {
    let objectives: Vec<&Objective> = run.privates.iter().map(|p| &p.objective).collect();
    let quality = if objectives
        .iter()
        .all(|f| matches!(f, Objective::Logistic(_)))
    {
        Quality::Accuracy
    } else if objectives
        .iter()
        .all(|f| matches!(f, Objective::LeastSquares(_)))
    {
        Quality::ResidualNorm
    } else {
        return Err(NotApplicable(
            "not every agent has a data objective of one family (least-squares or logistic)".into(),
        ));
    };
    let rows = common_rows(&run.trajectories);
    if rows == 0 {
        return Err(NotApplicable("the trajectories have no common rows".into()));
    }
    let step = rows.div_ceil(MAX_POINTS).max(1);
    let mut picked: Vec<usize> = (0..rows).step_by(step).collect();
    if picked.last() != Some(&(rows - 1)) {
        picked.push(rows - 1);
    }
    let n = run.trajectories.len();
    let mut curves: Vec<ModelCurve> = run
        .privates
        .iter()
        .map(|p| format!("agent {}", p.id))
        .chain(std::iter::once("consensus".to_string()))
        .map(|label| ModelCurve {
            label,
            loss: Vec::new(),
            quality: Vec::new(),
        })
        .collect();
    let mut t = Vec::with_capacity(picked.len());
    for &r in &picked {
        t.push(run.trajectories[0].rows[r][0]);
        let varpi: Vec<Vec<f64>> = run
            .trajectories
            .iter()
            .map(|tr| tr.group(r, "varpi"))
            .collect();
        let m = varpi[0].len();
        let mean: Vec<f64> = (0..m)
            .map(|c| varpi.iter().map(|v| v[c]).sum::<f64>() / n as f64)
            .collect();
        for (curve, z) in curves.iter_mut().zip(varpi.iter().chain([&mean])) {
            let (loss, q) = evaluate(&objectives, quality, z);
            curve.loss.push(loss);
            curve.quality.push(q);
        }
    }
    let (loss_star, quality_star) = evaluate(&objectives, quality, &run.summary.z_star);
    Ok(ModelSeries {
        quality,
        t,
        curves,
        loss_star,
        quality_star,
    })
}

/// scikit-learn's fit of the scenario, as `scripts/sklearn_oracle.py` writes it.
#[derive(Debug, Clone, PartialEq)]
pub struct Oracle {
    /// The file read.
    pub file: PathBuf,
    /// The estimator, as the script describes it.
    pub estimator: String,
    /// scikit-learn's version.
    pub version: String,
    /// The coefficients.
    pub coef: Vec<f64>,
}

/// The scenario's `scikit-learn.json`: `None` if it has none, `Err` naming the file if it is
/// not usable.
pub fn oracle(run: &RunData) -> Option<Result<Oracle, OracleError>> {
    let file = run.scenario.dir.join(ORACLE_FILE);
    let text = std::fs::read_to_string(&file).ok()?;
    Some(parse_oracle(file, &text))
}

/// The oracle in `text`, read from `file`.
fn parse_oracle(file: PathBuf, text: &str) -> Result<Oracle, OracleError> {
    let v: serde_json::Value = match serde_json::from_str(text) {
        Ok(v) => v,
        Err(cause) => return Err(OracleError::Json { file, cause }),
    };
    let Some(coef) = v["coef"].as_array() else {
        return Err(OracleError::NoCoefficients { file });
    };
    let Some(coef) = coef
        .iter()
        .map(|c| c.as_f64())
        .collect::<Option<Vec<f64>>>()
    else {
        return Err(OracleError::NotANumber { file });
    };
    Ok(Oracle {
        file,
        estimator: v["estimator"].as_str().unwrap_or("?").to_string(),
        version: v["scikit_learn"].as_str().unwrap_or("?").to_string(),
        coef,
    })
}

/// The names of the coordinates of `z`: the public `[features]` names and `intercept`, or
/// `z1..zm` without them.
pub fn coordinate_names(run: &RunData) -> Vec<String> {
    let m = run.scenario.spec.dimension;
    let mut names: Vec<String> = match &run.scenario.spec.features {
        Some(f) => f.names.clone(),
        None => Vec::new(),
    };
    if names.len() + 1 == m {
        names.push("intercept".into());
    }
    if names.len() != m {
        names = (1..=m).map(|i| format!("z{i}")).collect();
    }
    names
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each unusable oracle file gives its own error, whose message names the file.
    #[test]
    fn an_unusable_oracle_names_the_file_and_what_is_wrong() {
        let file = PathBuf::from("s/scikit-learn.json");
        let cases = [
            ("{", "s/scikit-learn.json: EOF while parsing an object"),
            (
                "{\"estimator\": \"x\"}",
                "s/scikit-learn.json: no `coef` array",
            ),
            (
                "{\"coef\": [1.0, \"a\"]}",
                "s/scikit-learn.json: a coefficient is not a number",
            ),
        ];
        for (text, message) in cases {
            let err = parse_oracle(file.clone(), text).unwrap_err();
            assert!(err.to_string().starts_with(message), "{err}");
        }
        assert!(matches!(
            parse_oracle(file.clone(), "[").unwrap_err(),
            OracleError::Json { .. }
        ));
        let o = parse_oracle(
            file.clone(),
            "{\"coef\": [1.5, -2], \"estimator\": \"LogisticRegression\", \"scikit_learn\": \"1.5\"}",
        )
        .unwrap();
        assert_eq!(o.coef, vec![1.5, -2.0]);
        assert_eq!(
            (o.estimator.as_str(), o.version.as_str()),
            ("LogisticRegression", "1.5")
        );
        assert_eq!(o.file, file);
    }
}
