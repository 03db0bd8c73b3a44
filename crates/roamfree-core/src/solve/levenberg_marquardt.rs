//! Levenberg-Marquardt: `(JᵀJ + λD) δ = −Jᵀr` with Marquardt's scaling `D = diag(JᵀJ)`
//! (clamped away from 0), a trust-region method in the form of Ceres'
//! `LevenbergMarquardtStrategy` and GTSAM's `LevenbergMarquardtOptimizer`:
//!
//! * the **gain ratio** `ρ = (F(x) − F(x ⊞ δ)) / (½ δᵀ(λDδ − Jᵀr))` compares the actual decrease
//!   with the one the quadratic model predicts; a step is taken when `ρ > 1e-3` (Ceres'
//!   `min_relative_decrease`, GTSAM's `minModelFidelity`) and undone otherwise;
//! * **λ on success** shrinks by `max(1/10, 1 − (2ρ − 1)³)`: Nielsen's rule, whose floor is
//!   Ceres' 1/3, here lowered to GTSAM's fixed factor 1/10, so that after the damped first
//!   steps from a poor start (dead reckoning) λ falls to full Gauss-Newton steps in a few
//!   iterations rather than a dozen; bounded below by [`MIN_LAMBDA`], where the step is
//!   Gauss-Newton's to working precision;
//! * **λ to start** ([`super::SolverOptions::initial_lambda`], 1e-8) is small: relative to the
//!   diagonal, a λ of Ceres' 1e-4 already damps the soft bending modes of a long pose chain
//!   (eigenvalues ~(π/N)² of the diagonal) and costs pose graphs from dead reckoning twice
//!   GTSAM's iterations (whose λ = 1e-5·I is ~1e-9 of their diagonal); a bad first step is
//!   refused and λ climbs by ν in a few cheap re-solves (no re-linearization);
//! * **λ on failure** grows by ν, which doubles on each consecutive failure (Nielsen), up to
//!   [`MAX_RETRIES`] re-solves per linearization or λ > [`MAX_LAMBDA`]; a non-positive-definite
//!   damped system counts as a failure;
//! * the **stop rules** of [`super::stopping`]. A decrease or step rule that fires while λ is
//!   not negligible ([`NEGLIGIBLE_LAMBDA`]) may only mean the damping held the step back: before
//!   stopping, the full Gauss-Newton step is tried at the new point, and if it lowers the cost by
//!   more than the tolerances, the solve goes on from there. So LM never reports convergence
//!   while a full Gauss-Newton step would still lower the cost by more than the tolerance.
//!
//! **Why this schedule.** GTSAM damps with `λI` (λ₀ = 1e-5, ÷10 on success, ×10 on failure),
//! which on pose graphs (information ~1e2-1e6 per coordinate) is Gauss-Newton from the first
//! step; Marquardt's `λD` with λ₀ = 1e-5 and Nielsen's 1/3 floor (Ceres') damps the bending
//! modes for a dozen iterations (2-3.5× GTSAM's iterations on the standard pose graphs,
//! measured before this schedule). With
//! λ₀ = 1e-8 relative and the 1/10 floor the path is Gauss-Newton's wherever Gauss-Newton
//! descends, and the damping still scales with each coordinate's curvature (angles and metres,
//! calibration parameters of any unit), which `λI` does not. Measured from the g2o files'
//! vertices (bench/RESULTS.md "Pose graphs"), with the relative decrease tolerance at GTSAM's
//! 1e-5: intel, M3500, city10000 and parking-garage in GTSAM's iterations or fewer, the same
//! cost to 6 digits; sphere2500 in 6 to GTSAM's 5, as roamfree's own Gauss-Newton (GTSAM's
//! path is one step shorter there, which no damping of ours changes). On the non-convex
//! variants (M3500a/b/c, sphere_bignoise_vertex3) no schedule tried reached GTSAM's minimum on
//! every file (bench/RESULTS.md "Solver round 2"): this one ends lower than GTSAM on three of
//! the four.
//!
//! Robust kernels enter through the reweighted residuals (IRLS, [`super::robust`]): the model
//! is the reweighted quadratic, the actual decrease that of `½Σρ`, so the gain ratio also
//! measures how well the frozen weights predict the robust cost.

use nalgebra::DVector;

use super::graph::Variable;
use super::normal_equations::LinearSystem;
use super::optimizer::{marquardt_scaling, Run, SolveError, Termination, MAX_RETRIES};
use super::stopping::{decrease_converged, gradient_converged, step_converged};

