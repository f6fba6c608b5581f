//! Cleanup: what a run leaves behind and how it is removed. Ports, services and nodes are
//! released on drop, but iceoryx2 keeps a per-domain management segment after the last process
//! exits, and a killed process leaves its resources behind until someone removes them.

use crate::error::IpcError;
use crate::names::{iceoryx_config, run_prefix, SHM_DIR};
use crate::wait::list_nodes;
use iceoryx2::config::Config;
use iceoryx2::node::{NodeCleanupFailure, NodeView};
use iceoryx2::prelude::*;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// What [`cleanup_run`] removed.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CleanupReport {
    /// Dead nodes of the run whose stale resources were removed.
    pub dead_nodes_removed: usize,
    /// Dead nodes whose stale resources could not be removed.
    pub dead_nodes_failed: usize,
    /// Leftover files and directories of the run that were deleted.
    pub files_removed: Vec<PathBuf>,
}

/// How long [`settled_census`] waits at most for other processes to finish removing dead
/// nodes.
pub(crate) const SETTLE_LIMIT: Duration = Duration::from_secs(2);

/// The pause between two listings of [`settled_census`].
const SETTLE_PAUSE: Duration = Duration::from_millis(10);

/// The nodes of a run as one listing found them, after the stale resources of its dead nodes
/// were removed.
#[derive(Debug, Default)]
pub(crate) struct Census {
    /// Names of the live nodes (a node whose details cannot be read, by its id).
    pub(crate) alive: Vec<String>,
    /// Nodes whose state cannot be read: another user's, or one being created or removed.
    pub(crate) unknown: usize,
    /// Dead nodes whose stale resources were removed (here or, just before, by another
    /// process).
    pub(crate) dead_removed: usize,
    /// Dead nodes whose stale resources another process is removing right now.
    pub(crate) dead_busy: usize,
    /// Dead nodes whose stale resources could not be removed.
    pub(crate) dead_failed: usize,
}

/// Lists the nodes of run `run_id` (domain `config`) and removes the stale resources of the
/// dead ones (`DeadNodeView::try_remove_stale_resources`, iceoryx2's own removal, safe while
/// other processes use the domain; one process at a time removes a given node).
pub(crate) fn census(config: &Config, run_id: &str) -> Result<Census, IpcError> {
    let mut census = Census::default();
    let mut dead = Vec::new();
    list_nodes(config, run_id, |state| match state {
        NodeState::Alive(view) => census.alive.push(
            view.details()
                .as_ref()
                .map(|d| d.name().as_str().to_owned())
                .unwrap_or_else(|| view.id().value().to_string()),
        ),
        NodeState::Dead(view) => dead.push(view),
        NodeState::Inaccessible(id) | NodeState::Undefined(id) => {
            tracing::debug!(run_id, "node {} of the run is not accessible", id.value());
            census.unknown += 1;
        }
    })?;
    for view in dead {
        match view.try_remove_stale_resources() {
            Ok(()) | Err(NodeCleanupFailure::ResourcesAlreadyCleanedUp) => census.dead_removed += 1,
            Err(NodeCleanupFailure::AnotherInstanceIsCleaningUpTheNode) => census.dead_busy += 1,
            Err(e) => {
                tracing::warn!(run_id, "stale resources of a dead node not removed: {e:?}");
                census.dead_failed += 1;
            }
        }
    }
    Ok(census)
}

/// [`census`], listed again while another process is removing a dead node (at most
/// [`SETTLE_LIMIT`]): once it returns, every dead node it could list has been removed with
/// the services only dead nodes held, by this process or another, or failed to be. A process
/// about to create or open the run's services needs that, or it may find a crashed run's
/// service still there.
pub(crate) fn settled_census(config: &Config, run_id: &str) -> Result<Census, IpcError> {
    let until = Instant::now() + SETTLE_LIMIT;
    let mut removed = 0;
    loop {
        let mut census = census(config, run_id)?;
        removed += census.dead_removed;
        if census.dead_busy == 0 || Instant::now() >= until {
            census.dead_removed = removed;
            return Ok(census);
        }
        std::thread::sleep(SETTLE_PAUSE);
    }
}

