//! The accuracy planner for a scenario: from the public file and every private file, the
//! generator's predicted error at `t_end`, its ticks and rounds, and the gains and step that
//! reach a target error. The mathematics is `dptco_plan::linear`; this module turns the
//! files into its plain inputs (the centralised `z*`, the Hessians there, the weighted
//! Laplacian, the initial errors) and puts the paper's sufficient condition eq. (par_alpha)
//! next to the answer.
//!
//! Like the after-run analysis it needs every private file, so only the tools that read them
//! all call it (`coordinator plan`, and `simulate` and `launch`'s pre-flight).
//!
//! # What is predicted
//!
//! The linearised error `(varpi - z*, p - p*)` is propagated from the files' initial state with
//! the scheme's own one-step map for the schedule's steps in `s`; the prediction is the
//! largest `|varpi_i(t_end) - z*|` (`max_varpi_error` of `summary.json`). The masked mode adds
//! zero-sum random masks to `p_i(t0)` which no file holds: its prediction is that of the plain
//! run. Below about `1e-15 (1 + |z*|)` a measured error is rounding, not the generator's decay.
//!
//! # What is recommended
//!
//! For `--target ERR`: the step `h` in `s` (`max_step` with `spacing = "uniform-s"`) that
//! decays the error fastest per tick within both the scheme's exact stability region on the
//! spectrum and the pre-flight check's bound (`stability`), the fewest ticks of that step that
//! reach `ERR`, and the gain constant that puts `s_end` there, for every gain family `alpha`
//! may have (`s_end` is proportional to the constant: `k` of `k mu` and `k mu^p`, `k1` of
//! `k1 mu exp(k2 mu)`). The families with a shape parameter keep the scenario's (`p = 1.5`
//! for `k mu^p` when the scenario uses another family). It also gives the constant for the
//! scenario's own family and `max_step`, the smallest change.

use crate::conditions;
use crate::linear::{self as planner, EqualSteps, Linearisation, PlannerError};
use crate::stability;
use dptco_engine::clock::{NaturalClock, Schedule, Spacing};
use dptco_engine::gains::GainFn;
use dptco_engine::generator::Scheme;
use dptco_engine::solver;
use dptco_formats::scenario::{PrivateSpec, Scenario, MAX_TICKS};
use nalgebra::DVector;
use std::fmt;

/// Above this predicted error at `t_end` the pre-flight warns.
pub const WARN_ABOVE: f64 = 1e-6;

/// The error the pre-flight's warning names a gain for.
pub const WARN_GOAL: f64 = 1e-10;

/// Ticks up to which unequal steps (`uniform-t`) are propagated one at a time.
const STEP_BY_STEP_LIMIT: usize = 200_000;

/// Why a scenario cannot be planned.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    /// The centralised solver found no optimum.
    #[error("{scenario}: the centralised solver found no optimum z* to linearise at")]
    Solver {
        /// The scenario's name.
        scenario: String,
    },
    /// The linearisation cannot be planned.
    #[error("{scenario}: {reason}")]
    Planner {
        /// The scenario's name.
        scenario: String,
        /// The planner's reason (quoted, not a `source`, so that a chain does not repeat it).
        reason: PlannerError,
    },
}

/// One gain family's constant for a goal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GainChoice {
    /// The gain with the recommended constant.
    pub alpha: GainFn,
    /// The constant eq. (par_alpha) asks of the same family (`NaN` if it never holds).
    pub par_alpha_constant: f64,
}

impl GainChoice {
    /// How many times larger eq. (par_alpha)'s constant is than the recommended one.
    pub fn conservatism(&self) -> f64 {
        self.par_alpha_constant / constant(self.alpha)
    }
}

/// What reaches a target error.
#[derive(Debug, Clone, PartialEq)]
pub struct Recommendation {
    /// The target error at `t_end`.
    pub target: f64,
    /// The recommended step in `s` (`max_step` with `spacing = "uniform-s"`).
    pub max_step: f64,
    /// Ticks with that step.
    pub ticks: u64,
    /// Rounds with that step.
    pub rounds: u64,
    /// The natural clock at `t_end` needed.
    pub s_end: f64,
    /// The constant for every family.
    pub families: Vec<GainChoice>,
    /// The scenario's own family with its own `max_step` (uniform-s) and the ticks then.
    pub same_step: Option<(GainChoice, u64)>,
}

