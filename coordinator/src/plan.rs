//! `coordinator plan` (the accuracy planner, `dptco_plan::accuracy`) and the pre-flight
//! prediction of `simulate` and `launch`. Both read every private file.

use crate::cli::PlanArgs;
use anyhow::Result;
use dptco_formats::scenario::{PrivateSpec, Scenario};
use dptco_plan::accuracy;

/// Print the plan of a scenario.
pub fn run(args: &PlanArgs) -> Result<()> {
    if let Some(t) = args.target {
        if !(t > 0.0 && t.is_finite()) {
            return Err(crate::cli::BadFlags(format!(
                "--target must be a positive error, got {t}"
            ))
            .into());
        }
    }
    let scenario = crate::cli::load_scenario(&args.scenario)?;
    let privates = scenario.load_all_private()?;
    let plan = accuracy::plan(&scenario, &privates, args.target)?;
    print!("{plan}");
    Ok(())
}

/// The pre-flight prediction: warns when the predicted error at `t_end` exceeds
/// `accuracy::WARN_ABOVE`, naming the gain that would reach `accuracy::WARN_GOAL`. A scenario the
/// planner cannot handle is reported and does not stop the run.
pub fn preflight(scenario: &Scenario, privates: &[PrivateSpec]) {
    match accuracy::plan(scenario, privates, None) {
        Ok(p) => {
            tracing::info!(
                predicted_error = p.predicted_error,
                slowest_rate = p.slowest_rate,
                s_end = p.s_end,
                "planner: predicted generator error at t_end"
            );
            if let Some(w) = p.warning() {
                tracing::warn!("{w}");
            }
        }
        Err(e) => tracing::warn!("planner: no prediction: {e}"),
    }
}
