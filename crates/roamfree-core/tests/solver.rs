//! The solver layer against answers it did not compute:
//!
//! * linear least squares: the dense normal-equation solution `(AᵀWA)⁻¹AᵀWb`, assembled here
//!   with nalgebra from the factors' known matrices, must be reached by one Gauss-Newton step
//!   and by Levenberg-Marquardt;
//! * a nonlinear curve fit `y = exp(a t) + b` from a poor start, where Gauss-Newton runs away
//!   and Levenberg-Marquardt must reach the known optimum; LM's cost never increases and a
//!   rejected step is undone;
//! * the stop criteria, the reuse of the symbolic factorization, undetermined variables;
//! * an SE(3) pose graph: exact loop measurements recover the true poses, noisy ones give a
//!   point where central differences of the cost (through ⊞) vanish.

mod common;

use common::{LinearResidual, PoseBetween};
use nalgebra::{DMatrix, DVector};
use roamfree_core::manifold::{Domain, Scalar};
use roamfree_core::solve::optimizer::Solver;
use roamfree_core::solve::{
    optimize, AutoDiffFactor, FactorGraph, Residual, SolveError, SolverMethod, SolverOptions, Termination, VarId,
    Variable, Whitener,
};
use roamfree_core::testing::{random_point, SampleRng};

/// The methods that answer a refused step with a damped or shorter one.
const TRUST_REGION: [SolverMethod; 2] = [SolverMethod::LevenbergMarquardt, SolverMethod::Dogleg];

fn options(method: SolverMethod, max_iterations: usize) -> SolverOptions {
    SolverOptions { method, max_iterations, ..SolverOptions::default() }
}

/// The tolerances of a solve run to working precision (the defaults stop at a relative 1e-6).
fn to_precision(method: SolverMethod, max_iterations: usize) -> SolverOptions {
    SolverOptions {
        function_tolerance: 1e-12,
        absolute_function_tolerance: 0.0,
        step_tolerance: 1e-12,
        gradient_tolerance: 0.0,
        ..options(method, max_iterations)
    }
}

fn values(graph: &FactorGraph) -> Vec<Vec<f64>> {
    graph.variables.values().map(|v| v.value.clone()).collect()
}

// --- linear least squares ----------------------------------------------------------------

/// A linear problem over Euclidean(2) variables, with its dense counterpart kept alongside.
struct LinearProblem {
    graph: FactorGraph,
    free: Vec<VarId>,
    /// Rows of the stacked system over the free variables' coordinates, their covariance
    /// blocks, and right-hand sides with the fixed variables moved over.
    rows: Vec<(DMatrix<f64>, DMatrix<f64>, DVector<f64>)>,
}

impl LinearProblem {
    fn new(seed: u64) -> Self {
        let mut rng = SampleRng::new(seed);
        let mut graph = FactorGraph::new();
        let free: Vec<VarId> = (0..5)
            .map(|_| graph.add_variable(Variable::new(Domain::Euclidean(2), rng.normal_vector(2, 3.0), false)))
            .collect();
        let anchor_value = vec![1.5, -0.5];
        let anchor = graph.add_variable(Variable::new(Domain::Euclidean(2), anchor_value.clone(), true));
        let mut problem = LinearProblem { graph, free, rows: Vec::new() };
        // (variables, residual dimension): a prior, a chain, a 1-D constraint, a tie to the anchor
        let mut layout: Vec<(Vec<VarId>, usize)> = vec![(vec![problem.free[0]], 2)];
        for i in 0..4 {
            layout.push((vec![problem.free[i], problem.free[i + 1]], if i % 2 == 0 { 2 } else { 3 }));
        }
        layout.push((vec![problem.free[1], problem.free[3]], 1));
        layout.push((vec![anchor, problem.free[4]], 2));
        for (vars, m) in layout {
            let blocks: Vec<DMatrix<f64>> = vars.iter().map(|_| DMatrix::from_fn(m, 2, |_, _| rng.normal())).collect();
            let b = DVector::from_vec(rng.normal_vector(m, 2.0));
            let covariance = rng.spd_matrix(m, 0.5);
            // dense row over the 10 free coordinates; the anchor's part goes to the right side
            let mut dense = DMatrix::zeros(m, 10);
            let mut rhs = b.clone();
            for (block, id) in blocks.iter().zip(&vars) {
                match problem.free.iter().position(|f| f == id) {
                    Some(k) => dense.view_mut((0, 2 * k), (m, 2)).copy_from(block),
                    None => rhs -= block * DVector::from_column_slice(&anchor_value),
                }
            }
            problem.rows.push((dense, covariance.clone(), rhs));
            let whitener = Whitener::from_covariance(&covariance, m).unwrap();
            problem.graph.add_factor(Box::new(AutoDiffFactor::new(LinearResidual { blocks, b }, vars, whitener)));
        }
        problem
    }

    /// `(AᵀWA)⁻¹ AᵀW b`, W = Σ⁻¹ per factor, by dense Cholesky.
    fn normal_equation_solution(&self) -> DVector<f64> {
        let mut h = DMatrix::zeros(10, 10);
        let mut g = DVector::zeros(10);
        for (a, cov, b) in &self.rows {
            let w = cov.clone().try_inverse().unwrap();
            h += a.transpose() * &w * a;
            g += a.transpose() * &w * b;
        }
        h.cholesky().expect("the test problem is well posed").solve(&g)
    }

