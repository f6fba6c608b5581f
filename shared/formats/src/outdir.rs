//! The output directory of a run: one run at a time, and no silent overwrite of results.
//!
//! A process that writes into an output directory first claims it ([`OutDir::claim`]): it
//! creates the directory, opens `DIR/.dptco.lock` ([`LOCK_FILE`]) and takes an exclusive,
//! non-blocking `flock` on it, then writes its [`Holder`] (run id, pid, command) into the file.
//! A second claim fails with [`OutDirError::InUse`], which names the directory and the holder
//! read from the lock file. The kernel drops the lock when the last descriptor of it is
//! closed, so a killed process never leaves a stale lock; the file itself stays in the
//! directory (removing it would let two processes lock two different files of one name).
//!
//! The processes of one run share the directory: a launcher hands its descriptor to the
//! processes it starts ([`OutDir::share_with_children`]), so the lock lasts until the last
//! process of the run has exited, and each of them [`OutDir::join`]s: a lock held for the
//! same run id is accepted, a free one is taken, a lock of another run is refused.
//!
//! The results of a run in a directory ([`Results`]: `summary.json`, `agent-<id>.csv`,
//! `recording.postcard`, `varpi-agent-<id>.csv`, `report/`) are either refused
//! ([`OutDir::refuse_results`]) or removed on request ([`OutDir::replace_results`]), never
//! overwritten in place. Every error names the directory or the file.

use crate::output::{RunRecord, SUMMARY_FILE};
use crate::recording;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::fs::{File, OpenOptions, TryLockError};
use std::io;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use thiserror::Error;

/// Name of the lock file inside an output directory.
pub const LOCK_FILE: &str = ".dptco.lock";

/// Name of the folder inside an output directory that `coordinator report` writes.
pub const REPORT_DIR: &str = "report";

/// How long a refused claim waits for the holder to finish writing its description (it
/// writes it right after taking the lock).
const DESCRIPTION_WAIT: Duration = Duration::from_secs(1);

/// Who holds an output directory: written into its lock file by the process that locked it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Holder {
    /// The run id, for the processes of a multi-process run; none for the single-process
    /// tools (`simulate`, `summarize`, `report`).
    pub run: Option<String>,
    /// Process id of the holder.
    pub pid: u32,
    /// What the holder is, e.g. `coordinator launch`.
    pub command: String,
}

impl Holder {
    /// This process, running `command` for run `run`.
    pub fn this_process(command: impl Into<String>, run: Option<&str>) -> Holder {
        Holder {
            run: run.map(str::to_owned),
            pid: std::process::id(),
            command: command.into(),
        }
    }
}

impl fmt::Display for Holder {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.run {
            Some(run) => write!(f, "run {run} ({}, pid {})", self.command, self.pid),
            None => write!(f, "{} (pid {})", self.command, self.pid),
        }
    }
}

/// The results of a run found in an output directory.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Results {
    /// The scenario named by the directory's `summary.json`, if it is readable.
    pub scenario: Option<String>,
    /// The result entries, `summary.json` first, trajectories by agent id; a folder ends in `/`.
    pub entries: Vec<String>,
}

impl Results {
    /// Whether the directory holds no result.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// `" of <scenario>"`, or nothing when the scenario is not known.
    pub fn of_scenario(&self) -> String {
        self.scenario
            .as_ref()
            .map(|s| format!(" of {s}"))
            .unwrap_or_default()
    }
}

impl fmt::Display for Results {
    /// `summary.json, agent-1.csv, ..., report/`, at most 12 entries.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        const SHOWN: usize = 12;
        let shown: Vec<&str> = self
            .entries
            .iter()
            .take(SHOWN)
            .map(String::as_str)
            .collect();
        write!(f, "{}", shown.join(", "))?;
        if self.entries.len() > SHOWN {
            write!(f, " and {} more", self.entries.len() - SHOWN)?;
        }
        Ok(())
    }
}

