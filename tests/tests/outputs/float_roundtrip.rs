//! Every `f64` that a run writes reads back bit-exact with the project's own readers: the
//! trajectories (`agent-<id>.csv`, [`Trajectory::read`]), the coordinator's tick log
//! (`clock.csv`, [`read_clock_log`]) and `summary.json` ([`RunRecord::read`] and the tests'
//! [`summary`]). The writers print the shortest form that round-trips; a reader that is not
//! correctly rounded can still be 1 ulp off on 17-digit values, and then a value written in
//! one file and read back disagrees with the same value read from another.
//!
//! Checked on the output directories of real runs (in-process, and a paced launch with late
//! ticks) and on adversarial values written through the same writers: subnormals, the
//! extremes of the range, signed zeros, values whose shortest form has 17 digits, and a
//! seeded sample of random bit patterns.

use dptco_engine::engine::Row;
use dptco_formats::clock_log::{read_clock_log, write_clock_log, CLOCK_LOG_FILE};
use dptco_formats::output::{self, RunRecord, Trajectory, TrajectoryWriter, SUMMARY_FILE};
use dptco_tests::*;
use dptco_wire::pace::TickTiming;
use serde_json::Value;
use std::path::Path;

/// Finite values that a reader gets wrong most easily, then a seeded sample of random finite
/// bit patterns (mostly 17 significant digits over the whole exponent range).
fn adversarial() -> Vec<f64> {
    let mut v = vec![
        0.38112011469114837,
        0.3811201146911484,
        0.0,
        -0.0,
        5e-324,
        -5e-324,
        1e-323,
        2.225073858507201e-308,
        f64::MIN_POSITIVE,
        1e-300,
        1e300,
        f64::MAX,
        f64::MIN,
        f64::EPSILON,
        1.0 + f64::EPSILON,
        1.0 - f64::EPSILON / 2.0,
        0.1,
        0.30000000000000004,
        1.0 / 3.0,
        std::f64::consts::PI,
        9007199254740993.0,
        1.7976931348623157e308,
        -f64::MIN_POSITIVE,
        8.98846567431158e307,
        4.35970191168e-311,
        123456789012345680.0,
        0.5830780344729186,
        0.4169219655270814,
    ];
    let mut state: u64 = 0x9e37_79b9_7f4a_7c15;
    while v.len() < 4000 {
        // xorshift64*
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        let x = f64::from_bits(state.wrapping_mul(0x2545_f491_4f6c_dd1d));
        if x.is_finite() {
            v.push(x);
        }
    }
    v
}

/// The same `f64`, bit for bit, or a message naming where and both values.
fn assert_bits(read: f64, written: f64, what: &str) {
    assert!(
        read.to_bits() == written.to_bits(),
        "{what}: wrote {written:?} ({:#018x}), read back {read:?} ({:#018x})",
        written.to_bits(),
        read.to_bits()
    );
}

/// Every number token of a JSON text, in order, as written.
fn json_number_tokens(text: &str) -> Vec<&str> {
    let bytes = text.as_bytes();
    let mut tokens = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        match bytes[i] {
            b'"' => {
                // Skip the string, escapes included.
                i += 1;
                while bytes[i] != b'"' {
                    i += if bytes[i] == b'\\' { 2 } else { 1 };
                }
                i += 1;
            }
            b'-' | b'0'..=b'9' => {
                let start = i;
                while i < bytes.len()
                    && matches!(bytes[i], b'-' | b'+' | b'.' | b'e' | b'E' | b'0'..=b'9')
                {
                    i += 1;
                }
                tokens.push(&text[start..i]);
            }
            _ => i += 1,
        }
    }
    tokens
}

/// Every number of a JSON value, as `f64`.
fn json_numbers(v: &Value, out: &mut Vec<f64>) {
    match v {
        Value::Number(n) => out.push(n.as_f64().expect("a number")),
        Value::Array(items) => items.iter().for_each(|x| json_numbers(x, out)),
        Value::Object(map) => map.values().for_each(|x| json_numbers(x, out)),
        _ => {}
    }
}

