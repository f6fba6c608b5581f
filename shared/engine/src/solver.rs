//! Independent centralised solver for `z* = argmin sum_i f_i(z)`, used only after a run to
//! judge it (it needs every private objective, so no agent ever runs it).
//!
//! Damped Newton on `F(z) = sum_i f_i(z)`. A full Newton step is taken whenever it halves
//! `||grad F||` or lowers `F` enough; otherwise the step is halved until `F` decreases enough (Armijo).
//! Near the optimum `F` changes by less than its rounding error, so judging steps by `F`
//! alone would stall there; the gradient norm still resolves progress. Full steps continue
//! while they lower `||grad F||` once it is at rounding level relative to the sum of
//! the agents' gradient norms (a few steps of iterative refinement: the first step's
//! rounding error grows with the distance it travels); the iteration stops when a full step
//! no longer lowers `||grad F||` or the gradient is exactly zero. The gradient is evaluated
//! and summed in double-double precision ([`crate::refine`]), so the refinement resolves `z`
//! to its last bits even where the agents' gradients are large against the Hessian. The property tests
//! (`tests/solver_optima.rs`) hold it to `|z* - z_true| <= 1e-15 (1 + |z_true|)` on
//! problems of every family whose optimum is exact by construction. For quadratic families the first Newton step
//! solves `sum_i H_i (z - b_i) = 0` exactly: that is the closed form, reached in one step.

use crate::objective::Objective;
use crate::refine::{self, Dd};
use nalgebra::{DMatrix, DVector};

/// Result of the centralised solve.
#[derive(Debug, Clone, PartialEq)]
pub struct Optimum {
    /// The minimiser `z*`.
    pub z: Vec<f64>,
    /// `|| sum_i grad f_i(z*) ||`.
    pub gradient_norm: f64,
    /// Newton iterations used.
    pub iterations: usize,
}

/// Relative gradient norm (against `sum_i ||grad f_i||`) at which the iteration stops.
const RELATIVE_TOLERANCE: f64 = 1e-15;

/// Newton iterations at most.
const MAX_ITERATIONS: usize = 200;

/// Full Newton steps taken after the gradient reached [`RELATIVE_TOLERANCE`], as long as
/// each lowers `||grad F||` (iterative refinement: the step's own rounding error, which
/// grows with the distance travelled, is corrected by the next step).
const MAX_REFINEMENTS: usize = 8;

/// Relative gradient norm below which a stalled iteration still counts as converged.
const ACCEPTED: f64 = 1e-11;

/// Newton step, relative to `1 + ||z||`, below which a stalled iteration counts as converged
/// (the agents' gradients can all vanish at a common minimiser, leaving no scale).
const STEP_FLOOR: f64 = 1e-10;

fn total(objectives: &[Objective], z: &[f64]) -> f64 {
    objectives.iter().map(|f| f.value(z)).sum()
}

/// `sum_i grad f_i(z)`, summed in double-double precision and rounded once, and
/// `sum_i ||grad f_i(z)||`, the scale its `f64` rounding error would grow with.
fn total_gradient(objectives: &[Objective], z: &[f64]) -> (DVector<f64>, f64) {
    let m = z.len();
    let mut g = vec![Dd::ZERO; m];
    let mut scale = 0.0;
    for f in objectives {
        let gi = refine::gradient(f, z);
        let mut n2 = 0.0;
        for k in 0..m {
            g[k] = g[k].plus(gi[k]);
            n2 += gi[k].hi * gi[k].hi;
        }
        scale += n2.sqrt();
    }
    (
        DVector::from_iterator(m, g.iter().map(|x| x.value())),
        scale,
    )
}

fn relative(gn: f64, scale: f64) -> f64 {
    if gn == 0.0 {
        0.0
    } else {
        gn / scale.max(f64::MIN_POSITIVE)
    }
}

/// The damped step from `z` along the Newton step `step`: `lambda` halves from `1/2` until
/// `F(z + lambda step) <= f0 + 1e-4 lambda grad F . step` (Armijo, `f0 = F(z)`, `g = grad F(z)`);
/// `None` once `lambda` falls below `1e-12`.
fn backtrack(
    objectives: &[Objective],
    z: &[f64],
    step: &DVector<f64>,
    g: &DVector<f64>,
    f0: f64,
) -> Option<Vec<f64>> {
    let mut lambda = 0.5;
    loop {
        let next: Vec<f64> = z
            .iter()
            .zip(step.iter())
            .map(|(z, d)| z + lambda * d)
            .collect();
        if total(objectives, &next) <= f0 + 1e-4 * lambda * g.dot(step) {
            return Some(next);
        }
        lambda *= 0.5;
        if lambda < 1e-12 {
            return None;
        }
    }
}

