//! File descriptors across `exec`.

use std::fs::File;
use std::io;
use std::os::unix::io::AsRawFd;

/// Lets every process started from now on (`fork` and `exec`) inherit `file`'s descriptor:
/// clears its close-on-exec flag.
pub fn inherit_across_exec(file: &File) -> io::Result<()> {
    let fd = file.as_raw_fd();
    // SAFETY: fcntl on a descriptor `file` owns; F_GETFD/F_SETFD touch only its flags.
    let rc = unsafe {
        let flags = libc::fcntl(fd, libc::F_GETFD);
        if flags < 0 {
            flags
        } else {
            libc::fcntl(fd, libc::F_SETFD, flags & !libc::FD_CLOEXEC)
        }
    };
    if rc < 0 {
        Err(io::Error::last_os_error())
    } else {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close_on_exec(file: &File) -> bool {
        // SAFETY: F_GETFD on a descriptor `file` owns.
        let flags = unsafe { libc::fcntl(file.as_raw_fd(), libc::F_GETFD) };
        assert!(flags >= 0);
        flags & libc::FD_CLOEXEC != 0
    }

    #[test]
    fn the_flag_is_cleared() {
        let file = File::open("/dev/null").unwrap();
        assert!(close_on_exec(&file), "std opens files close-on-exec");
        inherit_across_exec(&file).unwrap();
        assert!(!close_on_exec(&file));
    }
}
