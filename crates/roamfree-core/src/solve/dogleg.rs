//! Powell's dogleg: a trust-region method that factorizes once per linearization and answers a
//! refused step by shrinking the region, without factorizing again (Nocedal & Wright,
//! *Numerical Optimization*, 2nd ed., §4.1; the method of Ceres' `DOGLEG` and GTSAM's
//! `DoglegOptimizer`).
//!
//! At a linearization point with gradient `g = Jᵀr` and `H = JᵀJ`, the quadratic model of the
//! cost is `m(δ) = F + gᵀδ + ½ δᵀHδ`. The region is `‖Dδ‖ ≤ Δ` in the scaled norm, with
//! `D² = diag(H)` clamped away from 0 (Marquardt's scaling, as Levenberg-Marquardt's damping
//! uses, so that angles, metres and calibration parameters of any unit are measured alike).
//! Two steps are computed once per linearization:
//!
//! ```text
//!   Gauss-Newton   δ_gn = −H⁻¹ g                                  (one sparse Cholesky)
//!   Cauchy point   δ_c  = α d,  d = −D⁻² g,  α = (gᵀD⁻²g) / (dᵀ H d)   (the model's minimum
//!                                                                   along scaled steepest descent)
//! ```
//!
//! and the step for a radius Δ is the point where the path `0 → δ_c → δ_gn` leaves the region:
//! `δ_gn` if it is inside, `(Δ/‖Dδ_c‖) δ_c` if the Cauchy point is already outside, else
//! `δ_c + τ(δ_gn − δ_c)` with τ ∈ [0, 1] solving `‖D(δ_c + τ(δ_gn − δ_c))‖ = Δ`.
//!
//! The gain ratio `ρ = (F(x) − F(x ⊞ δ)) / (m(0) − m(δ))` decides, as in
//! [`super::levenberg_marquardt`]: the step is taken when `ρ > 1e-3` and the cost went down;
//! Δ grows to `max(Δ, 3‖Dδ‖)` when `ρ > 3/4` and shrinks to `‖Dδ‖/4` when `ρ < 1/4` (Nocedal &
//! Wright's Algorithm 4.1). A refused step costs one cost evaluation and no factorization:
//! the same δ_gn and δ_c give the step of the smaller region. The first radius is the
//! Gauss-Newton step's scaled length, so the method starts with Gauss-Newton's step, as the
//! Levenberg-Marquardt schedule does (a pose graph from dead reckoning wants full steps at once).
//!
//! If `H` is not positive definite (a direction no reading determines), δ_gn is that of
//! `H + μD` with μ from 1e-8 growing ×10 until the factorization succeeds: the
//! Levenberg-Marquardt step of the smallest such μ, which the region then bounds.
//!
//! The stop rules are those of [`super::stopping`]. A decrease rule that fires after a step cut
//! short by the region may only mean that the region held it back: before stopping, the next
//! linearization's full Gauss-Newton step is tried, and the solve goes on if it lowers the cost
//! by more than the tolerances (as Levenberg-Marquardt checks under damping).

use nalgebra::DVector;

use super::levenberg_marquardt::MIN_GAIN_RATIO;
use super::normal_equations::LinearSystem;
use super::optimizer::{marquardt_scaling, Run, SolveError, Termination};
use super::stopping::{decrease_converged, gradient_converged, step_converged};

/// Above this gain ratio the region grows, below [`SHRINK_BELOW`] it shrinks.
const GROW_ABOVE: f64 = 0.75;
const SHRINK_BELOW: f64 = 0.25;
/// Growth of the region after a step the model predicted well, relative to the step's length.
const GROWTH: f64 = 3.0;
/// The region after a step the model predicted badly, relative to the step's length.
const SHRINK: f64 = 0.25;
/// Refused steps per linearization before giving up. A refusal costs one cost evaluation, not a
/// factorization, and shrinks the region at least fourfold: 60 of them span 36 orders of
/// magnitude, from a Gauss-Newton step that overflows the cost to one below any tolerance.
const MAX_REFUSALS: usize = 60;
/// First regularization `μ` of a singular `H`, relative to its diagonal, and its growth.
const FIRST_REGULARIZATION: f64 = 1e-8;
const REGULARIZATION_GROWTH: f64 = 10.0;
const MAX_REGULARIZATION: f64 = 1e16;

/// The two steps of one linearization and what the model needs of them.
struct Steps {
    gauss_newton: DVector<f64>,
    cauchy: DVector<f64>,
    /// `D` (the square root of Marquardt's scaling).
    scale: DVector<f64>,
    gauss_newton_length: f64,
    cauchy_length: f64,
    h_gauss_newton: DVector<f64>,
    h_cauchy: DVector<f64>,
}

