//! The solve layer's PCG, robust kernels and covariances against answers they did not compute:
//!
//! * **PCG** reaches the dense closed form `(AᵀWA)⁻¹AᵀWb` of a linear problem (built here with
//!   nalgebra from the factors' known matrices) and the Cholesky path's solution of an SE(3)
//!   pose loop; its block-Jacobi preconditioner needs far fewer CG iterations than none on a
//!   problem whose variables are scaled and sheared by factors of 10³;
//! * **robust kernels**: ρ and ρ' against their closed forms written out here, the graph's cost
//!   is `½ Σ ρ(s)`, the reweighted gradient is the finite-difference gradient of that cost, the
//!   reweighted Jacobians pass `check_factor_jacobians` in Huber's quadratic region (and are
//!   shown not to outside it, as documented); a line fit with 20 % gross outliers is pulled off
//!   by least squares and recovered by Huber and Cauchy;
//! * **covariances**: blocks of the dense inverse of AᵀWA on a linear-Gaussian problem, zero
//!   for a fixed variable, an error for an undetermined one; a Monte-Carlo check that the
//!   reported covariance of an SE(3) pose is that of its estimation error (NEES and variances);
//! * the façade: kernels per sensor on existing and future edges, covariances by name and time.

mod common;

use common::{LinearResidual, PoseBetween, PosePrior};
use nalgebra::{DMatrix, DVector};
use roamfree_core::manifold::{Domain, Scalar};
use roamfree_core::params::{ProcessModel, TimeDependency};
use roamfree_core::solve::covariance::CovarianceRecoveryError;
use roamfree_core::solve::optimizer::Solver;
use roamfree_core::solve::robust::{cost_term, Reweighted};
use roamfree_core::solve::{
    optimize, AutoDiffFactor, Factor, FactorGraph, PcgOptions, Preconditioner, Residual, RobustKernel, SolveError,
    SolverMethod, SolverOptions, VarId, Variable, Whitener,
};
use roamfree_core::testing::{check_factor_jacobians, SampleRng};
use roamfree_core::{Error, FusionProblem, ProblemConfig};

fn options(method: SolverMethod, max_iterations: usize) -> SolverOptions {
    SolverOptions { method, max_iterations, ..SolverOptions::default() }
}

fn pcg_options(tolerance: f64, preconditioner: Preconditioner) -> SolverOptions {
    SolverOptions {
        pcg: PcgOptions {
            relative_tolerance: tolerance,
            max_iterations: None,
            preconditioner,
            ..PcgOptions::default()
        },
        ..options(SolverMethod::Pcg, 1)
    }
}

// --- a linear-Gaussian problem with its dense counterpart ----------------------------------

/// `e_k = Σ A_ki x_i − b_k` over Euclidean variables of mixed sizes, one of them fixed; the
/// dense system over the free coordinates is kept alongside.
struct LinearProblem {
    graph: FactorGraph,
    free: Vec<VarId>,
    sizes: Vec<usize>,
    /// (A over the free coordinates, Σ, b with the fixed variable moved over)
    rows: Vec<(DMatrix<f64>, DMatrix<f64>, DVector<f64>)>,
}

impl LinearProblem {
    fn new(seed: u64) -> Self {
        let mut rng = SampleRng::new(seed);
        let sizes = vec![2, 3, 1, 2, 3, 2];
        let n: usize = sizes.iter().sum();
        let mut graph = FactorGraph::new();
        let free: Vec<VarId> = sizes
            .iter()
            .map(|&k| graph.add_variable(Variable::new(Domain::Euclidean(k), rng.normal_vector(k, 3.0), false)))
            .collect();
        let anchor_value = vec![0.7, -1.2];
        let anchor = graph.add_variable(Variable::new(Domain::Euclidean(2), anchor_value.clone(), true));
        let mut layout: Vec<(Vec<usize>, usize)> = vec![(vec![0], 2), (vec![2], 1)];
        for i in 0..sizes.len() - 1 {
            layout.push((vec![i, i + 1], 3));
        }
        layout.push((vec![1, 4], 2));
        layout.push((vec![usize::MAX, 5], 2)); // tie to the fixed anchor
        layout.push((vec![3, 5, 0], 4));
        let offsets: Vec<usize> = sizes
            .iter()
            .scan(0, |acc, &k| {
                let o = *acc;
                *acc += k;
                Some(o)
            })
            .collect();
        let mut rows = Vec::new();
        for (vars, m) in layout {
            let ids: Vec<VarId> = vars.iter().map(|&i| if i == usize::MAX { anchor } else { free[i] }).collect();
            let blocks: Vec<DMatrix<f64>> = vars
                .iter()
                .map(|&i| {
                    let k = if i == usize::MAX { 2 } else { sizes[i] };
                    DMatrix::from_fn(m, k, |_, _| rng.normal())
                })
                .collect();
            let b = DVector::from_vec(rng.normal_vector(m, 2.0));
            let covariance = rng.spd_matrix(m, 0.5);
            let mut dense = DMatrix::zeros(m, n);
            let mut rhs = b.clone();
            for (block, &i) in blocks.iter().zip(&vars) {
                if i == usize::MAX {
                    rhs -= block * DVector::from_column_slice(&anchor_value);
                } else {
                    dense.view_mut((0, offsets[i]), (m, sizes[i])).copy_from(block);
                }
            }
            rows.push((dense, covariance.clone(), rhs));
            let whitener = Whitener::from_covariance(&covariance, m).unwrap();
            graph.add_factor(Box::new(AutoDiffFactor::new(LinearResidual { blocks, b }, ids, whitener)));
        }
        Self { graph, free, sizes, rows }
    }

