//! `summary.json` keeps its keys and values now that the record's words are typed: records
//! written before (a launch's record over iceoryx2, and one edited to zenoh, per-stage, a hold
//! and a failure; both with the keys added since, `restarts` and the failure's `transient`)
//! read back into the typed fields and are written again to the same text.

use dptco_formats::output::{self, RunMode, RunRecord, TransportKind, SUMMARY_FILE};
use dptco_formats::scenario::EndPolicy;
use dptco_os::placement::Placement;
use dptco_wire::protocol::Protocol;
use std::path::{Path, PathBuf};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn scratch(name: &str) -> PathBuf {
    let dir =
        std::env::temp_dir().join(format!("dptco-summary-json-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Reads `name`, writes it with [`output::write_summary`], checks that the text written is the
/// fixture's and returns the record.
fn round_trip(name: &str) -> RunRecord {
    let path = fixture(name);
    let before = std::fs::read_to_string(&path).unwrap();
    let record = RunRecord::read(&path).unwrap();
    let dir = scratch(name);
    let written = output::write_summary(&dir, &record).unwrap();
    assert_eq!(written, dir.join(SUMMARY_FILE));
    let after = std::fs::read_to_string(&written).unwrap();
    assert_eq!(after, before, "{name} is written back differently");
    std::fs::remove_dir_all(&dir).unwrap();
    record
}

#[test]
fn a_launch_record_over_iceoryx2_reads_back_typed_and_is_written_the_same() {
    let r = round_trip("record-iceoryx2-per-tick.json");
    assert_eq!(r.mode, RunMode::Processes);
    assert_eq!(r.transport, Some(TransportKind::Iceoryx2));
    assert_eq!(r.protocol, Some(Protocol::PerTick));
    assert_eq!(r.end_policy, EndPolicy::Stop);
    let placed = r.placement.as_ref().unwrap();
    assert_eq!(placed.requested, Placement::Auto);
    assert_eq!(placed.resolved, Placement::OneCore);
    assert_eq!(placed.probe_same_core_us, Some(5.35547));
}

#[test]
fn a_zenoh_per_stage_hold_record_reads_back_typed_and_is_written_the_same() {
    let r = round_trip("record-zenoh-per-stage-hold.json");
    assert_eq!(r.transport, Some(TransportKind::Zenoh));
    assert_eq!(r.protocol, Some(Protocol::PerStage));
    assert_eq!(r.end_policy, EndPolicy::Hold);
    assert_eq!((r.hold_until, r.hold_ticks), (Some(1.5), Some(42)));
    let placed = r.placement.as_ref().unwrap();
    assert_eq!(
        (placed.requested, placed.resolved),
        (Placement::Scheduler, Placement::Scheduler)
    );
    assert_eq!(placed.probe_cross_core_us, None);
    assert_eq!(r.failure.as_ref().map(|f| f.agent), Some(3));
}

/// The words' names are those of the enums' own `name`s.
#[test]
fn the_words_are_written_by_their_names() {
    for mode in [RunMode::InProcess, RunMode::Processes] {
        assert_eq!(serde_json::to_value(mode).unwrap(), mode.name());
        assert_eq!(mode.to_string(), mode.name());
    }
    assert_eq!(RunMode::InProcess.name(), "in-process");
    for transport in [TransportKind::Iceoryx2, TransportKind::Zenoh] {
        assert_eq!(serde_json::to_value(transport).unwrap(), transport.name());
    }
    assert_eq!(TransportKind::Iceoryx2.name(), "iceoryx2");
}

/// A summary without `end_policy` (written before the hold policy) reads as `stop`; a word
/// that is not one of the names is refused, naming the file.
#[test]
fn an_old_summary_reads_as_stop_and_an_unknown_word_is_refused() {
    let text = std::fs::read_to_string(fixture("record-iceoryx2-per-tick.json")).unwrap();
    let dir = scratch("old");
    let path = dir.join(SUMMARY_FILE);
    std::fs::write(&path, text.replace("  \"end_policy\": \"stop\",\n", "")).unwrap();
    assert_eq!(RunRecord::read(&path).unwrap().end_policy, EndPolicy::Stop);
    for (from, to, word) in [
        (
            "\"mode\": \"processes\"",
            "\"mode\": \"threads\"",
            "threads",
        ),
        (
            "\"transport\": \"iceoryx2\"",
            "\"transport\": \"tcp\"",
            "tcp",
        ),
        (
            "\"resolved\": \"one-core\"",
            "\"resolved\": \"two-cores\"",
            "two-cores",
        ),
    ] {
        std::fs::write(&path, text.replace(from, to)).unwrap();
        let message = RunRecord::read(&path).unwrap_err().to_string();
        assert!(
            message.starts_with(&format!("{}: ", path.display())),
            "{message}"
        );
        assert!(message.contains(word), "{message}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
