//! Processes of a run under a test's control: [`Proc`] (a child whose output is collected
//! by threads, killed on drop), [`RunGuard`] (kills what is left of a run on drop) and the
//! pids of a run's processes.

use crate::{bin, pids_with, run_pids, try_signal, wait_until};
use std::io::Read;
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// A child process whose stdout and stderr are collected by threads, so that it never blocks
/// on a full pipe. Killed on drop if still running.
pub struct Proc {
    child: Child,
    stdout: Arc<Mutex<String>>,
    stderr: Arc<Mutex<String>>,
    readers: Vec<JoinHandle<()>>,
    status: Option<ExitStatus>,
}

fn collect(stream: impl Read + Send + 'static, into: Arc<Mutex<String>>) -> JoinHandle<()> {
    std::thread::spawn(move || {
        let mut stream = stream;
        let mut buf = [0u8; 8192];
        while let Ok(n) = stream.read(&mut buf) {
            if n == 0 {
                break;
            }
            into.lock()
                .unwrap()
                .push_str(&String::from_utf8_lossy(&buf[..n]));
        }
    })
}

impl Proc {
    pub fn spawn(mut command: Command) -> Proc {
        let mut child = command
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start a process");
        let (stdout, stderr) = Default::default();
        let readers = vec![
            collect(child.stdout.take().unwrap(), Arc::clone(&stdout)),
            collect(child.stderr.take().unwrap(), Arc::clone(&stderr)),
        ];
        Proc {
            child,
            stdout,
            stderr,
            readers,
            status: None,
        }
    }

    pub fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    pub fn stdout(&self) -> String {
        self.stdout.lock().unwrap().clone()
    }

    pub fn stderr(&self) -> String {
        self.stderr.lock().unwrap().clone()
    }

    /// Waits, at most `limit`, until agent `id` has written more than `rows` rows of its
    /// trajectory in `out` (the run is under way); panics with this process's stderr if it
    /// does not get there.
    pub fn wait_for_rows(&self, out: &Path, id: u32, rows: usize, limit: Duration) {
        assert!(
            wait_until(limit, || crate::rows_written(out, id) > rows),
            "the run did not start (agent {id} wrote no more than {rows} rows in {limit:?}): {}",
            self.stderr()
        );
    }

    /// The exit status if the process exits within `limit`.
    pub fn wait_for(&mut self, limit: Duration) -> Option<ExitStatus> {
        let end = Instant::now() + limit;
        loop {
            if let Some(s) = self.child.try_wait().expect("wait") {
                self.status = Some(s);
                return Some(s);
            }
            if Instant::now() >= end {
                return None;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Waits for the exit (at most `limit`, then panics) and for the pipes to close.
    pub fn finish(&mut self, limit: Duration, what: &str) -> (ExitStatus, String) {
        let Some(status) = self.wait_for(limit) else {
            panic!("{what} still running after {limit:?}: {}", self.stderr());
        };
        for r in self.readers.drain(..) {
            let _ = r.join();
        }
        (status, self.stderr())
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.status.is_none() && matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Ends, on drop, every process still alive of a run started by this test (a failed assertion
/// must not leave processes behind), by pid, and cleans the run's shared memory.
pub struct RunGuard(pub String);

impl Drop for RunGuard {
    fn drop(&mut self) {
        for pid in run_pids(&self.0) {
            try_signal(pid, libc::SIGKILL);
        }
        wait_until(Duration::from_secs(5), || run_pids(&self.0).is_empty());
        let _ = dptco_iox::cleanup_run(&self.0);
    }
}

pub fn launch_command(scenario: &Path, out: &Path, run: &str, extra: &[&str]) -> Command {
    let mut command = Command::new(bin("coordinator"));
    command
        .arg("launch")
        .arg("--scenario")
        .arg(scenario)
        .arg("--out")
        .arg(out)
        .args(["--run", run, "--quiet"])
        .args(extra);
    command
}

/// The pid of agent `id` of a run.
pub fn agent_pid(run: &str, id: u32) -> i32 {
    let pids = pids_with(&["--id", &id.to_string(), "--run", run]);
    assert_eq!(pids.len(), 1, "exactly one process of agent {id}: {pids:?}");
    pids[0]
}

/// The pid of the coordinator (`coordinator run`) of a run.
pub fn coordinator_pid(run: &str) -> i32 {
    let pids = pids_with(&["run", "--run", run]);
    assert_eq!(pids.len(), 1, "exactly one coordinator process: {pids:?}");
    pids[0]
}
