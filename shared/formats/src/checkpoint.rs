//! Checkpoint files: one process's whole state at a tick boundary, and the run's *global
//! checkpoint*, the newest boundary at which every process has its file on disk.
//!
//! Layout, in the output directory's `checkpoints/` (mode 0700; every file mode 0600, since an
//! agent's state is private):
//!
//! - `<process>.<ticks>.ckpt`: the state of `process` (`coordinator` or `agent-<id>`) after
//!   `ticks` completed ticks. Bytes: [`MAGIC`], the postcard form of a [`Header`], the
//!   payload (postcard too, the caller's type), then the first 16 bytes of the BLAKE3 hash of
//!   everything before them. A file whose hash, magic, run or scenario does not match is
//!   refused with an error that names it ([`CheckpointError`]).
//! - `global`: the global checkpoint, one line `run <run id> ticks <n>`, written by the
//!   coordinator once every process confirmed its checkpoint of tick `n`.
//!
//! Every file is written atomically: a temporary file in the same directory, `fsync`, rename
//! over the old name, `fsync` of the directory. A crash leaves the old file or the new one,
//! never a torn one (a stray temporary file is ignored and replaced).

use crate::scenario::Scenario;
use serde::{de::DeserializeOwned, Deserialize, Serialize};
use std::fs::{self, File, OpenOptions};
use std::io::{self, Write};
use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// The checkpoint directory's name inside an output directory.
pub const CHECKPOINT_DIR: &str = "checkpoints";

/// The first bytes of every checkpoint file (the format's version is its last digit).
pub const MAGIC: &[u8; 8] = b"DPTCOCK1";

/// The global checkpoint record's file name.
pub const GLOBAL_FILE: &str = "global";

/// Bytes of the hash that ends a checkpoint file.
const HASH_LEN: usize = 16;

/// Which process a checkpoint belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Process {
    /// The coordinator (the clock).
    Coordinator,
    /// Agent `id`.
    Agent(u32),
}

impl Process {
    /// Its name in file names and messages: `coordinator` or `agent-<id>`.
    pub fn name(self) -> String {
        match self {
            Process::Coordinator => "coordinator".into(),
            Process::Agent(id) => format!("agent-{id}"),
        }
    }
}

/// What a checkpoint file says of itself before its payload.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Header {
    /// The run id.
    pub run: String,
    /// The scenario's fingerprint ([`fingerprint`]).
    pub scenario: [u8; 16],
    /// Whose state it is.
    pub process: Process,
    /// Ticks completed at the boundary.
    pub ticks: u64,
}

/// What can go wrong writing or reading a checkpoint. Every message names the file.
#[derive(Debug, Error)]
pub enum CheckpointError {
    /// An I/O error (a full disk, a directory that cannot be written, a missing file).
    #[error("{path}: cannot {action}: {cause}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// What was tried.
        action: &'static str,
        /// The operating system's error.
        cause: io::Error,
    },
    /// The file is not a whole checkpoint: its hash fails, or it is too short or malformed.
    #[error("{path}: corrupt checkpoint: {why}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
    /// The file is the checkpoint of another run, scenario, process or tick.
    #[error("{path}: checkpoint of {found}, not of {expected}")]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// What the file says.
        found: String,
        /// What was asked for.
        expected: String,
    },
    /// The global checkpoint record is missing or malformed.
    #[error("{path}: {why}")]
    Global {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
}

impl CheckpointError {
    /// The kind of the underlying I/O error, if it is one (a full disk is `StorageFull`).
    pub fn io_kind(&self) -> Option<io::ErrorKind> {
        match self {
            CheckpointError::Io { cause, .. } => Some(cause.kind()),
            _ => None,
        }
    }
}

fn io_error(path: &Path, action: &'static str) -> impl FnOnce(io::Error) -> CheckpointError {
    let path = path.to_path_buf();
    move |cause| CheckpointError::Io {
        path,
        action,
        cause,
    }
}

/// The fingerprint of a scenario as a run sees it (its public fields after overrides and its
/// topology): a checkpoint of another scenario is refused.
pub fn fingerprint(scenario: &Scenario) -> [u8; 16] {
    let mut hasher = blake3::Hasher::new();
    let spec = serde_json::to_vec(&scenario.spec).expect("a scenario serializes");
    hasher.update(&spec);
    let topology = &scenario.topology;
    for (i, id) in topology.agents().iter().enumerate() {
        hasher.update(format!("{id}:{:?};", topology.neighbours(i)).as_bytes());
    }
    let mut out = [0u8; 16];
    out.copy_from_slice(&hasher.finalize().as_bytes()[..16]);
    out
}

/// The checkpoint directory of output directory `out`.
pub fn dir_of(out: &Path) -> PathBuf {
    out.join(CHECKPOINT_DIR)
}

