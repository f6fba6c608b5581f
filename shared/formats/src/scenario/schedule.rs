//! The natural clock, `t_end` and the tick schedule, with the hold phase's ticks after `t_end`
//! (`[end] policy = "hold"`).

use super::spec::EndPolicy;
use super::Scenario;
use dptco_engine::clock::{NaturalClock, Schedule, Spacing, Tick};
use dptco_engine::gains::Horizon;

impl Scenario {
    /// The spacing in `t` of the last tick before `t_end`.
    pub(super) fn spacing_at_end(&self) -> f64 {
        let (clock, t_end) = (self.clock(), self.t_end());
        let s = &self.spec.schedule;
        let h = Schedule::largest_step(&clock, t_end, s.max_step, s.spacing);
        t_end - clock.t_of_s(clock.s_of_t(t_end) - h)
    }

    /// `t_end` and `mu(t_end)` when the run holds after `t_end`.
    pub fn hold_from(&self) -> Option<(f64, f64)> {
        (self.spec.end.policy == EndPolicy::Hold)
            .then(|| (self.t_end(), self.horizon().mu(self.t_end())))
    }

    /// Prescribed time and initial time.
    pub fn horizon(&self) -> Horizon {
        Horizon {
            big_t: self.spec.big_t,
            t0: self.spec.t0,
        }
    }

    /// The generator's natural clock.
    pub fn clock(&self) -> NaturalClock {
        NaturalClock {
            alpha: self.spec.gains.alpha,
            horizon: self.horizon(),
        }
    }

    /// `t_end = min(t0 + T (1 - eps), time where mu = mu_max)`.
    pub fn t_end(&self) -> f64 {
        let h = self.horizon();
        let by_eps = h.t0 + h.big_t * (1.0 - self.spec.end.eps);
        match self.spec.end.mu_max {
            Some(mu_max) => by_eps.min(h.t_of_mu(mu_max)),
            None => by_eps,
        }
    }

    /// The number of ticks a run is expected to make, for progress displays: the schedule's
    /// length, or for an adaptive schedule the fewest it can make (every step `max_step`).
    pub fn expected_ticks(&self) -> usize {
        let s = &self.spec.schedule;
        match s.spacing {
            Spacing::Adaptive => {
                Schedule::tick_count(&self.clock(), self.t_end(), s.max_step, s.spacing) as usize
            }
            _ => self.schedule().len(),
        }
    }

    /// The tick schedule; with `end.policy = "hold"` the hold ticks follow the generator's.
    pub fn schedule(&self) -> Schedule {
        if let Some(control) = self.spec.schedule.step_control() {
            return Schedule::adaptive(&self.clock(), self.t_end(), control);
        }
        let mut schedule = Schedule::build(
            &self.clock(),
            self.t_end(),
            self.spec.schedule.max_step,
            self.spec.schedule.spacing,
        );
        if let Some(until) = self.spec.end.hold_until {
            if self.spec.end.policy == EndPolicy::Hold {
                let step = self.spec.end.hold_step.unwrap_or(self.spacing_at_end());
                schedule
                    .ticks
                    .extend(self.hold_ticks(schedule.ticks.len() as u64, until, step));
            }
        }
        schedule
    }

    /// The hold phase's ticks from `t_end` to `until`, numbered from `first`: `h = 0` (the
    /// generator stands still), `s = s(t_end)`, `mu = mu(t_end)` (the gains are frozen), equal
    /// steps of at most `step` in `t`, the last ending exactly at `until`.
    fn hold_ticks(&self, first: u64, until: f64, step: f64) -> Vec<Tick> {
        let t_end = self.t_end();
        let n = ((until - t_end) / step).ceil().max(1.0) as u64;
        let dt = (until - t_end) / n as f64;
        let (s, mu) = (self.clock().s_of_t(t_end), self.horizon().mu(t_end));
        (0..n)
            .map(|j| Tick {
                k: first + j,
                t: t_end + j as f64 * dt,
                t_next: if j + 1 == n {
                    until
                } else {
                    t_end + (j + 1) as f64 * dt
                },
                s,
                h: 0.0,
                mu,
            })
            .collect()
    }
}
