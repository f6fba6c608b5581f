//! Claiming the output directory before a command writes anything into it
//! (`dptco_formats::outdir`): a new run (`launch`, `simulate`) refuses a directory in use and
//! the results of an earlier run unless `--force` is given; the run's own processes
//! (`coordinator run`, `record`) join their run's claim; the tools that read a finished run
//! (`summarize`, `report`) claim an existing directory, so that nothing rewrites it under them.

use dptco_formats::outdir::{Holder, OutDir, OutDirError};
use std::path::Path;

/// Claims `dir` for a new run of `command` (run id `run`, if it has one). Results of an
/// earlier run in it are refused, or with `force` removed, with one warning line saying what
/// was replaced. A directory in use is refused even with `force`.
pub fn claim_for_new_run(
    dir: &Path,
    command: &str,
    run: Option<&str>,
    force: bool,
) -> Result<OutDir, OutDirError> {
    let out = OutDir::claim(dir, &Holder::this_process(command, run))?;
    if force {
        let replaced = out.replace_results()?;
        if !replaced.is_empty() {
            tracing::warn!(
                "--force: replaced the results of an earlier run{} in {}: {replaced}",
                replaced.of_scenario(),
                dir.display()
            );
        }
    } else {
        out.refuse_results()?;
    }
    Ok(out)
}

/// Claims the existing `dir` of a finished run for `command`, which reads it.
pub fn claim_to_read(dir: &Path, command: &str) -> Result<OutDir, OutDirError> {
    OutDir::claim_existing(dir, &Holder::this_process(command, None))
}

/// Joins `dir` as `command`, one process of run `run` (see [`OutDir::join`]).
pub fn join_run(dir: &Path, command: &str, run: &str) -> Result<OutDir, OutDirError> {
    OutDir::join(dir, &Holder::this_process(command, Some(run)))
}
