//! `launch --record` writes every wire sample of a run; the `varpi` tables read back from the
//! recording equal the `varpi` columns of the run's trajectory files exactly.

use dptco_formats::recording::{Recording, FILE_NAME};
use dptco_tests::*;
use dptco_wire::message::WireMessage;

#[test]
fn recorded_varpi_tables_equal_the_trajectory_files() {
    let out = scratch("record");
    let o = launch(
        &scenario("quadratic-ring6"),
        &out,
        &run_id("rec"),
        &["--record"],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rec = Recording::read(&out.join(FILE_NAME)).expect("recording");
    assert_eq!(rec.header.agent_ids, vec![1, 2, 3, 4, 5, 6]);
    assert_eq!(rec.header.dimension, 2);
    let s = summary(&out);
    let rounds = s["rounds"].as_u64().unwrap() as usize;
    let clock = rec
        .records
        .iter()
        .filter(|r| matches!(r, WireMessage::Tick(_)))
        .count();
    // One clock sample per coordinator round: a stage (per-stage) or a tick (per-tick).
    let coordinator_rounds = match s["protocol"].as_str() {
        Some("per-stage") => rounds,
        Some("per-tick") => s["ticks"].as_u64().unwrap() as usize,
        other => panic!("summary.json's protocol: {other:?}"),
    };
    assert_eq!(
        clock,
        coordinator_rounds + 2,
        "Connected, every coordinator round, Stop"
    );
    let tables = rec.varpi_tables();
    assert_eq!(tables.len(), 6);
    for (id, rows) in &tables {
        assert_eq!(
            rows.len(),
            rounds + 1,
            "agent {id}: initial estimate plus one per round"
        );
        let (header, csv_rows) = csv(&out, *id);
        let cols: Vec<usize> = header
            .iter()
            .enumerate()
            .filter(|(_, h)| h.starts_with("varpi"))
            .map(|(j, _)| j)
            .collect();
        assert_eq!(cols.len(), 2);
        // Row r of the trajectory is the estimate published for round (r, 0).
        let at_tick_starts: Vec<&Vec<f64>> = rows
            .iter()
            .filter(|(_, stage, _)| *stage == 0)
            .map(|(_, _, v)| v)
            .collect();
        assert_eq!(at_tick_starts.len(), csv_rows.len(), "agent {id}");
        for (r, (rec_v, row)) in at_tick_starts.iter().zip(&csv_rows).enumerate() {
            for (c, &j) in cols.iter().enumerate() {
                assert_eq!(
                    rec_v[c].to_bits(),
                    row[j].to_bits(),
                    "agent {id}, row {r}, varpi{}",
                    c + 1
                );
            }
        }
    }
    // The reader command writes the same tables as CSV.
    let o = coordinator(&["recording", out.join(FILE_NAME).to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(out.join("varpi-agent-3.csv")).unwrap();
    assert_eq!(text, rec.varpi_csv(3).unwrap());
    assert_eq!(text.lines().count(), rounds + 2);
}
