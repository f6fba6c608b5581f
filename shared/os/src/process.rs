//! Processes by id: whether one exists, and sending it a signal.

use std::io;

/// Whether process `pid` exists (a zombie counts; its parent reaps it at once). A process of
/// another user that this one may not signal exists too.
pub fn exists(pid: i32) -> bool {
    // SAFETY: signal 0 only checks that the process exists and may be signalled.
    let rc = unsafe { libc::kill(pid, 0) };
    rc == 0 || io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// Sends signal `signal` (e.g. [`libc::SIGKILL`]) to process `pid`, or to process group
/// `-pid` for a negative `pid`.
pub fn signal(pid: i32, signal: i32) -> io::Result<()> {
    // SAFETY: kill takes plain integers and has no memory effects.
    if unsafe { libc::kill(pid, signal) } == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

pub use libc::{SIGCONT, SIGINT, SIGKILL, SIGSTOP, SIGTERM};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_process_exists_and_a_reaped_child_does_not() {
        assert!(exists(std::process::id() as i32));
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let pid = child.id() as i32;
        child.wait().unwrap();
        assert!(!exists(pid));
        assert!(signal(pid, 0).is_err());
    }

    #[test]
    fn a_signalled_child_dies_of_it() {
        use std::os::unix::process::ExitStatusExt;
        let mut child = std::process::Command::new("sleep")
            .arg("30")
            .spawn()
            .unwrap();
        signal(child.id() as i32, SIGKILL).unwrap();
        assert_eq!(child.wait().unwrap().signal(), Some(SIGKILL));
    }
}
