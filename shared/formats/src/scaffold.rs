//! Scaffolding: a quadratic scenario for any topology, reproducible from a seed, so that any
//! graph size can be run and benchmarked. Produces file contents only; the caller writes them.
//!
//! Agent `i` gets `f_i(z) = (z - b_i)' A_i (z - b_i)` with `A_i = R_i' R_i + 0.5 I`
//! (`R_i` uniform in `[-1, 1]`, so `A_i` is symmetric positive definite), `b_i` uniform in
//! `[-3, 3]^m`, `varpi_i(t0)` uniform in `[-2, 2]^m`, `p_i(t0) = 0`, and no plant.
//!
//! # Generator gain and step
//!
//! In the natural clock `s` the generator is the linear system
//! `varpi' = -(L varpi + H (varpi - b) + p)`, `p' = L varpi`, with `H = diag(2 A_i)`. For a
//! Laplacian eigenvalue `lambda` and a Hessian eigenvalue `h` its modes solve
//! `r^2 + (lambda + h) r + lambda = 0`: the slow root decays at about `lambda / (lambda + h)`,
//! the fast one at about `lambda + h`. The slowest rate is estimated from the corners
//! `lambda in {lambda_2, lambda_N}`, `h in {h_min, h_max}` (the extreme Hessian eigenvalues of
//! the generated objectives), together with `h_min` for the consensus mode. The gain
//! `alpha = k mu` makes `s(t_end) = k ln(1/eps)`; `k` is chosen so that this slowest mode
//! decays by `e^-30` before `t_end`. The RK4 step in `s` keeps `h (lambda_N + h_max)` at most 2,
//! inside RK4's stability interval `(-2.78, 0)` on the real axis.

use crate::topology::{SplitMix64, Topology};
use dptco_engine::objective::check_spd;

/// `eps` of the scaffolded scenarios: the run ends at `T (1 - eps)`.
const EPS: f64 = 1e-3;

/// How many e-folds the slowest generator mode decays by `t_end`.
const DECAY_E_FOLDS: f64 = 30.0;

/// `h (lambda_N + h_max)` for the RK4 step in `s`.
const STEP_TIMES_FASTEST: f64 = 2.0;

/// Smallest gain coefficient `k` of `alpha = k mu`.
const MIN_GAIN: f64 = 10.0;

/// Largest RK4 step in `s`.
const MAX_STEP: f64 = 0.5;

/// The generator's gain and step for a graph and the Hessian bounds of its objectives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeneratorDesign {
    /// Estimated slowest decay rate in `s` of the generator's linearisation.
    pub slowest_rate: f64,
    /// Estimated fastest rate in `s`.
    pub fastest_rate: f64,
    /// `k` of `alpha = k mu`.
    pub gain: f64,
    /// RK4 step in `s` (`max_step`).
    pub max_step: f64,
}

/// Rate of the slow root of `r^2 + (lambda + h) r + lambda = 0` (its real part's magnitude).
fn slow_root(lambda: f64, h: f64) -> f64 {
    let b = lambda + h;
    let disc = b * b - 4.0 * lambda;
    if disc <= 0.0 {
        0.5 * b
    } else {
        // 2 lambda / (b + sqrt(disc)) = (b - sqrt(disc)) / 2 without cancellation.
        2.0 * lambda / (b + disc.sqrt())
    }
}

/// Round `x > 0` down to three significant digits.
fn round_down(x: f64) -> f64 {
    let e = 2 - x.log10().floor() as i32;
    if e >= 0 {
        let scale = 10f64.powi(e);
        (x * scale).floor() / scale
    } else {
        let scale = 10f64.powi(-e);
        (x / scale).floor() * scale
    }
}

/// Choose `alpha = k mu` and the RK4 step for Laplacian eigenvalues `lambda_2 <= lambda_N`
/// and Hessian eigenvalues in `[h_min, h_max]`, for a run ending at `T (1 - eps)`.
pub fn generator_design(
    lambda_2: f64,
    lambda_n: f64,
    h_min: f64,
    h_max: f64,
    eps: f64,
) -> GeneratorDesign {
    let mut slowest = h_min;
    for lambda in [lambda_2, lambda_n] {
        for h in [h_min, h_max] {
            slowest = slowest.min(slow_root(lambda, h));
        }
    }
    let fastest = lambda_n + h_max;
    let gain = (DECAY_E_FOLDS / slowest / (1.0 / eps).ln())
        .ceil()
        .max(MIN_GAIN);
    let max_step = round_down((STEP_TIMES_FASTEST / fastest).min(MAX_STEP));
    GeneratorDesign {
        slowest_rate: slowest,
        fastest_rate: fastest,
        gain,
        max_step,
    }
}

