//! Error-controlled ticks (`spacing = "adaptive"`): the step-size controller and the tick
//! source built on it.
//!
//! Each agent's embedded Runge-Kutta pair estimates the local error of its generator step
//! ([`crate::generator::Generator::error_norm`], a weighted max norm in which 1 is the
//! tolerance). The coordinator takes the largest estimate over the agents and hands it to
//! [`AdaptiveTicks::report`]: a step with `err <= 1` is accepted, any other is rejected and
//! redone from the same start with a smaller step. The next step is the standard one,
//! `h (safety err^(-1/(q+1)))` with the factor kept in `[MIN_FACTOR, MAX_FACTOR]` (and at
//! most 1 right after a rejection), `q` the order of the embedded estimate, and never more
//! than the scenario's `max_step` (which keeps the step inside the scheme's stability
//! region, checked before a run). The last tick is clipped to end exactly at `t_end`.
//!
//! Everything here is a pure function of the reported norms, so every process that sees the
//! same norms makes the same ticks.

use crate::clock::natural::NaturalClock;
use crate::clock::tick::Tick;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The safety factor of the step controller.
pub const SAFETY: f64 = 0.9;
/// The smallest factor by which one step may shrink the next.
pub const MIN_FACTOR: f64 = 0.2;
/// The largest factor by which one step may grow the next.
pub const MAX_FACTOR: f64 = 5.0;

/// The controller's settings: the tolerance is in the agents' norm; these say how steps
/// follow from it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepControl {
    /// The order `q` of the embedded error estimate (it scales like `h^(q + 1)`).
    pub order: u32,
    /// The largest step in `s` (the scenario's `max_step`).
    pub max_step: f64,
    /// The first step in `s` to try.
    pub first_step: f64,
}

/// What the controller decided about the step just tried.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// The step is kept; the run moves on from its end.
    Accept,
    /// The step is discarded; it is redone from its start with a smaller step.
    Reject,
}

/// Why an adaptive schedule cannot go on.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum StepError {
    /// The step the error asks for no longer moves `t` (or fell below `f64` resolution of `s`).
    #[error(
        "the error-controlled step {h:e} in s at t = {t:?} fell below the resolution of the clock \
         (the tolerance cannot be met there; loosen schedule.rtol / schedule.atol)"
    )]
    TooSmall {
        /// Time of the step's start.
        t: f64,
        /// The step that was asked for.
        h: f64,
    },
}

impl StepControl {
    /// The next step after trying `h` with error norm `err`, and whether `h` is kept.
    /// `after_reject`: the previous try was rejected (then the step may not grow). A NaN norm
    /// rejects with the smallest factor.
    pub fn decide(&self, h: f64, err: f64, after_reject: bool) -> (Verdict, f64) {
        if err.is_nan() {
            return (Verdict::Reject, h * MIN_FACTOR);
        }
        let verdict = if err <= 1.0 {
            Verdict::Accept
        } else {
            Verdict::Reject
        };
        let top = if after_reject || verdict == Verdict::Reject {
            1.0
        } else {
            MAX_FACTOR
        };
        let factor = if err == 0.0 {
            top
        } else {
            (SAFETY * err.powf(-1.0 / (self.order as f64 + 1.0))).clamp(MIN_FACTOR, top)
        };
        (verdict, (h * factor).min(self.max_step))
    }
}

/// The tick source of an adaptive run: one tick per attempt, numbered from 0 (a rejected
/// attempt's number is not reused, so round tags only move forward), each starting where the
/// last accepted one ended. Its serde form holds the whole controller state as exact bits (a
/// coordinator's checkpoint).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdaptiveTicks {
    control: StepControl,
    clock: NaturalClock,
    t_end: f64,
    s_end: f64,
    /// The next attempt's number.
    k: u64,
    /// Start of the next attempt, in `s` and in `t`.
    s: f64,
    t: f64,
    /// The next attempt's step.
    h: f64,
    /// The attempt handed out and not yet decided.
    pending: Option<Tick>,
    after_reject: bool,
    finished: bool,
    accepted: u64,
    rejected: u64,
}

impl AdaptiveTicks {
    /// Ticks from `clock.horizon.t0` to `t_end` under `control`.
    pub fn new(control: StepControl, clock: NaturalClock, t_end: f64) -> Self {
        let t0 = clock.horizon.t0;
        AdaptiveTicks {
            control,
            clock,
            t_end,
            s_end: clock.s_of_t(t_end),
            k: 0,
            s: 0.0,
            t: t0,
            h: control.first_step.min(control.max_step),
            pending: None,
            after_reject: false,
            finished: false,
            accepted: 0,
            rejected: 0,
        }
    }

    /// The number of the attempt [`Self::next_tick`] hands out next.
    pub fn next_k(&self) -> u64 {
        self.k
    }

