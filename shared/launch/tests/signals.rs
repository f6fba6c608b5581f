//! `SIGINT` and `SIGTERM` to the supervising process kill every child at once. A test binary
//! of its own: the signals go to the whole test process, which must hold no other
//! supervisor.

use dptco_launch::{ChildSpec, Exit, Output, StopPolicy, SuperviseError, Supervisor};
use dptco_os::process::{signal, SIGINT, SIGKILL, SIGTERM};
use std::process::Command;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The notices and the exits (label, signal) of a run.
#[derive(Default)]
struct Recorder {
    notices: Mutex<Vec<String>>,
    exits: Mutex<Vec<(String, Option<i32>)>>,
}

impl Output for Recorder {
    fn child_line(&self, _child: &str, _line: &str) {}

    fn notice(&self, text: &str) {
        self.notices.lock().unwrap().push(text.to_owned());
    }

    fn exited(&self, child: &str, exit: &Exit) {
        let mut exits = self.exits.lock().unwrap();
        exits.push((child.to_owned(), exit.signal()));
    }
}

/// Starts two sleeping children, sends `sig` to this process, and returns how the run ended
/// with what was recorded.
async fn signalled_run(sig: i32) -> (SuperviseError, Arc<Recorder>) {
    let recorder = Arc::new(Recorder::default());
    // A grace period longer than any test: a signal must not wait for it.
    let policy = StopPolicy {
        grace: Duration::from_secs(3600),
        ask: None,
        kill_after: None,
    };
    let mut supervisor = Supervisor::new(policy, recorder.clone()).unwrap();
    for label in ["coordinator", "agent 0"] {
        let mut sleep = Command::new("sleep");
        sleep.arg("30");
        let started = supervisor.start(ChildSpec::new(label, sleep)).await;
        supervisor = started.unwrap();
    }
    signal(std::process::id() as i32, sig).unwrap();
    let err = supervisor.wait().await.unwrap_err();
    (err, recorder)
}

#[tokio::test]
async fn sigint_and_sigterm_kill_every_child_at_once() {
    for (sig, word) in [(SIGINT, "interrupted"), (SIGTERM, "terminated")] {
        let (err, recorder) = signalled_run(sig).await;
        match (sig, &err) {
            (SIGINT, SuperviseError::Interrupted) | (SIGTERM, SuperviseError::Terminated) => {}
            _ => panic!("signal {sig} ended the run with {err:?}"),
        }
        assert_eq!(err.to_string(), word);
        assert_eq!(
            *recorder.notices.lock().unwrap(),
            [format!("{word}: stopping every process of the run")]
        );
        let mut exits = recorder.exits.lock().unwrap().clone();
        exits.sort();
        assert_eq!(
            exits,
            [
                ("agent 0".to_owned(), Some(SIGKILL)),
                ("coordinator".to_owned(), Some(SIGKILL))
            ]
        );
    }
}
