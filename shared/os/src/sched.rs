//! CPU affinity and kernel scheduling policy: of this process, and of a child set between
//! `fork` and `exec`.
//!
//! [`Scheduling`] chooses the kernel scheduling policy of a run's processes. Under the
//! default policy a process woken by a notification may preempt the one that sent it, which
//! in a lockstep round only adds switches: the coordinator preempted half-way through waking
//! the agents, or woken by the first report while the others are still computing.
//! `SCHED_BATCH` turns that wake-up preemption off without any privilege.

use crate::placement::NameError;
use std::io;
use std::str::FromStr;

/// The cores this process may run on, in increasing order.
pub fn allowed_cpus() -> io::Result<Vec<usize>> {
    // SAFETY: `cpu_set_t` is plain data; `sched_getaffinity` writes at most `size_of` bytes.
    let set = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Err(io::Error::last_os_error());
        }
        set
    };
    Ok((0..libc::CPU_SETSIZE as usize)
        // SAFETY: the index is below CPU_SETSIZE.
        .filter(|&cpu| unsafe { libc::CPU_ISSET(cpu, &set) })
        .collect())
}

/// The cores a run started from this process may use: the allowed ones, starting with the
/// core this process runs on now. The kernel starts a new process on a lightly loaded core,
/// so [`Placement::OneCore`] puts the run there rather than always on the first core.
pub fn run_cpus() -> io::Result<Vec<usize>> {
    let mut cpus = allowed_cpus()?;
    // SAFETY: sched_getcpu has no preconditions.
    let here = unsafe { libc::sched_getcpu() };
    if let Some(pos) = cpus.iter().position(|&c| c as i64 == here as i64) {
        cpus.rotate_left(pos);
    }
    Ok(cpus)
}

/// The kernel scheduling policy of a run's processes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Scheduling {
    /// `SCHED_BATCH`: a woken process does not preempt the running one, so each process of
    /// a round runs until it blocks (`BENCHMARKS.md`, scheduling).
    #[default]
    Batch,
    /// `SCHED_OTHER`, the kernel's default, with wake-up preemption.
    Normal,
}

impl Scheduling {
    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Batch => "batch",
            Self::Normal => "normal",
        }
    }

    fn policy(self) -> libc::c_int {
        match self {
            Self::Batch => libc::SCHED_BATCH,
            Self::Normal => libc::SCHED_OTHER,
        }
    }
}

impl Scheduling {
    /// The names used on the command line.
    pub const NAMES: &'static [&'static str] = &["batch", "normal"];
}

impl FromStr for Scheduling {
    type Err = NameError;

    fn from_str(s: &str) -> Result<Scheduling, NameError> {
        [Scheduling::Batch, Scheduling::Normal]
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| NameError {
                what: "scheduling",
                given: s.into(),
                expected: Scheduling::NAMES,
            })
    }
}

impl std::fmt::Display for Scheduling {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Pins the calling process to `cpu`.
pub fn pin_self(cpu: usize) -> io::Result<()> {
    set_affinity(cpu_set_of(&[cpu])?)
}

/// Gives the calling process the scheduling policy `scheduling`.
pub fn schedule_self(scheduling: Scheduling) -> io::Result<()> {
    set_policy(scheduling.policy())
}

/// Prepares the calling process to sleep until deadlines and wake on time (a coordinator
/// paced in real time): `SCHED_OTHER`, so that on waking it preempts whatever runs on its
/// core (under `SCHED_BATCH` it would wait for the end of that process's slice, milliseconds
/// on a loaded core), and a timer slack of 1 ns instead of the default 50 us.
pub fn wake_promptly() -> io::Result<()> {
    set_policy(libc::SCHED_OTHER)?;
    // SAFETY: PR_SET_TIMERSLACK takes one integer argument.
    if unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong) } != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(())
}

/// Makes the process that `command` starts run on `cpus` (none: its affinity is left as it
/// is) with the scheduling policy `scheduling` (if given), both set between `fork` and
/// `exec`, so the child runs its first instruction already where and how it should.
pub fn prepare_command(
    command: &mut std::process::Command,
    cpus: &[usize],
    scheduling: Option<Scheduling>,
) -> io::Result<()> {
    use std::os::unix::process::CommandExt;
    let set = if cpus.is_empty() {
        None
    } else {
        Some(cpu_set_of(cpus)?)
    };
    let policy = scheduling.map(Scheduling::policy);
    if set.is_none() && policy.is_none() {
        return Ok(());
    }
    // SAFETY: the hook only calls `sched_setaffinity` and `sched_setscheduler`, which are
    // async-signal-safe, on values prepared before the fork; it allocates nothing.
    unsafe {
        command.pre_exec(move || {
            if let Some(set) = set {
                set_affinity(set)?;
            }
            if let Some(policy) = policy {
                set_policy(policy)?;
            }
            Ok(())
        });
    }
    Ok(())
}