/// `summary.json` of `dir` read by the tests' reader holds, as a multiset of bit patterns,
/// exactly the numbers written in its text (each parsed correctly rounded by the standard
/// library, whose parser is the reference here): no value is read 1 ulp off.
fn assert_summary_numbers_exact(dir: &Path) -> Value {
    let path = dir.join(SUMMARY_FILE);
    let text = std::fs::read_to_string(&path).expect("summary.json");
    let mut written: Vec<u64> = json_number_tokens(&text)
        .iter()
        .map(|t| {
            t.parse::<f64>()
                .unwrap_or_else(|e| panic!("{}: token {t:?}: {e}", path.display()))
                .to_bits()
        })
        .collect();
    let value = summary(dir);
    let mut numbers = Vec::new();
    json_numbers(&value, &mut numbers);
    let mut read: Vec<u64> = numbers.iter().map(|x| x.to_bits()).collect();
    assert!(written.len() > 10, "{}: too few numbers", path.display());
    written.sort_unstable();
    read.sort_unstable();
    if written != read {
        let tokens = json_number_tokens(&text);
        let wrong: Vec<String> = tokens
            .iter()
            .filter(|t| {
                let x = t.parse::<f64>().unwrap().to_bits();
                read.binary_search(&x).is_err()
            })
            .map(|t| format!("{t} (written, but no value read back has its bits)"))
            .take(5)
            .collect();
        panic!(
            "{}: the numbers read back differ from those written: {wrong:?}",
            path.display()
        );
    }
    value
}

/// The record's `f64` fields, read with [`RunRecord::read`], equal the JSON reader's.
fn assert_record_matches(dir: &Path, value: &Value) -> RunRecord {
    let record = RunRecord::read(&dir.join(SUMMARY_FILE)).expect("a run record");
    let f = |key: &str| value[key].as_f64().unwrap_or_else(|| panic!("{key}"));
    assert_bits(record.lambda_2, f("lambda_2"), "lambda_2");
    assert_bits(record.lambda_n, f("lambda_n"), "lambda_n");
    assert_bits(record.big_t, f("T"), "T");
    assert_bits(record.t0, f("t0"), "t0");
    assert_bits(record.t_end, f("t_end"), "t_end");
    assert_bits(record.wall_seconds, f("wall_seconds"), "wall_seconds");
    if let Some(pace) = &record.pace {
        let p = |key: &str| {
            value["pace"][key]
                .as_f64()
                .unwrap_or_else(|| panic!("{key}"))
        };
        assert_bits(pace.speed, p("speed"), "pace.speed");
        assert_bits(
            pace.max_lateness_s,
            p("max_lateness_s"),
            "pace.max_lateness_s",
        );
        assert_bits(pace.t_kept, p("t_kept"), "pace.t_kept");
        assert_bits(pace.eps_kept, p("eps_kept"), "pace.eps_kept");
        if let Some(t) = pace.first_late_t {
            assert_bits(t, p("first_late_t"), "pace.first_late_t");
        }
    }
    record
}

/// Every cell of a CSV file is `shown`, the shortest round-trip form of the value its reader
/// returned (empty for an absent value): since that form identifies a double, the value read
/// is the one written.
fn assert_cells_canonical(path: &Path, shown: &[Vec<String>]) {
    let text = std::fs::read_to_string(path).expect("a CSV file");
    let lines: Vec<&str> = text.lines().skip(1).collect();
    assert_eq!(lines.len(), shown.len(), "{}: rows", path.display());
    for (n, (line, row)) in lines.iter().zip(shown).enumerate() {
        let cells: Vec<&str> = line.split(',').collect();
        assert_eq!(
            cells,
            *row,
            "{}: line {}: the cells do not read back as written",
            path.display(),
            n + 2
        );
    }
}

/// The shortest round-trip form of a cell's value, empty for none.
fn shown(v: Option<f64>) -> String {
    v.map(|v| format!("{v:?}")).unwrap_or_default()
}