    fn dim(&self) -> usize {
        self.sizes.iter().sum()
    }

    /// `AᵀWA` and `AᵀWb`, W = Σ⁻¹ per factor, densely.
    fn information(&self) -> (DMatrix<f64>, DVector<f64>) {
        let n = self.dim();
        let (mut h, mut g) = (DMatrix::zeros(n, n), DVector::zeros(n));
        for (a, cov, b) in &self.rows {
            let w = cov.clone().try_inverse().unwrap();
            h += a.transpose() * &w * a;
            g += a.transpose() * &w * b;
        }
        (h, g)
    }

    fn closed_form(&self) -> DVector<f64> {
        let (h, g) = self.information();
        h.cholesky().expect("well posed").solve(&g)
    }

    fn free_values(&self) -> DVector<f64> {
        DVector::from_iterator(self.dim(), self.free.iter().flat_map(|id| self.graph.variable(*id).value.clone()))
    }
}

// --- PCG -----------------------------------------------------------------------------------

#[test]
fn pcg_reaches_the_closed_form_and_the_cholesky_solution_of_a_linear_problem() {
    for seed in 0..5 {
        let want = LinearProblem::new(seed).closed_form();

        let mut cholesky = LinearProblem::new(seed);
        optimize(&mut cholesky.graph, &options(SolverMethod::GaussNewton, 1)).unwrap();

        let mut pcg = LinearProblem::new(seed);
        let stats = optimize(&mut pcg.graph, &pcg_options(1e-12, Preconditioner::BlockJacobi)).unwrap();
        assert_eq!(stats.method, SolverMethod::Pcg);
        assert_eq!(stats.iterations, 1);
        let n = pcg.dim();
        assert!(stats.cg_iterations > 0 && stats.cg_iterations <= 2 * n, "seed {seed}: {stats:?}");

        let scale = want.amax().max(1.0);
        let (got, chol) = (pcg.free_values(), cholesky.free_values());
        assert!((&got - &want).amax() < 1e-9 * scale, "seed {seed}: PCG {got} vs closed form {want}");
        assert!((&got - &chol).amax() < 1e-9 * scale, "seed {seed}: PCG {got} vs Cholesky {chol}");
        assert!((pcg.graph.cost() - cholesky.graph.cost()).abs() < 1e-9 * cholesky.graph.cost().max(1.0));
    }
}

#[test]
fn pcg_with_the_default_tolerance_converges_over_outer_iterations() {
    // the default 1e-8 relative residual leaves a tiny error in the first step; the next
    // Gauss-Newton iterations remove it
    let mut problem = LinearProblem::new(7);
    let want = problem.closed_form();
    let stats = optimize(&mut problem.graph, &options(SolverMethod::Pcg, 10)).unwrap();
    assert!((problem.free_values() - &want).amax() < 1e-10 * want.amax().max(1.0), "{stats:?}");
    assert!(stats.iterations < 10, "{stats:?}");
}

#[test]
fn a_pcg_step_cut_short_by_its_cap_still_lowers_the_cost() {
    let mut problem = LinearProblem::new(3);
    let initial = problem.graph.cost();
    let mut opts = pcg_options(1e-12, Preconditioner::BlockJacobi);
    opts.pcg.max_iterations = Some(1);
    let stats = optimize(&mut problem.graph, &opts).unwrap();
    assert_eq!(stats.cg_iterations, 1);
    assert!(stats.final_cost < initial, "{stats:?}");
    let want = problem.closed_form();
    assert!((problem.free_values() - want).amax() > 1e-6, "one CG iteration should not solve it");
}

#[test]
fn pcg_refuses_a_variable_that_is_undetermined_on_its_own_and_moves_nothing() {
    let mut problem = LinearProblem::new(4);
    let loose = problem.graph.add_variable(Variable::new(Domain::Euclidean(2), vec![4.0, -4.0], false));
    let residual =
        LinearResidual { blocks: vec![DMatrix::from_row_slice(1, 2, &[1.0, 1.0])], b: DVector::from_element(1, 1.0) };
    problem.graph.add_factor(Box::new(AutoDiffFactor::new(residual, vec![loose], Whitener::identity(1))));
    let before: Vec<Vec<f64>> = problem.graph.variables.values().map(|v| v.value.clone()).collect();
    let err = optimize(&mut problem.graph, &options(SolverMethod::Pcg, 5)).unwrap_err();
    assert_eq!(err, SolveError::NotPositiveDefinite { variable: Some(loose) });
    let after: Vec<Vec<f64>> = problem.graph.variables.values().map(|v| v.value.clone()).collect();
    assert_eq!(before, after);
}

