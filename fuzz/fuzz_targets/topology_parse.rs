//! Fuzz target: `topology::parse` on arbitrary text. It must never panic, and every graph it
//! accepts must be connected and symmetric, with finite positive weights, no self-loop, a
//! Laplacian with zero row sums, and a `to_toml` that parses back to the same graph.

#![no_main]

use dptco_formats::topology::{self, MAX_AGENTS};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(t) = topology::parse(text, "fuzz.toml") else {
        return;
    };
    let n = t.n();
    assert!((1..=MAX_AGENTS).contains(&n));
    assert!(t.is_connected(), "accepted a disconnected graph");
    for i in 0..n {
        assert!(!t.neighbours(i).is_empty(), "accepted an isolated agent");
        for &(j, w) in t.neighbours(i) {
            assert_ne!(i, j, "accepted a self-loop");
            assert!(w.is_finite() && w > 0.0, "accepted weight {w}");
            assert!(
                t.neighbours(j).iter().any(|&(k, v)| k == i && v == w),
                "asymmetric neighbours"
            );
        }
    }
    let l = t.laplacian();
    assert_eq!(l, l.transpose(), "asymmetric Laplacian");
    for i in 0..n {
        let sum: f64 = l.row(i).iter().sum();
        let scale: f64 = l.row(i).iter().map(|x| x.abs()).sum();
        assert!(sum.abs() <= 1e-12 * scale.max(1.0));
    }
    let again = topology::parse(&t.to_toml(), "round trip").expect("to_toml parses back");
    assert_eq!(again, t, "to_toml round trip");
});
