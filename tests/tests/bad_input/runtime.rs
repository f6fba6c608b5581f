//! Bad runtime fields and flags: error-controlled ticks' tolerances and schemes, the hold
//! policy's fields, the pace and the late policy, the round protocol, a zenoh run without a
//! key or an endpoint. Each is refused with exit code 2, naming the file and the field (or the
//! flag), before any process of the run starts.

use dptco_tests::*;
use std::process::Command;

#[test]
fn bad_step_tolerances_and_schemes_are_refused_naming_the_field() {
    let cases: [(&str, &str, &str, &[&str]); 7] = [
        (
            "rtol-zero",
            "rtol = 0.0",
            "dp54",
            &["schedule.rtol", "[1e-13, 1)"],
        ),
        ("rtol-negative", "rtol = -1e-6", "dp54", &["schedule.rtol"]),
        ("rtol-nan", "rtol = nan", "dp54", &["schedule.rtol"]),
        (
            "rtol-tiny",
            "rtol = 1e-14",
            "dp54",
            &["schedule.rtol", "rounding"],
        ),
        (
            "atol-zero",
            "atol = 0.0",
            "dp54",
            &["schedule.atol", "positive"],
        ),
        (
            "no-pair",
            "rtol = 1e-6",
            "rk4",
            &["schedule.scheme", "embedded error estimate", "rk4"],
        ),
        (
            "first-step",
            "first_step = inf",
            "dp54",
            &["schedule.first_step"],
        ),
    ];
    for (label, line, scheme, words) in cases {
        a_bad_tolerance_is_refused(label, line, scheme, words);
    }
    a_tolerance_without_the_adaptive_spacing_is_refused();
}

/// `coordinator simulate` refuses the shipped ring with the adaptive spacing, `line` added to
/// its schedule and `scheme`, naming `scenario.toml` and every one of `words`.
fn a_bad_tolerance_is_refused(label: &str, line: &str, scheme: &str, words: &[&str]) {
    let dir = scenario_copy("quadratic-ring6", &format!("adaptive-bad-{label}"));
    let file = dir.join("scenario.toml");
    edit(
        &file,
        "spacing = \"uniform-s\"",
        &format!("spacing = \"adaptive\"\n{line}"),
    );
    edit(&file, "scheme = \"rk4\"", &format!("scheme = \"{scheme}\""));
    let out = scratch(&format!("adaptive-bad-{label}-out"));
    let o = coordinator(&[
        "simulate",
        "--scenario",
        dir.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success(), "{label} was accepted");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("scenario.toml"), "{label}: {err}");
    for w in words {
        assert!(err.contains(w), "{label}: {w:?} missing from {err}");
    }
}