#[test]
fn pcg_refuses_a_direction_no_reading_determines_even_when_each_block_is_determined() {
    // two scalars seen only through their difference: each one's diagonal block of JᵀJ is 1
    // (block-Jacobi is happy) but JᵀJ is singular along a = b; CG would converge anyway, since
    // −Jᵀr lies in the range of JᵀJ, so only the definiteness check can tell
    let build = || {
        let mut problem = LinearProblem::new(6);
        let a = problem.graph.add_variable(Variable::new(Domain::Euclidean(1), vec![3.0], false));
        let b = problem.graph.add_variable(Variable::new(Domain::Euclidean(1), vec![-1.0], false));
        let difference = LinearResidual {
            blocks: vec![DMatrix::from_element(1, 1, 1.0), DMatrix::from_element(1, 1, -1.0)],
            b: DVector::from_element(1, 0.5),
        };
        problem.graph.add_factor(Box::new(AutoDiffFactor::new(difference, vec![a, b], Whitener::identity(1))));
        (problem, a, b)
    };
    for method in [SolverMethod::GaussNewton, SolverMethod::Pcg] {
        let (mut problem, a, b) = build();
        let before: Vec<Vec<f64>> = problem.graph.variables.values().map(|v| v.value.clone()).collect();
        let err = optimize(&mut problem.graph, &options(method, 5)).unwrap_err();
        // the breakdown is at whichever of the two is eliminated second
        assert!(
            matches!(err, SolveError::NotPositiveDefinite { variable: Some(v) } if v == a || v == b),
            "{method:?}: {err:?}"
        );
        let after: Vec<Vec<f64>> = problem.graph.variables.values().map(|v| v.value.clone()).collect();
        assert_eq!(before, after, "{method:?}: a failed solve must not move anything");
    }
    // without the check PCG "solves" it: what the check is there for
    let (mut problem, _, _) = build();
    let mut unchecked = options(SolverMethod::Pcg, 5);
    unchecked.pcg.check_definiteness = false;
    assert!(optimize(&mut problem.graph, &unchecked).is_ok());
}

/// Five poses around a loop, between factors (noisy), a loop closure and a diagonal; pose 0 fixed.
fn pose_loop(seed: u64, noise: f64) -> (FactorGraph, Vec<VarId>, Vec<Vec<f64>>) {
    let mut rng = SampleRng::new(seed);
    let (mut graph, ids, truth) = common::pose_loop_variables(&mut rng, 0.2, 0.2);
    let sigmas = [0.1, 0.1, 0.1, 0.03, 0.03, 0.03];
    let covariance = DMatrix::from_diagonal(&DVector::from_iterator(6, sigmas.iter().map(|s| s * s)));
    let mut edges: Vec<(usize, usize)> = (0..5).map(|k| (k, (k + 1) % 5)).collect();
    edges.push((1, 3));
    for (a, b) in edges {
        let exact = Domain::SE3.compose(&Domain::SE3.inverse(&truth[a]), &truth[b]);
        let n: Vec<f64> = sigmas.iter().map(|s| noise * s * rng.normal()).collect();
        let z = Domain::SE3.plus(&exact, &n);
        let whitener = Whitener::from_covariance(&covariance, 6).unwrap();
        graph.add_factor(Box::new(AutoDiffFactor::new(PoseBetween { z }, vec![ids[a], ids[b]], whitener)));
    }
    (graph, ids, truth)
}

#[test]
fn pcg_reaches_the_cholesky_solution_of_a_noisy_se3_pose_loop() {
    for seed in 0..3 {
        // run both to a step of 1e-12, not to a cost plateau
        let until_step = |method| SolverOptions { function_tolerance: 0.0, ..options(method, 50) };
        let (mut reference, ids, _) = pose_loop(seed, 1.0);
        optimize(&mut reference, &until_step(SolverMethod::GaussNewton)).unwrap();
        let (mut pcg, _, _) = pose_loop(seed, 1.0);
        let stats = optimize(&mut pcg, &until_step(SolverMethod::Pcg)).unwrap();
        assert!(stats.cg_iterations > 0, "{stats:?}");
        assert!(stats.final_cost > 0.5, "noise must leave a residual: {stats:?}");
        for id in &ids {
            let d = common::pose_difference(&pcg.variable(*id).value, &reference.variable(*id).value);
            assert!(d < 1e-8, "seed {seed}: pose {id} differs by {d} ({stats:?})");
        }
        assert!((pcg.cost() - reference.cost()).abs() < 1e-10 * reference.cost());
    }
}

/// `(S_i, y_i)`: a variable's scaling and its exact solution in the scaled coordinates.
type Scaled = (DMatrix<f64>, DVector<f64>);