    fn free_values(&self) -> DVector<f64> {
        DVector::from_iterator(10, self.free.iter().flat_map(|id| self.graph.variable(*id).value.clone()))
    }
}

#[test]
fn one_gauss_newton_step_solves_a_linear_problem() {
    for seed in 0..5 {
        let mut problem = LinearProblem::new(seed);
        let want = problem.normal_equation_solution();
        let stats = optimize(&mut problem.graph, &options(SolverMethod::GaussNewton, 1)).unwrap();
        assert_eq!(stats.iterations, 1);
        assert_eq!(stats.termination, Termination::MaxIterations);
        assert_eq!((stats.free_variables, stats.tangent_dim, stats.factors), (5, 10, 7));
        let got = problem.free_values();
        assert!((&got - &want).amax() < 1e-10 * want.amax().max(1.0), "seed {seed}: {got} vs {want}");
        assert!((stats.final_cost - problem.graph.cost()).abs() < 1e-12 * stats.final_cost.max(1.0));
    }
}

#[test]
fn gauss_newton_stops_on_the_step_once_a_linear_problem_is_solved() {
    let mut problem = LinearProblem::new(11);
    let stats = optimize(&mut problem.graph, &options(SolverMethod::GaussNewton, 10)).unwrap();
    assert!(stats.iterations <= 2, "{stats:?}");
    // after the one exact step the gradient vanishes (or the next step/decrease is nil)
    assert!(
        matches!(
            stats.termination,
            Termination::GradientConverged | Termination::StepConverged | Termination::CostConverged
        ),
        "{stats:?}"
    );
}

#[test]
fn the_trust_region_methods_reach_the_linear_least_squares_solution() {
    for (method, seed) in TRUST_REGION.into_iter().flat_map(|m| (0..5).map(move |seed| (m, seed))) {
        let mut problem = LinearProblem::new(seed);
        let want = problem.normal_equation_solution();
        let stats = optimize(&mut problem.graph, &options(method, 50)).unwrap();
        let got = problem.free_values();
        assert!(
            (&got - &want).amax() < 1e-8 * want.amax().max(1.0),
            "{method:?} seed {seed}: {got} vs {want} ({stats:?})"
        );
        assert!(stats.final_cost <= stats.initial_cost);
        assert!(stats.iterations < 50, "{stats:?}");
    }
}

#[test]
fn dogleg_factorizes_once_per_linearization_and_takes_the_gauss_newton_step_of_a_linear_problem() {
    // on a linear problem the first step is Gauss-Newton's (the first region is its length) and
    // it is exact: one iteration lands on the solution, and the next confirms it
    for seed in 0..5 {
        let mut problem = LinearProblem::new(seed);
        let want = problem.normal_equation_solution();
        let stats = optimize(&mut problem.graph, &to_precision(SolverMethod::Dogleg, 1)).unwrap();
        let got = problem.free_values();
        assert!((&got - &want).amax() < 1e-9 * want.amax().max(1.0), "seed {seed}: {got} vs {want} ({stats:?})");
        assert_eq!((stats.iterations, stats.rejected_steps), (1, 0), "{stats:?}");
    }
}

#[test]
fn a_factor_naming_one_variable_twice_counts_both_blocks() {
    // e = A₁ x + A₂ x − b over the same x: the least-squares answer is that of (A₁ + A₂) x = b
    let mut rng = SampleRng::new(3);
    let mut graph = FactorGraph::new();
    let x = graph.add_variable(Variable::new(Domain::Euclidean(2), vec![0.0, 0.0], false));
    let (a1, a2) = (DMatrix::from_fn(3, 2, |_, _| rng.normal()), DMatrix::from_fn(3, 2, |_, _| rng.normal()));
    let b = DVector::from_vec(rng.normal_vector(3, 1.0));
    let residual = LinearResidual { blocks: vec![a1.clone(), a2.clone()], b: b.clone() };
    graph.add_factor(Box::new(AutoDiffFactor::new(residual, vec![x, x], Whitener::identity(3))));
    optimize(&mut graph, &options(SolverMethod::GaussNewton, 1)).unwrap();
    let a = a1 + a2;
    let want = (a.transpose() * &a).cholesky().unwrap().solve(&(a.transpose() * b));
    let got = DVector::from_column_slice(&graph.variable(x).value);
    assert!((&got - &want).amax() < 1e-10, "{got} vs {want}");
}

/// A [`LinearResidual`] that declares some of its coordinates unread (their columns of A are
/// zero).
struct PartlyReadLinear {
    linear: LinearResidual,
    unread: Vec<(usize, usize)>,
}

impl Residual for PartlyReadLinear {
    fn dim(&self) -> usize {
        self.linear.dim()
    }
    fn evaluate<T: Scalar>(&self, x: &[Vec<T>]) -> DVector<T> {
        self.linear.evaluate(x)
    }
    fn name(&self) -> &'static str {
        "PARTLY_READ_LINEAR"
    }
    fn unread_coordinates(&self) -> Vec<(usize, usize)> {
        self.unread.clone()
    }
}

