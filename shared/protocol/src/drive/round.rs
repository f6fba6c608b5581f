//! One tick's rounds, under each protocol: broadcast, let the caller step in-process agents
//! (`between`), wait for every report with the deadline on the clock.

use super::outcome::ClockError;
use super::ClockPlan;
use crate::clock::Clock;
use crate::transport::CoordinatorPort;
use dptco_engine::clock::Tick;
use dptco_wire::failure::Failure;
use dptco_wire::protocol::Protocol;
use dptco_wire::tag::Tag;

/// How one tick's rounds ended (a transport failure outside a wait is the caller's error).
pub(super) enum TickEnd {
    /// Every agent reported every round; the largest error norm of the last one.
    Done {
        /// The largest error norm of the tick's last report.
        error_norm: f64,
    },
    /// An agent stopped the run.
    Failed(Failure),
}

/// Runs every round of `tick` under `plan.protocol`, adding the completed stage rounds to
/// `rounds`.
pub(super) fn run_tick<P: CoordinatorPort>(
    port: &mut P,
    plan: &ClockPlan<'_>,
    clock: &dyn Clock,
    tick: &Tick,
    rounds: &mut usize,
    between: &mut impl FnMut(Tag),
) -> Result<TickEnd, ClockError<P::Error>> {
    match plan.protocol {
        Protocol::PerStage => per_stage(port, plan, clock, tick, rounds, between),
        Protocol::PerTick => per_tick(port, plan, clock, tick, rounds, between),
    }
}

/// Per-stage: one coordinator round per stage, each with the stage deadline.
fn per_stage<P: CoordinatorPort>(
    port: &mut P,
    plan: &ClockPlan<'_>,
    clock: &dyn Clock,
    tick: &Tick,
    rounds: &mut usize,
    between: &mut impl FnMut(Tag),
) -> Result<TickEnd, ClockError<P::Error>> {
    let mut error_norm = 0.0;
    for stage in 0..plan.stages {
        let tag = Tag::new(tick.k, stage);
        port.broadcast(tick, stage).map_err(ClockError::Transport)?;
        between(tag);
        match port.wait_round(tag, clock.now() + plan.stage_timeout) {
            Ok(norm) => error_norm = norm,
            Err(e) => return Ok(TickEnd::Failed(plan.round_failure(tick, stage, &e))),
        }
        *rounds += 1;
    }
    Ok(TickEnd::Done { error_norm })
}

/// Per-tick: one round tagged with the last stage that completes every stage, with every
/// stage's deadline.
fn per_tick<P: CoordinatorPort>(
    port: &mut P,
    plan: &ClockPlan<'_>,
    clock: &dyn Clock,
    tick: &Tick,
    rounds: &mut usize,
    between: &mut impl FnMut(Tag),
) -> Result<TickEnd, ClockError<P::Error>> {
    if plan.stages == 0 {
        return Ok(TickEnd::Done { error_norm: 0.0 });
    }
    let stage = plan.stages - 1;
    let tag = Tag::new(tick.k, stage);
    port.broadcast_tick(tick, stage)
        .map_err(ClockError::Transport)?;
    between(tag);
    let deadline = clock.now() + plan.stage_timeout * plan.stages;
    match port.wait_round(tag, deadline) {
        Ok(error_norm) => {
            *rounds += plan.stages as usize;
            Ok(TickEnd::Done { error_norm })
        }
        Err(e) => Ok(TickEnd::Failed(plan.round_failure(tick, stage, &e))),
    }
}