/// A chain `e_i = S_i x_i − S_{i+1} x_{i+1} − b_i` plus a prior `e = S_0 x_0 − b_0`, where each
/// Euclidean(2) variable is scaled and sheared by its own `S_i` (scales 10^±2 apart across
/// variables, 10 within one): in the coordinates `y_i = S_i x_i` it is a well-conditioned chain,
/// in x it is not. The system is square, so its exact solution is `y_0 = b_0`,
/// `y_{i+1} = y_i − b_i`; returned with the graph as (S_i, y_i).
fn ill_scaled_chain(seed: u64, length: usize) -> (FactorGraph, Vec<Scaled>) {
    let mut rng = SampleRng::new(seed);
    let mut graph = FactorGraph::new();
    let ids: Vec<VarId> =
        (0..length).map(|_| graph.add_variable(Variable::new(Domain::Euclidean(2), vec![0.0, 0.0], false))).collect();
    let s: Vec<DMatrix<f64>> = (0..length)
        .map(|_| {
            let scale = 10f64.powf(rng.range(-2.0, 2.0));
            let shear = rng.range(-1.0, 1.0);
            DMatrix::from_row_slice(2, 2, &[scale, scale * shear * 3.0, 0.0, scale / 10.0])
        })
        .collect();
    let b0 = DVector::from_vec(rng.normal_vector(2, 1.0));
    let mut y = vec![b0.clone()];
    let prior = LinearResidual { blocks: vec![s[0].clone()], b: b0 };
    graph.add_factor(Box::new(AutoDiffFactor::new(prior, vec![ids[0]], Whitener::identity(2))));
    for i in 0..length - 1 {
        let b = DVector::from_vec(rng.normal_vector(2, 1.0));
        y.push(&y[i] - &b);
        let residual = LinearResidual { blocks: vec![s[i].clone(), -s[i + 1].clone()], b };
        graph.add_factor(Box::new(AutoDiffFactor::new(residual, vec![ids[i], ids[i + 1]], Whitener::identity(2))));
    }
    (graph, s.into_iter().zip(y).collect())
}

#[test]
fn the_block_jacobi_preconditioner_cuts_cg_iterations_on_an_ill_scaled_problem() {
    let length = 20;
    let mut iterations = Vec::new();
    for preconditioner in [Preconditioner::BlockJacobi, Preconditioner::Identity] {
        let (mut graph, exact) = ill_scaled_chain(5, length);
        let mut opts = pcg_options(1e-12, preconditioner);
        opts.pcg.max_iterations = Some(100_000);
        let stats = optimize(&mut graph, &opts).unwrap();
        iterations.push(stats.cg_iterations);
        if preconditioner == Preconditioner::BlockJacobi {
            // n = 40 unknowns: CG ends within n iterations in exact arithmetic
            assert!(stats.cg_iterations <= 2 * 2 * length, "{stats:?}");
            // judged in the well-conditioned coordinates y = S x
            let y_scale = exact.iter().fold(0.0f64, |m, (_, y)| m.max(y.amax()));
            for (v, (s, y)) in graph.variables.values().zip(&exact) {
                let got = s * DVector::from_column_slice(&v.value);
                assert!((&got - y).amax() < 1e-6 * y_scale, "{got} vs {y}");
            }
        }
    }
    let (block_jacobi, plain) = (iterations[0], iterations[1]);
    eprintln!("CG iterations to 1e-12: block-Jacobi {block_jacobi}, none {plain}");
    assert!(plain > 10 * block_jacobi, "block-Jacobi {block_jacobi} CG iterations vs plain CG {plain}");
}

// --- robust kernels ------------------------------------------------------------------------

/// The closed forms, written out independently of the implementation.
fn huber_rho(s: f64, k: f64) -> f64 {
    let r = s.sqrt();
    if r <= k {
        s
    } else {
        2.0 * k * r - k * k
    }
}
fn huber_weight(s: f64, k: f64) -> f64 {
    if s.sqrt() <= k {
        1.0
    } else {
        k / s.sqrt()
    }
}
fn cauchy_rho(s: f64, k: f64) -> f64 {
    k * k * (1.0 + s / (k * k)).ln()
}
fn cauchy_weight(s: f64, k: f64) -> f64 {
    k * k / (k * k + s)
}

#[test]
fn kernel_costs_and_weights_match_their_closed_forms_and_derivatives() {
    for k in [0.5, 1.345, 2.385, 10.0] {
        let huber = RobustKernel::huber(k).unwrap();
        let cauchy = RobustKernel::cauchy(k).unwrap();
        for s in [0.0, 1e-12, 0.01, 0.3, 1.0, k * k * 0.999, k * k, k * k * 1.001, 4.0, 50.0, 1e4, 1e8] {
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * a.abs().max(b.abs()).max(1e-300);
            assert!(
                close(huber.rho(s), huber_rho(s, k)),
                "Huber ρ({s}) k={k}: {} vs {}",
                huber.rho(s),
                huber_rho(s, k)
            );
            assert!(close(huber.weight(s), huber_weight(s, k)), "Huber ρ'({s}) k={k}");
            assert!(
                close(cauchy.rho(s), cauchy_rho(s, k)) || (cauchy.rho(s) - cauchy_rho(s, k)).abs() < 1e-15,
                "Cauchy ρ({s}) k={k}"
            );
            assert!(close(cauchy.weight(s), cauchy_weight(s, k)), "Cauchy ρ'({s}) k={k}");
            // ρ' is the derivative of ρ (central differences, away from Huber's knee)
            if s > 1e-3 && (s - k * k).abs() > 1e-2 * k * k {
                let h = 1e-6 * s;
                for kernel in [huber, cauchy] {
                    let fd = (kernel.rho(s + h) - kernel.rho(s - h)) / (2.0 * h);
                    assert!((fd - kernel.weight(s)).abs() < 1e-6, "{kernel:?}: ρ'({s}) = {} vs {fd}", kernel.weight(s));
                }
            }
        }
        // small residuals are least squares; ρ is continuous at Huber's knee
        assert_eq!((huber.rho(0.0), huber.weight(0.0), cauchy.rho(0.0), cauchy.weight(0.0)), (0.0, 1.0, 0.0, 1.0));
        let knee = k * k;
        assert!((huber.rho(knee * (1.0 + 1e-12)) - huber.rho(knee)).abs() < 1e-9 * knee);
        // bounded influence: √s ρ'(s) ≤ k for Huber, → 0 for Cauchy
        assert!((1e8f64.sqrt() * huber.weight(1e8) - k).abs() < 1e-9);
        assert!(1e8f64.sqrt() * cauchy.weight(1e8) < 1e-3 * k.max(1.0).powi(2));
    }
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(RobustKernel::huber(bad).is_err() && RobustKernel::cauchy(bad).is_err(), "k = {bad} accepted");
    }
    let message = RobustKernel::cauchy(-2.0).unwrap_err().to_string();
    assert!(message.contains("CAUCHY") && message.contains("-2"), "{message}");
}

