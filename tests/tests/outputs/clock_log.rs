//! `coordinator simulate` with error-controlled ticks writes its whole tick log: `clock.csv`
//! has one row per attempt (accepted or rejected), numbered on, as many as `summary.json`
//! counts ticks, as `launch` writes it.

use dptco_formats::clock_log::{read_clock_log, CLOCK_LOG_FILE};
use dptco_tests::*;
use std::path::Path;

/// Checks `out`'s `clock.csv` against its `summary.json`; returns the rejected attempts seen
/// in the log (an attempt followed by one that starts at the same `t`).
fn check_log(out: &Path) -> u64 {
    let log = read_clock_log(&out.join(CLOCK_LOG_FILE)).expect("clock.csv");
    let run = summary(out);
    let count = |key: &str| run[key].as_u64().unwrap_or_else(|| panic!("{key}: {run}"));
    let (ticks, accepted, rejected) = (
        count("ticks"),
        count("accepted_steps"),
        count("rejected_steps"),
    );
    assert!(ticks > 0);
    assert_eq!(ticks, accepted + rejected);
    assert_eq!(log.len() as u64, ticks, "one row per attempt");
    let mut redone = 0;
    for (k, x) in log.iter().enumerate() {
        assert_eq!(x.k, k as u64);
        assert!(x.t_next > x.t, "{x:?}");
        assert!(x.done_s >= x.release_s, "{x:?}");
        assert_eq!(
            (x.due_s, x.lateness_s),
            (None, None),
            "no pace in a simulation"
        );
    }
    for pair in log.windows(2) {
        if pair[1].t == pair[0].t {
            redone += 1;
        } else {
            assert_eq!(pair[1].t, pair[0].t_next, "{pair:?}");
        }
    }
    assert_eq!(redone, rejected);
    redone
}

#[test]
fn an_adaptive_simulation_logs_every_tick() {
    let out = scratch("clock-log-adaptive");
    let extra = ["--spacing", "adaptive", "--scheme", "dp54"];
    simulate(&scenario("paper-example1"), &out, &extra);
    check_log(&out);
}

#[test]
fn an_adaptive_simulation_logs_its_rejected_attempts() {
    let dir = scenario_copy("quadratic-ring6", "clock-log-rejected");
    // A tight tolerance and a large first step: the first attempts are rejected.
    edit(
        &dir.join("scenario.toml"),
        "spacing = \"uniform-s\"",
        "spacing = \"adaptive\"\nrtol = 1e-9\nfirst_step = 0.1",
    );
    let out = scratch("clock-log-rejected-out");
    simulate(&dir, &out, &["--scheme", "dp54"]);
    assert!(check_log(&out) >= 1, "no attempt was rejected");
}