/// A factor's blocks: (index of the variable, its block of A).
type Blocks = Vec<(usize, DMatrix<f64>)>;

/// Two Euclidean(3) poses x₀, x₁ and a landmark L whose third coordinate the sightings do not
/// read (a planar scanner and a landmark's height): priors on x₀ and L, x₀ → x₁, and a sighting
/// of L from each pose. With `declare`, the sightings say so. Also the dense least-squares
/// answer over [x₀, x₁, L].
fn planar_landmark_problem(declare: bool) -> (FactorGraph, DVector<f64>) {
    let mut rng = SampleRng::new(11);
    let mut graph = FactorGraph::new();
    let x: Vec<VarId> =
        (0..3).map(|_| graph.add_variable(Variable::new(Domain::Euclidean(3), vec![0.0; 3], false))).collect();
    let mut rows: Vec<(Blocks, DVector<f64>)> = Vec::new();
    let mut add = |graph: &mut FactorGraph, blocks: Blocks, unread: Vec<(usize, usize)>| {
        let b = DVector::from_vec(rng.normal_vector(3, 1.0));
        let linear = LinearResidual { blocks: blocks.iter().map(|(_, a)| a.clone()).collect(), b: b.clone() };
        let variables = blocks.iter().map(|&(i, _)| x[i]).collect();
        let unread = if declare { unread } else { Vec::new() };
        graph.add_factor(Box::new(AutoDiffFactor::new(
            PartlyReadLinear { linear, unread },
            variables,
            Whitener::identity(3),
        )));
        rows.push((blocks, b));
    };
    let mut matrix_rng = SampleRng::new(12);
    let mut random = |zero_last: bool| {
        let mut a = DMatrix::from_fn(3, 3, |_, _| matrix_rng.normal()) + DMatrix::identity(3, 3) * 2.0;
        if zero_last {
            a.column_mut(2).fill(0.0);
        }
        a
    };
    let sighting = random(true);
    add(&mut graph, vec![(0, DMatrix::identity(3, 3))], vec![]);
    add(&mut graph, vec![(2, DMatrix::identity(3, 3))], vec![]);
    add(&mut graph, vec![(0, -DMatrix::identity(3, 3)), (1, random(false))], vec![]);
    add(&mut graph, vec![(0, DMatrix::identity(3, 3)), (2, sighting.clone())], vec![(1, 2)]);
    add(&mut graph, vec![(1, DMatrix::identity(3, 3)), (2, sighting)], vec![(1, 2)]);
    let mut a = DMatrix::zeros(3 * rows.len(), 9);
    let mut b = DVector::zeros(3 * rows.len());
    for (k, (blocks, bk)) in rows.iter().enumerate() {
        for (i, block) in blocks {
            a.view_mut((3 * k, 3 * i), (3, 3)).copy_from(block);
        }
        b.rows_mut(3 * k, 3).copy_from(bk);
    }
    let want = (a.transpose() * &a).cholesky().unwrap().solve(&(a.transpose() * b));
    (graph, want)
}

#[test]
fn unread_coordinates_are_left_out_of_the_pattern_and_the_answer_is_unchanged() {
    use roamfree_core::solve::normal_equations::{Layout, NormalEquations};
    let mut pattern_sizes = Vec::new();
    for declare in [false, true] {
        let (mut graph, want) = planar_landmark_problem(declare);
        let layout = Layout::new(&graph);
        let mut equations = NormalEquations::new();
        let system = equations.assemble(&graph, &layout);
        pattern_sizes.push(equations.lower_triangle(&system, &DVector::zeros(layout.dim)).compute_nnz());
        optimize(&mut graph, &options(SolverMethod::GaussNewton, 1)).unwrap();
        let got = DVector::from_iterator(9, graph.variables.values().flat_map(|v| v.value.clone()));
        assert!((&got - &want).amax() < 1e-10, "declare = {declare}: {got} vs {want}");
    }
    // lower triangle, by blocks of 3 (x₀, x₁, L) or with L split into L_xy and L_z:
    // x₀: 6 + 9 (x₁) + 9 or 6 (L_xy); x₁: 6 + 9 or 6; L: 6, or L_xy 3 + 2 (L_z, the prior) and L_z 1
    assert_eq!(pattern_sizes, vec![45, 39]);
}

// --- a nonlinear problem where Gauss-Newton runs away ---------------------------------------

/// `e_i = exp(a t_i) + b − y_i` over one Euclidean(2) variable [a, b].
struct ExponentialFit {
    t: Vec<f64>,
    y: Vec<f64>,
}

impl Residual for ExponentialFit {
    fn dim(&self) -> usize {
        self.t.len()
    }
    fn evaluate<T: Scalar>(&self, x: &[Vec<T>]) -> DVector<T> {
        let (a, b) = (x[0][0], x[0][1]);
        DVector::from_fn(self.t.len(), |i, _| (a * T::cst(self.t[i])).exp() + b - T::cst(self.y[i]))
    }
    fn name(&self) -> &'static str {
        "EXP_FIT"
    }
}

const TRUE_RATE: f64 = 0.7;
const TRUE_OFFSET: f64 = 0.3;