/// The file of `process`'s checkpoint after `ticks` ticks, in checkpoint directory `dir`.
pub fn file_of(dir: &Path, process: Process, ticks: u64) -> PathBuf {
    dir.join(format!("{}.{ticks}.ckpt", process.name()))
}

/// Creates checkpoint directory `dir` (mode 0700) if it does not exist.
pub fn create_dir(dir: &Path) -> Result<(), CheckpointError> {
    match fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == io::ErrorKind::AlreadyExists => Ok(()),
        Err(e) => Err(io_error(dir, "create the checkpoint directory")(e)),
    }
}

/// Writes `bytes` to `path` atomically (see the module documentation), mode 0600.
fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let name = path.file_name().unwrap_or_default().to_string_lossy();
    let tmp = dir.join(format!(".{name}.tmp"));
    let write = || -> Result<(), CheckpointError> {
        let mut file = OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .mode(0o600)
            .open(&tmp)
            .map_err(io_error(&tmp, "create"))?;
        file.write_all(bytes).map_err(io_error(&tmp, "write"))?;
        file.sync_all().map_err(io_error(&tmp, "sync"))
    };
    if let Err(e) = write() {
        let _ = fs::remove_file(&tmp);
        return Err(e);
    }
    fs::rename(&tmp, path).map_err(io_error(path, "rename the new checkpoint into place"))?;
    File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(io_error(dir, "sync the checkpoint directory"))
}

/// Writes `payload` as `header.process`'s checkpoint after `header.ticks` ticks into `dir`
/// (created if needed); returns the file and its size in bytes.
pub fn write<T: Serialize>(
    dir: &Path,
    header: &Header,
    payload: &T,
) -> Result<(PathBuf, usize), CheckpointError> {
    create_dir(dir)?;
    let path = file_of(dir, header.process, header.ticks);
    let mut bytes = MAGIC.to_vec();
    let corrupt = |why: String| CheckpointError::Corrupt {
        path: path.clone(),
        why,
    };
    postcard::to_io(header, &mut bytes).map_err(|e| corrupt(format!("header: {e}")))?;
    postcard::to_io(payload, &mut bytes).map_err(|e| corrupt(format!("payload: {e}")))?;
    let hash = blake3::hash(&bytes);
    bytes.extend_from_slice(&hash.as_bytes()[..HASH_LEN]);
    write_atomically(&path, &bytes)?;
    Ok((path, bytes.len()))
}

/// Reads `expected.process`'s checkpoint after `expected.ticks` ticks from `dir`: refused if
/// its hash fails or it belongs to another run, scenario, process or tick.
pub fn read<T: DeserializeOwned>(dir: &Path, expected: &Header) -> Result<T, CheckpointError> {
    let path = file_of(dir, expected.process, expected.ticks);
    let bytes = fs::read(&path).map_err(io_error(&path, "read"))?;
    let corrupt = |why: &str| CheckpointError::Corrupt {
        path: path.clone(),
        why: why.to_owned(),
    };
    if bytes.len() < MAGIC.len() + HASH_LEN || !bytes.starts_with(MAGIC) {
        return Err(corrupt("not a checkpoint file of this format"));
    }
    let (body, hash) = bytes.split_at(bytes.len() - HASH_LEN);
    if blake3::hash(body).as_bytes()[..HASH_LEN] != *hash {
        return Err(corrupt("its checksum does not match its contents"));
    }
    let (header, rest): (Header, &[u8]) = postcard::take_from_bytes(&body[MAGIC.len()..])
        .map_err(|e| corrupt(&format!("header: {e}")))?;
    if header != *expected {
        let describe = |h: &Header| {
            format!(
                "run {:?}, {} after {} ticks{}",
                h.run,
                h.process.name(),
                h.ticks,
                if h.scenario == expected.scenario {
                    ""
                } else {
                    " of another scenario"
                }
            )
        };
        return Err(CheckpointError::Mismatch {
            path: path.clone(),
            found: describe(&header),
            expected: describe(expected).replace(" of another scenario", ""),
        });
    }
    let (payload, rest): (T, &[u8]) =
        postcard::take_from_bytes(rest).map_err(|e| corrupt(&format!("payload: {e}")))?;
    if !rest.is_empty() {
        return Err(corrupt("bytes after the payload"));
    }
    Ok(payload)
}

/// Removes `process`'s checkpoints in `dir` of fewer than `keep_from` ticks (and stray
/// temporary files of it). Errors are ignored: an old file left behind costs only space.
pub fn remove_older(dir: &Path, process: Process, keep_from: u64) {
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    let prefix = format!("{}.", process.name());
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let Some(ticks) = name
            .strip_prefix(&prefix)
            .and_then(|rest| rest.strip_suffix(".ckpt"))
            .and_then(|t| t.parse::<u64>().ok())
        else {
            continue;
        };
        if ticks < keep_from {
            let _ = fs::remove_file(entry.path());
        }
    }
}

