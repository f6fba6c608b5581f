//! The natural clock `s(t) = integral_{t0}^{t} alpha(mu(r)) dr` and the tick schedule.
//!
//! In `s` the optimum-seeking generator is autonomous and not stiff, and `s -> infinity` as
//! `t -> T + t0`. Ticks are placed uniformly in `s` (the default) so they crowd geometrically
//! towards `T` in `t`. With `dt = dmu / mu^2`, `s(mu) = integral_{mu0}^{mu} alpha(v) / v^2 dv`:
//! closed forms exist for `k mu` and `k mu^p`; other families use Gauss-Legendre quadrature in
//! `ln mu` and a safeguarded Newton/bisection root-finder for the inverse.

use crate::gains::{GainFn, Horizon};
use crate::step_control::{AdaptiveTicks, StepControl};
use serde::{Deserialize, Serialize};

/// The natural clock of a generator gain `alpha` over a horizon.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NaturalClock {
    /// Generator gain `alpha(mu)`.
    pub alpha: GainFn,
    /// Prescribed time and initial time.
    pub horizon: Horizon,
}

/// Nodes and weights of 8-point Gauss-Legendre quadrature on [-1, 1] (as tabulated, to more
/// digits than `f64` keeps).
#[allow(clippy::excessive_precision)]
const GL8: [(f64, f64); 8] = [
    (-0.960_289_856_497_536_3, 0.101_228_536_290_376_26),
    (-0.796_666_477_413_626_7, 0.222_381_034_453_374_47),
    (-0.525_532_409_916_329_0, 0.313_706_645_877_887_3),
    (-0.183_434_642_495_649_8, 0.362_683_783_378_362_0),
    (0.183_434_642_495_649_8, 0.362_683_783_378_362_0),
    (0.525_532_409_916_329_0, 0.313_706_645_877_887_3),
    (0.796_666_477_413_626_7, 0.222_381_034_453_374_47),
    (0.960_289_856_497_536_3, 0.101_228_536_290_376_26),
];

impl NaturalClock {
    /// `s` as a function of `mu` (for `mu >= mu0`).
    pub fn s_of_mu(&self, mu: f64) -> f64 {
        let mu0 = self.horizon.mu0();
        match self.alpha {
            GainFn::Linear { k } => k * (mu / mu0).ln(),
            GainFn::Power { k, p } if (p - 1.0).abs() < 1e-15 => k * (mu / mu0).ln(),
            GainFn::Power { k, p } => k * (mu.powf(p - 1.0) - mu0.powf(p - 1.0)) / (p - 1.0),
            _ => self.quadrature(mu0, mu),
        }
    }

    /// `mu` as a function of `s` (the inverse of [`Self::s_of_mu`]).
    pub fn mu_of_s(&self, s: f64) -> f64 {
        let mu0 = self.horizon.mu0();
        if s <= 0.0 {
            return mu0;
        }
        match self.alpha {
            GainFn::Linear { k } => mu0 * (s / k).exp(),
            GainFn::Power { k, p } if (p - 1.0).abs() < 1e-15 => mu0 * (s / k).exp(),
            GainFn::Power { k, p } => {
                let base = mu0.powf(p - 1.0) + s * (p - 1.0) / k;
                if base <= 0.0 {
                    f64::INFINITY
                } else {
                    base.powf(1.0 / (p - 1.0))
                }
            }
            _ => self.invert(s),
        }
    }

    /// `s(t)`.
    pub fn s_of_t(&self, t: f64) -> f64 {
        self.s_of_mu(self.horizon.mu(t))
    }

    /// `t(s)`.
    pub fn t_of_s(&self, s: f64) -> f64 {
        self.horizon.t_of_mu(self.mu_of_s(s))
    }

    /// `ds/dt = alpha(mu(t))`.
    pub fn rate(&self, t: f64) -> f64 {
        self.alpha.value(self.horizon.mu(t))
    }

    /// Integral of `alpha(v)/v^2` from `a` to `b`, in `u = ln v`, composite Gauss-Legendre on
    /// panels short enough for the integrand's growth.
    fn quadrature(&self, a: f64, b: f64) -> f64 {
        if b <= a {
            return 0.0;
        }
        let (ua, ub) = (a.ln(), b.ln());
        let growth = self.alpha.delta(b) / b; // d ln(integrand) / du at the top, roughly
        let panels = ((ub - ua) * (1.0 + growth)).ceil().clamp(4.0, 20_000.0) as usize;
        let width = (ub - ua) / panels as f64;
        let mut sum = 0.0;
        for j in 0..panels {
            let mid = ua + (j as f64 + 0.5) * width;
            for (x, w) in GL8 {
                let u = mid + 0.5 * width * x;
                let v = u.exp();
                sum += w * 0.5 * width * self.alpha.value(v) / v;
            }
        }
        sum
    }

