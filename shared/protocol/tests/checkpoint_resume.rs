//! An engine restored from its checkpoint state computes exactly what the engine it was taken
//! from computes: every agent of a scenario is driven round by round in lockstep (each stage
//! reads its neighbours' published estimates of that stage), and at a tick boundary every
//! engine's state goes through its postcard bytes into a fresh engine built from the same
//! files. From there on both runs give bit-identical rows, to the end of the schedule: Example
//! 1 (sliding mode), Example 2 (adaptive backstepping, its stiff solver and its reference
//! hold), a data scenario and the masked mode.

mod common;

use common::*;
use dptco_engine::clock::Tick;
use dptco_engine::engine::{AgentEngine, EngineState, Row, StageOutcome};
use dptco_formats::privacy_spec::PrivacyMode;
use dptco_formats::scenario::{Overrides, Scenario};

/// Every agent's engine of `scenario`, built from its files; in the masked mode with a
/// fixed zero-sum mask of `p_i(t0)`.
fn engines(scenario: &Scenario) -> Vec<AgentEngine> {
    let privates = scenario.load_all_private().unwrap();
    let n = privates.len();
    let mut engines: Vec<AgentEngine> = privates
        .iter()
        .map(|p| AgentEngine::new(scenario.agent_params(p).unwrap()).unwrap())
        .collect();
    if scenario.spec.privacy.mode == PrivacyMode::Masked {
        let dim = scenario.spec.dimension;
        for (i, e) in engines.iter_mut().enumerate() {
            let shift = if i + 1 == n { -(n as f64 - 1.0) } else { 1.0 };
            e.mask_initial_p(&vec![0.25 * shift; dim]).unwrap();
        }
    }
    engines
}

/// Runs `tick`'s stages on every engine in lockstep; returns each engine's completed row.
fn run_tick(engines: &mut [AgentEngine], tick: &Tick, stages: u32) -> Vec<Row> {
    let mut rows = vec![None; engines.len()];
    for stage in 0..stages {
        let published: Vec<Vec<f64>> = engines.iter().map(|e| e.published().to_vec()).collect();
        for (i, e) in engines.iter_mut().enumerate() {
            let inputs: Vec<&[f64]> = e
                .neighbours()
                .iter()
                .map(|(j, _)| published[*j].as_slice())
                .collect();
            match e.stage(tick, stage, &inputs).unwrap() {
                StageOutcome::TickComplete(row) => rows[i] = Some(row),
                StageOutcome::Continue => {}
                StageOutcome::Accepted(_) => unreachable!("fixed schedules only"),
            }
        }
    }
    rows.into_iter()
        .map(|r| r.expect("a row per tick"))
        .collect()
}

/// Bit patterns of a row, every column.
fn bits(row: &Row) -> Vec<u64> {
    let mut out = vec![row.t.to_bits(), row.mu.to_bits()];
    for v in [&row.y, &row.varpi, &row.u, &row.p] {
        out.extend(v.iter().map(|x| x.to_bits()));
    }
    out.extend(row.theta_hat.map(f64::to_bits));
    out.extend(row.x.iter().flatten().map(|x| x.to_bits()));
    out
}

/// Runs `dir` (with `overrides`) to the end twice: straight through, and with every engine
/// replaced at tick `at` by a fresh one restored from its state's postcard bytes. Asserts that
/// every row from there on is bit-identical, and returns the rows compared.
fn resumes_bit_identically(
    dir: &std::path::Path,
    overrides: &Overrides,
    at_fraction: f64,
) -> usize {
    let scenario = load(dir, overrides);
    let schedule = scenario.schedule();
    let stages = scenario.spec.schedule.scheme.stages() as u32;
    let at = ((schedule.ticks.len() as f64) * at_fraction) as usize;
    let mut straight = engines(&scenario);
    let mut resumed = engines(&scenario);
    let mut compared = 0;
    for (k, tick) in schedule.ticks.iter().enumerate() {
        if k == at {
            let states: Vec<Vec<u8>> = resumed
                .iter()
                .map(|e| postcard::to_allocvec(&e.snapshot()).unwrap())
                .collect();
            // Fresh engines (and, in the masked mode, their masks, which the state overrides).
            resumed = engines(&scenario);
            for (e, bytes) in resumed.iter_mut().zip(&states) {
                let state: EngineState = postcard::from_bytes(bytes).unwrap();
                e.restore(state).unwrap();
            }
        }
        let a = run_tick(&mut straight, tick, stages);
        let b = run_tick(&mut resumed, tick, stages);
        for (i, (x, y)) in a.iter().zip(&b).enumerate() {
            assert_eq!(
                bits(x),
                bits(y),
                "{}: agent index {i}, tick {k}",
                dir.display()
            );
        }
        compared += usize::from(k >= at) * a.len();
    }
    assert!(compared > 0);
    compared
}

#[test]
fn example_1_resumes_bit_identically() {
    resumes_bit_identically(&scenario("paper-example1"), &Overrides::default(), 0.5);
}

#[test]
fn example_2_resumes_bit_identically_through_its_hold_and_stiff_solver() {
    // Late in the run: the stiff solver's step memory and the reference hold are in play.
    resumes_bit_identically(&scenario("paper-example2"), &Overrides::default(), 0.9);
}

#[test]
fn a_data_scenario_resumes_bit_identically() {
    resumes_bit_identically(&scenario("diabetes-ring6"), &Overrides::default(), 0.3);
}

#[test]
fn the_masked_mode_resumes_bit_identically() {
    let masked = Overrides {
        privacy: Some(PrivacyMode::Masked),
        ..Overrides::default()
    };
    resumes_bit_identically(&scenario("quadratic-ring6"), &masked, 0.5);
}

#[test]
fn a_state_of_another_shape_is_refused() {
    let one = load(&scenario("paper-example1"), &Overrides::default());
    let two = load(&scenario("paper-example2"), &Overrides::default());
    let state = engines(&one)[0].snapshot();
    let mut other = engines(&two).remove(0);
    let e = other.restore(state).unwrap_err();
    assert!(e.to_string().contains("cannot restore"), "{e}");
}
