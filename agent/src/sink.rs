//! The agent's sink: its trajectory file, and its checkpoint files next to it.

use dptco_engine::engine::Row;
use dptco_formats::checkpoint::{self, Header};
use dptco_formats::output::TrajectoryWriter;
use dptco_protocol::checkpoint::{AgentCheckpoint, AgentState};
use dptco_protocol::drive::{AgentSink, SinkError};
use std::path::PathBuf;

/// Where this agent's checkpoints go.
pub struct Checkpoints {
    /// The checkpoint directory.
    pub dir: PathBuf,
    /// The header of every file (its `ticks` set per file).
    pub header: Header,
    /// The boundary of the newest checkpoint written, which is kept with the next one.
    pub previous: Option<u64>,
}

impl Checkpoints {
    /// Removes every checkpoint of this agent (a run that completed needs none), and the
    /// directory if it is then empty (the last process of the run to finish removes it).
    pub fn remove_all(&self) {
        checkpoint::remove_older(&self.dir, self.header.process, u64::MAX);
        let _ = std::fs::remove_dir(&self.dir);
    }
}

/// Rows to the trajectory file; checkpoints, if any, to their directory.
pub struct FileSink {
    /// The trajectory file.
    pub writer: TrajectoryWriter,
    /// The checkpoints, if the run makes them.
    pub checkpoints: Option<Checkpoints>,
}

impl AgentSink for FileSink {
    fn row(&mut self, row: &Row) -> Result<(), SinkError> {
        self.writer.write(row).map_err(|e| Box::new(e) as SinkError)
    }

    fn checkpoint(&mut self, state: &AgentState) -> Result<(), SinkError> {
        let Some(c) = &mut self.checkpoints else {
            return Ok(());
        };
        let header = Header {
            ticks: state.ticks,
            ..c.header.clone()
        };
        let payload = AgentCheckpoint {
            state: state.clone(),
            trajectory_len: self.writer.len(),
        };
        let (_, size) = checkpoint::write(&c.dir, &header, &payload)?;
        if c.previous.is_none() {
            tracing::debug!(bytes = size, "first checkpoint written");
        }
        // The global checkpoint is at least the previous one now (see
        // dptco_protocol::checkpoint): older ones are no longer needed.
        if let Some(previous) = c.previous {
            checkpoint::remove_older(&c.dir, c.header.process, previous);
        }
        c.previous = Some(state.ticks);
        Ok(())
    }
}
