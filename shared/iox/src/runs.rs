//! Every dptco run that has files on this machine ([`runs_with_files`]), and the removal of
//! the leftovers of those whose processes are all gone ([`clean_dead_runs`]).
//!
//! A launcher killed with SIGKILL cleans nothing: its processes exit, but iceoryx2's
//! management segment of the run's domain (and whatever a killed process held) stays until
//! a start with the same run id removes it. With fresh run ids such files pile up, so the
//! launcher and `coordinator clean` remove the leftovers of every dead run.
//!
//! A run counts as live, and none of its files is touched, while any of these holds:
//!
//! - a node of the run is alive, or its state cannot be read (another user's node, or a
//!   node half created or half removed: it may belong to a process that is starting);
//! - a process other than this one has `--run <id>` on its command line (a launcher,
//!   coordinator, agent or recorder of the run). This covers a process that has not yet
//!   created its node: iceoryx2 writes a node's details before its liveness token, and in
//!   between the node is not listed at all.
//!
//! Every other run is handed to [`cleanup_run`], which lists the nodes once more and refuses a
//! run that gained a live node since.

use crate::cleanup::{cleanup_run, collect_prefixed, search_dirs, CleanupReport};
use crate::error::IpcError;
use crate::names::{iceoryx_config, FILE_PREFIX};
use crate::wait::list_nodes;
use dptco_protocol::transport::validate_run_id;
use iceoryx2::node::{NodeState, NodeView};
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// A run that was cleaned: its id and what [`cleanup_run`] removed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CleanedRun {
    /// The run id.
    pub run: String,
    /// The files, directories and dead nodes removed.
    pub removed: CleanupReport,
}

/// A run that was left alone because it may be in use.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LiveRun {
    /// The run id.
    pub run: String,
    /// Its live nodes by name, and nodes whose state cannot be read as `node <id> (state
    /// unknown)`.
    pub nodes: Vec<String>,
    /// Processes whose command line names the run.
    pub processes: Vec<u32>,
}

impl std::fmt::Display for LiveRun {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "run {} is in use", self.run)?;
        if !self.nodes.is_empty() {
            write!(f, " by iceoryx2 nodes {:?}", self.nodes)?;
        }
        if !self.processes.is_empty() {
            let and = if self.nodes.is_empty() { "" } else { " and" };
            write!(f, "{and} by processes {:?}", self.processes)?;
        }
        Ok(())
    }
}

/// What [`clean_dead_runs`] did, run by run.
#[derive(Debug, Default)]
pub struct DeadRunsReport {
    /// Dead runs whose leftovers were removed (runs in which nothing was left to remove are
    /// not listed).
    pub cleaned: Vec<CleanedRun>,
    /// Runs left alone because they may be in use.
    pub live: Vec<LiveRun>,
    /// Runs whose cleanup failed, with the reason.
    pub failed: Vec<(String, IpcError)>,
}

impl DeadRunsReport {
    /// Whether nothing was removed.
    pub fn removed_nothing(&self) -> bool {
        self.cleaned.is_empty()
    }
}

/// The ids of every run with at least one file in the shared-memory directory or in
/// iceoryx2's directories (where [`crate::leftover_files`] looks), sorted.
pub fn runs_with_files() -> Vec<String> {
    let Ok(config) = iceoryx_config("any") else {
        return Vec::new();
    };
    let mut found = Vec::new();
    for (dir, depth) in search_dirs(&config) {
        collect_prefixed(&dir, FILE_PREFIX, depth, &mut found);
    }
    let runs: BTreeSet<String> = found
        .iter()
        .filter_map(|path| path.file_name()?.to_str())
        .filter_map(run_of_file_name)
        .map(str::to_owned)
        .collect();
    runs.into_iter().collect()
}

/// Removes the leftovers of every run with files ([`runs_with_files`]) whose processes are all
/// gone, and never touches a run that may be live (see the module documentation).
pub fn clean_dead_runs() -> DeadRunsReport {
    clean_if_dead(&runs_with_files())
}

/// [`clean_dead_runs`] for the given runs only.
pub(crate) fn clean_if_dead(runs: &[String]) -> DeadRunsReport {
    let mut report = DeadRunsReport::default();
    let processes = processes_by_run(Path::new("/proc"), std::process::id());
    for run in runs {
        let nodes = match nodes_in_use(run) {
            Ok(nodes) => nodes,
            Err(e) => {
                report.failed.push((run.clone(), e));
                continue;
            }
        };
        let pids = processes.get(run).cloned().unwrap_or_default();
        if !nodes.is_empty() || !pids.is_empty() {
            report.live.push(LiveRun {
                run: run.clone(),
                nodes,
                processes: pids,
            });
            continue;
        }
        match cleanup_run(run) {
            Ok(removed) => {
                if !removed.files_removed.is_empty() || removed.dead_nodes_removed > 0 {
                    report.cleaned.push(CleanedRun {
                        run: run.clone(),
                        removed,
                    });
                }
            }
            // A node appeared since the check above: the run has just started.
            Err(IpcError::RunInUse { nodes, .. }) => report.live.push(LiveRun {
                run: run.clone(),
                nodes,
                processes: Vec::new(),
            }),
            Err(e) => report.failed.push((run.clone(), e)),
        }
    }
    report
}

/// The run id in a file name `dptco.<run>.<rest>`, if it is a valid one.
pub(crate) fn run_of_file_name(name: &str) -> Option<&str> {
    let (run, _) = name.strip_prefix(FILE_PREFIX)?.split_once('.')?;
    validate_run_id(run).ok().map(|()| run)
}

