//! Pacing: when a tick is due, when it is released, whether it was late, on a [`Clock`].
//!
//! Times are seconds since the start-up barrier. Paced at `speed`, tick `k` is due at
//! `(t_k - t0) / speed` (the coordinator sleeps until then) and late if it completes after
//! `(t_{k+1} - t0) / speed`.

use crate::clock::Clock;
use dptco_engine::clock::Tick;
use dptco_wire::pace::{LatePolicy, Pace, TickTiming};
use std::time::{Duration, Instant};

/// A tick as released: when it was due (paced runs) and when it went out.
#[derive(Debug, Clone, Copy)]
pub(super) struct Released {
    due_s: Option<f64>,
    release_s: f64,
}

/// The coordinator's pace keeper, started at the start-up barrier.
pub(super) struct Pacer<'c> {
    clock: &'c dyn Clock,
    started: Instant,
    t0: f64,
    pace: Pace,
    on_late: LatePolicy,
}

impl<'c> Pacer<'c> {
    /// A pacer whose time starts now on `clock`, for ticks from `t0`.
    pub(super) fn start(clock: &'c dyn Clock, t0: f64, pace: Pace, on_late: LatePolicy) -> Self {
        Pacer {
            clock,
            started: clock.now(),
            t0,
            pace,
            on_late,
        }
    }

    /// A pacer whose start was `elapsed` ago (a run resumed from a checkpoint: the time the
    /// recovery took counts, and shows as lateness).
    pub(super) fn resume(
        clock: &'c dyn Clock,
        t0: f64,
        pace: Pace,
        on_late: LatePolicy,
        elapsed: Duration,
    ) -> Self {
        let now = clock.now();
        Pacer {
            clock,
            started: now.checked_sub(elapsed).unwrap_or(now),
            t0,
            pace,
            on_late,
        }
    }

    /// Seconds since the start.
    pub(super) fn elapsed_s(&self) -> f64 {
        (self.clock.now() - self.started).as_secs_f64()
    }

    /// Paced runs: seconds after the start at which scenario time `t` is reached.
    fn at_s(&self, t: f64) -> Option<f64> {
        self.pace.speed().map(|speed| (t - self.t0) / speed)
    }

    /// Waits until `tick` is due (paced runs) and releases it.
    pub(super) fn release(&self, tick: &Tick) -> Released {
        let due_s = self.at_s(tick.t);
        if let Some(due) = due_s {
            self.clock
                .sleep_until(self.started + Duration::from_secs_f64(due));
        }
        Released {
            due_s,
            release_s: self.elapsed_s(),
        }
    }

    /// The log entry of `tick`, released as `released` and completed now.
    pub(super) fn completed(&self, tick: &Tick, released: Released) -> TickTiming {
        let done_s = self.elapsed_s();
        TickTiming {
            k: tick.k,
            t: tick.t,
            t_next: tick.t_next,
            due_s: released.due_s,
            release_s: released.release_s,
            done_s,
            lateness_s: self.at_s(tick.t_next).map(|deadline| done_s - deadline),
        }
    }

    /// Whether `timing` ends the run: a late tick under [`LatePolicy::Deadline`].
    pub(super) fn stops_at(&self, timing: &TickTiming) -> bool {
        timing.is_late() && self.on_late == LatePolicy::Deadline
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::VirtualClock;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    fn tick(k: u64, t: f64, t_next: f64) -> Tick {
        Tick {
            k,
            t,
            t_next,
            ..Tick::default()
        }
    }

    #[test]
    fn a_paced_tick_waits_until_due_and_is_late_past_the_next_one() {
        let clock = VirtualClock::new();
        let pacer = Pacer::start(
            &clock,
            1.0,
            Pace::RealTime { speed: 2.0 },
            LatePolicy::Deadline,
        );
        // Due at (3 - 1) / 2 = 1 s: the release sleeps until then.
        let x = tick(0, 3.0, 4.0);
        let released = pacer.release(&x);
        assert_eq!(released.due_s, Some(1.0));
        assert_eq!(released.release_s, 1.0);
        // Its deadline is (4 - 1) / 2 = 1.5 s.
        clock.advance(Duration::from_millis(400));
        let on_time = pacer.completed(&x, released);
        assert!(close(on_time.done_s, 1.4));
        assert!(!on_time.is_late() && !pacer.stops_at(&on_time));
        clock.advance(Duration::from_millis(200));
        let late = pacer.completed(&x, released);
        assert!(late.is_late() && pacer.stops_at(&late));
        assert!(close(late.lateness_s.unwrap(), 0.1));
        // A tick due in the past is released at once.
        let again = pacer.release(&tick(1, 2.0, 3.0));
        assert!(close(again.release_s, 1.6));
    }

    #[test]
    fn an_unpaced_tick_has_no_due_time_and_is_never_late() {
        let clock = VirtualClock::new();
        let pacer = Pacer::start(&clock, 0.0, Pace::AsFast, LatePolicy::Deadline);
        let x = tick(0, 5.0, 6.0);
        let released = pacer.release(&x);
        assert_eq!((released.due_s, released.release_s), (None, 0.0));
        clock.advance(Duration::from_secs(100));
        let timing = pacer.completed(&x, released);
        assert_eq!((timing.lateness_s, timing.done_s), (None, 100.0));
        assert!(!pacer.stops_at(&timing));
    }
}