impl Steps {
    /// The dogleg step for the radius Δ as `a δ_c + b δ_gn`: the coefficients (a, b) and the
    /// step. `b = 1, a = 0` is the full Gauss-Newton step.
    fn step(&self, radius: f64) -> ((f64, f64), DVector<f64>) {
        let (a, b) = if self.gauss_newton_length <= radius {
            (0.0, 1.0)
        } else if self.cauchy_length >= radius {
            (radius / self.cauchy_length, 0.0)
        } else {
            // ‖D(δ_c + τ e)‖² = Δ² with e = δ_gn − δ_c: a quadratic in τ, whose root in [0, 1]
            // is taken in the form that does not cancel
            let c_s = self.cauchy.component_mul(&self.scale);
            let e_s = self.gauss_newton.component_mul(&self.scale) - &c_s;
            let (qa, qb, qc) = (e_s.norm_squared(), c_s.dot(&e_s), self.cauchy_length.powi(2) - radius * radius);
            let root = (qb * qb - qa * qc).max(0.0).sqrt();
            let tau = if qb <= 0.0 { (root - qb) / qa } else { -qc / (qb + root) };
            let tau = tau.clamp(0.0, 1.0);
            (1.0 - tau, tau)
        };
        ((a, b), &self.cauchy * a + &self.gauss_newton * b)
    }

    /// `m(0) − m(δ) = −gᵀδ − ½ δᵀHδ` for `δ = a δ_c + b δ_gn`, from the products of the two.
    fn predicted_decrease(&self, (a, b): (f64, f64), delta: &DVector<f64>, gradient: &DVector<f64>) -> f64 {
        let h_delta = &self.h_cauchy * a + &self.h_gauss_newton * b;
        -gradient.dot(delta) - 0.5 * delta.dot(&h_delta)
    }

    /// The Cauchy point and the products `H δ` for the Gauss-Newton step `gauss_newton` of the
    /// gradient `gradient`, with Marquardt's `scaling` (D²) and `product(v) = H v`.
    fn new(
        gradient: &DVector<f64>,
        scaling: &DVector<f64>,
        gauss_newton: DVector<f64>,
        product: impl Fn(&DVector<f64>) -> DVector<f64>,
    ) -> Self {
        let scale = scaling.map(f64::sqrt);
        let direction = -gradient.component_div(scaling);
        let h_direction = product(&direction);
        let curvature = direction.dot(&h_direction);
        let alpha = if curvature > 0.0 { -gradient.dot(&direction) / curvature } else { 0.0 };
        let cauchy = &direction * alpha;
        Self {
            gauss_newton_length: gauss_newton.component_mul(&scale).norm(),
            cauchy_length: cauchy.component_mul(&scale).norm(),
            h_gauss_newton: product(&gauss_newton),
            h_cauchy: h_direction * alpha,
            gauss_newton,
            cauchy,
            scale,
        }
    }
}

/// The steps of the linearization `system`: Gauss-Newton's from one factorization (regularized
/// if `H` is singular, see the module docs) and the Cauchy point.
fn steps(run: &mut Run<'_>, system: &LinearSystem) -> Result<Steps, SolveError> {
    let scaling = marquardt_scaling(system);
    let zero = DVector::zeros(scaling.len());
    let gauss_newton = match run.solve(system, &zero) {
        Ok(delta) => delta,
        Err(error) => {
            let mut mu = FIRST_REGULARIZATION;
            loop {
                if let Ok(delta) = run.solve(system, &(&scaling * mu)) {
                    break delta;
                }
                mu *= REGULARIZATION_GROWTH;
                if mu > MAX_REGULARIZATION {
                    return Err(run.not_positive_definite(error));
                }
            }
        }
    };
    let equations = &*run.normal_equations;
    Ok(Steps::new(&system.gradient, &scaling, gauss_newton, |v| equations.hessian_product(system, v)))
}