/// The planner's answer for a scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The scenario's name.
    pub scenario: String,
    /// Agents.
    pub n: usize,
    /// Dimension.
    pub m: usize,
    /// `lambda_2` and `lambda_N` of the weighted Laplacian.
    pub lambda: (f64, f64),
    /// The centralised optimum.
    pub z_star: Vec<f64>,
    /// `max_i |varpi_i(t0) - z*|`.
    pub initial_error: f64,
    /// Norm of the whole initial error `(varpi - z*, p - p*)`.
    pub initial_state_error: f64,
    /// Slowest rate `r` in `s` of the linearisation.
    pub slowest_rate: f64,
    /// Largest eigenvalue magnitude.
    pub fastest_magnitude: f64,
    /// The scheme.
    pub scheme: Scheme,
    /// The scheme's exact stable step on the spectrum.
    pub stable_step: f64,
    /// The pre-flight check's stable step in `s` (`bound / max(lambda_max(L + H), 2)`).
    pub checked_step: f64,
    /// The scenario's gain.
    pub alpha: GainFn,
    /// `t_end`.
    pub t_end: f64,
    /// `s(t_end)`.
    pub s_end: f64,
    /// Ticks of the schedule.
    pub ticks: u64,
    /// Rounds (ticks times stages).
    pub rounds: u64,
    /// The largest step in `s` of the schedule.
    pub largest_step: f64,
    /// The predicted `max_i |varpi_i(t_end) - z*|`.
    pub predicted_error: f64,
    /// The cruder `|x0| exp(-r s_end)`.
    pub rate_bound: f64,
    /// `c*` of eq. (c_1).
    pub c_star: f64,
    /// The constant eq. (par_alpha) asks of the scenario's family.
    pub par_alpha_constant: f64,
    /// For `--target`, or for the warning's goal.
    pub recommendation: Option<Recommendation>,
}

/// The multiplicative constant of a gain (`k`, `k1` or `c`).
pub fn constant(g: GainFn) -> f64 {
    match g {
        GainFn::Linear { k } | GainFn::Power { k, .. } => k,
        GainFn::LinearExp { k1, .. } => k1,
        GainFn::Exp { c, .. } => c,
    }
}

/// The same family with another multiplicative constant.
pub fn with_constant(g: GainFn, c: f64) -> GainFn {
    match g {
        GainFn::Linear { .. } => GainFn::Linear { k: c },
        GainFn::Power { p, .. } => GainFn::Power { k: c, p },
        GainFn::LinearExp { k2, .. } => GainFn::LinearExp { k1: c, k2 },
        GainFn::Exp { k, .. } => GainFn::Exp { c, k },
    }
}

/// The families `alpha` may have, with constant 1 (see the module documentation).
fn families(alpha: GainFn) -> Vec<GainFn> {
    let p = match alpha {
        GainFn::Power { p, .. } => p,
        _ => 1.5,
    };
    let mut v = vec![GainFn::Linear { k: 1.0 }, GainFn::Power { k: 1.0, p }];
    if let GainFn::LinearExp { k2, .. } = alpha {
        v.push(GainFn::LinearExp { k1: 1.0, k2 });
    }
    v
}

/// Round `x > 0` up to three significant digits.
fn round_up(x: f64) -> f64 {
    if !(x > 0.0 && x.is_finite()) {
        return x;
    }
    let digits = 10f64.powi(x.log10().floor() as i32 - 2);
    let r = (x / digits).ceil() * digits;
    let r = if r < x { r + digits } else { r };
    // The nearest f64 to the three-digit decimal, so that it prints as one.
    let short: f64 = format!("{r:.2e}").parse().unwrap_or(r);
    if short < x {
        r
    } else {
        short
    }
}

