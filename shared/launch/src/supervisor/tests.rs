//! The supervisor with real child processes (`sh -c`, `sleep`, `true`, `false`). Grace
//! periods are short; the tests assert how each child ended and what was said, never how long
//! anything took.

use super::*;
use dptco_os::process::{SIGKILL, SIGTERM};
use std::process::Command;
use std::sync::Mutex;

/// A child's exit as recorded: label, exit code, signal.
type Recorded = (String, Option<i32>, Option<i32>);

/// Everything a run said, in order.
#[derive(Default)]
struct Recorder {
    lines: Mutex<Vec<(String, String)>>,
    notices: Mutex<Vec<String>>,
    exits: Mutex<Vec<Recorded>>,
}

impl Output for Recorder {
    fn child_line(&self, child: &str, line: &str) {
        let mut lines = self.lines.lock().unwrap();
        lines.push((child.to_owned(), line.to_owned()));
    }

    fn notice(&self, text: &str) {
        self.notices.lock().unwrap().push(text.to_owned());
    }

    fn exited(&self, child: &str, exit: &Exit) {
        let mut exits = self.exits.lock().unwrap();
        exits.push((child.to_owned(), exit.code(), exit.signal()));
    }
}

impl Recorder {
    fn lines_of(&self, child: &str) -> Vec<String> {
        let lines = self.lines.lock().unwrap();
        let of = lines.iter().filter(|(c, _)| c == child);
        of.map(|(_, l)| l.clone()).collect()
    }

    fn notices(&self) -> Vec<String> {
        self.notices.lock().unwrap().clone()
    }

    /// The exit code and signal of `child`'s one exit.
    fn exit_of(&self, child: &str) -> (Option<i32>, Option<i32>) {
        let exits = self.exits.lock().unwrap();
        let of: Vec<_> = exits.iter().filter(|(c, _, _)| c == child).collect();
        assert_eq!(of.len(), 1, "{child} exited {} times: {exits:?}", of.len());
        (of[0].1, of[0].2)
    }
}

fn sh(script: &str) -> Command {
    let mut command = Command::new("sh");
    command.arg("-c").arg(script);
    command
}

fn sleeper() -> Command {
    let mut command = Command::new("sleep");
    command.arg("30");
    command
}

/// A supervisor with a short grace period, recording into the returned recorder.
fn supervisor(ask: Option<i32>) -> (Supervisor, Arc<Recorder>) {
    let recorder = Arc::new(Recorder::default());
    let policy = StopPolicy {
        grace: Duration::from_millis(100),
        ask,
        kill_after: None,
    };
    let supervisor = Supervisor::new(policy, recorder.clone()).unwrap();
    (supervisor, recorder)
}

/// Starts every spec in order; panics if one does not start.
async fn start_all(mut supervisor: Supervisor, specs: Vec<ChildSpec>) -> Supervisor {
    for spec in specs {
        supervisor = supervisor.start(spec).await.unwrap();
    }
    supervisor
}

#[tokio::test]
async fn children_that_exit_well_end_the_run_well_and_their_lines_are_forwarded() {
    let (supervisor, recorder) = supervisor(None);
    let specs = vec![
        ChildSpec::new(
            "talker",
            sh("echo out; echo err >&2; printf 'no end of line'"),
        ),
        ChildSpec::new("quiet", Command::new("true")),
    ];
    start_all(supervisor, specs).await.wait().await.unwrap();
    let mut talker = recorder.lines_of("talker");
    talker.sort();
    assert_eq!(talker, ["err", "no end of line", "out"]);
    assert!(recorder.lines_of("quiet").is_empty());
    assert_eq!(recorder.exit_of("talker"), (Some(0), None));
    assert_eq!(recorder.exit_of("quiet"), (Some(0), None));
    assert!(recorder.notices().is_empty(), "{:?}", recorder.notices());
}

