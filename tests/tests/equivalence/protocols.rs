//! The per-tick protocol (one coordinator round per tick, the agents chaining a tick's stages
//! among themselves) and the per-stage protocol (one coordinator round per stage) compute the
//! same values: for both paper examples on two topologies, over iceoryx2 and over zenoh on
//! loopback, the trajectory files of the two protocols are byte for byte the same, and equal
//! to the last bit to `coordinator simulate`'s; so are they for Heun and Euler on the
//! quadratic ring. The scenario's `[runtime] protocol` and the flag choose the protocol.

use dptco_tests::*;
use std::path::Path;

/// Runs `scenario` (with `extra` flags) in process and under each protocol (with the
/// `transport` flags), and compares every trajectory file.
fn compare_protocols(scenario: &Path, extra: &[&str], transport: &[&str], name: &str) {
    let sim = scratch(&format!("{name}-sim"));
    simulate(scenario, &sim, extra);
    let mut outs = Vec::new();
    for protocol in ["per-stage", "per-tick"] {
        let out = scratch(&format!("{name}-{protocol}"));
        // Run ids are at most 32 characters: the name, `s` or `t`, the test's own suffix.
        let run = run_id(&format!("{name}-{}", &protocol[4..5]));
        let mut flags: Vec<&str> = extra.iter().chain(transport).copied().collect();
        flags.extend(["--protocol", protocol, "--quiet"]);
        let o = launch(scenario, &out, &run, &flags);
        assert!(
            o.status.success(),
            "{protocol}: launch failed: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let s = summary(&out);
        assert_eq!(
            s["protocol"], protocol,
            "{protocol}: summary.json's protocol"
        );
        assert_eq!(
            s["ticks"], s["scheduled_ticks"],
            "{protocol}: the run did not finish"
        );
        assert_bit_identical(&sim, &out);
        outs.push(out);
    }
    let ids: Vec<u64> = summary(&sim)["per_agent"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["id"].as_u64().unwrap())
        .collect();
    for id in ids {
        let file = format!("agent-{id}.csv");
        let bytes: Vec<Vec<u8>> = outs
            .iter()
            .map(|o| std::fs::read(o.join(&file)).unwrap())
            .collect();
        assert!(
            bytes[0] == bytes[1],
            "{name}: {file} differs between the protocols"
        );
    }
}

/// The ring of six.
const RING: &[&str] = &[];
/// Over zenoh on loopback.
const ZENOH: &[&str] = &["--transport", "zenoh"];

fn star6() -> String {
    topology("star6").to_str().unwrap().to_owned()
}

#[test]
fn example1_on_the_ring_is_the_same_under_both_protocols() {
    compare_protocols(&scenario("paper-example1"), RING, &[], "pt-ex1-ring");
}

#[test]
fn example1_on_the_star_is_the_same_under_both_protocols() {
    let t = star6();
    compare_protocols(
        &scenario("paper-example1"),
        &["--topology", &t, "--eps", "1e-3"],
        &[],
        "pt-ex1-star",
    );
}

#[test]
fn example2_on_the_ring_is_the_same_under_both_protocols() {
    compare_protocols(
        &scenario("paper-example2"),
        &["--eps", "1e-2"],
        &[],
        "pt-ex2-ring",
    );
}

#[test]
fn example2_on_the_star_is_the_same_under_both_protocols() {
    let t = star6();
    compare_protocols(
        &scenario("paper-example2"),
        &["--topology", &t, "--eps", "1e-2"],
        &[],
        "pt-ex2-star",
    );
}

#[test]
fn example1_over_zenoh_is_the_same_under_both_protocols() {
    compare_protocols(&scenario("paper-example1"), RING, ZENOH, "pt-z-ex1");
}

#[test]
fn example1_on_the_star_over_zenoh_is_the_same_under_both_protocols() {
    let t = star6();
    compare_protocols(
        &scenario("paper-example1"),
        &["--topology", &t, "--eps", "1e-3"],
        ZENOH,
        "pt-z-ex1-star",
    );
}

#[test]
fn example2_over_zenoh_is_the_same_under_both_protocols() {
    compare_protocols(
        &scenario("paper-example2"),
        &["--eps", "1e-2"],
        ZENOH,
        "pt-z-ex2",
    );
}

/// `[runtime] protocol` in the scenario chooses the protocol and the `--protocol` flag
/// overrides it (an unknown value: `bad_input/runtime.rs`).
#[test]
fn the_scenario_chooses_the_protocol_and_the_flag_overrides_it() {
    let dir = scenario_copy("quadratic-ring6", "proto-scenario");
    let file = dir.join("scenario.toml");
    let text = std::fs::read_to_string(&file).unwrap();
    std::fs::write(
        &file,
        format!("{text}\n[runtime]\nprotocol = \"per-stage\"\n"),
    )
    .unwrap();
    for (flags, expected) in [
        (vec!["--quiet"], "per-stage"),
        (vec!["--quiet", "--protocol", "per-tick"], "per-tick"),
    ] {
        let out = scratch(&format!("proto-scenario-{expected}"));
        let o = launch(&dir, &out, &run_id("pt-scen"), &flags);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert_eq!(summary(&out)["protocol"], expected, "{flags:?}");
    }
}

/// The two-stage and one-stage schemes too: a tick of Heun chains two stages, a tick of Euler
/// one (its only stage reads the estimates of the previous tick).
#[test]
fn heun_and_euler_are_the_same_under_both_protocols() {
    for scheme in ["heun", "euler"] {
        compare_protocols(
            &scenario("quadratic-ring6"),
            &["--scheme", scheme],
            &[],
            &format!("pt-{scheme}"),
        );
    }
}
