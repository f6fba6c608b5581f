//! The round protocol's two loops, written once and generic over the transport:
//! [`run_clock`] for the coordinator and [`AgentDriver`] for an agent.
//!
//! The coordinator process, the agent process and the in-process simulator all call this code,
//! so the rounds they run, the values each agent reads and the floating-point operations each
//! engine performs are the same by construction: a multi-process run is bit-identical to the
//! simulator.
//!
//! A round `(k, stage)` is: the coordinator broadcasts it; every agent reads its neighbours'
//! estimates tagged `(k, stage)` (published during the previous round), computes the stage,
//! publishes its estimate tagged with the next round ([`Tag::next`]) and reports done; the
//! coordinator waits for every report, with a deadline and dead-peer detection, before it
//! sends the next round. At the last stage of a tick each agent also advances its plant and
//! hands one trajectory row to its sink.
//!
//! Under [`Protocol::PerTick`] the coordinator sends each tick once ([`Command::Tick`]) and
//! waits for one report per agent: each agent computes stage `j` as soon as every neighbour's
//! estimate tagged `(k, j)` is in ([`AgentPort::wait_neighbours`]) and reports once, tagged with
//! the tick's last stage. Both protocols compute a stage in one place
//! (`AgentDriver::compute_stage`), from the same inputs, so their values are bit-identical.
//!
//! Paced in real time ([`ClockPlan::pace`]), the coordinator releases tick `k` no earlier
//! than `(t_k - t0) / speed` wall seconds after the start-up barrier (it sleeps until then)
//! and logs when each tick was released and completed ([`ClockOutcome::timings`]); with
//! [`LatePolicy::Deadline`] the first tick that completes after its deadline stops the run.
//! Time comes from a [`Clock`]: the operating system's ([`run_clock`]) or one the caller
//! gives ([`run_clock_on`]; tests use [`crate::clock::VirtualClock`]).
//!
//! The coordinator's loop is in parts: the tick source (`ticks`: a fixed schedule or
//! [`AdaptiveTicks`]), the pacer (`pacer`: due times, releases, lateness), one tick's rounds
//! per protocol (`round`), the failure texts (`describe`) and the outcome (`outcome`). The
//! agent's loop is `agent`.
//!
//! With error-controlled ticks (an adaptive [`Schedule`]) each agent reports its local error
//! norm with the last stage's [`Done`]; the coordinator hands the largest to
//! [`AdaptiveTicks`], which accepts or rejects the step and makes the next tick (a redo starts
//! where the rejected attempt started). The engine saves and restores its own state and
//! gives a step's row once the next tick (or the stop) shows that it was accepted.
//!
//! [`AdaptiveTicks`]: dptco_engine::step_control::AdaptiveTicks
//! [`Done`]: dptco_wire::message::Done
//! [`AgentPort::wait_neighbours`]: crate::transport::AgentPort::wait_neighbours
//! [`Command::Tick`]: crate::transport::Command::Tick

mod agent;
mod describe;
mod outcome;
mod pacer;
mod round;
mod ticks;

#[cfg(test)]
mod tests;

pub use crate::clock::{Clock, SystemClock};
pub use crate::masking::Masking;
pub use agent::{tick_wait, AgentDriver, AgentError, AgentSink, SinkError, Step, WAITING_AFTER};
pub use outcome::{ClockError, ClockOutcome};

use crate::checkpoint::{unix_ns_before, ClockCheckpoints, CoordinatorState};
use crate::transport::CoordinatorPort;
use dptco_engine::clock::{Schedule, Tick};
use dptco_wire::pace::{LatePolicy, Pace, TickTiming};
use dptco_wire::protocol::Protocol;
use dptco_wire::tag::Tag;
use pacer::Pacer;
use round::TickEnd;
use std::time::Duration;
use ticks::TickSource;

/// What the coordinator's loop needs to know of a run: public data only.
#[derive(Clone, Copy)]
pub struct ClockPlan<'a> {
    /// The ticks, uniform in the natural clock.
    pub schedule: &'a Schedule,
    /// Rounds per tick (the Runge-Kutta scheme's stages).
    pub stages: u32,
    /// How long every agent may take to connect and announce itself ready.
    pub connect_timeout: Duration,
    /// How long a stage may take: a per-stage round, or each of a tick's stages under the
    /// per-tick protocol (a tick may then take `stages` times this).
    pub stage_timeout: Duration,
    /// One coordinator round per stage, or one per tick.
    pub protocol: Protocol,
    /// Agent ids by index, to name agents in messages.
    pub agent_ids: &'a [u32],
    /// How fast ticks are released: at full speed, or paced in real time.
    pub pace: Pace,
    /// Paced runs: what a tick that completes after its deadline does.
    pub on_late: LatePolicy,
    /// Coordinated checkpoints: where the coordinator's state goes (`None`: no checkpoints).
    pub checkpoints: Option<&'a dyn ClockCheckpoints>,
    /// A run resumed from its global checkpoint: the coordinator's state there.
    pub resume: Option<&'a CoordinatorState>,
}