pub(super) fn dogleg(run: &mut Run<'_>) -> Result<(), SolveError> {
    let options = run.options;
    let mut cost = run.stats.initial_cost;
    let mut radius = f64::INFINITY;
    // a decrease rule that fired after a step the region cut short, waiting for the
    // Gauss-Newton check at the next linearization
    let mut pending: Option<Termination> = None;
    for _ in 0..options.max_iterations {
        let system = run.linearize();
        if gradient_converged(&system.gradient, options) {
            run.stats.termination = Termination::GradientConverged;
            return Ok(());
        }
        run.stats.iterations += 1;
        let x_norm = run.x_norm();
        let steps = steps(run, &system)?;
        if radius.is_infinite() {
            radius = steps.gauss_newton_length;
        }
        if let Some(rule) = pending.take() {
            let (moved, new_cost) = run.candidate(&steps.gauss_newton);
            if !(new_cost.is_finite() && new_cost < cost) {
                run.stats.rejected_steps += 1;
                run.stats.termination = rule;
                return Ok(());
            }
            // a lower cost is kept; the solve goes on only if it was lower by more than the
            // tolerances
            let significant = decrease_converged(cost, new_cost, options).is_none();
            run.state = moved;
            cost = new_cost;
            run.stats.final_cost = cost;
            if !significant {
                run.stats.termination = rule;
                return Ok(());
            }
            radius = radius.max(steps.gauss_newton_length);
            continue;
        }
        let mut accepted = false;
        for _ in 0..MAX_REFUSALS {
            let (coefficients, delta) = steps.step(radius);
            let full = coefficients == (0.0, 1.0);
            let length = delta.component_mul(&steps.scale).norm();
            let predicted = steps.predicted_decrease(coefficients, &delta, &system.gradient);
            let (moved, new_cost) = run.candidate(&delta);
            let rho = if predicted > 0.0 && new_cost.is_finite() { (cost - new_cost) / predicted } else { -1.0 };
            if rho > GROW_ABOVE {
                radius = radius.max(GROWTH * length);
            } else if rho < SHRINK_BELOW {
                radius = SHRINK * length;
            }
            if new_cost.is_finite() && rho > MIN_GAIN_RATIO && new_cost < cost {
                accepted = true;
                if let Some(rule) = run.accept(moved, &mut cost, new_cost, &delta, x_norm) {
                    if full {
                        run.stats.termination = rule;
                        return Ok(());
                    }
                    pending = Some(rule);
                }
                break;
            }
            run.stats.rejected_steps += 1;
            if step_converged(&delta, x_norm, options) {
                // the region has shrunk to a step that changes nothing
                break;
            }
        }
        if !accepted {
            // no step of any region lowered the cost: a (local) minimum to working precision
            run.stats.termination = Termination::NoDescent;
            return Ok(());
        }
    }
    run.stats.termination = Termination::MaxIterations;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    /// A positive definite H, a gradient, and the steps of the dogleg for them.
    fn example() -> (DMatrix<f64>, DVector<f64>, Steps) {
        let a = DMatrix::from_row_slice(4, 3, &[2.0, 0.5, 0.0, 0.3, 1.0, -0.2, 0.0, 0.4, 3.0, 1.0, 0.0, 0.5]);
        let h = a.transpose() * &a;
        let g = DVector::from_vec(vec![1.0, -2.0, 0.5]);
        let gauss_newton = -h.clone().cholesky().unwrap().solve(&g);
        let scaling = h.diagonal();
        let steps = Steps::new(&g, &scaling, gauss_newton, |v| &h * v);
        (h, g, steps)
    }

    fn model_decrease(h: &DMatrix<f64>, g: &DVector<f64>, d: &DVector<f64>) -> f64 {
        -g.dot(d) - 0.5 * d.dot(&(h * d))
    }

    #[test]
    fn the_path_runs_from_the_cauchy_point_to_gauss_newton_and_stops_at_the_region() {
        let (h, g, steps) = example();
        assert!(
            steps.cauchy_length < steps.gauss_newton_length,
            "{} {}",
            steps.cauchy_length,
            steps.gauss_newton_length
        );
        // the Cauchy point minimises the model along −D⁻²g: the model's slope there is zero
        let direction = -g.component_div(&h.diagonal());
        let slope = direction.dot(&(&g + &h * &steps.cauchy));
        assert!(slope.abs() < 1e-12 * g.norm() * direction.norm(), "{slope}");
        let mut last_decrease = 0.0;
        let (c, n) = (steps.cauchy_length, steps.gauss_newton_length);
        // inside the Cauchy point, at it, on the way to Gauss-Newton, at and beyond it
        for radius in [0.3 * c, c, 0.5 * (c + n), 0.9 * n + 0.1 * c, n, 2.0 * n] {
            let ((a, b), delta) = steps.step(radius);
            let length = delta.component_mul(&steps.scale).norm();
            if radius <= c {
                assert_eq!(b, 0.0, "radius {radius}: a multiple of the Cauchy point");
            }
            if radius >= steps.gauss_newton_length {
                assert_eq!((a, b), (0.0, 1.0));
                assert_eq!(delta, steps.gauss_newton);
            } else {
                assert!((length - radius).abs() < 1e-12 * radius, "radius {radius}: ‖Dδ‖ = {length}");
            }
            // the model's decrease from the two products equals the one from H itself, and grows
            // with the region along the path
            let predicted = steps.predicted_decrease((a, b), &delta, &g);
            let direct = model_decrease(&h, &g, &delta);
            assert!((predicted - direct).abs() < 1e-12 * direct.abs(), "{predicted} vs {direct}");
            assert!(predicted >= last_decrease - 1e-12, "radius {radius}: {predicted} < {last_decrease}");
            last_decrease = predicted;
        }
        // Gauss-Newton's step is the model's minimum: no point of the path decreases it more
        assert!((last_decrease - model_decrease(&h, &g, &steps.gauss_newton)).abs() < 1e-12);
    }
}
