//! The incremental method (`SolverMethod::Incremental`, `solve/relinearization.rs`) against
//! answers it did not compute:
//!
//! * a linear problem grown one factor at a time: a linearization does not depend on where it
//!   is taken, so however stale, each solve must give the dense least-squares solution of the
//!   factors so far, assembled here with nalgebra, while linearizing only the new factor;
//! * with a threshold of 0 every factor is relinearized at every iteration: its iterates are
//!   Gauss-Newton's full steps;
//! * on an SE(3) loop with exact measurements the optimum is the truth: the converged estimate
//!   must be there, to the second order of the threshold;
//! * what is relinearized: exactly the factors of a variable moved past the threshold, or of a
//!   fixed variable whose value changed, or whose robust kernel changed, and nothing for a move
//!   below it; a non-finite start is an error that moves nothing.

mod common;

use common::{LinearResidual, PoseBetween};
use nalgebra::{DMatrix, DVector};
use roamfree_core::manifold::Domain;
use roamfree_core::solve::optimizer::Solver;
use roamfree_core::solve::{
    AutoDiffFactor, FactorGraph, KernelShape, RobustKernel, SolveError, SolverMethod, SolverOptions, Termination,
    VarId, Variable, Whitener,
};
use roamfree_core::testing::SampleRng;

fn incremental(threshold: f64, max_iterations: usize) -> SolverOptions {
    SolverOptions {
        method: SolverMethod::Incremental,
        relinearization_threshold: threshold,
        max_iterations,
        ..SolverOptions::default()
    }
}

/// A chain of Euclidean(2) variables with random linear factors, and the same rows densely.
struct LinearChain {
    graph: FactorGraph,
    vars: Vec<VarId>,
    rng: SampleRng,
    /// (row block over all chain coordinates, information, right-hand side)
    rows: Vec<(DMatrix<f64>, DMatrix<f64>, DVector<f64>)>,
}

const CHAIN: usize = 6;

impl LinearChain {
    fn new(seed: u64) -> Self {
        let mut rng = SampleRng::new(seed);
        let mut graph = FactorGraph::new();
        let vars = (0..CHAIN)
            .map(|_| graph.add_variable(Variable::new(Domain::Euclidean(2), rng.normal_vector(2, 3.0), false)))
            .collect();
        Self { graph, vars, rng, rows: Vec::new() }
    }

    /// A random 2-row factor over `on` (indices into the chain).
    fn add(&mut self, on: &[usize]) {
        let blocks: Vec<DMatrix<f64>> = on.iter().map(|_| DMatrix::from_fn(2, 2, |_, _| self.rng.normal())).collect();
        let b = DVector::from_vec(self.rng.normal_vector(2, 2.0));
        let covariance = self.rng.spd_matrix(2, 0.5);
        let mut dense = DMatrix::zeros(2, 2 * CHAIN);
        for (block, &k) in blocks.iter().zip(on) {
            dense.view_mut((0, 2 * k), (2, 2)).copy_from(block);
        }
        self.rows.push((dense, covariance.clone().try_inverse().unwrap(), b.clone()));
        let whitener = Whitener::from_covariance(&covariance, 2).unwrap();
        let ids = on.iter().map(|&k| self.vars[k]).collect();
        self.graph.add_factor(Box::new(AutoDiffFactor::new(LinearResidual { blocks, b }, ids, whitener)));
    }

    /// The least-squares solution over the first `count` variables (the others untouched).
    fn solution(&self, count: usize) -> DVector<f64> {
        let n = 2 * count;
        let mut h = DMatrix::zeros(n, n);
        let mut g = DVector::zeros(n);
        for (a, w, b) in &self.rows {
            let a = a.columns(0, n);
            h += a.transpose() * w * a;
            g += a.transpose() * w * b;
        }
        h.cholesky().expect("the chain so far is determined").solve(&g)
    }

    fn values(&self, count: usize) -> DVector<f64> {
        DVector::from_iterator(
            2 * count,
            self.vars[..count].iter().flat_map(|id| self.graph.variable(*id).value.clone()),
        )
    }
}