/// What can go wrong claiming an output directory. Every message names the directory or the
/// file; causes are quoted in the message, not error `source`s.
#[derive(Debug, Error)]
pub enum OutDirError {
    /// The directory could not be created.
    #[error("{dir}: cannot create the output directory: {cause}")]
    Create {
        /// The directory.
        dir: PathBuf,
        /// The cause.
        cause: io::Error,
    },
    /// A tool that reads a finished run was given a directory that does not exist.
    #[error("{dir}: no such output directory")]
    Missing {
        /// The directory.
        dir: PathBuf,
    },
    /// The lock file could not be opened, locked or written.
    #[error("{path}: cannot lock the output directory: {cause}")]
    Lock {
        /// The lock file.
        path: PathBuf,
        /// The cause.
        cause: io::Error,
    },
    /// Another run or tool holds the directory.
    #[error(
        "{dir}: the output directory is in use by {}: wait until it ends or choose another output directory",
        holder_text(.holder, .dir)
    )]
    InUse {
        /// The directory.
        dir: PathBuf,
        /// The holder, as its lock file describes it (none if it could not be read).
        holder: Option<Holder>,
    },
    /// The directory holds the results of an earlier run.
    #[error(
        "{dir}: the output directory holds the results of an earlier run{}: {results}; pass --force to replace them, or choose another output directory",
        .results.of_scenario()
    )]
    HasResults {
        /// The directory.
        dir: PathBuf,
        /// What is there.
        results: Results,
    },
    /// The directory could not be listed.
    #[error("{dir}: cannot list the output directory: {cause}")]
    List {
        /// The directory.
        dir: PathBuf,
        /// The cause.
        cause: io::Error,
    },
    /// An earlier result could not be removed.
    #[error("{path}: cannot remove the earlier result: {cause}")]
    Remove {
        /// The file or folder.
        path: PathBuf,
        /// The cause.
        cause: io::Error,
    },
}

fn holder_text(holder: &Option<Holder>, dir: &Path) -> String {
    match holder {
        Some(h) => h.to_string(),
        None => format!(
            "another process (its lock file {} does not say which)",
            dir.join(LOCK_FILE).display()
        ),
    }
}

/// A claimed output directory. The claim lasts as long as this value, or, after
/// [`OutDir::share_with_children`], until the last process started from here has exited too.
#[derive(Debug)]
pub struct OutDir {
    dir: PathBuf,
    /// The locked lock file; `None` when this process joined a lock held by another process
    /// of its run.
    lock: Option<File>,
}

impl OutDir {
    /// Claims `dir` for `holder` alone, creating it if missing (a run, `simulate`).
    pub fn claim(dir: &Path, holder: &Holder) -> Result<OutDir, OutDirError> {
        create(dir)?;
        acquire(dir, holder, false)
    }

    /// Claims an existing `dir` for `holder` alone (the tools that read a finished run:
    /// `summarize`, `report`); a missing directory is [`OutDirError::Missing`].
    pub fn claim_existing(dir: &Path, holder: &Holder) -> Result<OutDir, OutDirError> {
        if !dir.is_dir() {
            return Err(OutDirError::Missing {
                dir: dir.to_path_buf(),
            });
        }
        acquire(dir, holder, false)
    }

    /// Joins `dir` as one process of run `holder.run` (the coordinator, an agent, the
    /// recorder): a lock held for the same run id is accepted, a free directory is claimed,
    /// a directory held by anything else is refused. Creates `dir` if missing.
    pub fn join(dir: &Path, holder: &Holder) -> Result<OutDir, OutDirError> {
        create(dir)?;
        acquire(dir, holder, holder.run.is_some())
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.dir
    }

    /// Whether this process holds the lock itself (it did not join another process's lock).
    pub fn holds_lock(&self) -> bool {
        self.lock.is_some()
    }

    /// Lets every process started from now on inherit the lock's descriptor, so that the
    /// directory stays claimed until the last of them has exited, even if this process dies
    /// first. Does nothing for a joined directory.
    pub fn share_with_children(&self) -> Result<(), OutDirError> {
        let Some(file) = &self.lock else {
            return Ok(());
        };
        dptco_os::fd::inherit_across_exec(file).map_err(|cause| OutDirError::Lock {
            path: self.dir.join(LOCK_FILE),
            cause,
        })
    }

