//! Whether the generator's explicit Runge-Kutta step is stable for a scenario, checked before
//! a run by the tools that read every private file (`launch`'s pre-flight and `simulate`): a
//! step outside the scheme's stability region makes the generator's state grow without
//! bound, and the run would stop with a non-finite state instead. An agent alone cannot make
//! this check (it knows neither the graph's `lambda_N` nor the other agents' Hessians).
//!
//! # The estimate
//!
//! In the natural clock `s` the generator of all agents, linearised at a state, is
//! `x' = J x` with `x = (varpi, p)` and
//!
//! ```text
//! J = [ -(L + H)  -I ]      L = L_graph (x) I_m, the weighted Laplacian,
//!     [    L       0 ]      H = diag(Hessian of f_i at varpi_i), each positive definite.
//! ```
//!
//! An eigenvalue `z` of `J` with eigenvector `(a, b)` has `b = L a / z`, so it solves
//! `z^2 + alpha z + beta = 0` with `alpha = a*(L + H)a / |a|^2` and `beta = a*L a / |a|^2`,
//! where `0 <= beta < alpha <= lambda_max(L + H) <= lambda_N + max_i lambda_max(H_i)`. Its
//! real roots lie in `[-alpha, 0]`; its complex roots have `|z|^2 = beta < alpha = -2 Re z`,
//! that is `|z + 1| < 1`. So the coupling through `p` reaches no further along the real axis
//! than `L + H` alone (the fastest rate, `rate` below); it adds complex modes inside the unit
//! disk around `-1`, which a step `h` keeps stable when `2 h` is within the scheme's real bound
//! (the disk on the stable interval lies in the stability region,
//! [`Scheme::stability_bound`]). The step is therefore stable when
//!
//! ```text
//! h * max(rate, 2) <= bound          (bound: Euler 2, Heun 2, RK4 2.785)
//! ```
//!
//! for the largest step `h` in `s` of the schedule (every step for `uniform-s`, the last tick's
//! for `uniform-t`). `rate` is `lambda_max(L + H)` itself, computed with a symmetric
//! eigensolver, when `N m <= EXACT_LIMIT`; above that the eigensolver's cost grows as
//! `(N m)^3` and `rate` is Weyl's bound `lambda_N + max_i lambda_max(H_i)` (from the
//! Laplacian's spectrum and each Hessian alone), which is larger by up to `max H_i - min H_i`.
//! Both are upper bounds, so the check is sufficient; it is not necessary: the actual
//! extent of `J`'s spectrum is smaller (for the shipped quadratic and formation scenarios the
//! stable step of `J` itself is 7-23% larger than the one this check allows).
//!
//! The Hessians are those of the quadratic, formation and least-squares objectives
//! (constant), and for the exp-quadratic and logistic families the largest over five points of each agent's way from its initial
//! `varpi` to the optimum `z*`, the two ends included (where the run starts and where it
//! settles). In between, and for a run that overshoots that way, it is an estimate.

use dptco_engine::clock::Schedule;
use dptco_engine::generator::Scheme;
use dptco_engine::solver;
use dptco_formats::scenario::{PrivateSpec, Scenario, ScenarioError, MAX_TICKS};
use nalgebra::{DMatrix, SymmetricEigen};

/// The real extent of the complex modes that the coupling through `p` adds: they lie in the
/// disk `|z + 1| < 1`.
const COUPLED_EXTENT: f64 = 2.0;

/// Largest `N m` for which `lambda_max(L + H)` is computed exactly (dense symmetric
/// eigensolver, a few milliseconds at this size).
pub const EXACT_LIMIT: usize = 384;

/// Points of each agent's way from its initial `varpi` to the optimum where a Hessian that
/// changes with the state is evaluated.
const WAY_POINTS: usize = 5;

/// The stability estimate of a scenario's generator step (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepStability {
    /// The Runge-Kutta scheme.
    pub scheme: Scheme,
    /// Its stability bound on the real axis.
    pub bound: f64,
    /// `lambda_N` of the weighted Laplacian.
    pub lambda_n: f64,
    /// The largest Hessian eigenvalue over the agents, on their way to the optimum.
    pub hessian_max: f64,
    /// The fastest rate of the linearisation: `lambda_max(L + H)` if `exact`, else
    /// `lambda_N + hessian_max`.
    pub rate: f64,
    /// Whether `rate` is `lambda_max(L + H)` itself (`N m <= EXACT_LIMIT`).
    pub exact: bool,
    /// The largest step in `s` of the schedule.
    pub largest_step: f64,
    /// The largest `schedule.max_step` that would be stable (in the field's own unit: `s`
    /// for `uniform-s`, `t` for `uniform-t`), rounded down to three significant digits; 0
    /// when none is.
    pub stable_max_step: f64,
}

