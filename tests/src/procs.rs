//! Processes of a run under a test's control: [`Proc`] (a child whose output is collected
//! by threads, killed on drop), [`RunGuard`] (kills what is left of a run on drop), the pids
//! of a run's processes, and a run's processes started by hand, without the launcher, over
//! either transport ([`Link`]).

use crate::{bin, pids_with, run_pids, try_signal, wait_until, LIMIT};
use std::ffi::OsStr;
use std::io::Read;
use std::path::{Path, PathBuf};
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
    /// Starts `command` with its stdin closed and its output collected.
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

    /// The process id.
    pub fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    /// What the process wrote to stdout so far.
    pub fn stdout(&self) -> String {
        self.stdout.lock().unwrap().clone()
    }

    /// What the process wrote to stderr so far.
    pub fn stderr(&self) -> String {
        self.stderr.lock().unwrap().clone()
    }

    /// Waits, at most [`LIMIT`], for a whole line of stdout that starts with `prefix`, and
    /// returns it; panics with the process's stderr if none comes.
    pub fn wait_line(&self, prefix: &str) -> String {
        let mut line = None;
        let found = wait_until(LIMIT, || {
            let text = self.stdout();
            line = text
                .split_inclusive('\n')
                .filter(|l| l.ends_with('\n'))
                .map(str::trim_end)
                .find(|l| l.starts_with(prefix))
                .map(str::to_owned);
            line.is_some()
        });
        assert!(
            found,
            "no line `{prefix}...` on stdout within {LIMIT:?}: {}",
            self.stderr()
        );
        line.unwrap()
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

/// `coordinator launch --scenario .. --out .. --run .. --quiet extra..`.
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

/// How the processes of a run started by hand reach each other.
#[derive(Debug, Clone)]
pub enum Link {
    /// iceoryx2 on this host (the default transport).
    Iceoryx2,
    /// zenoh over TCP: the coordinator listens on `endpoint`, the agents connect to it, all
    /// with the run key in `key`.
    Zenoh {
        /// `tcp/<address>:<port>`.
        endpoint: String,
        /// A run key file ([`key_file`]).
        key: PathBuf,
    },
}

impl Link {
    /// zenoh on a free loopback port, with a new run key in `dir`.
    pub fn zenoh(dir: &Path) -> Link {
        Link::Zenoh {
            endpoint: free_endpoint().0,
            key: key_file(dir),
        }
    }

    /// The port of a zenoh link.
    pub fn port(&self) -> Option<u16> {
        match self {
            Link::Iceoryx2 => None,
            Link::Zenoh { endpoint, .. } => endpoint.rsplit(':').next()?.parse().ok(),
        }
    }
}

/// `coordinator run` of `scenario` into `out` for run `run` over `link`, `extra` flags last.
pub fn coordinator_command(
    scenario: &Path,
    out: &Path,
    run: &str,
    link: &Link,
    extra: &[&str],
) -> Command {
    let mut command = Command::new(bin("coordinator"));
    command.arg("run");
    common_args(&mut command, scenario, out, run);
    if let Link::Zenoh { endpoint, key } = link {
        command
            .args(["--transport", "zenoh", "--listen", endpoint, "--run-key"])
            .arg(key);
    }
    command.args(extra);
    command
}

/// `agent --id ID` of `scenario` into `out` for run `run` over `link`, `extra` flags last.
pub fn agent_command(
    scenario: &Path,
    out: &Path,
    run: &str,
    id: u32,
    link: &Link,
    extra: &[&str],
) -> Command {
    let mut command = Command::new(bin("agent"));
    command.args(["--id", &id.to_string()]);
    common_args(&mut command, scenario, out, run);
    if let Link::Zenoh { endpoint, key } = link {
        command
            .args(["--transport", "zenoh", "--connect", endpoint, "--run-key"])
            .arg(key);
    }
    command.args(extra);
    command
}

/// The flags every process of a run started by hand shares.
fn common_args(command: &mut Command, scenario: &Path, out: &Path, run: &str) {
    command
        .arg("--scenario")
        .arg(scenario)
        .args([OsStr::new("--run"), OsStr::new(run), OsStr::new("--out")])
        .arg(out);
}

/// Waits until a `coordinator run` says its services exist (iceoryx2) or its session is open
/// (zenoh); panics with its stderr if it does not.
pub fn wait_ready(coordinator: &Proc) {
    coordinator.wait_line("dptco-services-ready");
}

/// An endpoint on loopback whose port was free a moment ago, and the port.
pub fn free_endpoint() -> (String, u16) {
    let socket = std::net::TcpListener::bind("127.0.0.1:0").expect("bind a loopback port");
    let port = socket.local_addr().expect("its address").port();
    (format!("tcp/127.0.0.1:{port}"), port)
}

/// A run key file in `dir`, written by `coordinator keygen`.
pub fn key_file(dir: &Path) -> PathBuf {
    std::fs::create_dir_all(dir).expect("create the key's directory");
    let path = dir.join("run.key");
    let o = crate::coordinator(&["keygen", "--out", path.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    path
}

/// Nothing of the run is left ([`assert_nothing_left`](crate::assert_nothing_left)) and,
/// over zenoh, no session listens on its port any more.
pub fn assert_nothing_left_over(run: &str, link: &Link, what: &str) {
    crate::assert_nothing_left(run, what);
    if let Some(port) = link.port() {
        assert!(
            std::net::TcpListener::bind(("127.0.0.1", port)).is_ok(),
            "{what}: something still listens on the run's port {port}"
        );
    }
}
