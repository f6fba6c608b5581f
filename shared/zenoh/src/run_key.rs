//! Run keys on disk and from the environment: how the processes of a networked run come to
//! share the secret that authenticates its messages.
//!
//! `coordinator launch` draws one per run and hands it to the processes it starts in the
//! environment variable [`RUN_KEY_ENV`] (the environment of a process is readable only by its
//! owner, unlike its command line). For processes started by hand on several hosts, `coordinator
//! keygen` writes one to a file (mode 0600) that is copied to every host and named with
//! `--run-key FILE`.

use dptco_wire::envelope::{RunKey, RunKeyError, RUN_KEY_LEN};
use std::io::Write;
use std::os::unix::fs::OpenOptionsExt;
use std::path::Path;
use thiserror::Error;

/// The environment variable that carries a run key as hexadecimal digits.
pub const RUN_KEY_ENV: &str = "DPTCO_RUN_KEY";

/// A run key that could not be had. As in [`crate::error`], a wrapped failure is a typed
/// field, `cause`, that the message includes, and there is no separate source.
#[derive(Debug, Error)]
pub enum RunKeyFileError {
    /// The file could not be read or written.
    #[error("run key file {path}: {cause}")]
    Io {
        /// The file.
        path: String,
        /// What the operating system reported.
        cause: std::io::Error,
    },
    /// The file or variable does not hold a key.
    #[error("{origin}: {cause}")]
    Invalid {
        /// The file, or the variable.
        origin: String,
        /// What is wrong with its text.
        cause: RunKeyError,
    },
    /// No key was given.
    #[error(
        "a zenoh run needs a run key: give --run-key FILE (`coordinator keygen --out FILE` \
         writes one; copy it to every host) or set {RUN_KEY_ENV}"
    )]
    Absent,
    /// The operating system's random source failed.
    #[error("cannot draw a run key: {0}")]
    Random(getrandom::Error),
}

/// A fresh run key from the operating system's random source.
pub fn generate() -> Result<RunKey, RunKeyFileError> {
    let mut bytes = [0u8; RUN_KEY_LEN];
    getrandom::fill(&mut bytes).map_err(RunKeyFileError::Random)?;
    Ok(RunKey::from_bytes(bytes))
}

/// Writes `key` to a new file at `path`, readable only by its owner. An existing file is
/// refused.
pub fn write(path: &Path, key: &RunKey) -> Result<(), RunKeyFileError> {
    let io = |cause| RunKeyFileError::Io {
        path: path.display().to_string(),
        cause,
    };
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)
        .map_err(io)?;
    writeln!(file, "{}", key.to_hex()).map_err(io)
}

/// The key in the file at `path`.
pub fn read(path: &Path) -> Result<RunKey, RunKeyFileError> {
    let text = std::fs::read_to_string(path).map_err(|cause| RunKeyFileError::Io {
        path: path.display().to_string(),
        cause,
    })?;
    RunKey::from_hex(&text).map_err(|cause| RunKeyFileError::Invalid {
        origin: path.display().to_string(),
        cause,
    })
}

/// The key named by `--run-key FILE` if given, else the one in [`RUN_KEY_ENV`].
pub fn resolve(file: Option<&Path>) -> Result<RunKey, RunKeyFileError> {
    if let Some(path) = file {
        return read(path);
    }
    match std::env::var(RUN_KEY_ENV) {
        Ok(text) => RunKey::from_hex(&text).map_err(|cause| RunKeyFileError::Invalid {
            origin: RUN_KEY_ENV.to_owned(),
            cause,
        }),
        Err(_) => Err(RunKeyFileError::Absent),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn a_written_key_reads_back_and_is_private() {
        let dir = std::env::temp_dir().join(format!("dptco-runkey-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("run.key");
        let _ = std::fs::remove_file(&path);
        let key = generate().unwrap();
        write(&path, &key).unwrap();
        assert_eq!(read(&path).unwrap(), key);
        let mode = std::fs::metadata(&path).unwrap().permissions().mode();
        assert_eq!(mode & 0o077, 0, "mode {mode:o}");
        let existing = write(&path, &key).unwrap_err();
        assert!(
            matches!(&existing, RunKeyFileError::Io { cause, .. }
                if cause.kind() == std::io::ErrorKind::AlreadyExists),
            "{existing:?}"
        );
        // The cause is said once, in the message.
        assert!(std::error::Error::source(&existing).is_none());
        std::fs::write(&path, "12").unwrap();
        let err = read(&path).unwrap_err().to_string();
        assert!(
            err.contains("run.key") && err.contains("got 2 characters"),
            "{err}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn two_keys_differ() {
        assert_ne!(generate().unwrap(), generate().unwrap());
    }
}