impl StepStability {
    /// How far the spectrum of the linearisation reaches along the negative real axis:
    /// [`Self::rate`], or the extent 2 of the coupled modes' disk if that is larger.
    pub fn extent(&self) -> f64 {
        self.rate.max(COUPLED_EXTENT)
    }

    /// `h * extent`, to be compared with [`Self::bound`].
    pub fn step_times_rate(&self) -> f64 {
        self.largest_step * self.extent()
    }

    /// Whether the step is inside the scheme's stability region (false for a NaN estimate).
    pub fn is_stable(&self) -> bool {
        self.step_times_rate() <= self.bound
    }
}

/// The step stability of a scenario with its private files.
pub fn step_stability(scenario: &Scenario, privates: &[PrivateSpec]) -> StepStability {
    step_stability_with(scenario, privates, EXACT_LIMIT)
}

/// [`step_stability`], with `lambda_max(L + H)` computed exactly up to `N m = exact_limit`.
fn step_stability_with(
    scenario: &Scenario,
    privates: &[PrivateSpec],
    exact_limit: usize,
) -> StepStability {
    let m = scenario.spec.dimension;
    let hessians = hessians_on_the_way(privates, m);
    let hessian_max = hessians
        .iter()
        .flatten()
        .map(largest_eigenvalue)
        .fold(0.0, f64::max);
    let lambda_n = lambda_n(scenario);
    let exact_rate = (privates.len() * m <= exact_limit)
        .then(|| exact_rate(scenario, &hessians, m))
        .filter(|r| r.is_finite());
    let schedule = &scenario.spec.schedule;
    let (clock, t_end) = (scenario.clock(), scenario.t_end());
    let mut s = StepStability {
        scheme: schedule.scheme,
        bound: schedule.scheme.stability_bound(),
        lambda_n,
        hessian_max,
        rate: exact_rate.unwrap_or(lambda_n + hessian_max),
        exact: exact_rate.is_some(),
        largest_step: Schedule::largest_step(&clock, t_end, schedule.max_step, schedule.spacing),
        stable_max_step: 0.0,
    };
    let stable_step = s.bound / s.extent();
    if stable_step > 0.0 && stable_step.is_finite() {
        let max_step = Schedule::max_step_for(&clock, t_end, stable_step, schedule.spacing);
        s.stable_max_step = round_down(max_step);
    }
    s
}

/// Refuses a scenario whose generator step is outside the scheme's stability region, with an
/// error on `schedule.max_step` that gives the estimate and the largest stable `max_step`.
pub fn check_step(
    scenario: &Scenario,
    privates: &[PrivateSpec],
) -> Result<StepStability, ScenarioError> {
    let s = step_stability(scenario, privates);
    if s.is_stable() {
        return Ok(s);
    }
    Err(ScenarioError::Invalid {
        file: scenario.file.clone(),
        field: "schedule.max_step".into(),
        problem: refusal(scenario, &s),
    })
}

/// What is wrong with an unstable step, and which `max_step` would do.
fn refusal(scenario: &Scenario, s: &StepStability) -> String {
    let schedule = &scenario.spec.schedule;
    let name = s.scheme.name();
    let rate = if s.exact {
        format!(
            "the largest eigenvalue of L + H, {:.3e} (L: the weighted Laplacian of {}, lambda_N = {:.3e}; H: the agents' Hessians, the largest eigenvalue {:.3e})",
            s.rate,
            scenario.topology_file.display(),
            s.lambda_n,
            s.hessian_max
        )
    } else {
        format!(
            "lambda_N + the largest Hessian eigenvalue = {:.3e} + {:.3e} = {:.3e} (lambda_N of {})",
            s.lambda_n,
            s.hessian_max,
            s.rate,
            scenario.topology_file.display()
        )
    };
    let mut problem = format!(
        "{:?} puts the generator's {name} step outside its stability region: the largest step in s is h = {:.3e}; the generator's fastest rate is about {rate}",
        schedule.max_step, s.largest_step,
    );
    if s.rate >= COUPLED_EXTENT {
        problem += &format!(
            ", and h * rate = {:.3e} exceeds {name}'s stability bound {:.4} on the real axis",
            s.step_times_rate(),
            s.bound
        );
    } else {
        problem += &format!(
            "; the modes that couple varpi and p lie in the disk |z + 1| < 1, which reaches -2 on the real axis, and h * 2 = {:.3e} exceeds {name}'s stability bound {:.4}",
            s.step_times_rate(),
            s.bound
        );
    }
    if s.stable_max_step > 0.0 {
        problem += &format!("; max_step <= {:.3e} would be stable", s.stable_max_step);
        let ticks = Schedule::tick_count(
            &scenario.clock(),
            scenario.t_end(),
            s.stable_max_step,
            schedule.spacing,
        );
        if !(ticks.is_finite() && ticks <= MAX_TICKS as f64) {
            problem += &format!(
                ", but it gives {ticks:.3e} ticks, more than the {MAX_TICKS} supported: lower the graph's weights or the objectives' curvature"
            );
        }
    } else {
        problem +=
            "; no max_step is stable: lower the graph's weights or the objectives' curvature";
    }
    problem
}