fn set_policy(policy: libc::c_int) -> io::Result<()> {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: a valid `sched_param`; pid 0 is the calling thread.
    if unsafe { libc::sched_setscheduler(0, policy, &param) } == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

fn cpu_set_of(cpus: &[usize]) -> io::Result<libc::cpu_set_t> {
    if let Some(&cpu) = cpus.iter().find(|&&c| c >= libc::CPU_SETSIZE as usize) {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("cpu {cpu} is out of range"),
        ));
    }
    // SAFETY: `cpu_set_t` is plain data and every index was checked above.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for &cpu in cpus {
            libc::CPU_SET(cpu, &mut set);
        }
        Ok(set)
    }
}

fn set_affinity(set: libc::cpu_set_t) -> io::Result<()> {
    // SAFETY: `set` is a valid, initialised `cpu_set_t` of the size passed.
    let rc = unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) };
    if rc == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_others_are_refused() {
        for (p, name) in [Scheduling::Batch, Scheduling::Normal]
            .into_iter()
            .zip(Scheduling::NAMES)
        {
            assert_eq!(p.name(), *name);
            assert_eq!(name.parse::<Scheduling>(), Ok(p));
        }
        assert!("fifo"
            .parse::<Scheduling>()
            .unwrap_err()
            .to_string()
            .contains("batch, normal"));
    }

    #[test]
    fn the_scheduling_policy_is_set_in_the_child() {
        for scheduling in [Scheduling::Batch, Scheduling::Normal] {
            // `cat /proc/self/stat` prints the child's own status; field 41 is its policy.
            let mut command = std::process::Command::new("cat");
            command.arg("/proc/self/stat");
            prepare_command(&mut command, &[], Some(scheduling)).unwrap();
            let out = command.output().unwrap();
            let text = String::from_utf8_lossy(&out.stdout);
            let after_name = text.rsplit_once(')').unwrap().1;
            let policy: libc::c_int = after_name
                .split_whitespace()
                .nth(38)
                .unwrap()
                .parse()
                .unwrap();
            assert_eq!(policy, scheduling.policy(), "{scheduling}: {text}");
        }
    }

    /// The core the calling thread runs on now.
    fn current_cpu() -> usize {
        // SAFETY: sched_getcpu has no preconditions.
        let cpu = unsafe { libc::sched_getcpu() };
        usize::try_from(cpu).expect("sched_getcpu failed")
    }

    #[test]
    fn the_run_starts_on_the_current_core() {
        let allowed = allowed_cpus().unwrap();
        assert!(!allowed.is_empty());
        assert!(allowed.windows(2).all(|w| w[0] < w[1]), "{allowed:?}");
        let last = *allowed.last().unwrap();
        // On a thread of its own, moved to the last allowed core and then allowed every core
        // again: it stays where it is until the scheduler moves it, so with two cores or more
        // the current core is usually not the first allowed one.
        std::thread::spawn(move || {
            pin_self(last).unwrap();
            set_affinity(cpu_set_of(&allowed).unwrap()).unwrap();
            assert_eq!(allowed_cpus().unwrap(), allowed);
            // The kernel may still move the thread between any two calls: take a sample during
            // which it stayed on one core (a migration within microseconds is rare).
            let (here, run) = (0..1000)
                .find_map(|_| {
                    let before = current_cpu();
                    let run = run_cpus().unwrap();
                    (current_cpu() == before).then_some((before, run))
                })
                .expect("the thread migrated during each of 1000 calls");
            assert!(allowed.contains(&here), "core {here} not in {allowed:?}");
            assert_eq!(
                run.first(),
                Some(&here),
                "{run:?} must start on core {here}"
            );
            // Then every other allowed core once, in increasing order from `here` on,
            // wrapping around.
            let at = allowed.iter().position(|&c| c == here).unwrap();
            let expected: Vec<usize> = allowed[at..]
                .iter()
                .chain(&allowed[..at])
                .copied()
                .collect();
            assert_eq!(run, expected);
        })
        .join()
        .unwrap();
    }

    #[test]
    fn a_child_runs_on_the_core_it_was_given() {
        let cpu = *allowed_cpus().unwrap().last().unwrap();
        let mut command = std::process::Command::new("sh");
        command.args(["-c", "grep Cpus_allowed_list /proc/self/status"]);
        prepare_command(&mut command, &[cpu], None).unwrap();
        let out = command.output().unwrap();
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(text.trim().ends_with(&format!("\t{cpu}")), "{text}");
    }
}