/// `e = A x − b` over one Euclidean(3) variable, with a 3×3 whitener.
fn one_linear_factor(rng: &mut SampleRng, offset: f64) -> (LinearResidual, Whitener, Variable) {
    let a = DMatrix::from_fn(3, 3, |_, _| rng.normal());
    let b = DVector::from_vec(rng.normal_vector(3, 1.0)).add_scalar(offset);
    let whitener = Whitener::from_covariance(&rng.spd_matrix(3, 0.7), 3).unwrap();
    let x = Variable::new(Domain::Euclidean(3), rng.normal_vector(3, 0.3), false);
    (LinearResidual { blocks: vec![a], b }, whitener, x)
}

#[test]
fn the_graph_cost_is_half_the_sum_of_rho_over_robust_factors() {
    let mut rng = SampleRng::new(17);
    let mut graph = FactorGraph::new();
    let x = graph.add_variable(Variable::new(Domain::Euclidean(3), vec![0.1, 0.2, 0.3], false));
    let kernels = [None, Some(RobustKernel::huber(1.0).unwrap()), Some(RobustKernel::cauchy(2.0).unwrap())];
    let mut want = 0.0;
    for (i, kernel) in kernels.iter().enumerate() {
        let (residual, whitener, _) = one_linear_factor(&mut rng, 3.0 * i as f64);
        let factor = AutoDiffFactor::new(residual, vec![x], whitener);
        let r = factor.residual(&[graph.variable(x)]);
        let s = r.norm_squared();
        want += 0.5
            * match kernel {
                None => s,
                Some(k) if k.shape() == roamfree_core::solve::KernelShape::Huber => huber_rho(s, 1.0),
                Some(_) => cauchy_rho(s, 2.0),
            };
        let id = graph.add_factor(Box::new(factor));
        graph.set_robust_kernel(id, *kernel);
    }
    assert!((graph.cost() - want).abs() < 1e-12 * want, "{} vs {want}", graph.cost());
}

#[test]
fn the_reweighted_gradient_is_the_gradient_of_the_robust_cost_everywhere() {
    let mut rng = SampleRng::new(23);
    for trial in 0..20 {
        // residuals from well inside to far outside the kernels' quadratic region
        let (residual, whitener, x) = one_linear_factor(&mut rng, [0.0, 0.5, 3.0, 30.0][trial % 4]);
        let factor = AutoDiffFactor::new(residual, vec![0], whitener);
        for kernel in [RobustKernel::huber(1.345).unwrap(), RobustKernel::cauchy(2.385).unwrap()] {
            let view = Reweighted { factor: &factor, kernel };
            let lin = view.linearize(&[&x]);
            let gradient = lin.jacobians[0].as_ref().unwrap().transpose() * &lin.residual;
            let cost_at = |delta: &[f64]| {
                let moved = Variable::new(x.domain, x.domain.plus(&x.value, delta), false);
                cost_term(Some(&kernel), &factor.residual(&[&moved]))
            };
            for c in 0..3 {
                let h = 1e-6;
                let (mut up, mut down) = (vec![0.0; 3], vec![0.0; 3]);
                up[c] = h;
                down[c] = -h;
                let fd = (cost_at(&up) - cost_at(&down)) / (2.0 * h);
                assert!(
                    (gradient[c] - fd).abs() < 1e-6 * fd.abs().max(1.0),
                    "trial {trial} {kernel:?}: ∂F/∂x[{c}] = {} but central difference {fd}",
                    gradient[c]
                );
            }
        }
    }
}

