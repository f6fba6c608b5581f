//! An append-only file written through a shared memory mapping.
//!
//! Appending copies bytes into a `MAP_SHARED` window of the file, so it costs no system call:
//! the bytes are in the page cache the moment they are copied, visible to every reader and kept
//! if the process is killed. The window is reserved on disk with `posix_fallocate` before it is
//! mapped, so a full disk is an error of [`AppendFile::append`], never a `SIGBUS` later.
//!
//! While the file is open its length runs ahead of its contents up to the end of the current
//! window, and that tail reads as zero bytes. [`AppendFile::finish`] (or dropping the value)
//! cuts the file to its contents. A process killed before that leaves the zero tail behind:
//! [`trim_zero_tail`] removes it.
//!
//! Every error is an [`AppendError`] that names the file.

use std::fs::File;
use std::io;
use std::os::unix::io::AsRawFd;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Size of the mapped window (a multiple of every page size).
const WINDOW: usize = 1 << 20;

/// What can go wrong appending to, finishing or repairing a file. Every message names the
/// file; the I/O causes are quoted in the message and deliberately not error `source`s, so
/// that an error chain printed with `{:#}` does not repeat them.
#[derive(Debug, Error)]
pub enum AppendError {
    /// The blocks of the next window could not be reserved (a full disk, for instance).
    #[error("{path}: cannot reserve {size} bytes at offset {offset}: {cause}")]
    Reserve {
        /// The file.
        path: PathBuf,
        /// File offset of the window.
        offset: u64,
        /// Size of the window in bytes.
        size: usize,
        /// The cause.
        cause: io::Error,
    },
    /// The window could not be mapped.
    #[error("{path}: cannot map {size} bytes at offset {offset}: {cause}")]
    Map {
        /// The file.
        path: PathBuf,
        /// File offset of the window.
        offset: u64,
        /// Size of the window in bytes.
        size: usize,
        /// The cause.
        cause: io::Error,
    },
    /// An append after [`AppendFile::finish`].
    #[error("{path}: append after the file was finished")]
    Finished {
        /// The file.
        path: PathBuf,
    },
    /// The file could not be cut to its contents.
    #[error("{path}: cannot cut the file to {len} bytes: {cause}")]
    Truncate {
        /// The file.
        path: PathBuf,
        /// The length it was to be cut to.
        len: u64,
        /// The cause.
        cause: io::Error,
    },
    /// The file could not be read or opened ([`trim_zero_tail`]).
    #[error("{path}: cannot read: {cause}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The cause.
        cause: io::Error,
    },
}

impl AppendError {
    /// The file concerned.
    pub fn path(&self) -> &Path {
        match self {
            AppendError::Reserve { path, .. }
            | AppendError::Map { path, .. }
            | AppendError::Finished { path }
            | AppendError::Truncate { path, .. }
            | AppendError::Read { path, .. } => path,
        }
    }

    /// The kind of the underlying I/O error ([`io::ErrorKind::Other`] for an append after
    /// finish), e.g. to tell a missing file from an unreadable one.
    pub fn kind(&self) -> io::ErrorKind {
        match self {
            AppendError::Reserve { cause, .. }
            | AppendError::Map { cause, .. }
            | AppendError::Truncate { cause, .. }
            | AppendError::Read { cause, .. } => cause.kind(),
            AppendError::Finished { .. } => io::ErrorKind::Other,
        }
    }
}

/// An open append-only file (see the module documentation).
#[derive(Debug)]
pub struct AppendFile {
    file: File,
    /// The file's path, for the error messages.
    path: PathBuf,
    /// Bytes of contents.
    len: u64,
    /// The mapped window, if any.
    window: Option<Window>,
    finished: bool,
}

#[derive(Debug)]
struct Window {
    ptr: *mut u8,
    /// File offset of the window's first byte (a multiple of the page size).
    offset: u64,
    size: usize,
}