/// The coordinator's loop on the operating system's clock: [`run_clock_on`] with
/// [`SystemClock`].
pub fn run_clock<P: CoordinatorPort>(
    port: &mut P,
    plan: &ClockPlan<'_>,
    on_tick: impl FnMut(usize, &Tick),
    between: impl FnMut(Tag),
) -> Result<ClockOutcome, ClockError<P::Error>> {
    run_clock_on(port, plan, &SystemClock, on_tick, between)
}

/// The coordinator's loop: waits for every agent, drives every round of the schedule, then
/// stops the run (or aborts it after a failure). Deadlines, pacing and the tick log are on
/// `clock`.
///
/// `on_tick(ticks_done, tick)` runs after each completed tick. `between(tag)` runs after round
/// `tag` is broadcast and before its reports are awaited: nothing for a transport between
/// processes; the in-process simulator steps its agents there.
pub fn run_clock_on<P: CoordinatorPort>(
    port: &mut P,
    plan: &ClockPlan<'_>,
    clock: &dyn Clock,
    mut on_tick: impl FnMut(usize, &Tick),
    mut between: impl FnMut(Tag),
) -> Result<ClockOutcome, ClockError<P::Error>> {
    if let Err(e) = port.wait_all_ready(clock.now() + plan.connect_timeout) {
        let _ = port.abort();
        let message = plan.not_ready(&e);
        return Err(ClockError::NotReady { message });
    }
    tracing::info!("all agents connected");
    let t0 = TickSource::start_of(plan.schedule);
    let (pacer, mut source, mut rounds, mut timings) = match plan.resume {
        None => (
            Pacer::start(clock, t0, plan.pace, plan.on_late),
            TickSource::of(plan.schedule),
            0,
            Vec::with_capacity(plan.schedule.ticks.len()),
        ),
        Some(state) => {
            let Some(source) = TickSource::resume(plan.schedule, &state.source) else {
                let _ = port.abort();
                let message = format!(
                    "the checkpoint after {} ticks is not of this schedule",
                    state.ticks
                );
                return Err(ClockError::Checkpoint { message });
            };
            let since = state.since_origin();
            let pacer = Pacer::resume(clock, t0, plan.pace, plan.on_late, since);
            (pacer, source, state.rounds, state.timings.clone())
        }
    };
    let save = |source: &TickSource<'_>, rounds: usize, timings: &Vec<TickTiming>| match plan
        .checkpoints
    {
        Some(c) if c.plan().due(timings.len() as u64) => c.save(&CoordinatorState {
            ticks: timings.len() as u64,
            source: source.state(),
            rounds,
            timings: timings.clone(),
            origin_unix_ns: unix_ns_before(Duration::from_secs_f64(pacer.elapsed_s())),
        }),
        _ => Ok(()),
    };
    if plan.resume.is_none() {
        // Every agent saved its state before the first tick before announcing ready.
        if let Err(e) = save(&source, rounds, &timings) {
            let _ = port.abort();
            let message = format!("cannot write the checkpoint after 0 ticks: {e}");
            return Err(ClockError::Checkpoint { message });
        }
    }
    let failure = loop {
        let tick = match source.next() {
            Ok(Some(tick)) => tick,
            Ok(None) => break None,
            Err(e) => break Some(describe::step_failure(source.next_k(), &e)),
        };
        let released = pacer.release(&tick);
        match round::run_tick(port, plan, clock, &tick, &mut rounds, &mut between)? {
            TickEnd::Done { error_norm } => source.report(error_norm),
            TickEnd::Failed(failure) => break Some(failure),
        }
        let timing = pacer.completed(&tick, released);
        timings.push(timing);
        on_tick(timings.len(), &tick);
        if pacer.stops_at(&timing) {
            break Some(plan.late_failure(&tick, &timing));
        }
        // Every agent reported the tick, so every agent's checkpoint of it is on disk.
        if let Err(message) = save(&source, rounds, &timings) {
            break Some(describe::checkpoint_failure(&tick, timings.len(), message));
        }
    };
    let wall_seconds = pacer.elapsed_s();
    let ticks = timings.len();
    let (accepted_steps, rejected_steps) = source.counts(ticks);
    if failure.is_some() {
        let _ = port.abort();
    } else {
        port.stop().map_err(ClockError::Transport)?;
    }
    Ok(ClockOutcome {
        ticks,
        accepted_steps,
        rejected_steps,
        rounds,
        wall_seconds,
        failure,
        timings,
    })
}
