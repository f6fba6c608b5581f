//! The checks of the files, one concern each: the public file's fields
//! ([`validate_public`]), its schedule against the clock and the hold phase
//! ([`Scenario::check_schedule_length`]), and each private file against the public one
//! (`Scenario::validate_private`, and the initial `p_i` of all of them).
//!
//! The public checks run in a fixed order and the first problem is reported: dimension and
//! horizon, end, schedule, gains, tracking, privacy, features, runtime.

use super::error::{invalid, ScenarioError};
use super::spec::{EndPolicy, PrivateSpec, PublicSpec, MIN_STEP_RTOL};
use super::{Scenario, MAX_TICKS};
use dptco_engine::clock::{Schedule, Spacing};
use dptco_engine::controller::Controller;
use dptco_engine::gains::GainFn;
use dptco_engine::objective::Objective;
use dptco_engine::plant::Plant;
use std::path::Path;

/// Checks every field of a public file (`file` names it in errors) that needs no topology
/// and no clock; the first problem is returned.
pub(super) fn validate_public(file: &Path, s: &PublicSpec) -> Result<(), ScenarioError> {
    check_problem(file, s)?;
    check_end(file, s)?;
    check_schedule(file, s)?;
    check_gains(file, s)?;
    check_tracking(file, s)?;
    check_privacy(file, s)?;
    check_features(file, s)?;
    check_runtime(file, s)
}

/// `dimension` within the engine's limit, `T` finite and positive, `t0` finite.
fn check_problem(file: &Path, s: &PublicSpec) -> Result<(), ScenarioError> {
    if s.dimension == 0 || s.dimension > dptco_engine::MAX_DIMENSION {
        return Err(invalid(
            file,
            "dimension",
            format!("must be between 1 and {}", dptco_engine::MAX_DIMENSION),
        ));
    }
    if !(s.big_t.is_finite() && s.big_t > 0.0) {
        return Err(invalid(file, "T", "must be finite and positive"));
    }
    if !s.t0.is_finite() {
        return Err(invalid(file, "t0", "must be finite"));
    }
    Ok(())
}

/// `end.eps` in `(0, 1)`, `end.mu_max` finite and above `mu(t0)`.
fn check_end(file: &Path, s: &PublicSpec) -> Result<(), ScenarioError> {
    if !(s.end.eps > 0.0 && s.end.eps < 1.0) {
        return Err(invalid(
            file,
            "end.eps",
            format!("must lie in (0, 1), got {}", s.end.eps),
        ));
    }
    if let Some(mu_max) = s.end.mu_max {
        if !(mu_max.is_finite() && mu_max > 1.0 / s.big_t) {
            return Err(invalid(
                file,
                "end.mu_max",
                "must be finite and above mu(t0) = 1/T",
            ));
        }
    }
    Ok(())
}

/// `schedule.max_step` finite and positive, and the fields of an adaptive schedule.
fn check_schedule(file: &Path, s: &PublicSpec) -> Result<(), ScenarioError> {
    if !(s.schedule.max_step.is_finite() && s.schedule.max_step > 0.0) {
        return Err(invalid(
            file,
            "schedule.max_step",
            "must be finite and positive",
        ));
    }
    validate_step_tolerance(file, s)
}

/// `alpha`, `alpha_x` and `alpha_xi` of class K-infinity; `alpha_s` with valid parameters.
fn check_gains(file: &Path, s: &PublicSpec) -> Result<(), ScenarioError> {
    if !s.gains.alpha.is_class_k_infinity() {
        return Err(invalid(
            file,
            "gains.alpha",
            format!(
                "{} is not a class K-infinity function",
                s.gains.alpha.describe()
            ),
        ));
    }
    for (name, g) in [("alpha_x", s.gains.alpha_x), ("alpha_xi", s.gains.alpha_xi)] {
        if let Some(g) = g {
            if !g.is_class_k_infinity() {
                return Err(invalid(
                    file,
                    format!("gains.{name}"),
                    format!("{} is not a class K-infinity function", g.describe()),
                ));
            }
        }
    }
    if let Some(g) = s.gains.alpha_s {
        g.check_parameters()
            .map_err(|p| invalid(file, "gains.alpha_s", p.to_string()))?;
    }
    Ok(())
}