    /// The results of a run found in the directory.
    pub fn results(&self) -> Result<Results, OutDirError> {
        let list_error = |cause| OutDirError::List {
            dir: self.dir.clone(),
            cause,
        };
        let mut found: Vec<(u8, u64, String)> = Vec::new();
        for entry in std::fs::read_dir(&self.dir).map_err(list_error)? {
            let entry = entry.map_err(list_error)?;
            let name = entry.file_name().to_string_lossy().into_owned();
            let is_dir = entry.file_type().map_err(list_error)?.is_dir();
            if let Some(rank) = result_rank(&name, is_dir) {
                let shown = if is_dir { format!("{name}/") } else { name };
                found.push((rank, agent_number(&shown), shown));
            }
        }
        found.sort();
        let scenario = RunRecord::read(&self.dir.join(SUMMARY_FILE))
            .ok()
            .map(|r| r.scenario);
        Ok(Results {
            scenario: scenario.filter(|_| !found.is_empty()),
            entries: found.into_iter().map(|(_, _, name)| name).collect(),
        })
    }

    /// Fails with [`OutDirError::HasResults`] if the directory holds results of a run.
    pub fn refuse_results(&self) -> Result<(), OutDirError> {
        let results = self.results()?;
        if results.is_empty() {
            Ok(())
        } else {
            Err(OutDirError::HasResults {
                dir: self.dir.clone(),
                results,
            })
        }
    }

    /// Removes the results of a run from the directory and returns what was removed (empty
    /// if there was nothing). Other files are left alone.
    pub fn replace_results(&self) -> Result<Results, OutDirError> {
        let results = self.results()?;
        for name in &results.entries {
            let path = self.dir.join(name.trim_end_matches('/'));
            let removed = if name.ends_with('/') {
                std::fs::remove_dir_all(&path)
            } else {
                std::fs::remove_file(&path)
            };
            match removed {
                Ok(()) => {}
                Err(e) if e.kind() == io::ErrorKind::NotFound => {}
                Err(cause) => return Err(OutDirError::Remove { path, cause }),
            }
        }
        Ok(results)
    }
}

fn create(dir: &Path) -> Result<(), OutDirError> {
    std::fs::create_dir_all(dir).map_err(|cause| OutDirError::Create {
        dir: dir.to_path_buf(),
        cause,
    })
}