#[test]
fn reweighted_jacobians_pass_the_shipped_check_in_hubers_quadratic_region_only() {
    let mut rng = SampleRng::new(29);
    let (residual, whitener, x) = one_linear_factor(&mut rng, 0.0);
    let factor = AutoDiffFactor::new(residual, vec![0], whitener);
    let s = factor.residual(&[&x]).norm_squared();
    // a scale above ‖r‖: weight 1, the reweighted factor is the factor
    let inside = Reweighted { factor: &factor, kernel: RobustKernel::huber(2.0 * s.sqrt() + 1.0).unwrap() };
    check_factor_jacobians(&inside, &[&x], 1e-6).unwrap();
    // below ‖r‖ the weight depends on x and IRLS freezes it: the blocks are w·J, not ∂(w r)/∂x
    let outside = Reweighted { factor: &factor, kernel: RobustKernel::huber(0.1 * s.sqrt()).unwrap() };
    assert!(check_factor_jacobians(&outside, &[&x], 1e-6).is_err(), "the check cannot tell IRLS blocks apart");
}

/// `e = a + b t − y` over one Euclidean(2) variable [a, b].
struct LinePoint {
    t: f64,
    y: f64,
}

impl Residual for LinePoint {
    fn dim(&self) -> usize {
        1
    }
    fn evaluate<T: Scalar>(&self, x: &[Vec<T>]) -> DVector<T> {
        DVector::from_element(1, x[0][0] + x[0][1] * T::cst(self.t) - T::cst(self.y))
    }
    fn name(&self) -> &'static str {
        "LINE_POINT"
    }
}

const LINE: [f64; 2] = [1.0, 0.5];
const LINE_NOISE: f64 = 0.1;

/// 50 points of y = 1 + 0.5 t with σ = 0.1, every fifth one (20 %) a gross outlier 3-8 m high.
fn line_fit(seed: u64, kernel: Option<RobustKernel>) -> (FactorGraph, VarId) {
    let mut rng = SampleRng::new(seed);
    let mut graph = FactorGraph::new();
    let x = graph.add_variable(Variable::new(Domain::Euclidean(2), vec![0.0, 0.0], false));
    let whitener = Whitener::from_covariance(&DMatrix::from_element(1, 1, LINE_NOISE * LINE_NOISE), 1).unwrap();
    for i in 0..50 {
        let t = i as f64 * 0.2;
        let mut y = LINE[0] + LINE[1] * t + LINE_NOISE * rng.normal();
        if i % 5 == 2 {
            y += rng.range(3.0, 8.0);
        }
        let id = graph.add_factor(Box::new(AutoDiffFactor::new(LinePoint { t, y }, vec![x], whitener.clone())));
        graph.set_robust_kernel(id, kernel);
    }
    (graph, x)
}

fn line_error(graph: &FactorGraph, x: VarId) -> f64 {
    let v = &graph.variable(x).value;
    (v[0] - LINE[0]).abs().max((v[1] - LINE[1]).abs())
}

#[test]
fn robust_kernels_recover_a_line_fit_with_twenty_percent_gross_outliers() {
    for seed in 0..4 {
        let (mut graph, x) = line_fit(seed, None);
        optimize(&mut graph, &options(SolverMethod::GaussNewton, 5)).unwrap();
        let least_squares = line_error(&graph, x);
        assert!(least_squares > 0.5, "seed {seed}: least squares is not pulled off ({least_squares})");

        // the 40 inliers alone give the intercept to σ ≈ 0.032 (slope 0.011): allow ~4σ, plus
        // for Huber the bounded pull of the outliers (each as one 1.345σ residual)
        for (kernel, bound) in
            [(RobustKernel::huber(1.345).unwrap(), 0.15), (RobustKernel::cauchy(2.385).unwrap(), 0.13)]
        {
            for method in [SolverMethod::GaussNewton, SolverMethod::LevenbergMarquardt, SolverMethod::Pcg] {
                let (mut graph, x) = line_fit(seed, Some(kernel));
                let stats = optimize(&mut graph, &options(method, 200)).unwrap();
                let error = line_error(&graph, x);
                eprintln!(
                    "seed {seed} {:?} {method:?}: line error {error:.4} (least squares {least_squares:.3})",
                    kernel.shape()
                );
                assert!(
                    error < bound,
                    "seed {seed} {kernel:?} {method:?}: error {error} (least squares {least_squares}) {stats:?}"
                );
                assert!(stats.final_cost < stats.initial_cost);
            }
        }
    }
}

#[test]
fn a_kernel_no_residual_reaches_changes_nothing() {
    // all residuals inside Huber's quadratic region: the same solution as least squares
    let (mut plain, x) = line_fit(9, None);
    let (mut robust, _) = line_fit(9, Some(RobustKernel::huber(1e6).unwrap()));
    optimize(&mut plain, &options(SolverMethod::GaussNewton, 5)).unwrap();
    optimize(&mut robust, &options(SolverMethod::GaussNewton, 5)).unwrap();
    assert_eq!(plain.variable(x).value, robust.variable(x).value);
}

// --- covariances ---------------------------------------------------------------------------

