//! The coordinator's tick log (`clock.csv`: when each tick was due, released and completed)
//! and the summary's `pace` object computed from it ([`PaceRecord`]).
//!
//! The log's entries are [`TickTiming`]s; see [`dptco_wire::pace`] for what their times mean.

use dptco_wire::pace::{LatePolicy, TickTiming};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Name of the coordinator's per-tick log in the output directory.
pub const CLOCK_LOG_FILE: &str = "clock.csv";

/// Header of [`CLOCK_LOG_FILE`].
pub const CLOCK_LOG_HEADER: &str = "k,t,t_next,due_s,release_s,done_s,lateness_s";

/// The summary's `pace` object: how a paced run kept real time.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct PaceRecord {
    /// Scenario seconds per wall second.
    pub speed: f64,
    /// What a late tick does (`report` or `deadline`).
    pub on_late: LatePolicy,
    /// Largest lateness over the completed ticks, wall seconds (negative: every tick early).
    pub max_lateness_s: f64,
    /// The first tick that completed after its deadline, if any.
    pub first_late_tick: Option<u64>,
    /// That tick's start time `t_k`.
    pub first_late_t: Option<f64>,
    /// How many of the completed ticks were late (a run carries on late under `report`).
    #[serde(default)]
    pub late_ticks: usize,
    /// The last `t` up to which every tick was on time: the first late tick's `t_k`, or the
    /// end of the last completed tick when none was late.
    pub t_kept: f64,
    /// `(t0 + T - t_kept) / T`: how close to `T` the run kept real time.
    pub eps_kept: f64,
}

impl PaceRecord {
    /// The record of a run paced at `speed`, from its tick log; `t0` and `big_t` are the
    /// scenario's.
    pub fn from_timings(
        speed: f64,
        on_late: LatePolicy,
        t0: f64,
        big_t: f64,
        timings: &[TickTiming],
    ) -> PaceRecord {
        let max_lateness_s = timings
            .iter()
            .filter_map(|x| x.lateness_s)
            .fold(f64::NEG_INFINITY, f64::max);
        let first_late = timings.iter().find(|x| x.is_late());
        let t_kept = match first_late {
            Some(x) => x.t,
            None => timings.last().map_or(t0, |x| x.t_next),
        };
        PaceRecord {
            speed,
            on_late,
            max_lateness_s: if max_lateness_s.is_finite() {
                max_lateness_s
            } else {
                0.0
            },
            first_late_tick: first_late.map(|x| x.k),
            first_late_t: first_late.map(|x| x.t),
            late_ticks: timings.iter().filter(|x| x.is_late()).count(),
            t_kept,
            eps_kept: (t0 + big_t - t_kept) / big_t,
        }
    }
}

/// The tick log could not be written or read.
#[derive(Debug, Error)]
pub enum ClockLogError {
    /// The file could not be written or read.
    #[error("{path}: cannot {action}: {cause}")]
    Io {
        /// The file.
        path: PathBuf,
        /// `write` or `read`.
        action: &'static str,
        /// The cause.
        cause: std::io::Error,
    },
    /// A line is not a tick of the log.
    #[error("{path}: line {line}: {problem}")]
    Line {
        /// The file.
        path: PathBuf,
        /// Line number, from 1 (the header).
        line: usize,
        /// What is wrong.
        problem: String,
    },
    /// A cell of a tick's line is not a number.
    #[error("{path}: line {line}: cell {cell}: {cause}")]
    Cell {
        /// The file.
        path: PathBuf,
        /// Line number, from 1 (the header).
        line: usize,
        /// Cell number, from 1.
        cell: usize,
        /// The number parser's error.
        cause: CellError,
    },
}

/// Why a cell of the tick log is not a number: the parser's error, quoted (the crate's
/// convention: a cause is part of the message, not an error `source`).
#[derive(Debug, Error)]
pub enum CellError {
    /// The tick number `k` is not an unsigned integer.
    #[error("{0}")]
    Integer(std::num::ParseIntError),
    /// A time is not a number.
    #[error("{0}")]
    Real(std::num::ParseFloatError),
}

fn cell(v: Option<f64>) -> String {
    v.map(|v| format!("{v:?}")).unwrap_or_default()
}

/// Writes `timings` as `dir/clock.csv` (shortest round-trip floats; the paced columns are
/// empty for a run at full speed); returns its path.
pub fn write_clock_log(dir: &Path, timings: &[TickTiming]) -> Result<PathBuf, ClockLogError> {
    let path = dir.join(CLOCK_LOG_FILE);
    let io = |cause| ClockLogError::Io {
        path: path.clone(),
        action: "write",
        cause,
    };
    let mut text = String::with_capacity(64 * (timings.len() + 1));
    text.push_str(CLOCK_LOG_HEADER);
    text.push('\n');
    for x in timings {
        text.push_str(&format!(
            "{},{:?},{:?},{},{:?},{:?},{}\n",
            x.k,
            x.t,
            x.t_next,
            cell(x.due_s),
            x.release_s,
            x.done_s,
            cell(x.lateness_s)
        ));
    }
    let mut file = std::fs::File::create(&path).map_err(io)?;
    file.write_all(text.as_bytes()).map_err(io)?;
    Ok(path)
}

