//! The processes of a run in any order: what each removes when it joins a run and when it
//! leaves, so that a run started by hand needs no launcher before or after it.
//!
//! - The coordinator, before it creates the services ([`prepare_for_coordinator`]), removes
//!   the stale resources of dead nodes, refuses a run in which another coordinator (or any
//!   node other than the run's agents) is alive, accepts live agent nodes (they wait for its
//!   services) and removes the run's leftover files only when nothing of the run can be
//!   starting.
//! - An agent, before it creates its node ([`remove_dead_nodes`]), removes the stale
//!   resources of dead nodes, so that it does not open the services of a crashed run.
//! - Every process, once its node is gone ([`LastOut`]), removes the run's files if no node
//!   of the run is left: it is the last to leave.
//!
//! # Who removes what, and the races
//!
//! iceoryx2 removes a node's files and its services' files when the node is dropped, and a
//! dead node's when someone calls `try_remove_stale_resources` on it (its own removal, safe
//! while other processes use the domain; every process of a run does it for the dead nodes it
//! lists). A coordinator or an agent about to create or open the services first waits until
//! no dead node is being removed by another process (`settled_census`): iceoryx2 lets one
//! process at a time remove a node, and the others would otherwise go on while a crashed
//! run's services still exist, and open them (an agent) or fail to create them (the
//! coordinator). What neither removes is the domain's management segment,
//! `dptco.<run>.…node.<version>.global_mgmt`, and the files of a process killed at an awkward
//! moment. Those are what the last process removes.
//!
//! *At least one last process.* Each process drops its node before it lists the run's
//! nodes, and sweeps only if the listing finds no live or unreadable node (it removes the
//! dead ones). Of processes that leave together, the one whose node went last lists after
//! every other node went, so it finds none and sweeps; several may sweep, which is harmless
//! (a file already removed is skipped). No process sweeps while another node of the run is
//! listed.
//!
//! *A process that starts meanwhile* (a restart with the same run id) is not listed until
//! its node is complete: iceoryx2 writes a node's files before its liveness token. So a sweep
//! removes:
//!
//! - the management segment, always. It holds only the domain's node counter, which iceoryx2
//!   reads once, when it makes a node's id, and combines with the process id and the creation
//!   time (`UniqueSystemId`). A starting process that opened the segment before the removal
//!   keeps its mapping; one that opens it after creates a new one; its node id is unique by
//!   process and time either way, and nothing else uses the segment.
//! - every other file of the run's prefix only if no other process names the run on its
//!   command line (`--run <id>`), and only the files listed *before* the node listing and
//!   that process scan. A listed file was made by a process that existed before the scan: if
//!   it is alive, the scan sees it and nothing else is removed; if it is gone, the file is a
//!   leftover. A process that starts after the scan makes its files after the list was taken,
//!   so none of them is removed. (Processes leaving together usually see each other in the
//!   scan; then only the segment goes, which is all a run that ended normally leaves.)
//!
//! The coordinator's start removes leftover files by the second rule, and only with no live
//! or unreadable node: it may not know whether a file belongs to a crashed run or to an agent
//! that is starting, and the management segment is harmless to leave.
//!
//! Programs that open a run's domain without `--run <id>` on their command line (the tests of
//! this crate, a foreign program) are protected by the node listing only, as in
//! [`crate::clean_dead_runs`].

use crate::cleanup::{census, leftover_files, remove_files, settled_census, CleanupReport};
use crate::error::IpcError;
use crate::names::{agent_node_name, run_prefix, SHM_DIR};
use crate::runs::other_processes_of;
use dptco_protocol::transport::RunConfig;
use iceoryx2::config::Config;
use std::path::{Path, PathBuf};

/// What [`prepare_for_coordinator`] found and removed.
#[derive(Debug, Default)]
pub(crate) struct Prepared {
    /// The agent nodes of the run that were alive: agents waiting for the services.
    pub(crate) waiting: Vec<String>,
    /// What was removed.
    pub(crate) removed: CleanupReport,
}