/// `tracking.rtol` in `(0, 1)`, `tracking.atol` finite and positive.
fn check_tracking(file: &Path, s: &PublicSpec) -> Result<(), ScenarioError> {
    if !(s.tracking.rtol > 0.0
        && s.tracking.rtol < 1.0
        && s.tracking.atol > 0.0
        && s.tracking.atol.is_finite())
    {
        return Err(invalid(
            file,
            "tracking.rtol",
            "rtol must lie in (0, 1) and atol be finite and positive",
        ));
    }
    Ok(())
}

/// `privacy.mask_scale` finite and positive.
fn check_privacy(file: &Path, s: &PublicSpec) -> Result<(), ScenarioError> {
    if !(s.privacy.mask_scale.is_finite() && s.privacy.mask_scale > 0.0) {
        return Err(invalid(
            file,
            "privacy.mask_scale",
            format!("must be finite and positive, got {}", s.privacy.mask_scale),
        ));
    }
    Ok(())
}

/// `[features]`: names, means and scales that fit together.
fn check_features(file: &Path, s: &PublicSpec) -> Result<(), ScenarioError> {
    match &s.features {
        Some(features) => features
            .check()
            .map_err(|(field, problem)| invalid(file, field, problem)),
        None => Ok(()),
    }
}

/// `[runtime]`: positive deadlines, a zenoh lease between 100 ms and 10 minutes.
fn check_runtime(file: &Path, s: &PublicSpec) -> Result<(), ScenarioError> {
    if s.runtime.stage_timeout_ms == 0 || s.runtime.connect_timeout_ms == 0 {
        return Err(invalid(
            file,
            "runtime.stage_timeout_ms",
            "deadlines must be positive",
        ));
    }
    if !(100..=600_000).contains(&s.runtime.zenoh_lease_ms) {
        return Err(invalid(
            file,
            "runtime.zenoh_lease_ms",
            format!(
                "must be 100 to 600000 milliseconds, got {}",
                s.runtime.zenoh_lease_ms
            ),
        ));
    }
    Ok(())
}

/// Refuses bad fields of an adaptive schedule: `rtol` not in `[MIN_STEP_RTOL, 1)`, `atol` or
/// `first_step` not finite and positive, a scheme without an embedded error estimate, the
/// hold policy (its ticks have no step to control), and these fields without `adaptive`.
fn validate_step_tolerance(file: &Path, s: &PublicSpec) -> Result<(), ScenarioError> {
    let sch = &s.schedule;
    if sch.spacing != Spacing::Adaptive {
        for (name, v) in [
            ("rtol", sch.rtol),
            ("atol", sch.atol),
            ("first_step", sch.first_step),
        ] {
            if v.is_some() {
                return Err(invalid(
                    file,
                    format!("schedule.{name}"),
                    format!(
                        "is read only with spacing = \"adaptive\" (spacing is \"{}\")",
                        sch.spacing.name()
                    ),
                ));
            }
        }
        return Ok(());
    }
    if let Some(rtol) = sch.rtol {
        if !(MIN_STEP_RTOL..1.0).contains(&rtol) {
            return Err(invalid(
                file,
                "schedule.rtol",
                format!("must lie in [{MIN_STEP_RTOL:e}, 1) (below it the error estimate is rounding), got {rtol:?}"),
            ));
        }
    }
    for (name, v) in [("atol", sch.atol), ("first_step", sch.first_step)] {
        if let Some(v) = v {
            if !(v.is_finite() && v > 0.0) {
                return Err(invalid(
                    file,
                    format!("schedule.{name}"),
                    format!("must be finite and positive, got {v:?}"),
                ));
            }
        }
    }
    if !sch.scheme.has_error_estimate() {
        return Err(invalid(
            file,
            "schedule.scheme",
            format!(
                "spacing = \"adaptive\" needs a scheme with an embedded error estimate (\"bs32\" or \"dp54\"), got \"{}\"",
                sch.scheme.name()
            ),
        ));
    }
    if s.end.policy == EndPolicy::Hold {
        return Err(invalid(
            file,
            "end.policy",
            "\"hold\" is not available with spacing = \"adaptive\" (a hold tick has no step to control); use a fixed spacing",
        ));
    }
    Ok(())
}

