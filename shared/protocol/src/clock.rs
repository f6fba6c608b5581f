//! Where the round protocol's time comes from: a [`Clock`] that tells the time and sleeps.
//!
//! The coordinator's loop paces ticks, timestamps its tick log and sets its deadlines on a
//! clock; so do the agent's loop (its deadlines) and the blocking in-process transport
//! ([`crate::memory::Memory::threaded`], which turns a deadline on the clock into a wait).
//! Processes use [`SystemClock`]. Tests use [`VirtualClock`], whose time moves only when
//! someone sleeps on it or advances it, so that which tick is late is decided by arithmetic,
//! not by how busy the machine is.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// A source of time for the drive loops.
pub trait Clock: Send + Sync {
    /// The current time on this clock.
    fn now(&self) -> Instant;

    /// Returns once [`Self::now`] is at least `when` (at once if it already is). Never spins.
    fn sleep_until(&self, when: Instant);
}

/// The operating system's monotonic clock: [`Instant::now`] and [`std::thread::sleep`].
#[derive(Debug, Clone, Copy, Default)]
pub struct SystemClock;

impl Clock for SystemClock {
    fn now(&self) -> Instant {
        Instant::now()
    }

    fn sleep_until(&self, when: Instant) {
        // Sleep, never spin: the kernel wakes the caller no earlier than asked.
        let now = Instant::now();
        if when > now {
            std::thread::sleep(when - now);
        }
    }
}

/// A clock for tests: it starts at the moment it is made and moves only when a caller sleeps
/// on it ([`Clock::sleep_until`] returns at once, with the clock moved to that time) or
/// advances it ([`Self::advance`]). Shared between threads, it is one time line: a sleep never
/// moves it backwards.
#[derive(Debug)]
pub struct VirtualClock {
    origin: Instant,
    /// Nanoseconds since `origin`.
    elapsed_ns: AtomicU64,
}

impl Default for VirtualClock {
    fn default() -> Self {
        Self::new()
    }
}

impl VirtualClock {
    /// A clock standing at the present moment.
    pub fn new() -> Self {
        VirtualClock {
            origin: Instant::now(),
            elapsed_ns: AtomicU64::new(0),
        }
    }

    /// Moves the clock forward by `by` (a stage that takes that long).
    pub fn advance(&self, by: Duration) {
        self.elapsed_ns.fetch_add(nanos(by), Ordering::SeqCst);
    }

    /// Time gone by on this clock since it was made.
    pub fn elapsed(&self) -> Duration {
        Duration::from_nanos(self.elapsed_ns.load(Ordering::SeqCst))
    }
}

impl Clock for VirtualClock {
    fn now(&self) -> Instant {
        self.origin + self.elapsed()
    }

    fn sleep_until(&self, when: Instant) {
        let target = nanos(when.saturating_duration_since(self.origin));
        self.elapsed_ns.fetch_max(target, Ordering::SeqCst);
    }
}

/// `d` in whole nanoseconds, saturated (about 584 years).
fn nanos(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

/// The real-time instant by which a wait for `deadline` on `clock` must end: as much real
/// time from now as `clock` has left until `deadline`. For [`SystemClock`] that is
/// `deadline` itself; for a [`VirtualClock`] (which does not move while its callers wait) it
/// bounds the wait as the virtual deadline would.
pub fn real_deadline(clock: &dyn Clock, deadline: Instant) -> Instant {
    Instant::now() + deadline.saturating_duration_since(clock.now())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_virtual_clock_moves_only_when_asked_and_never_back() {
        let clock = VirtualClock::new();
        let start = clock.now();
        assert_eq!(clock.now(), start);
        clock.sleep_until(start + Duration::from_millis(5));
        assert_eq!(clock.now() - start, Duration::from_millis(5));
        // A sleep to an earlier time returns at once and changes nothing.
        clock.sleep_until(start + Duration::from_millis(2));
        assert_eq!(clock.elapsed(), Duration::from_millis(5));
        clock.advance(Duration::from_micros(250));
        assert_eq!(clock.elapsed(), Duration::from_micros(5_250));
    }

    #[test]
    fn the_system_clock_sleeps_at_least_until_asked() {
        let clock = SystemClock;
        let when = clock.now() + Duration::from_millis(2);
        clock.sleep_until(when);
        assert!(clock.now() >= when);
        // In the past: returns at once.
        clock.sleep_until(when - Duration::from_millis(1));
    }

    #[test]
    fn a_deadline_on_a_virtual_clock_keeps_its_distance_in_real_time() {
        let clock = VirtualClock::new();
        clock.advance(Duration::from_secs(100));
        let deadline = clock.now() + Duration::from_secs(3);
        let before = Instant::now();
        let real = real_deadline(&clock, deadline);
        let after = Instant::now();
        assert!(before + Duration::from_secs(3) <= real && real <= after + Duration::from_secs(3));
        // A deadline already passed on the clock ends a wait at once.
        let past = real_deadline(&clock, clock.now() - Duration::from_secs(1));
        assert!(past <= Instant::now());
    }
}
