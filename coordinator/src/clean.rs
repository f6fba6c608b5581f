//! `coordinator clean`: remove what dead dptco runs left in shared memory and in iceoryx2's
//! directories (`dptco_iox::clean_dead_runs`), and say what was removed. `launch` runs the
//! same clean before it creates its run ([`before_launch`]) and logs it. A run that may be
//! live (a live node, or a process with `--run <id>`) is never touched.

use anyhow::{bail, Result};
use dptco_iox::{CleanedRun, DeadRunsReport};

/// `coordinator clean`: one line per removed file and per cleaned run, one per run left
/// because it is live, or a line saying there was nothing to remove. Fails (exit code 1) if
/// a dead run could not be cleaned.
pub fn run() -> Result<()> {
    let report = dptco_iox::clean_dead_runs();
    for line in lines(&report) {
        println!("{line}");
    }
    if let Some((run, _)) = report.failed.first() {
        bail!(
            "could not clean {} dead run(s), the first {run}",
            report.failed.len()
        );
    }
    Ok(())
}

/// The clean that `launch` runs at start: logs each dead run it cleaned (and each run it left
/// because it is live, at debug level); a failure is a warning, not a reason to refuse the
/// launch.
pub fn before_launch() {
    let report = dptco_iox::clean_dead_runs();
    for cleaned in &report.cleaned {
        tracing::info!(
            run = %cleaned.run,
            files = cleaned.removed.files_removed.len(),
            dead_nodes = cleaned.removed.dead_nodes_removed,
            "removed the leftovers of a dead run"
        );
    }
    for live in &report.live {
        tracing::debug!("left {live}");
    }
    for (run, e) in &report.failed {
        tracing::warn!(run = %run, "cannot remove the leftovers of a dead run: {e}");
    }
}

/// What `coordinator clean` prints for a report.
fn lines(report: &DeadRunsReport) -> Vec<String> {
    let mut out = Vec::new();
    for cleaned in &report.cleaned {
        out.extend(cleaned_lines(cleaned));
    }
    for live in &report.live {
        out.push(format!("left {live}"));
    }
    for (run, e) in &report.failed {
        out.push(format!("could not clean dead run {run}: {e}"));
    }
    if report.removed_nothing() {
        out.push(
            "nothing to remove: no dead dptco run has files in /dev/shm or iceoryx2's directories"
                .to_owned(),
        );
    }
    out
}

/// One line per file or directory removed, then the run's line.
fn cleaned_lines(cleaned: &CleanedRun) -> Vec<String> {
    let removed = &cleaned.removed;
    let mut out: Vec<String> = removed
        .files_removed
        .iter()
        .map(|path| format!("removed {}", path.display()))
        .collect();
    let mut run = format!(
        "removed dead run {}: {}",
        cleaned.run,
        count(removed.files_removed.len(), "file")
    );
    if removed.dead_nodes_removed > 0 {
        run += &format!(
            ", and the stale resources of {}",
            count(removed.dead_nodes_removed, "dead iceoryx2 node")
        );
    }
    if removed.dead_nodes_failed > 0 {
        run += &format!(
            " ({} could not be removed)",
            count(removed.dead_nodes_failed, "dead node")
        );
    }
    out.push(run);
    out
}

/// `n thing` or `n things`.
fn count(n: usize, thing: &str) -> String {
    if n == 1 {
        format!("1 {thing}")
    } else {
        format!("{n} {thing}s")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dptco_iox::{CleanupReport, LiveRun};
    use std::path::PathBuf;

    #[test]
    fn each_removed_file_and_run_has_a_line_and_live_runs_are_named() {
        let report = DeadRunsReport {
            cleaned: vec![CleanedRun {
                run: "r1".into(),
                removed: CleanupReport {
                    dead_nodes_removed: 2,
                    dead_nodes_failed: 0,
                    files_removed: vec![PathBuf::from("/dev/shm/dptco.r1.x_global_mgmt")],
                },
            }],
            live: vec![LiveRun {
                run: "r2".into(),
                nodes: vec!["coordinator".into()],
                processes: vec![42],
            }],
            failed: Vec::new(),
        };
        assert_eq!(
            lines(&report),
            [
                "removed /dev/shm/dptco.r1.x_global_mgmt",
                "removed dead run r1: 1 file, and the stale resources of 2 dead iceoryx2 nodes",
                "left run r2 is in use by iceoryx2 nodes [\"coordinator\"] and by processes [42]",
            ]
        );
        let nothing = DeadRunsReport::default();
        assert_eq!(lines(&nothing).len(), 1);
        assert!(lines(&nothing)[0].starts_with("nothing to remove"));
    }
}