#[test]
fn covariances_of_a_linear_gaussian_problem_are_blocks_of_the_dense_inverse() {
    for seed in 0..4 {
        let mut problem = LinearProblem::new(seed);
        let (h, _) = problem.information();
        let inverse = h.clone().cholesky().unwrap().inverse();
        let mut solver = Solver::new();
        // at any point (the information of a linear problem does not depend on x), and after a solve
        for solved in [false, true] {
            if solved {
                solver.solve(&mut problem.graph, &options(SolverMethod::GaussNewton, 2)).unwrap();
            }
            let blocks = solver.marginal_covariances(&problem.graph, &problem.free).unwrap();
            let mut offset = 0;
            for (block, &k) in blocks.iter().zip(&problem.sizes) {
                let want = inverse.view((offset, offset), (k, k));
                let scale = want.amax();
                assert!((block - want).amax() < 1e-10 * scale, "seed {seed}: {block} vs {want}");
                offset += k;
            }
        }
        let fixed: Vec<VarId> = problem.graph.variables.iter().filter(|(_, v)| v.fixed).map(|(&id, _)| id).collect();
        let zero = solver.marginal_covariances(&problem.graph, &fixed).unwrap();
        assert_eq!(zero[0], DMatrix::zeros(2, 2));
    }
}

#[test]
fn an_undetermined_variable_has_no_covariance() {
    let mut problem = LinearProblem::new(2);
    let untouched = problem.graph.add_variable(Variable::new(Domain::Euclidean(2), vec![0.0, 0.0], false));
    let mut solver = Solver::new();
    assert_eq!(
        solver.marginal_covariances(&problem.graph, &[untouched]).unwrap_err(),
        CovarianceRecoveryError::Unconstrained(untouched)
    );
    // a variable seen only through x₀ + x₁: H is singular
    let loose = problem.graph.add_variable(Variable::new(Domain::Euclidean(2), vec![0.0, 0.0], false));
    let residual =
        LinearResidual { blocks: vec![DMatrix::from_row_slice(1, 2, &[1.0, 1.0])], b: DVector::from_element(1, 1.0) };
    problem.graph.add_factor(Box::new(AutoDiffFactor::new(residual, vec![loose], Whitener::identity(1))));
    assert_eq!(
        solver.marginal_covariances(&problem.graph, &[problem.free[0]]).unwrap_err(),
        CovarianceRecoveryError::Singular
    );
}

#[test]
fn reported_pose_covariance_matches_the_spread_of_the_estimate_over_monte_carlo_runs() {
    // 200 noisy loops with the same truth; the error of pose 2 in the tangent at the estimate,
    // δ = x_true ⊟ x̂, must be distributed as N(0, P) with P the reported covariance
    let runs = 200;
    let target = 2;
    let mut nees = Vec::with_capacity(runs);
    let mut errors: Vec<DVector<f64>> = Vec::with_capacity(runs);
    let mut covariances: Vec<DMatrix<f64>> = Vec::with_capacity(runs);
    for run in 0..runs {
        let (mut graph, ids, truth) = pose_loop(1000 + run as u64, 1.0);
        // a prior ties pose 1 too, so that the loop's information is not only relative
        let prior_cov = DMatrix::from_diagonal(&DVector::from_vec(vec![0.04, 0.04, 0.04, 0.01, 0.01, 0.01]));
        let mut rng = SampleRng::new(5000 + run as u64);
        let noise: Vec<f64> = [0.2, 0.2, 0.2, 0.1, 0.1, 0.1].iter().map(|s| s * rng.normal()).collect();
        let z = Domain::SE3.plus(&truth[1], &noise);
        graph.add_factor(Box::new(AutoDiffFactor::new(
            PosePrior { z },
            vec![ids[1]],
            Whitener::from_covariance(&prior_cov, 6).unwrap(),
        )));
        let mut solver = Solver::new();
        solver.solve(&mut graph, &options(SolverMethod::GaussNewton, 30)).unwrap();
        let p = solver.marginal_covariances(&graph, &[ids[target]]).unwrap().remove(0);
        let e = DVector::from_vec(Domain::SE3.minus(&truth[target], &graph.variable(ids[target]).value));
        nees.push((e.transpose() * p.clone().cholesky().expect("SPD").inverse() * &e)[(0, 0)]);
        errors.push(e);
        covariances.push(p);
    }
    // average NEES of a 6-D Gaussian error: 6 ± √(2·6/200) = 6 ± 0.24 (1σ); allow 4σ
    let mean_nees = nees.iter().sum::<f64>() / runs as f64;
    eprintln!("average NEES of pose {target} over {runs} runs: {mean_nees:.3} (6 expected)");
    assert!((mean_nees - 6.0).abs() < 4.0 * (12.0 / runs as f64).sqrt(), "average NEES {mean_nees}");
    // per-coordinate variances: sample vs mean reported (relative error of a sample variance
    // from 200 draws is √(2/200) = 10 %; allow 40 %)
    let mean_p = covariances.iter().fold(DMatrix::zeros(6, 6), |acc, p| acc + p) / runs as f64;
    for c in 0..6 {
        let sample = errors.iter().map(|e| e[c] * e[c]).sum::<f64>() / runs as f64;
        let ratio = sample / mean_p[(c, c)];
        assert!((ratio - 1.0).abs() < 0.4, "coordinate {c}: sample variance {sample} vs reported {}", mean_p[(c, c)]);
    }
}

// --- the façade ----------------------------------------------------------------------------

const R: f64 = 0.15;
const L: f64 = 0.5;

