//! The handoff floor: the least a round of `N + 1` processes can cost on this machine.
//!
//! The same processes as the other floors, but no exchange at all: the coordinator wakes agent
//! 0, agent `i` wakes agent `i + 1`, the last agent wakes the coordinator. Each wake-up is one
//! byte written to a FIFO the next process blocks reading, so a round is `N + 1` blocking
//! reads, `N + 1` writes and, on one core, `N + 1` context switches: the "handful of context
//! switches" below which no lockstep round can go, whatever the transport.
//!
//! The FIFOs live in a directory of the run's own and are opened read-write, which on Linux
//! never blocks, so no opening order can deadlock. A byte `1` is a round, `0` the stop, which
//! every agent passes on before it exits.

use super::{run_dir, Plan, RunDir, Spawn, WAIT};
use crate::procs::Memory;
use anyhow::{bail, Context, Result};
use std::fs::File;
use std::io::{Read, Write};
use std::os::unix::ffi::OsStrExt;
use std::os::unix::io::AsRawFd;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const ROUND: u8 = 1;
const STOP: u8 = 0;

/// FIFO read by agent `i` (`i = n`: the coordinator's).
fn fifo(dir: &Path, i: usize) -> PathBuf {
    dir.join(format!("p{i}"))
}

fn make_fifo(path: &Path) -> Result<()> {
    let c = std::ffi::CString::new(path.as_os_str().as_bytes())?;
    // SAFETY: a valid NUL-terminated path.
    if unsafe { libc::mkfifo(c.as_ptr(), 0o600) } != 0 {
        return Err(std::io::Error::last_os_error())
            .with_context(|| format!("cannot make {}", path.display()));
    }
    Ok(())
}

fn open(path: &Path) -> Result<File> {
    std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(path)
        .with_context(|| format!("cannot open {}", path.display()))
}

/// Blocks until `file` is readable or `timeout` passes.
fn wait_readable(file: &File, timeout: Duration) -> Result<()> {
    let mut pfd = libc::pollfd {
        fd: file.as_raw_fd(),
        events: libc::POLLIN,
        revents: 0,
    };
    let ms = timeout.as_millis().min(i32::MAX as u128) as i32;
    // SAFETY: one valid `pollfd`.
    match unsafe { libc::poll(&mut pfd, 1, ms) } {
        0 => bail!("no handoff within {timeout:?}: an agent died"),
        n if n < 0 => Err(std::io::Error::last_os_error().into()),
        _ => Ok(()),
    }
}

/// Coordinator side; returns the wall time of the timed rounds and the agents' memory.
pub fn coordinator(plan: &Plan, spawn: Spawn) -> Result<(Duration, Vec<Memory>)> {
    let n = plan.n();
    let run_dir = RunDir::create(&plan.run)?;
    let dir = run_dir.path();
    for i in 0..=n {
        make_fifo(&fifo(dir, i))?;
    }
    let mut first = open(&fifo(dir, 0))?;
    let mut back = open(&fifo(dir, n))?;
    let agents = spawn()?;
    let mut byte = [0u8; 1];
    let mut round = |value: u8| -> Result<u8> {
        first.write_all(&[value])?;
        wait_readable(&back, WAIT)?;
        back.read_exact(&mut byte)?;
        Ok(byte[0])
    };
    // One round before the clock starts: every agent has opened its FIFOs.
    round(ROUND)?;
    let start = Instant::now();
    for _ in 0..plan.rounds {
        if round(ROUND)? != ROUND {
            bail!("the handoff ring returned a stop");
        }
    }
    let wall = start.elapsed();
    let memory = agents.memory();
    round(STOP)?;
    agents.wait()?;
    Ok((wall, memory))
}

/// Agent side.
pub fn agent(plan: &Plan, index: usize) -> Result<()> {
    let dir = run_dir(&plan.run);
    let mut input = open(&fifo(&dir, index))?;
    let mut next = open(&fifo(&dir, index + 1))?;
    let mut byte = [0u8; 1];
    loop {
        wait_readable(&input, WAIT)?;
        input.read_exact(&mut byte)?;
        next.write_all(&byte)?;
        if byte[0] == STOP {
            return Ok(());
        }
    }
}
