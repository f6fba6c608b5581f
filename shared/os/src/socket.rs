//! The process's TCP sockets: closing them without blocking the thread that closes them.
//!
//! With `SO_LINGER` on, Linux's `close(2)` of a TCP socket blocks its caller until the data
//! still queued has been acknowledged or the linger time has passed, even on a non-blocking
//! socket. A library that sets it (zenoh 1.10 gives every TCP link 10 s) then stalls the thread
//! that drops a link whose peer is unreachable: for that long it does nothing else. With the
//! option off, `close(2)` returns at once and the kernel sends what is queued, and the FIN, in
//! the background, as it does for any socket of a process that exits.

use std::io;
use std::os::fd::RawFd;
use std::os::unix::ffi::OsStrExt;

/// Turns `SO_LINGER` off on every TCP socket of this process that has it on, so that closing
/// them never blocks; returns how many were changed. Sockets without the option, and every
/// other descriptor, are left as they are.
///
/// The descriptors are those listed in `/proc/self/fd` at the call: a socket opened later is
/// not changed. A descriptor closed meanwhile (by another thread) is skipped; one reused
/// meanwhile by another TCP socket with the option on is changed like the others.
pub fn stop_lingering() -> io::Result<usize> {
    let mut changed = 0;
    for entry in std::fs::read_dir("/proc/self/fd")? {
        let Ok(entry) = entry else { continue };
        let Some(fd) = entry
            .file_name()
            .to_str()
            .and_then(|name| name.parse::<RawFd>().ok())
        else {
            continue;
        };
        let is_socket = std::fs::read_link(entry.path())
            .is_ok_and(|target| target.as_os_str().as_bytes().starts_with(b"socket:"));
        if is_socket && is_tcp(fd) && lingers(fd) && set_no_linger(fd) {
            changed += 1;
        }
    }
    Ok(changed)
}

/// An integer socket option of `fd`, `None` if it cannot be read (not a socket, closed).
fn int_option(fd: RawFd, option: libc::c_int) -> Option<libc::c_int> {
    let mut value: libc::c_int = 0;
    let mut len = std::mem::size_of::<libc::c_int>() as libc::socklen_t;
    // SAFETY: getsockopt writes at most `len` bytes into `value`, a c_int of that size; on a
    // descriptor that is not a socket (or no longer open) it fails without writing.
    let rc = unsafe {
        libc::getsockopt(
            fd,
            libc::SOL_SOCKET,
            option,
            (&mut value as *mut libc::c_int).cast(),
            &mut len,
        )
    };
    (rc == 0).then_some(value)
}

/// Whether `fd` is a TCP socket.
fn is_tcp(fd: RawFd) -> bool {
    int_option(fd, libc::SO_PROTOCOL) == Some(libc::IPPROTO_TCP)
}

/// Whether `fd` has `SO_LINGER` on.
fn lingers(fd: RawFd) -> bool {
    linger_of(fd).is_some_and(|l| l.l_onoff != 0)
}

/// `SO_LINGER` of socket `fd`, `None` if it cannot be read.
fn linger_of(fd: RawFd) -> Option<libc::linger> {
    let mut value = libc::linger {
        l_onoff: 0,
        l_linger: 0,
    };
    let mut len = std::mem::size_of::<libc::linger>() as libc::socklen_t;
    // SAFETY: getsockopt writes at most `len` bytes into `value`, a linger of that size.
    let rc = unsafe {
        libc::getsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_LINGER,
            (&mut value as *mut libc::linger).cast(),
            &mut len,
        )
    };
    (rc == 0).then_some(value)
}

/// Turns `SO_LINGER` off on socket `fd`; whether that succeeded.
fn set_no_linger(fd: RawFd) -> bool {
    let off = libc::linger {
        l_onoff: 0,
        l_linger: 0,
    };
    // SAFETY: setsockopt reads `size_of::<linger>()` bytes from `off`, which has that size; it
    // changes only the option of that socket.
    let rc = unsafe {
        libc::setsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_LINGER,
            (&off as *const libc::linger).cast(),
            std::mem::size_of::<libc::linger>() as libc::socklen_t,
        )
    };
    rc == 0
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::{TcpListener, TcpStream};
    use std::os::fd::AsRawFd;

    /// Sets `SO_LINGER` on with `seconds` on `stream`.
    fn set_linger(stream: &TcpStream, seconds: i32) {
        let on = libc::linger {
            l_onoff: 1,
            l_linger: seconds,
        };
        // SAFETY: as in `set_no_linger`, on a socket `stream` owns.
        let rc = unsafe {
            libc::setsockopt(
                stream.as_raw_fd(),
                libc::SOL_SOCKET,
                libc::SO_LINGER,
                (&on as *const libc::linger).cast(),
                std::mem::size_of::<libc::linger>() as libc::socklen_t,
            )
        };
        assert_eq!(rc, 0, "{}", io::Error::last_os_error());
    }

    #[test]
    fn a_lingering_tcp_socket_stops_lingering_and_others_are_left_alone() {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let lingering = TcpStream::connect(listener.local_addr().unwrap()).unwrap();
        let (accepted, _) = listener.accept().unwrap();
        set_linger(&lingering, 10);
        assert!(lingers(lingering.as_raw_fd()));
        assert!(!lingers(accepted.as_raw_fd()));
        let file = std::fs::File::open("/dev/null").unwrap();
        assert!(!is_tcp(file.as_raw_fd()), "a file is not a TCP socket");
        assert!(is_tcp(listener.as_raw_fd()));

        let changed = stop_lingering().unwrap();
        // Other tests of this process may have lingering sockets of their own.
        assert!(changed >= 1, "changed {changed}");
        assert!(!lingers(lingering.as_raw_fd()));
        assert!(!lingers(accepted.as_raw_fd()));
        // The stream still works.
        use std::io::{Read, Write};
        (&lingering).write_all(b"x").unwrap();
        let mut byte = [0u8];
        (&accepted).read_exact(&mut byte).unwrap();
        assert_eq!(&byte, b"x");
    }
}
