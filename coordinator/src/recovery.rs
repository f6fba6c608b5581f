//! `launch --restarts N`: after a fault, every process of the run restarts from the run's
//! global checkpoint and the run goes on.
//!
//! A fault is a process that died (a signal) or stopped with a runtime failure (exit code
//! 1: a dead or hung peer, a lost link, a transport error). Bad input (exit code 2) and a
//! failure of the computation itself (exit code 3: a non-finite value, a late tick under
//! `on_late = "deadline"`) would recur, and stop the run as before. So do a fault with no
//! restart left, a fault at the tick of the previous one (the same tick failed twice), and a
//! fault before the first global checkpoint.
//!
//! Recovery is the whole run's: once its coordinator has exited (it names the process at
//! fault in `summary.json` first), every other process is killed, the run's iceoryx2 files are
//! removed, and every process starts again with `--resume`: each reads its own checkpoint at
//! the global one, cuts its outputs back to it and joins the run there. This is the full
//! restart of a job from its last completed checkpoint; restarting only the process at fault
//! while the others roll back in place would save their start-up, not change the result.

use dptco_formats::checkpoint;
use dptco_formats::output::{self, RestartRecord, RunRecord};
use dptco_formats::scenario::Scenario;
use dptco_launch::{Exit, SuperviseError};
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// What the launcher keeps across the attempts of one run.
pub struct Recovery {
    /// Restarts allowed.
    max: u32,
    /// Every recovery so far.
    pub records: Vec<RestartRecord>,
    /// When the fault of the newest recovery was seen, until its run completes a tick.
    pending: Option<Instant>,
    /// The coordinator's record of the last failed attempt: the run's, if no later attempt
    /// writes one.
    last_record: Option<RunRecord>,
}

/// What the launcher does after a failed attempt.
pub enum Next {
    /// Start every process again with `--resume`.
    Resume,
    /// Stop the run, for this reason (the last attempt's error is the run's).
    Stop(Option<String>),
}

impl Recovery {
    /// Up to `max` restarts (0: fail-stop).
    pub fn new(max: u32) -> Self {
        Recovery {
            max,
            records: Vec::new(),
            pending: None,
            last_record: None,
        }
    }

    /// Whether any restart is allowed.
    pub fn enabled(&self) -> bool {
        self.max > 0
    }

    /// Decides, after attempt `e` failed, whether the run resumes; records the recovery if it
    /// does. `seen` is when the fault was first seen; `progress` the last tick count the
    /// coordinator's progress showed.
    pub fn after_failure(
        &mut self,
        e: &SuperviseError,
        out: &Path,
        run: &str,
        scenario: &Scenario,
        seen: Instant,
        progress: u64,
    ) -> Next {
        let Some((child, exit)) = restartable(e) else {
            return Next::Stop(None);
        };
        // The coordinator's judgement, when it wrote one: a failure of the computation, or a
        // refused sample, would recur.
        let record = RunRecord::read(&out.join(output::SUMMARY_FILE)).ok();
        let failure = record.as_ref().and_then(|r| r.failure.clone());
        if failure.as_ref().is_some_and(|f| !f.transient) {
            return Next::Stop(None);
        }
        if self.records.len() as u32 >= self.max {
            let why = format!("no restart left ({} used)", self.records.len());
            return Next::Stop(Some(why));
        }
        let global = match checkpoint::read_global(&checkpoint::dir_of(out), run) {
            Ok(g) => g,
            Err(why) => return Next::Stop(Some(format!("cannot resume: {why}"))),
        };
        let (process, tick, cause) = match &failure {
            Some(f) => {
                let process = if f.agent == u32::MAX {
                    child.clone()
                } else {
                    format!("agent {}", f.agent)
                };
                (process, f.tick, f.message.clone())
            }
            None => (
                child.clone(),
                progress.max(global.ticks),
                format!("{child} {exit}"),
            ),
        };
        if self.records.last().is_some_and(|r| r.tick == tick) {
            return Next::Stop(Some(format!("tick {tick} failed twice")));
        }
        let t = tick_start(scenario, tick);
        let rolled_back_ticks = tick.saturating_sub(global.ticks);
        tracing::warn!(
            "recovering from a fault of {process} at tick {tick} ({cause}): restart {} of {}, \
             every process resumes from the checkpoint after {} ticks ({rolled_back_ticks} \
             ticks rolled back)",
            self.records.len() + 1,
            self.max,
            global.ticks
        );
        // The coordinator's record of the failed attempt is not the run's (it is kept in
        // case no later attempt writes one).
        if record.is_some() {
            self.last_record = record;
            let _ = std::fs::remove_file(out.join(output::SUMMARY_FILE));
        }
        self.records.push(RestartRecord {
            process,
            tick,
            t,
            cause,
            rolled_back_ticks,
            recovery_seconds: None,
        });
        self.pending = Some(seen);
        Next::Resume
    }

    /// The resumed run completed its first tick: the recovery took until now.
    pub fn resumed(&mut self, at: Instant) {
        if let (Some(seen), Some(last)) = (self.pending.take(), self.records.last_mut()) {
            last.recovery_seconds = Some(at.saturating_duration_since(seen).as_secs_f64());
        }
    }

    /// Adds the recoveries to the run's `summary.json` (the last failed attempt's record if
    /// the last attempt wrote none).
    pub fn record_in(&self, out: &Path) {
        let path = out.join(output::SUMMARY_FILE);
        let Some(mut record) = RunRecord::read(&path).ok().or(self.last_record.clone()) else {
            return;
        };
        record.restarts = self.records.clone();
        if let Err(e) = output::write_summary(out, &record) {
            tracing::warn!("cannot record the restarts in {}: {e}", path.display());
        }
    }
}

/// The child and exit of a failure a restart can clear: a signal, or exit code 1.
fn restartable(e: &SuperviseError) -> Option<(&String, &Exit)> {
    match e {
        SuperviseError::Failed { child, exit }
            if exit.signal().is_some() || exit.code() == Some(1) =>
        {
            Some((child, exit))
        }
        _ => None,
    }
}

/// The start time of tick `k` of a fixed schedule (an adaptive one's ticks are not known
/// beforehand: then the end of the schedule's last known tick before it, or `t0`).
fn tick_start(scenario: &Scenario, k: u64) -> f64 {
    let schedule = scenario.schedule();
    let at = usize::try_from(k).unwrap_or(usize::MAX);
    match schedule.ticks.get(at) {
        Some(tick) => tick.t,
        None => schedule.ticks.last().map_or(scenario.spec.t0, |x| x.t_next),
    }
}

/// When the fault of an attempt was first seen and when its resumed run completed its first
/// tick, as the launcher's output sees them.
#[derive(Debug, Default, Clone)]
pub struct Moments {
    inner: Arc<Mutex<(Option<Instant>, Option<Instant>)>>,
}

impl Moments {
    /// A child failed now (only the first counts, until [`Self::clear`]).
    pub fn fault(&self) {
        let mut m = self.inner.lock().expect("not poisoned");
        m.0.get_or_insert_with(Instant::now);
    }

    /// The resumed coordinator completed a tick now.
    pub fn resumed(&self) {
        let mut m = self.inner.lock().expect("not poisoned");
        m.1.get_or_insert_with(Instant::now);
    }

    /// The first fault and the first resumed tick seen since the last clear; clears them.
    pub fn take(&self) -> (Option<Instant>, Option<Instant>) {
        std::mem::take(&mut *self.inner.lock().expect("not poisoned"))
    }
}