/// Round `x > 0` down to three significant digits.
fn round_down(x: f64) -> f64 {
    if !(x > 0.0 && x.is_finite()) {
        return x;
    }
    let digits = 10f64.powi(x.log10().floor() as i32 - 2);
    let r = (x / digits).floor() * digits;
    let r = if r > x { r - digits } else { r };
    let short: f64 = format!("{r:.2e}").parse().unwrap_or(r);
    if short > x {
        r
    } else {
        short
    }
}

/// The planner's inputs: the linearisation at `z*`, the initial error on it and its spectrum.
struct Model {
    lin: Linearisation,
    x0: DVector<f64>,
    eigenvalues: Vec<nalgebra::Complex<f64>>,
    /// The centralised optimum the generator is linearised at.
    z: Vec<f64>,
    /// Slowest rate and largest eigenvalue magnitude of the spectrum.
    slowest_rate: f64,
    fastest_magnitude: f64,
}

impl Model {
    /// Solves for `z*`, linearises the generator there (the topology's Laplacian, the
    /// Hessians at `z*`) and reduces the files' initial error `(varpi - z*, p - p*)` onto it.
    fn new(scenario: &Scenario, privates: &[PrivateSpec]) -> Result<Model, PlanError> {
        let name = &scenario.spec.name;
        let m = scenario.spec.dimension;
        let n = privates.len();
        let objectives: Vec<_> = privates.iter().map(|p| p.objective.clone()).collect();
        let start: Vec<f64> = (0..m)
            .map(|c| privates.iter().map(|p| p.generator.varpi0[c]).sum::<f64>() / n.max(1) as f64)
            .collect();
        let opt = solver::solve(&objectives, &start).ok_or_else(|| PlanError::Solver {
            scenario: name.clone(),
        })?;
        let z = opt.z.clone();
        let planner_error = |reason| PlanError::Planner {
            scenario: name.clone(),
            reason,
        };
        let hessians: Vec<_> = objectives.iter().map(|f| f.hessian(&z)).collect();
        let lin =
            Linearisation::new(&scenario.topology.laplacian(), &hessians).map_err(planner_error)?;
        let mut varpi_err = Vec::new();
        let mut p_err = Vec::new();
        let mut grad = vec![0.0; m];
        for (p, f) in privates.iter().zip(&objectives) {
            f.gradient(&z, &mut grad);
            varpi_err.push((0..m).map(|c| p.generator.varpi0[c] - z[c]).collect());
            // p_i* = -grad f_i(z*).
            p_err.push((0..m).map(|c| p.generator.p0[c] + grad[c]).collect());
        }
        let x0 = lin.reduce(&varpi_err, &p_err);
        let spectrum = lin.spectrum().map_err(planner_error)?;
        Ok(Model {
            x0,
            eigenvalues: spectrum.eigenvalues,
            lin,
            z,
            slowest_rate: spectrum.slowest_rate,
            fastest_magnitude: spectrum.fastest_magnitude,
        })
    }
}

