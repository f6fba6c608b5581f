//! The tick schedule of a run: the spacings and the ticks they make (or, for error-controlled
//! ticks, the tick source that makes them during the run).

use super::natural::NaturalClock;
use super::tick::Tick;
use crate::step_control::{AdaptiveTicks, StepControl};
use serde::{Deserialize, Serialize};

/// How the ticks are spaced.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Spacing {
    /// Uniform in the natural clock `s` (the default: ticks crowd towards `T`).
    #[default]
    UniformS,
    /// Uniform in `t` (for comparison only: wasteful near `T`).
    UniformT,
    /// Error-controlled steps in `s` (`schedule.rtol`, `schedule.atol`), at most `max_step`:
    /// the coordinator chooses each step from the agents' error estimates
    /// ([`crate::step_control`]). Where a fixed schedule's length or steps are asked for, it
    /// counts as `uniform-s` at `max_step` (its densest possible steps are no larger).
    Adaptive,
}

impl Spacing {
    /// The spacing's name as written in `schedule.spacing`.
    pub fn name(self) -> &'static str {
        match self {
            Spacing::UniformS => "uniform-s",
            Spacing::UniformT => "uniform-t",
            Spacing::Adaptive => "adaptive",
        }
    }
}

/// The whole tick schedule of a run, from `t0` to `t_end`.
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    /// The ticks, in order; the last one ends at `t_end`. Empty for an adaptive schedule.
    pub ticks: Vec<Tick>,
    /// End time of the schedule.
    pub t_end: f64,
    /// An adaptive schedule: the tick source in its initial state (its ticks are made during
    /// the run, from the agents' error estimates).
    pub adaptive: Option<AdaptiveTicks>,
}

impl Schedule {
    /// The number of ticks [`Schedule::build`] makes for these arguments, without building
    /// them; NaN when the span to cover (in `s` or in `t`) is not finite and positive, so that
    /// a caller can refuse a schedule too long to build (see `scenario::MAX_TICKS`).
    pub fn tick_count(clock: &NaturalClock, t_end: f64, max_step: f64, spacing: Spacing) -> f64 {
        let span = match spacing {
            Spacing::UniformS | Spacing::Adaptive => clock.s_of_t(t_end),
            Spacing::UniformT => t_end - clock.horizon.t0,
        };
        if !(span.is_finite() && span > 0.0) {
            return f64::NAN;
        }
        (span / max_step).ceil().max(1.0)
    }

    /// The step in `s` of the first tick [`Schedule::build`] makes, without building them: the
    /// smallest step of the schedule, since every gain grows with `mu`. Zero when the gain is
    /// so small that the natural clock does not move over that tick.
    pub fn first_step(clock: &NaturalClock, t_end: f64, max_step: f64, spacing: Spacing) -> f64 {
        let n = Self::tick_count(clock, t_end, max_step, spacing);
        match spacing {
            Spacing::UniformS | Spacing::Adaptive => clock.s_of_t(t_end) / n,
            Spacing::UniformT => {
                let t0 = clock.horizon.t0;
                let t1 = if n <= 1.0 {
                    t_end
                } else {
                    t0 + (t_end - t0) / n
                };
                clock.s_of_t(t1)
            }
        }
    }

    /// The step in `s` of the last tick [`Schedule::build`] makes, without building them: the
    /// largest step of the schedule, since every gain grows with `mu` (all steps are equal for
    /// `uniform-s`).
    pub fn largest_step(clock: &NaturalClock, t_end: f64, max_step: f64, spacing: Spacing) -> f64 {
        let n = Self::tick_count(clock, t_end, max_step, spacing);
        match spacing {
            Spacing::UniformS | Spacing::Adaptive => clock.s_of_t(t_end) / n,
            Spacing::UniformT => {
                let t0 = clock.horizon.t0;
                // The last tick starts where `build` puts it: t0 + (n - 1) dt.
                let start = if n <= 1.0 {
                    t0
                } else {
                    t0 + (n - 1.0) * ((t_end - t0) / n)
                };
                clock.s_of_t(t_end) - clock.s_of_t(start)
            }
        }
    }

    /// The largest `max_step` (in `s` for `uniform-s`, in `t` for `uniform-t`) for which no
    /// step of the schedule in `s` exceeds `step` (`> 0`), up to rounding.
    pub fn max_step_for(clock: &NaturalClock, t_end: f64, step: f64, spacing: Spacing) -> f64 {
        match spacing {
            Spacing::UniformS | Spacing::Adaptive => step,
            Spacing::UniformT => {
                let s_end = clock.s_of_t(t_end);
                let t0 = clock.horizon.t0;
                if s_end <= step {
                    t_end - t0
                } else {
                    // The last tick, the largest, may start no earlier than t(s_end - step).
                    t_end - clock.t_of_s(s_end - step)
                }
            }
        }
    }

    /// Build the schedule: `n = ceil(span / max_step)` equal steps (in `s` or in `t`; `adaptive`
    /// counts as `uniform-s`, see [`Schedule::adaptive`] for its own), so the last tick ends
    /// exactly at `t_end`.
    pub fn build(clock: &NaturalClock, t_end: f64, max_step: f64, spacing: Spacing) -> Schedule {
        let t0 = clock.horizon.t0;
        let mut ticks = Vec::new();
        match spacing {
            Spacing::UniformS | Spacing::Adaptive => {
                let s_end = clock.s_of_t(t_end);
                let n = (s_end / max_step).ceil().max(1.0) as u64;
                let h = s_end / n as f64;
                let mut t = t0;
                for k in 0..n {
                    let s = k as f64 * h;
                    let t_next = if k + 1 == n {
                        t_end
                    } else {
                        clock.t_of_s((k + 1) as f64 * h)
                    };
                    ticks.push(Tick {
                        k,
                        t,
                        t_next,
                        s,
                        h,
                        mu: clock.horizon.mu(t),
                    });
                    t = t_next;
                }
            }
            Spacing::UniformT => {
                let n = ((t_end - t0) / max_step).ceil().max(1.0) as u64;
                let dt = (t_end - t0) / n as f64;
                let mut s = 0.0;
                for k in 0..n {
                    let t = t0 + k as f64 * dt;
                    let t_next = if k + 1 == n {
                        t_end
                    } else {
                        t0 + (k + 1) as f64 * dt
                    };
                    let s_next = clock.s_of_t(t_next);
                    ticks.push(Tick {
                        k,
                        t,
                        t_next,
                        s,
                        h: s_next - s,
                        mu: clock.horizon.mu(t),
                    });
                    s = s_next;
                }
            }
        }
        Schedule {
            ticks,
            t_end,
            adaptive: None,
        }
    }

    /// An adaptive schedule from `t0` to `t_end` (no tick made yet).
    pub fn adaptive(clock: &NaturalClock, t_end: f64, control: StepControl) -> Schedule {
        Schedule {
            ticks: Vec::new(),
            t_end,
            adaptive: Some(AdaptiveTicks::new(control, *clock, t_end)),
        }
    }

    /// Whether the ticks are error-controlled (made during the run).
    pub fn is_adaptive(&self) -> bool {
        self.adaptive.is_some()
    }

    /// Number of ticks.
    pub fn len(&self) -> usize {
        self.ticks.len()
    }

    /// Whether the schedule has no tick.
    pub fn is_empty(&self) -> bool {
        self.ticks.is_empty()
    }
}