/// Noise-free samples of exp(0.7 t) + 0.3 on [0, 3]: the optimum has zero cost.
fn exponential_fit(start: [f64; 2]) -> (FactorGraph, VarId) {
    exponential_fit_with_noise(start, 0.0)
}

/// The same with ±`noise` added alternately to the samples: the optimum has a positive cost.
fn exponential_fit_with_noise(start: [f64; 2], noise: f64) -> (FactorGraph, VarId) {
    let t: Vec<f64> = (0..13).map(|i| i as f64 * 0.25).collect();
    let y = t
        .iter()
        .enumerate()
        .map(|(i, t)| (TRUE_RATE * t).exp() + TRUE_OFFSET + if i % 2 == 0 { noise } else { -noise })
        .collect();
    let mut graph = FactorGraph::new();
    let x = graph.add_variable(Variable::new(Domain::Euclidean(2), start.to_vec(), false));
    let n = t.len();
    graph.add_factor(Box::new(AutoDiffFactor::new(ExponentialFit { t, y }, vec![x], Whitener::identity(n))));
    (graph, x)
}

/// `e = [x + 1, λ x² + x − 1]` with λ = −2 (after Dennis & Schnabel's example of a large-residual
/// problem): the one minimum is x* = 0 with F = 1, where the true curvature F'' = 6 is three
/// times the Gauss-Newton curvature JᵀJ = 2. Each Gauss-Newton step overshoots by a factor 3, so
/// x* repels it; Levenberg-Marquardt's damping makes it converge.
struct LargeResidual;

impl Residual for LargeResidual {
    fn dim(&self) -> usize {
        2
    }
    fn evaluate<T: Scalar>(&self, x: &[Vec<T>]) -> DVector<T> {
        let v = x[0][0];
        DVector::from_vec(vec![v + T::one(), T::cst(-2.0) * v * v + v - T::one()])
    }
    fn name(&self) -> &'static str {
        "LARGE_RESIDUAL"
    }
}

fn large_residual_problem(start: f64) -> (FactorGraph, VarId) {
    let mut graph = FactorGraph::new();
    let x = graph.add_variable(Variable::new(Domain::Euclidean(1), vec![start], false));
    graph.add_factor(Box::new(AutoDiffFactor::new(LargeResidual, vec![x], Whitener::identity(2))));
    (graph, x)
}

#[test]
fn the_trust_region_methods_converge_where_gauss_newton_is_repelled_from_the_minimum() {
    for (method, start) in TRUST_REGION.into_iter().flat_map(|m| [1.0, -0.7, 3.0].map(move |start| (m, start))) {
        // the full Gauss-Newton steps overshoot: each is refused and replaced by a damped one
        let (mut graph, _) = large_residual_problem(start);
        let stats = optimize(&mut graph, &options(SolverMethod::GaussNewton, 60)).unwrap();
        assert!(stats.damped_steps > 0 && stats.rejected_steps > 0, "{stats:?}");
        assert!(stats.final_cost < stats.initial_cost, "{stats:?}");

        let (mut graph, x) = large_residual_problem(start);
        let stats = optimize(&mut graph, &to_precision(method, 200)).unwrap();
        let end = graph.variable(x).value[0];
        // F(x) − F(0) = 3x² (F''(0) = 6): the relative decrease tolerance of 1e-12 at F = 1 leaves
        // |x| up to about √(1e-12 / 3) ≈ 6e-7
        assert!(end.abs() < 1e-6, "{method:?} from {start}: ended at x = {end} ({stats:?})");
        assert!((stats.final_cost - 1.0).abs() < 1e-12, "{stats:?}");
        assert!(stats.rejected_steps > 0, "{stats:?}");
    }
}

#[test]
fn the_trust_region_methods_reach_the_zero_cost_optimum_of_a_curve_fit_from_far_away() {
    for method in TRUST_REGION {
        let (mut graph, x) = exponential_fit([4.0, 0.0]);
        let stats = optimize(&mut graph, &options(method, 200)).unwrap();
        let [a, b] = [graph.variable(x).value[0], graph.variable(x).value[1]];
        assert!(
            (a - TRUE_RATE).abs() < 1e-9 && (b - TRUE_OFFSET).abs() < 1e-9,
            "{method:?}: a = {a}, b = {b}, {stats:?}"
        );
        assert!(stats.final_cost < 1e-16, "{method:?}: {stats:?}");
    }
}

#[test]
fn the_trust_region_methods_never_increase_the_cost_and_undo_rejected_steps() {
    for method in TRUST_REGION {
        never_increases_the_cost_and_undoes_rejected_steps(method);
    }
}

fn never_increases_the_cost_and_undoes_rejected_steps(method: SolverMethod) {
    let mut previous = f64::INFINITY;
    let mut rejected = 0;
    for budget in 1..=40 {
        let (mut graph, _) = large_residual_problem(1.0);
        let mut opts = to_precision(method, budget);
        // start almost Gauss-Newton (the dogleg starts with its step): its overshooting steps must be
        // refused
        opts.initial_lambda = 1e-9;
        let stats = optimize(&mut graph, &opts).unwrap();
        // the variables hold the last accepted point: their cost is the reported one
        assert_eq!(graph.cost(), stats.final_cost, "budget {budget}: {stats:?}");
        assert!(stats.final_cost <= stats.initial_cost);
        assert!(stats.final_cost <= previous, "budget {budget}: cost rose from {previous} to {}", stats.final_cost);
        previous = stats.final_cost;
        rejected = rejected.max(stats.rejected_steps);
    }
    assert!(rejected > 0, "the test never exercised a rejected step");
    assert!((previous - 1.0).abs() < 1e-10, "{previous}");
}