/// A diff-drive robot driving an arc for 4 s at 4 Hz with a 1 Hz GPS (exact readings) and one
/// GPS fix 5 m off; r and L free.
fn robot() -> FusionProblem {
    let config = ProblemConfig { solver: options(SolverMethod::LevenbergMarquardt, 50), ..ProblemConfig::default() };
    let mut p = FusionProblem::new(config).unwrap();
    p.add_sensor("odo", "DIFF_DRIVE_KINEMATIC", true).unwrap();
    p.add_parameter("odo_r", Domain::Euclidean(1), &[R], false).unwrap();
    p.add_parameter("odo_L", Domain::Euclidean(1), &[L], false).unwrap();
    p.add_sensor("gps", "ABSOLUTE_POSITION", false).unwrap();
    p
}

fn drive(p: &mut FusionProblem, from: usize, to: usize) {
    let (v, w) = (0.5, 0.3);
    let wheels = [(v - w * L / 2.0) / R, (v + w * L / 2.0) / R];
    for k in from..to {
        let t = k as f64 * 0.25;
        p.add_measurement("odo", t, &wheels, &(DMatrix::identity(2, 2) * 1e-4)).unwrap();
        if k % 4 == 0 {
            let (x, y) = ((w * t).sin() * v / w, (1.0 - (w * t).cos()) * v / w);
            let off = if k == 8 { 5.0 } else { 0.0 };
            p.add_measurement("gps", t, &[x + off, y, 0.0], &(DMatrix::identity(3, 3) * 1e-4)).unwrap();
        }
    }
}

#[test]
fn a_sensor_kernel_reaches_its_existing_and_future_edges_and_no_others() {
    let mut p = robot();
    drive(&mut p, 1, 9);
    let huber = RobustKernel::huber(2.0).unwrap();
    p.set_robust_kernel("gps", Some(huber)).unwrap();
    drive(&mut p, 9, 17);
    assert_eq!(p.robust_kernel("gps").unwrap(), Some(huber));
    assert_eq!(p.robust_kernel("odo").unwrap(), None);
    let graph = p.graph();
    let (mut gps, mut odo) = (0, 0);
    for (&id, entry) in &graph.factors().factors {
        match graph.sensor_of_factor(id).map(|s| graph.sensors().get(s).name()) {
            Some("gps") => {
                gps += 1;
                assert_eq!(entry.robust, Some(huber));
            }
            Some("odo") => {
                odo += 1;
                assert_eq!(entry.robust, None);
            }
            other => panic!("unexpected factor of {other:?}"),
        }
    }
    assert_eq!((gps, odo), (4, 16));
    p.set_robust_kernel("gps", None).unwrap();
    assert!(p.graph().factors().factors.values().all(|e| e.robust.is_none()));
    assert_eq!(p.set_robust_kernel("nope", Some(huber)).unwrap_err(), Error::UnknownSensor { sensor: "nope".into() });
}

#[test]
fn the_facade_gives_covariances_by_parameter_name_and_pose_time() {
    let mut p = robot();
    drive(&mut p, 1, 17);
    p.set_robust_kernel("gps", Some(RobustKernel::cauchy(2.0).unwrap())).unwrap();
    p.estimate(50).unwrap();
    let r = p.parameter_covariance("odo_r").unwrap();
    assert_eq!(r.shape(), (1, 1));
    assert!(r[(0, 0)] > 0.0 && r[(0, 0)].is_finite(), "{r}");
    let (t, pose) = p.pose_covariance(2.1).unwrap();
    assert_eq!(t, 2.0);
    assert_eq!(pose.shape(), (6, 6));
    assert!((&pose - pose.transpose()).amax() == 0.0 && pose.clone().cholesky().is_some(), "{pose}");
    // x0 is fixed; so is the GPS's default displacement
    assert_eq!(p.pose_covariance(-3.0).unwrap(), (0.0, DMatrix::zeros(6, 6)));
    assert_eq!(p.parameter_covariance("gps_displacement").unwrap(), DMatrix::zeros(3, 3));

    assert_eq!(p.parameter_covariance("odo_x").unwrap_err(), Error::UnknownParameter { parameter: "odo_x".into() });
    assert!(matches!(p.pose_covariance(f64::NAN).unwrap_err(), Error::NonFiniteTime { .. }));
    // a free parameter no reading uses has no finite covariance
    p.add_parameter("lonely", Domain::Euclidean(2), &[0.0, 0.0], false).unwrap();
    match p.parameter_covariance("lonely").unwrap_err() {
        Error::CovarianceUnavailable { what, reason } => {
            assert!(what.contains("lonely") && reason.contains("no reading constrains it"), "{what}: {reason}")
        }
        other => panic!("{other:?}"),
    }
    // time-varying parameters are refused, by name
    let time = TimeDependency::LinearInterpolation { spacing: 1.0 };
    p.add_time_varying_parameter("drift", Domain::Euclidean(1), &[0.0], false, time, ProcessModel::None).unwrap();
    match p.parameter_covariance("drift").unwrap_err() {
        Error::TimeVaryingCovariance { parameter } => assert_eq!(parameter, "drift"),
        other => panic!("{other:?}"),
    }
}