    /// Bisection in `ln mu` on a growing bracket down to a narrow interval, then safeguarded
    /// Newton (plain Newton creeps where `s` grows like an exponential).
    fn invert(&self, s: f64) -> f64 {
        let mu0 = self.horizon.mu0();
        let (mut lo, mut hi) = (mu0.ln(), mu0.ln() + 1.0);
        while self.s_of_mu(hi.exp()) < s {
            lo = hi;
            hi += (hi - mu0.ln()).max(1.0);
            if hi > 700.0 {
                return f64::INFINITY;
            }
        }
        while hi - lo > 1e-6 * (1.0 + hi.abs()) {
            let mid = 0.5 * (lo + hi);
            if self.s_of_mu(mid.exp()) < s {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let mut u = 0.5 * (lo + hi);
        for _ in 0..60 {
            let mu = u.exp();
            let f = self.s_of_mu(mu) - s;
            if f > 0.0 {
                hi = u;
            } else {
                lo = u;
            }
            // ds/du = alpha(mu) / mu.
            let mut next = u - f / (self.alpha.value(mu) / mu);
            if !(next > lo && next < hi) {
                next = 0.5 * (lo + hi);
            }
            if (next - u).abs() <= 4.0 * f64::EPSILON * u.abs().max(1.0) {
                return next.exp();
            }
            u = next;
        }
        u.exp()
    }

    /// `s(t_b) - s(t_a)`, accurate for short intervals (quadrature over `[t_a, t_b]` only
    /// where no closed form exists).
    pub fn s_between(&self, t_a: f64, t_b: f64) -> f64 {
        match self.alpha {
            GainFn::Linear { .. } | GainFn::Power { .. } => self.s_of_t(t_b) - self.s_of_t(t_a),
            _ => {
                let (ma, mb) = (self.horizon.mu(t_a), self.horizon.mu(t_b));
                if mb >= ma {
                    self.quadrature(ma, mb)
                } else {
                    -self.quadrature(mb, ma)
                }
            }
        }
    }
}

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

/// One tick of the schedule: the interval `[t, t_next]`, i.e. `[s, s + h]`. The one tick type
/// of the whole system: the clock broadcasts it (with a stage, as a round), the engine steps
/// with it and recordings keep it; only the wire has its own `#[repr(C)]` form, converted in
/// one place.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Tick {
    /// Tick number, from 0.
    pub k: u64,
    /// Start time.
    pub t: f64,
    /// End time.
    pub t_next: f64,
    /// Natural clock at `t`.
    pub s: f64,
    /// Step in `s`: `s(t_next) - s(t)`.
    pub h: f64,
    /// `mu(t)`.
    pub mu: f64,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_step_is_the_first_built_tick_step() {
        for clock in clocks() {
            for spacing in [Spacing::UniformS, Spacing::UniformT] {
                let t_end = clock.horizon.t0 + clock.horizon.big_t * (1.0 - 1e-3);
                let built = Schedule::build(&clock, t_end, 0.05, spacing);
                let first = Schedule::first_step(&clock, t_end, 0.05, spacing);
                assert_eq!(first, built.ticks[0].h, "{clock:?} {spacing:?}");
                assert!(built.ticks.iter().all(|t| t.h >= first));
            }
        }
    }

    #[test]
    fn largest_step_is_the_last_built_tick_step() {
        for clock in clocks() {
            for spacing in [Spacing::UniformS, Spacing::UniformT] {
                let t_end = clock.horizon.t0 + clock.horizon.big_t * (1.0 - 1e-3);
                let built = Schedule::build(&clock, t_end, 0.05, spacing);
                let largest = Schedule::largest_step(&clock, t_end, 0.05, spacing);
                assert_eq!(
                    largest,
                    built.ticks.last().unwrap().h,
                    "{clock:?} {spacing:?}"
                );
                assert!(built.ticks.iter().all(|t| t.h <= largest));
            }
        }
    }

    #[test]
    fn max_step_for_a_step_keeps_every_step_below_it() {
        for clock in clocks() {
            let t_end = clock.horizon.t0 + clock.horizon.big_t * (1.0 - 1e-3);
            for spacing in [Spacing::UniformS, Spacing::UniformT] {
                for step in [0.3, 2.0] {
                    let max_step = Schedule::max_step_for(&clock, t_end, step, spacing);
                    let largest = Schedule::largest_step(&clock, t_end, max_step, spacing);
                    assert!(
                        largest <= step * (1.0 + 1e-9),
                        "{clock:?} {spacing:?}: {largest} > {step}"
                    );
                    // Not much smaller than needed: half as many ticks step over the limit.
                    let more = Schedule::largest_step(&clock, t_end, max_step * 2.0, spacing);
                    assert!(more > step, "{clock:?} {spacing:?}: {more} vs {step}");
                }
            }
        }
    }

    fn clocks() -> Vec<NaturalClock> {
        let mut v = Vec::new();
        for &big_t in &[0.5, 1.0, 2.0] {
            let horizon = Horizon { big_t, t0: 0.25 };
            for alpha in [
                GainFn::Linear { k: 10.0 },
                GainFn::Power { k: 10.0, p: 1.5 },
                GainFn::LinearExp { k1: 3.0, k2: 0.001 },
            ] {
                v.push(NaturalClock { alpha, horizon });
            }
        }
        v
    }

    #[test]
    fn s_and_its_inverse_round_trip() {
        for c in clocks() {
            for &frac in &[0.0, 0.1, 0.5, 0.9, 0.99, 0.999, 0.9999] {
                let t = c.horizon.t0 + frac * c.horizon.big_t;
                let s = c.s_of_t(t);
                let back = c.t_of_s(s);
                assert!(
                    (back - t).abs() <= 1e-12 * c.horizon.big_t,
                    "{c:?} {frac}: {back} vs {t}"
                );
            }
        }
    }

    #[test]
    fn quadrature_matches_closed_forms() {
        for c in clocks() {
            if let GainFn::LinearExp { .. } = c.alpha {
                continue;
            }
            let mu = 137.0;
            let exact = c.s_of_mu(mu);
            let quad = c.quadrature(c.horizon.mu0(), mu);
            assert!((exact - quad).abs() <= 1e-12 * exact, "{exact} vs {quad}");
        }
    }

    #[test]
    fn ds_dt_is_alpha() {
        for c in clocks() {
            let t = c.horizon.t0 + 0.7 * c.horizon.big_t;
            let dt = 1e-7 * c.horizon.big_t;
            let fd = (c.s_of_t(t + dt) - c.s_of_t(t - dt)) / (2.0 * dt);
            assert!((fd - c.rate(t)).abs() <= 1e-6 * c.rate(t));
        }
    }

    #[test]
    fn uniform_s_schedule_is_uniform_and_ends_at_t_end() {
        let c = NaturalClock {
            alpha: GainFn::Linear { k: 10.0 },
            horizon: Horizon {
                big_t: 1.0,
                t0: 0.0,
            },
        };
        let t_end = 1.0 - 1e-3;
        let sch = Schedule::build(&c, t_end, 0.1, Spacing::UniformS);
        assert_eq!(sch.ticks.last().unwrap().t_next, t_end);
        let h = sch.ticks[0].h;
        for w in sch.ticks.windows(2) {
            assert_eq!(w[0].t_next, w[1].t);
            assert_eq!(w[1].h, h);
            assert!(w[1].t > w[0].t);
        }
        // s_end = 10 ln(1000) = 69.08: 691 steps of at most 0.1.
        assert_eq!(sch.len(), 691);
    }

    #[test]
    fn linear_alpha_gives_the_same_s_grid_for_every_t() {
        let grids: Vec<Vec<f64>> = [0.5, 1.0, 2.0]
            .iter()
            .map(|&big_t| {
                let c = NaturalClock {
                    alpha: GainFn::Linear { k: 10.0 },
                    horizon: Horizon { big_t, t0: 0.0 },
                };
                Schedule::build(&c, big_t * (1.0 - 1e-2), 0.1, Spacing::UniformS)
                    .ticks
                    .iter()
                    .map(|k| k.h)
                    .collect()
            })
            .collect();
        for g in &grids[1..] {
            assert_eq!(g.len(), grids[0].len());
            for (a, b) in g.iter().zip(&grids[0]) {
                assert!((a - b).abs() <= 1e-14);
            }
        }
    }
}