/// Upper limit of λ before Levenberg-Marquardt gives up on a linearization point.
pub const MAX_LAMBDA: f64 = 1e16;
/// Lower limit of λ: `λD` changes the curvature by a relative 1e-12, nothing even for the
/// softest mode of a long chain (whose eigenvalue is ~(π/N)² of the diagonal, N poses).
pub const MIN_LAMBDA: f64 = 1e-12;
/// Below this λ a step is Gauss-Newton's for the purpose of the stop rules.
pub const NEGLIGIBLE_LAMBDA: f64 = 1e-7;
/// Smallest gain ratio of a step that is taken.
pub const MIN_GAIN_RATIO: f64 = 1e-3;
/// Fastest shrinking of λ after a successful step.
const MAX_SHRINK: f64 = 0.1;

pub(super) fn levenberg_marquardt(run: &mut Run<'_>) -> Result<(), SolveError> {
    let options = run.options;
    let dim = run.blocks.iter().map(|(_, k)| k).sum();
    let zero = DVector::zeros(dim);
    let mut cost = run.stats.initial_cost;
    let mut lambda = options.initial_lambda.max(MIN_LAMBDA);
    let mut nu = 2.0;
    // a stop rule that fired under damping, waiting for the Gauss-Newton check
    let mut pending: Option<Termination> = None;
    for _ in 0..options.max_iterations {
        let system = run.linearize();
        if gradient_converged(&system.gradient, options) {
            run.stats.termination = Termination::GradientConverged;
            return Ok(());
        }
        run.stats.iterations += 1;
        let x_norm = run.x_norm();
        if let Some(rule) = pending.take() {
            match gauss_newton_check(run, &system, &zero, cost) {
                Some((moved, new_cost)) => {
                    run.state = moved;
                    cost = new_cost;
                    run.stats.final_cost = cost;
                    lambda = (lambda * MAX_SHRINK).clamp(MIN_LAMBDA, NEGLIGIBLE_LAMBDA);
                    continue;
                }
                None => {
                    run.stats.termination = rule;
                    return Ok(());
                }
            }
        }
        let scaling = marquardt_scaling(&system);
        let mut accepted = false;
        for _ in 0..MAX_RETRIES {
            let damping = &scaling * lambda;
            let Ok(delta) = run.solve(&system, &damping) else {
                // not positive definite even with damping: damp harder
                lambda *= nu;
                nu *= 2.0;
                run.stats.rejected_steps += 1;
                continue;
            };
            let (moved, new_cost) = run.candidate(&delta);
            let predicted = 0.5 * delta.dot(&(damping.component_mul(&delta) - &system.gradient));
            let rho = if predicted > 0.0 { (cost - new_cost) / predicted } else { -1.0 };
            if new_cost.is_finite() && rho > MIN_GAIN_RATIO && new_cost < cost {
                let damped = lambda > NEGLIGIBLE_LAMBDA;
                lambda = (lambda * MAX_SHRINK.max(1.0 - (2.0 * rho - 1.0).powi(3))).max(MIN_LAMBDA);
                nu = 2.0;
                accepted = true;
                if let Some(rule) = run.accept(moved, &mut cost, new_cost, &delta, x_norm) {
                    if !damped {
                        run.stats.termination = rule;
                        return Ok(());
                    }
                    pending = Some(rule);
                }
                break;
            }
            run.stats.rejected_steps += 1;
            if step_converged(&delta, x_norm, options) {
                // a step this small changes nothing — unless the damping made it small
                if lambda > NEGLIGIBLE_LAMBDA {
                    if let Some((moved, new_cost)) = gauss_newton_check(run, &system, &zero, cost) {
                        run.state = moved;
                        cost = new_cost;
                        run.stats.final_cost = cost;
                        lambda = NEGLIGIBLE_LAMBDA;
                        accepted = true;
                        break;
                    }
                }
                run.stats.termination = Termination::StepConverged;
                return Ok(());
            }
            lambda *= nu;
            nu *= 2.0;
            if lambda > MAX_LAMBDA {
                break;
            }
        }
        if !accepted {
            // no step lowered the cost: we are at a (local) minimum to working precision
            run.stats.termination = Termination::NoDescent;
            return Ok(());
        }
    }
    run.stats.termination = Termination::MaxIterations;
    Ok(())
}

/// The full Gauss-Newton step at the current linearization, if it lowers the cost by more than
/// the decrease tolerances allow to ignore.
fn gauss_newton_check(
    run: &mut Run<'_>,
    system: &LinearSystem,
    zero: &DVector<f64>,
    cost: f64,
) -> Option<(Vec<Variable>, f64)> {
    let delta = run.solve(system, zero).ok()?;
    let (moved, new_cost) = run.candidate(&delta);
    let significant =
        new_cost.is_finite() && new_cost < cost && decrease_converged(cost, new_cost, run.options).is_none();
    if significant {
        Some((moved, new_cost))
    } else {
        run.stats.rejected_steps += 1;
        None
    }
}