    /// The next attempt, or `None` once the attempt that reaches `t_end` was accepted. Each
    /// call hands out a new attempt: [`Self::report`] the previous one first.
    pub fn next_tick(&mut self) -> Result<Option<Tick>, StepError> {
        if self.finished {
            return Ok(None);
        }
        let mut h = self.h;
        let last = self.s + h >= self.s_end;
        if last {
            h = self.s_end - self.s;
        }
        let t_next = if last {
            self.t_end
        } else {
            self.clock.t_of_s(self.s + h)
        };
        if !(h > 0.0 && self.s + h > self.s && t_next > self.t) {
            return Err(StepError::TooSmall { t: self.t, h });
        }
        let tick = Tick {
            k: self.k,
            t: self.t,
            t_next,
            s: self.s,
            h,
            mu: self.clock.horizon.mu(self.t),
        };
        self.k += 1;
        self.pending = Some(tick);
        Ok(Some(tick))
    }

    /// The largest error norm the agents reported for the pending attempt: accept it (the
    /// next attempt starts at its end) or reject it (the next one starts at its start).
    pub fn report(&mut self, err: f64) -> Verdict {
        let Some(tick) = self.pending.take() else {
            return Verdict::Accept;
        };
        let (verdict, next) = self.control.decide(tick.h, err, self.after_reject);
        match verdict {
            Verdict::Accept => {
                self.accepted += 1;
                self.s += tick.h;
                self.t = tick.t_next;
                self.finished = tick.t_next == self.t_end;
                self.after_reject = false;
            }
            Verdict::Reject => {
                self.rejected += 1;
                self.after_reject = true;
            }
        }
        self.h = next;
        verdict
    }

    /// The time the ticks start at (`t0`).
    pub fn start(&self) -> f64 {
        self.clock.horizon.t0
    }

    /// Attempts accepted so far.
    pub fn accepted(&self) -> u64 {
        self.accepted
    }

    /// Attempts rejected so far.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gains::{GainFn, Horizon};

    fn control() -> StepControl {
        StepControl {
            order: 2,
            max_step: 0.5,
            first_step: 0.1,
        }
    }

    #[test]
    fn the_controller_grows_shrinks_and_caps() {
        let c = control();
        // A tiny error grows the step by the largest factor, capped at max_step.
        assert_eq!(c.decide(0.01, 1e-12, false), (Verdict::Accept, 0.05));
        assert_eq!(c.decide(0.2, 1e-12, false), (Verdict::Accept, 0.5));
        // Right after a rejection the step does not grow.
        assert_eq!(c.decide(0.01, 1e-12, true), (Verdict::Accept, 0.01));
        // err = 8 with q = 2: factor 0.9 / 2 = 0.45.
        let (v, h) = c.decide(0.1, 8.0, false);
        assert_eq!(v, Verdict::Reject);
        assert!((h - 0.045).abs() < 1e-15, "{h}");
        // A huge error shrinks by the smallest factor only; NaN rejects.
        assert_eq!(
            c.decide(0.1, 1e30, false),
            (Verdict::Reject, 0.1 * MIN_FACTOR)
        );
        assert_eq!(c.decide(0.1, f64::NAN, false).0, Verdict::Reject);
        // The boundary: err = 1 is accepted.
        assert_eq!(c.decide(0.1, 1.0, false).0, Verdict::Accept);
    }

    #[test]
    fn ticks_chain_redo_and_end_exactly_at_t_end() {
        let clock = NaturalClock {
            alpha: GainFn::Linear { k: 10.0 },
            horizon: Horizon {
                big_t: 1.0,
                t0: 0.0,
            },
        };
        let t_end = 1.0 - 1e-3;
        let mut ticks = AdaptiveTicks::new(control(), clock, t_end);
        let first = ticks.next_tick().unwrap().unwrap();
        assert_eq!((first.k, first.t, first.s, first.h), (0, 0.0, 0.0, 0.1));
        // Rejected: the redo starts at the same point, with a new number and a smaller step.
        assert_eq!(ticks.report(4.0), Verdict::Reject);
        let redo = ticks.next_tick().unwrap().unwrap();
        assert_eq!((redo.k, redo.t, redo.s), (1, 0.0, 0.0));
        assert!(redo.h < first.h);
        assert_eq!(ticks.report(0.5), Verdict::Accept);
        let mut last = ticks.next_tick().unwrap().unwrap();
        assert_eq!(last.t, redo.t_next);
        assert_eq!(last.s, redo.h);
        let mut n = 3;
        loop {
            assert_eq!(ticks.report(0.5), Verdict::Accept);
            match ticks.next_tick().unwrap() {
                Some(t) => {
                    assert_eq!(t.t, last.t_next);
                    assert!(t.h <= 0.5 && t.k == last.k + 1);
                    last = t;
                    n += 1;
                }
                None => break,
            }
        }
        assert_eq!(last.t_next, t_end);
        assert_eq!((ticks.accepted(), ticks.rejected()), (n - 1, 1));
    }

    #[test]
    fn a_step_below_resolution_is_an_error() {
        let clock = NaturalClock {
            alpha: GainFn::Linear { k: 10.0 },
            horizon: Horizon {
                big_t: 1.0,
                t0: 0.0,
            },
        };
        let mut ticks = AdaptiveTicks::new(control(), clock, 0.5);
        for _ in 0..400 {
            if ticks.next_tick().is_err() {
                return;
            }
            ticks.report(f64::NAN);
        }
        panic!("the step shrank below resolution without an error");
    }
}