/// `lambda_N` of the weighted Laplacian, or Gershgorin's bound (twice the largest weighted
/// degree) where the eigensolver overflows on huge weights.
fn lambda_n(scenario: &Scenario) -> f64 {
    let lambda_n = scenario.topology.spectrum().lambda_n;
    if lambda_n.is_finite() {
        return lambda_n;
    }
    (0..scenario.topology.n())
        .map(|i| 2.0 * scenario.topology.weighted_degree(i))
        .fold(0.0, f64::max)
}

/// `lambda_max(L (x) I_m + diag(H_i))`, the largest over the sampled points of the way.
fn exact_rate(scenario: &Scenario, hessians: &[Vec<DMatrix<f64>>], m: usize) -> f64 {
    let n = hessians.len();
    let laplacian = scenario.topology.laplacian();
    let points = hessians.iter().map(Vec::len).max().unwrap_or(0);
    let mut rate: f64 = 0.0;
    for k in 0..points {
        let mut a = DMatrix::<f64>::zeros(n * m, n * m);
        for i in 0..n {
            for j in 0..n {
                for c in 0..m {
                    a[(i * m + c, j * m + c)] = laplacian[(i, j)];
                }
            }
            // Constant Hessians are sampled once.
            let h = &hessians[i][k.min(hessians[i].len() - 1)];
            for c in 0..m {
                for d in 0..m {
                    a[(i * m + c, i * m + d)] += h[(c, d)];
                }
            }
        }
        rate = rate.max(largest_eigenvalue(&a));
    }
    rate
}

/// Each agent's Hessian on its way from its initial `varpi` to the optimum: once for the
/// families with a constant Hessian, at [`WAY_POINTS`] points otherwise.
fn hessians_on_the_way(privates: &[PrivateSpec], m: usize) -> Vec<Vec<DMatrix<f64>>> {
    let z_star = optimum_or_mean(privates, m);
    privates
        .iter()
        .map(|p| {
            let start = &p.generator.varpi0;
            let points = if p.objective.has_constant_hessian() {
                1
            } else {
                WAY_POINTS
            };
            (0..points)
                .map(|k| {
                    let theta = k as f64 / (WAY_POINTS - 1) as f64;
                    let x: Vec<f64> = start
                        .iter()
                        .zip(&z_star)
                        .map(|(a, b)| a + theta * (b - a))
                        .collect();
                    p.objective.hessian(&x)
                })
                .collect()
        })
        .collect()
}

/// The largest eigenvalue of a symmetric matrix: infinite if an entry is not finite (a
/// Hessian that overflows), Gershgorin's bound (the largest absolute row sum) if the
/// eigensolver does not converge.
fn largest_eigenvalue(a: &DMatrix<f64>) -> f64 {
    if a.iter().any(|x| !x.is_finite()) {
        return f64::INFINITY;
    }
    match SymmetricEigen::try_new(a.clone(), f64::EPSILON, 10_000) {
        Some(eigen) => eigen
            .eigenvalues
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max),
        None => a
            .row_iter()
            .map(|row| row.iter().map(|x| x.abs()).sum::<f64>())
            .fold(0.0, f64::max),
    }
}

/// The optimum of `sum_i f_i` (from the mean of the initial `varpi`), or that mean if the
/// solver fails.
fn optimum_or_mean(privates: &[PrivateSpec], m: usize) -> Vec<f64> {
    let n = privates.len().max(1) as f64;
    let mean: Vec<f64> = (0..m)
        .map(|c| privates.iter().map(|p| p.generator.varpi0[c]).sum::<f64>() / n)
        .collect();
    let objectives: Vec<_> = privates.iter().map(|p| p.objective.clone()).collect();
    match solver::solve(&objectives, &mean) {
        Some(opt) if opt.z.iter().all(|z| z.is_finite()) => opt.z,
        _ => mean,
    }
}