#[test]
fn a_growing_linear_problem_is_solved_exactly_while_only_new_factors_are_linearized() {
    for seed in 0..4 {
        let mut chain = LinearChain::new(seed);
        let mut solver = Solver::new();
        // a huge threshold: nothing is ever relinearized for having moved
        let options = incremental(1e9, 5);
        chain.add(&[0]);
        for k in 1..CHAIN {
            chain.add(&[k - 1, k]);
            if k % 2 == 0 {
                chain.add(&[k - 2, k]); // a second factor on an old variable
            }
            let new_factors = if k % 2 == 0 { 2 } else { 1 } + usize::from(k == 1);
            let stats = solver.solve(&mut chain.graph, &options).unwrap();
            assert_eq!(stats.termination, Termination::LinearizationConverged, "seed {seed} k {k}");
            assert_eq!(stats.iterations, 1);
            assert_eq!(stats.relinearized_factors, new_factors, "seed {seed} k {k}: {stats:?}");
            let want = chain.solution(k + 1);
            let got = chain.values(k + 1);
            assert!((&got - &want).amax() < 1e-10 * want.amax().max(1.0), "seed {seed} k {k}: {got} vs {want}");
            // the model's cost at its minimum is the problem's (a linear problem is its own model)
            let cost = chain.graph.cost();
            assert!((stats.final_cost - cost).abs() < 1e-9 * cost.max(1.0), "{} vs {cost}", stats.final_cost);
        }
    }
}

/// Five SE(3) poses around a loop, pose 0 fixed, between factors with exact measurements.
fn exact_loop(seed: u64) -> (FactorGraph, Vec<VarId>, Vec<Vec<f64>>) {
    let mut rng = SampleRng::new(seed);
    let (mut graph, ids, truth) = common::pose_loop_variables(&mut rng, 0.3, 0.2);
    for (a, b) in [(0, 1), (1, 2), (2, 3), (3, 4), (4, 0), (1, 3)] {
        let z = Domain::SE3.compose(&Domain::SE3.inverse(&truth[a]), &truth[b]);
        let covariance = DMatrix::from_diagonal(&DVector::from_vec(vec![0.01, 0.01, 0.01, 0.001, 0.001, 0.001]));
        let whitener = Whitener::from_covariance(&covariance, 6).unwrap();
        graph.add_factor(Box::new(AutoDiffFactor::new(PoseBetween { z }, vec![ids[a], ids[b]], whitener)));
    }
    (graph, ids, truth)
}

fn worst_error(graph: &FactorGraph, ids: &[VarId], truth: &[Vec<f64>]) -> f64 {
    ids.iter().zip(truth).map(|(id, x)| common::pose_difference(&graph.variable(*id).value, x)).fold(0.0, f64::max)
}

#[test]
fn with_a_zero_threshold_the_iterates_are_gauss_newton_steps() {
    let (start, ids, _) = exact_loop(3);
    for iterations in 1..=3 {
        let (mut a, mut b) = (start.clone(), start.clone());
        let stats = Solver::new().solve(&mut a, &incremental(0.0, iterations)).unwrap();
        assert_eq!(stats.iterations, iterations);
        assert_eq!(stats.relinearized_factors, 6 * iterations, "every factor at every iteration");
        let gauss_newton = SolverOptions {
            method: SolverMethod::GaussNewton,
            max_iterations: iterations,
            function_tolerance: 0.0,
            absolute_function_tolerance: 0.0,
            gradient_tolerance: 0.0,
            step_tolerance: 0.0,
            ..SolverOptions::default()
        };
        let gn = Solver::new().solve(&mut b, &gauss_newton).unwrap();
        assert_eq!(gn.rejected_steps, 0, "Gauss-Newton took every full step");
        for id in &ids {
            let d = common::pose_difference(&a.variable(*id).value, &b.variable(*id).value);
            assert!(d < 1e-12, "iteration {iterations}, pose {id}: {d}");
        }
    }
}