impl Scenario {
    /// Refuses an end that rounds to `t0 + T` (where `mu` is infinite) and a schedule longer
    /// than [`MAX_TICKS`] (or without a finite length).
    pub(super) fn check_schedule_length(&self) -> Result<(), ScenarioError> {
        let h = self.horizon();
        // Also refuses a NaN end.
        if self.t_end().partial_cmp(&(h.t0 + h.big_t)) != Some(std::cmp::Ordering::Less) {
            return Err(invalid(
                &self.file,
                "end.eps",
                format!(
                    "{:?} is too small for T = {:?} and t0 = {:?}: t_end rounds to t0 + T, where mu is infinite",
                    self.spec.end.eps, h.big_t, h.t0
                ),
            ));
        }
        let s_end = self.clock().s_of_t(self.t_end());
        if !s_end.is_finite() {
            return Err(invalid(
                &self.file,
                "gains.alpha",
                format!(
                    "the natural clock s(t) = int alpha(mu) dt overflows before t_end = {:?} (s = {s_end:?}): use a smaller gain or a larger end.eps",
                    self.t_end()
                ),
            ));
        }
        let s = &self.spec.schedule;
        let ticks = Schedule::tick_count(&self.clock(), self.t_end(), s.max_step, s.spacing);
        if !(ticks.is_finite() && ticks <= MAX_TICKS as f64) {
            return Err(self.too_many_ticks(ticks));
        }
        self.check_hold()?;
        let h = Schedule::first_step(&self.clock(), self.t_end(), s.max_step, s.spacing);
        // Below the normal range the steps of later ticks can round to zero as well.
        if h.is_nan() || h < f64::MIN_POSITIVE {
            return Err(invalid(
                &self.file,
                "gains.alpha",
                format!(
                    "the natural clock s(t) = int alpha(mu) dt does not advance over the first tick (step {h:e} in s, below the normal f64 range): the gain is too small to move the generator; use a larger gain"
                ),
            ));
        }
        Ok(())
    }

    /// Refuses a hold without a `hold_until` past `t0 + T`, a `hold_step` finer than the
    /// spacing at `t_end`, a hold of more than [`MAX_TICKS`] ticks, and hold fields without
    /// `policy = "hold"`.
    fn check_hold(&self) -> Result<(), ScenarioError> {
        let end = &self.spec.end;
        let h = self.horizon();
        if end.policy != EndPolicy::Hold {
            for (field, value) in [
                ("end.hold_until", end.hold_until),
                ("end.hold_step", end.hold_step),
            ] {
                if value.is_some() {
                    return Err(invalid(
                        &self.file,
                        field,
                        format!(
                            "is only used with end.policy = \"hold\" (the policy is \"{}\")",
                            end.policy.name()
                        ),
                    ));
                }
            }
            return Ok(());
        }
        let big_t_end = h.t0 + h.big_t;
        let until = end.hold_until.ok_or_else(|| {
            invalid(
                &self.file,
                "end.hold_until",
                format!(
                    "end.policy = \"hold\" needs a time to hold until, past t0 + T = {big_t_end:?}"
                ),
            )
        })?;
        if !(until.is_finite() && until > big_t_end) {
            return Err(invalid(
                &self.file,
                "end.hold_until",
                format!("must be a finite time past t0 + T = {big_t_end:?}, got {until:?}"),
            ));
        }
        let spacing = self.spacing_at_end();
        let step = end.hold_step.unwrap_or(spacing);
        if !(step.is_finite() && step >= spacing) {
            return Err(invalid(
                &self.file,
                "end.hold_step",
                format!("must be finite and at least the spacing of the last tick before t_end, {spacing:e}, got {step:?}"),
            ));
        }
        let ticks = ((until - self.t_end()) / step).ceil();
        if ticks > MAX_TICKS as f64 {
            return Err(invalid(
                &self.file,
                "end.hold_until",
                format!("{until:?} with a hold step of {step:e} gives {ticks:e} hold ticks; at most {MAX_TICKS} are supported (give a coarser end.hold_step)"),
            ));
        }
        Ok(())
    }

    fn too_many_ticks(&self, ticks: f64) -> ScenarioError {
        let s = &self.spec.schedule;
        invalid(
            &self.file,
            "schedule.max_step",
            format!(
                "{:?} gives {ticks:e} ticks to t_end = {:?}; at most {MAX_TICKS} are supported (use a larger step or a larger end.eps)",
                s.max_step,
                self.t_end()
            ),
        )
    }