/// The files of a scaffolded scenario: `(relative path, contents)`.
pub fn quadratic_scenario(
    topology: &Topology,
    topology_file_name: &str,
    dimension: usize,
    seed: u64,
) -> Vec<(String, String)> {
    let mut rng = SplitMix64::new(seed);
    let mut uniform = |lo: f64, hi: f64| lo + (hi - lo) * rng.unit();
    let mut privates = Vec::new();
    let (mut h_min, mut h_max) = (f64::INFINITY, 0.0f64);
    for &id in topology.agents() {
        let r: Vec<Vec<f64>> = (0..dimension)
            .map(|_| (0..dimension).map(|_| uniform(-1.0, 1.0)).collect())
            .collect();
        let a: Vec<Vec<f64>> = (0..dimension)
            .map(|i| {
                (0..dimension)
                    .map(|j| {
                        (0..dimension).map(|k| r[k][i] * r[k][j]).sum::<f64>()
                            + if i == j { 0.5 } else { 0.0 }
                    })
                    .collect()
            })
            .collect();
        // The Hessian of (z - b)' A (z - b) is 2 A; A >= 0.5 I by construction.
        let (lo, hi) = check_spd("a", &a, dimension).unwrap_or((0.5, 0.5));
        h_min = h_min.min(2.0 * lo);
        h_max = h_max.max(2.0 * hi);
        let b: Vec<f64> = (0..dimension).map(|_| uniform(-3.0, 3.0)).collect();
        let v0: Vec<f64> = (0..dimension).map(|_| uniform(-2.0, 2.0)).collect();
        privates.push((
            format!("private/agent-{id}.toml"),
            format!(
                "# Private to agent {id}.\nid = {id}\n\n[objective]\nfamily = \"quadratic\"\na = {}\nb = {}\n\n[generator]\nvarpi0 = {}\np0 = {}\n",
                matrix(&a),
                vector(&b),
                vector(&v0),
                vector(&vec![0.0; dimension])
            ),
        ));
    }
    let spectrum = topology.spectrum();
    let design = generator_design(spectrum.lambda_2, spectrum.lambda_n, h_min, h_max, EPS);
    let name = format!("quadratic-{}", topology.name());
    let mut files = vec![(
        "scenario.toml".to_string(),
        format!(
            "name = \"{name}\"\n\
             description = \"Scaffolded quadratic scenario on {} ({} agents), seed {seed}; no plant.\"\n\
             topology = \"{topology_file_name}\"\n\
             agents = {agents}\n\
             dimension = {dimension}\n\
             T = 1.0\n\
             t0 = 0.0\n\n\
             # lambda_2 = {l2:.6}, lambda_N = {ln:.6}, Hessian eigenvalues in [{h_min:.4}, {h_max:.4}]:\n\
             # slowest generator rate in s about {slow:.4e}, fastest about {fast:.4}.\n\
             [gains]\n\
             alpha = {{ family = \"linear\", k = {k:?} }}\n\n\
             [schedule]\n\
             scheme = \"rk4\"\n\
             max_step = {max_step:?}\n\
             spacing = \"uniform-s\"\n\n\
             [end]\n\
             eps = {EPS:e}\n\
             policy = \"stop\"\n",
            topology.name(),
            topology.n(),
            agents = topology.n(),
            l2 = spectrum.lambda_2,
            ln = spectrum.lambda_n,
            slow = design.slowest_rate,
            fast = design.fastest_rate,
            k = design.gain,
            max_step = design.max_step,
        ),
    )];
    files.extend(privates);
    files
}

fn vector(v: &[f64]) -> String {
    format!(
        "[{}]",
        v.iter()
            .map(|x| format!("{x:?}"))
            .collect::<Vec<_>>()
            .join(", ")
    )
}

fn matrix(m: &[Vec<f64>]) -> String {
    format!(
        "[{}]",
        m.iter().map(|r| vector(r)).collect::<Vec<_>>().join(", ")
    )
}