/// Opens and locks `dir`'s lock file for `holder`; with `same_run_ok`, a lock held for
/// `holder.run` is accepted without being taken.
fn acquire(dir: &Path, holder: &Holder, same_run_ok: bool) -> Result<OutDir, OutDirError> {
    let path = dir.join(LOCK_FILE);
    let lock_error = |cause| OutDirError::Lock {
        path: path.clone(),
        cause,
    };
    let file = OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .map_err(lock_error)?;
    // The holder writes its description right after it locks: a refused claim gives it a
    // moment, re-trying the lock meanwhile (the holder may also be exiting).
    let deadline = Instant::now() + DESCRIPTION_WAIT;
    loop {
        match file.try_lock() {
            Ok(()) => {
                let text = serde_json::to_string(holder).expect("a holder serialises") + "\n";
                file.set_len(0).map_err(lock_error)?;
                file.write_all_at(text.as_bytes(), 0).map_err(lock_error)?;
                return Ok(OutDir {
                    dir: dir.to_path_buf(),
                    lock: Some(file),
                });
            }
            Err(TryLockError::WouldBlock) => {}
            Err(TryLockError::Error(cause)) => return Err(lock_error(cause)),
        }
        let current = read_holder(&path);
        if let Some(current) = &current {
            if same_run_ok && current.run.is_some() && current.run == holder.run {
                return Ok(OutDir {
                    dir: dir.to_path_buf(),
                    lock: None,
                });
            }
        }
        if current.is_some() || Instant::now() >= deadline {
            return Err(OutDirError::InUse {
                dir: dir.to_path_buf(),
                holder: current,
            });
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// The holder described in a lock file, if it holds one whole description.
fn read_holder(path: &Path) -> Option<Holder> {
    let text = std::fs::read_to_string(path).ok()?;
    let line = text.strip_suffix('\n')?;
    serde_json::from_str(line).ok()
}

/// Where a directory entry sorts among the results, or `None` if it is not one.
fn result_rank(name: &str, is_dir: bool) -> Option<u8> {
    let csv_of = |prefix: &str| name.starts_with(prefix) && name.ends_with(".csv");
    match (name, is_dir) {
        (REPORT_DIR, true) => Some(4),
        (_, true) => None,
        (SUMMARY_FILE, false) => Some(0),
        _ if csv_of("agent-") => Some(1),
        (recording::FILE_NAME, false) => Some(2),
        (crate::clock_log::CLOCK_LOG_FILE, false) => Some(2),
        _ if csv_of("varpi-agent-") => Some(3),
        _ => None,
    }
}

/// The agent id in a trajectory's name (for sorting 2 before 10), else 0.
fn agent_number(name: &str) -> u64 {
    let digits: String = name.chars().filter(char::is_ascii_digit).collect();
    digits.parse().unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("dptco-outdir-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    fn holder(run: Option<&str>) -> Holder {
        Holder::this_process("test", run)
    }

    #[test]
    fn a_second_claim_is_refused_naming_the_directory_and_the_holder() {
        let dir = scratch("second");
        let first = OutDir::claim(&dir, &holder(Some("r1"))).unwrap();
        assert!(first.holds_lock());
        let e = OutDir::claim(&dir, &holder(Some("r2"))).unwrap_err();
        let text = e.to_string();
        assert!(matches!(
            e,
            OutDirError::InUse {
                holder: Some(_),
                ..
            }
        ));
        assert!(text.contains(&dir.display().to_string()), "{text}");
        assert!(text.contains("run r1 (test, pid "), "{text}");
        // A process of another run may not join; one of the same run may.
        assert!(OutDir::join(&dir, &holder(Some("r2"))).is_err());
        let joined = OutDir::join(&dir, &holder(Some("r1"))).unwrap();
        assert!(!joined.holds_lock());
        // A tool without a run id never joins.
        assert!(OutDir::join(&dir, &holder(None)).is_err());
        drop(first);
        // Released with the holder: the next claim succeeds.
        let next = OutDir::claim(&dir, &holder(Some("r2"))).unwrap();
        drop(next);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_free_directory_is_claimed_by_a_joining_process() {
        let dir = scratch("join-free");
        let joined = OutDir::join(&dir, &holder(Some("r1"))).unwrap();
        assert!(joined.holds_lock());
        assert!(OutDir::claim(&dir, &holder(None)).is_err());
        drop(joined);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn reading_tools_need_an_existing_directory() {
        let dir = scratch("missing");
        let e = OutDir::claim_existing(&dir, &holder(None)).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!("{}: no such output directory", dir.display())
        );
        assert!(!dir.exists());
    }

    #[test]
    fn results_are_listed_refused_and_replaced_other_files_are_kept() {
        let dir = scratch("results");
        let out = OutDir::claim(&dir, &holder(None)).unwrap();
        assert!(out.results().unwrap().is_empty());
        out.refuse_results().unwrap();
        for name in [
            "agent-10.csv",
            "agent-2.csv",
            SUMMARY_FILE,
            recording::FILE_NAME,
            "varpi-agent-1.csv",
            "notes.txt",
        ] {
            std::fs::write(dir.join(name), "x").unwrap();
        }
        std::fs::create_dir_all(dir.join(REPORT_DIR).join("deep")).unwrap();
        let results = out.results().unwrap();
        assert_eq!(
            results.entries,
            [
                SUMMARY_FILE,
                "agent-2.csv",
                "agent-10.csv",
                recording::FILE_NAME,
                "varpi-agent-1.csv",
                "report/"
            ]
        );
        // summary.json is not a record here: no scenario is named.
        assert_eq!(results.scenario, None);
        let text = out.refuse_results().unwrap_err().to_string();
        assert!(text.starts_with(&dir.display().to_string()), "{text}");
        assert!(
            text.contains("summary.json, agent-2.csv, agent-10.csv"),
            "{text}"
        );
        assert!(text.contains("--force"), "{text}");
        assert_eq!(out.replace_results().unwrap(), results);
        assert!(out.results().unwrap().is_empty());
        assert!(dir.join("notes.txt").exists());
        assert!(dir.join(LOCK_FILE).exists());
        drop(out);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn an_unreadable_description_still_refuses() {
        let dir = scratch("no-description");
        let first = OutDir::claim(&dir, &holder(Some("r1"))).unwrap();
        std::fs::write(dir.join(LOCK_FILE), "garbage").unwrap();
        let e = OutDir::join(&dir, &holder(Some("r1"))).unwrap_err();
        assert!(matches!(e, OutDirError::InUse { holder: None, .. }));
        assert!(e.to_string().contains("does not say which"), "{e}");
        drop(first);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
