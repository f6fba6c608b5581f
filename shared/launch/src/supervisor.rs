//! [`Supervisor`]: the children of a run, started in order and waited for together, and the
//! stop of the run at the first failure or on a signal.

use crate::child::{self, ChildSpec, Exit, Links, Stop};
use crate::error::SuperviseError;
use std::sync::Arc;
use std::time::Duration;
use tokio::signal::unix::{signal, Signal, SignalKind};
use tokio::sync::{mpsc, oneshot, watch};
use tokio::time::Instant;

/// Where the lines of a supervised run go. Called from the supervisor's tasks, one line at a
/// time.
pub trait Output: Send + Sync + 'static {
    /// A line child `child` wrote on its standard output or error (without its end of line),
    /// unless it was a ready line or the child's hook took it.
    fn child_line(&self, child: &str, line: &str);

    /// One of the supervisor's own lines: a failure, an interruption, the stop of the run.
    fn notice(&self, text: &str);

    /// Child `child` exited, as `exit` says. Nothing by default.
    fn exited(&self, child: &str, exit: &Exit) {
        let _ = (child, exit);
    }
}

/// How the other children are stopped after the first failure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StopPolicy {
    /// How long they get to exit by themselves before they are killed (`SIGKILL`).
    pub grace: Duration,
    /// A signal sent to each of them at the first failure, at the start of the grace period
    /// (e.g. `SIGTERM`); `None` leaves them to notice by themselves.
    pub ask: Option<i32>,
    /// The child whose exit ends the grace period: once the run has failed and this child
    /// has exited, the others are killed at once (a run restarted from its checkpoint needs
    /// nothing more from them once its coordinator has said what happened).
    pub kill_after: Option<&'static str>,
}

/// What the supervisor waits for.
enum Event {
    /// Child `.0` exited.
    Exit(usize, Exit),
    /// The grace period after the first failure is over.
    KillTime,
    /// `SIGINT` arrived.
    Interrupt,
    /// `SIGTERM` arrived.
    Terminate,
}

/// The children of a run. Start them with [`Supervisor::start`], in order, then
/// [`Supervisor::wait`]. Both take the supervisor and, on an error, return only once every
/// child started has exited.
pub struct Supervisor {
    policy: StopPolicy,
    output: Arc<dyn Output>,
    interrupt: Signal,
    terminate: Signal,
    exit_tx: mpsc::UnboundedSender<(usize, Exit)>,
    exit_rx: mpsc::UnboundedReceiver<(usize, Exit)>,
    stop: watch::Sender<Stop>,
    /// The label of every child started, by index.
    labels: Vec<String>,
    /// How many of them have not exited yet.
    running: usize,
    /// The run's failure, once there is one: from then on the children are being stopped.
    first: Option<SuperviseError>,
    /// When the children still running are killed.
    kill_at: Option<Instant>,
}

