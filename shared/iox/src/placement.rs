//! Placement of a run's processes on CPU cores.
//!
//! A lockstep round is a chain of wake-ups: the coordinator wakes every agent, every agent
//! wakes the coordinator. On a virtual machine a wake-up that crosses cores costs tens of
//! microseconds (an inter-processor interrupt and an idle exit), while switching between two
//! processes on one core costs a few. [`Placement`] chooses which cores the processes of a run
//! may use; `BENCHMARKS.md` has the measurements behind [`Placement::default`].
//!
//! The cores are taken from the affinity mask of the process that starts the run, so an outer
//! `taskset` still decides which cores a run may use at all ([`run_cpus`]).
//!
//! [`Scheduling`] chooses the kernel scheduling policy of the same processes. Under the
//! default policy a process woken by a notification may preempt the one that sent it, which
//! in a lockstep round only adds switches: the coordinator preempted half-way through waking
//! the agents, or woken by the first report while the others are still computing.
//! `SCHED_BATCH` turns that wake-up preemption off without any privilege.

use clap::ValueEnum;
use std::io;

/// Largest number of agents for which [`Placement::Auto`] keeps a run on one core when it
/// cannot measure ([`Placement::resolve`]: no probe, as for a run given one core). Measured on
/// an idle 2-core VM (`BENCHMARKS.md`, placement): one core is fastest at 6 agents, one core
/// and spreading tie at 12, and spreading wins from 24 on.
pub const AUTO_ONE_CORE_MAX_AGENTS: usize = 16;

/// The work of one process in one round besides its wake-up, in microseconds, for the round
/// cost model of [`auto_choice`]: the runtime's round at N = 6 under `one-core/batch` minus
/// the bare wake-ups of the same seven processes (`handoff`), per process (`BENCHMARKS.md`,
/// sections 1 and 2: (47.1 - 18.0) / 7).
pub const ROUND_WORK_US: f64 = 4.0;

/// Below this ratio of a cross-core to a same-core wake-up [`auto_choice`] leaves a run that
/// does not stay on one core to the scheduler rather than pinning it: a cheap cross-core
/// wake-up means that the other core is not idle but running other work, which a pinned
/// process cannot move away from (`BENCHMARKS.md`, placement).
pub const BUSY_CROSS_RATIO: f64 = 2.0;

/// The round cost the model of [`auto_choice`] predicts for `placement` (one-core or spread)
/// with `agents` agents, in microseconds, from the probe's two wake-up costs.
///
/// - one core: the `N + 1` processes of a round run one after the other, each with a same-core
///   wake-up and its work: `(N + 1) (same + work)`;
/// - spread: the processes alternate between two cores, so each core runs half of the chain,
///   and the far half starts and ends with a cross-core wake-up:
///   `2 cross + ceil((N + 1) / 2) (same + work)`.
///
/// `None` for the placements it does not model (the scheduler's, and `auto` itself).
pub fn predicted_round_us(
    placement: Placement,
    agents: usize,
    probe: &crate::probe::HandoffProbe,
) -> Option<f64> {
    let processes = (agents + 1) as f64;
    let per_process = probe.same_core_us + ROUND_WORK_US;
    match placement {
        Placement::OneCore => Some(processes * per_process),
        Placement::Spread => {
            Some(2.0 * probe.cross_core_us + (agents + 1).div_ceil(2) as f64 * per_process)
        }
        Placement::Scheduler | Placement::Auto => None,
    }
}

/// The placement [`Placement::Auto`] chooses for `agents` agents from a handoff probe: one core
/// where the model of [`predicted_round_us`] says it beats spreading; otherwise `spread` where
/// a cross-core wake-up costs at least [`BUSY_CROSS_RATIO`] same-core ones (an idle other core,
/// whose wake-ups the pinned chain pays once per round), and the scheduler where it costs less
/// (the cores are busy with other work).
pub fn auto_choice(agents: usize, probe: &crate::probe::HandoffProbe) -> Placement {
    let cost = |p| predicted_round_us(p, agents, probe).unwrap_or(f64::INFINITY);
    if cost(Placement::OneCore) <= cost(Placement::Spread) {
        Placement::OneCore
    } else if probe.cross_core_us >= BUSY_CROSS_RATIO * probe.same_core_us {
        Placement::Spread
    } else {
        Placement::Scheduler
    }
}