    /// Checks agent `id`'s private file (`file` names it in errors) against the public one:
    /// its id, objective, initial state, plant and controller, and the gains its controller
    /// needs.
    pub(super) fn validate_private(
        &self,
        file: &Path,
        id: u32,
        p: &PrivateSpec,
    ) -> Result<(), ScenarioError> {
        let m = self.spec.dimension;
        if p.id != id {
            return Err(invalid(
                file,
                "id",
                format!("is {} but the file belongs to agent {id}", p.id),
            ));
        }
        p.objective
            .validate(m)
            .map_err(|e| invalid(file, format!("objective.{}", e.field), e.problem))?;
        check_vec(file, "generator.varpi0", &p.generator.varpi0, m)?;
        check_vec(file, "generator.p0", &p.generator.p0, m)?;
        p.plant
            .validate(m)
            .map_err(|e| invalid(file, format!("plant.{}", e.field), e.problem))?;
        p.controller
            .validate(p.plant.order())
            .map_err(|e| invalid(file, format!("controller.{}", e.field), e.problem))?;
        check_initial_output(file, p)?;
        self.check_loop_gains(file, id, p)
    }

    /// The controller fits the plant and the public file has the gains it needs.
    fn check_loop_gains(&self, file: &Path, id: u32, p: &PrivateSpec) -> Result<(), ScenarioError> {
        let g = &self.spec.gains;
        let need = |gain: Option<GainFn>, name: &str| match gain {
            Some(_) => Ok(()),
            None => Err(invalid(
                &self.file,
                format!("gains.{name}"),
                format!("agent {id}'s controller needs this gain function"),
            )),
        };
        match (&p.plant, &p.controller) {
            (Plant::None, Controller::None) => {}
            (Plant::Chain { .. } | Plant::EulerLagrange2Link { .. }, Controller::RobustSliding { .. }) => {
                need(g.alpha_x, "alpha_x")?;
                need(g.alpha_s, "alpha_s")?;
            }
            (Plant::StrictFeedback { .. }, Controller::AdaptiveBackstepping { .. }) => need(g.alpha_xi, "alpha_xi")?,
            _ => return Err(invalid(file, "controller.design", "does not fit the plant model (none/none, chain or euler-lagrange-2link with robust-sliding, strict-feedback with adaptive-backstepping)")),
        }
        Ok(())
    }

    /// The initial `p_i` of all agents sum to zero (Proposition prop:sol), component by
    /// component, up to rounding.
    pub(super) fn check_p0_sum(&self, all: &[PrivateSpec]) -> Result<(), ScenarioError> {
        for c in 0..self.spec.dimension {
            let sum: f64 = all.iter().map(|a| a.generator.p0[c]).sum();
            let scale: f64 = all
                .iter()
                .map(|a| a.generator.p0[c].abs())
                .sum::<f64>()
                .max(1.0);
            if sum.abs() > 1e-9 * scale {
                return Err(invalid(
                    &self.dir.join(&self.spec.private_dir),
                    format!("generator.p0[{c}]"),
                    format!("the initial p_i must sum to zero over all agents (Proposition prop:sol); component {c} sums to {sum:e}"),
                ));
            }
        }
        Ok(())
    }
}

/// `v` has the dimension's length and finite entries.
fn check_vec(file: &Path, field: &str, v: &[f64], m: usize) -> Result<(), ScenarioError> {
    if v.len() != m {
        return Err(invalid(
            file,
            field,
            format!("has length {}, expected the dimension {m}", v.len()),
        ));
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(invalid(file, field, format!("entry {i} is not finite")));
    }
    Ok(())
}

/// A formation objective's `initial_output` must be the plant's `x0[0]`: the paper's `f_i`
/// uses the robot's actual `y_i(t0)`, so editing one without the other would silently change
/// the problem.
fn check_initial_output(file: &Path, p: &PrivateSpec) -> Result<(), ScenarioError> {
    let Objective::Formation { initial_output, .. } = &p.objective else {
        return Ok(());
    };
    match p.plant.x0().first() {
        Some(y0) if y0 != initial_output => Err(invalid(
            file,
            "objective.initial_output",
            format!(
                "is {initial_output:?} but plant.x0[0], the robot's initial output y(t0), is {y0:?}: the formation objective uses the robot's actual y(t0); make them equal, or leave objective.initial_output out to take plant.x0[0]"
            ),
        )),
        _ => Ok(()),
    }
}
