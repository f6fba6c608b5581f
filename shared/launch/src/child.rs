//! One child: what the launcher prepares ([`ChildSpec`]), how it ended ([`Exit`]), and the
//! tasks that run it: one waits for it (and signals it when the run stops), two forward its
//! standard output and error line by line.

use crate::error::SuperviseError;
use crate::supervisor::Output;
use std::fmt;
use std::os::unix::process::ExitStatusExt;
use std::path::PathBuf;
use std::process::{ExitStatus, Stdio};
use std::sync::Arc;
use std::time::Duration;
use tokio::io::{AsyncBufReadExt, AsyncRead, BufReader};
use tokio::sync::{mpsc, oneshot, watch};
use tokio::task::JoinHandle;

/// How long a child's exit waits for the rest of its output to be forwarded: a process it
/// left behind may hold its pipes open.
const DRAIN: Duration = Duration::from_secs(1);

/// A hook on a child's standard output: returns whether it took the line (then it is not
/// forwarded).
type Hook = Box<dyn FnMut(&str) -> bool + Send>;

/// One child of a run: its label (`coordinator`, `agent 3`), its prepared command (program,
/// arguments, environment, placement) and what the supervisor watches for on its standard
/// output. The supervisor sets the standard streams (no input; output and error forwarded)
/// and kills the child if it is dropped.
pub struct ChildSpec {
    label: String,
    command: std::process::Command,
    ready: Option<(String, String)>,
    hook: Option<Hook>,
}

impl ChildSpec {
    /// The child `label`, started with `command`.
    pub fn new(label: impl Into<String>, command: std::process::Command) -> Self {
        ChildSpec {
            label: label.into(),
            command,
            ready: None,
            hook: None,
        }
    }

    /// The child is ready once it prints a line that starts with `marker` on its standard
    /// output; [`crate::Supervisor::start`] waits for it. Such lines are not forwarded.
    /// `awaited` says what the line means ("creating the run's services"), for the error of a
    /// child that exits before it ([`SuperviseError::NotReady`]).
    pub fn ready_line(mut self, marker: impl Into<String>, awaited: impl Into<String>) -> Self {
        self.ready = Some((marker.into(), awaited.into()));
        self
    }

    /// `hook` sees every line of the child's standard output but its ready lines; a line for
    /// which it returns `true` is taken, not forwarded (a progress report, say).
    pub fn stdout_hook(mut self, hook: impl FnMut(&str) -> bool + Send + 'static) -> Self {
        self.hook = Some(Box::new(hook));
        self
    }

    /// The child's label.
    pub fn label(&self) -> &str {
        &self.label
    }
}

/// How a child ended.
#[derive(Debug)]
pub enum Exit {
    /// Its exit status: a code, or the signal that killed it.
    Status(ExitStatus),
    /// Waiting for it failed: how it ended is not known.
    Unknown(std::io::Error),
}

impl Exit {
    /// Whether it exited with code 0.
    pub fn success(&self) -> bool {
        matches!(self, Exit::Status(s) if s.success())
    }

    /// Its exit code, if it exited by itself.
    pub fn code(&self) -> Option<i32> {
        match self {
            Exit::Status(s) => s.code(),
            Exit::Unknown(_) => None,
        }
    }

    /// The signal that killed it, if one did.
    pub fn signal(&self) -> Option<i32> {
        match self {
            Exit::Status(s) => s.signal(),
            Exit::Unknown(_) => None,
        }
    }
}

impl From<std::io::Result<ExitStatus>> for Exit {
    fn from(status: std::io::Result<ExitStatus>) -> Self {
        match status {
            Ok(s) => Exit::Status(s),
            Err(e) => Exit::Unknown(e),
        }
    }
}

/// `exit status: 2`, `signal: 9 (SIGKILL)`, or why waiting failed.
impl fmt::Display for Exit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Exit::Status(s) => write!(f, "{s}"),
            Exit::Unknown(e) => write!(f, "{e}"),
        }
    }
}

/// What the supervisor asks of its children, in increasing order of force.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) enum Stop {
    /// Keep running.
    Run,
    /// Send this signal (once).
    Ask(i32),
    /// Kill (`SIGKILL`).
    Kill,
}

/// How a child's tasks hear from and report to the supervisor.
pub(crate) struct Links {
    /// What the supervisor asks.
    pub(crate) stop: watch::Receiver<Stop>,
    /// Where the child's index and exit go once it has exited.
    pub(crate) exits: mpsc::UnboundedSender<(usize, Exit)>,
}

/// A child that was started.
pub(crate) struct Started {
    /// Its label.
    pub(crate) label: String,
    /// Its ready line's arrival (an error if its output ended first), and what it means.
    pub(crate) ready: Option<(oneshot::Receiver<()>, String)>,
}