/// Which cores the processes of a run run on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, ValueEnum)]
pub enum Placement {
    /// Chosen at launch from a short handoff probe ([`crate::probe`], [`auto_choice`]);
    /// without one (a single core), [`Placement::resolve`].
    #[default]
    Auto,
    /// Every process of the run on the same core (the first of [`run_cpus`]): rounds cost
    /// only same-core context switches.
    OneCore,
    /// Process `k` of the run (coordinator first, then the agents in order) on core
    /// `k mod cores` of [`run_cpus`].
    Spread,
    /// No pinning: the kernel's scheduler places and migrates the processes.
    Scheduler,
}

impl Placement {
    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Auto => "auto",
            Self::OneCore => "one-core",
            Self::Spread => "spread",
            Self::Scheduler => "scheduler",
        }
    }

    /// The placement a run of `agents` agents gets without a probe: [`Placement::Auto`] is
    /// [`Placement::OneCore`] up to [`AUTO_ONE_CORE_MAX_AGENTS`] agents and
    /// [`Placement::Spread`] above; every other placement as it is. A launch with two cores or
    /// more uses [`Placement::resolve_probed`] instead.
    pub fn resolve(self, agents: usize) -> Placement {
        match self {
            Self::Auto if agents <= AUTO_ONE_CORE_MAX_AGENTS => Self::OneCore,
            Self::Auto => Self::Spread,
            other => other,
        }
    }

    /// The placement a run of `agents` agents gets given a handoff probe (`None`: no probe,
    /// [`Placement::resolve`]): [`Placement::Auto`] decided by [`auto_choice`].
    pub fn resolve_probed(
        self,
        agents: usize,
        probe: Option<&crate::probe::HandoffProbe>,
    ) -> Placement {
        match (self, probe) {
            (Self::Auto, Some(p)) => auto_choice(agents, p),
            (other, _) => other.resolve(agents),
        }
    }

    /// [`Placement::resolve`] for processes that each run several threads of their own (the
    /// zenoh transport's runtime): [`Placement::Auto`] leaves them to the scheduler, since
    /// pinning every thread of seven processes to one core serialises them. Measured: N = 6
    /// over zenoh, one core costs about 1.8x the scheduler's placement (BENCHMARKS.md, 7).
    pub fn resolve_multi_threaded(self, agents: usize) -> Placement {
        match self {
            Self::Auto => Self::Scheduler,
            other => other.resolve(agents),
        }
    }

    /// The core for process `slot` of a run (0 for the coordinator, `1 + index` for agent
    /// `index`) given the allowed cores, or `None` to leave it to the scheduler. Resolve
    /// [`Placement::Auto`] first ([`Placement::resolve`]); unresolved it places like
    /// [`Placement::OneCore`].
    pub fn cpu_for(self, allowed: &[usize], slot: usize) -> Option<usize> {
        if allowed.is_empty() {
            return None;
        }
        match self {
            Self::Auto | Self::OneCore => Some(allowed[0]),
            Self::Spread => Some(allowed[slot % allowed.len()]),
            Self::Scheduler => None,
        }
    }
}

impl std::fmt::Display for Placement {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, ValueEnum)]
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