/// Minimise `sum_i f_i` from `start`. Returns `None` if the Hessian is singular or the
/// iteration stalls before `||grad F|| <= 1e-11 sum_i ||grad f_i||` with a Newton step still
/// longer than `1e-10 (1 + ||z||)`.
pub fn solve(objectives: &[Objective], start: &[f64]) -> Option<Optimum> {
    let m = start.len();
    let mut z = start.to_vec();
    let (mut g, mut scale) = total_gradient(objectives, &z);
    // Full steps taken since the gradient reached rounding level: iterative refinement.
    let mut refinements = 0;
    for it in 0..MAX_ITERATIONS {
        let gn = g.norm();
        let converged = relative(gn, scale) <= RELATIVE_TOLERANCE;
        if gn == 0.0 || refinements >= MAX_REFINEMENTS {
            return Some(Optimum {
                z,
                gradient_norm: gn,
                iterations: it,
            });
        }
        let mut h = DMatrix::zeros(m, m);
        for f in objectives {
            h += f.hessian(&z);
        }
        let step = h.cholesky()?.solve(&(-&g));
        let full: Vec<f64> = z.iter().zip(step.iter()).map(|(z, d)| z + d).collect();
        let (g_full, scale_full) = total_gradient(objectives, &full);
        // A full step is kept if it halves the gradient norm (sufficient decrease: a mere
        // decrease lets Newton oscillate between mirror points of a nonquadratic F), or, at
        // rounding level, if it lowers it at all.
        let gn_full = g_full.norm();
        if gn_full <= 0.5 * gn || (converged && gn_full < gn) {
            z = full;
            (g, scale) = (g_full, scale_full);
            if converged {
                refinements += 1;
            }
            continue;
        }
        // The full step does not lower ||grad F||: at the optimum that is rounding (the
        // gradient's own noise), far from it the step may be too long.
        let z_norm = DVector::from_column_slice(&z).norm();
        if converged
            || relative(gn, scale) <= ACCEPTED
            || step.norm() <= STEP_FLOOR * (1.0 + z_norm)
        {
            return Some(Optimum {
                z,
                gradient_norm: gn,
                iterations: it,
            });
        }
        let f0 = total(objectives, &z);
        let f_full = total(objectives, &full);
        if f_full < f0 && f_full <= f0 + 1e-4 * g.dot(&step) {
            z = full;
            (g, scale) = (g_full, scale_full);
            continue;
        }
        z = backtrack(objectives, &z, &step, &g, f0)?;
        (g, scale) = total_gradient(objectives, &z);
    }
    let gn = g.norm();
    (relative(gn, scale) <= ACCEPTED).then_some(Optimum {
        z,
        gradient_norm: gn,
        iterations: MAX_ITERATIONS,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quadratics_match_the_closed_form() {
        let fs = vec![
            Objective::Quadratic {
                a: vec![vec![2.0, 0.5], vec![0.5, 1.0]],
                b: vec![1.0, 0.0],
            },
            Objective::Quadratic {
                a: vec![vec![1.0, 0.0], vec![0.0, 3.0]],
                b: vec![-1.0, 2.0],
            },
        ];
        // (A1 + A2) z = A1 b1 + A2 b2.
        let a = DMatrix::from_row_slice(2, 2, &[3.0, 0.5, 0.5, 4.0]);
        let rhs = DVector::from_row_slice(&[2.0 - 1.0, 0.5 + 6.0]);
        let exact = a.lu().solve(&rhs).unwrap();
        let opt = solve(&fs, &[10.0, -10.0]).unwrap();
        assert!((opt.z[0] - exact[0]).abs() < 1e-14 && (opt.z[1] - exact[1]).abs() < 1e-14);
        assert!(opt.iterations <= 3);
    }

    #[test]
    fn formation_example_has_the_documented_optimum() {
        // DESIGN section 5: z* = [1/18, 1/18] for the paper's data.
        let s3 = 3f64.sqrt() / 2.0;
        let omega = [
            [1.0, 0.0],
            [0.5, s3],
            [-0.5, s3],
            [-1.0, 0.0],
            [-0.5, -s3],
            [0.5, -s3],
        ];
        let y0 = [
            [1.0, 1.0],
            [2.0, 2.0],
            [3.0, 3.0],
            [-2.0, -3.0],
            [-2.0, -1.0],
            [0.0, 0.0],
        ];
        let fs: Vec<Objective> = (0..6)
            .map(|i| Objective::Formation {
                iota1: 0.5,
                iota2: 0.1,
                source: vec![0.0, 0.0],
                offset: omega[i].to_vec(),
                initial_output: y0[i].to_vec(),
            })
            .collect();
        let opt = solve(&fs, &[0.0, 0.0]).unwrap();
        assert!(
            (opt.z[0] - 1.0 / 18.0).abs() < 1e-15 && (opt.z[1] - 1.0 / 18.0).abs() < 1e-15,
            "{:?}",
            opt.z
        );
    }

    #[test]
    fn exp_quadratic_optimum_has_zero_gradient() {
        let f = Objective::ExpQuadratic {
            p: vec![vec![1.0, 0.1], vec![0.1, 0.8]],
            zd2: vec![0.5, 0.5],
            q: vec![vec![1.0, 0.05], vec![0.05, 1.2]],
            zd1: vec![1.0, 1.0],
            delta: 1.0,
        };
        let opt = solve(&[f.clone(), f], &[3.0, -2.0]).unwrap();
        assert!(opt.gradient_norm < 1e-12);
    }
}
