//! The coordinator's checkpoints: its state at each checkpoint boundary and the run's global
//! checkpoint record, under `OUT/checkpoints/` (`dptco_formats::checkpoint`).

use dptco_formats::checkpoint::{self, CheckpointError, Global, Header, Process};
use dptco_formats::scenario::Scenario;
use dptco_protocol::checkpoint::{CheckpointPlan, ClockCheckpoints, CoordinatorState};
use std::cell::Cell;
use std::path::{Path, PathBuf};

/// The coordinator's checkpoint files of one run.
pub struct CoordinatorCheckpoints {
    plan: CheckpointPlan,
    dir: PathBuf,
    header: Header,
    /// The newest boundary saved, kept with the next one.
    previous: Cell<Option<u64>>,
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
        }
    }

    /// The coordinator's state at the run's global checkpoint (`--resume`).
    pub fn load_global(&self) -> Result<CoordinatorState, CheckpointError> {
        let global = checkpoint::read_global(&self.dir, &self.header.run)?;
        let expected = Header {
            ticks: global.ticks,
            ..self.header.clone()
        };
        let state: CoordinatorState = checkpoint::read(&self.dir, &expected)?;
        self.previous.set(Some(global.ticks));
        Ok(state)
    }

    /// Removes the coordinator's checkpoints and the global record (a run that completed
    /// needs none), and the directory once it is empty.
    pub fn remove_all(&self) {
        checkpoint::remove_older(&self.dir, Process::Coordinator, u64::MAX);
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
        checkpoint::write(&self.dir, &header, state).map_err(|e| e.to_string())?;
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
