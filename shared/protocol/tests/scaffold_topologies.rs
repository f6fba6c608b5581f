//! Scaffolded quadratic scenarios on every shipped topology reach their closed-form optimum.

mod common;

use common::*;
use dptco_engine::gains::GainFn;
use dptco_engine::objective::Objective;
use dptco_formats::scenario::PrivateSpec;
use dptco_formats::topology::{self, Topology};
use nalgebra::{DMatrix, DVector};

const SEEDS: [u64; 2] = [1, 2024];

fn shipped(name: &str) -> Topology {
    topology::load(&topology(name)).unwrap_or_else(|e| panic!("{e}"))
}

/// `z* = (sum_i A_i)^{-1} sum_i A_i b_i` for `f_i = (z - b_i)' A_i (z - b_i)`.
fn closed_form_optimum(privates: &[PrivateSpec]) -> Vec<f64> {
    let m = privates[0].generator.varpi0.len();
    let mut a_sum = DMatrix::<f64>::zeros(m, m);
    let mut rhs = DVector::<f64>::zeros(m);
    for p in privates {
        let Objective::Quadratic { a, b } = &p.objective else {
            panic!("agent {}: the scaffold writes quadratic objectives", p.id);
        };
        let a = DMatrix::from_fn(m, m, |i, j| a[i][j]);
        rhs += &a * DVector::from_column_slice(b);
        a_sum += a;
    }
    let z = a_sum
        .lu()
        .solve(&rhs)
        .expect("sum of positive-definite matrices");
    z.iter().copied().collect()
}

#[test]
fn scaffolded_scenarios_converge_on_every_topology() {
    for name in TOPOLOGIES {
        let topology = shipped(name);
        for seed in SEEDS {
            let dir = scaffold(&topology, 2, seed);
            let r = run(&dir, &Default::default());
            assert!(r.sim.failure.is_none(), "{name}: {:?}", r.sim.failure);
            assert_eq!(r.summary.t_reached, r.scenario.t_end());
            let z = closed_form_optimum(&r.privates);
            let dz = distance(&z, &r.summary.z_star);
            assert!(
                dz <= 1e-12,
                "{name}: solver and closed form differ by {dz:e}"
            );
            let worst = r
                .sim
                .rows
                .iter()
                .map(|rows| distance(&rows.last().unwrap().varpi, &z))
                .fold(0.0f64, f64::max);
            let GainFn::Linear { k } = r.scenario.spec.gains.alpha else {
                panic!("{name}: the scaffold uses alpha = k mu");
            };
            println!(
                "{name}, seed {seed}: alpha = {k} mu, max_step {}, {} ticks, varpi error {:e}",
                r.scenario.spec.schedule.max_step, r.sim.ticks, r.summary.max_varpi_error
            );
            assert!(
                r.summary.max_varpi_error <= 1e-10,
                "{name}, seed {seed}: varpi error {:e} at t_end",
                r.summary.max_varpi_error
            );
            assert!(worst <= 1e-10, "{name}: {worst:e} from the closed form");
            assert!(
                r.sim.ticks < 20_000,
                "{name}, seed {seed}: {} ticks",
                r.sim.ticks
            );
        }
    }
}

/// The scaffold's gain makes the slowest mode of the generator's (exact, since the objectives
/// are quadratic) linearisation decay by at least `e^-30` by `t_end`, and its step keeps
/// RK4 stable on the fastest mode.
#[test]
fn scaffolded_gain_and_step_fit_the_graph() {
    for name in TOPOLOGIES {
        let topology = shipped(name);
        for seed in SEEDS {
            let dir = scaffold(&topology, 2, seed);
            let scenario = load(&dir, &Default::default());
            let privates = scenario.load_all_private().expect("private files");
            let z = closed_form_optimum(&privates);
            let slowest = slowest_rate(&scenario, &privates, &z);
            let fastest = fastest_rate(&scenario, &privates, &z);
            let s_end = scenario.clock().s_of_t(scenario.t_end());
            let h = scenario.spec.schedule.max_step;
            println!(
                "{name}, seed {seed}: slowest rate {slowest:.4e}, s_end {s_end:.1}, decay e^-{:.1}; fastest {fastest:.3}, h * fastest {:.3}",
                slowest * s_end,
                h * fastest
            );
            assert!(
                slowest * s_end >= 30.0,
                "{name}, seed {seed}: the slowest mode decays only by e^-{}",
                slowest * s_end
            );
            assert!(
                h * fastest <= 2.0 + 1e-9,
                "{name}, seed {seed}: h * fastest = {} leaves RK4's stability margin",
                h * fastest
            );
        }
    }
}

#[test]
fn scaffolding_is_reproducible_from_the_seed() {
    let topology = shipped("random10");
    let a = dptco_formats::scaffold::quadratic_scenario(&topology, "topology.toml", 3, 5);
    let b = dptco_formats::scaffold::quadratic_scenario(&topology, "topology.toml", 3, 5);
    let c = dptco_formats::scaffold::quadratic_scenario(&topology, "topology.toml", 3, 6);
    assert_eq!(a, b);
    assert_ne!(a, c);
    assert_eq!(a.len(), topology.n() + 1);
    assert_eq!(a[0].0, "scenario.toml");
    // Three dimensions load and validate too.
    let dir = scaffold(&topology, 3, 5);
    let scenario = load(&dir, &Default::default());
    assert_eq!(scenario.spec.dimension, 3);
    assert_eq!(
        scenario.load_all_private().expect("private files").len(),
        10
    );
}