#[test]
fn a_fully_rejected_iteration_leaves_the_variables_bit_for_bit() {
    // at the exact optimum no step lowers the cost: every trial is undone
    let (mut graph, x) = exponential_fit([TRUE_RATE, TRUE_OFFSET]);
    let before = graph.variable(x).value.clone();
    let stats = optimize(&mut graph, &options(SolverMethod::LevenbergMarquardt, 5)).unwrap();
    assert_eq!(graph.variable(x).value, before, "{stats:?}");
    assert_eq!(stats.final_cost, stats.initial_cost);
    // the gradient there is zero: that is convergence, not a failure
    assert_eq!((stats.termination, stats.iterations), (Termination::GradientConverged, 0), "{stats:?}");
}

#[test]
fn both_methods_report_convergence_on_a_zero_residual_problem() {
    // each step removes nearly all the cost, so the relative decrease never gets small; the
    // last steps are below the step tolerance and must end the solve as converged
    for method in [SolverMethod::GaussNewton, SolverMethod::LevenbergMarquardt, SolverMethod::Dogleg] {
        for start in [[0.5, 0.0], [0.68, 0.35], [1.0, 1.0], [0.2, -1.0]] {
            let (mut graph, _) = exponential_fit(start);
            let stats = optimize(&mut graph, &to_precision(method, 50)).unwrap();
            assert!(
                matches!(
                    stats.termination,
                    Termination::StepConverged
                        | Termination::CostConverged
                        | Termination::AbsoluteCostConverged
                        | Termination::GradientConverged
                ),
                "{method:?} from {start:?}: {stats:?}"
            );
            assert!(stats.final_cost < 1e-20 && stats.iterations < 50, "{method:?}: {stats:?}");
        }
    }
}

// --- stop criteria -------------------------------------------------------------------------

#[test]
fn each_stop_criterion_is_reported() {
    for method in [SolverMethod::GaussNewton, SolverMethod::LevenbergMarquardt, SolverMethod::Dogleg] {
        // budget of one on a nonlinear problem
        let (mut graph, _) = exponential_fit([0.5, 0.0]);
        let stats = optimize(&mut graph, &options(method, 1)).unwrap();
        assert_eq!((stats.termination, stats.iterations), (Termination::MaxIterations, 1), "{method:?}");
        assert!(stats.final_cost < stats.initial_cost);

        // a loose cost tolerance: near a positive-cost optimum the second iteration barely
        // lowers the cost
        let (mut graph, _) = exponential_fit_with_noise([0.68, 0.35], 0.05);
        let opts = SolverOptions { function_tolerance: 1e-2, step_tolerance: 0.0, ..options(method, 50) };
        let stats = optimize(&mut graph, &opts).unwrap();
        assert_eq!(stats.termination, Termination::CostConverged, "{method:?}: {stats:?}");
        assert!(stats.iterations < 50);

        // a loose step tolerance: the first small step already counts as converged
        let (mut graph, _) = exponential_fit([0.68, 0.35]);
        let opts = SolverOptions { function_tolerance: 0.0, step_tolerance: 1.0, ..options(method, 50) };
        let stats = optimize(&mut graph, &opts).unwrap();
        assert_eq!((stats.termination, stats.iterations), (Termination::StepConverged, 1), "{method:?}: {stats:?}");

        // everything fixed
        let (mut graph, x) = exponential_fit([0.5, 0.0]);
        graph.variable_mut(x).fixed = true;
        let stats = optimize(&mut graph, &options(method, 10)).unwrap();
        assert_eq!((stats.termination, stats.iterations), (Termination::NothingToSolve, 0));
        assert_eq!(graph.variable(x).value, vec![0.5, 0.0]);
        assert_eq!(stats.initial_cost, graph.cost());

        // every factor disabled: nothing enters the cost
        let (mut graph, x) = exponential_fit([0.5, 0.0]);
        graph.factors.values_mut().for_each(|f| f.enabled = false);
        assert_eq!(graph.cost(), 0.0);
        let stats = optimize(&mut graph, &options(method, 10)).unwrap();
        assert_eq!(stats.termination, Termination::NothingToSolve);
        assert_eq!(graph.variable(x).value, vec![0.5, 0.0]);
    }
}

#[test]
fn non_finite_initial_cost_is_an_error_not_a_panic() {
    let (mut graph, x) = exponential_fit([800.0, 0.0]); // exp(2400) = inf
    let before = graph.variable(x).value.clone();
    for method in [SolverMethod::GaussNewton, SolverMethod::LevenbergMarquardt, SolverMethod::Dogleg] {
        assert_eq!(optimize(&mut graph, &options(method, 5)).unwrap_err(), SolveError::NonFiniteCost);
        assert_eq!(graph.variable(x).value, before);
    }
}