/// A tolerance without the adaptive spacing is refused too.
fn a_tolerance_without_the_adaptive_spacing_is_refused() {
    let dir = scenario_copy("quadratic-ring6", "adaptive-bad-fixed-rtol");
    edit(
        &dir.join("scenario.toml"),
        "spacing = \"uniform-s\"",
        "spacing = \"uniform-s\"\nrtol = 1e-6",
    );
    let out = scratch("adaptive-bad-fixed-rtol-out");
    let o = coordinator(&[
        "simulate",
        "--scenario",
        dir.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("schedule.rtol") && err.contains("adaptive"),
        "{err}"
    );
}

#[test]
fn bad_hold_fields_are_refused_naming_file_and_field() {
    let cases = [
        (
            "policy = \"hold\"",
            "end.hold_until",
            "needs a time to hold until",
        ),
        (
            "policy = \"hold\"\nhold_until = 0.5",
            "end.hold_until",
            "must be a finite time past t0 + T",
        ),
        (
            "policy = \"hold\"\nhold_until = 2.0\nhold_step = 1e-12",
            "end.hold_step",
            "at least the spacing of the last tick",
        ),
        (
            "policy = \"stop\"\nhold_until = 2.0",
            "end.hold_until",
            "only used with end.policy = \"hold\"",
        ),
        (
            "policy = \"hold\"\nhold_until = 1e9\nhold_step = 1e-5",
            "end.hold_until",
            "hold ticks",
        ),
    ];
    for (end, field, words) in cases {
        let dir = scenario_copy("paper-example1", "hold-bad");
        let file = dir.join("scenario.toml");
        edit(&file, "policy = \"stop\"", end);
        let out = scratch("hold-bad");
        let o = coordinator(&[
            "simulate",
            "--scenario",
            dir.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{end}: {err}");
        assert!(
            err.contains(&format!("{}: field `{field}`", file.display())),
            "{end}: {err}"
        );
        assert!(err.contains(words), "{end}: {words:?} not in {err}");
    }
}

#[test]
fn a_bad_pace_is_refused_naming_the_flag() {
    let out = scratch("pace-bad");
    let run = run_id("badpace");
    let o = launch(
        &scenario("quadratic-ring6"),
        &out,
        &run,
        &["--pace", "realtime:fast"],
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("--pace") && stderr.contains("realtime:SPEED"),
        "{stderr}"
    );
    assert_nothing_left(&run, "after a refused pace");
}

#[test]
fn an_unknown_late_policy_is_refused_naming_the_file_and_the_choices() {
    let dir = scenario_copy("quadratic-ring6", "pace-bad-policy");
    let file = dir.join("scenario.toml");
    let text = std::fs::read_to_string(&file).unwrap();
    std::fs::write(&file, format!("{text}\n[runtime]\non_late = \"stop\"\n")).unwrap();
    let out = scratch("pace-bad-policy-out");
    let run = run_id("badpolicy");
    let o = launch(&dir, &out, &run, &["--pace", "realtime"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    for word in ["scenario.toml", "on_late", "`report`", "`deadline`"] {
        assert!(stderr.contains(word), "`{word}` missing: {stderr}");
    }
    assert_nothing_left(&run, "after a refused late policy");
}

/// Without a run key, or without `--connect`/`--listen`, a zenoh process is refused as bad
/// input (exit code 2) before it opens a session.
#[test]
fn a_zenoh_run_without_a_key_or_an_endpoint_is_refused() {
    let quad = scenario("quadratic-ring6");
    let out = scratch("znokey");
    let (endpoint, _) = free_endpoint();
    let mut run = Command::new(bin("coordinator"));
    run.arg("run")
        .arg("--scenario")
        .arg(&quad)
        .arg("--out")
        .arg(&out)
        .args([
            "--run",
            &run_id("znokey"),
            "--transport",
            "zenoh",
            "--listen",
            &endpoint,
        ])
        .env_remove("DPTCO_RUN_KEY");
    let o = run.output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("needs a run key") && stderr.contains("keygen"),
        "{stderr}"
    );

    let o = Command::new(bin("agent"))
        .args(["--id", "1", "--transport", "zenoh", "--scenario"])
        .arg(&quad)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("--connect"), "{stderr}");

    let bad_key = out.join("bad.key");
    std::fs::write(&bad_key, "not a key\n").unwrap();
    let o = launch(
        &quad,
        &scratch("znokey-launch"),
        &run_id("znokey"),
        &[
            "--transport",
            "zenoh",
            "--run-key",
            bad_key.to_str().unwrap(),
        ],
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("bad.key") && stderr.contains("hexadecimal"),
        "{stderr}"
    );
    assert!(
        !stderr.contains("[agent "),
        "no process may start: {stderr}"
    );
}

/// An unknown `[runtime] protocol` is refused naming the file and the choices, and an unknown
/// `--protocol` naming the flag, before any process starts.
#[test]
fn an_unknown_protocol_is_refused_naming_the_file_or_the_flag() {
    let dir = scenario_copy("quadratic-ring6", "proto-bad");
    let file = dir.join("scenario.toml");
    let text = std::fs::read_to_string(&file).unwrap();
    std::fs::write(&file, format!("{text}\n[runtime]\nprotocol = \"stage\"\n")).unwrap();
    let out = scratch("proto-scenario-bad");
    let run = run_id("pt-bad");
    let o = launch(&dir, &out, &run, &["--quiet"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    for word in ["scenario.toml", "protocol", "`per-stage`", "`per-tick`"] {
        assert!(stderr.contains(word), "`{word}` missing: {stderr}");
    }
    assert_nothing_left(&run, "after a refused protocol");
    let o = launch(&dir, &out, &run, &["--protocol", "stage"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("--protocol"), "{stderr}");
}
