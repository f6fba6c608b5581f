//! The handoff probe: what one wake-up costs on this machine right now, between two threads
//! on one core and between two threads on two cores.
//!
//! A round of a run is a chain of such wake-ups (coordinator to agents, agents back), and what
//! a wake-up costs changes from one day to the next on a shared machine: on an idle VM a
//! wake-up across cores pays for the other core's idle exit (tens of microseconds), on a busy
//! one a same-core switch waits behind other work. [`measure`] takes a few milliseconds before
//! a run starts, and [`crate::placement::auto_choice`] turns its result into a placement.
//!
//! The stand-in for the run's wake-up is the one the runtime's notifications ride on: a Unix
//! datagram socket, one byte per wake-up, the receiver blocked in the kernel. Both threads run
//! under the run's scheduling policy and are pinned, to one core or to two. Each setting is
//! measured [`TRIALS`] times, interleaved, and the median kept; a trial times up to
//! [`ROUND_TRIPS`] round trips, fewer once it has taken 5 ms, so the whole probe stays within
//! a few tens of milliseconds even where a wake-up takes milliseconds.

use crate::sched::{pin_self, schedule_self, Scheduling};
use std::io;
use std::os::unix::net::UnixDatagram;
use std::time::{Duration, Instant};

/// Round trips timed per trial (two wake-ups each), at most.
pub const ROUND_TRIPS: usize = 50;
/// A trial stops early once it has taken this long (and at least [`MIN_ROUND_TRIPS`]): on a
/// loaded machine a cross-core wake-up can wait milliseconds behind other work, and the probe
/// must stay short.
const TRIAL_BUDGET: Duration = Duration::from_millis(5);
/// Round trips a trial times at least.
const MIN_ROUND_TRIPS: usize = 3;
/// Round trips before the timed ones (the threads' first wake-ups migrate and fault in).
const WARM_UP: usize = 10;
/// Trials per setting; the median is kept.
pub const TRIALS: usize = 3;
/// A partner that does not answer within this long makes the probe fail instead of hang.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(1);

/// One measurement of the probe: microseconds per wake-up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandoffProbe {
    /// One wake-up between two threads pinned to the run's first core.
    pub same_core_us: f64,
    /// One wake-up between a thread on the run's first core and one on its second.
    pub cross_core_us: f64,
}

/// Measures [`HandoffProbe`] on the first two of `cpus` (the run's cores, first the one a
/// one-core run would use) under `scheduling`. `None` if there are fewer than two cores (then
/// there is nothing to choose).
pub fn measure(cpus: &[usize], scheduling: Scheduling) -> io::Result<Option<HandoffProbe>> {
    let [first, second, ..] = cpus[..] else {
        return Ok(None);
    };
    let mut same = Vec::with_capacity(TRIALS);
    let mut cross = Vec::with_capacity(TRIALS);
    for _ in 0..TRIALS {
        same.push(ping_pong(first, first, scheduling)?);
        cross.push(ping_pong(first, second, scheduling)?);
    }
    Ok(Some(HandoffProbe {
        same_core_us: median(&mut same),
        cross_core_us: median(&mut cross),
    }))
}

/// Microseconds per wake-up between a thread on `timer_cpu` and one on `echo_cpu`.
fn ping_pong(timer_cpu: usize, echo_cpu: usize, scheduling: Scheduling) -> io::Result<f64> {
    let (near, far) = UnixDatagram::pair()?;
    near.set_read_timeout(Some(ANSWER_TIMEOUT))?;
    far.set_read_timeout(Some(ANSWER_TIMEOUT))?;
    let echo = std::thread::spawn(move || -> io::Result<()> {
        pin_self(echo_cpu)?;
        schedule_self(scheduling)?;
        let mut byte = [0u8; 1];
        loop {
            far.recv(&mut byte)?;
            if byte[0] == 0 {
                return Ok(());
            }
            far.send(&byte)?;
        }
    });
    let timer = std::thread::spawn(move || -> io::Result<f64> {
        pin_self(timer_cpu)?;
        schedule_self(scheduling)?;
        let mut byte = [0u8; 1];
        let mut round_trip = || -> io::Result<()> {
            near.send(&[1])?;
            near.recv(&mut byte)?;
            Ok(())
        };
        let timed = (|| -> io::Result<(Duration, usize)> {
            for _ in 0..WARM_UP {
                round_trip()?;
            }
            let start = Instant::now();
            let mut done = 0;
            while done < ROUND_TRIPS && (done < MIN_ROUND_TRIPS || start.elapsed() < TRIAL_BUDGET) {
                round_trip()?;
                done += 1;
            }
            Ok((start.elapsed(), done))
        })();
        // Always release the partner, even after a failure.
        let _ = near.send(&[0]);
        let (elapsed, done) = timed?;
        Ok(elapsed.as_secs_f64() * 1e6 / (2 * done) as f64)
    });
    let us = join(timer)?;
    join(echo)?;
    Ok(us)
}

fn join<T>(handle: std::thread::JoinHandle<io::Result<T>>) -> io::Result<T> {
    handle
        .join()
        .map_err(|_| io::Error::other("a probe thread panicked"))?
}

fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_probe_measures_positive_finite_costs_or_nothing_on_one_core() {
        let cpus = crate::sched::run_cpus().unwrap();
        let probe = measure(&cpus, Scheduling::Batch).unwrap();
        match probe {
            None => assert!(cpus.len() < 2, "{cpus:?}"),
            Some(p) => {
                for us in [p.same_core_us, p.cross_core_us] {
                    assert!(us.is_finite() && us > 0.0, "{p:?}");
                }
            }
        }
        assert_eq!(measure(&cpus[..1], Scheduling::Batch).unwrap(), None);
    }

    #[test]
    fn median_of_three() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
    }
}