/// `e_i = exp(a t_i) − y_i` over one Euclidean(1) variable [a].
struct RateFit {
    t: Vec<f64>,
    y: Vec<f64>,
}

impl Residual for RateFit {
    fn dim(&self) -> usize {
        self.t.len()
    }
    fn evaluate<T: Scalar>(&self, x: &[Vec<T>]) -> DVector<T> {
        DVector::from_fn(self.t.len(), |i, _| (x[0][0] * T::cst(self.t[i])).exp() - T::cst(self.y[i]))
    }
    fn name(&self) -> &'static str {
        "RATE_FIT"
    }
}

#[test]
fn gauss_newton_refuses_a_step_that_overflows_and_damps_it_instead() {
    // fitting exp(a t) on t ∈ [0, 10] from a = −5: exp(a t) is so flat there that the first
    // Gauss-Newton step jumps to a ≫ 1, where exp(a t) overflows
    let t: Vec<f64> = (0..11).map(|i| i as f64).collect();
    let y: Vec<f64> = t.iter().map(|t| (0.2 * t).exp()).collect();
    for method in [SolverMethod::GaussNewton, SolverMethod::LevenbergMarquardt, SolverMethod::Dogleg] {
        let mut graph = FactorGraph::new();
        let x = graph.add_variable(Variable::new(Domain::Euclidean(1), vec![-5.0], false));
        graph.add_factor(Box::new(AutoDiffFactor::new(
            RateFit { t: t.clone(), y: y.clone() },
            vec![x],
            Whitener::identity(11),
        )));
        let stats = optimize(&mut graph, &to_precision(method, 200)).unwrap();
        assert!(stats.rejected_steps > 0, "{method:?}: {stats:?}");
        if method == SolverMethod::GaussNewton {
            assert!(stats.damped_steps > 0, "the stats must say Gauss-Newton damped: {stats:?}");
        }
        let a = graph.variable(x).value[0];
        assert!((a - 0.2).abs() < 1e-8, "{method:?}: a = {a} ({stats:?})");
    }
}

// --- symbolic factorization reuse ---------------------------------------------------------

#[test]
fn symbolic_factorization_is_reused_until_the_structure_changes() {
    let mut problem = LinearProblem::new(21);
    let mut solver = Solver::new();
    let gn = options(SolverMethod::GaussNewton, 3);
    assert_eq!(solver.solve(&mut problem.graph, &gn).unwrap().symbolic_factorizations, 1);
    assert_eq!(solver.solve(&mut problem.graph, &gn).unwrap().symbolic_factorizations, 0);
    let lm = options(SolverMethod::LevenbergMarquardt, 3);
    assert_eq!(solver.solve(&mut problem.graph, &lm).unwrap().symbolic_factorizations, 0);

    // a new factor between x0 and x4 adds off-diagonal entries: analysed again, once
    let blocks = vec![DMatrix::identity(2, 2), -DMatrix::identity(2, 2)];
    let extra = LinearResidual { blocks, b: DVector::from_vec(vec![0.1, 0.2]) };
    let (first, last) = (problem.free[0], problem.free[4]);
    let extra =
        problem.graph.add_factor(Box::new(AutoDiffFactor::new(extra, vec![first, last], Whitener::identity(2))));
    assert_eq!(solver.solve(&mut problem.graph, &gn).unwrap().symbolic_factorizations, 1);
    assert_eq!(solver.solve(&mut problem.graph, &gn).unwrap().symbolic_factorizations, 0);

    // switched off, the same variables and one factor fewer; on again, the structure before
    problem.graph.factors.get_mut(&extra).unwrap().enabled = false;
    assert_eq!(solver.solve(&mut problem.graph, &gn).unwrap().symbolic_factorizations, 1);
    problem.graph.factors.get_mut(&extra).unwrap().enabled = true;
    assert_eq!(solver.solve(&mut problem.graph, &gn).unwrap().symbolic_factorizations, 1);

    // as many factors as before, one of them on other variables: analysed again
    problem.graph.factors.get_mut(&extra).unwrap().enabled = false;
    let blocks = vec![DMatrix::identity(2, 2), -DMatrix::identity(2, 2)];
    let other = LinearResidual { blocks, b: DVector::from_vec(vec![0.1, 0.2]) };
    let third = problem.free[3];
    problem.graph.add_factor(Box::new(AutoDiffFactor::new(other, vec![first, third], Whitener::identity(2))));
    assert_eq!(solver.solve(&mut problem.graph, &gn).unwrap().symbolic_factorizations, 1);
    assert_eq!(solver.solve(&mut problem.graph, &gn).unwrap().symbolic_factorizations, 0);

    // fixing a variable changes the layout
    problem.graph.variable_mut(first).fixed = true;
    assert_eq!(solver.solve(&mut problem.graph, &gn).unwrap().symbolic_factorizations, 1);

    // and the reused analysis gives the same answer as a fresh one
    let mut fresh = LinearProblem::new(21);
    let mut reused = LinearProblem::new(21);
    let mut warm = Solver::new();
    warm.solve(&mut reused.graph, &gn).unwrap();
    for v in reused.graph.variables.values_mut() {
        if !v.fixed {
            v.value = vec![0.0, 0.0];
        }
    }
    for v in fresh.graph.variables.values_mut() {
        if !v.fixed {
            v.value = vec![0.0, 0.0];
        }
    }
    assert_eq!(warm.solve(&mut reused.graph, &gn).unwrap().symbolic_factorizations, 0);
    optimize(&mut fresh.graph, &gn).unwrap();
    assert!((reused.free_values() - fresh.free_values()).amax() < 1e-12);
}