#[tokio::test]
async fn the_first_failure_is_named_and_the_others_are_killed_after_the_grace() {
    let (supervisor, recorder) = supervisor(None);
    let specs = vec![
        ChildSpec::new("agent 0", sleeper()),
        ChildSpec::new("agent 1", sh("exit 3")),
        ChildSpec::new("agent 2", sleeper()),
    ];
    let err = start_all(supervisor, specs).await.wait().await.unwrap_err();
    match &err {
        SuperviseError::Failed { child, exit } => {
            assert_eq!(child, "agent 1");
            assert_eq!(exit.code(), Some(3));
        }
        other => panic!("unexpected {other:?}"),
    }
    assert_eq!(err.to_string(), "agent 1 failed (exit status: 3)");
    assert_eq!(
        recorder.notices(),
        ["agent 1 failed (exit status: 3); stopping the run"]
    );
    // Nobody asked them to stop: the kill after the grace period did.
    assert_eq!(recorder.exit_of("agent 0"), (None, Some(SIGKILL)));
    assert_eq!(recorder.exit_of("agent 2"), (None, Some(SIGKILL)));
}

#[tokio::test]
async fn a_child_killed_by_a_signal_is_a_failure() {
    let (supervisor, recorder) = supervisor(None);
    let specs = vec![ChildSpec::new("victim", sh("kill -9 $$"))];
    let err = start_all(supervisor, specs).await.wait().await.unwrap_err();
    assert!(
        matches!(&err, SuperviseError::Failed { child, exit }
            if child == "victim" && exit.signal() == Some(SIGKILL) && !exit.success()),
        "{err:?}"
    );
    assert_eq!(err.to_string(), "victim failed (signal: 9 (SIGKILL))");
    assert_eq!(
        recorder.notices(),
        ["victim failed (signal: 9 (SIGKILL)); stopping the run"]
    );
}

#[tokio::test]
async fn a_child_that_ignores_the_asked_signal_is_killed_after_the_grace() {
    let (supervisor, recorder) = supervisor(Some(SIGTERM));
    let stubborn = "trap '' TERM; echo ignoring; while :; do sleep 0.05; done";
    let specs = vec![
        // The ready line says the trap is in place before anything fails.
        ChildSpec::new("stubborn", sh(stubborn)).ready_line("ignoring", "ignoring SIGTERM"),
        ChildSpec::new("polite", sleeper()),
        ChildSpec::new("failing", Command::new("false")),
    ];
    let err = start_all(supervisor, specs).await.wait().await.unwrap_err();
    assert!(
        matches!(&err, SuperviseError::Failed { child, exit }
            if child == "failing" && exit.code() == Some(1)),
        "{err:?}"
    );
    assert_eq!(recorder.exit_of("polite"), (None, Some(SIGTERM)));
    assert_eq!(recorder.exit_of("stubborn"), (None, Some(SIGKILL)));
    assert!(recorder.lines_of("stubborn").is_empty());
}

#[tokio::test]
async fn the_ready_line_is_awaited_before_the_next_child_starts() {
    let flag = std::env::temp_dir().join(format!("dptco-launch-ready-{}", std::process::id()));
    let _ = std::fs::remove_file(&flag);
    let flag_text = flag.display().to_string();
    let (supervisor, recorder) = supervisor(None);
    // The first child makes the file only after a while, then says it is ready; the second
    // fails unless the file is there.
    let first = format!("sleep 0.3; touch '{flag_text}'; echo ready now; echo later");
    let specs = vec![
        ChildSpec::new("first", sh(&first)).ready_line("ready", "making the file"),
        ChildSpec::new("second", sh(&format!("test -f '{flag_text}'"))),
    ];
    let outcome = start_all(supervisor, specs).await.wait().await;
    let _ = std::fs::remove_file(&flag);
    outcome.unwrap();
    assert_eq!(recorder.exit_of("second"), (Some(0), None));
    // The ready line is taken, the others are forwarded.
    assert_eq!(recorder.lines_of("first"), ["later"]);
}