/// Reads a tick log written by [`write_clock_log`].
pub fn read_clock_log(path: &Path) -> Result<Vec<TickTiming>, ClockLogError> {
    let text = std::fs::read_to_string(path).map_err(|cause| ClockLogError::Io {
        path: path.to_path_buf(),
        action: "read",
        cause,
    })?;
    let bad = |line: usize, problem: String| ClockLogError::Line {
        path: path.to_path_buf(),
        line,
        problem,
    };
    let mut lines = text.lines();
    if lines.next() != Some(CLOCK_LOG_HEADER) {
        return Err(bad(1, format!("expected the header {CLOCK_LOG_HEADER:?}")));
    }
    let mut out = Vec::new();
    for (i, l) in lines.enumerate() {
        let line = i + 2;
        let cells: Vec<&str> = l.split(',').collect();
        if cells.len() != 7 {
            return Err(bad(line, format!("{} cells instead of 7", cells.len())));
        }
        let bad_cell = |c: usize, cause| ClockLogError::Cell {
            path: path.to_path_buf(),
            line,
            cell: c + 1,
            cause,
        };
        let num = |c: usize| -> Result<f64, ClockLogError> {
            cells[c]
                .parse::<f64>()
                .map_err(|e| bad_cell(c, CellError::Real(e)))
        };
        let opt = |c: usize| -> Result<Option<f64>, ClockLogError> {
            if cells[c].is_empty() {
                Ok(None)
            } else {
                num(c).map(Some)
            }
        };
        out.push(TickTiming {
            k: cells[0]
                .parse()
                .map_err(|e| bad_cell(0, CellError::Integer(e)))?,
            t: num(1)?,
            t_next: num(2)?,
            due_s: opt(3)?,
            release_s: num(4)?,
            done_s: num(5)?,
            lateness_s: opt(6)?,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn timing(k: u64, t: f64, t_next: f64, done_s: f64) -> TickTiming {
        TickTiming {
            k,
            t,
            t_next,
            due_s: Some(t),
            release_s: t,
            done_s,
            lateness_s: Some(done_s - t_next),
        }
    }

    #[test]
    fn the_record_names_the_first_late_tick() {
        let log = [
            timing(0, 0.0, 0.5, 0.1),
            timing(1, 0.5, 0.8, 0.9),
            timing(2, 0.8, 0.9, 0.85),
        ];
        let r = PaceRecord::from_timings(1.0, LatePolicy::Report, 0.0, 1.0, &log);
        assert_eq!(r.first_late_tick, Some(1));
        assert_eq!(r.first_late_t, Some(0.5));
        assert_eq!(r.late_ticks, 1);
        assert_eq!(r.t_kept, 0.5);
        assert!((r.eps_kept - 0.5).abs() < 1e-15);
        assert!((r.max_lateness_s - 0.1).abs() < 1e-12);
        let on_time = PaceRecord::from_timings(1.0, LatePolicy::Report, 0.0, 1.0, &log[..1]);
        assert_eq!(on_time.first_late_tick, None);
        assert_eq!(on_time.t_kept, 0.5);
    }

    #[test]
    fn the_log_reads_back() {
        let dir = std::env::temp_dir().join(format!("dptco-clocklog-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut log = vec![timing(0, 0.0, 0.5, 0.1), timing(1, 0.5, 0.8, 0.9)];
        log[1].due_s = None;
        log[1].lateness_s = None;
        let path = write_clock_log(&dir, &log).unwrap();
        assert_eq!(read_clock_log(&path).unwrap(), log);
        std::fs::write(&path, "k,t\n").unwrap();
        assert!(read_clock_log(&path)
            .unwrap_err()
            .to_string()
            .contains("header"));
        // A cell that is not a number keeps the parser's error and names line and cell.
        let header = format!("{CLOCK_LOG_HEADER}\n");
        for (row, cell, integer) in [("x,0,1,,0,0,\n", 1, true), ("0,0,1,,0,y,\n", 6, false)] {
            std::fs::write(&path, format!("{header}{row}")).unwrap();
            let err = read_clock_log(&path).unwrap_err();
            let message = err.to_string();
            match err {
                ClockLogError::Cell {
                    line: 2,
                    cell: c,
                    cause,
                    ..
                } => {
                    assert_eq!(c, cell, "{message}");
                    assert_eq!(matches!(cause, CellError::Integer(_)), integer, "{message}");
                }
                other => panic!("expected a cell error, got {other:?}"),
            }
            let expected = format!("{}: line 2: cell {cell}: invalid ", path.display());
            assert!(message.starts_with(&expected), "{message}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
