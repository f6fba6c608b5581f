//! The open-file limit (`RLIMIT_NOFILE`) of this process, which every process it starts
//! inherits.

use std::io;

/// An open-file limit; `None` is unlimited (`RLIM_INFINITY`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OpenFileLimit {
    /// The soft limit, the one enforced.
    pub soft: Option<u64>,
    /// The hard limit, the most the soft one may be raised to without privilege.
    pub hard: Option<u64>,
}

fn finite(v: libc::rlim_t) -> Option<u64> {
    (v != libc::RLIM_INFINITY).then_some(v)
}

/// This process's open-file limit.
pub fn open_file_limit() -> io::Result<OpenFileLimit> {
    let mut limit = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes one `rlimit` through a valid pointer.
    if unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut limit) } != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(OpenFileLimit {
        soft: finite(limit.rlim_cur),
        hard: finite(limit.rlim_max),
    })
}

/// Sets this process's soft open-file limit to `soft`, keeping the hard limit.
pub fn set_soft_open_file_limit(soft: u64) -> io::Result<()> {
    let mut limit = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes one `rlimit` through a valid pointer.
    if unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut limit) } != 0 {
        return Err(io::Error::last_os_error());
    }
    limit.rlim_cur = soft;
    // SAFETY: setrlimit reads one `rlimit` through a valid pointer.
    if unsafe { libc::setrlimit(libc::RLIMIT_NOFILE, &limit) } != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_soft_limit_can_be_set_to_its_own_value() {
        let limit = open_file_limit().unwrap();
        assert!(
            limit.soft.is_some(),
            "a test process has a finite soft limit"
        );
        assert!(limit.hard.is_none_or(|h| limit.soft.unwrap() <= h));
        set_soft_open_file_limit(limit.soft.unwrap()).unwrap();
        assert_eq!(open_file_limit().unwrap(), limit);
    }
}