/// Starts child `index` of `spec`, its lines forwarded to `output`; its exit will be sent on
/// `links.exits`.
pub(crate) fn spawn(
    spec: ChildSpec,
    index: usize,
    output: &Arc<dyn Output>,
    links: Links,
) -> Result<Started, SuperviseError> {
    let ChildSpec {
        label,
        command,
        ready,
        hook,
    } = spec;
    let program = PathBuf::from(command.get_program());
    let mut command = tokio::process::Command::from(command);
    command
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .kill_on_drop(true);
    let mut child = command.spawn().map_err(|cause| SuperviseError::Spawn {
        child: label.clone(),
        program,
        cause,
    })?;
    let name: Arc<str> = Arc::from(label.as_str());
    let (ready_tx, awaited) = match ready {
        Some((marker, awaited)) => {
            let (tx, rx) = oneshot::channel();
            (Some((marker, Some(tx))), Some((rx, awaited)))
        }
        None => (None, None),
    };
    let stdout_watch = Watch {
        ready: ready_tx,
        hook,
    };
    let forwarders = [
        child.stdout.take().map(|out| {
            let (name, output) = (name.clone(), output.clone());
            tokio::spawn(forward(name, out, output, stdout_watch))
        }),
        child.stderr.take().map(|err| {
            let (name, output) = (name.clone(), output.clone());
            tokio::spawn(forward(name, err, output, Watch::none()))
        }),
    ];
    tokio::spawn(watch_child(child, index, links, forwarders));
    Ok(Started {
        label,
        ready: awaited,
    })
}

/// What a forwarder watches for in a stream.
struct Watch {
    /// The ready line's start, and where to say it came (spent at the first one).
    ready: Option<(String, Option<oneshot::Sender<()>>)>,
    hook: Option<Hook>,
}

impl Watch {
    /// Nothing: every line is forwarded.
    fn none() -> Self {
        Watch {
            ready: None,
            hook: None,
        }
    }

    /// Whether `line` is taken here instead of forwarded.
    fn takes(&mut self, line: &str) -> bool {
        if let Some((marker, tx)) = &mut self.ready {
            if line.starts_with(marker.as_str()) {
                if let Some(tx) = tx.take() {
                    let _ = tx.send(());
                }
                return true;
            }
        }
        self.hook.as_mut().is_some_and(|hook| hook(line))
    }
}

/// Forwards each line of `stream` to `output` as a line of child `label`, but those `watch`
/// takes. Bytes that are not UTF-8 are replaced, so that one bad line does not stop the
/// forwarding (the child would then block on a full pipe).
async fn forward(
    label: Arc<str>,
    stream: impl AsyncRead + Unpin,
    output: Arc<dyn Output>,
    mut watch: Watch,
) {
    let mut reader = BufReader::new(stream);
    let mut bytes = Vec::new();
    loop {
        bytes.clear();
        match reader.read_until(b'\n', &mut bytes).await {
            Ok(0) | Err(_) => return,
            Ok(_) => {}
        }
        let line = bytes.strip_suffix(b"\n").unwrap_or(&bytes);
        let line = line.strip_suffix(b"\r").unwrap_or(line);
        let line = String::from_utf8_lossy(line);
        if !watch.takes(&line) {
            output.child_line(&label, &line);
        }
    }
}

/// Waits for `child` to exit, signalling it when the supervisor asks; then gives its
/// forwarders [`DRAIN`] to finish (so that its last lines come before its exit is reported)
/// and sends its exit.
async fn watch_child(
    mut child: tokio::process::Child,
    index: usize,
    mut links: Links,
    forwarders: [Option<JoinHandle<()>>; 2],
) {
    let mut done = Stop::Run;
    let status = loop {
        tokio::select! {
            status = child.wait() => break status,
            asked = next_stop(&mut links.stop, done) => {
                done = asked;
                match asked {
                    Stop::Run => {}
                    Stop::Ask(signal) => {
                        // Not reaped yet (the wait above has not returned): the id is its own.
                        if let Some(pid) = child.id() {
                            let _ = dptco_os::process::signal(pid as i32, signal);
                        }
                    }
                    Stop::Kill => {
                        let _ = child.start_kill();
                        break child.wait().await;
                    }
                }
            }
        }
    };
    let _ = tokio::time::timeout(DRAIN, async {
        for forwarder in forwarders.into_iter().flatten() {
            let _ = forwarder.await;
        }
    })
    .await;
    let _ = links.exits.send((index, Exit::from(status)));
}

/// Resolves with the supervisor's request once it is more than `done` (never if the
/// supervisor is gone).
async fn next_stop(rx: &mut watch::Receiver<Stop>, done: Stop) -> Stop {
    loop {
        let asked = *rx.borrow_and_update();
        if asked > done {
            return asked;
        }
        if rx.changed().await.is_err() {
            std::future::pending::<()>().await;
        }
    }
}
