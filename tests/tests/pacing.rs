//! Runs paced in real time (`--pace realtime[:SPEED]`), with real processes over real
//! iceoryx2: the coordinator releases no tick before it is due (checked against its own tick
//! log, `clock.csv`), the lateness accounting of `summary.json` (`pace`) follows from that log,
//! a run slowed on purpose (`--test-stage-delay-us`) is late exactly where its stages cannot
//! fit in a tick's spacing, and `[runtime] on_late = "deadline"` stops such a run cleanly at
//! its first late tick, with nothing left behind.
//!
//! No assertion here is about speed: a tick's release is compared with its own due time, and
//! lateness is inferred only from lower bounds (a sleep lasts at least as long as asked).
//! One paced run at a time ([`serial`]): they sleep, and share the machine's cores with
//! nothing else here. A bad pace or late policy: `bad_input/runtime.rs`; faults of paced runs:
//! `faults/matrix.rs`.

use dptco_formats::clock_log::{read_clock_log, CLOCK_LOG_FILE};
use dptco_tests::*;
use dptco_wire::pace::TickTiming;
use serde_json::Value;
use std::path::Path;

/// The injected stage delay of the slowed runs, in microseconds.
const DELAY_US: u64 = 1_000;
/// Stages per tick of the quadratic scenario (RK4).
const STAGES: f64 = 4.0;
/// The speed of the slowed runs: its budgets cross `STAGES * DELAY` part-way through.
const SPEED: f64 = 0.25;

fn log_of(out: &Path) -> Vec<TickTiming> {
    read_clock_log(&out.join(CLOCK_LOG_FILE)).expect("the coordinator's clock.csv")
}

fn f(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("pace.{key} missing: {v}"))
}

/// Every tick released no earlier than `(t_k - t0) / speed`, with the due time recomputed here
/// from the tick's own `t`.
fn assert_never_early(log: &[TickTiming], t0: f64, speed: f64) {
    assert!(!log.is_empty(), "empty tick log");
    for x in log {
        let due = (x.t - t0) / speed;
        assert!(
            x.release_s >= due - 1e-9,
            "tick {} released at {} s, before it was due at {due} s",
            x.k,
            x.release_s
        );
        assert!(x.done_s >= x.release_s, "tick {} done before released", x.k);
        let lateness = x.lateness_s.expect("a paced tick has a lateness");
        let expected = x.done_s - (x.t_next - t0) / speed;
        assert!(
            (lateness - expected).abs() < 1e-9,
            "tick {}: lateness {lateness}, expected {expected}",
            x.k
        );
    }
}

/// The summary's `pace` object, recomputed from the log by its definition.
fn assert_pace_follows_from_log(pace: &Value, log: &[TickTiming], t0: f64, big_t: f64) {
    let max = log
        .iter()
        .map(|x| x.lateness_s.unwrap())
        .fold(f64::NEG_INFINITY, f64::max);
    assert!((f(pace, "max_lateness_s") - max).abs() < 1e-12, "{pace}");
    let first = log.iter().find(|x| x.lateness_s.unwrap() > 0.0);
    let t_kept = first.map_or(log.last().unwrap().t_next, |x| x.t);
    assert_eq!(
        pace["first_late_tick"].as_u64(),
        first.map(|x| x.k),
        "{pace}"
    );
    assert_eq!(pace["first_late_t"].as_f64(), first.map(|x| x.t), "{pace}");
    let late = log.iter().filter(|x| x.lateness_s.unwrap() > 0.0).count();
    assert_eq!(pace["late_ticks"].as_u64(), Some(late as u64), "{pace}");
    assert_eq!(f(pace, "t_kept"), t_kept, "{pace}");
    let eps = (t0 + big_t - t_kept) / big_t;
    assert!((f(pace, "eps_kept") - eps).abs() < 1e-15, "{pace}");
}

