//! The coordinator's checkpoints: its state at each checkpoint boundary and the run's global
//! checkpoint record, under `OUT/checkpoints/` (`dptco_formats::checkpoint`).
//!
//! The tick log grows with the run, so it is not in each checkpoint: it goes, one checkpoint
//! interval at a time, to an append-only file (`coordinator.ticks`, postcard records), and a
//! checkpoint records the file's length at its boundary. A resumed coordinator reads the log
//! back to that length, cuts off what a later interval appended, and goes on appending.

use dptco_formats::checkpoint::{self, CheckpointError, Global, Header, Process};
use dptco_formats::scenario::Scenario;
use dptco_protocol::checkpoint::{CheckpointPlan, ClockCheckpoints, CoordinatorState};
use dptco_wire::pace::TickTiming;
use serde::{Deserialize, Serialize};
use std::cell::Cell;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The tick log's file name in the checkpoint directory.
const TICK_LOG: &str = "coordinator.ticks";

/// What a coordinator checkpoint file holds.
#[derive(Deserialize)]
struct Saved {
    state: CoordinatorState,
    /// Bytes of the tick log at the boundary.
    tick_log_len: u64,
}

/// [`Saved`] as written: the same serde form, by reference.
#[derive(Serialize)]
struct SavedRef<'a> {
    state: &'a CoordinatorState,
    tick_log_len: u64,
}

/// The coordinator's checkpoint files of one run.
pub struct CoordinatorCheckpoints {
    plan: CheckpointPlan,
    dir: PathBuf,
    header: Header,
    /// The newest boundary saved, kept with the next one.
    previous: Cell<Option<u64>>,
    /// Ticks of the log on disk, and its length in bytes.
    logged: Cell<(usize, u64)>,
}

impl CoordinatorCheckpoints {
    /// The checkpoints of run `run` of `scenario` in output directory `out`, every
    /// `plan.every` ticks.
    pub fn new(plan: CheckpointPlan, out: &Path, run: &str, scenario: &Scenario) -> Self {
        CoordinatorCheckpoints {
            plan,
            dir: checkpoint::dir_of(out),
            header: Header {
                run: run.to_owned(),
                scenario: checkpoint::fingerprint(scenario),
                process: Process::Coordinator,
                ticks: 0,
            },
            previous: Cell::new(None),
            logged: Cell::new((0, 0)),
        }
    }

    fn tick_log(&self) -> PathBuf {
        self.dir.join(TICK_LOG)
    }

    /// Appends `timings` to the tick log and makes it durable; returns its new length.
    fn append_ticks(&self, timings: &[TickTiming]) -> Result<u64, CheckpointError> {
        let path = self.tick_log();
        let io = |action: &'static str| {
            let path = path.clone();
            move |cause| CheckpointError::Io {
                path,
                action,
                cause,
            }
        };
        let mut bytes = Vec::new();
        for t in timings {
            postcard::to_io(t, &mut bytes).expect("a tick timing serializes");
        }
        let (count, len) = self.logged.get();
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .write(true)
            .truncate(false)
            .open(&path)
            .map_err(io("open"))?;
        // Whatever an interval after the boundary appended is not part of the run.
        file.set_len(len).map_err(io("cut back"))?;
        std::io::Seek::seek(&mut file, std::io::SeekFrom::Start(len)).map_err(io("seek"))?;
        file.write_all(&bytes).map_err(io("write"))?;
        file.sync_all().map_err(io("sync"))?;
        let len = len + bytes.len() as u64;
        self.logged.set((count + timings.len(), len));
        Ok(len)
    }

    /// The first `len` bytes of the tick log, as `ticks` timings.
    fn read_ticks(&self, len: u64, ticks: u64) -> Result<Vec<TickTiming>, CheckpointError> {
        let path = self.tick_log();
        let bytes = std::fs::read(&path).map_err(|cause| CheckpointError::Io {
            path: path.clone(),
            action: "read",
            cause,
        })?;
        let corrupt = |why: String| CheckpointError::Corrupt {
            path: path.clone(),
            why,
        };
        let mut rest = bytes.get(..len as usize).ok_or_else(|| {
            corrupt(format!(
                "shorter than the {len} bytes the checkpoint records"
            ))
        })?;
        let mut timings = Vec::new();
        while !rest.is_empty() {
            let (t, tail): (TickTiming, &[u8]) =
                postcard::take_from_bytes(rest).map_err(|e| corrupt(e.to_string()))?;
            timings.push(t);
            rest = tail;
        }
        if timings.len() as u64 != ticks {
            return Err(corrupt(format!(
                "{} ticks logged where the checkpoint says {ticks}",
                timings.len()
            )));
        }
        Ok(timings)
    }

    /// The coordinator's state at the run's global checkpoint (`--resume`).
    pub fn load_global(&self) -> Result<CoordinatorState, CheckpointError> {
        let global = checkpoint::read_global(&self.dir, &self.header.run)?;
        let expected = Header {
            ticks: global.ticks,
            ..self.header.clone()
        };
        let saved: Saved = checkpoint::read(&self.dir, &expected)?;
        let mut state = saved.state;
        state.timings = self.read_ticks(saved.tick_log_len, state.ticks)?;
        self.previous.set(Some(global.ticks));
        self.logged.set((state.timings.len(), saved.tick_log_len));
        Ok(state)
    }

    /// Removes the coordinator's checkpoints and the global record (a run that completed
    /// needs none), and the directory once it is empty.
    pub fn remove_all(&self) {
        checkpoint::remove_older(&self.dir, Process::Coordinator, u64::MAX);
        let _ = std::fs::remove_file(self.tick_log());
        let _ = std::fs::remove_file(self.dir.join(checkpoint::GLOBAL_FILE));
        let _ = std::fs::remove_dir(&self.dir);
    }
}

impl ClockCheckpoints for CoordinatorCheckpoints {
    fn plan(&self) -> CheckpointPlan {
        self.plan
    }

    fn save(&self, state: &CoordinatorState) -> Result<(), String> {
        let header = Header {
            ticks: state.ticks,
            ..self.header.clone()
        };
        checkpoint::create_dir(&self.dir).map_err(|e| e.to_string())?;
        let (logged, _) = self.logged.get();
        let new = state.timings.get(logged..).unwrap_or_default();
        let tick_log_len = self.append_ticks(new).map_err(|e| e.to_string())?;
        let saved = SavedRef {
            state,
            tick_log_len,
        };
        checkpoint::write(&self.dir, &header, &saved).map_err(|e| e.to_string())?;
        let global = Global {
            run: header.run.clone(),
            ticks: state.ticks,
        };
        checkpoint::write_global(&self.dir, &global).map_err(|e| e.to_string())?;
        if let Some(previous) = self.previous.replace(Some(state.ticks)) {
            checkpoint::remove_older(&self.dir, Process::Coordinator, previous);
        }
        Ok(())
    }
}
