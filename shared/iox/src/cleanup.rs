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

/// Removes everything a run left behind: first the stale resources of its dead nodes
/// (`Node::list` + `DeadNodeView::try_remove_stale_resources`), then every remaining file of
/// the run's prefix in the shared-memory directory and the iceoryx2 directories. Refuses with
/// [`IpcError::RunInUse`] while any node of the run is alive. Safe to call when nothing is left.
pub fn cleanup_run(run_id: &str) -> Result<CleanupReport, IpcError> {
    let config = iceoryx_config(run_id)?;
    let mut report = CleanupReport::default();
    let mut alive = Vec::new();
    let mut dead = Vec::new();
    list_nodes(&config, run_id, |state| match state {
        NodeState::Alive(view) => alive.push(
            view.details()
                .as_ref()
                .map(|d| d.name().as_str().to_owned())
                .unwrap_or_else(|| view.id().value().to_string()),
        ),
        NodeState::Dead(view) => dead.push(view),
        NodeState::Inaccessible(id) | NodeState::Undefined(id) => {
            tracing::debug!(run_id, "node {} of the run is not accessible", id.value());
        }
    })?;
    for view in dead {
        match view.try_remove_stale_resources() {
            Ok(()) => report.dead_nodes_removed += 1,
            // Another process (a surviving peer of the dead node) removed them first.
            Err(NodeCleanupFailure::ResourcesAlreadyCleanedUp) => {
                tracing::debug!(run_id, "a dead node's resources were already removed");
            }
            Err(e) => {
                tracing::warn!(run_id, "stale resources of a dead node not removed: {e:?}");
                report.dead_nodes_failed += 1;
            }
        }
    }
    if !alive.is_empty() {
        return Err(IpcError::RunInUse {
            run: run_id.to_owned(),
            nodes: alive,
        });
    }
    let node_dir = path_of(&config.global.node_dir());
    for path in leftover_files(run_id) {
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
    Ok(report)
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