/// Plan a scenario: the prediction, and a recommendation for `target` (or, when the prediction
/// exceeds [`WARN_ABOVE`], for [`WARN_GOAL`]).
pub fn plan(
    scenario: &Scenario,
    privates: &[PrivateSpec],
    target: Option<f64>,
) -> Result<Plan, PlanError> {
    let model = Model::new(scenario, privates)?;
    let schedule = &scenario.spec.schedule;
    let (clock, t_end) = (scenario.clock(), scenario.t_end());
    let s_end = clock.s_of_t(t_end);
    let ticks = Schedule::tick_count(&clock, t_end, schedule.max_step, schedule.spacing) as u64;
    let stages = schedule.scheme.stages() as u64;
    let predicted_error = predict(&model, scenario);
    let stable_step = planner::stable_step(schedule.scheme, &model.eigenvalues);
    let checked = stability::step_stability(scenario, privates);
    let checked_step = checked.bound / checked.extent();
    let constants = conditions::generator_constants(scenario, privates, &model.z);
    let c_star = constants.c_star;
    let goal = target.or((predicted_error > WARN_ABOVE).then_some(WARN_GOAL));
    let recommendation = goal.map(|goal| {
        let cap = stable_step.min(checked_step);
        recommend(scenario, &model, goal, cap, stable_step, c_star)
    });
    Ok(Plan {
        scenario: scenario.spec.name.clone(),
        n: privates.len(),
        m: scenario.spec.dimension,
        lambda: (constants.lambda_2, constants.lambda_n),
        initial_error: model.lin.varpi_error(&model.x0),
        initial_state_error: model.x0.norm(),
        slowest_rate: model.slowest_rate,
        fastest_magnitude: model.fastest_magnitude,
        scheme: schedule.scheme,
        stable_step,
        checked_step,
        alpha: scenario.spec.gains.alpha,
        t_end,
        s_end,
        ticks,
        rounds: ticks * stages,
        largest_step: Schedule::largest_step(&clock, t_end, schedule.max_step, schedule.spacing),
        predicted_error,
        rate_bound: model.x0.norm() * (-model.slowest_rate * s_end).exp(),
        c_star,
        par_alpha_constant: par_alpha_constant(
            scenario,
            with_constant(scenario.spec.gains.alpha, 1.0),
            c_star,
        ),
        recommendation,
        z_star: model.z,
    })
}

/// What reaches `goal`: the step within `cap` that decays fastest per tick (rounded down),
/// the fewest ticks of it, every family's constant for the `s_end` they need, and the
/// scenario's own family with its own `max_step` where that step is stable (`stable_step`)
/// and uniform in `s`.
fn recommend(
    scenario: &Scenario,
    model: &Model,
    goal: f64,
    cap: f64,
    stable_step: f64,
    c_star: f64,
) -> Recommendation {
    let schedule = &scenario.spec.schedule;
    let (h, _) = planner::best_step(schedule.scheme, &model.eigenvalues, cap);
    let h = round_down(h);
    let reach = planner::steps_to_reach(
        &model.lin,
        schedule.scheme,
        h,
        &model.x0,
        goal,
        MAX_TICKS as u64,
    );
    let (ticks, s_needed) = match reach {
        Some(k) => (k.max(1), k.max(1) as f64 * h),
        None => (u64::MAX, f64::INFINITY),
    };
    // Only where the scenario's own step is stable and uniform in s.
    let keep = schedule.spacing == Spacing::UniformS && schedule.max_step <= stable_step;
    let same_step = keep
        .then(|| {
            planner::steps_to_reach(
                &model.lin,
                schedule.scheme,
                schedule.max_step,
                &model.x0,
                goal,
                MAX_TICKS as u64,
            )
        })
        .flatten()
        .map(|k| {
            let k = k.max(1);
            let unit = with_constant(scenario.spec.gains.alpha, 1.0);
            let s_needed = k as f64 * schedule.max_step;
            (gain_choice(scenario, unit, s_needed, c_star), k)
        });
    Recommendation {
        target: goal,
        max_step: h,
        ticks,
        rounds: ticks.saturating_mul(schedule.scheme.stages() as u64),
        s_end: s_needed,
        families: families(scenario.spec.gains.alpha)
            .into_iter()
            .map(|unit| gain_choice(scenario, unit, s_needed, c_star))
            .collect(),
        same_step,
    }
}

/// The family of `unit` (constant 1) with the constant (rounded up) whose natural clock
/// reaches `s_needed` at `t_end`, and the constant eq. (par_alpha) asks of it.
fn gain_choice(scenario: &Scenario, unit: GainFn, s_needed: f64, c_star: f64) -> GainChoice {
    let s1 = NaturalClock {
        alpha: unit,
        horizon: scenario.horizon(),
    }
    .s_of_t(scenario.t_end());
    GainChoice {
        alpha: with_constant(unit, round_up(s_needed / s1)),
        par_alpha_constant: par_alpha_constant(scenario, unit, c_star),
    }
}

