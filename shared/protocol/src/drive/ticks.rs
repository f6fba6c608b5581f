//! The coordinator's tick source: a fixed schedule's list, or the ticks an adaptive schedule
//! makes from the error norms the agents report.

use crate::checkpoint::SourceState;
use dptco_engine::clock::{Schedule, Tick};
use dptco_engine::step_control::{AdaptiveTicks, StepError};

/// Where the next tick comes from.
enum Source<'a> {
    Fixed(std::slice::Iter<'a, Tick>),
    Adaptive(AdaptiveTicks),
}

/// The ticks the coordinator runs, in order.
pub(super) struct TickSource<'a> {
    source: Source<'a>,
    /// The number the next tick gets (one past the last one handed out).
    next_k: u64,
}

impl<'a> TickSource<'a> {
    /// The ticks of `schedule`.
    pub(super) fn of(schedule: &'a Schedule) -> Self {
        let source = match &schedule.adaptive {
            Some(a) => Source::Adaptive(a.clone()),
            None => Source::Fixed(schedule.ticks.iter()),
        };
        TickSource { source, next_k: 0 }
    }

    /// The ticks of `schedule` from a checkpoint's boundary on; `None` if `state` is not of
    /// this schedule (an adaptive state for a fixed schedule, or past its end).
    pub(super) fn resume(schedule: &'a Schedule, state: &SourceState) -> Option<Self> {
        match (state, &schedule.adaptive) {
            (SourceState::Fixed { consumed }, None) => {
                let rest = schedule.ticks.get(usize::try_from(*consumed).ok()?..)?;
                Some(TickSource {
                    source: Source::Fixed(rest.iter()),
                    next_k: *consumed,
                })
            }
            (SourceState::Adaptive(a), Some(_)) => Some(TickSource {
                source: Source::Adaptive(a.clone()),
                next_k: a.next_k(),
            }),
            _ => None,
        }
    }

    /// The state a checkpoint keeps of the source.
    pub(super) fn state(&self) -> SourceState {
        match &self.source {
            Source::Fixed(_) => SourceState::Fixed {
                consumed: self.next_k,
            },
            Source::Adaptive(a) => SourceState::Adaptive(a.clone()),
        }
    }

    /// The start time `t0` of `schedule`'s first tick (0 for an empty fixed schedule).
    pub(super) fn start_of(schedule: &Schedule) -> f64 {
        match &schedule.adaptive {
            Some(a) => a.start(),
            None => schedule.ticks.first().map_or(0.0, |x| x.t),
        }
    }

    /// The next tick, `None` after the last; an adaptive source fails when it cannot make
    /// one.
    pub(super) fn next(&mut self) -> Result<Option<Tick>, StepError> {
        let tick = match &mut self.source {
            Source::Fixed(list) => list.next().copied(),
            Source::Adaptive(a) => a.next_tick()?,
        };
        if let Some(tick) = &tick {
            self.next_k = tick.k + 1;
        }
        Ok(tick)
    }

    /// The number of the tick [`Self::next`] makes next (for a failure to make it).
    pub(super) fn next_k(&self) -> u64 {
        self.next_k
    }

    /// The largest error norm the agents reported for the tick just run.
    pub(super) fn report(&mut self, error_norm: f64) {
        if let Source::Adaptive(a) = &mut self.source {
            a.report(error_norm);
        }
    }

    /// Accepted and rejected steps after `ticks` completed ticks.
    pub(super) fn counts(&self, ticks: usize) -> (u64, u64) {
        match &self.source {
            Source::Fixed(_) => (ticks as u64, 0),
            Source::Adaptive(a) => (a.accepted(), a.rejected()),
        }
    }
}
