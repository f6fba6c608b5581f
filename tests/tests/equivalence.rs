//! The multi-process runtime performs the same floating-point operations as the in-process
//! simulator: every agent's trajectory file is identical to the last bit (which implies the
//! required agreement within 1e-12).

use dptco_tests::*;
use std::path::Path;

fn compare(scenario: &Path, extra: &[&str], name: &str) {
    let sim = scratch(&format!("{name}-sim"));
    let procs = scratch(&format!("{name}-procs"));
    simulate(scenario, &sim, extra);
    let out = launch(scenario, &procs, &run_id(name), extra);
    assert!(
        out.status.success(),
        "launch failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_bit_identical(&sim, &procs);
}

#[test]
fn quadratic_ring6_is_bit_identical() {
    compare(&scenario("quadratic-ring6"), &[], "eq-quad-ring6");
}

#[test]
fn quadratic_on_path6_is_bit_identical() {
    let t = topology("path6");
    compare(
        &scenario("quadratic-ring6"),
        &["--topology", t.to_str().unwrap()],
        "eq-quad-path6",
    );
}

#[test]
fn paper_example1_is_bit_identical() {
    compare(&scenario("paper-example1"), &[], "eq-ex1");
}

#[test]
fn paper_example1_on_star6_is_bit_identical() {
    let t = topology("star6");
    compare(
        &scenario("paper-example1"),
        &["--topology", t.to_str().unwrap(), "--eps", "1e-3"],
        "eq-ex1-star6",
    );
}

#[test]
fn paper_example2_is_bit_identical() {
    compare(&scenario("paper-example2"), &["--eps", "1e-2"], "eq-ex2");
}