/// The predicted error at `t_end` with the scenario's own schedule.
fn predict(model: &Model, scenario: &Scenario) -> f64 {
    let schedule = &scenario.spec.schedule;
    let (clock, t_end) = (scenario.clock(), scenario.t_end());
    let count = Schedule::tick_count(&clock, t_end, schedule.max_step, schedule.spacing);
    match schedule.spacing {
        // Adaptive: at most `max_step`, as uniform-s there (its early steps are smaller).
        Spacing::UniformS | Spacing::Adaptive => {
            let h = clock.s_of_t(t_end) / count;
            let x = EqualSteps::new(&model.lin, schedule.scheme, h).apply(count as u64, &model.x0);
            model.lin.varpi_error(&x)
        }
        Spacing::UniformT if count as usize <= STEP_BY_STEP_LIMIT => {
            let steps: Vec<f64> = scenario.schedule().ticks.iter().map(|t| t.h).collect();
            let x = planner::propagate(&model.lin, schedule.scheme, &steps, &model.x0);
            model.lin.varpi_error(&x)
        }
        Spacing::UniformT => {
            // Too many ticks to propagate: the slowest mode's decay over every step.
            let decay: f64 = scenario
                .schedule()
                .ticks
                .iter()
                .map(|t| planner::decay_per_step(schedule.scheme, &model.eigenvalues, t.h))
                .sum();
            model.x0.norm() * (-decay).exp()
        }
    }
}

/// The constant eq. (par_alpha), `d alpha/d mu <= c* mu^-2 alpha^2 / 2`, asks of the family
/// of `unit` (constant 1) on the run's range of `mu`: `max 2 delta(mu) / (c* g(mu))`.
fn par_alpha_constant(scenario: &Scenario, unit: GainFn, c_star: f64) -> f64 {
    let unit = with_constant(unit, 1.0);
    let mu0 = scenario.horizon().mu0();
    let mu1 = scenario.horizon().mu(scenario.t_end()).max(mu0 * 1.0001);
    let (a, b) = (mu0.ln(), mu1.ln());
    (0..=400)
        .map(|j| (a + (b - a) * j as f64 / 400.0).exp())
        .map(|mu| 2.0 * unit.delta(mu) / (c_star * unit.ln_value(mu).exp()))
        .fold(0.0, f64::max)
}

impl Plan {
    /// The warning of the pre-flight, if the predicted error exceeds [`WARN_ABOVE`].
    pub fn warning(&self) -> Option<String> {
        if self.predicted_error.is_nan() || self.predicted_error <= WARN_ABOVE {
            return None;
        }
        let mut w = format!(
            "the planner predicts a generator error of {:.2e} at t_end = {} (above {WARN_ABOVE:e}; alpha = {}, slowest rate {:.3e} in s, s_end = {:.4})",
            self.predicted_error,
            self.t_end,
            self.alpha.describe(),
            self.slowest_rate,
            self.s_end
        );
        if let Some(r) = &self.recommendation {
            match &r.same_step {
                Some((choice, ticks)) => {
                    w += &format!(
                        "; alpha = {} (k = {}) would reach {:e} with the same max_step ({ticks} ticks)",
                        choice.alpha.describe(),
                        constant(choice.alpha),
                        r.target
                    );
                }
                None if r.ticks != u64::MAX => {
                    w += &format!(
                        "; alpha = {} (k = {}) with max_step = {} would reach {:e}",
                        r.families[0].alpha.describe(),
                        constant(r.families[0].alpha),
                        r.max_step,
                        r.target
                    );
                }
                None => {}
            }
        }
        w += "; see coordinator plan";
        Some(w)
    }
}

impl fmt::Display for Plan {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.fmt_problem(f)?;
        writeln!(f)?;
        self.fmt_as_configured(f)?;
        match &self.recommendation {
            Some(r) => {
                writeln!(f)?;
                r.fmt_for_target(f)
            }
            None => Ok(()),
        }
    }
}