/// Makes run `cfg` (domain `config`) ready for its coordinator: removes the stale resources of
/// its dead nodes; fails with [`IpcError::RunInUse`], naming every live node, if a live node
/// is not one of the run's agents (another coordinator: a live run with this id); removes the
/// run's leftover files if no node of the run is left and no other process names the run
/// (see the module documentation). Live agent nodes are accepted: they wait for the services.
pub(crate) fn prepare_for_coordinator(
    cfg: &RunConfig,
    config: &Config,
) -> Result<Prepared, IpcError> {
    let run = cfg.run_id.as_str();
    // Listed first: only files that exist before the node listing and the process scan may go.
    let files = leftover_files(run);
    let census = settled_census(config, run)?;
    let agents: Vec<String> = (0..cfg.n_agents).map(agent_node_name).collect();
    let (waiting, others): (Vec<&String>, Vec<&String>) =
        census.alive.iter().partition(|name| agents.contains(name));
    if !others.is_empty() {
        return Err(IpcError::RunInUse {
            run: run.to_owned(),
            nodes: census.alive,
        });
    }
    let mut waiting: Vec<String> = waiting.into_iter().cloned().collect();
    waiting.sort();
    let mut prepared = Prepared {
        waiting,
        removed: CleanupReport {
            dead_nodes_removed: census.dead_removed,
            dead_nodes_failed: census.dead_failed + census.dead_busy,
            files_removed: Vec::new(),
        },
    };
    if census.alive.is_empty() && census.unknown == 0 && other_processes_of(run).is_empty() {
        remove_files(config, files, &mut prepared.removed)?;
    }
    Ok(prepared)
}

/// Removes the stale resources of the dead nodes of run `run` (domain `config`), as an agent
/// does before it opens the run's services: a crashed run's services, held only by dead
/// nodes, go with them, and the agent waits for the new coordinator's instead of opening
/// those. A failure is logged, not returned: the open that follows reports what matters.
pub(crate) fn remove_dead_nodes(config: &Config, run: &str) {
    match settled_census(config, run) {
        Ok(census) if census.dead_removed + census.dead_failed + census.dead_busy > 0 => {
            tracing::debug!(
                run,
                removed = census.dead_removed,
                failed = census.dead_failed + census.dead_busy,
                "removed the stale resources of dead nodes of the run"
            )
        }
        Ok(_) => {}
        Err(e) => tracing::debug!(run, "cannot list the run's nodes: {e}"),
    }
}

/// Removes the run's files when this process is the last of the run to leave. Declare it as
/// the last field of a link, after its node: fields drop in order, so the node is gone when
/// this drops (see the module documentation for why that makes the check sound).
pub(crate) struct LastOut {
    run: String,
    config: Config,
}

impl LastOut {
    /// The sweep of run `run`, whose domain is `config`.
    pub(crate) fn new(run: &str, config: &Config) -> Self {
        LastOut {
            run: run.to_owned(),
            config: config.clone(),
        }
    }

    /// Removes the run's files if no node of it is left; returns what it removed.
    fn sweep(&self) -> Result<CleanupReport, IpcError> {
        let run = self.run.as_str();
        let files = leftover_files(run);
        let census = census(&self.config, run)?;
        let mut report = CleanupReport {
            dead_nodes_removed: census.dead_removed,
            dead_nodes_failed: census.dead_failed + census.dead_busy,
            files_removed: Vec::new(),
        };
        if !census.alive.is_empty() || census.unknown > 0 {
            return Ok(report);
        }
        let files: Vec<PathBuf> = if other_processes_of(run).is_empty() {
            files
        } else {
            let suffix = self.config.global.node.global_mgmt_suffix;
            let suffix = suffix.to_string();
            files
                .into_iter()
                .filter(|path| is_management_segment(path, run, &suffix))
                .collect()
        };
        remove_files(&self.config, files, &mut report)?;
        Ok(report)
    }
}

