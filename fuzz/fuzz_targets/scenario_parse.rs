//! Fuzz target: the scenario parsers on arbitrary text. The input is a public file and a
//! private file separated by a NUL byte. Both are deserialised (`toml::from_str` into
//! `PublicSpec` / `PrivateSpec`) and validated (`scenario::parse_public`, then
//! `Scenario::parse_private` against the accepted public part on the ring of six, and the
//! schedule length check's `Schedule::tick_count`). Nothing may panic, and what is accepted
//! must satisfy the validation rules.

#![no_main]

use dptco_engine::clock::Schedule;
use dptco_engine::objective::Objective;
use dptco_formats::scenario::{self, PrivateSpec, PublicSpec, Scenario};
use dptco_formats::topology;
use libfuzzer_sys::fuzz_target;
use std::path::{Path, PathBuf};

fn finite_of_len(v: &[f64], m: usize) -> bool {
    v.len() == m && v.iter().all(|x| x.is_finite())
}

fn square_finite(a: &[Vec<f64>], m: usize) -> bool {
    a.len() == m && a.iter().all(|r| finite_of_len(r, m))
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let (public, private) = text.split_once('\0').unwrap_or((text, ""));
    let _ = toml::from_str::<PublicSpec>(public);
    let _ = toml::from_str::<PrivateSpec>(private);
    let Ok(spec) = scenario::parse_public(Path::new("fuzz/scenario.toml"), public) else {
        return;
    };
    assert!(spec.big_t.is_finite() && spec.big_t > 0.0);
    assert!(spec.t0.is_finite());
    assert!(spec.end.eps > 0.0 && spec.end.eps < 1.0);
    assert!((1..=dptco_engine::MAX_DIMENSION).contains(&spec.dimension));
    assert!(spec.gains.alpha.is_class_k_infinity());
    assert!(spec.schedule.max_step.is_finite() && spec.schedule.max_step > 0.0);
    let scenario = Scenario {
        dir: PathBuf::from("fuzz"),
        file: PathBuf::from("fuzz/scenario.toml"),
        spec,
        topology_file: PathBuf::from("ring(6)"),
        topology: topology::ring(6).expect("ring of six"),
    };
    let s = &scenario.spec.schedule;
    let _ = Schedule::tick_count(&scenario.clock(), scenario.t_end(), s.max_step, s.spacing);
    let file = Path::new("fuzz/private/agent-1.toml");
    let Ok(p) = scenario.parse_private(file, 1, private) else {
        return;
    };
    let m = scenario.spec.dimension;
    assert_eq!(p.id, 1);
    assert!(finite_of_len(&p.generator.varpi0, m) && finite_of_len(&p.generator.p0, m));
    match &p.objective {
        Objective::Quadratic { a, b } => assert!(square_finite(a, m) && finite_of_len(b, m)),
        Objective::ExpQuadratic {
            p,
            q,
            zd1,
            zd2,
            delta,
        } => {
            assert!(square_finite(p, m) && square_finite(q, m));
            assert!(finite_of_len(zd1, m) && finite_of_len(zd2, m) && delta.is_finite());
        }
        Objective::Formation {
            source,
            offset,
            initial_output,
            ..
        } => assert!(
            finite_of_len(source, m)
                && finite_of_len(offset, m)
                && finite_of_len(initial_output, m)
        ),
        // A data family reads its data file from disk, which the fuzz inputs do not provide.
        Objective::LeastSquares(fit) | Objective::Logistic(fit) => {
            assert!(fit.dim() == m && fit.features.iter().all(|x| x.is_finite()))
        }
    }
});
