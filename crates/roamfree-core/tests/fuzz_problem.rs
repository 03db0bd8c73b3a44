//! Property-based fuzzing of the façade: random sequences of every entry point of
//! [`FusionProblem`] (readings, set-points, parameters constant and time-varying, sharing,
//! placements, switches, priors, estimates, predictions, covariances), good and bad arguments
//! mixed, on batch and fixed-lag problems with each solver. The invariants are those of
//! `fuzz_support`: no panic, an `Err` changes nothing, counts add up, everything stays finite,
//! placements keep their domains.

mod fuzz_support;

use fuzz_support::{apply, call, cases, check_counts, robot, Call, Model};
use proptest::prelude::*;
use roamfree_core::solve::SolverMethod;

fn method() -> impl Strategy<Value = SolverMethod> {
    prop::sample::select(vec![
        SolverMethod::GaussNewton,
        SolverMethod::LevenbergMarquardt,
        SolverMethod::Pcg,
        SolverMethod::Incremental,
    ])
}

fn run(window: Option<f64>, free_rl: bool, method: SolverMethod, calls: &[Call]) {
    let mut p = robot(window, free_rl, method);
    let mut model = Model::default();
    for c in calls {
        apply(&mut p, &mut model, c);
        check_counts(&p, &model);
    }
    // still usable: a good master reading after the newest pose gets an outcome
    let t = p.graph().newest().0 + 0.02;
    let z = [1.0, 1.0];
    p.add_measurement("odo", t, &z, &(nalgebra::DMatrix::identity(2, 2) * 1e-4)).expect("a good reading is accepted");
}

proptest! {
    #![proptest_config(cases(48))]

    #[test]
    fn random_calls_on_a_batch_problem_keep_it_whole(
        free_rl in any::<bool>(), method in method(), calls in prop::collection::vec(call(), 1..40)
    ) {
        run(None, free_rl, method, &calls);
    }

    #[test]
    fn random_calls_on_a_fixed_lag_problem_keep_it_whole(
        lag in prop::sample::select(vec![0.3, 1.0, 5.0]),
        free_rl in any::<bool>(), method in method(), calls in prop::collection::vec(call(), 1..40)
    ) {
        run(Some(lag), free_rl, method, &calls);
    }
}