/// Names of the run's nodes that are alive or whose state cannot be read.
fn nodes_in_use(run: &str) -> Result<Vec<String>, IpcError> {
    let config = iceoryx_config(run)?;
    let mut in_use = Vec::new();
    list_nodes(&config, run, |state| match state {
        NodeState::Alive(view) => in_use.push(
            view.details()
                .as_ref()
                .map(|d| d.name().as_str().to_owned())
                .unwrap_or_else(|| format!("node {}", view.id().value())),
        ),
        NodeState::Inaccessible(id) | NodeState::Undefined(id) => {
            in_use.push(format!("node {} (state unknown)", id.value()));
        }
        NodeState::Dead(_) => {}
    })?;
    Ok(in_use)
}

/// The processes other than this one whose command line names run `run` (`--run <id>`).
pub(crate) fn other_processes_of(run: &str) -> Vec<u32> {
    processes_by_run(Path::new("/proc"), std::process::id())
        .remove(run)
        .unwrap_or_default()
}

/// For each run id named on a command line (`--run <id>` or `--run=<id>`), the processes
/// under `proc_dir` whose command line names it, except process `me`.
fn processes_by_run(proc_dir: &Path, me: u32) -> BTreeMap<String, Vec<u32>> {
    let mut by_run: BTreeMap<String, Vec<u32>> = BTreeMap::new();
    let Ok(entries) = std::fs::read_dir(proc_dir) else {
        return by_run;
    };
    for entry in entries.flatten() {
        let Some(pid) = entry
            .file_name()
            .to_str()
            .and_then(|n| n.parse::<u32>().ok())
        else {
            continue;
        };
        if pid == me {
            continue;
        }
        // A zombie's command line is empty; a process that is gone cannot be read.
        let Ok(raw) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<String> = raw
            .split(|&b| b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        for run in runs_named(&args) {
            let pids = by_run.entry(run.to_owned()).or_default();
            if !pids.contains(&pid) {
                pids.push(pid);
            }
        }
    }
    by_run
}

/// The run ids a command line names with `--run <id>` or `--run=<id>`.
fn runs_named(args: &[String]) -> Vec<&str> {
    let mut runs = Vec::new();
    for (i, arg) in args.iter().enumerate() {
        if arg == "--run" {
            if let Some(next) = args.get(i + 1) {
                runs.push(next.as_str());
            }
        } else if let Some(run) = arg.strip_prefix("--run=") {
            runs.push(run);
        }
    }
    runs
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::leftover_files;
    use crate::services::create_node;
    use crate::tests::unique_run_id;
    use crate::SHM_DIR;

    #[test]
    fn run_ids_are_read_from_file_names() {
        assert_eq!(
            run_of_file_name("dptco.r1-a_B.9204dd_node.0_10_0.global_mgmt"),
            Some("r1-a_B")
        );
        assert_eq!(run_of_file_name("dptco.x.node.details"), Some("x"));
        for other in [
            "iox2_abc.data",
            "dptco.",
            "dptco.nodot",
            "dptco..empty",
            "dptco.bad id.x",
            "xdptco.r1.data",
        ] {
            assert_eq!(run_of_file_name(other), None, "{other}");
        }
    }

    #[test]
    fn command_lines_name_runs_with_either_flag_form() {
        let args = |s: &str| s.split(' ').map(str::to_owned).collect::<Vec<_>>();
        assert_eq!(
            runs_named(&args("agent --scenario s --id 3 --run r7 --out o")),
            ["r7"]
        );
        assert_eq!(runs_named(&args("coordinator run --run=r8")), ["r8"]);
        assert!(runs_named(&args("coordinator launch --out o --run")).is_empty());
        assert!(runs_named(&args("cat --running r9")).is_empty());
    }

    #[test]
    fn this_process_is_never_counted_as_a_process_of_a_run() {
        let me = std::process::id();
        let all = processes_by_run(Path::new("/proc"), me);
        assert!(all.values().all(|pids| !pids.contains(&me)), "{all:?}");
    }

    /// A dead run (a file of its prefix and no node) is removed; a run with a live node of
    /// this process is left, with every file in place, and reported with the node's name.
    #[test]
    fn dead_runs_are_removed_and_live_ones_are_left_untouched() {
        let dead = unique_run_id("dead");
        let live = unique_run_id("live");
        let stale = Path::new(SHM_DIR).join(format!("dptco.{dead}.stale_global_mgmt"));
        std::fs::write(&stale, b"left by a crash").unwrap();
        let config = iceoryx_config(&live).unwrap();
        let node = create_node(&config, "coordinator").unwrap();
        let live_files = leftover_files(&live);
        assert!(!live_files.is_empty(), "a node has files");

        let listed = runs_with_files();
        assert!(
            listed.contains(&dead) && listed.contains(&live),
            "{listed:?}"
        );

        let report = clean_if_dead(&[dead.clone(), live.clone()]);
        assert!(report.failed.is_empty(), "{:?}", report.failed);
        assert_eq!(report.cleaned.len(), 1, "{report:?}");
        assert_eq!(report.cleaned[0].run, dead);
        assert_eq!(report.cleaned[0].removed.files_removed, vec![stale.clone()]);
        assert!(!stale.exists());
        assert!(leftover_files(&dead).is_empty());
        assert_eq!(report.live.len(), 1, "{report:?}");
        assert_eq!(report.live[0].run, live);
        assert_eq!(report.live[0].nodes, vec!["coordinator".to_owned()]);
        assert!(report.live[0]
            .to_string()
            .contains("in use by iceoryx2 nodes"));
        assert_eq!(leftover_files(&live), live_files, "a live run's files");

        drop(node);
        cleanup_run(&live).unwrap();
        assert!(leftover_files(&live).is_empty());
        assert!(
            clean_if_dead(&[dead]).removed_nothing(),
            "nothing left to remove"
        );
    }
}