/// The checks on one output directory of agents `1..=n`.
fn assert_outputs_exact(dir: &Path, n: u32) {
    let value = assert_summary_numbers_exact(dir);
    let record = assert_record_matches(dir, &value);
    for id in 1..=n {
        let path = dir.join(output::csv_name(id));
        let trajectory = Trajectory::read(&path).expect("a trajectory");
        let cells: Vec<Vec<String>> = trajectory
            .rows
            .iter()
            .map(|r| r.iter().map(|&v| shown(Some(v))).collect())
            .collect();
        assert_cells_canonical(&path, &cells);
        // The summary's final state is the trajectory's last row: the same doubles.
        let agent = value["per_agent"]
            .as_array()
            .expect("per_agent")
            .iter()
            .find(|a| a["id"].as_u64() == Some(id as u64))
            .expect("the agent's entry");
        let last = trajectory.rows.len() - 1;
        let what = format!("agent {id}");
        assert_bits(
            agent["t_final"].as_f64().unwrap(),
            trajectory.rows[last][0],
            &format!("{what}: t_final against agent-{id}.csv"),
        );
        for (key, prefix) in [("y_final", "y"), ("varpi_final", "varpi")] {
            let from_csv = trajectory.group(last, prefix);
            let from_json: Vec<f64> = agent[key]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            assert_eq!(from_json.len(), from_csv.len(), "{what}: {key}");
            for (j, c) in from_json.iter().zip(&from_csv) {
                assert_bits(*j, *c, &format!("{what}: {key} against agent-{id}.csv"));
            }
        }
    }
    let clock = dir.join(CLOCK_LOG_FILE);
    let log = read_clock_log(&clock).expect("clock.csv");
    assert!(!log.is_empty());
    let cells: Vec<Vec<String>> = log
        .iter()
        .map(|x| {
            vec![
                x.k.to_string(),
                shown(Some(x.t)),
                shown(Some(x.t_next)),
                shown(x.due_s),
                shown(Some(x.release_s)),
                shown(Some(x.done_s)),
                shown(x.lateness_s),
            ]
        })
        .collect();
    assert_cells_canonical(&clock, &cells);
    // A paced run's summary follows from its log: the same doubles in both files.
    if let Some(pace) = &record.pace {
        let first = log.iter().find(|x| x.is_late());
        assert_eq!(pace.first_late_tick, first.map(|x| x.k));
        match (pace.first_late_t, first) {
            (Some(t), Some(x)) => assert_bits(t, x.t, "pace.first_late_t against clock.csv"),
            (None, None) => {}
            other => panic!("first_late_t {other:?}"),
        }
        let max = log
            .iter()
            .filter_map(|x| x.lateness_s)
            .fold(f64::NEG_INFINITY, f64::max);
        assert_bits(
            pace.max_lateness_s,
            max,
            "pace.max_lateness_s against clock.csv",
        );
    }
}

#[test]
fn a_simulated_run_reads_back_bit_exact_from_every_file() {
    let out = scratch("float-sim");
    simulate(&scenario("paper-example2"), &out, &["--eps", "0.01"]);
    assert_outputs_exact(&out, 6);
}