#[test]
fn the_converged_estimate_of_an_exact_loop_is_the_truth_to_second_order_of_the_threshold() {
    for seed in 0..3 {
        let (mut graph, ids, truth) = exact_loop(seed);
        assert!(worst_error(&graph, &ids, &truth) > 0.05);
        let threshold = 1e-5;
        let stats = Solver::new().solve(&mut graph, &incremental(threshold, 50)).unwrap();
        assert_eq!(stats.termination, Termination::LinearizationConverged, "seed {seed}: {stats:?}");
        // each point within the threshold of the estimate: the stale Jacobians are off by
        // O(threshold), and so is the gradient at the estimate, times the distance to the optimum
        // (also O(threshold)): the error is O(threshold²) — 1e-10, with a margin of 100 for the
        // loop's curvature
        let error = worst_error(&graph, &ids, &truth);
        assert!(error < 100.0 * threshold * threshold, "seed {seed}: {error}");
    }
}

#[test]
fn only_the_factors_of_a_variable_moved_past_the_threshold_are_relinearized() {
    let (mut graph, ids, _) = exact_loop(1);
    let mut solver = Solver::new();
    let options = incremental(1e-3, 50);
    solver.solve(&mut graph, &options).unwrap();
    let converged: Vec<Vec<f64>> = ids.iter().map(|id| graph.variable(*id).value.clone()).collect();

    // a move below the threshold relinearizes nothing, and the model's minimum is where it was
    let pose = ids[2];
    let nudged = Domain::SE3.plus(&converged[2], &[4e-4, 0.0, 0.0, 0.0, 0.0, 0.0]);
    graph.variable_mut(pose).value = nudged;
    let stats = solver.solve(&mut graph, &options).unwrap();
    assert_eq!(stats.relinearized_factors, 0, "{stats:?}");
    assert!(common::pose_difference(&graph.variable(pose).value, &converged[2]) < 1e-12);

    // past it: the two factors on pose 2 (1-2 and 2-3), then whatever their solve moves
    let moved = Domain::SE3.plus(&converged[2], &[0.0, 0.0, 0.0, 0.0, 0.05, 0.0]);
    graph.variable_mut(pose).value = moved;
    let stats = solver.solve(&mut graph, &incremental(1e-3, 1)).unwrap();
    assert_eq!(stats.relinearized_factors, 2, "{stats:?}");

    // a fixed variable whose value changes: its factors (0-1 and 4-0)
    let anchor = ids[0];
    let shifted = Domain::SE3.plus(&graph.variable(anchor).value, &[1e-9, 0.0, 0.0, 0.0, 0.0, 0.0]);
    graph.variable_mut(anchor).value = shifted;
    let stats = solver.solve(&mut graph, &incremental(1e9, 1)).unwrap();
    assert_eq!(stats.relinearized_factors, 2, "{stats:?}");
}

#[test]
fn a_changed_robust_kernel_relinearizes_its_factor_and_a_non_finite_start_is_an_error() {
    let (mut graph, ids, _) = exact_loop(2);
    let mut solver = Solver::new();
    let options = incremental(1e9, 5);
    solver.solve(&mut graph, &options).unwrap();
    let factor = *graph.factors.keys().next().unwrap();
    graph.set_robust_kernel(factor, Some(RobustKernel::new(KernelShape::Huber, 1.0).unwrap()));
    let stats = solver.solve(&mut graph, &options).unwrap();
    assert_eq!(stats.relinearized_factors, 1, "{stats:?}");

    let before: Vec<Vec<f64>> = ids.iter().map(|id| graph.variable(*id).value.clone()).collect();
    graph.variable_mut(ids[3]).value[0] = f64::NAN;
    let error = solver.solve(&mut graph, &options).unwrap_err();
    assert_eq!(error, SolveError::NonFiniteCost);
    for (id, value) in ids.iter().zip(&before).filter(|(id, _)| **id != ids[3]) {
        assert_eq!(&graph.variable(*id).value, value, "a failed solve moved variable {id}");
    }
}