/// `x > 0` rounded down to three significant digits, so that a suggested step stays on the
/// stable side.
fn round_down(x: f64) -> f64 {
    if !(x > 0.0 && x.is_finite()) {
        return 0.0;
    }
    let digits = 10f64.powi(x.log10().floor() as i32 - 2);
    let rounded = (x / digits).floor() * digits;
    // `digits` itself may be inexact: never round up.
    if rounded > x {
        rounded - digits
    } else {
        rounded
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dptco_formats::topology;
    use std::path::Path;

    /// Two agents on one edge of weight `w`, scalar quadratics `a_i (z - b_i)^2`
    /// (Hessians `2 a_i`), `alpha = 10 mu`, `eps = 1e-3` (so `s_end = 10 ln 1000 = 69.08`).
    fn pair(w: f64, a: [f64; 2], schedule: &str) -> (Scenario, Vec<PrivateSpec>) {
        let file = Path::new("/pair/scenario.toml");
        let text = format!(
            "name = \"pair\"\ntopology = \"t.toml\"\ndimension = 1\nT = 1.0\n[gains]\nalpha = {{ family = \"linear\", k = 10.0 }}\n[schedule]\n{schedule}\n[end]\neps = 1e-3\n"
        );
        let spec = dptco_formats::scenario::parse_public(file, &text).unwrap();
        let topo = topology::parse(
            &format!("name = \"pair\"\nagents = [1, 2]\nedges = [{{ between = [1, 2], weight = {w:e} }}]\n"),
            "t.toml",
        )
        .unwrap();
        let scenario = Scenario {
            dir: "/pair".into(),
            file: file.into(),
            spec,
            topology_file: "/pair/t.toml".into(),
            topology: topo,
        };
        let privates = [(1, a[0], 1.0), (2, a[1], -1.0)]
            .iter()
            .map(|&(id, a, b)| {
                let text = format!("id = {id}\n[objective]\nfamily = \"quadratic\"\na = [[{a:e}]]\nb = [{b:e}]\n[generator]\nvarpi0 = [0.0]\np0 = [0.0]\n");
                scenario
                    .parse_private(Path::new("/pair/agent.toml"), id, &text)
                    .unwrap()
            })
            .collect();
        (scenario, privates)
    }

    #[test]
    fn the_estimate_of_a_pair_is_its_laplacian_and_hessian_by_hand() {
        // L + H = [[1 + 2, -1], [-1, 1 + 4]]: lambda_max = 4 + sqrt 2 = 5.414 (Weyl's bound:
        // lambda_N + H_max = 2 + 4 = 6); h = 69.08 / 691 = 0.09997.
        let (scenario, privates) = pair(1.0, [1.0, 2.0], "max_step = 0.1");
        let s = check_step(&scenario, &privates).expect("stable");
        assert!((s.lambda_n - 2.0).abs() < 1e-12, "{s:?}");
        assert!((s.hessian_max - 4.0).abs() < 1e-12, "{s:?}");
        assert!(
            s.exact && (s.rate - (4.0 + 2f64.sqrt())).abs() < 1e-12,
            "{s:?}"
        );
        let h = 10.0 * 1000f64.ln() / 691.0;
        assert!((s.largest_step - h).abs() < 1e-12);
        assert!((s.step_times_rate() - s.rate * h).abs() < 1e-12);
        // RK4: 2.785 / 5.414 = 0.5144, rounded down.
        assert_eq!(s.stable_max_step, 0.514);
        // Above EXACT_LIMIT, Weyl's bound: 2.785 / 6 = 0.4642.
        let weyl = step_stability_with(&scenario, &privates, 0);
        assert!(!weyl.exact && weyl.rate == 6.0, "{weyl:?}");
        assert_eq!(weyl.stable_max_step, 0.464);

        // The same pair with Euler and a step of 0.5: h * rate = 0.497 * 5.414 = 2.69 > 2.
        let (scenario, privates) = pair(1.0, [1.0, 2.0], "scheme = \"euler\"\nmax_step = 0.5");
        let err = check_step(&scenario, &privates).unwrap_err().to_string();
        for words in [
            "/pair/scenario.toml: field `schedule.max_step`",
            "0.5 puts the generator's euler step outside its stability region",
            "fastest rate is about the largest eigenvalue of L + H, 5.414e0",
            "(L: the weighted Laplacian of /pair/t.toml, lambda_N = 2.000e0",
            "the largest eigenvalue 4.000e0)",
            "exceeds euler's stability bound 2.0000",
            "max_step <= 3.690e-1 would be stable",
        ] {
            assert!(err.contains(words), "{words:?} not in: {err}");
        }
        let weyl = refusal(&scenario, &step_stability_with(&scenario, &privates, 0));
        assert!(
            weyl.contains(
                "lambda_N + the largest Hessian eigenvalue = 2.000e0 + 4.000e0 = 6.000e0"
            ),
            "{weyl}"
        );
    }

    #[test]
    fn the_coupled_modes_limit_the_step_of_a_slow_pair() {
        // lambda_N = 0.2, Hessians 0.002: rate 0.202, but the coupled modes of lambda = 0.2
        // solve z^2 + 0.202 z + 0.2 = 0, z = -0.101 +- 0.4357i, inside |z + 1| < 1 and close
        // to its edge. Euler with h = 1.47 (max_step 1.5): |1 + h z|^2 = 1.14 > 1, unstable,
        // though h * rate = 0.30; with h = 0.897 (max_step 0.9): 0.98, stable.
        let euler = |max_step: &str| format!("scheme = \"euler\"\nmax_step = {max_step}");
        let (scenario, privates) = pair(0.1, [0.001, 0.001], &euler("0.9"));
        let s = check_step(&scenario, &privates).expect("h = 0.9 is stable");
        assert!((s.rate - 0.202).abs() < 1e-12 && s.extent() == 2.0, "{s:?}");
        assert_eq!(s.stable_max_step, 1.0);
        let (scenario, privates) = pair(0.1, [0.001, 0.001], &euler("1.5"));
        let err = check_step(&scenario, &privates).unwrap_err().to_string();
        assert!(err.contains("lie in the disk |z + 1| < 1"), "{err}");
        assert!(
            err.contains("h * 2 = 2.939e0 exceeds euler's stability bound 2.0000"),
            "{err}"
        );
        assert!(err.contains("max_step <= 1.000e0 would be stable"), "{err}");
    }

    #[test]
    fn a_huge_weight_is_refused_and_the_stable_step_is_too_small_to_run() {
        let (scenario, privates) = pair(1e300, [1.0, 2.0], "max_step = 0.1");
        let s = step_stability(&scenario, &privates);
        assert!((s.lambda_n / 2e300 - 1.0).abs() < 1e-9, "{s:?}");
        assert!(!s.is_stable());
        let err = check_step(&scenario, &privates).unwrap_err().to_string();
        assert!(
            err.contains("max_step <= 1.390e-300 would be stable"),
            "{err}"
        );
        assert!(
            err.contains("ticks, more than the 10000000 supported"),
            "{err}"
        );
    }

    #[test]
    fn uniform_t_is_judged_by_its_last_tick() {
        // 100 ticks in t: the last spans mu from 1/0.011 to 1/0.001, h = 10 ln 11 = 24.
        let (scenario, privates) = pair(
            1.0,
            [1.0, 2.0],
            "max_step = 0.00999\nspacing = \"uniform-t\"",
        );
        let s = step_stability(&scenario, &privates);
        assert!(
            (s.largest_step - 10.0 * 10.99f64.ln()).abs() < 1e-6,
            "{s:?}"
        );
        assert!(!s.is_stable());
        // The stable max_step in t keeps the last tick's step in s within 2.785 / 5.414.
        let stable = s.stable_max_step;
        let (clock, t_end) = (scenario.clock(), scenario.t_end());
        let h = Schedule::largest_step(
            &clock,
            t_end,
            stable,
            dptco_engine::clock::Spacing::UniformT,
        );
        assert!(
            h * s.rate <= s.bound && h * s.rate > 0.99 * s.bound,
            "{h} for {stable}"
        );
    }

    #[test]
    fn round_down_keeps_three_digits_and_never_rounds_up() {
        assert_eq!(round_down(0.46421), 0.464);
        assert_eq!(round_down(1392.6), 1390.0);
        assert_eq!(round_down(1.0), 1.0);
        assert!(round_down(1.3926e-300) <= 1.3926e-300);
        assert_eq!(round_down(0.0), 0.0);
        assert_eq!(round_down(f64::NAN), 0.0);
    }
}