// --- undetermined variables ---------------------------------------------------------------

#[test]
fn an_undetermined_variable_fails_gauss_newton_cleanly_and_lm_still_solves_the_rest() {
    for undetermined in ["a rank-deficient factor", "a rank-deficient factor tied to the rest"] {
        let mut problem = LinearProblem::new(31);
        let want = problem.normal_equation_solution();
        let loose = problem.graph.add_variable(Variable::new(Domain::Euclidean(2), vec![4.0, -4.0], false));
        // e = x₀ + x₁ − 1 says nothing about x₀ − x₁
        let sum = DMatrix::from_row_slice(1, 2, &[1.0, 1.0]);
        let (blocks, vars) = if undetermined == "a rank-deficient factor" {
            (vec![sum], vec![loose])
        } else {
            // the same, written over a determined variable too (its block is zero)
            (vec![DMatrix::zeros(1, 2), sum], vec![problem.free[2], loose])
        };
        let residual = LinearResidual { blocks, b: DVector::from_element(1, 1.0) };
        problem.graph.add_factor(Box::new(AutoDiffFactor::new(residual, vars, Whitener::identity(1))));
        let before = values(&problem.graph);
        let err = optimize(&mut problem.graph, &options(SolverMethod::GaussNewton, 5)).unwrap_err();
        // x₀ − x₁ of `loose` is what no factor determines: the factorization breaks down there
        assert_eq!(err, SolveError::NotPositiveDefinite { variable: Some(loose) }, "{undetermined}");
        assert_eq!(values(&problem.graph), before, "{undetermined}: a failed solve must not move the variables");

        for method in TRUST_REGION {
            let mut problem = LinearProblem::new(31);
            let loose = problem.graph.add_variable(Variable::new(Domain::Euclidean(2), vec![4.0, -4.0], false));
            let (blocks, vars) = if undetermined == "a rank-deficient factor" {
                (vec![DMatrix::from_row_slice(1, 2, &[1.0, 1.0])], vec![loose])
            } else {
                (vec![DMatrix::zeros(1, 2), DMatrix::from_row_slice(1, 2, &[1.0, 1.0])], vec![problem.free[2], loose])
            };
            let residual = LinearResidual { blocks, b: DVector::from_element(1, 1.0) };
            problem.graph.add_factor(Box::new(AutoDiffFactor::new(residual, vars, Whitener::identity(1))));
            let stats = optimize(&mut problem.graph, &options(method, 100)).unwrap();
            let got = problem.free_values();
            assert!(
                (&got - &want).amax() < 1e-6 * want.amax().max(1.0),
                "{method:?}, {undetermined}: {got} vs {want} ({stats:?})"
            );
            let x = &problem.graph.variable(loose).value;
            assert!(
                (x[0] - x[1] - 8.0).abs() < 1e-6,
                "{method:?}, {undetermined}: the unobserved direction moved: {x:?}"
            );
        }
    }
}

#[test]
fn a_free_variable_no_factor_touches_is_left_alone() {
    let mut problem = LinearProblem::new(32);
    let want = problem.normal_equation_solution();
    let untouched = problem.graph.add_variable(Variable::new(Domain::SO3, vec![0.0, 1.0, 0.0, 0.0], false));
    for method in [SolverMethod::GaussNewton, SolverMethod::LevenbergMarquardt, SolverMethod::Dogleg] {
        let stats = optimize(&mut problem.graph, &options(method, 50)).unwrap();
        assert_eq!((stats.free_variables, stats.tangent_dim), (5, 10), "{stats:?}");
        assert_eq!(problem.graph.variable(untouched).value, vec![0.0, 1.0, 0.0, 0.0]);
        assert!((problem.free_values() - &want).amax() < 1e-8 * want.amax().max(1.0));
    }
}

// --- an SE(3) pose graph -------------------------------------------------------------------

/// Five poses around a loop in 3-D, measured by consecutive between factors, a loop closure and
/// one diagonal; the first pose is fixed at its true value.
struct PoseLoop {
    graph: FactorGraph,
    ids: Vec<VarId>,
    truth: Vec<Vec<f64>>,
}

impl PoseLoop {
    fn new(seed: u64, measurement_noise: f64) -> Self {
        let mut rng = SampleRng::new(seed);
        let (mut graph, ids, truth) = common::pose_loop_variables(&mut rng, 0.3, 0.3);
        let mut edges: Vec<(usize, usize)> = (0..5).map(|k| (k, (k + 1) % 5)).collect();
        edges.push((1, 3));
        for (a, b) in edges {
            let exact = Domain::SE3.compose(&Domain::SE3.inverse(&truth[a]), &truth[b]);
            let z = Domain::SE3.plus(&exact, &rng.normal_vector(6, measurement_noise));
            let covariance = DMatrix::from_diagonal(&DVector::from_vec(vec![0.01, 0.01, 0.01, 0.001, 0.001, 0.001]));
            let whitener = Whitener::from_covariance(&covariance, 6).unwrap();
            graph.add_factor(Box::new(AutoDiffFactor::new(PoseBetween { z }, vec![ids[a], ids[b]], whitener)));
        }
        PoseLoop { graph, ids, truth }
    }

