//! Stop rules shared by the solvers, after GTSAM's `checkConvergence` and Ceres' trust-region
//! minimizer (their defaults in brackets; ours in [`super::SolverOptions`]):
//!
//! ```text
//!   relative decrease   (F_prev − F) / F_prev ≤ function_tolerance            (GTSAM 1e-5, Ceres 1e-6)
//!   absolute decrease   F_prev − F ≤ absolute_function_tolerance               (GTSAM 1e-5)
//!   gradient            max_i |(Jᵀr)_i| ≤ gradient_tolerance                   (Ceres 1e-10)
//!   step                ‖δ‖ ≤ step_tolerance · (‖x‖ + step_tolerance)         (Ceres 1e-8)
//! ```
//!
//! The decrease rules are tested on accepted steps only (a rejected step changes nothing), the
//! gradient rule at each new linearization point, the step rule on every computed step (a step
//! too small to move x means x is a minimum to working precision, whether or not rounding let it
//! lower the cost). `‖x‖` is the 2-norm of the free variables' stored values. A tolerance of 0
//! disables its rule; with all four at 0 the solver runs its whole iteration budget.

use nalgebra::DVector;

use super::graph::Variable;
use super::optimizer::{SolverOptions, Termination};

/// Which decrease rule, if any, the step from `previous` to `cost` satisfies.
pub fn decrease_converged(previous: f64, cost: f64, options: &SolverOptions) -> Option<Termination> {
    let decrease = previous - cost;
    if decrease < 0.0 {
        return None;
    }
    // `≤` so that a step that changes nothing stops the solve; a tolerance of 0 turns its rule
    // off even then (the caller asked for the whole budget)
    if options.function_tolerance > 0.0 && decrease <= options.function_tolerance * previous.abs() {
        return Some(Termination::CostConverged);
    }
    if options.absolute_function_tolerance > 0.0 && decrease <= options.absolute_function_tolerance {
        return Some(Termination::AbsoluteCostConverged);
    }
    None
}

/// Whether the gradient `Jᵀr` is small enough to call the point stationary.
pub fn gradient_converged(gradient: &DVector<f64>, options: &SolverOptions) -> bool {
    !gradient.is_empty() && gradient.amax() <= options.gradient_tolerance
}

/// Whether the step δ is small relative to the free values `x` (Ceres' parameter tolerance).
pub fn step_converged(delta: &DVector<f64>, x_norm: f64, options: &SolverOptions) -> bool {
    let tol = options.step_tolerance;
    delta.norm() <= tol * (x_norm + tol)
}

/// `‖x‖₂` over the values of the free variables of `state` (`offsets[i]` is `Some` for those).
pub fn free_norm(state: &[Variable], offsets: &[Option<usize>]) -> f64 {
    state
        .iter()
        .zip(offsets)
        .filter(|(_, o)| o.is_some())
        .flat_map(|(v, _)| v.value.iter())
        .map(|x| x * x)
        .sum::<f64>()
        .sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_that_changes_nothing_stops_unless_the_tolerances_are_zero() {
        let defaults = SolverOptions::default();
        assert_eq!(decrease_converged(10.0, 10.0, &defaults), Some(Termination::CostConverged));
        assert_eq!(decrease_converged(10.0, 10.0 - 1e-5, &defaults), Some(Termination::CostConverged));
        assert_eq!(decrease_converged(10.0, 9.0, &defaults), None);
        assert_eq!(decrease_converged(10.0, 10.5, &defaults), None, "a rise is not a decrease");
        let relative_off = SolverOptions { function_tolerance: 0.0, ..defaults.clone() };
        assert_eq!(decrease_converged(10.0, 10.0 - 1e-7, &relative_off), Some(Termination::AbsoluteCostConverged));
        let both_off = SolverOptions { function_tolerance: 0.0, absolute_function_tolerance: 0.0, ..defaults };
        assert_eq!(decrease_converged(10.0, 10.0, &both_off), None, "0 turns the rules off");
    }
}