impl Drop for LastOut {
    fn drop(&mut self) {
        match self.sweep() {
            Ok(report) if !report.files_removed.is_empty() => tracing::debug!(
                run = %self.run,
                files = report.files_removed.len(),
                "the last process of the run removed its files"
            ),
            Ok(_) => {}
            Err(e) => tracing::warn!(run = %self.run, "cannot remove the run's files: {e}"),
        }
    }
}

/// Whether `path` is the management segment of run `run`'s domain: in the shared-memory
/// directory, with the run's prefix and iceoryx2's suffix `suffix`.
fn is_management_segment(path: &Path, run: &str, suffix: &str) -> bool {
    let in_shm = path.parent() == Some(Path::new(SHM_DIR));
    let name = path.file_name().map(|n| n.to_string_lossy());
    in_shm && name.is_some_and(|name| name.starts_with(&run_prefix(run)) && name.ends_with(suffix))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::names::iceoryx_config;
    use crate::services::create_node;
    use crate::tests::{deadline, ring, unique_run_id};
    use crate::wait::{liveness_of, Liveness};
    use crate::{AgentLink, CoordinatorLink};
    use dptco_protocol::transport::{AgentPort, Command, CoordinatorPort};
    use dptco_wire::message::Done;
    use dptco_wire::tag::Tag;
    use std::time::Duration;

    /// Whether `cond` holds within 20 s, checked every 10 ms.
    fn eventually(mut cond: impl FnMut() -> bool) -> bool {
        let end = deadline(20);
        while std::time::Instant::now() < end {
            if cond() {
                return true;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        cond()
    }

    /// Agents started before the coordinator wait for its services; the coordinator accepts
    /// their live nodes and the rounds go through. Nobody cleans up afterwards: the last link
    /// to leave removed every file of the run.
    #[test]
    fn agents_started_before_the_coordinator_join_it_and_the_last_out_leaves_nothing() {
        const N: usize = 3;
        const ROUNDS: u64 = 5;
        let cfg = ring(unique_run_id("first"), N, 1);
        let agents: Vec<_> = (0..N)
            .map(|i| {
                let cfg = cfg.clone();
                std::thread::spawn(move || -> Result<u64, IpcError> {
                    let mut link = AgentLink::open(&cfg, i, deadline(20))?;
                    link.publish_estimate(Tag::START, &[i as f64])?;
                    link.announce_ready()?;
                    let mut nb = vec![Vec::new(); 2];
                    let mut rounds = 0;
                    while let Command::Round { tick, stage } = link.wait_tick(deadline(20))? {
                        let tag = Tag::new(tick.k, stage);
                        link.read_neighbours(tag, &mut nb)?;
                        link.publish_estimate(tag.next(1), &[i as f64])?;
                        link.report_done(tag, Done::STATUS_OK, 0.0)?;
                        rounds += 1;
                    }
                    Ok(rounds)
                })
            })
            .collect();
        let config = iceoryx_config(&cfg.run_id).unwrap();
        let names: Vec<String> = (0..N).map(agent_node_name).collect();
        assert!(
            eventually(|| liveness_of(&config, &cfg.run_id, &names)
                .is_ok_and(|states| states.iter().all(|s| *s == Liveness::Alive))),
            "the agents' nodes are listed while they wait for the services"
        );
        let mut coordinator = CoordinatorLink::create(&cfg).unwrap();
        coordinator.wait_all_ready(deadline(20)).unwrap();
        for k in 0..ROUNDS {
            let tick = dptco_engine::clock::Tick {
                k,
                ..Default::default()
            };
            coordinator.broadcast(&tick, 0).unwrap();
            coordinator
                .wait_round(Tag::new(k, 0), deadline(20))
                .unwrap();
        }
        coordinator.stop().unwrap();
        for agent in agents {
            assert_eq!(agent.join().unwrap().unwrap(), ROUNDS);
        }
        assert!(
            !leftover_files(&cfg.run_id).is_empty(),
            "the coordinator's node"
        );
        drop(coordinator);
        assert_eq!(leftover_files(&cfg.run_id), Vec::<PathBuf>::new());
    }

    /// A coordinator is refused while another coordinator of the run lives, or a node that is
    /// not one of the run's agents, naming it; the run's files stay while a node lives and go
    /// with the last one.
    #[test]
    fn a_second_coordinator_or_a_foreign_node_is_refused_naming_it() {
        let cfg = ring(unique_run_id("second"), 3, 1);
        let config = iceoryx_config(&cfg.run_id).unwrap();
        let first = CoordinatorLink::create(&cfg).unwrap();
        match CoordinatorLink::create(&cfg) {
            Err(IpcError::RunInUse { nodes, .. }) => assert_eq!(nodes, ["coordinator"]),
            other => panic!("a second coordinator must be refused: {other:?}"),
        }
        drop(first);
        assert_eq!(leftover_files(&cfg.run_id), Vec::<PathBuf>::new());
        // Agents 0 to 2 belong to the run; agent 3 does not.
        let foreign = create_node(&config, &agent_node_name(3)).unwrap();
        let err = CoordinatorLink::create(&cfg).unwrap_err();
        assert!(
            err.to_string()
                .ends_with("is still in use by live iceoryx2 nodes [\"agent-3\"]"),
            "{err}"
        );
        assert!(
            !leftover_files(&cfg.run_id).is_empty(),
            "the foreign node's"
        );
        drop(foreign);
        // A node without a link leaves the management segment; the next coordinator, alone,
        // takes the run and is the last out.
        drop(CoordinatorLink::create(&cfg).unwrap());
        assert_eq!(leftover_files(&cfg.run_id), Vec::<PathBuf>::new());
    }

    /// A leftover file of the run (a crash's) is removed when the coordinator starts with
    /// nothing of the run alive, and kept while an agent waits: it may be that agent's.
    #[test]
    fn leftovers_are_removed_at_start_only_when_nothing_of_the_run_lives() {
        let cfg = ring(unique_run_id("left"), 3, 1);
        let config = iceoryx_config(&cfg.run_id).unwrap();
        let stale =
            Path::new(SHM_DIR).join(format!("{}stale_global_mgmt", run_prefix(&cfg.run_id)));
        std::fs::write(&stale, b"left by a crash").unwrap();
        let waiting = create_node(&config, &agent_node_name(1)).unwrap();
        let coordinator = CoordinatorLink::create(&cfg).unwrap();
        assert!(stale.exists(), "kept while an agent of the run lives");
        drop((waiting, coordinator));
        // The coordinator's link left last and removed the files that existed before it looked.
        assert!(!stale.exists());
        std::fs::write(&stale, b"left by a crash").unwrap();
        let coordinator = CoordinatorLink::create(&cfg).unwrap();
        assert!(
            !stale.exists(),
            "removed at a start with nothing of the run alive"
        );
        drop(coordinator);
        assert_eq!(leftover_files(&cfg.run_id), Vec::<PathBuf>::new());
    }

    #[test]
    fn the_management_segment_is_told_by_its_directory_prefix_and_suffix() {
        let segment = Path::new(
            "/dev/shm/dptco.r1.9204dd183d1c4d8e1ff592a30766ffa6765aa8b5_node.0_10_0.global_mgmt",
        );
        assert!(is_management_segment(segment, "r1", ".global_mgmt"));
        assert!(!is_management_segment(segment, "r2", ".global_mgmt"));
        assert!(!is_management_segment(
            Path::new("/dev/shm/dptco.r1.abc.dynamic"),
            "r1",
            ".global_mgmt"
        ));
        assert!(!is_management_segment(
            Path::new("/tmp/iceoryx2/dptco.r1.x.global_mgmt"),
            "r1",
            ".global_mgmt"
        ));
    }
}