/// The cores for a process that watches a run without taking part in its rounds (the
/// recorder): under [`Placement::OneCore`] the allowed cores other than the run's, so that it
/// keeps up without taking the run's core (the run's core when there is no other); under
/// every other placement all of them. `placement` must be resolved.
pub fn observer_cpus(placement: Placement, allowed: &[usize]) -> Vec<usize> {
    match placement {
        Placement::OneCore | Placement::Auto if allowed.len() > 1 => allowed[1..].to_vec(),
        _ => allowed.to_vec(),
    }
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
    #[test]
    fn auto_leaves_multi_threaded_processes_to_the_scheduler() {
        for n in [1, 6, 96] {
            assert_eq!(
                Placement::Auto.resolve_multi_threaded(n),
                Placement::Scheduler
            );
        }
        assert_eq!(Placement::Auto.resolve(6), Placement::OneCore);
        for p in [Placement::OneCore, Placement::Spread, Placement::Scheduler] {
            assert_eq!(p.resolve_multi_threaded(6), p);
        }
    }

    use super::*;
    use crate::probe::HandoffProbe;

    /// The probe of an idle 2-core VM (BENCHMARKS.md, section 2: a same-core hop of 2.6 us,
    /// a cross-core one of 33 us) and of a busy one (issue measurements: 8.7 and 10.6 us).
    const IDLE: HandoffProbe = HandoffProbe {
        same_core_us: 2.6,
        cross_core_us: 33.0,
    };
    const BUSY: HandoffProbe = HandoffProbe {
        same_core_us: 8.7,
        cross_core_us: 10.6,
    };

    #[test]
    fn the_cost_model_counts_the_chain_of_wake_ups() {
        let p = HandoffProbe {
            same_core_us: 1.0,
            cross_core_us: 10.0,
        };
        let per = 1.0 + ROUND_WORK_US;
        // Seven processes on one core: seven hops and seven pieces of work.
        assert_eq!(
            predicted_round_us(Placement::OneCore, 6, &p),
            Some(7.0 * per)
        );
        // Spread: two cross-core wake-ups, and four of the seven processes on the longer core.
        assert_eq!(
            predicted_round_us(Placement::Spread, 6, &p),
            Some(20.0 + 4.0 * per)
        );
        assert_eq!(predicted_round_us(Placement::Scheduler, 6, &p), None);
        assert_eq!(predicted_round_us(Placement::Auto, 6, &p), None);
    }

    #[test]
    fn auto_follows_the_probe() {
        // Idle: one core for small runs, spreading once the halves of a round pay for the
        // two cross-core wake-ups.
        assert_eq!(auto_choice(6, &IDLE), Placement::OneCore);
        assert_eq!(auto_choice(12, &IDLE), Placement::OneCore);
        assert_eq!(auto_choice(24, &IDLE), Placement::Spread);
        assert_eq!(auto_choice(96, &IDLE), Placement::Spread);
        // Busy: a dear same-core hop and a cheap cross-core one; pinning cannot dodge the
        // other work, the scheduler can.
        assert_eq!(auto_choice(6, &BUSY), Placement::Scheduler);
        assert_eq!(auto_choice(96, &BUSY), Placement::Scheduler);
        // Once one core loses, it loses for every larger run.
        for probe in [IDLE, BUSY] {
            let first_not_one_core = (1..200)
                .find(|&n| auto_choice(n, &probe) != Placement::OneCore)
                .unwrap();
            assert!((first_not_one_core..400).all(|n| auto_choice(n, &probe) != Placement::OneCore));
        }
        // The probe decides `auto` only.
        for p in [Placement::OneCore, Placement::Spread, Placement::Scheduler] {
            assert_eq!(p.resolve_probed(6, Some(&BUSY)), p);
        }
        assert_eq!(
            Placement::Auto.resolve_probed(6, Some(&BUSY)),
            Placement::Scheduler
        );
        assert_eq!(Placement::Auto.resolve_probed(6, None), Placement::OneCore);
        assert_eq!(Placement::Auto.resolve_probed(96, None), Placement::Spread);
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

    #[test]
    fn cores_are_assigned_per_placement() {
        let allowed = [0, 1];
        assert_eq!(Placement::OneCore.cpu_for(&allowed, 5), Some(0));
        assert_eq!(Placement::Spread.cpu_for(&allowed, 0), Some(0));
        assert_eq!(Placement::Spread.cpu_for(&allowed, 3), Some(1));
        assert_eq!(Placement::Scheduler.cpu_for(&allowed, 3), None);
        assert_eq!(Placement::OneCore.cpu_for(&[], 0), None);
        assert_eq!(Placement::Auto.resolve(6), Placement::OneCore);
        assert_eq!(Placement::Auto.resolve(96), Placement::Spread);
        assert_eq!(Placement::Scheduler.resolve(6), Placement::Scheduler);
        assert_eq!(observer_cpus(Placement::OneCore, &allowed), vec![1]);
        assert_eq!(observer_cpus(Placement::OneCore, &[3]), vec![3]);
        assert_eq!(observer_cpus(Placement::Spread, &allowed), vec![0, 1]);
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