impl Supervisor {
    /// A supervisor with no child yet; handles `SIGINT` and `SIGTERM` from now on (so that
    /// one that arrives while the children start stops them). Call inside a tokio runtime.
    pub fn new(policy: StopPolicy, output: Arc<dyn Output>) -> Result<Self, SuperviseError> {
        let handler = |kind: SignalKind, name: &'static str| {
            signal(kind).map_err(|cause| SuperviseError::Signals {
                signal: name,
                cause,
            })
        };
        let interrupt = handler(SignalKind::interrupt(), "SIGINT")?;
        let terminate = handler(SignalKind::terminate(), "SIGTERM")?;
        let (exit_tx, exit_rx) = mpsc::unbounded_channel();
        Ok(Supervisor {
            policy,
            output,
            interrupt,
            terminate,
            exit_tx,
            exit_rx,
            stop: watch::Sender::new(Stop::Run),
            labels: Vec::new(),
            running: 0,
            first: None,
            kill_at: None,
        })
    }

    /// Starts `spec`'s child; with a ready line, returns once the child has printed it.
    ///
    /// Fails, after every child has exited, if the command cannot start or the child exits
    /// before its ready line (the others are then killed at once), or if meanwhile another
    /// child failed or a signal came (the run is stopped as [`Supervisor::wait`] would).
    pub async fn start(mut self, spec: ChildSpec) -> Result<Self, SuperviseError> {
        let index = self.labels.len();
        let links = Links {
            stop: self.stop.subscribe(),
            exits: self.exit_tx.clone(),
        };
        let started = match child::spawn(spec, index, &self.output, links) {
            Ok(started) => started,
            Err(e) => return Err(self.abandon(e).await),
        };
        self.labels.push(started.label);
        self.running += 1;
        match started.ready {
            Some((ready, awaited)) => self.await_ready(index, ready, awaited).await,
            None => Ok(self),
        }
    }

    /// Waits until every child has exited. `Ok` if all exited with code 0; otherwise the first
    /// failure, or the signal that stopped the run.
    pub async fn wait(mut self) -> Result<(), SuperviseError> {
        self.run_out().await;
        match self.first {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    /// Waits for child `index`'s ready line, handling the other events meanwhile.
    async fn await_ready(
        mut self,
        index: usize,
        mut ready: oneshot::Receiver<()>,
        awaited: String,
    ) -> Result<Self, SuperviseError> {
        // The child's output ended without the line: only its exit is still to come.
        let mut closed = false;
        loop {
            let event = tokio::select! {
                line = &mut ready, if !closed => match line {
                    Ok(()) => return Ok(self),
                    Err(_) => {
                        closed = true;
                        continue;
                    }
                },
                event = self.next_event() => event,
            };
            match event {
                // Its forwarders have finished, or were given up on: the line came or not.
                Event::Exit(i, exit) if i == index && (closed || ready.try_recv().is_err()) => {
                    self.running -= 1;
                    self.output.exited(&self.labels[i], &exit);
                    let child = self.labels[i].clone();
                    let error = SuperviseError::NotReady {
                        child,
                        awaited,
                        exit,
                    };
                    return Err(self.abandon(error).await);
                }
                Event::Exit(i, exit) if i == index => {
                    // Ready, then exited: an exit like any other.
                    self.on_event(Event::Exit(i, exit));
                    return match self.first {
                        None => Ok(self),
                        Some(_) => Err(self.stopped().await),
                    };
                }
                other => self.on_event(other),
            }
            if self.first.is_some() {
                return Err(self.stopped().await);
            }
        }
    }

    /// Kills every child at once for `error`, and returns it once all have exited.
    async fn abandon(mut self, error: SuperviseError) -> SuperviseError {
        self.first = Some(error);
        self.stop.send_replace(Stop::Kill);
        self.stopped().await
    }

    /// The run's failure, once every child has exited. Call only once there is one.
    async fn stopped(mut self) -> SuperviseError {
        self.run_out().await;
        match self.first {
            Some(e) => e,
            None => unreachable!("called once the run has failed; the failure is never cleared"),
        }
    }

    /// Handles events until every child has exited.
    async fn run_out(&mut self) {
        while self.running > 0 {
            let event = self.next_event().await;
            self.on_event(event);
        }
    }

    /// The next exit, the end of the grace period, or (while the run is not being stopped) a
    /// signal.
    async fn next_event(&mut self) -> Event {
        let live = self.first.is_none();
        let kill_at = self.kill_at;
        tokio::select! {
            // Never closed: `exit_tx` lives as long as `self`.
            Some((index, exit)) = self.exit_rx.recv() => Event::Exit(index, exit),
            () = tokio::time::sleep_until(kill_at.unwrap_or_else(Instant::now)), if kill_at.is_some() => {
                Event::KillTime
            }
            Some(()) = self.interrupt.recv(), if live => Event::Interrupt,
            Some(()) = self.terminate.recv(), if live => Event::Terminate,
        }
    }

    /// The first failure stops the run: the others get the grace period, then the kill; a
    /// signal kills them at once. Later failures and signals change nothing.
    fn on_event(&mut self, event: Event) {
        match event {
            Event::Exit(index, exit) => {
                self.running -= 1;
                let child = &self.labels[index];
                self.output.exited(child, &exit);
                let ends_grace = self.policy.kill_after == Some(child.as_str());
                if !exit.success() && self.first.is_none() {
                    self.output
                        .notice(&format!("{child} failed ({exit}); stopping the run"));
                    let child = child.clone();
                    self.first = Some(SuperviseError::Failed { child, exit });
                    self.kill_at = Some(Instant::now() + self.policy.grace);
                    if let Some(signal) = self.policy.ask {
                        self.stop.send_replace(Stop::Ask(signal));
                    }
                }
                if ends_grace && self.first.is_some() {
                    self.kill_at = None;
                    self.stop.send_replace(Stop::Kill);
                }
            }
            Event::KillTime => {
                self.kill_at = None;
                self.stop.send_replace(Stop::Kill);
            }
            Event::Interrupt => self.stop_now(SuperviseError::Interrupted, "interrupted"),
            Event::Terminate => self.stop_now(SuperviseError::Terminated, "terminated"),
        }
    }

    /// Stops the run for `why` (a signal, said as `word`): every child is killed at once.
    fn stop_now(&mut self, why: SuperviseError, word: &str) {
        self.output
            .notice(&format!("{word}: stopping every process of the run"));
        self.first = Some(why);
        self.stop.send_replace(Stop::Kill);
    }
}

#[cfg(test)]
mod tests;