    fn worst_error(&self) -> f64 {
        self.ids
            .iter()
            .zip(&self.truth)
            .map(|(id, x)| common::pose_difference(&self.graph.variable(*id).value, x))
            .fold(0.0, f64::max)
    }
}

#[test]
fn exact_loop_measurements_recover_the_true_poses() {
    for method in [SolverMethod::GaussNewton, SolverMethod::LevenbergMarquardt, SolverMethod::Dogleg] {
        for seed in 0..3 {
            let mut problem = PoseLoop::new(seed, 0.0);
            assert!(problem.worst_error() > 0.1);
            let stats = optimize(&mut problem.graph, &options(method, 50)).unwrap();
            assert!(problem.worst_error() < 1e-9, "{method:?} seed {seed}: {} ({stats:?})", problem.worst_error());
            for id in &problem.ids {
                let q = &problem.graph.variable(*id).value[3..7];
                assert!((q.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-14, "unit norm lost: {q:?}");
            }
        }
    }
}

#[test]
fn noisy_loop_measurements_give_a_stationary_point_of_the_cost() {
    let mut problem = PoseLoop::new(7, 0.02);
    let stats = optimize(&mut problem.graph, &to_precision(SolverMethod::LevenbergMarquardt, 100)).unwrap();
    let optimum = problem.graph.cost();
    assert!(optimum > 1.0, "noise must leave a residual ({stats:?})");
    // the cost at the truth is higher (the estimate explains the measurements better)
    let mut at_truth = PoseLoop::new(7, 0.02);
    for (id, x) in at_truth.ids.clone().iter().zip(at_truth.truth.clone()) {
        at_truth.graph.variable_mut(*id).value = x;
    }
    assert!(optimum < at_truth.graph.cost());
    // central differences of the cost through ⊞ vanish in every tangent direction
    let h = 1e-6;
    for id in problem.ids.clone() {
        if problem.graph.variable(id).fixed {
            continue;
        }
        let x = problem.graph.variable(id).value.clone();
        for c in 0..6 {
            let mut delta = vec![0.0; 6];
            delta[c] = h;
            problem.graph.variable_mut(id).value = Domain::SE3.plus(&x, &delta);
            let up = problem.graph.cost();
            delta[c] = -h;
            problem.graph.variable_mut(id).value = Domain::SE3.plus(&x, &delta);
            let down = problem.graph.cost();
            problem.graph.variable_mut(id).value = x.clone();
            let gradient = (up - down) / (2.0 * h);
            // a unit tangent step changes the cost by ~1e3·‖r‖: the gradient is zero to ~1e-6 of that
            assert!(gradient.abs() < 1e-3, "∂F/∂δ[{c}] of pose {id} = {gradient} at the optimum");
            assert!(up >= optimum - 1e-9 && down >= optimum - 1e-9, "not a minimum along δ[{c}] of pose {id}");
        }
    }
    // a second solve from the optimum stays there
    let x_before = values(&problem.graph);
    optimize(&mut problem.graph, &options(SolverMethod::GaussNewton, 5)).unwrap();
    let moved =
        values(&problem.graph).iter().zip(&x_before).map(|(a, b)| common::pose_difference(a, b)).fold(0.0, f64::max);
    assert!(moved < 1e-9, "the optimum moved by {moved}");
    let _ = random_point(Domain::SE3, &mut SampleRng::new(0));
}

#[test]
fn gauss_newton_names_the_undetermined_variable_of_a_dense_system() {
    // one factor over 120 three-dimensional variables makes JᵀJ dense (a supernodal
    // factorization, unlike the small banded systems above); variable 77's columns are zero
    let mut rng = SampleRng::new(5);
    let mut graph = FactorGraph::new();
    let vars: Vec<VarId> =
        (0..120).map(|_| graph.add_variable(Variable::new(Domain::Euclidean(3), vec![0.0; 3], false))).collect();
    let rows = 3 * vars.len();
    let blocks: Vec<DMatrix<f64>> = (0..vars.len())
        .map(|i| {
            if i == 77 {
                DMatrix::zeros(rows, 3)
            } else {
                DMatrix::from_vec(rows, 3, rng.normal_vector(rows * 3, 1.0))
            }
        })
        .collect();
    let residual = LinearResidual { blocks, b: DVector::from_vec(rng.normal_vector(rows, 1.0)) };
    graph.add_factor(Box::new(AutoDiffFactor::new(residual, vars.clone(), Whitener::identity(rows))));
    let err = optimize(&mut graph, &options(SolverMethod::GaussNewton, 5)).unwrap_err();
    assert_eq!(err, SolveError::NotPositiveDefinite { variable: Some(vars[77]) });
}