#[tokio::test]
async fn a_child_that_exits_before_its_ready_line_stops_the_start() {
    let (supervisor, recorder) = supervisor(None);
    let supervisor = start_all(supervisor, vec![ChildSpec::new("earlier", sleeper())]).await;
    let spec = ChildSpec::new("coordinator", sh("echo almost; exit 2"))
        .ready_line("dptco-services-ready", "creating the run's services");
    let err = match supervisor.start(spec).await {
        Err(e) => e,
        Ok(_) => panic!("a child that never printed its ready line was taken as ready"),
    };
    match &err {
        SuperviseError::NotReady {
            child,
            awaited,
            exit,
        } => {
            assert_eq!(child, "coordinator");
            assert_eq!(awaited, "creating the run's services");
            assert_eq!(exit.code(), Some(2));
        }
        other => panic!("unexpected {other:?}"),
    }
    assert_eq!(
        err.to_string(),
        "coordinator stopped before creating the run's services (exit status: 2)"
    );
    assert_eq!(recorder.lines_of("coordinator"), ["almost"]);
    // The child started earlier is killed at once; no failure notice (the error says it all).
    assert_eq!(recorder.exit_of("earlier"), (None, Some(SIGKILL)));
    assert!(recorder.notices().is_empty(), "{:?}", recorder.notices());
}

#[tokio::test]
async fn a_successful_exit_before_the_ready_line_is_not_ready_either() {
    let (supervisor, _recorder) = supervisor(None);
    let spec = ChildSpec::new("recorder", Command::new("true")).ready_line("attached", "attaching");
    let err = match supervisor.start(spec).await {
        Err(e) => e,
        Ok(_) => panic!("`true` was taken as ready"),
    };
    assert!(
        matches!(&err, SuperviseError::NotReady { child, exit, .. }
            if child == "recorder" && exit.success()),
        "{err:?}"
    );
}

#[tokio::test]
async fn a_hook_takes_the_lines_it_wants_and_the_rest_are_forwarded() {
    let (supervisor, recorder) = supervisor(None);
    let taken = Arc::new(Mutex::new(Vec::new()));
    let seen = taken.clone();
    let spec = ChildSpec::new(
        "coordinator",
        sh("echo progress 1; echo plain; echo progress 2"),
    )
    .stdout_hook(move |line| {
        let progress = line.starts_with("progress");
        if progress {
            seen.lock().unwrap().push(line.to_owned());
        }
        progress
    });
    start_all(supervisor, vec![spec])
        .await
        .wait()
        .await
        .unwrap();
    assert_eq!(*taken.lock().unwrap(), ["progress 1", "progress 2"]);
    assert_eq!(recorder.lines_of("coordinator"), ["plain"]);
}

#[tokio::test]
async fn a_command_that_cannot_start_stops_the_others() {
    let (supervisor, recorder) = supervisor(None);
    let supervisor = start_all(supervisor, vec![ChildSpec::new("coordinator", sleeper())]).await;
    let missing = "/nonexistent/dptco-no-such-agent";
    let err = match supervisor
        .start(ChildSpec::new("agent 0", Command::new(missing)))
        .await
    {
        Err(e) => e,
        Ok(_) => panic!("a missing program started"),
    };
    match &err {
        SuperviseError::Spawn {
            child,
            program,
            cause,
        } => {
            assert_eq!(child, "agent 0");
            assert_eq!(program, std::path::Path::new(missing));
            assert_eq!(cause.kind(), std::io::ErrorKind::NotFound);
        }
        other => panic!("unexpected {other:?}"),
    }
    assert!(
        err.to_string()
            .starts_with(&format!("cannot start agent 0 ({missing}): ")),
        "{err}"
    );
    assert_eq!(recorder.exit_of("coordinator"), (None, Some(SIGKILL)));
}

#[tokio::test]
async fn output_that_is_not_utf8_is_forwarded_and_does_not_stop_the_rest() {
    let (supervisor, recorder) = supervisor(None);
    let spec = ChildSpec::new("noisy", sh("printf 'a\\377b\\n'; echo after"));
    start_all(supervisor, vec![spec])
        .await
        .wait()
        .await
        .unwrap();
    assert_eq!(recorder.lines_of("noisy"), ["a\u{fffd}b", "after"]);
}
