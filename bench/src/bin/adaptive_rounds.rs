//! `adaptive-rounds`: the rounds an adaptive schedule and a fixed RK4 schedule need for the
//! same whole-path accuracy (BENCHMARKS.md section 10), in one process, printed as the
//! section's table. About half an hour, almost all of it in the fine fixed runs and their
//! references.
//!
//! ```sh
//! cargo run --release -p dptco-bench --bin adaptive-rounds
//! ```
//!
//! For each scenario and `rtol`, the adaptive schedule (`dp54`, `atol = rtol`) is run and its
//! whole-path accuracy measured against its own grid refined 8 times
//! (`dptco_tests::inproc::path_accuracy`, the measure of the accuracy tests); then fixed RK4
//! ticks with `max_step` 0.1, 0.05, ... until one is at least as accurate.

use dptco_formats::scenario::Overrides;
use dptco_protocol::simulate::Simulation;
use dptco_tests::inproc::{adaptive_ticks, path_accuracy, scaffold, PathAccuracy};
use dptco_tests::{load_all, scenario, topology};
use std::path::Path;

/// The finest fixed step tried.
const FINEST: f64 = 1e-4;

/// One measured schedule.
struct Measured {
    accuracy: PathAccuracy,
    run: Simulation,
}

fn measure(dir: &Path, overrides: &Overrides, rtol: f64) -> Measured {
    let (scn, privates) = load_all(dir, overrides);
    let (accuracy, run) = path_accuracy(&scn, &privates, rtol, rtol);
    Measured { accuracy, run }
}

/// The coarsest fixed RK4 step (halving from 0.1) at least as accurate as `absolute`.
fn coarsest_fixed(dir: &Path, eps: Option<f64>, rtol: f64, absolute: f64) -> (f64, Measured) {
    let mut max_step = 0.1;
    loop {
        let overrides = Overrides {
            max_step: Some(max_step),
            eps,
            ..Overrides::default()
        };
        let fixed = measure(dir, &overrides, rtol);
        if fixed.accuracy.absolute <= absolute || max_step < FINEST {
            return (max_step, fixed);
        }
        max_step /= 2.0;
    }
}

fn main() {
    let ring6 = dptco_formats::topology::load(&topology("ring6"))
        .unwrap_or_else(|e| panic!("the shipped ring: {e}"));
    let quadratic = scaffold(&ring6, 3, 7);
    let cases = [
        ("paper-example1", scenario("paper-example1"), None),
        ("paper-example2", scenario("paper-example2"), Some(1e-2)),
        ("scaffolded quadratic", quadratic, None),
    ];
    println!("| scenario | rtol | adaptive dp54: rounds (accepted/rejected) | deviation | fixed rk4: max_step | rounds | deviation | rounds fixed / adaptive |");
    println!("|---|---|---|---|---|---|---|---|");
    for (label, dir, eps) in cases {
        for rtol in [1e-6, 1e-9] {
            let adaptive = measure(&dir, &adaptive_ticks("dp54", rtol, eps), rtol);
            let (max_step, fixed) = coarsest_fixed(&dir, eps, rtol, adaptive.accuracy.absolute);
            println!(
                "| {label} | {rtol:e} | {} ({}/{}) | {:.2e} | {max_step} | {} | {:.2e} | {:.1} |",
                adaptive.run.rounds,
                adaptive.run.accepted_steps,
                adaptive.run.rejected_steps,
                adaptive.accuracy.absolute,
                fixed.run.rounds,
                fixed.accuracy.absolute,
                fixed.run.rounds as f64 / adaptive.run.rounds as f64
            );
        }
    }
}
