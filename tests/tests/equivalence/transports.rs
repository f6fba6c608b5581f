//! The multi-process runtime performs the same floating-point operations as the in-process
//! simulator: every agent's trajectory file is identical to the last bit (which implies the
//! required agreement within 1e-12), over iceoryx2 and over zenoh (TCP on loopback; across
//! network namespaces in `hosts.rs`).

use dptco_tests::*;
use std::path::Path;

fn compare(scenario: &Path, extra: &[&str], name: &str) {
    compare_over(scenario, extra, &[], name);
}

/// [`compare`] with `transport` flags for the launch only.
fn compare_over(scenario: &Path, extra: &[&str], transport: &[&str], name: &str) {
    let sim = scratch(&format!("{name}-sim"));
    let procs = scratch(&format!("{name}-procs"));
    simulate(scenario, &sim, extra);
    let launch_flags: Vec<&str> = extra.iter().chain(transport).copied().collect();
    let out = launch(scenario, &procs, &run_id(name), &launch_flags);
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

/// Over zenoh on loopback: the coordinator's router session and six client sessions, the
/// launcher's own run key.
const ZENOH: [&str; 2] = ["--transport", "zenoh"];

#[test]
fn paper_example1_over_zenoh_is_bit_identical() {
    compare_over(&scenario("paper-example1"), &[], &ZENOH, "eq-zenoh-ex1");
}

#[test]
fn paper_example2_over_zenoh_is_bit_identical() {
    compare_over(
        &scenario("paper-example2"),
        &["--eps", "1e-2"],
        &ZENOH,
        "eq-zenoh-ex2",
    );
}

#[test]
fn quadratic_ring6_over_zenoh_is_bit_identical() {
    compare_over(&scenario("quadratic-ring6"), &[], &ZENOH, "eq-zenoh-quad");
}

#[test]
fn quadratic_on_path6_over_zenoh_is_bit_identical() {
    let t = topology("path6");
    compare_over(
        &scenario("quadratic-ring6"),
        &["--topology", t.to_str().unwrap()],
        &ZENOH,
        "eq-zenoh-path6",
    );
}

/// The masked mode over zenoh: the key exchange crosses the network before the first tick
/// (its random keys make the run differ from the simulator's in the last bits), and the run
/// still reaches the optimum.
#[test]
fn masked_mode_over_zenoh_reaches_the_optimum() {
    let out = scratch("eq-zenoh-masked");
    let o = launch(
        &scenario("quadratic-ring6"),
        &out,
        &run_id("eq-zenoh-masked"),
        &["--transport", "zenoh", "--privacy", "masked", "--quiet"],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = summary(&out);
    assert_eq!(s["transport"], "zenoh");
    assert_eq!(s["ticks"], s["scheduled_ticks"]);
    assert!(s["max_varpi_error"].as_f64().unwrap() <= 1e-10, "{s}");
}