impl Plan {
    /// The problem: its size, `z*`, the linearisation's spectrum and the stable steps.
    fn fmt_problem(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "scenario {}: {} agents, dimension {}, lambda_2 = {:.4e}, lambda_N = {:.4e}",
            self.scenario, self.n, self.m, self.lambda.0, self.lambda.1
        )?;
        writeln!(f, "z* = {:?}", self.z_star)?;
        writeln!(
            f,
            "linearisation at z* (2N-1)m = {}: slowest rate r = {:.4e} in s, fastest |z| = {:.4e}",
            (2 * self.n - 1) * self.m,
            self.slowest_rate,
            self.fastest_magnitude
        )?;
        writeln!(
            f,
            "{} stable step in s: {:.4e} on the spectrum, {:.4e} by the pre-flight check",
            self.scheme.name(),
            self.stable_step,
            self.checked_step
        )?;
        Ok(())
    }

    /// The scenario as configured: its schedule, the initial and predicted errors, and the
    /// constant eq. (par_alpha) asks of its gain.
    fn fmt_as_configured(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "as configured: alpha = {}, t_end = {}, s_end = {:.4}, {} ticks, {} rounds, largest step {:.4e}",
            self.alpha.describe(),
            self.t_end,
            self.s_end,
            self.ticks,
            self.rounds,
            self.largest_step
        )?;
        writeln!(
            f,
            "initial error max_i |varpi_i - z*| = {:.4e} (whole state {:.4e})",
            self.initial_error, self.initial_state_error
        )?;
        writeln!(
            f,
            "predicted error at t_end: {:.3e} (the scheme on the linearisation; |x0| exp(-r s_end) = {:.3e}; below ~1e-15 (1 + |z*|) a run shows rounding)",
            self.predicted_error, self.rate_bound
        )?;
        writeln!(
            f,
            "eq. (par_alpha), the paper's sufficient condition (c* = {:.4e}): {} needs constant >= {:.4e} ({:.1}x the scenario's {})",
            self.c_star,
            self.alpha.describe(),
            self.par_alpha_constant,
            self.par_alpha_constant / constant(self.alpha),
            constant(self.alpha)
        )?;
        Ok(())
    }
}

impl Recommendation {
    /// The recommendation for the target: the step, the ticks, and every family's constant.
    fn fmt_for_target(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.ticks == u64::MAX {
            return writeln!(
                f,
                "target {:e}: not reached within {MAX_TICKS} ticks of any stable step",
                self.target
            );
        }
        writeln!(
            f,
            "target {:e} at t_end: max_step = {} (spacing uniform-s), s_end = {:.4}, {} ticks, {} rounds",
            self.target, self.max_step, self.s_end, self.ticks, self.rounds
        )?;
        writeln!(
            f,
            "  {:<28} {:>12} {:>16} {:>12}",
            "alpha", "constant", "par_alpha needs", "par/ours"
        )?;
        for c in &self.families {
            writeln!(
                f,
                "  {:<28} {:>12} {:>16.4e} {:>11.1}x",
                c.alpha.describe(),
                constant(c.alpha),
                c.par_alpha_constant,
                c.conservatism()
            )?;
        }
        if let Some((c, ticks)) = &self.same_step {
            writeln!(
                f,
                "  with the scenario's max_step: alpha = {} ({ticks} ticks)",
                c.alpha.describe()
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounding_keeps_three_digits_on_the_right_side() {
        assert_eq!(round_up(14.31), 14.4);
        assert_eq!(round_up(0.001234), 0.00124);
        assert_eq!(round_down(0.4642), 0.464);
        assert_eq!(round_down(0.0355864), 0.0355);
        assert!(round_up(3.0) >= 3.0);
    }

    #[test]
    fn the_linear_par_alpha_constant_is_two_over_c_star() {
        let g = GainFn::Linear { k: 7.0 };
        assert_eq!(with_constant(g, 3.0), GainFn::Linear { k: 3.0 });
        assert_eq!(constant(with_constant(g, 3.0)), 3.0);
        // delta(mu) / g(mu) = mu / mu = 1 for k mu.
        let unit = GainFn::Linear { k: 1.0 };
        assert!((2.0 * unit.delta(5.0) / unit.value(5.0) - 2.0).abs() < 1e-15);
    }
}