#[test]
fn a_paced_run_releases_no_tick_early_and_reports_its_lateness() {
    let _serial = serial();
    let out = scratch("pace-plain");
    let run = run_id("pace");
    let o = launch(
        &scenario("quadratic-ring6"),
        &out,
        &run,
        &["--quiet", "--pace", "realtime:2", "--eps", "0.05"],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = summary(&out);
    let log = log_of(&out);
    assert_eq!(log.len(), s["ticks"].as_u64().unwrap() as usize);
    assert_eq!(f(&s["pace"], "speed"), 2.0);
    assert_eq!(s["pace"]["on_late"], "report");
    assert_never_early(&log, f(&s, "t0"), 2.0);
    assert_pace_follows_from_log(&s["pace"], &log, f(&s, "t0"), f(&s, "T"));
    // The run as a whole took at least its scenario time over the speed.
    assert!(log.last().unwrap().release_s >= (log.last().unwrap().t - f(&s, "t0")) / 2.0);
    assert_nothing_left(&run, "after a paced run");
}

#[test]
fn an_unpaced_run_logs_its_ticks_without_a_pace() {
    let _serial = serial();
    let out = scratch("pace-none");
    let run = run_id("nopace");
    let o = launch(
        &scenario("quadratic-ring6"),
        &out,
        &run,
        &["--quiet", "--eps", "0.05"],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = summary(&out);
    assert!(s.get("pace").is_none(), "an unpaced run has no pace: {s}");
    let log = log_of(&out);
    assert_eq!(log.len(), s["ticks"].as_u64().unwrap() as usize);
    assert!(log
        .iter()
        .all(|x| x.due_s.is_none() && x.lateness_s.is_none()));
    for w in log.windows(2) {
        assert_eq!(w[0].t_next, w[1].t, "ticks follow each other");
        assert!(
            w[1].release_s >= w[0].done_s,
            "a tick released before the last one ended"
        );
    }
}

#[test]
fn a_slowed_run_is_late_wherever_its_stages_do_not_fit_in_the_spacing() {
    let _serial = serial();
    let out = scratch("pace-slow");
    let run = run_id("slow");
    let o = launch(
        &scenario("quadratic-ring6"),
        &out,
        &run,
        &[
            "--quiet",
            "--pace",
            &format!("realtime:{SPEED}"),
            "--eps",
            "0.1",
            "--test-stage-delay-us",
            &DELAY_US.to_string(),
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = summary(&out);
    let (t0, big_t) = (f(&s, "t0"), f(&s, "T"));
    let log = log_of(&out);
    assert_never_early(&log, t0, SPEED);
    assert_pace_follows_from_log(&s["pace"], &log, t0, big_t);
    // Every agent sleeps DELAY in each stage, so a tick lasts at least STAGES * DELAY: a tick
    // released (no earlier than due) with less spacing than that cannot end by its deadline.
    let least = STAGES * DELAY_US as f64 * 1e-6;
    let short: Vec<&TickTiming> = log
        .iter()
        .filter(|x| (x.t_next - x.t) / SPEED < least)
        .collect();
    assert!(
        !short.is_empty() && short.len() < log.len(),
        "the scenario should cross the injected latency"
    );
    for x in &short {
        assert!(
            x.lateness_s.unwrap() > 0.0,
            "tick {} has {} s for {least} s of stages and is not late",
            x.k,
            (x.t_next - x.t) / SPEED
        );
        assert!(
            x.latency_s() >= least,
            "tick {} shorter than its stages",
            x.k
        );
    }
    let first = s["pace"]["first_late_tick"].as_u64().expect("late ticks");
    assert!(
        first <= short[0].k,
        "first late tick {first} after {}",
        short[0].k
    );
    assert!(f(&s["pace"], "t_kept") <= short[0].t);
    let last = log.last().unwrap();
    assert!(f(&s["pace"], "max_lateness_s") >= last.lateness_s.unwrap());
    assert!(f(&s["pace"], "max_lateness_s") >= least - (last.t_next - last.t) / SPEED);
    // Slowed, the values are the same: the trajectories equal an unslowed simulation's.
    let sim = scratch("pace-slow-sim");
    simulate(&scenario("quadratic-ring6"), &sim, &["--eps", "0.1"]);
    assert_bit_identical(&sim, &out);
    assert_nothing_left(&run, "after a slowed paced run");
}

#[test]
fn the_deadline_policy_stops_a_late_run_cleanly_at_its_first_late_tick() {
    let _serial = serial();
    let dir = scenario_copy("quadratic-ring6", "pace-deadline");
    let file = dir.join("scenario.toml");
    let text = std::fs::read_to_string(&file).unwrap();
    std::fs::write(
        &file,
        format!("{text}\n[runtime]\non_late = \"deadline\"\n"),
    )
    .unwrap();
    let out = scratch("pace-deadline-out");
    let run = run_id("deadline");
    let o = launch(
        &dir,
        &out,
        &run,
        &[
            "--quiet",
            "--pace",
            &format!("realtime:{SPEED}"),
            "--eps",
            "0.1",
            "--test-stage-delay-us",
            &DELAY_US.to_string(),
        ],
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success(),
        "a late run under on_late = deadline must fail"
    );
    assert!(
        stderr.contains("real-time deadline") && stderr.contains("on_late = \"deadline\""),
        "{stderr}"
    );
    let s = summary(&out);
    let log = log_of(&out);
    let late = log.last().expect("ticks before the stop");
    assert!(
        late.lateness_s.unwrap() > 0.0,
        "the last logged tick is the late one"
    );
    assert!(
        log[..log.len() - 1]
            .iter()
            .all(|x| x.lateness_s.unwrap() <= 0.0),
        "the run stopped at its first late tick"
    );
    assert_eq!(s["failure"]["tick"].as_u64(), Some(late.k));
    assert!(s["failure"]["message"]
        .as_str()
        .unwrap()
        .contains("deadline"));
    assert_eq!(s["pace"]["first_late_tick"].as_u64(), Some(late.k));
    assert_eq!(s["pace"]["on_late"], "deadline");
    assert!(
        (s["ticks"].as_u64().unwrap() as usize) < s["scheduled_ticks"].as_u64().unwrap() as usize
    );
    assert_nothing_left(&run, "after a run stopped by its deadline");
}

#[test]
fn a_paced_run_over_zenoh_releases_no_tick_early_and_matches_the_simulator() {
    let _serial = serial();
    let out = scratch("pace-zenoh");
    let run = run_id("pacez");
    let o = launch(
        &scenario("quadratic-ring6"),
        &out,
        &run,
        &[
            "--quiet",
            "--pace",
            "realtime:2",
            "--eps",
            "0.05",
            "--transport",
            "zenoh",
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = summary(&out);
    assert_eq!(s["transport"], "zenoh");
    let log = log_of(&out);
    assert_never_early(&log, f(&s, "t0"), 2.0);
    assert_pace_follows_from_log(&s["pace"], &log, f(&s, "t0"), f(&s, "T"));
    let sim = scratch("pace-zenoh-sim");
    simulate(&scenario("quadratic-ring6"), &sim, &["--eps", "0.05"]);
    assert_bit_identical(&sim, &out);
}
