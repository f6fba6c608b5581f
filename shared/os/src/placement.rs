//! Placement of a run's processes on CPU cores.
//!
//! A lockstep round is a chain of wake-ups: the coordinator wakes every agent, every agent
//! wakes the coordinator. On a virtual machine a wake-up that crosses cores costs tens of
//! microseconds (an inter-processor interrupt and an idle exit), while switching between two
//! processes on one core costs a few. [`Placement`] chooses which cores the processes of a run
//! may use; `BENCHMARKS.md` has the measurements behind [`Placement::default`].
//!
//! The cores are taken from the affinity mask of the process that starts the run, so an outer
//! `taskset` still decides which cores a run may use at all ([`crate::sched::run_cpus`]);
//! [`crate::sched`] sets a process's cores and scheduling policy.

use crate::probe::HandoffProbe;
use std::str::FromStr;
use thiserror::Error;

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
    probe: &HandoffProbe,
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
pub fn auto_choice(agents: usize, probe: &HandoffProbe) -> Placement {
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Placement {
    /// Chosen at launch from a short handoff probe ([`crate::probe`], [`auto_choice`]);
    /// without one (a single core), [`Placement::resolve`].
    #[default]
    Auto,
    /// Every process of the run on the same core (the first of [`crate::sched::run_cpus`]): rounds cost
    /// only same-core context switches.
    OneCore,
    /// Process `k` of the run (coordinator first, then the agents in order) on core
    /// `k mod cores` of [`crate::sched::run_cpus`].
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
    pub fn resolve_probed(self, agents: usize, probe: Option<&HandoffProbe>) -> Placement {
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

/// A `--placement` or `--scheduling` value that is not one of the names.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("invalid {what} {given:?}: expected one of {}", expected.join(", "))]
pub struct NameError {
    /// What was given: `placement` or `scheduling`.
    pub what: &'static str,
    /// The rejected text.
    pub given: String,
    /// The names accepted.
    pub expected: &'static [&'static str],
}

impl Placement {
    /// Every placement, in the order of [`Placement::NAMES`].
    pub const ALL: [Placement; 4] = [
        Placement::Auto,
        Placement::OneCore,
        Placement::Spread,
        Placement::Scheduler,
    ];
    /// The names used on the command line.
    pub const NAMES: &'static [&'static str] = &["auto", "one-core", "spread", "scheduler"];
}

impl FromStr for Placement {
    type Err = NameError;

    fn from_str(s: &str) -> Result<Placement, NameError> {
        Placement::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| NameError {
                what: "placement",
                given: s.into(),
                expected: Placement::NAMES,
            })
    }
}

impl std::fmt::Display for Placement {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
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
    fn names_round_trip_and_others_are_refused() {
        for (p, name) in Placement::ALL.into_iter().zip(Placement::NAMES) {
            assert_eq!(p.name(), *name);
            assert_eq!(name.parse::<Placement>(), Ok(p));
        }
        let e = "one_core".parse::<Placement>().unwrap_err().to_string();
        assert!(
            e.contains("one_core") && e.contains("one-core, spread"),
            "{e}"
        );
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
}