/// The run's global checkpoint: every process has its checkpoint after `ticks` ticks.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Global {
    /// The run id.
    pub run: String,
    /// Ticks completed at the boundary.
    pub ticks: u64,
}

/// Writes the global checkpoint record into `dir`, atomically.
pub fn write_global(dir: &Path, global: &Global) -> Result<(), CheckpointError> {
    create_dir(dir)?;
    let line = format!("run {} ticks {}\n", global.run, global.ticks);
    write_atomically(&dir.join(GLOBAL_FILE), line.as_bytes())
}

/// Reads the global checkpoint record of run `run` from `dir`.
pub fn read_global(dir: &Path, run: &str) -> Result<Global, CheckpointError> {
    let path = dir.join(GLOBAL_FILE);
    let text = match fs::read_to_string(&path) {
        Ok(text) => text,
        Err(e) if e.kind() == io::ErrorKind::NotFound => {
            return Err(CheckpointError::Global {
                path,
                why: "no global checkpoint: the run has not completed its first checkpoint".into(),
            })
        }
        Err(e) => return Err(io_error(&path, "read")(e)),
    };
    let malformed = |why: String| CheckpointError::Global {
        path: path.clone(),
        why,
    };
    match text.split_whitespace().collect::<Vec<_>>()[..] {
        ["run", found, "ticks", ticks] => {
            let ticks = ticks
                .parse()
                .map_err(|_| malformed(format!("ticks {ticks:?} is not a whole number")))?;
            if found != run {
                return Err(malformed(format!(
                    "the global checkpoint of run {found:?}, not of run {run:?}"
                )));
            }
            Ok(Global {
                run: found.to_owned(),
                ticks,
            })
        }
        _ => Err(malformed(format!(
            "expected `run <id> ticks <n>`, found {:?}",
            text.trim()
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(ticks: u64) -> Header {
        Header {
            run: "r1".into(),
            scenario: [7; 16],
            process: Process::Agent(3),
            ticks,
        }
    }

    fn tmp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("dptco-ckpt-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn a_checkpoint_reads_back_bit_for_bit() {
        let dir = tmp("roundtrip");
        let payload = vec![0.1f64, -0.0, f64::MIN_POSITIVE, 1.0 / 3.0];
        let (path, size) = write(&dir, &header(40), &payload).unwrap();
        assert_eq!(fs::metadata(&path).unwrap().len() as usize, size);
        let back: Vec<f64> = read(&dir, &header(40)).unwrap();
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&back), bits(&payload));
        let mode = fs::metadata(&path).unwrap().permissions();
        assert_eq!(
            std::os::unix::fs::PermissionsExt::mode(&mode) & 0o777,
            0o600
        );
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_flipped_bit_another_run_or_scenario_is_refused() {
        let dir = tmp("refused");
        let (path, _) = write(&dir, &header(8), &vec![1.0f64; 4]).unwrap();
        let mut other_run = header(8);
        other_run.run = "r2".into();
        let e = read::<Vec<f64>>(&dir, &other_run).unwrap_err();
        assert!(matches!(e, CheckpointError::Mismatch { .. }), "{e}");
        let mut other_scenario = header(8);
        other_scenario.scenario = [8; 16];
        let e = read::<Vec<f64>>(&dir, &other_scenario).unwrap_err();
        assert!(e.to_string().contains("of another scenario"), "{e}");
        let mut bytes = fs::read(&path).unwrap();
        bytes[12] ^= 1;
        fs::write(&path, &bytes).unwrap();
        let e = read::<Vec<f64>>(&dir, &header(8)).unwrap_err();
        assert!(e.to_string().contains("checksum"), "{e}");
        assert!(e.to_string().contains("agent-3.8.ckpt"), "{e}");
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn older_checkpoints_go_and_the_global_record_reads_back() {
        let dir = tmp("older");
        for ticks in [10, 20, 30] {
            write(&dir, &header(ticks), &ticks).unwrap();
        }
        remove_older(&dir, Process::Agent(3), 20);
        assert!(!file_of(&dir, Process::Agent(3), 10).exists());
        assert!(file_of(&dir, Process::Agent(3), 20).exists());
        let global = Global {
            run: "r1".into(),
            ticks: 20,
        };
        write_global(&dir, &global).unwrap();
        assert_eq!(read_global(&dir, "r1").unwrap(), global);
        assert!(read_global(&dir, "r2").is_err());
        fs::remove_dir_all(&dir).unwrap();
        let e = read_global(&dir, "r1").unwrap_err();
        assert!(e.to_string().contains("no global checkpoint"), "{e}");
    }
}