#[test]
fn a_paced_run_with_late_ticks_reads_back_bit_exact_from_every_file() {
    let out = scratch("float-paced");
    let run = run_id("float");
    // Slowed so that its ticks become late part-way (as in `pacing.rs`): the summary's
    // pace fields then name doubles of clock.csv.
    let o = launch(
        &scenario("quadratic-ring6"),
        &out,
        &run,
        &[
            "--quiet",
            "--pace",
            "realtime:0.25",
            "--eps",
            "0.1",
            "--test-stage-delay-us",
            "1000",
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let record = RunRecord::read(&out.join(SUMMARY_FILE)).unwrap();
    assert!(
        record
            .pace
            .as_ref()
            .is_some_and(|p| p.first_late_t.is_some()),
        "the slowed run should have late ticks"
    );
    assert_outputs_exact(&out, 6);
    assert_nothing_left(&run, "after a paced run");
}

#[test]
fn adversarial_trajectory_values_read_back_bit_exact() {
    let dir = scratch("float-csv");
    let values = adversarial();
    let specials = [f64::INFINITY, f64::NEG_INFINITY, -0.0, 5e-324];
    let row = |chunk: &[f64]| Row {
        t: chunk[0],
        mu: chunk[1],
        y: chunk[2..4].to_vec(),
        varpi: chunk[4..6].to_vec(),
        u: chunk[6..8].to_vec(),
        theta_hat: Some(chunk[8]),
        p: chunk[9..11].to_vec(),
        x: vec![chunk[11..13].to_vec(), chunk[13..15].to_vec()],
    };
    let mut written: Vec<Vec<f64>> = values.chunks_exact(15).map(<[f64]>::to_vec).collect();
    let mut last = specials.to_vec();
    last.extend_from_slice(&values[..11]);
    written.push(last);
    let mut writer = TrajectoryWriter::create(&dir, 3, &row(&written[0])).unwrap();
    for values in &written {
        writer.write(&row(values)).unwrap();
    }
    writer.finish().unwrap();
    let read = Trajectory::read(&dir.join(output::csv_name(3))).unwrap();
    assert_eq!(read.rows.len(), written.len());
    for (n, (r, w)) in read.rows.iter().zip(&written).enumerate() {
        assert_eq!(r.len(), w.len());
        for (c, (r, w)) in r.iter().zip(w).enumerate() {
            assert_bits(*r, *w, &format!("agent-3.csv row {n}, {}", read.columns[c]));
        }
    }
}

#[test]
fn adversarial_tick_log_values_read_back_bit_exact() {
    let dir = scratch("float-clock");
    let values = adversarial();
    let mut written: Vec<TickTiming> = values
        .chunks_exact(6)
        .enumerate()
        .map(|(k, c)| TickTiming {
            k: k as u64,
            t: c[0],
            t_next: c[1],
            due_s: Some(c[2]).filter(|_| k % 3 != 0),
            release_s: c[3],
            done_s: c[4],
            lateness_s: Some(c[5]).filter(|_| k % 3 != 0),
        })
        .collect();
    written.push(TickTiming {
        k: u64::MAX,
        t: -0.0,
        t_next: f64::INFINITY,
        due_s: Some(f64::NEG_INFINITY),
        release_s: 5e-324,
        done_s: f64::MAX,
        lateness_s: Some(-5e-324),
    });
    let path = write_clock_log(&dir, &written).unwrap();
    let read = read_clock_log(&path).unwrap();
    assert_eq!(read.len(), written.len());
    for (r, w) in read.iter().zip(&written) {
        let what = format!("clock.csv tick {}", w.k);
        assert_eq!(r.k, w.k, "{what}");
        assert_bits(r.t, w.t, &format!("{what}: t"));
        assert_bits(r.t_next, w.t_next, &format!("{what}: t_next"));
        assert_bits(r.release_s, w.release_s, &format!("{what}: release_s"));
        assert_bits(r.done_s, w.done_s, &format!("{what}: done_s"));
        for (name, r, w) in [
            ("due_s", r.due_s, w.due_s),
            ("lateness_s", r.lateness_s, w.lateness_s),
        ] {
            assert_eq!(r.is_some(), w.is_some(), "{what}: {name}");
            if let (Some(r), Some(w)) = (r, w) {
                assert_bits(r, w, &format!("{what}: {name}"));
            }
        }
    }
}

/// A real run's summary with adversarial values in every kind of `f64` field, written by the
/// project's writer ([`output::write_summary`]) and read by both readers. JSON has no
/// infinities or NaN (the writer makes them `null`), so only finite values are written.
#[test]
fn adversarial_summary_values_read_back_bit_exact() {
    let run = scratch("float-summary-run");
    simulate(&scenario("quadratic-ring6"), &run, &["--eps", "0.1"]);
    let mut value = summary(&run);
    let values = adversarial();
    let mut next = values.iter().copied().cycle();
    let mut take = || next.next().unwrap();
    let scalars = [
        "lambda_2",
        "lambda_n",
        "T",
        "t0",
        "t_end",
        "wall_seconds",
        "t_reached",
    ];
    for key in scalars {
        value[key] = take().into();
    }
    value["max_output_error"] = take().into();
    value["max_varpi_error"] = take().into();
    let pace: Vec<f64> = (0..5).map(|_| take()).collect();
    value["pace"] = serde_json::json!({
        "speed": pace[0], "on_late": "report", "max_lateness_s": pace[1],
        "first_late_tick": 54, "first_late_t": pace[2], "late_ticks": 780,
        "t_kept": pace[3], "eps_kept": pace[4],
    });
    // The rest of the sample in the vectors.
    let per_agent = value["per_agent"].as_array_mut().unwrap();
    let chunk = values.len() / (per_agent.len() + 1);
    let mut start = 0;
    for agent in per_agent.iter_mut() {
        let part = &values[start..start + chunk];
        agent["y_final"] = part[..chunk / 2].into();
        agent["varpi_final"] = part[chunk / 2..].into();
        agent["t_final"] = values[start].into();
        agent["max_abs_u"] = values[start + 1].into();
        start += chunk;
    }
    value["z_star"] = values[start..].into();
    let dir = scratch("float-summary");
    output::write_summary(&dir, &value).unwrap();

    let read = assert_summary_numbers_exact(&dir);
    // Field by field against what was written.
    for key in scalars
        .iter()
        .chain(&["max_output_error", "max_varpi_error"])
    {
        assert_bits(
            read[*key].as_f64().unwrap(),
            value[*key].as_f64().unwrap(),
            key,
        );
    }
    let record = assert_record_matches(&dir, &read);
    let p = record.pace.expect("pace");
    for (r, w, name) in [
        (p.speed, pace[0], "speed"),
        (p.max_lateness_s, pace[1], "max_lateness_s"),
        (p.first_late_t.unwrap(), pace[2], "first_late_t"),
        (p.t_kept, pace[3], "t_kept"),
        (p.eps_kept, pace[4], "eps_kept"),
    ] {
        assert_bits(r, w, &format!("pace.{name} through RunRecord::read"));
    }
    let mut wrote = Vec::new();
    json_numbers(&value, &mut wrote);
    let mut got = Vec::new();
    json_numbers(&read, &mut got);
    assert_eq!(got.len(), wrote.len());
    // Objects are maps by key on both sides, so the walk meets the numbers in the same order.
    for (g, w) in got.iter().zip(&wrote) {
        assert_bits(*g, *w, "summary.json");
    }
}
