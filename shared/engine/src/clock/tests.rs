//! Unit tests of the natural clock and the schedule.

use super::*;
use crate::gains::{GainFn, Horizon};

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
