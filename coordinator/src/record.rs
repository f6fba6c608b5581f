//! `coordinator record`: a read-only observer that writes every wire sample of a run to
//! `recording.postcard`, and `coordinator recording`, which turns a recording back into
//! per-agent `varpi` tables.

use crate::cli::{RecordingArgs, RunArgs};
use anyhow::{Context, Result};
use dptco_formats::recording::{self, Header, Recording, RecordingWriter};
use dptco_iox::{ObservedSample, Observer, COORDINATOR_NODE_NAME, LIVENESS_PERIOD};
use dptco_wire::message::{TickKind, WireMessage};
use std::io::Write;
use std::time::Instant;

/// The line `coordinator record` prints on stdout once it is attached to every service.
pub const RECORDER_ATTACHED: &str = "dptco-recorder-attached";

fn ends_run(sample: &ObservedSample) -> bool {
    matches!(&sample.message, WireMessage::Tick(t) if matches!(t.kind(), Some(TickKind::Stop | TickKind::Abort)))
}

/// Detects lost samples: every agent's estimates must advance by exactly one round.
struct GapCheck {
    stages: u64,
    last: Vec<Option<u64>>,
    first_gap: Option<String>,
}

impl GapCheck {
    fn new(stages: u64, agents: usize) -> Self {
        GapCheck {
            stages,
            last: vec![None; agents],
            first_gap: None,
        }
    }

    fn see(&mut self, sample: &ObservedSample) {
        let WireMessage::Estimate { header, .. } = &sample.message else {
            return;
        };
        let round = header.k * self.stages + u64::from(header.stage);
        let Some(last) = self.last.get_mut(header.agent as usize) else {
            return;
        };
        let expected = last.map_or(0, |r| r + 1);
        if round != expected && self.first_gap.is_none() {
            self.first_gap = Some(format!(
                "agent index {} jumped from round {expected} to {round}",
                header.agent
            ));
        }
        *last = Some(round);
    }
}

/// Record a run until its `Stop` or `Abort` tick, or until the coordinator is gone.
pub fn run(args: &RunArgs) -> Result<()> {
    let scenario = crate::cli::load_scenario(&args.scenario)?;
    let _out = crate::output_dir::join_run(&args.out, "coordinator record", &args.run)?;
    let mut observer = Observer::attach(&args.run).context("cannot attach to the run")?;
    let path = args.out.join(recording::FILE_NAME);
    let header = Header {
        version: recording::VERSION,
        run: args.run.clone(),
        dimension: scenario.spec.dimension as u32,
        agent_ids: scenario.topology.agents().to_vec(),
    };
    let mut writer = RecordingWriter::create(&path, &header)?;
    println!("{RECORDER_ATTACHED} {}", args.run);
    std::io::stdout().flush()?;
    let mut samples = Vec::new();
    let mut count = 0usize;
    let mut gaps = GapCheck::new(
        scenario.spec.schedule.scheme.stages() as u64,
        scenario.topology.n(),
    );
    let mut coordinator_gone = false;
    let mut next_check = Instant::now() + LIVENESS_PERIOD;
    loop {
        samples.clear();
        observer.drain(&mut samples)?;
        for s in &samples {
            gaps.see(s);
            writer.write(&s.message)?;
        }
        count += samples.len();
        if samples.iter().any(ends_run) {
            break;
        }
        let now = Instant::now();
        if now >= next_check {
            if coordinator_gone {
                tracing::warn!(
                    "the coordinator is gone without a last tick; the recording ends here"
                );
                break;
            }
            if !observer
                .nodes()?
                .iter()
                .any(|n| n.alive && n.name == COORDINATOR_NODE_NAME)
            {
                // It exits right after its last tick: drain once more before concluding.
                coordinator_gone = true;
                continue;
            }
            next_check = now + LIVENESS_PERIOD;
        }
        observer.wait(next_check.saturating_duration_since(now))?;
    }
    // Samples sent before the last tick but drained after it.
    samples.clear();
    observer.drain(&mut samples)?;
    for s in &samples {
        gaps.see(s);
        writer.write(&s.message)?;
    }
    count += samples.len();
    writer.flush()?;
    if let Some(lost) = gaps.first_gap {
        anyhow::bail!("the recording is incomplete: {lost} (the recorder fell more than its buffer behind the run)");
    }
    tracing::info!(samples = count, file = %path.display(), "recording complete");
    Ok(())
}

/// Write `varpi-agent-<id>.csv` for every agent of a recording.
pub fn tables(args: &RecordingArgs) -> Result<()> {
    let rec = Recording::read(&args.file)?;
    let out = args.out.clone().unwrap_or_else(|| {
        args.file
            .parent()
            .map(|p| p.to_path_buf())
            .unwrap_or_default()
    });
    std::fs::create_dir_all(&out)?;
    for id in rec.varpi_tables().keys() {
        let text = rec.varpi_csv(*id).expect("agent present");
        let path = out.join(format!("varpi-agent-{id}.csv"));
        std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))?;
        println!("{}", path.display());
    }
    Ok(())
}