impl AppendFile {
    /// Takes over `file` (opened for reading and writing), whose `len` bytes so far are its
    /// contents; appends go after them. `path` is the file's path, quoted by the errors.
    pub fn new(file: File, len: u64, path: impl Into<PathBuf>) -> AppendFile {
        AppendFile {
            file,
            path: path.into(),
            len,
            window: None,
            finished: false,
        }
    }

    /// Appends `bytes`: they are in the file when this returns.
    pub fn append(&mut self, bytes: &[u8]) -> Result<(), AppendError> {
        if self.finished {
            return Err(AppendError::Finished {
                path: self.path.clone(),
            });
        }
        let end = self.len + bytes.len() as u64;
        let fits = self
            .window
            .as_ref()
            .is_some_and(|w| end <= w.offset + w.size as u64);
        if !fits {
            self.map_window(bytes.len())?;
        }
        let w = self.window.as_ref().expect("mapped above");
        let at = (self.len - w.offset) as usize;
        // SAFETY: `at + bytes.len() <= w.size` (checked or ensured by `map_window`), the window
        // is mapped writable for `w.size` bytes and nothing else aliases it in this process.
        unsafe { std::ptr::copy_nonoverlapping(bytes.as_ptr(), w.ptr.add(at), bytes.len()) };
        self.len = end;
        Ok(())
    }

    /// Unmaps the window and cuts the file to its contents. Later appends fail.
    pub fn finish(&mut self) -> Result<(), AppendError> {
        if self.finished {
            return Ok(());
        }
        self.unmap();
        self.finished = true;
        self.file
            .set_len(self.len)
            .map_err(|cause| AppendError::Truncate {
                path: self.path.clone(),
                len: self.len,
                cause,
            })
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Bytes of contents so far (a checkpoint records it, and a resumed writer cuts the file
    /// back to it).
    pub fn contents_len(&self) -> u64 {
        self.len
    }

    /// Maps a window that starts at the page holding the end of the contents and holds at
    /// least `need` more bytes, reserving its blocks first.
    fn map_window(&mut self, need: usize) -> Result<(), AppendError> {
        self.unmap();
        let page = page_size();
        let offset = self.len - self.len % page as u64;
        let used = (self.len - offset) as usize;
        let size = WINDOW.max((used + need).div_ceil(page) * page);
        let fd = self.file.as_raw_fd();
        // SAFETY: a valid descriptor; offsets and sizes are non-negative and in range.
        let rc = unsafe { libc::posix_fallocate(fd, offset as libc::off_t, size as libc::off_t) };
        if rc != 0 {
            return Err(AppendError::Reserve {
                path: self.path.clone(),
                offset,
                size,
                cause: io::Error::from_raw_os_error(rc),
            });
        }
        // SAFETY: maps `size` bytes of a file that is at least `offset + size` long (reserved
        // above) at a page-aligned offset; the mapping is owned by `self.window`.
        let ptr = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                size,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                fd,
                offset as libc::off_t,
            )
        };
        if ptr == libc::MAP_FAILED {
            return Err(AppendError::Map {
                path: self.path.clone(),
                offset,
                size,
                cause: io::Error::last_os_error(),
            });
        }
        self.window = Some(Window {
            ptr: ptr.cast(),
            offset,
            size,
        });
        Ok(())
    }

    fn unmap(&mut self) {
        if let Some(w) = self.window.take() {
            // SAFETY: `w` is a live mapping made by `map_window`, unmapped exactly once.
            unsafe { libc::munmap(w.ptr.cast(), w.size) };
        }
    }
}

impl Drop for AppendFile {
    fn drop(&mut self) {
        let _ = self.finish();
    }
}

fn page_size() -> usize {
    // SAFETY: sysconf has no preconditions.
    let n = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
    if n > 0 {
        n as usize
    } else {
        4096
    }
}