/// Removes everything a run left behind: first the stale resources of its dead nodes
/// ([`settled_census`]), then every remaining file of the run's prefix in the shared-memory directory
/// and the iceoryx2 directories. Refuses with [`IpcError::RunInUse`] while any node of the run
/// is alive. Safe to call when nothing is left; call it only when no process of the run is
/// starting either (a launcher does, before it starts them and after they all exited).
pub fn cleanup_run(run_id: &str) -> Result<CleanupReport, IpcError> {
    let config = iceoryx_config(run_id)?;
    let census = settled_census(&config, run_id)?;
    if !census.alive.is_empty() {
        return Err(IpcError::RunInUse {
            run: run_id.to_owned(),
            nodes: census.alive,
        });
    }
    let mut report = CleanupReport {
        dead_nodes_removed: census.dead_removed,
        dead_nodes_failed: census.dead_failed + census.dead_busy,
        files_removed: Vec::new(),
    };
    remove_files(&config, leftover_files(run_id), &mut report)?;
    Ok(report)
}

/// Removes `files` of the run whose domain is `config` (a file already gone is skipped), and
/// each node directory of iceoryx2 that this leaves empty; records what it removed in
/// `report`.
pub(crate) fn remove_files(
    config: &Config,
    files: Vec<PathBuf>,
    report: &mut CleanupReport,
) -> Result<(), IpcError> {
    let node_dir = path_of(&config.global.node_dir());
    for path in files {
        match std::fs::remove_file(&path) {
            Ok(()) => report.files_removed.push(path.clone()),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => (),
            Err(cause) => return Err(IpcError::Remove { path, cause }),
        }
        // A node directory holds only files of its node, hence of this run.
        if let Some(dir) = path.parent() {
            if dir.parent() == Some(node_dir.as_path()) && std::fs::remove_dir(dir).is_ok() {
                report.files_removed.push(dir.to_path_buf());
            }
        }
    }
    Ok(())
}

/// Files of the run's prefix that exist in the shared-memory directory and in the iceoryx2
/// directories. Empty for an invalid run id.
pub fn leftover_files(run_id: &str) -> Vec<PathBuf> {
    let Ok(config) = iceoryx_config(run_id) else {
        return Vec::new();
    };
    let prefix = run_prefix(run_id);
    let mut found = Vec::new();
    for (dir, depth) in search_dirs(&config) {
        collect_prefixed(&dir, &prefix, depth, &mut found);
    }
    found.sort();
    found
}

/// Where a run's files are, with how many levels of subdirectories to search: the
/// shared-memory directory itself, and iceoryx2's root directory with its `nodes/<id>/` and
/// `services/` subdirectories. The same for every run (only the file prefix differs).
pub(crate) fn search_dirs(config: &Config) -> [(PathBuf, usize); 2] {
    [
        (PathBuf::from(SHM_DIR), 0),
        (path_of(config.global.root_path()), 2),
    ]
}

/// A path of iceoryx2's configuration as a file-system path.
fn path_of(path: &iceoryx2::prelude::Path) -> PathBuf {
    PathBuf::from(String::from_utf8_lossy(path.as_bytes()).into_owned())
}

/// Adds the non-directory entries of `dir` whose name starts with `prefix`, descending into
/// subdirectories up to `depth` levels.
pub(crate) fn collect_prefixed(dir: &Path, prefix: &str, depth: usize, found: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let is_dir = entry.file_type().map(|t| t.is_dir()).unwrap_or(false);
        if is_dir {
            if depth > 0 {
                collect_prefixed(&path, prefix, depth - 1, found);
            }
        } else if entry.file_name().to_string_lossy().starts_with(prefix) {
            found.push(path);
        }
    }
}