/// Repairs a file of lines that an [`AppendFile`] left when its process was killed: cuts the
/// zero tail and, if the last line before it is incomplete, that line too. Returns whether the
/// file changed. A file without a zero tail is left as it is. A missing file is an
/// [`AppendError::Read`] of kind [`io::ErrorKind::NotFound`].
pub fn trim_zero_tail(path: &Path) -> Result<bool, AppendError> {
    let read_error = |cause| AppendError::Read {
        path: path.to_path_buf(),
        cause,
    };
    let bytes = std::fs::read(path).map_err(read_error)?;
    let keep = whole_lines(&bytes).len();
    if keep == bytes.len() {
        return Ok(false);
    }
    std::fs::OpenOptions::new()
        .write(true)
        .open(path)
        .and_then(|f| f.set_len(keep as u64))
        .map_err(|cause| AppendError::Truncate {
            path: path.to_path_buf(),
            len: keep as u64,
            cause,
        })?;
    Ok(true)
}

/// The contents of a file of lines written by an [`AppendFile`], as far as they are whole:
/// everything before a zero tail, less the incomplete line in front of it. A file without a
/// zero tail is returned whole.
pub fn whole_lines(bytes: &[u8]) -> &[u8] {
    match bytes.iter().position(|&b| b == 0) {
        Some(zero) => {
            let keep = bytes[..zero]
                .iter()
                .rposition(|&b| b == b'\n')
                .map_or(0, |i| i + 1);
            &bytes[..keep]
        }
        None => bytes,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("dptco-append-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir.join("f.csv")
    }

    fn open(path: &Path) -> File {
        std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(path)
            .unwrap()
    }

    #[test]
    fn appends_across_windows_and_finishes_at_the_contents() {
        let path = scratch("windows");
        let mut file = open(&path);
        std::io::Write::write_all(&mut file, b"head\n").unwrap();
        let mut f = AppendFile::new(file, 5, &path);
        let mut expected = b"head\n".to_vec();
        // Lines of varied length, past three windows, and one line longer than a window.
        for i in 0..40_000u32 {
            let line = format!("{i},{}\n", "x".repeat((i % 97) as usize));
            f.append(line.as_bytes()).unwrap();
            expected.extend_from_slice(line.as_bytes());
        }
        let long = vec![b'y'; WINDOW + 10];
        f.append(&long).unwrap();
        expected.extend_from_slice(&long);
        // Visible to a reader before the end, followed by the zero tail of the window.
        let during = std::fs::read(&path).unwrap();
        assert_eq!(&during[..expected.len()], &expected[..]);
        assert!(during[expected.len()..].iter().all(|&b| b == 0));
        f.finish().unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), expected);
        let late = f.append(b"late\n").unwrap_err();
        assert!(matches!(late, AppendError::Finished { .. }), "{late:?}");
        assert!(late
            .to_string()
            .starts_with(&format!("{}: ", path.display())));
    }

    #[test]
    fn a_killed_writer_leaves_a_zero_tail_that_trimming_removes() {
        let path = scratch("killed");
        let mut f = AppendFile::new(open(&path), 0, &path);
        f.append(b"a,1\nb,2\n").unwrap();
        f.append(b"c,").unwrap(); // a line cut short by the kill
                                  // What a SIGKILL leaves: no finish, the mapping and the reserved length stay.
        std::mem::forget(f);
        let left = std::fs::read(&path).unwrap();
        assert_eq!(left.len(), WINDOW);
        assert!(trim_zero_tail(&path).unwrap());
        assert_eq!(std::fs::read(&path).unwrap(), b"a,1\nb,2\n");
        assert!(!trim_zero_tail(&path).unwrap());
        assert_eq!(std::fs::read(&path).unwrap(), b"a,1\nb,2\n");
    }

    #[test]
    fn errors_name_the_file() {
        let path = scratch("missing").with_file_name("none.csv");
        let err = trim_zero_tail(&path).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::NotFound);
        assert_eq!(err.path(), path);
        let message = err.to_string();
        assert!(
            message.starts_with(&format!("{}: cannot read: ", path.display())),
            "{message}"
        );
    }
}
